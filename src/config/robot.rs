//! `[robot]`: the camera's pose in the robot's base frame and the robot's rotation convention.

use super::ConfigError;
use super::check::Checker;
use super::raw::{RawPick, RawRobot};
use crate::geometry::PoseOt;
use crate::robot::pick::{PickPoint, PickSettings};
use crate::robot::{CameraMount, Convention, Mount, RobotFrame};

const S: &str = "robot";

pub(super) fn check(ck: &Checker, r: &RawRobot) -> Result<RobotFrame, ConfigError> {
    let names: Vec<&str> = Convention::ALL.iter().map(|(n, _)| *n).collect();
    let name = ck.choice(S, "convention", Some(&r.convention), &names)?;
    let convention = Convention::from_name(name).unwrap_or(Convention::Quaternion);
    let mounts = [Mount::EyeToHand.name(), Mount::EyeInHand.name()];
    let mount = Mount::from_name(ck.choice(S, "mount", r.mount.as_deref(), &mounts)?);
    let mount = mount.unwrap_or_default();
    let camera = match (&r.camera_position_mm, &r.camera_rotation) {
        (None, None) => None,
        (Some(p), Some(rot)) => {
            let position = ck.finite(S, "camera_position_mm", *p)?;
            let rotation = convention
                .rotation(rot)
                .map_err(|e| ck.err(S, "camera_rotation", e))?;
            Some(CameraMount::of(
                mount,
                nalgebra::Isometry3::from_parts((position * 1e-3).into(), rotation),
            ))
        }
        (Some(_), None) => {
            return Err(ck.err(S, "camera_rotation", "camera_position_mm needs it too"));
        }
        (None, Some(_)) => {
            return Err(ck.err(S, "camera_position_mm", "camera_rotation needs it too"));
        }
    };
    Ok(RobotFrame {
        mount,
        camera,
        convention,
    })
}

/// `[[pick]]` with the `[robot]` section's tool direction and tilt limit.
/// `picks` are `section` (`pick`, or `part.pick` of a recipe).
pub(super) fn check_picks(
    ck: &Checker,
    section: &str,
    robot: Option<(&RawRobot, &RobotFrame)>,
    picks: &[RawPick],
) -> Result<Option<PickSettings>, ConfigError> {
    if picks.is_empty() {
        return Ok(None);
    }
    let Some((raw, frame)) = robot else {
        return Err(ck.err(
            section,
            "position_mm",
            format!("[[{section}]] needs a [robot] section"),
        ));
    };
    let dir = ck.finite(
        S,
        "tool_direction",
        raw.tool_direction.unwrap_or([0.0, 0.0, -1.0]),
    )?;
    if dir.norm() < 1e-9 {
        return Err(ck.err(S, "tool_direction", "must be a non-zero [x, y, z]"));
    }
    let max_tilt_deg = ck.in_range(
        S,
        "max_tilt_deg",
        raw.max_tilt_deg.unwrap_or(30.0),
        0.0,
        180.0,
    )?;
    let mut points = Vec::new();
    for p in picks {
        let t = ck.finite(section, "position_mm", p.position_mm)?;
        let rotation = frame
            .convention
            .rotation(&p.rotation)
            .map_err(|e| ck.err(section, "rotation", e))?;
        let approach = ck.in_range(
            section,
            "approach_mm",
            p.approach_mm.unwrap_or(50.0),
            0.0,
            2000.0,
        )?;
        points.push(PickPoint {
            grasp: PoseOt::from_parts(rotation, t * 1e-3),
            approach_m: approach * 1e-3,
        });
    }
    Ok(Some(PickSettings {
        points,
        tool_direction: dir.normalize(),
        max_tilt_deg,
    }))
}
