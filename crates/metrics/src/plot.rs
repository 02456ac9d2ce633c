//! SVG top views of trajectories, optionally over a SLAM map's points and loop edges, and
//! grouped bar charts (a benchmark's frames per second per version and sequence).
//!
//! The view plane is the one the ground truth spans: the axis along which it moves least is dropped
//! (the camera's `y` for KITTI, `z` for TUM/EuRoC worlds), and both axes keep the same scale.

use std::fmt::Write as _;

use geometry::Trajectory;
use geometry::nalgebra::Point3;

/// One polyline of a plot.
#[derive(Clone, Copy, Debug)]
pub struct Series<'a> {
    /// Legend text.
    pub label: &'a str,
    /// The poses whose camera centres are drawn.
    pub trajectory: &'a Trajectory,
    /// Stroke colour, any SVG colour (`"#1f77b4"`).
    pub colour: &'a str,
    /// Dashed stroke, for references.
    pub dashed: bool,
}

/// What is drawn under the series, in their frame: a map's points and links between places.
#[derive(Clone, Copy, Debug, Default)]
pub struct Overlay<'a> {
    /// Points drawn as grey dots (a SLAM map's points); thinned evenly to [`MAX_POINTS`], and
    /// only those inside the series' view are drawn.
    pub points: &'a [Point3<f64>],
    /// Segments drawn as red lines, labelled "loop closures" (the two places of each loop).
    pub segments: &'a [(Point3<f64>, Point3<f64>)],
}

/// At most this many overlay points are drawn.
pub const MAX_POINTS: usize = 30_000;

const WIDTH: f64 = 800.0;
const HEIGHT: f64 = 640.0;
const MARGIN: f64 = 50.0;

