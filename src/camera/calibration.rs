//! Camera calibration files as integrators have them: ROS `camera_info` YAML
//! (`camera_calibration_parsers`: `image_width`, `camera_matrix.data`,
//! `distortion_coefficients.data`) and OpenCV `FileStorage` YAML (`%YAML:1.0`, `!!opencv-matrix`
//! nodes named `camera_matrix`/`cameraMatrix`/`K` and `distortion_coefficients`/`distCoeffs`/
//! `D`). Only what a pinhole camera with a Brown–Conrady lens needs is read; errors name the
//! file and the key.

use std::path::Path;

use crate::geometry::{Distortion, Intrinsics};

/// What a calibration file gives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Calibration {
    /// Intrinsics at the calibrated image size.
    pub intrinsics: Intrinsics,
    /// The lens.
    pub distortion: Distortion,
}

/// The text of top-level `key`'s value: the rest of its line and the lines indented under it.
fn block<'t>(text: &'t str, key: &str) -> Option<Vec<&'t str>> {
    let mut lines = text.lines();
    while let Some(line) = lines.next() {
        let Some(rest) = line.strip_prefix(key) else {
            continue;
        };
        let Some(rest) = rest.trim_start().strip_prefix(':') else {
            continue;
        };
        let mut out = vec![rest];
        for next in lines.by_ref() {
            if next.starts_with(' ') || next.starts_with('\t') || next.trim().is_empty() {
                out.push(next);
            } else {
                break;
            }
        }
        return Some(out);
    }
    None
}

/// The numbers of `data: [ ... ]` inside a block (the list may span lines).
fn data(lines: &[&str]) -> Option<Vec<f64>> {
    let joined = lines.join("\n");
    let start = joined.find("data")?;
    let after = &joined[start..];
    let open = after.find('[')?;
    let close = after.find(']')?;
    after[open + 1..close]
        .split(',')
        .map(|v| v.trim())
        .filter(|v| !v.is_empty())
        .map(|v| v.parse::<f64>().ok())
        .collect()
}

fn first_block<'t>(text: &'t str, keys: &[&str]) -> Option<Vec<&'t str>> {
    keys.iter().find_map(|k| block(text, k))
}

/// Reads `path` (ROS `camera_info` or OpenCV `FileStorage` YAML).
pub fn read(path: &Path) -> Result<Calibration, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    parse(&text).map_err(|e| format!("{}: {e}", path.display()))
}

/// Parses the text of a calibration file.
pub fn parse(text: &str) -> Result<Calibration, String> {
    let size = |key: &str| -> Result<u32, String> {
        let b = block(text, key).ok_or_else(|| format!("no {key}"))?;
        b[0].trim()
            .parse::<u32>()
            .ok()
            .filter(|v| (16..=8192).contains(v))
            .ok_or_else(|| {
                format!(
                    "{key}: {:?} is not a size of 16 to 8192 pixels",
                    b[0].trim()
                )
            })
    };
    let (w, h) = (size("image_width")?, size("image_height")?);
    let k_keys = ["camera_matrix", "cameraMatrix", "K"];
    let k = first_block(text, &k_keys)
        .ok_or_else(|| format!("no camera matrix ({})", k_keys.join(", ")))
        .and_then(|b| data(&b).ok_or_else(|| "camera_matrix: no data: [9 numbers]".into()))?;
    if k.len() != 9 || !k.iter().all(|v| v.is_finite()) || k[0] <= 0.0 || k[4] <= 0.0 {
        return Err(format!(
            "camera_matrix: data must be 9 finite numbers with positive fx and fy, got {k:?}"
        ));
    }
    let d_keys = ["distortion_coefficients", "distCoeffs", "D"];
    let distortion = match first_block(text, &d_keys) {
        None => Distortion::default(),
        Some(b) => {
            let c = data(&b)
                .ok_or_else(|| "distortion_coefficients: no data: [4 or 5 numbers]".to_string())?;
            // Eight-coefficient rational models keep their first five; the others are 0 for
            // the plumb-bob model.
            let c = if c.len() > 5 && c[5..].iter().all(|v| *v == 0.0) {
                &c[..5]
            } else {
                &c[..]
            };
            Distortion::from_slice(c).ok_or_else(|| {
                format!(
                    "distortion_coefficients: data must be 4 or 5 numbers (plumb_bob), got {c:?}"
                )
            })?
        }
    };
    if let Some(b) = block(text, "distortion_model") {
        let model = b[0].trim().trim_matches('"');
        if !matches!(model, "plumb_bob" | "rational_polynomial" | "") {
            return Err(format!(
                "distortion_model: {model:?} is not plumb_bob (Brown–Conrady)"
            ));
        }
    }
    Ok(Calibration {
        intrinsics: Intrinsics::new(k[0], k[4], k[2], k[5], w, h),
        distortion,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A ROS `camera_info` file as `camera_calibration` writes it.
    const ROS: &str = "image_width: 640
image_height: 480
camera_name: rgb_A00362903124106A
camera_matrix:
  rows: 3
  cols: 3
  data: [525.0, 0.0, 319.5, 0.0, 525.0, 239.5, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.2624, -0.9531, -0.0054, 0.0026, 1.1633]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [525, 0, 319.5, 0, 0, 525, 239.5, 0, 0, 0, 1, 0]
";

    /// An OpenCV `FileStorage` file (`calibrateCamera` sample's output): the list over lines.
    const OPENCV: &str = "%YAML:1.0
---
calibration_time: \"Mon 14 Dec 2026\"
image_width: 1280
image_height: 720
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 9.1234e+02, 0., 6.4011e+02, 0., 9.1102e+02,
       3.6077e+02, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ 1.2e-01, -2.4e-01, 1.0e-03, -5.0e-04, 9.0e-02 ]
";

    #[test]
    fn ros_and_opencv_files_read() {
        let c = parse(ROS).unwrap();
        assert_eq!(
            c.intrinsics,
            Intrinsics::new(525.0, 525.0, 319.5, 239.5, 640, 480)
        );
        assert_eq!(c.distortion.k3, 1.1633);
        let c = parse(OPENCV).unwrap();
        assert_eq!((c.intrinsics.width, c.intrinsics.fy), (1280, 911.02));
        assert_eq!(c.intrinsics.cy, 360.77);
        assert_eq!(c.distortion.p2, -5.0e-4);
    }

    #[test]
    fn bad_files_name_the_key() {
        for (from, to, key) in [
            ("image_width: 640", "image_width: wide", "image_width"),
            (
                "  data: [525.0, 0.0, 319.5, 0.0, 525.0, 239.5, 0.0, 0.0, 1.0]",
                "  data: [525.0]",
                "camera_matrix",
            ),
            (
                "distortion_model: plumb_bob",
                "distortion_model: equidistant",
                "distortion_model",
            ),
            (
                "  data: [0.2624, -0.9531, -0.0054, 0.0026, 1.1633]",
                "  data: [0.2624]",
                "distortion_coefficients",
            ),
            ("camera_matrix:", "camera_matrx:", "camera matrix"),
        ] {
            let text = ROS.replacen(from, to, 1);
            assert_ne!(text, ROS, "{from}");
            let e = parse(&text).unwrap_err();
            assert!(e.contains(key) && !e.contains('\n'), "{to}: {e}");
        }
        let e = read(Path::new("/nonexistent/rgb.yaml")).unwrap_err();
        assert!(e.contains("/nonexistent/rgb.yaml"), "{e}");
    }
}
