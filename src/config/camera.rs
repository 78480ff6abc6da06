//! `[camera]`: where frames come from.

use std::path::PathBuf;
use std::time::Duration;

use super::ConfigError;
use super::check::Checker;
use super::raw::{RawCamera, RawDepthSensor};
use crate::camera::register::Sensor;
use crate::camera::v4l2::{COLOR_FORMATS, DEPTH_FORMATS, Declared, DepthEncoding, Settings};
use crate::geometry::{Distortion, Intrinsics};

/// Where frames come from.
#[derive(Clone, Debug, PartialEq)]
pub enum CameraSource {
    /// A V4L2 RGB-D camera (RealSense D4xx, Orbbec, Kinect v1) as colour and depth nodes.
    V4l2(Box<crate::camera::v4l2::Settings>),
    /// A BOP scene replayed (or an hw_sim scene, `sim`).
    Replay {
        /// Scene folder.
        scene_dir: PathBuf,
        /// At the recorded 30 fps.
        realtime: bool,
        /// Loop at the end.
        looping: bool,
        /// Whether it is a simulator scene.
        simulated: bool,
    },
}

/// `[camera]`, checked.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraConfig {
    /// The source.
    pub source: CameraSource,
    /// Requested size (`None`: the device's or the dataset's).
    pub size: Option<(u32, u32)>,
    /// Requested rate.
    pub fps: f64,
    /// Intrinsics override `[fx, fy, cx, cy]`.
    pub intrinsics: Option<[f64; 4]>,
    /// Stale after this long without a frame.
    pub stale: Duration,
}

const S: &str = "camera";

pub(super) fn check(ck: &Checker, c: &RawCamera) -> Result<CameraConfig, ConfigError> {
    let mut size = image_size(ck, S, c.width, c.height)?;
    let mut intrinsics = match c.intrinsics {
        Some(k) => Some(pinhole(ck, S, k)?),
        None => None,
    };
    let mut color_lens = lens(ck, S, &c.distortion)?;
    if let Some(file) = &c.calibration {
        let cal = calibration_file(ck, S, file, (c.intrinsics, &c.distortion), size)?;
        let k = cal.intrinsics;
        size = Some((k.width, k.height));
        intrinsics = Some([k.fx, k.fy, k.cx, k.cy]);
        color_lens = cal.distortion;
    }
    let source = match c.source.as_str() {
        "v4l2" => v4l2(ck, c, size, intrinsics, color_lens)?,
        "bop" | "sim" => {
            for (key, there) in [
                ("depth_edge_px", c.depth_edge_px.is_some()),
                ("depth_sigma_per_m2", c.depth_sigma_per_m2.is_some()),
            ] {
                if there {
                    return Err(ck.err(
                        S,
                        key,
                        "is for a v4l2 camera: a BOP scene declares its own in scene_camera.json",
                    ));
                }
            }
            let dataset = c
                .dataset
                .as_ref()
                .ok_or_else(|| ck.err(S, "source", format!("{} needs `dataset`", c.source)))?;
            let dataset = ck.existing(S, "dataset", dataset)?;
            let scene_dir = crate::bop::Scene::path(&dataset, "test", c.scene.unwrap_or(1));
            if !scene_dir.join("scene_camera.json").exists() {
                return Err(ck.err(
                    S,
                    "scene",
                    format!("{} has no scene_camera.json", scene_dir.display()),
                ));
            }
            CameraSource::Replay {
                scene_dir,
                realtime: c.realtime.unwrap_or(true),
                looping: c.looping.unwrap_or(c.source == "sim"),
                simulated: c.source == "sim",
            }
        }
        other => return Err(ck.err(S, "source", format!("{other:?} is not v4l2, bop or sim"))),
    };
    let fps = ck.in_range(S, "fps", c.fps.unwrap_or(30.0), 1.0, 240.0)?;
    let stale_ms = ck.in_range(
        S,
        "stale_ms",
        c.stale_ms.unwrap_or(500) as f64,
        50.0,
        60_000.0,
    )?;
    Ok(CameraConfig {
        source,
        size,
        fps,
        intrinsics,
        stale: Duration::from_millis(stale_ms as u64),
    })
}

