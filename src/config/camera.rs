//! `[camera]`: where frames come from.

use std::path::PathBuf;
use std::time::Duration;

use super::ConfigError;
use super::check::Checker;
use super::raw::RawCamera;

/// Where frames come from.
#[derive(Clone, Debug, PartialEq)]
pub enum CameraSource {
    /// A V4L2 RGB-D camera (RealSense D4xx, Kinect) as colour and Z16 depth nodes.
    V4l2 {
        /// Colour node.
        device: String,
        /// Depth node.
        depth_device: String,
        /// Colour FourCC.
        format: String,
        /// Metres per Z16 unit.
        depth_scale_m: f64,
    },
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
    let source = match c.source.as_str() {
        "v4l2" => v4l2(ck, c)?,
        "bop" | "sim" => {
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
    let size = match (c.width, c.height) {
        (Some(w), Some(h)) if (16..=8192).contains(&w) && (16..=8192).contains(&h) => Some((w, h)),
        (None, None) => None,
        _ => return Err(ck.err(S, "width", "width and height go together, 16..=8192")),
    };
    let fps = ck.in_range(S, "fps", c.fps.unwrap_or(30.0), 1.0, 240.0)?;
    if matches!(source, CameraSource::V4l2 { .. }) && c.intrinsics.is_none() {
        // V4L2 reports no calibration, and a guessed focal length gives a wrong pose.
        return Err(ck.err(
            S,
            "intrinsics",
            "v4l2 needs intrinsics = [fx, fy, cx, cy] of the colour image (from the camera's calibration, e.g. `rs-enumerate-devices -c`)",
        ));
    }
    if let Some(k) = c.intrinsics
        && !(k.iter().all(|v| v.is_finite()) && k[0] > 0.0 && k[1] > 0.0)
    {
        return Err(ck.err(
            S,
            "intrinsics",
            "needs [fx, fy, cx, cy] with positive focal lengths",
        ));
    }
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
        intrinsics: c.intrinsics,
        stale: Duration::from_millis(stale_ms as u64),
    })
}

fn v4l2(ck: &Checker, c: &RawCamera) -> Result<CameraSource, ConfigError> {
    let device = c
        .device
        .clone()
        .ok_or_else(|| ck.err(S, "source", "v4l2 needs `device` (the colour node)"))?;
    let depth_device = c
        .depth_device
        .clone()
        .ok_or_else(|| ck.err(S, "source", "v4l2 needs `depth_device` (the Z16 node)"))?;
    let format = ck
        .choice(S, "format", c.format.as_deref(), &["YUYV", "MJPG", "RGB3"])?
        .to_string();
    let depth_scale_m = ck.in_range(
        S,
        "depth_scale_m",
        c.depth_scale_m.unwrap_or(0.001),
        1e-6,
        0.1,
    )?;
    Ok(CameraSource::V4l2 {
        device,
        depth_device,
        format,
        depth_scale_m,
    })
}
