//! Configuration (DESIGN.md section 4): the TOML file → [`raw`] serde structs → a checked
//! [`Config`] with units in names and paths resolved against the file's folder.
//!
//! Unknown keys, wrong types, missing files and out-of-range values are errors that name the
//! file, the line and the key ([`ConfigError`]); a bad file never starts a half-working daemon.

pub mod raw;

use std::net::{IpAddr, SocketAddr};
use std::path::{Path, PathBuf};
use std::time::Duration;

use nalgebra::Vector3;
use thiserror::Error;

use crate::mesh::Units;
use crate::mesh::symmetry::SymmetrySpec;
use crate::plc::registers::WordOrder;
use raw::{RawConfig, RawSymmetry};

/// A configuration error: file, line (1-based, 0 when unknown) and key.
#[derive(Debug, Error, PartialEq)]
#[error("{file}:{line}: {key}: {reason}")]
pub struct ConfigError {
    /// The file.
    pub file: String,
    /// Line of the key.
    pub line: usize,
    /// Dotted key, e.g. `camera.fps`.
    pub key: String,
    /// What is wrong.
    pub reason: String,
}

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

/// A learned or classical stage.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    /// Weight-free default.
    Classical,
    /// ONNX Runtime.
    Onnx,
}

/// The learned matcher's model files.
#[derive(Clone, Debug, PartialEq)]
pub enum MatcherModels {
    /// A keypoint extractor (SuperPoint or ALIKED) and LightGlue.
    Separate {
        /// `matcher_extractor`.
        extractor: PathBuf,
        /// `matcher_lightglue`.
        lightglue: PathBuf,
    },
    /// The fused SuperPoint + LightGlue pipeline export (`matcher_fused`).
    Fused(PathBuf),
}

/// The checked configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    /// The file it came from.
    pub file: PathBuf,
    /// Camera.
    pub camera: CameraConfig,
    /// CAD file.
    pub mesh: PathBuf,
    /// Its units.
    pub units: Units,
    /// Its symmetry.
    pub symmetry: SymmetrySpec,
    /// The click, pixels.
    pub enroll_point: Option<(f64, f64)>,
    /// A user-made reference image.
    pub enroll_reference: Option<PathBuf>,
    /// Segmenter backend.
    pub segmenter: Backend,
    /// Matcher backend.
    pub matcher: Backend,
    /// Pose backend.
    pub pose: Backend,
    /// ONNX Runtime settings for the onnx backends.
    pub onnx: crate::onnx::RuntimeOptions,
    /// SAM2 encoder and decoder files (segmenter = "onnx").
    pub sam2: Option<(PathBuf, PathBuf)>,
    /// The learned matcher's files (matcher = "onnx").
    pub lightglue: Option<MatcherModels>,
    /// FoundationPose refiner and scorer files and the refiner batch limit (pose = "onnx").
    pub foundationpose: Option<(PathBuf, PathBuf, usize)>,
    /// τ, fraction of the diameter.
    pub tau: f64,
    /// σ of the Lorentzian, metres.
    pub sigma_m: f64,
    /// α.
    pub alpha: f64,
    /// t.
    pub memory: Duration,
    /// Search duty cycle while lost.
    pub search_duty: f64,
    /// Tracking quality threshold.
    pub loss_quality: f64,
    /// Modbus listen address.
    pub listen: SocketAddr,
    /// Unit id.
    pub unit_id: u8,
    /// 32-bit word order.
    pub word_order: WordOrder,
    /// Most clients.
    pub max_clients: usize,
    /// Idle timeout.
    pub idle_timeout: Duration,
    /// Addresses allowed to write.
    pub write_allow: Vec<IpAddr>,
    /// State folder.
    pub state_dir: PathBuf,
}

/// Reads and checks a configuration file.
pub fn load(path: &Path) -> Result<Config, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
        file: path.display().to_string(),
        line: 0,
        key: "-".into(),
        reason: e.to_string(),
    })?;
    parse(path, &text)
}

/// Line (1-based) of `key` inside `[section]` of `text`, 0 when not found.
/// The line of `key` in `[section]`; for a key that is missing, the section's header line
/// (0 when the section is missing too).
fn line_of(text: &str, section: &str, key: &str) -> usize {
    let found = key_line(text, section, key);
    if found == 0 && !key.is_empty() {
        return key_line(text, section, "");
    }
    found
}

fn key_line(text: &str, section: &str, key: &str) -> usize {
    let mut in_section = section.is_empty();
    for (i, line) in text.lines().enumerate() {
        let t = line.trim();
        if t.starts_with('[') {
            in_section = t.trim_matches(|c| c == '[' || c == ']').trim() == section;
            if key.is_empty() && in_section {
                return i + 1;
            }
            continue;
        }
        if in_section && !key.is_empty() {
            let name = t.split('=').next().unwrap_or("").trim();
            if name == key {
                return i + 1;
            }
        }
    }
    0
}