/// `section.width` and `height`: both or neither, 16 to 8192 pixels.
fn image_size(
    ck: &Checker,
    section: &str,
    width: Option<u32>,
    height: Option<u32>,
) -> Result<Option<(u32, u32)>, ConfigError> {
    match (width, height) {
        (Some(w), Some(h)) if (16..=8192).contains(&w) && (16..=8192).contains(&h) => {
            Ok(Some((w, h)))
        }
        (None, None) => Ok(None),
        _ => Err(ck.err(section, "width", "width and height go together, 16..=8192")),
    }
}

/// `[fx, fy, cx, cy]` with finite values and positive focal lengths.
fn pinhole(ck: &Checker, section: &str, k: [f64; 4]) -> Result<[f64; 4], ConfigError> {
    if k.iter().all(|v| v.is_finite()) && k[0] > 0.0 && k[1] > 0.0 {
        Ok(k)
    } else {
        Err(ck.err(
            section,
            "intrinsics",
            "needs [fx, fy, cx, cy] with positive focal lengths",
        ))
    }
}

fn lens(ck: &Checker, section: &str, d: &Option<Vec<f64>>) -> Result<Distortion, ConfigError> {
    match d {
        None => Ok(Distortion::default()),
        Some(c) => Distortion::from_slice(c).ok_or_else(|| {
            ck.err(
                section,
                "distortion",
                "must be [k1, k2, p1, p2] or [k1, k2, p1, p2, k3] of finite numbers",
            )
        }),
    }
}

/// `section.calibration`, read, when the section does not also give what it gives (`given`:
/// its intrinsics and distortion) and its size agrees with the section's (`size`).
fn calibration_file(
    ck: &Checker,
    section: &str,
    file: &std::path::Path,
    given: (Option<[f64; 4]>, &Option<Vec<f64>>),
    size: Option<(u32, u32)>,
) -> Result<crate::camera::calibration::Calibration, ConfigError> {
    for (key, there) in [
        ("intrinsics", given.0.is_some()),
        ("distortion", given.1.is_some()),
    ] {
        if there {
            return Err(ck.err(
                section,
                key,
                "the calibration file gives it: one or the other",
            ));
        }
    }
    let path = ck.existing(section, "calibration", file)?;
    let cal =
        crate::camera::calibration::read(&path).map_err(|e| ck.err(section, "calibration", e))?;
    let k = cal.intrinsics;
    if let Some((w, h)) = size
        && (w, h) != (k.width, k.height)
    {
        return Err(ck.err(
            section,
            "calibration",
            format!(
                "{} is calibrated at {}×{}, the section asks for {w}×{h}",
                path.display(),
                k.width,
                k.height
            ),
        ));
    }
    Ok(cal)
}

