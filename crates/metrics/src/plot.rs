//! SVG top views of trajectories.
//!
//! The view plane is the one the ground truth spans: the axis along which it moves least is dropped
//! (the camera's `y` for KITTI, `z` for TUM/EuRoC worlds), and both axes keep the same scale.

use std::fmt::Write as _;

use geometry::Trajectory;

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

const WIDTH: f64 = 800.0;
const HEIGHT: f64 = 640.0;
const MARGIN: f64 = 50.0;

/// Draws the series as an SVG document; the first series chooses the view plane.
pub fn top_view_svg(title: &str, series: &[Series<'_>]) -> String {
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

    let mut svg = String::new();
    // `write!` into a String cannot fail.
    let _ = writeln!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{WIDTH}" height="{HEIGHT}" viewBox="0 0 {WIDTH} {HEIGHT}" font-family="sans-serif" font-size="13">"#
    );
    let _ = writeln!(svg, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let _ = writeln!(svg, r#"<text x="{MARGIN}" y="28" font-size="16">{}</text>"#, escape(title));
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
    for (i, s) in series.iter().enumerate() {
        let y = 50.0 + 18.0 * i as f64;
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
        assert_eq!(nice_length(7.3), 5.0);
        assert_eq!(nice_length(23.0), 20.0);
    }
}
