//! The serde mirror of the TOML file, one to one, before any check.

use std::path::PathBuf;

use serde::Deserialize;

/// The whole file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawConfig {
    /// `[camera]`.
    pub camera: RawCamera,
    /// `[object]` (the one part; absent with `[[part]]`).
    pub object: Option<RawObject>,
    /// `[enroll]`.
    #[serde(default)]
    pub enroll: RawEnroll,
    /// `[pipeline]`.
    #[serde(default)]
    pub pipeline: RawPipeline,
    /// `[modbus]`.
    #[serde(default)]
    pub modbus: RawModbus,
    /// `[state]`.
    #[serde(default)]
    pub state: RawState,
    /// `[web]`.
    #[serde(default)]
    pub web: RawWeb,
    /// `[mqtt]`, if results go to a broker.
    pub mqtt: Option<RawMqtt>,
    /// `[opcua]`, if an OPC UA server runs.
    pub opcua: Option<RawOpcua>,
    /// `[robot]`, if the poses are wanted in a robot's frame.
    pub robot: Option<RawRobot>,
    /// `[[pick]]`: grasps on the part (needs `[robot]`).
    #[serde(default)]
    pub pick: Vec<RawPick>,
    /// `[trigger]`.
    #[serde(default)]
    pub trigger: RawTrigger,
    /// `[[part]]`: recipes, several parts switched by the PLC (instead of `[object]`,
    /// `[enroll]` and `[[pick]]`).
    #[serde(default)]
    pub part: Vec<RawPart>,
}

/// One `[[part]]`: a recipe.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawPart {
    /// Its name: the folder of its stored reference inside `[state] dir`.
    pub name: String,
    /// `[part.object]`.
    pub object: RawObject,
    /// `[part.enroll]`.
    #[serde(default)]
    pub enroll: RawEnroll,
    /// `[[part.pick]]`.
    #[serde(default)]
    pub pick: Vec<RawPick>,
}

/// `[trigger]`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTrigger {
    /// `continuous` or `trigger`.
    pub mode: Option<String>,
    /// Most parts one trigger finds.
    pub max_instances: Option<u32>,
    /// The point the parts given first are nearest, camera frame, mm.
    pub near_mm: Option<[f64; 3]>,
    /// Beyond this from `near_mm` a part's pickability counts half, mm.
    pub near_radius_mm: Option<f64>,
}

/// One `[[pick]]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawPick {
    /// The grasp point in the CAD frame, mm.
    pub position_mm: [f64; 3],
    /// The tool's orientation there, CAD frame, in `[robot] convention`.
    pub rotation: Vec<f64>,
    /// Approach distance back along the tool axis, mm.
    pub approach_mm: Option<f64>,
}

/// `[robot]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRobot {
    /// `quaternion`, `kuka_abc`, `fanuc_wpr`, `ur_rotvec` or `zyx_deg`.
    pub convention: String,
    /// `eye_to_hand` (the camera fixed; default) or `eye_in_hand` (on the flange).
    pub mount: Option<String>,
    /// The camera's origin in the base frame (eye-in-hand: in the flange), mm (none:
    /// calibrated through the PLC).
    pub camera_position_mm: Option<[f64; 3]>,
    /// The camera's rotation in the base frame (eye-in-hand: in the flange), in `convention`.
    pub camera_rotation: Option<Vec<f64>>,
    /// The tool axis the robot prefers for picking, base frame.
    pub tool_direction: Option<[f64; 3]>,
    /// Most tilt of the tool axis from `tool_direction` for a reachable pick, degrees.
    pub max_tilt_deg: Option<f64>,
}