fn v4l2(
    ck: &Checker,
    c: &RawCamera,
    size: Option<(u32, u32)>,
    intrinsics: Option<[f64; 4]>,
    color_lens: Distortion,
) -> Result<CameraSource, ConfigError> {
    let device = c
        .device
        .clone()
        .ok_or_else(|| ck.err(S, "source", "v4l2 needs `device` (the colour node)"))?;
    let depth_device = c
        .depth_device
        .clone()
        .ok_or_else(|| ck.err(S, "source", "v4l2 needs `depth_device` (the depth node)"))?;
    let format = ck
        .choice(S, "format", c.format.as_deref(), &COLOR_FORMATS)?
        .to_string();
    let depth_format = ck
        .choice(S, "depth_format", c.depth_format.as_deref(), &DEPTH_FORMATS)?
        .to_string();
    let depth_encoding = match ck.choice(
        S,
        "depth_encoding",
        c.depth_encoding.as_deref(),
        &["depth", "kinect_disparity"],
    )? {
        "kinect_disparity" => {
            let model = if depth_format == "Y10B" {
                DepthEncoding::KINECT_10BIT
            } else {
                DepthEncoding::KINECT_11BIT
            };
            match (model, c.kinect_disparity) {
                (_, Some([a, b])) if !(a.is_finite() && b.is_finite() && a != 0.0) => {
                    return Err(ck.err(S, "kinect_disparity", "must be [a, b], finite, a not 0"));
                }
                (DepthEncoding::KinectDisparity { invalid, .. }, Some([a, b])) => {
                    DepthEncoding::KinectDisparity { a, b, invalid }
                }
                (m, _) => m,
            }
        }
        _ => {
            if c.kinect_disparity.is_some() {
                return Err(ck.err(
                    S,
                    "kinect_disparity",
                    "needs depth_encoding = \"kinect_disparity\"",
                ));
            }
            DepthEncoding::Depth {
                scale_m: ck.in_range(
                    S,
                    "depth_scale_m",
                    c.depth_scale_m.unwrap_or(0.001),
                    1e-6,
                    0.1,
                )?,
            }
        }
    };
    // V4L2 reports no calibration, and a guessed focal length gives a wrong pose.
    let k = intrinsics.ok_or_else(|| {
        ck.err(
            S,
            "intrinsics",
            "v4l2 needs intrinsics = [fx, fy, cx, cy] of the colour image (from the camera's calibration, e.g. `rs-enumerate-devices -c`)",
        )
    })?;
    let depth_sensor = match &c.depth_sensor {
        None => None,
        Some(d) => {
            if size.is_none() {
                return Err(ck.err(
                    S,
                    "width",
                    "[camera.depth_sensor] needs the colour size: width and height",
                ));
            }
            Some(depth_sensor(ck, d)?)
        }
    };
    let optional = |key: &str, v: Option<f64>, max: f64| match v {
        Some(v) => ck.in_range(S, key, v, 0.0, max).map(|v| Some(v as f32)),
        None => Ok(None),
    };
    let declared = Declared {
        depth_edge_px: optional("depth_edge_px", c.depth_edge_px, 16.0)?,
        depth_sigma_per_m2: optional("depth_sigma_per_m2", c.depth_sigma_per_m2, 0.05)?,
    };
    let (w, h) = size.unwrap_or((640, 480));
    Ok(CameraSource::V4l2(Box::new(Settings {
        device,
        depth_device,
        format,
        depth_format,
        depth_encoding,
        color: Sensor {
            intrinsics: Intrinsics::new(k[0], k[1], k[2], k[3], w, h),
            distortion: color_lens,
        },
        size,
        depth_sensor,
        declared,
    })))
}

fn depth_sensor(
    ck: &Checker,
    d: &RawDepthSensor,
) -> Result<(Sensor, nalgebra::Isometry3<f64>), ConfigError> {
    const D: &str = "camera.depth_sensor";
    let size = image_size(ck, D, d.width, d.height)?;
    let sensor = match &d.calibration {
        Some(file) => {
            let cal = calibration_file(ck, D, file, (d.intrinsics, &d.distortion), size)?;
            Sensor {
                intrinsics: cal.intrinsics,
                distortion: cal.distortion,
            }
        }
        None => {
            let k = d.intrinsics.ok_or_else(|| {
                ck.err(D, "intrinsics", "needs intrinsics (or a calibration file)")
            })?;
            let k = pinhole(ck, D, k)?;
            let (w, h) = size.ok_or_else(|| {
                ck.err(D, "width", "needs width and height (or a calibration file)")
            })?;
            Sensor {
                intrinsics: Intrinsics::new(k[0], k[1], k[2], k[3], w, h),
                distortion: lens(ck, D, &d.distortion)?,
            }
        }
    };
    let position = ck.finite(D, "position_mm", d.position_mm)? * 1e-3;
    let rotation = match d.rotation_wxyz {
        None => nalgebra::UnitQuaternion::identity(),
        Some(q) => {
            let q = nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]);
            let unit = (q.norm() - 1.0).abs() < 1e-3;
            if !unit {
                return Err(ck.err(D, "rotation_wxyz", "must be a unit quaternion [w, x, y, z]"));
            }
            nalgebra::UnitQuaternion::from_quaternion(q)
        }
    };
    Ok((
        sensor,
        nalgebra::Isometry3::from_parts(position.into(), rotation),
    ))
}
