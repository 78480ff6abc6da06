//! Motion prediction for tracking: constant velocity in the camera frame.

use nalgebra::UnitQuaternion;

use crate::geometry::PoseCo;

/// Predicts the next pose from the last two, assuming the same rigid motion per frame
/// (translation of the part's centre and rotation about it).
#[derive(Clone, Debug)]
pub struct ConstantVelocity {
    last: Option<PoseCo>,
    before: Option<PoseCo>,
    /// Fraction of the last frame's translation assumed to repeat (1 = constant velocity).
    pub gain: f64,
    /// The same for the rotation.
    pub rotation_gain: f64,
}

impl Default for ConstantVelocity {
    fn default() -> Self {
        ConstantVelocity {
            last: None,
            before: None,
            gain: 1.0,
            rotation_gain: 1.0,
        }
    }
}

impl ConstantVelocity {
    /// No history.
    pub fn new() -> Self {
        Self::default()
    }

    /// Forgets the history (after a loss).
    pub fn reset(&mut self) {
        self.last = None;
        self.before = None;
    }

    /// Whether two poses are known, so the prediction carries a velocity.
    pub fn has_velocity(&self) -> bool {
        self.before.is_some()
    }

    /// Records the pose of the latest frame.
    pub fn push(&mut self, pose: PoseCo) {
        self.before = self.last.replace(pose);
    }

    /// The pose expected in the next frame, given the part's centre (model frame) so that the
    /// rotation is applied about the part and not about the camera. `None` without history.
    pub fn predict(&self, center: &nalgebra::Point3<f64>) -> Option<PoseCo> {
        let last = self.last?;
        let Some(before) = self.before else {
            return Some(last);
        };
        let c_last = last.transform_point(center);
        let c_before = before.transform_point(center);
        let dr = last.rotation() * before.rotation().inverse();
        // Damped: a fraction of the last step, so measurement noise on a still part does not
        // turn into a random walk with momentum.
        let dr = UnitQuaternion::identity().slerp(&dr, self.rotation_gain);
        let rot = dr * last.rotation();
        let c_next = c_last + (c_last - c_before) * self.gain;
        Some(PoseCo::from_parts(rot, c_next.coords - rot * center.coords))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, UnitQuaternion, Vector3};

    #[test]
    fn extrapolates_a_screw_motion_about_the_part() {
        let c = Point3::new(0.05, 0.0, 0.01);
        let at = |k: f64| {
            let r = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.1, 0.2) * k);
            let centre = Vector3::new(0.01 * k, 0.0, 0.5);
            PoseCo::from_parts(r, centre - r * c.coords)
        };
        let mut m = ConstantVelocity::new();
        m.push(at(0.0));
        m.push(at(1.0));
        let p = m.predict(&c).unwrap();
        assert!(p.rotation_angle_to(&at(2.0)) < 1e-9 && p.translation_distance_to(&at(2.0)) < 1e-9);
    }
}
