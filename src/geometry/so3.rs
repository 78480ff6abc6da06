//! SO(3) helpers on nalgebra: exponential and logarithm maps, projection onto rotations,
//! uniform random rotations, and the Z-Y-X Euler angles the register map publishes.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use crate::rng::Rng;

/// Exponential map: rotation vector (axis × angle, radians) → rotation.
pub fn exp(omega: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(*omega)
}

/// Logarithm map: rotation → rotation vector with angle in [0, π].
pub fn log(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    q.scaled_axis()
}

/// The rotation nearest to `m` in the Frobenius norm (polar decomposition via SVD), with
/// determinant +1 even when `m` is a reflection.
pub fn orthonormalize(m: &Matrix3<f64>) -> Rotation3<f64> {
    let svd = m.svd(true, true);
    let (u, v_t) = (svd.u.unwrap(), svd.v_t.unwrap());
    let mut d = Matrix3::identity();
    if (u * v_t).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    Rotation3::from_matrix_unchecked(u * d * v_t)
}

/// A rotation drawn uniformly from SO(3) (Shoemake's method).
pub fn random_rotation(rng: &mut Rng) -> UnitQuaternion<f64> {
    let (u1, u2, u3) = (rng.uniform(), rng.uniform(), rng.uniform());
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    let tau = std::f64::consts::TAU;
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        b * (tau * u3).cos(),
        a * (tau * u2).sin(),
        a * (tau * u2).cos(),
        b * (tau * u3).sin(),
    ))
}

/// Z-Y-X intrinsic Euler angles (yaw about z, then pitch about the new y, then roll about the
/// new x), radians, such that `R = Rz(yaw) · Ry(pitch) · Rx(roll)`. Returns `(roll, pitch, yaw)`
/// i.e. the angles about x, y and z.
pub fn euler_zyx(q: &UnitQuaternion<f64>) -> (f64, f64, f64) {
    q.euler_angles()
}

/// Rotation by `angle` radians about a unit `axis`.
pub fn about_axis(axis: &Vector3<f64>, angle: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(axis.normalize() * angle)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn exp_log_round_trip() {
        let w = Vector3::new(0.3, -1.2, 0.5);
        assert_relative_eq!(log(&exp(&w)), w, epsilon = 1e-12);
    }

    #[test]
    fn euler_zyx_recomposes() {
        let q = UnitQuaternion::from_euler_angles(0.2, -0.4, 2.5);
        let (roll, pitch, yaw) = euler_zyx(&q);
        let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw);
        let ry = Rotation3::from_axis_angle(&Vector3::y_axis(), pitch);
        let rx = Rotation3::from_axis_angle(&Vector3::x_axis(), roll);
        assert_relative_eq!(
            (rz * ry * rx).matrix(),
            q.to_rotation_matrix().matrix(),
            epsilon = 1e-12
        );
    }

    #[test]
    fn random_rotations_are_spread_evenly() {
        // The rotated z axis of uniform rotations is uniform on the sphere: mean ≈ 0.
        let mut rng = Rng::new(3);
        let n = 20_000;
        let mut mean = Vector3::zeros();
        for _ in 0..n {
            mean += random_rotation(&mut rng) * Vector3::z();
        }
        assert!((mean / n as f64).norm() < 0.03);
    }

    #[test]
    fn orthonormalize_fixes_reflections() {
        let m = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
        assert_relative_eq!(
            orthonormalize(&m).matrix().determinant(),
            1.0,
            epsilon = 1e-12
        );
    }
}
