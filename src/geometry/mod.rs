//! The geometry core: the one home of poses, rotations, pinhole intrinsics and point clouds.
//!
//! Units are metres and radians; the camera frame is OpenCV's (x right, y down, z forward).
//! Poses carry their frames in their type: [`PoseCo`] maps model points into the camera frame.

pub mod camera;
pub mod cloud;
pub mod kdtree;
pub mod lens;
pub mod nearest;
pub mod plane;
pub mod pose;
pub mod so3;

pub use camera::Intrinsics;
pub use cloud::OrganizedCloud;
pub use kdtree::KdTree;
pub use lens::Distortion;
pub use nearest::NearestGrid;
pub use pose::{
    Base, Camera, Flange, Frame, Object, Pose, PoseBc, PoseBf, PoseBo, PoseBt, PoseCo, PoseCw,
    PoseFc, PoseOt, PoseWo, Tool, World,
};
