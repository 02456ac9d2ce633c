//! A profile drawn as an SVG timeline: one row per track (CPU workers, GPU queue, spans recorded
//! by others such as tracking), one bar per node run, coloured by stage. What the Perfetto trace
//! shows interactively, as a picture a README or a report can hold.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::ops::Range;

use crate::profile::{Event, Profiler};

/// Bar colours, one per stage in order of first appearance.
const PALETTE: [&str; 12] = [
    "#4e79a7", "#f28e2b", "#e15759", "#76b7b2", "#59a14f", "#edc948", "#b07aa1", "#ff9da7", "#9c755f",
    "#bab0ac", "#1b7f5e", "#d37295",
];

/// The stage of a node name: its last segment that is not a number (`left/resize/3` → `resize`,
/// `select/0/2` → `select`, `track` → `track`).
fn stage(name: &str) -> &str {
    name.rsplit('/').find(|s| s.parse::<u64>().is_err()).unwrap_or(name)
}

impl Profiler {
    /// The timeline of frames `frames` as an SVG picture `width` pixels wide: the time from the
    /// first start to the last end of those frames' events, with every event that overlaps it
    /// (so a pipelined run shows the neighbouring frames' work beside them), one row per track,
    /// a legend of stages and a millisecond axis. `None` when no event belongs to those frames.
    pub fn to_timeline_svg(&self, frames: Range<u64>, width: f64) -> Option<String> {
        let events = self.events();
        let chosen = events.iter().filter(|e| frames.contains(&e.frame));
        let t0 = chosen.clone().map(|e| e.start_ns).min()?;
        let t1 = chosen.map(|e| e.end_ns).max()?.max(t0 + 1);
        let shown: Vec<&Event> = events.iter().filter(|e| e.end_ns > t0 && e.start_ns < t1).collect();
        let names: BTreeMap<usize, String> = self.track_names().into_iter().collect();
        let mut rows: Vec<usize> = shown.iter().map(|e| e.track).collect();
        rows.sort_unstable();
        rows.dedup();
        let mut stages: Vec<&str> = Vec::new();
        for e in &shown {
            if !stages.contains(&stage(&e.name)) {
                stages.push(stage(&e.name));
            }
        }
        let (label_w, row_h, top) = (110.0, 22.0, 30.0);
        let plot_w = (width - label_w - 10.0).max(100.0);
        let legend_top = top + row_h * rows.len() as f64 + 28.0;
        let height = legend_top + 18.0 * stages.len().div_ceil(6) as f64 + 10.0;
        let x = |ns: u64| label_w + (ns.clamp(t0, t1) - t0) as f64 / (t1 - t0) as f64 * plot_w;
        let mut svg = String::new();
        let _ = writeln!(
            svg,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0}" height="{height:.0}" font-family="sans-serif" font-size="11">"#
        );
        let _ = writeln!(svg, r#"<rect width="100%" height="100%" fill="white"/>"#);
        let span_ms = (t1 - t0) as f64 / 1e6;
        let _ = writeln!(
            svg,
            r#"<text x="{label_w}" y="16" font-size="12">frames {}–{}: {span_ms:.1} ms</text>"#,
            frames.start,
            frames.end.saturating_sub(1)
        );
        for (r, track) in rows.iter().enumerate() {
            let y = top + row_h * r as f64;
            let name = names.get(track).map_or_else(|| format!("track {track}"), Clone::clone);
            let _ = writeln!(svg, r#"<text x="4" y="{:.1}">{}</text>"#, y + row_h * 0.65, escape(&name));
            let _ = writeln!(
                svg,
                r##"<rect x="{label_w}" y="{y:.1}" width="{plot_w:.1}" height="{:.1}" fill="#f4f4f4"/>"##,
                row_h - 4.0
            );
            for e in shown.iter().filter(|e| e.track == *track) {
                let colour =
                    PALETTE[stages.iter().position(|s| *s == stage(&e.name)).unwrap_or(0) % PALETTE.len()];
                let (a, b) = (x(e.start_ns), x(e.end_ns));
                let faded = if frames.contains(&e.frame) { "" } else { r#" fill-opacity="0.35""# };
                let _ = writeln!(
                    svg,
                    r#"<rect x="{a:.2}" y="{y:.1}" width="{:.2}" height="{:.1}" fill="{colour}"{faded}><title>{} (frame {}) {:.3} ms</title></rect>"#,
                    (b - a).max(0.5),
                    row_h - 4.0,
                    escape(&e.name),
                    e.frame,
                    (e.end_ns - e.start_ns) as f64 / 1e6
                );
            }
        }
        // A millisecond axis with about ten ticks.
        let axis_y = top + row_h * rows.len() as f64 + 4.0;
        let step = nice_step(span_ms / 10.0);
        let mut tick = 0.0;
        while tick <= span_ms + 1e-9 {
            let tx = label_w + tick / span_ms * plot_w;
            let _ = writeln!(
                svg,
                r##"<line x1="{tx:.1}" y1="{axis_y:.1}" x2="{tx:.1}" y2="{:.1}" stroke="#666"/><text x="{tx:.1}" y="{:.1}" text-anchor="middle">{tick}</text>"##,
                axis_y + 4.0,
                axis_y + 15.0
            );
            tick += step;
        }
        let _ = writeln!(
            svg,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="end">ms</text>"#,
            width - 4.0,
            axis_y + 15.0
        );
        for (i, s) in stages.iter().enumerate() {
            let (lx, ly) = (label_w + (i % 6) as f64 * 110.0, legend_top + 18.0 * (i / 6) as f64);
            let _ = writeln!(
                svg,
                r#"<rect x="{lx:.1}" y="{:.1}" width="10" height="10" fill="{}"/><text x="{:.1}" y="{ly:.1}">{}</text>"#,
                ly - 9.0,
                PALETTE[i % PALETTE.len()],
                lx + 14.0,
                escape(s)
            );
        }
        svg.push_str("</svg>\n");
        Some(svg)
    }
}

/// 1, 2 or 5 times a power of ten, at least `raw`.
fn nice_step(raw: f64) -> f64 {
    let power = 10f64.powf(raw.max(1e-6).log10().floor());
    [1.0, 2.0, 5.0, 10.0].into_iter().map(|m| m * power).find(|s| *s >= raw).unwrap_or(10.0 * power)
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::builder::Target;

    #[test]
    fn stages_drop_indices_and_prefixes() {
        assert_eq!(stage("left/resize/3"), "resize");
        assert_eq!(stage("select/0/2"), "select");
        assert_eq!(stage("track"), "track");
        assert_eq!(stage("gpu/detect"), "detect");
    }

    #[test]
    fn the_timeline_holds_the_chosen_frames_and_their_neighbours() {
        let p = Profiler::new(true);
        p.record_span("tracking", "track", Target::Cpu, 0, 0, 1_000_000);
        p.record_span("tracking", "track", Target::Cpu, 1, 1_000_000, 2_000_000);
        p.record_span("extract", "left/fast/0", Target::Cpu, 2, 1_500_000, 3_000_000);
        p.record_span("tracking", "track", Target::Cpu, 3, 5_000_000, 6_000_000);
        let svg = p.to_timeline_svg(1..2, 800.0).unwrap();
        // Frame 1 and the overlapping frame 2 (faded); frames 0 and 3 lie outside its time.
        assert_eq!(svg.matches("<title>").count(), 2);
        assert!(svg.contains("frame 2") && svg.contains("fill-opacity"));
        assert!(svg.contains(">fast<") && svg.contains(">track<"));
        assert!(p.to_timeline_svg(7..9, 800.0).is_none());
    }

    #[test]
    fn ticks_are_round() {
        assert_eq!(nice_step(0.7), 1.0);
        assert_eq!(nice_step(3.2), 5.0);
        assert!((nice_step(0.013) - 0.02).abs() < 1e-12);
    }
}
