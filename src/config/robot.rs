//! `[robot]`: the camera's pose in the robot's base frame and the robot's rotation convention.

use nalgebra::Vector3;

use super::ConfigError;
use super::check::Checker;
use super::raw::RawRobot;
use crate::geometry::PoseBc;
use crate::robot::{Convention, RobotFrame};

const S: &str = "robot";

pub(super) fn check(ck: &Checker, r: &RawRobot) -> Result<RobotFrame, ConfigError> {
    let names: Vec<&str> = Convention::ALL.iter().map(|(n, _)| *n).collect();
    let name = ck.choice(S, "convention", Some(&r.convention), &names)?;
    let convention = Convention::from_name(name).unwrap_or(Convention::Quaternion);
    let p = &r.camera_position_mm;
    if p.len() != 3 || p.iter().any(|v| !v.is_finite()) {
        return Err(ck.err(S, "camera_position_mm", "must be [x, y, z] in mm"));
    }
    let rotation = convention
        .rotation(&r.camera_rotation)
        .map_err(|e| ck.err(S, "camera_rotation", e))?;
    Ok(RobotFrame {
        camera_in_base: PoseBc::from_parts(rotation, Vector3::new(p[0], p[1], p[2]) * 1e-3),
        convention,
    })
}
