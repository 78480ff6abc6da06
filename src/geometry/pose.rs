//! Rigid transforms tagged with the frames they connect.
//!
//! `Pose<A, B>` maps a point expressed in frame `B` into frame `A` (read it "pose of B in A",
//! named `pose_ab` in code). Composition checks frames at compile time:
//! `Pose<A, B> * Pose<B, C> = Pose<A, C>`.

use std::fmt;
use std::marker::PhantomData;
use std::ops::Mul;

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use super::so3;

/// A coordinate frame marker.
pub trait Frame: Copy + fmt::Debug + Send + Sync + 'static {
    /// Short name used in debug output.
    const NAME: &'static str;
}

macro_rules! frame {
    ($name:ident, $short:literal, $doc:literal) => {
        #[doc = $doc]
        #[derive(Clone, Copy, Debug, PartialEq, Eq)]
        pub struct $name;
        impl Frame for $name {
            const NAME: &'static str = $short;
        }
    };
}

frame!(
    Camera,
    "camera",
    "The camera's optical frame (x right, y down, z forward)."
);
frame!(
    Object,
    "object",
    "The CAD model's own frame, exactly as the file draws it."
);
frame!(
    World,
    "world",
    "A fixed world frame (the simulator's table)."
);
frame!(
    Flange,
    "flange",
    "The robot's tool flange (where a gripper, or a camera on the arm, is mounted)."
);
frame!(
    Tool,
    "tool",
    "The gripper's tool frame (its z axis the approach direction, into the part)."
);
frame!(
    Base,
    "base",
    "The robot's base frame (or the work-object frame the robot is taught in)."
);

/// A rigid transform from frame `B` to frame `A`.
pub struct Pose<A: Frame, B: Frame> {
    iso: Isometry3<f64>,
    _frames: PhantomData<(A, B)>,
}

/// Object-to-camera pose `T_co`, the pose the appliance estimates and publishes.
pub type PoseCo = Pose<Camera, Object>;
/// World-to-camera pose (camera extrinsics inverted).
pub type PoseCw = Pose<Camera, World>;
/// Object-to-world pose.
pub type PoseWo = Pose<World, Object>;
/// Camera-to-base pose: the camera's pose in the robot's base frame (hand-eye, eye-to-hand).
pub type PoseBc = Pose<Base, Camera>;
/// Object-to-base pose: the part in the robot's base frame.
pub type PoseBo = Pose<Base, Object>;
/// Tool-to-base pose: where the gripper must be to pick.
pub type PoseBt = Pose<Base, Tool>;
/// Tool-to-object pose: a grasp defined on the part's CAD.
pub type PoseOt = Pose<Object, Tool>;
/// Flange-to-base pose: where the robot says its flange is.
pub type PoseBf = Pose<Base, Flange>;
/// Camera-to-flange pose: a camera on the arm (hand-eye, eye-in-hand).
pub type PoseFc = Pose<Flange, Camera>;

impl<A: Frame, B: Frame> Clone for Pose<A, B> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<A: Frame, B: Frame> Copy for Pose<A, B> {}

impl<A: Frame, B: Frame> PartialEq for Pose<A, B> {
    fn eq(&self, other: &Self) -> bool {
        self.iso == other.iso
    }
}

impl<A: Frame, B: Frame> fmt::Debug for Pose<A, B> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let t = self.iso.translation.vector;
        let r = self.iso.rotation.scaled_axis();
        write!(
            f,
            "Pose<{}←{}>(t=[{:.5}, {:.5}, {:.5}] m, rotvec=[{:.4}, {:.4}, {:.4}] rad)",
            A::NAME,
            B::NAME,
            t.x,
            t.y,
            t.z,
            r.x,
            r.y,
            r.z
        )
    }
}

impl<A: Frame, B: Frame> Pose<A, B> {
    /// The identity transform.
    pub fn identity() -> Self {
        Self::from_isometry(Isometry3::identity())
    }

    /// From an untyped isometry.
    pub fn from_isometry(iso: Isometry3<f64>) -> Self {
        Pose {
            iso,
            _frames: PhantomData,
        }
    }

    /// From a rotation and a translation in metres.
    pub fn from_parts(rotation: UnitQuaternion<f64>, translation: Vector3<f64>) -> Self {
        Self::from_isometry(Isometry3::from_parts(
            Translation3::from(translation),
            rotation,
        ))
    }

