//! The robot cell: poses in the robot's base frame, written in the robot controller's rotation
//! convention (`[robot]`; the robot block of the register map, `docs/registers.md`).
//!
//! The camera's pose in the base frame comes from the config (`superpose handeye`, or a
//! calibration done elsewhere) or from the hand-eye calibration the PLC ran and saved
//! (`handeye.json` in the state folder); every published pose is also given as
//! `pose_bo = camera_in_base · pose_co`.

pub mod convention;
pub mod handeye;
pub mod pick;

pub use convention::Convention;

use crate::geometry::{PoseBc, PoseBo, PoseCo};

/// Where the camera is in the robot's frame, and how the robot writes rotations.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotFrame {
    /// The camera's pose in the robot's base frame (`None` until calibrated).
    pub camera_in_base: Option<PoseBc>,
    /// The rotation convention of the robot block.
    pub convention: Convention,
}

impl RobotFrame {
    /// The part's pose in the base frame, once the camera's is known.
    pub fn pose_of(&self, pose_co: &PoseCo) -> Option<PoseBo> {
        self.camera_in_base.map(|c| c * *pose_co)
    }
}
