//! The robot cell: poses in the robot's base frame, written in the robot controller's rotation
//! convention (`[robot]`; the robot block of the register map, `docs/registers.md`).
//!
//! The camera's pose comes from the config (`superpose handeye`, or a calibration done
//! elsewhere) or from the hand-eye calibration the PLC ran and saved (`handeye.json` in the
//! state folder). A fixed camera (eye-to-hand) is a pose in the base, and every published pose
//! is also given as `pose_bo = camera_in_base · pose_co`; a camera on the arm (eye-in-hand) is a
//! pose in the flange, and a pose is in the base only with the flange pose the robot had when
//! the frame was captured: `pose_bo = flange_in_base · camera_in_flange · pose_co`.

pub mod convention;
pub mod handeye;
pub mod pick;

pub use convention::Convention;

use crate::geometry::{PoseBc, PoseBf, PoseBo, PoseCo, PoseFc};

/// Where the camera is mounted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Mount {
    /// Fixed above the cell; the robot holds the part (for a calibration) or picks it.
    #[default]
    EyeToHand,
    /// On the robot's flange; the part lies fixed.
    EyeInHand,
}

impl Mount {
    /// The config's and `handeye.json`'s name.
    pub fn name(self) -> &'static str {
        match self {
            Mount::EyeToHand => "eye_to_hand",
            Mount::EyeInHand => "eye_in_hand",
        }
    }

    /// The mount named `name` (`eye_to_hand`, `eye_in_hand`).
    pub fn from_name(name: &str) -> Option<Mount> {
        [Mount::EyeToHand, Mount::EyeInHand]
            .into_iter()
            .find(|m| m.name() == name)
    }
}

/// The calibrated camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CameraMount {
    /// Eye-to-hand: the camera in the robot's base.
    InBase(PoseBc),
    /// Eye-in-hand: the camera in the flange.
    InFlange(PoseFc),
}

impl CameraMount {
    /// The mount this pose is of.
    pub fn mount(&self) -> Mount {
        match self {
            CameraMount::InBase(_) => Mount::EyeToHand,
            CameraMount::InFlange(_) => Mount::EyeInHand,
        }
    }

    /// The pose as an untyped isometry (in the base or in the flange).
    pub fn isometry(&self) -> &nalgebra::Isometry3<f64> {
        match self {
            CameraMount::InBase(p) => p.isometry(),
            CameraMount::InFlange(p) => p.isometry(),
        }
    }

    /// `iso` as the camera's pose for `mount`.
    pub fn of(mount: Mount, iso: nalgebra::Isometry3<f64>) -> CameraMount {
        match mount {
            Mount::EyeToHand => CameraMount::InBase(PoseBc::from_isometry(iso)),
            Mount::EyeInHand => CameraMount::InFlange(PoseFc::from_isometry(iso)),
        }
    }
}

/// Where the camera is in the robot's cell, and how the robot writes rotations.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotFrame {
    /// How the camera is mounted (`[robot] mount`).
    pub mount: Mount,
    /// The camera's pose, of `mount` (`None` until calibrated).
    pub camera: Option<CameraMount>,
    /// The rotation convention of the robot block.
    pub convention: Convention,
}

impl RobotFrame {
    /// The part's pose in the base frame, once the camera's is known; a camera on the arm
    /// needs the flange's pose at the frame's capture too.
    pub fn pose_of(&self, pose_co: &PoseCo, flange: Option<&PoseBf>) -> Option<PoseBo> {
        match self.camera? {
            CameraMount::InBase(c) => Some(c * *pose_co),
            CameraMount::InFlange(x) => flange.map(|f| *f * x * *pose_co),
        }
    }
}
