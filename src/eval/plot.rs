//! `superpose eval --plot FILE`: the run as a picture a person reads first, an SVG of two
//! panels over the frames. Top: each published pose's ADD-S (mm; clipped at 0.3 d) coloured
//! by its truth (right green, off orange, wrong red; a pose of an absent part is a red mark
//! at the top), with the 0.1 d line. Bottom: the confidence of each published pose and the
//! ground truth's visible fraction (grey). Between them, a strip of ticks: losses (red) and
//! registrations (blue).

use std::fmt::Write;
use std::path::Path;

use super::calibration::Truth;
use super::{EvalError, Report};

const W: f64 = 1000.0;
const LEFT: f64 = 60.0;
const RIGHT: f64 = 20.0;
const PANEL: f64 = 160.0;
const TOP1: f64 = 50.0;
const TOP2: f64 = TOP1 + PANEL + 50.0;
const H: f64 = TOP2 + PANEL + 40.0;

const RIGHT_C: &str = "#2e9e44";
const OFF_C: &str = "#f0a020";
const WRONG_C: &str = "#d62728";
const REGISTER_C: &str = "#1f77b4";

/// The SVG of `report`'s frames.
pub fn svg(report: &Report) -> String {
    let frames = &report.per_frame;
    let n = frames.len().max(2);
    let x = |i: usize| LEFT + (W - LEFT - RIGHT) * i as f64 / (n - 1) as f64;
    let d_mm = report.diameter_mm.max(1e-6);
    let top_mm = 0.3 * d_mm;
    let y1 = |mm: f64| TOP1 + PANEL * (1.0 - (mm / top_mm).clamp(0.0, 1.0));
    let y2 = |v: f64| TOP2 + PANEL * (1.0 - v.clamp(0.0, 1.0));
    let mut s = String::with_capacity(64 * 1024);
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" viewBox="0 0 {W} {H}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(s, r#"<rect width="{W}" height="{H}" fill="white"/>"#);
    let _ = writeln!(
        s,
        r#"<text x="{LEFT}" y="20" font-size="14">{} frames ({} with the part visible, {} with a pose): ADD-S &lt; 0.1 d {:.1} %, wrong poses {}, losses {}, recoveries {}</text>"#,
        report.frames,
        report.frames_with_gt,
        report.frames_with_pose,
        report.adds_accuracy * 100.0,
        report.wrong_pose_frames,
        report.loss_events,
        report.recoveries
    );
    for (top, label) in [(TOP1, "ADD-S (mm)"), (TOP2, "confidence, visible fraction")] {
        let _ = writeln!(
            s,
            r##"<rect x="{LEFT}" y="{top}" width="{}" height="{PANEL}" fill="none" stroke="#888"/><text x="{LEFT}" y="{}">{label}</text>"##,
            W - LEFT - RIGHT,
            top - 6.0
        );
    }
    // Axis ticks.
    for (v, label) in [
        (0.0, "0".to_string()),
        (0.1 * d_mm, format!("{:.1} (0.1 d)", 0.1 * d_mm)),
        (0.2 * d_mm, format!("{:.1}", 0.2 * d_mm)),
        (top_mm, format!("{top_mm:.1}")),
    ] {
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}" text-anchor="end">{label}</text>"#,
            LEFT - 4.0,
            y1(v) + 4.0
        );
    }
    let _ = writeln!(
        s,
        r##"<line x1="{LEFT}" x2="{}" y1="{y}" y2="{y}" stroke="#2e9e44" stroke-dasharray="4 3"/>"##,
        W - RIGHT,
        y = y1(0.1 * d_mm)
    );
    for v in [0.0, 0.5, 1.0] {
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}" text-anchor="end">{v:.1}</text>"#,
            LEFT - 4.0,
            y2(v) + 4.0
        );
    }
    let _ = writeln!(
        s,
        r#"<text x="{}" y="{}" text-anchor="end">frame</text><text x="{LEFT}" y="{}">0</text><text x="{}" y="{}" text-anchor="end">{}</text>"#,
        W - RIGHT - 30.0,
        TOP2 + PANEL + 14.0,
        TOP2 + PANEL + 14.0,
        W - RIGHT,
        TOP2 + PANEL + 16.0,
        frames.len().saturating_sub(1)
    );
    // Events: losses in the strip's upper half, registrations in its lower half.
    let strip = TOP1 + PANEL + 8.0;
    let _ = writeln!(
        s,
        r##"<text x="{}" y="{}" text-anchor="end" fill="#666">events</text>"##,
        LEFT - 4.0,
        strip + 12.0
    );
    for (i, f) in frames.iter().enumerate() {
        let (colour, y0) = match f.event {
            "lost" => (WRONG_C, strip),
            "registered" | "enrolled" => (REGISTER_C, strip + 8.0),
            _ => continue,
        };
        let _ = writeln!(
            s,
            r#"<line x1="{x}" x2="{x}" y1="{y0}" y2="{}" stroke="{colour}" stroke-width="1.5"/>"#,
            y0 + 7.0,
            x = x(i)
        );
    }
    // Visible fraction and confidence.
    let polyline = |points: Vec<(f64, f64)>, style: &str| {
        let pts: Vec<String> = points
            .iter()
            .map(|(a, b)| format!("{a:.1},{b:.1}"))
            .collect();
        format!(
            r#"<polyline points="{}" fill="none" {style}/>"#,
            pts.join(" ")
        )
    };
    let visib: Vec<(f64, f64)> = frames
        .iter()
        .enumerate()
        .map(|(i, f)| (x(i), y2(f.visib_fract)))
        .collect();
    let _ = writeln!(s, "{}", polyline(visib, r##"stroke="#aaa""##));
    for (i, f) in frames.iter().enumerate() {
        if let Some(c) = f.score {
            let _ = writeln!(
                s,
                r##"<circle cx="{:.1}" cy="{:.1}" r="1.6" fill="#333"/>"##,
                x(i),
                y2(c)
            );
        }
        let colour = match f.truth {
            Some(Truth::Right) => RIGHT_C,
            Some(Truth::Off) => OFF_C,
            Some(Truth::Wrong) => WRONG_C,
            None => continue,
        };
        let y = f.adds_mm.map_or(TOP1 + 3.0, y1);
        let _ = writeln!(
            s,
            r#"<circle cx="{:.1}" cy="{y:.1}" r="2" fill="{colour}"/>"#,
            x(i)
        );
    }
    // Legend, under the lower panel.
    let mut lx = LEFT + 40.0;
    let ly = TOP2 + PANEL + 28.0;
    for (colour, label) in [
        (RIGHT_C, "right"),
        (OFF_C, "off (0.1–0.2 d)"),
        (WRONG_C, "wrong / lost"),
        (REGISTER_C, "registered"),
        ("#333", "confidence"),
        ("#aaa", "visible fraction"),
    ] {
        let _ = writeln!(
            s,
            r#"<circle cx="{lx}" cy="{}" r="4" fill="{colour}"/><text x="{}" y="{ly}">{label}</text>"#,
            ly - 4.0,
            lx + 8.0
        );
        lx += 24.0 + 7.0 * label.len() as f64;
    }
    s.push_str("</svg>\n");
    s
}

/// Writes [`svg`] to `path` (atomically).
pub fn write(report: &Report, path: &Path) -> Result<(), EvalError> {
    crate::atomic::write_atomic(path, svg(report).as_bytes())
        .map_err(|e| EvalError::Output(format!("--plot {}: {e}", path.display())))
}