/// `[camera]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawCamera {
    /// `v4l2`, `bop` or `sim`.
    pub source: String,
    /// V4L2 colour node, e.g. `/dev/video4`.
    pub device: Option<String>,
    /// V4L2 depth node.
    pub depth_device: Option<String>,
    /// Colour format: `YUYV`, `MJPG`, `RGB3` or 8-bit Bayer (`GRBG`, `RGGB`, `GBRG`, `BA81`).
    pub format: Option<String>,
    /// Depth format: `Z16`, `Y16` or `Y10B`.
    pub depth_format: Option<String>,
    /// `depth` (samples × `depth_scale_m`) or `kinect_disparity`.
    pub depth_encoding: Option<String>,
    /// A Kinect's disparity model `[a, b]`: z = 1 / (a · d + b) m.
    pub kinect_disparity: Option<[f64; 2]>,
    /// The colour lens, `[k1, k2, p1, p2(, k3)]`.
    pub distortion: Option<Vec<f64>>,
    /// The depth sensor, when the camera does not register depth to colour itself.
    pub depth_sensor: Option<RawDepthSensor>,
    /// The colour sensor's calibration file (ROS `camera_info` or OpenCV YAML), instead of
    /// `intrinsics` and `distortion`.
    pub calibration: Option<PathBuf>,
    /// Width, pixels.
    pub width: Option<u32>,
    /// Height, pixels.
    pub height: Option<u32>,
    /// Frame rate.
    pub fps: Option<f64>,
    /// `[fx, fy, cx, cy]` when the device does not report them.
    pub intrinsics: Option<[f64; 4]>,
    /// Metres per Z16 unit (0.001 for millimetres).
    pub depth_scale_m: Option<f64>,
    /// How far the depth's outlines may lie from the colour's, colour pixels (V4L2; default
    /// from the registration, 0 for depth the camera registers itself).
    pub depth_edge_px: Option<f64>,
    /// The depth's noise, σ in metres at 1 m growing with z² (V4L2; default: what the
    /// encoding's steps bring, 0 for Z16 millimetres).
    pub depth_sigma_per_m2: Option<f64>,
    /// No frame for this long: the camera is stale (ms).
    pub stale_ms: Option<u64>,
    /// BOP dataset folder (`bop` and `sim` sources).
    pub dataset: Option<PathBuf>,
    /// Scene id in the dataset.
    pub scene: Option<u32>,
    /// Replay at the recorded rate (true) or as fast as possible.
    pub realtime: Option<bool>,
    /// Start again at the end.
    #[serde(rename = "loop")]
    pub looping: Option<bool>,
}

/// `[camera.depth_sensor]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawDepthSensor {
    /// The depth sensor's calibration file, instead of the next four keys.
    pub calibration: Option<PathBuf>,
    /// `[fx, fy, cx, cy]` of the depth image.
    pub intrinsics: Option<[f64; 4]>,
    /// Width of the depth image, pixels.
    pub width: Option<u32>,
    /// Height of the depth image, pixels.
    pub height: Option<u32>,
    /// The depth lens, `[k1, k2, p1, p2(, k3)]`.
    pub distortion: Option<Vec<f64>>,
    /// The depth sensor's origin in the colour sensor's frame, mm.
    pub position_mm: [f64; 3],
    /// Its rotation in the colour sensor's frame, a unit quaternion `[w, x, y, z]`.
    pub rotation_wxyz: Option<[f64; 4]>,
}

/// `[object]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawObject {
    /// CAD file.
    pub mesh: PathBuf,
    /// `mm`, `m` or `auto`.
    pub units: Option<String>,
    /// `"none"`, `"auto"`, `{ discrete = N, axis = [x, y, z] }` or
    /// `{ continuous = true, axis = [x, y, z] }`.
    pub symmetry: Option<RawSymmetry>,
}

/// The symmetry key.
#[derive(Debug, Deserialize)]
#[serde(untagged)]
pub enum RawSymmetry {
    /// `"none"` or `"auto"`.
    Name(String),
    /// N-fold about an axis.
    Discrete {
        /// Order.
        discrete: u32,
        /// Axis.
        axis: [f64; 3],
        /// An axis across it, a half-turn about which is a symmetry too.
        #[serde(default)]
        flip: Option<[f64; 3]>,
    },
    /// Continuous about an axis.
    Continuous {
        /// Must be true.
        continuous: bool,
        /// Axis.
        axis: [f64; 3],
        /// As for `Discrete`.
        #[serde(default)]
        flip: Option<[f64; 3]>,
    },
}

/// `[enroll]`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawEnroll {
    /// The click `[x, y]`, pixels.
    pub point: Option<[f64; 2]>,
    /// A user-made segmented image of the part on white.
    pub reference: Option<PathBuf>,
}

