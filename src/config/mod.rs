//! Configuration (DESIGN.md section 4): the TOML file → [`raw`] serde structs → a checked
//! [`Config`], nested as the file is (one module per section), with units in names, paths
//! resolved against the file's folder, and every default taken from the type that uses it
//! (the supervisor's [`Settings`](crate::pipeline::Settings), the server's
//! [`ServerSettings`](crate::plc::server::ServerSettings)).
//!
//! Unknown keys, wrong types, missing files and out-of-range values are errors that name the
//! file, the line and the key ([`ConfigError`]); a bad file never starts a half-working daemon.

mod camera;
mod check;
mod modbus;
mod object;
mod pipeline;
pub mod raw;
mod robot;
mod trigger;

use std::path::{Path, PathBuf};

use thiserror::Error;

pub use camera::{CameraConfig, CameraSource};
pub use modbus::ModbusConfig;
pub use object::{EnrollConfig, ObjectConfig};
pub use pipeline::{MatcherChoice, PipelineConfig, PoseChoice, SegmenterChoice};
pub use trigger::{Mode, TriggerConfig};

use check::Checker;
use raw::RawConfig;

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

/// The checked configuration, one field per section of the file.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    /// The file it came from.
    pub file: PathBuf,
    /// `[camera]`.
    pub camera: CameraConfig,
    /// `[object]`.
    pub object: ObjectConfig,
    /// `[enroll]`.
    pub enroll: EnrollConfig,
    /// `[pipeline]`.
    pub pipeline: PipelineConfig,
    /// `[modbus]`.
    pub modbus: ModbusConfig,
    /// `[state] dir`: the state folder.
    pub state_dir: PathBuf,
    /// `[robot]`: poses also in the robot's base frame (none without the section).
    pub robot: Option<crate::robot::RobotFrame>,
    /// `[[pick]]`: grasps on the part, published as the gripper's pose in the base frame.
    pub pick: Option<crate::robot::pick::PickSettings>,
    /// `[trigger]`: continuous tracking or the trigger handshake.
    pub trigger: TriggerConfig,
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

/// Checks a configuration given as text (`path` names it in errors and anchors relative paths).
pub fn parse(path: &Path, text: &str) -> Result<Config, ConfigError> {
    let ck = Checker::new(path, text);
    let raw: RawConfig = toml::from_str(text).map_err(|e| ck.syntax(&e))?;
    let camera = camera::check(&ck, &raw.camera)?;
    let object = object::check_object(&ck, &raw.object)?;
    let enroll = object::check_enroll(&ck, &raw.enroll, camera.size)?;
    let pipeline = pipeline::check(&ck, &raw.pipeline)?;
    let modbus = modbus::check(&ck, &raw.modbus)?;
    let robot = raw
        .robot
        .as_ref()
        .map(|r| robot::check(&ck, r))
        .transpose()?;
    let pick = robot::check_picks(&ck, raw.robot.as_ref().zip(robot.as_ref()), &raw.pick)?;
    let trigger = trigger::check(&ck, &raw.trigger)?;
    let state_dir = raw
        .state
        .dir
        .as_ref()
        .map_or_else(|| PathBuf::from("/var/lib/superpose"), |d| ck.resolve(d));
    Ok(Config {
        file: path.to_path_buf(),
        camera,
        object,
        enroll,
        pipeline,
        modbus,
        state_dir,
        robot,
        pick,
        trigger,
    })
}
