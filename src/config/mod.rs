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
mod mqtt;
mod object;
mod opcua;
mod pipeline;
pub mod raw;
mod robot;
mod trigger;
mod web;

use std::path::{Path, PathBuf};

use thiserror::Error;

pub use camera::{CameraConfig, CameraSource};
pub use modbus::ModbusConfig;
pub use mqtt::MqttConfig;
pub use object::{EnrollConfig, ObjectConfig};
pub use opcua::OpcuaConfig;
pub use pipeline::{MatcherChoice, PipelineConfig, PoseChoice, SegmenterChoice};
pub use trigger::{Mode, TriggerConfig};
pub use web::WebConfig;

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
    /// The parts: `[object]` + `[enroll]` + `[[pick]]` as the one part, or the `[[part]]`
    /// recipes in file order (never empty; the first is the one in use at start).
    pub parts: Vec<PartConfig>,
    /// `[pipeline]`.
    pub pipeline: PipelineConfig,
    /// `[modbus]`.
    pub modbus: ModbusConfig,
    /// `[state] dir`: the state folder.
    pub state_dir: PathBuf,
    /// `[state] snapshots`: most snapshots kept in the state folder (PLC command 14; 0: the
    /// command is rejected).
    pub snapshots: usize,
    /// `[robot]`: poses also in the robot's base frame (none without the section).
    pub robot: Option<crate::robot::RobotFrame>,
    /// `[trigger]`: continuous tracking or the trigger handshake.
    pub trigger: TriggerConfig,
    /// `[web]`: the operator's page and the metrics.
    pub web: WebConfig,
    /// `[mqtt]`: results and state changes to a broker (none without the section).
    pub mqtt: Option<MqttConfig>,
    /// `[opcua]`: the OPC UA server (none without the section).
    pub opcua: Option<OpcuaConfig>,
}

/// One part (a recipe): its CAD, its click or reference image, its grasps, and where its
/// enrolled reference is stored.
#[derive(Clone, Debug, PartialEq)]
pub struct PartConfig {
    /// `[[part]] name` (empty for the one part of `[object]`).
    pub name: String,
    /// `[object]` or `[part.object]`.
    pub object: ObjectConfig,
    /// `[enroll]` or `[part.enroll]`.
    pub enroll: EnrollConfig,
    /// `[[pick]]` or `[[part.pick]]`: grasps, published as the gripper's pose in the base.
    pub pick: Option<crate::robot::pick::PickSettings>,
    /// Its stored reference's folder: `[state] dir` for the one part, `[state] dir`/name for
    /// a recipe.
    pub state_dir: PathBuf,
}

impl Config {
    /// The part in use at start: the one part, or the first recipe.
    pub fn part(&self) -> &PartConfig {
        &self.parts[0]
    }
}

/// Default of `[state] snapshots`: a day's failed picks at a few a shift, about 40 MB at
/// 640 × 480.
const SNAPSHOTS: usize = 20;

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
    let pipeline = pipeline::check(&ck, &raw.pipeline)?;
    let modbus = modbus::check(&ck, &raw.modbus)?;
    let web = web::check(&ck, &raw.web)?;
    let mqtt = mqtt::check(&ck, &raw.mqtt)?;
    let robot = raw
        .robot
        .as_ref()
        .map(|r| robot::check(&ck, r))
        .transpose()?;
    let trigger = trigger::check(&ck, &raw.trigger)?;
    let state_dir = raw
        .state
        .dir
        .as_ref()
        .map_or_else(|| PathBuf::from("/var/lib/superpose"), |d| ck.resolve(d));
    let snapshots = ck.in_range(
        "state",
        "snapshots",
        raw.state.snapshots.unwrap_or(SNAPSHOTS as u32) as f64,
        0.0,
        10_000.0,
    )? as usize;
    let with_robot = raw.robot.as_ref().zip(robot.as_ref());
    let parts = match (&raw.object, raw.part.is_empty()) {
        (Some(o), true) => vec![PartConfig {
            name: String::new(),
            object: object::check_object(&ck, "object", o)?,
            enroll: object::check_enroll(&ck, "enroll", &raw.enroll, camera.size)?,
            pick: robot::check_picks(&ck, "pick", with_robot, &raw.pick)?,
            state_dir: state_dir.clone(),
        }],
        (None, true) => {
            return Err(ck.err(
                "",
                "object",
                "the part is missing: add [object] (or [[part]] recipes)",
            ));
        }
        (Some(_), false) => {
            return Err(ck.err(
                "object",
                "",
                "[object] and [[part]] exclude each other: with recipes, every part is a [[part]]",
            ));
        }
        (None, false) => {
            if raw.enroll.point.is_some() || raw.enroll.reference.is_some() || !raw.pick.is_empty()
            {
                return Err(ck.err(
                    "enroll",
                    "",
                    "with [[part]] recipes, the click and the grasps are [part.enroll] and [[part.pick]]",
                ));
            }
            let mut parts: Vec<PartConfig> = Vec::new();
            for p in &raw.part {
                check_recipe_name(&ck, &p.name, &parts)?;
                parts.push(PartConfig {
                    name: p.name.clone(),
                    object: object::check_object(&ck, "part.object", &p.object)?,
                    enroll: object::check_enroll(&ck, "part.enroll", &p.enroll, camera.size)?,
                    pick: robot::check_picks(&ck, "part.pick", with_robot, &p.pick)?,
                    state_dir: state_dir.join(&p.name),
                });
            }
            parts
        }
    };
    let opcua = opcua::check(&ck, &raw.opcua, &state_dir)?;
    Ok(Config {
        file: path.to_path_buf(),
        camera,
        parts,
        pipeline,
        modbus,
        state_dir,
        snapshots,
        robot,
        trigger,
        web,
        mqtt,
        opcua,
    })
}

/// A recipe's name names its state folder: 1–64 of `[A-Za-z0-9_-]`, and not one of `before`'s.
fn check_recipe_name(ck: &Checker, name: &str, before: &[PartConfig]) -> Result<(), ConfigError> {
    let valid = !name.is_empty()
        && name.len() <= 64
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if !valid {
        return Err(ck.err(
            "part",
            "name",
            format!("{name:?}: 1-64 letters, digits, - or _ (it names the part's state folder)"),
        ));
    }
    if name == crate::daemon::snapshot::FOLDER {
        return Err(ck.err(
            "part",
            "name",
            format!("{name:?} is the snapshots' folder in [state] dir; choose another name"),
        ));
    }
    if before.iter().any(|q| q.name == name) {
        return Err(ck.err("part", "name", format!("{name:?} is used twice")));
    }
    Ok(())
}
