//! Motion prediction for tracking: constant velocity in the camera frame, the velocity an
//! exponential average of the part's last steps (an α–β filter whose α is 1: the state is
//! the latest measured pose).

use nalgebra::{Point3, Vector3};

use crate::geometry::{PoseCo, so3};

/// Predicts the next pose from the last one and a per-frame rigid motion (the shift of the
/// part's centre and a turn about it, both in the camera frame) averaged over the last steps.
#[derive(Clone, Debug)]
pub struct ConstantVelocity {
    /// The part's centre in the model frame: the turn is about it.
    center: Point3<f64>,
    last: Option<PoseCo>,
    /// Per frame: the centre's shift (metres) and the turn (scaled axis, radians).
    velocity: Option<(Vector3<f64>, Vector3<f64>)>,
    /// Weight of the latest step in the averaged shift (1 = the last step repeats). A
    /// part moving steadily is predicted at its speed whatever the weight; a smaller one
    /// keeps measurement noise on a still part from turning into a random walk with momentum.
    pub gain: f64,
    /// The same for the turn.
    pub rotation_gain: f64,
}

impl ConstantVelocity {
    /// No history, for a part whose centre is `center` (model frame).
    pub fn new(center: Point3<f64>) -> Self {
        ConstantVelocity {
            center,
            last: None,
            velocity: None,
            gain: 1.0,
            rotation_gain: 1.0,
        }
    }

    /// Forgets the history (after a loss).
    pub fn reset(&mut self) {
        self.last = None;
        self.velocity = None;
    }

    /// Whether two poses are known, so the prediction carries a velocity.
    pub fn has_velocity(&self) -> bool {
        self.velocity.is_some()
    }

    /// Records the pose of the latest frame.
    pub fn push(&mut self, pose: PoseCo) {
        if let Some(last) = self.last {
            let shift = pose.transform_point(&self.center) - last.transform_point(&self.center);
            let turn = so3::log(&(pose.rotation() * last.rotation().inverse()));
            let (v, w) = self.velocity.unwrap_or_default();
            self.velocity = Some((
                v + (shift - v) * self.gain,
                w + (turn - w) * self.rotation_gain,
            ));
        }
        self.last = Some(pose);
    }

    /// The pose expected in the next frame. `None` without history.
    pub fn predict(&self) -> Option<PoseCo> {
        let last = self.last?;
        let Some((v, w)) = self.velocity else {
            return Some(last);
        };
        let rot = so3::exp(&w) * last.rotation();
        let c_next = last.transform_point(&self.center) + v;
        Some(PoseCo::from_parts(
            rot,
            c_next.coords - rot * self.center.coords,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    /// A screw motion about the part's centre `c`: `k` frames in.
    fn screw(c: &Point3<f64>, k: f64) -> PoseCo {
        let r = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.1, 0.2) * k);
        let centre = Vector3::new(0.01 * k, 0.0, 0.5);
        PoseCo::from_parts(r, centre - r * c.coords)
    }

    #[test]
    fn extrapolates_a_screw_motion_about_the_part() {
        let c = Point3::new(0.05, 0.0, 0.01);
        let mut m = ConstantVelocity::new(c);
        m.push(screw(&c, 0.0));
        m.push(screw(&c, 1.0));
        let p = m.predict().unwrap();
        let next = screw(&c, 2.0);
        assert!(p.rotation_angle_to(&next) < 1e-9 && p.translation_distance_to(&next) < 1e-9);
    }

    /// Damped, the prediction of a steady motion still reaches its speed (the damped model
    /// this replaced repeated half of the last step for ever: a part turning steadily was
    /// always predicted half a step behind).
    #[test]
    fn a_damped_prediction_catches_up_with_a_steady_motion() {
        let c = Point3::new(0.0, 0.02, 0.0);
        let mut m = ConstantVelocity::new(c);
        (m.gain, m.rotation_gain) = (0.5, 0.5);
        for k in 0..12 {
            m.push(screw(&c, k as f64));
        }
        let p = m.predict().unwrap();
        let (next, last) = (screw(&c, 12.0), screw(&c, 11.0));
        let step = last.rotation_angle_to(&next);
        assert!(
            p.rotation_angle_to(&next) < 1e-3 * step,
            "{} of a step behind",
            p.rotation_angle_to(&next) / step
        );
        assert!(p.translation_distance_to(&next) < 1e-5);
    }

    /// On a still part measured with noise, damping keeps the noise's steps from being
    /// carried on: the prediction's error is about half the undamped one's (variance 2.3 σ²
    /// against 5 σ²: the last measurement's noise plus the averaged steps').
    #[test]
    fn damping_keeps_a_still_parts_noise_from_carrying_on() {
        let still = PoseCo::from_parts(UnitQuaternion::identity(), Vector3::new(0.0, 0.0, 0.5));
        let error = |gain: f64| {
            let mut m = ConstantVelocity::new(Point3::origin());
            (m.gain, m.rotation_gain) = (gain, gain);
            let mut rng = crate::rng::Rng::new(7);
            let (mut err, mut noise) = (0.0, 0.0);
            for _ in 0..400 {
                let n = Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 0.001;
                if let Some(p) = m.predict() {
                    err += p.translation_distance_to(&still).powi(2);
                    noise += n.norm_squared();
                }
                m.push(PoseCo::from_parts(
                    still.rotation(),
                    still.translation() + n,
                ));
            }
            err / noise
        };
        let (damped, undamped) = (error(0.5), error(1.0));
        assert!(
            damped < 0.6 * undamped && damped < 2.6,
            "error variance {damped:.2} (damped) against {undamped:.2} (undamped) noise variances"
        );
    }
}