/// `[pipeline]`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawPipeline {
    /// `classical` or `onnx`.
    pub segmenter: Option<String>,
    /// `classical` or `onnx`.
    pub matcher: Option<String>,
    /// `classical` or `onnx`.
    pub pose: Option<String>,
    /// `cpu`, `cuda` or `tensorrt`.
    pub execution_provider: Option<String>,
    /// When the provider cannot be registered: `warn` (run on the CPU) or `fail`.
    pub provider_fallback: Option<String>,
    /// The ONNX Runtime library (default: ORT_DYLIB_PATH).
    pub onnxruntime: Option<std::path::PathBuf>,
    /// Threads per ONNX session (0: ONNX Runtime's default).
    pub onnx_threads: Option<usize>,
    /// SAM2 image encoder (segmenter = "onnx").
    pub sam2_encoder: Option<std::path::PathBuf>,
    /// SAM2 prompt decoder (segmenter = "onnx").
    pub sam2_decoder: Option<std::path::PathBuf>,
    /// SuperPoint or ALIKED keypoint extractor (matcher = "onnx").
    pub matcher_extractor: Option<std::path::PathBuf>,
    /// LightGlue (matcher = "onnx").
    pub matcher_lightglue: Option<std::path::PathBuf>,
    /// The fused SuperPoint + LightGlue pipeline export (matcher = "onnx"), instead of the two.
    pub matcher_fused: Option<std::path::PathBuf>,
    /// FoundationPose refiner (pose = "onnx").
    pub fp_refiner: Option<std::path::PathBuf>,
    /// FoundationPose scorer (pose = "onnx").
    pub fp_scorer: Option<std::path::PathBuf>,
    /// Most hypotheses per FoundationPose refiner batch.
    pub fp_max_batch: Option<usize>,
    /// τ: loss threshold, fraction of the diameter (paper: 0.2).
    pub tau: Option<f64>,
    /// σ of the Lorentzian centroid distance, metres at the part's depth.
    pub sigma_m: Option<f64>,
    /// α: lost when the mask area is below α × the area at initialisation (paper: 0.6).
    pub alpha: Option<f64>,
    /// t: that long, seconds (paper: 10).
    pub memory_s: Option<f64>,
    /// Fraction of frames spent searching while lost (0..1].
    pub search_duty: Option<f64>,
    /// How long after a loss every frame is searched (then `search_duty`), seconds.
    pub search_burst_s: Option<f64>,
    /// Tracking quality below which the part counts as lost (0..1).
    pub loss_quality: Option<f64>,
    /// Least confidence of a registered pose for it to be published (0..1).
    pub accept_confidence: Option<f64>,
}

/// `[modbus]`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawModbus {
    /// `ADDR:PORT`.
    pub listen: Option<String>,
    /// Unit id.
    pub unit_id: Option<u8>,
    /// `big` (ABCD) or `little` (CDAB).
    pub word_order: Option<String>,
    /// Most clients at once.
    pub max_clients: Option<usize>,
    /// Idle timeout, seconds.
    pub idle_timeout_s: Option<f64>,
    /// Addresses allowed to write the command block.
    pub write_allow: Option<Vec<String>>,
    /// Real-time priority of the server's thread (0: none).
    pub realtime_priority: Option<u8>,
}

/// `[web]`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawWeb {
    /// `ADDR:PORT`; absent: no web server.
    pub listen: Option<String>,
    /// Most HTTP connections at once.
    pub max_clients: Option<usize>,
}

/// `[opcua]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawOpcua {
    /// `ADDR:PORT`.
    pub listen: String,
    /// The host name in the endpoint URLs.
    pub host: Option<String>,
    /// The application name.
    pub application_name: Option<String>,
    /// `NAME:PASSWORD` lines: who may call methods.
    pub users_file: Option<PathBuf>,
    /// Also the `None` security policy.
    pub allow_none: Option<bool>,
    /// Accept any client certificate.
    pub trust_client_certs: Option<bool>,
    /// The certificate store.
    pub pki_dir: Option<PathBuf>,
    /// Most sessions at once.
    pub max_sessions: Option<usize>,
}

/// `[mqtt]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawMqtt {
    /// `HOST[:PORT]` (1883 by default).
    pub broker: String,
    /// First topic levels.
    pub topic_prefix: Option<String>,
    /// The cell's name.
    pub cell_id: Option<String>,
    /// 0 or 1.
    pub qos: Option<u8>,
    /// Messages kept while the broker is away.
    pub queue: Option<usize>,
    /// Keep-alive, seconds.
    pub keep_alive_s: Option<f64>,
    /// The broker account's user name.
    pub username: Option<String>,
    /// A file holding its password (chmod 600).
    pub password_file: Option<PathBuf>,
}

/// `[state]`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawState {
    /// Folder for the stored reference.
    pub dir: Option<PathBuf>,
    /// Most snapshots kept (command 14; 0: none taken).
    pub snapshots: Option<u32>,
}