    /// From a 3×3 matrix that should be a rotation (re-orthonormalised, so values read from
    /// text files with a few digits still give a proper rotation) and a translation in metres.
    pub fn from_matrix(r: &Matrix3<f64>, translation: Vector3<f64>) -> Self {
        let rot = so3::orthonormalize(r);
        Self::from_parts(UnitQuaternion::from_rotation_matrix(&rot), translation)
    }

    /// The untyped isometry.
    pub fn isometry(&self) -> &Isometry3<f64> {
        &self.iso
    }

    /// The rotation part.
    pub fn rotation(&self) -> UnitQuaternion<f64> {
        self.iso.rotation
    }

    /// The rotation part as a matrix.
    pub fn rotation_matrix(&self) -> Matrix3<f64> {
        *self.iso.rotation.to_rotation_matrix().matrix()
    }

    /// The translation in metres (the origin of `B` expressed in `A`).
    pub fn translation(&self) -> Vector3<f64> {
        self.iso.translation.vector
    }

    /// The translation in millimetres, as the PLC, the broker and OPC UA are given it.
    pub fn position_mm(&self) -> [f64; 3] {
        let t = self.translation() * 1000.0;
        [t.x, t.y, t.z]
    }

    /// The rotation as a unit quaternion `[w, x, y, z]`.
    pub fn quaternion_wxyz(&self) -> [f64; 4] {
        let q = self.rotation();
        [q.w, q.i, q.j, q.k]
    }

    /// The inverse transform, from `A` to `B`.
    pub fn inverse(&self) -> Pose<B, A> {
        Pose::from_isometry(self.iso.inverse())
    }

    /// Maps a point of frame `B` into frame `A`.
    pub fn transform_point(&self, p: &Point3<f64>) -> Point3<f64> {
        self.iso.transform_point(p)
    }

    /// Rotates a direction of frame `B` into frame `A`.
    pub fn transform_vector(&self, v: &Vector3<f64>) -> Vector3<f64> {
        self.iso.transform_vector(v)
    }

    /// Rotation angle between two poses, radians in [0, π].
    pub fn rotation_angle_to(&self, other: &Self) -> f64 {
        self.iso.rotation.angle_to(&other.iso.rotation)
    }

    /// Distance between the translations, metres.
    pub fn translation_distance_to(&self, other: &Self) -> f64 {
        (self.translation() - other.translation()).norm()
    }

    /// Rotation as a `Rotation3`.
    pub fn rotation3(&self) -> Rotation3<f64> {
        self.iso.rotation.to_rotation_matrix()
    }
}

impl<A: Frame, B: Frame, C: Frame> Mul<Pose<B, C>> for Pose<A, B> {
    type Output = Pose<A, C>;
    fn mul(self, rhs: Pose<B, C>) -> Pose<A, C> {
        Pose::from_isometry(self.iso * rhs.iso)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn compose_and_invert_are_consistent() {
        let pose_cw = PoseCw::from_parts(
            UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0),
            Vector3::new(0.1, -0.05, 0.6),
        );
        let pose_wo = PoseWo::from_parts(
            UnitQuaternion::from_euler_angles(-1.0, 0.5, 0.2),
            Vector3::new(0.02, 0.03, 0.0),
        );
        let pose_co: PoseCo = pose_cw * pose_wo;
        let p = Point3::new(0.01, 0.02, -0.005);
        let direct = pose_cw.transform_point(&pose_wo.transform_point(&p));
        assert_relative_eq!(pose_co.transform_point(&p), direct, epsilon = 1e-12);
        let back = pose_co.inverse().transform_point(&direct);
        assert_relative_eq!(back, p, epsilon = 1e-12);
        let id = pose_co * pose_co.inverse();
        assert_relative_eq!(id.translation().norm(), 0.0, epsilon = 1e-12);
    }

    #[test]
    fn from_matrix_orthonormalises_rounded_values() {
        let q = UnitQuaternion::from_euler_angles(0.4, 0.1, -0.7);
        let m = q
            .to_rotation_matrix()
            .matrix()
            .map(|v: f64| (v * 1e4).round() / 1e4);
        let pose = PoseCo::from_matrix(&m, Vector3::zeros());
        assert!(pose.rotation().angle_to(&q) < 1e-3);
        let r = pose.rotation_matrix();
        assert_relative_eq!(r * r.transpose(), Matrix3::identity(), epsilon = 1e-12);
    }
}