/// Draws the series as an SVG document; the first series chooses the view plane.
pub fn top_view_svg(title: &str, series: &[Series<'_>]) -> String {
    top_view_svg_over(title, series, &Overlay::default())
}

/// [`top_view_svg`] over an [`Overlay`]; the series alone choose the view and its extent.
pub fn top_view_svg_over(title: &str, series: &[Series<'_>], overlay: &Overlay<'_>) -> String {
    let all: Vec<[f64; 3]> = series
        .iter()
        .flat_map(|s| s.trajectory.positions())
        .map(|p| [p.x, p.y, p.z])
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .collect();
    let first: Vec<[f64; 3]> = series
        .first()
        .map(|s| s.trajectory.positions().iter().map(|p| [p.x, p.y, p.z]).collect())
        .unwrap_or_default();
    let extent = |points: &[[f64; 3]], axis: usize| {
        let (lo, hi) = points
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| (lo.min(p[axis]), hi.max(p[axis])));
        if lo.is_finite() { (lo, hi) } else { (0.0, 0.0) }
    };
    let flat = (0..3)
        .min_by(|&a, &b| {
            let (la, ha) = extent(&first, a);
            let (lb, hb) = extent(&first, b);
            (ha - la).total_cmp(&(hb - lb))
        })
        .unwrap_or(1);
    let names = ["x", "y", "z"];
    let (u, v) = match flat {
        0 => (2, 1),
        1 => (0, 2),
        _ => (0, 1),
    };
    let (u_lo, u_hi) = extent(&all, u);
    let (v_lo, v_hi) = extent(&all, v);
    let span = (u_hi - u_lo).max(v_hi - v_lo).max(1e-9);
    let scale = ((WIDTH - 2.0 * MARGIN) / span).min((HEIGHT - 2.0 * MARGIN) / span);
    let to_screen = |p: &[f64; 3]| {
        let x = MARGIN + (p[u] - u_lo) * scale;
        let y = HEIGHT - MARGIN - (p[v] - v_lo) * scale;
        (x, y)
    };

    // `write!` into a String cannot fail.
    let mut svg = document(MARGIN, title);
    let inside = |(x, y): (f64, f64)| (0.0..=WIDTH).contains(&x) && (0.0..=HEIGHT).contains(&y);
    if !overlay.points.is_empty() {
        // One path of zero-length round-capped strokes: a dot per point in few bytes.
        let step = overlay.points.len().div_ceil(MAX_POINTS);
        let mut d = String::new();
        for p in overlay.points.iter().step_by(step) {
            let screen = to_screen(&[p.x, p.y, p.z]);
            if inside(screen) {
                let _ = write!(d, "M{:.1} {:.1}h0", screen.0, screen.1);
            }
        }
        let _ = writeln!(
            svg,
            r##"<path d="{d}" stroke="#b0b0b0" stroke-width="1.6" stroke-linecap="round" fill="none"/>"##
        );
    }
    for (a, b) in overlay.segments {
        let ((x1, y1), (x2, y2)) = (to_screen(&[a.x, a.y, a.z]), to_screen(&[b.x, b.y, b.z]));
        let _ = writeln!(
            svg,
            r##"<line x1="{x1:.1}" y1="{y1:.1}" x2="{x2:.1}" y2="{y2:.1}" stroke="#d62728" stroke-width="2.5"/>"##
        );
        // Ringed too: the two places of a loop are often closer than a pixel apart.
        for (x, y) in [(x1, y1), (x2, y2)] {
            let _ = writeln!(
                svg,
                r##"<circle cx="{x:.1}" cy="{y:.1}" r="6" fill="none" stroke="#d62728" stroke-width="2"/>"##
            );
        }
    }
    for s in series {
        let points: Vec<String> = s
            .trajectory
            .positions()
            .iter()
            .map(|p| to_screen(&[p.x, p.y, p.z]))
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .map(|(x, y)| format!("{x:.1},{y:.1}"))
            .collect();
        let dash = if s.dashed { r#" stroke-dasharray="6 4""# } else { "" };
        let _ = writeln!(
            svg,
            r#"<polyline fill="none" stroke="{}" stroke-width="1.6"{dash} points="{}"/>"#,
            s.colour,
            points.join(" ")
        );
        if let Some(start) = points.first() {
            let (x, y) = start.split_once(',').unwrap_or(("0", "0"));
            let _ = writeln!(svg, r#"<circle cx="{x}" cy="{y}" r="4" fill="{}"/>"#, s.colour);
        }
    }
    let legend_y = |i: usize| 50.0 + 18.0 * i as f64;
    let mut extra = series.len();
    for (label, colour, width) in [("map points", "#b0b0b0", 4.0), ("loop closures", "#d62728", 2.5)] {
        let shown =
            if label == "map points" { !overlay.points.is_empty() } else { !overlay.segments.is_empty() };
        if shown {
            let (x, y) = (WIDTH - 210.0, legend_y(extra));
            let _ = writeln!(
                svg,
                r#"<line x1="{x}" y1="{y}" x2="{}" y2="{y}" stroke="{colour}" stroke-width="{width}"/><text x="{}" y="{}">{label}</text>"#,
                x + 30.0,
                x + 38.0,
                y + 4.0
            );
            extra += 1;
        }
    }
    for (i, s) in series.iter().enumerate() {
        let y = legend_y(i);
        let x = WIDTH - 210.0;
        let dash = if s.dashed { r#" stroke-dasharray="6 4""# } else { "" };
        let _ = writeln!(
            svg,
            r#"<line x1="{x}" y1="{y}" x2="{}" y2="{y}" stroke="{}" stroke-width="2"{dash}/><text x="{}" y="{}">{}</text>"#,
            x + 30.0,
            s.colour,
            x + 38.0,
            y + 4.0,
            escape(s.label)
        );
    }
    // A scale bar of a round length near a fifth of the view.
    let bar = nice_length(span / 5.0);
    let bar_px = bar * scale;
    let y = HEIGHT - 18.0;
    let _ = writeln!(
        svg,
        r#"<line x1="{MARGIN}" y1="{y}" x2="{}" y2="{y}" stroke="black" stroke-width="2"/><text x="{}" y="{}">{} m</text>"#,
        MARGIN + bar_px,
        MARGIN + bar_px + 8.0,
        y + 4.0,
        bar
    );
    let _ = writeln!(
        svg,
        r#"<text x="{}" y="{}" text-anchor="end">{} right, {} up (m)</text>"#,
        WIDTH - MARGIN,
        HEIGHT - 14.0,
        names[u],
        names[v]
    );
    svg.push_str("</svg>\n");
    svg
}

/// Colours of [`bar_chart_svg`]'s series, in order (repeated past the fourth).
pub const BAR_COLOURS: [&str; 4] = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728"];

/// One group of bars of [`bar_chart_svg`]: a label under it and one value per series (`NaN`
/// leaves that bar out).
#[derive(Clone, Copy, Debug)]
pub struct BarGroup<'a> {
    /// Text under the group.
    pub label: &'a str,
    /// One value per series, in the series' order, in the chart's unit.
    pub values: &'a [f64],
}

/// A grouped bar chart as an SVG document: one group per [`BarGroup`], one bar per series in
/// [`BAR_COLOURS`], each bar labelled with its value (one decimal). `unit` labels the value axis,
/// which starts at zero.
pub fn bar_chart_svg(title: &str, unit: &str, series: &[&str], groups: &[BarGroup<'_>]) -> String {
    let top = groups
        .iter()
        .flat_map(|g| g.values.iter().copied())
        .filter(|v| v.is_finite() && *v > 0.0)
        .fold(0.0_f64, f64::max);
    let tick = nice_length(top.max(1e-9) / 4.0);
    let axis_top = if top > 0.0 { (top / tick).ceil() * tick } else { 1.0 };
    let (left, right, upper, lower) = (70.0, WIDTH - 20.0, 80.0, HEIGHT - 70.0);
    let y_of = |v: f64| lower - (v / axis_top) * (lower - upper);
    let group_w = (right - left) / groups.len().max(1) as f64;
    let bar_w = 0.8 * group_w / series.len().max(1) as f64;
    let mut svg = document(left, title);
    let ticks = (axis_top / tick).round() as usize;
    for k in 0..=ticks {
        // Rounded so that 3 × 0.1 prints as 0.3.
        let v = (k as f64 * tick * 1e6).round() / 1e6;
        let y = y_of(v);
        let _ = writeln!(
            svg,
            r##"<line x1="{left}" y1="{y:.1}" x2="{right}" y2="{y:.1}" stroke="#e0e0e0"/><text x="{}" y="{:.1}" text-anchor="end">{}</text>"##,
            left - 6.0,
            y + 4.0,
            v
        );
    }
    let _ = writeln!(
        svg,
        r#"<text x="18" y="{:.1}" transform="rotate(-90 18 {:.1})" text-anchor="middle">{}</text>"#,
        (upper + lower) / 2.0,
        (upper + lower) / 2.0,
        escape(unit)
    );
    for (g, group) in groups.iter().enumerate() {
        let x0 = left + g as f64 * group_w + 0.1 * group_w;
        for (i, value) in group.values.iter().enumerate().take(series.len()) {
            if !value.is_finite() {
                continue;
            }
            let x = x0 + i as f64 * bar_w;
            let y = y_of(value.max(0.0));
            let _ = writeln!(
                svg,
                r#"<rect x="{x:.1}" y="{y:.1}" width="{:.1}" height="{:.1}" fill="{}"/><text x="{:.1}" y="{:.1}" text-anchor="middle" font-size="11">{value:.1}</text>"#,
                bar_w * 0.92,
                lower - y,
                BAR_COLOURS[i % BAR_COLOURS.len()],
                x + bar_w * 0.46,
                y - 4.0
            );
        }
        let _ = writeln!(
            svg,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
            left + (g as f64 + 0.5) * group_w,
            lower + 20.0,
            escape(group.label)
        );
    }
    let _ = writeln!(svg, r#"<line x1="{left}" y1="{lower}" x2="{right}" y2="{lower}" stroke="black"/>"#);
    for (i, label) in series.iter().enumerate() {
        let x = left + 130.0 * i as f64;
        let y = 52.0;
        let _ = writeln!(
            svg,
            r#"<rect x="{x}" y="{}" width="14" height="14" fill="{}"/><text x="{}" y="{}">{}</text>"#,
            y - 11.0,
            BAR_COLOURS[i % BAR_COLOURS.len()],
            x + 20.0,
            y,
            escape(label)
        );
    }
    svg.push_str("</svg>\n");
    svg
}

/// The opening of a plot: the SVG element, a white background and the title at `title_x`.
fn document(title_x: f64, title: &str) -> String {
    let mut svg = String::new();
    let _ = writeln!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{WIDTH}" height="{HEIGHT}" viewBox="0 0 {WIDTH} {HEIGHT}" font-family="sans-serif" font-size="13">"#
    );
    let _ = writeln!(svg, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let _ = writeln!(svg, r#"<text x="{title_x}" y="28" font-size="16">{}</text>"#, escape(title));
    svg
}

fn nice_length(target: f64) -> f64 {
    let magnitude = 10f64.powf(target.max(1e-9).log10().floor());
    [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * magnitude).rfind(|&l| l <= target).unwrap_or(magnitude)
}

fn escape(text: &str) -> String {
    text.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

#[cfg(test)]
mod tests {
    use super::*;
    use geometry::Se3;

    #[test]
    fn draws_a_kitti_like_path_in_the_x_z_plane() {
        let t = Trajectory::from_poses(
            (0..50).map(|i| Se3::translation(i as f64, 0.01, (i as f64 * 0.1).sin() * 20.0)).collect(),
        );
        let svg = top_view_svg(
            "A & B",
            &[Series { label: "ground truth", trajectory: &t, colour: "#888", dashed: true }],
        );
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains("x right, z up"));
        assert!(svg.contains("A &amp; B"));
        assert_eq!(svg.matches("<polyline").count(), 1);
        let points: Vec<Point3<f64>> = (0..100).map(|i| Point3::new(f64::from(i) * 0.4, 0.0, 5.0)).collect();
        let far = [Point3::new(1e6, 0.0, 1e6)];
        let loops = [(Point3::new(0.0, 0.0, 0.0), Point3::new(10.0, 0.0, 1.0))];
        let series = [Series { label: "estimate", trajectory: &t, colour: "#1f77b4", dashed: false }];
        let over = top_view_svg_over("map", &series, &Overlay { points: &points, segments: &loops });
        assert_eq!(over.matches("h0").count(), 100, "every point inside the view is a dot");
        assert!(over.contains("map points") && over.contains("loop closures"));
        assert_eq!(over.matches("<line").count(), 1 + 2 + 1 + 1, "loop, legend lines, scale bar");
        let outside = top_view_svg_over("map", &series, &Overlay { points: &far, segments: &[] });
        assert_eq!(outside.matches("h0").count(), 0, "points outside the view are left out");
        assert_eq!(nice_length(7.3), 5.0);
        let bars = bar_chart_svg(
            "fps",
            "frames/s",
            &["cpu", "gpu"],
            &[
                BarGroup { label: "K03", values: &[10.0, 42.5] },
                BarGroup { label: "K04", values: &[f64::NAN, 40.0] },
            ],
        );
        assert_eq!(bars.matches("<rect x=").count(), 3 + 2, "three bars (NaN left out), two legend keys");
        assert!(bars.contains(">42.5<") && bars.contains(">K04<") && bars.contains(">50<"), "{bars}");
        assert_eq!(nice_length(23.0), 20.0);
    }
}