/// Checks a configuration given as text (`path` names it in errors and anchors relative paths).
pub fn parse(path: &Path, text: &str) -> Result<Config, ConfigError> {
    let file = path.display().to_string();
    let raw: RawConfig = toml::from_str(text).map_err(|e| {
        let line = e.span().map_or(0, |s| {
            text[..s.start.min(text.len())].matches('\n').count() + 1
        });
        let msg = e.message().replace('\n', " ");
        // serde names the unknown or mistyped key in its message; keep it first.
        let key = msg.split('`').nth(1).unwrap_or("-").to_string();
        ConfigError {
            file: file.clone(),
            line,
            key,
            reason: msg,
        }
    })?;
    let base = path.parent().unwrap_or(Path::new("."));
    let err = |section: &str, key: &str, reason: String| ConfigError {
        file: file.clone(),
        line: line_of(text, section, key),
        key: if section.is_empty() {
            key.to_string()
        } else {
            format!("{section}.{key}")
        },
        reason,
    };
    let resolve = |p: &Path| {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            base.join(p)
        }
    };
    let must_exist = |section: &str, key: &str, p: &Path| -> Result<PathBuf, ConfigError> {
        let full = resolve(p);
        if full.exists() {
            Ok(full)
        } else {
            Err(err(
                section,
                key,
                format!("{} does not exist", full.display()),
            ))
        }
    };
    let in_range =
        |section: &str, key: &str, v: f64, lo: f64, hi: f64| -> Result<f64, ConfigError> {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(v)
            } else {
                Err(err(section, key, format!("{v} is outside {lo}..={hi}")))
            }
        };

    // [camera]
    let c = &raw.camera;
    let source = match c.source.as_str() {
        "v4l2" => {
            let device = c.device.clone().ok_or_else(|| {
                err(
                    "camera",
                    "source",
                    "v4l2 needs `device` (the colour node)".into(),
                )
            })?;
            let depth_device = c.depth_device.clone().ok_or_else(|| {
                err(
                    "camera",
                    "source",
                    "v4l2 needs `depth_device` (the Z16 node)".into(),
                )
            })?;
            let format = c.format.clone().unwrap_or_else(|| "YUYV".into());
            if !["YUYV", "MJPG", "RGB3"].contains(&format.as_str()) {
                return Err(err(
                    "camera",
                    "format",
                    format!("{format:?} is not YUYV, MJPG or RGB3"),
                ));
            }
            let depth_scale_m = in_range(
                "camera",
                "depth_scale_m",
                c.depth_scale_m.unwrap_or(0.001),
                1e-6,
                0.1,
            )?;
            CameraSource::V4l2 {
                device,
                depth_device,
                format,
                depth_scale_m,
            }
        }
        "bop" | "sim" => {
            let dataset = c
                .dataset
                .as_ref()
                .ok_or_else(|| err("camera", "source", format!("{} needs `dataset`", c.source)))?;
            let dataset = must_exist("camera", "dataset", dataset)?;
            let scene_dir = crate::bop::Scene::path(&dataset, "test", c.scene.unwrap_or(1));
            if !scene_dir.join("scene_camera.json").exists() {
                return Err(err(
                    "camera",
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
        other => {
            return Err(err(
                "camera",
                "source",
                format!("{other:?} is not v4l2, bop or sim"),
            ));
        }
    };
    let size = match (c.width, c.height) {
        (Some(w), Some(h)) if (16..=8192).contains(&w) && (16..=8192).contains(&h) => Some((w, h)),
        (None, None) => None,
        _ => {
            return Err(err(
                "camera",
                "width",
                "width and height go together, 16..=8192".into(),
            ));
        }
    };
    let fps = in_range("camera", "fps", c.fps.unwrap_or(30.0), 1.0, 240.0)?;
    if matches!(source, CameraSource::V4l2 { .. }) && c.intrinsics.is_none() {
        // V4L2 reports no calibration, and a guessed focal length gives a wrong pose.
        return Err(err(
            "camera",
            "intrinsics",
            "v4l2 needs intrinsics = [fx, fy, cx, cy] of the colour image (from the camera's calibration, e.g. `rs-enumerate-devices -c`)".into(),
        ));
    }
    if let Some(k) = c.intrinsics
        && !(k.iter().all(|v| v.is_finite()) && k[0] > 0.0 && k[1] > 0.0)
    {
        return Err(err(
            "camera",
            "intrinsics",
            "needs [fx, fy, cx, cy] with positive focal lengths".into(),
        ));
    }
    let stale_ms = in_range(
        "camera",
        "stale_ms",
        c.stale_ms.unwrap_or(500) as f64,
        50.0,
        60_000.0,
    )?;
    let camera = CameraConfig {
        source,
        size,
        fps,
        intrinsics: c.intrinsics,
        stale: Duration::from_millis(stale_ms as u64),
    };

    // [object]
    let mesh = must_exist("object", "mesh", &raw.object.mesh)?;
    let units = match raw.object.units.as_deref() {
        None => Units::Auto,
        Some(u) => u.parse().map_err(|e: String| err("object", "units", e))?,
    };
    let axis = |a: [f64; 3]| -> Result<Vector3<f64>, ConfigError> {
        Vector3::from(a)
            .try_normalize(1e-9)
            .ok_or_else(|| err("object", "symmetry", "axis must not be zero".into()))
    };
    let symmetry = match &raw.object.symmetry {
        None => SymmetrySpec::Auto,
        Some(RawSymmetry::Name(n)) if n == "none" => SymmetrySpec::None,
        Some(RawSymmetry::Name(n)) if n == "auto" => SymmetrySpec::Auto,
        Some(RawSymmetry::Name(n)) => {
            return Err(err(
                "object",
                "symmetry",
                format!(
                    "{n:?} is not none, auto, {{ discrete = N, axis = [..] }} or {{ continuous = true, axis = [..] }}"
                ),
            ));
        }
        Some(RawSymmetry::Discrete { discrete, axis: a }) => {
            if !(2..=360).contains(discrete) {
                return Err(err(
                    "object",
                    "symmetry",
                    format!("discrete = {discrete} is outside 2..=360"),
                ));
            }
            SymmetrySpec::Discrete {
                order: *discrete,
                axis: axis(*a)?,
            }
        }
        Some(RawSymmetry::Continuous {
            continuous,
            axis: a,
        }) => {
            if !continuous {
                return Err(err(
                    "object",
                    "symmetry",
                    "continuous = false: use \"none\"".into(),
                ));
            }
            SymmetrySpec::Continuous { axis: axis(*a)? }
        }
    };

    // [enroll]
    let enroll_point = match raw.enroll.point {
        Some([x, y]) => {
            if let Some((w, h)) = size
                && !(x >= 0.0 && y >= 0.0 && x < w as f64 && y < h as f64)
            {
                return Err(err(
                    "enroll",
                    "point",
                    format!("({x}, {y}) is outside the {w}×{h} image"),
                ));
            }
            if !(x.is_finite() && y.is_finite() && x >= 0.0 && y >= 0.0) {
                return Err(err(
                    "enroll",
                    "point",
                    "needs two non-negative pixel coordinates".into(),
                ));
            }
            Some((x, y))
        }
        None => None,
    };
    let enroll_reference = raw
        .enroll
        .reference
        .as_ref()
        .map(|p| must_exist("enroll", "reference", p))
        .transpose()?;

    // [pipeline]
    let p = &raw.pipeline;
    let backend = |key: &str, v: &Option<String>| -> Result<Backend, ConfigError> {
        match v.as_deref() {
            None | Some("classical") => Ok(Backend::Classical),
            Some("onnx") => Ok(Backend::Onnx),
            Some(other) => Err(err(
                "pipeline",
                key,
                format!("{other:?} is not classical or onnx"),
            )),
        }
    };
    let (segmenter, matcher, pose) = (
        backend("segmenter", &p.segmenter)?,
        backend("matcher", &p.matcher)?,
        backend("pose", &p.pose)?,
    );
    let provider: crate::onnx::Provider = p
        .execution_provider
        .as_deref()
        .unwrap_or("cpu")
        .parse()
        .map_err(|e| err("pipeline", "execution_provider", e))?;
    let fallback_to_cpu = match p.provider_fallback.as_deref() {
        None | Some("warn") => true,
        Some("fail") => false,
        Some(other) => {
            return Err(err(
                "pipeline",
                "provider_fallback",
                format!("{other:?} is not warn or fail"),
            ));
        }
    };
    let onnx = crate::onnx::RuntimeOptions {
        library: p
            .onnxruntime
            .as_ref()
            .map(|l| must_exist("pipeline", "onnxruntime", l))
            .transpose()?,
        provider,
        fallback_to_cpu,
        threads: p.onnx_threads.unwrap_or(0),
    };
    // The model files an onnx stage needs: both keys present, both files there.
    let models = |backend: Backend,
                  stage: &str,
                  what: &str,
                  keys: [(&str, &Option<PathBuf>); 2]|
     -> Result<Option<(PathBuf, PathBuf)>, ConfigError> {
        if backend != Backend::Onnx {
            return Ok(None);
        }
        let need = |(key, v): (&str, &Option<PathBuf>)| {
            let v = v.as_ref().ok_or_else(|| {
                err(
                    "pipeline",
                    key,
                    format!("{stage} = \"onnx\" needs the {what} files"),
                )
            })?;
            must_exist("pipeline", key, v)
        };
        Ok(Some((need(keys[0])?, need(keys[1])?)))
    };
    let sam2 = models(
        segmenter,
        "segmenter",
        "SAM2 encoder and decoder",
        [
            ("sam2_encoder", &p.sam2_encoder),
            ("sam2_decoder", &p.sam2_decoder),
        ],
    )?;
    // The learned matcher: the fused pipeline export alone, or extractor + LightGlue.
    let lightglue = match (&p.matcher_fused, matcher) {
        (Some(f), Backend::Onnx) => {
            if p.matcher_extractor.is_some() || p.matcher_lightglue.is_some() {
                return Err(err(
                    "pipeline",
                    "matcher_fused",
                    "give matcher_fused or matcher_extractor + matcher_lightglue, not both".into(),
                ));
            }
            Some(MatcherModels::Fused(must_exist(
                "pipeline",
                "matcher_fused",
                f,
            )?))
        }
        _ => models(
            matcher,
            "matcher",
            "keypoint extractor and LightGlue (or matcher_fused)",
            [
                ("matcher_extractor", &p.matcher_extractor),
                ("matcher_lightglue", &p.matcher_lightglue),
            ],
        )?
        .map(|(extractor, lightglue)| MatcherModels::Separate {
            extractor,
            lightglue,
        }),
    };
    let fp_batch = in_range(
        "pipeline",
        "fp_max_batch",
        p.fp_max_batch.unwrap_or(64) as f64,
        1.0,
        4096.0,
    )? as usize;
    let foundationpose = models(
        pose,
        "pose",
        "FoundationPose refiner and scorer",
        [("fp_refiner", &p.fp_refiner), ("fp_scorer", &p.fp_scorer)],
    )?
    .map(|(r, s)| (r, s, fp_batch));
    let tau = in_range("pipeline", "tau", p.tau.unwrap_or(0.2), 0.01, 2.0)?;
    let sigma_m = in_range("pipeline", "sigma_m", p.sigma_m.unwrap_or(0.01), 1e-4, 1.0)?;
    let alpha = in_range("pipeline", "alpha", p.alpha.unwrap_or(0.6), 0.05, 1.0)?;
    let memory_s = in_range(
        "pipeline",
        "memory_s",
        p.memory_s.unwrap_or(10.0),
        0.0,
        3600.0,
    )?;
    let search_duty = in_range(
        "pipeline",
        "search_duty",
        p.search_duty.unwrap_or(0.25),
        0.01,
        1.0,
    )?;
    let loss_quality = in_range(
        "pipeline",
        "loss_quality",
        p.loss_quality.unwrap_or(0.35),
        0.0,
        1.0,
    )?;

    // [modbus]
    let m = &raw.modbus;
    let listen_text = m.listen.clone().unwrap_or_else(|| "0.0.0.0:502".into());
    let listen: SocketAddr = listen_text.parse().map_err(|_| {
        err(
            "modbus",
            "listen",
            format!("{listen_text:?} is not ADDR:PORT"),
        )
    })?;
    let word_order = match m.word_order.as_deref() {
        None | Some("big") => WordOrder::Big,
        Some("little") => WordOrder::Little,
        Some(o) => {
            return Err(err(
                "modbus",
                "word_order",
                format!("{o:?} is not big or little"),
            ));
        }
    };
    let max_clients = in_range(
        "modbus",
        "max_clients",
        m.max_clients.unwrap_or(8) as f64,
        1.0,
        256.0,
    )? as usize;
    let idle = in_range(
        "modbus",
        "idle_timeout_s",
        m.idle_timeout_s.unwrap_or(60.0),
        0.5,
        86_400.0,
    )?;
    let write_allow = m
        .write_allow
        .clone()
        .unwrap_or_else(|| vec!["127.0.0.1".into()])
        .iter()
        .map(|a| {
            a.parse::<IpAddr>().map_err(|_| {
                err(
                    "modbus",
                    "write_allow",
                    format!("{a:?} is not an IP address"),
                )
            })
        })
        .collect::<Result<Vec<_>, _>>()?;

    let state_dir = raw
        .state
        .dir
        .as_ref()
        .map_or_else(|| PathBuf::from("/var/lib/superpose"), |d| resolve(d));
    Ok(Config {
        file: path.to_path_buf(),
        camera,
        mesh,
        units,
        symmetry,
        enroll_point,
        enroll_reference,
        segmenter,
        matcher,
        pose,
        onnx,
        sam2,
        lightglue,
        foundationpose,
        tau,
        sigma_m,
        alpha,
        memory: Duration::from_secs_f64(memory_s),
        search_duty,
        loss_quality,
        listen,
        unit_id: m.unit_id.unwrap_or(1),
        word_order,
        max_clients,
        idle_timeout: Duration::from_secs_f64(idle),
        write_allow,
        state_dir,
    })
}
