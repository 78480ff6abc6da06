//! Rotation conventions of robot controllers: how a rotation is written in the robot block
//! of the register map and in `[robot] camera_rotation`. Each is one function each way, and
//! the tests check them against rotations worked out by hand.
//!
//! | name | controllers | fields | meaning |
//! |---|---|---|---|
//! | `quaternion` | ABB (q1..q4) | w, x, y, z | unit quaternion, w ≥ 0 |
//! | `kuka_abc` | KUKA | A, B, C (deg) | `R = Rz(A) · Ry(B) · Rx(C)` (Z-Y′-X″ intrinsic) |
//! | `fanuc_wpr` | Fanuc, Yaskawa | W, P, R (deg) | `R = Rz(R) · Ry(P) · Rx(W)` (X-Y-Z fixed axes) |
//! | `ur_rotvec` | Universal Robots | rx, ry, rz (rad) | axis × angle, angle in [0, π] |
//! | `zyx_deg` | this map's registers 24–29 | rx, ry, rz (deg) | `R = Rz(rz) · Ry(ry) · Rx(rx)` |

use nalgebra::{UnitQuaternion, Vector3};

/// A rotation convention.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Convention {
    /// Unit quaternion w, x, y, z (ABB's q1..q4).
    Quaternion,
    /// KUKA A, B, C in degrees.
    KukaAbc,
    /// Fanuc W, P, R in degrees.
    FanucWpr,
    /// Universal Robots rotation vector in radians.
    UrRotvec,
    /// rx, ry, rz in degrees, Z-Y-X intrinsic (as registers 24–29).
    ZyxDeg,
}

impl Convention {
    /// Every convention with its config name.
    pub const ALL: [(&'static str, Convention); 5] = [
        ("quaternion", Convention::Quaternion),
        ("kuka_abc", Convention::KukaAbc),
        ("fanuc_wpr", Convention::FanucWpr),
        ("ur_rotvec", Convention::UrRotvec),
        ("zyx_deg", Convention::ZyxDeg),
    ];

    /// The convention of a config name.
    pub fn from_name(name: &str) -> Option<Convention> {
        Self::ALL.iter().find(|(n, _)| *n == name).map(|(_, c)| *c)
    }

    /// The config name.
    pub fn name(self) -> &'static str {
        Self::ALL
            .iter()
            .find(|(_, c)| *c == self)
            .map_or("?", |(n, _)| n)
    }

    /// The code in register 136 (0 is "no robot frame configured").
    pub fn code(self) -> u16 {
        match self {
            Convention::Quaternion => 1,
            Convention::KukaAbc => 2,
            Convention::FanucWpr => 3,
            Convention::UrRotvec => 4,
            Convention::ZyxDeg => 5,
        }
    }

    /// How many numbers write a rotation (4 for the quaternion, else 3).
    pub fn arity(self) -> usize {
        match self {
            Convention::Quaternion => 4,
            _ => 3,
        }
    }

    /// The rotation's fields in this convention (the fourth is 0 for three-number ones).
    pub fn fields(self, q: &UnitQuaternion<f64>) -> [f64; 4] {
        // nalgebra: R = Rz(yaw) · Ry(pitch) · Rx(roll).
        let (roll, pitch, yaw) = q.euler_angles();
        let deg = f64::to_degrees;
        match self {
            Convention::Quaternion => {
                let q = if q.w < 0.0 {
                    -q.into_inner()
                } else {
                    q.into_inner()
                };
                [q.w, q.i, q.j, q.k]
            }
            Convention::KukaAbc => [deg(yaw), deg(pitch), deg(roll), 0.0],
            Convention::FanucWpr => [deg(roll), deg(pitch), deg(yaw), 0.0],
            Convention::UrRotvec => {
                let v = q.scaled_axis();
                [v.x, v.y, v.z, 0.0]
            }
            Convention::ZyxDeg => [deg(roll), deg(pitch), deg(yaw), 0.0],
        }
    }

    /// The rotation written as `v` in this convention ([`Convention::arity`] numbers).
    pub fn rotation(self, v: &[f64]) -> Result<UnitQuaternion<f64>, String> {
        if v.len() != self.arity() {
            return Err(format!(
                "{} takes {} numbers, not {}",
                self.name(),
                self.arity(),
                v.len()
            ));
        }
        if v.iter().any(|x| !x.is_finite()) {
            return Err("not a finite number".into());
        }
        let rad = f64::to_radians;
        let zyx = |rz: f64, ry: f64, rx: f64| UnitQuaternion::from_euler_angles(rx, ry, rz);
        Ok(match self {
            Convention::Quaternion => {
                let q = nalgebra::Quaternion::new(v[0], v[1], v[2], v[3]);
                let n = q.norm();
                if (n - 1.0).abs() > 0.01 {
                    return Err(format!("a quaternion of norm {n:.3}, not 1"));
                }
                UnitQuaternion::from_quaternion(q)
            }
            Convention::KukaAbc => zyx(rad(v[0]), rad(v[1]), rad(v[2])),
            Convention::FanucWpr => zyx(rad(v[2]), rad(v[1]), rad(v[0])),
            Convention::UrRotvec => {
                UnitQuaternion::from_scaled_axis(Vector3::new(v[0], v[1], v[2]))
            }
            Convention::ZyxDeg => zyx(rad(v[2]), rad(v[1]), rad(v[0])),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &[f64], b: &[f64], eps: f64) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() <= eps)
    }

    /// `R = Rz(30°) · Ry(20°) · Rx(10°)`, worked out by hand: the quaternion is
    /// q_z(30°) · q_y(20°) · q_x(10°) with q_axis(θ) = (cos θ/2, sin θ/2 · axis), i.e.
    /// (0.951549, 0.038135, 0.189308, 0.239298); its angle 2·acos(w) = 0.6251 rad about the
    /// normalised (x, y, z).
    #[test]
    fn conventions_match_hand_worked_rotations() {
        let q = Convention::KukaAbc.rotation(&[30.0, 20.0, 10.0]).unwrap();
        let hand = [0.951549, 0.038135, 0.189308, 0.239298];
        assert!(
            close(&Convention::Quaternion.fields(&q), &hand, 1e-5),
            "{q:?}"
        );
        assert!(close(
            &Convention::KukaAbc.fields(&q)[..3],
            &[30.0, 20.0, 10.0],
            1e-9
        ));
        assert!(close(
            &Convention::FanucWpr.fields(&q)[..3],
            &[10.0, 20.0, 30.0],
            1e-9
        ));
        assert!(close(
            &Convention::ZyxDeg.fields(&q)[..3],
            &[10.0, 20.0, 30.0],
            1e-9
        ));
        let angle = 2.0 * hand[0].acos();
        let s = (1.0 - hand[0] * hand[0]).sqrt();
        let rotvec = [
            hand[1] / s * angle,
            hand[2] / s * angle,
            hand[3] / s * angle,
        ];
        assert!(close(&Convention::UrRotvec.fields(&q)[..3], &rotvec, 1e-5));
        // A tool pointing straight down (half turn about x), and a quarter turn about z.
        let down = Convention::FanucWpr.rotation(&[180.0, 0.0, 0.0]).unwrap();
        assert!(close(
            &Convention::Quaternion.fields(&down),
            &[0.0, 1.0, 0.0, 0.0],
            1e-12
        ));
        let ur = Convention::UrRotvec.fields(&down);
        assert!(
            close(&ur[..3], &[std::f64::consts::PI, 0.0, 0.0], 1e-9),
            "{ur:?}"
        );
        let quarter = Convention::Quaternion
            .rotation(&[0.5f64.sqrt(), 0.0, 0.0, 0.5f64.sqrt()])
            .unwrap();
        assert!(close(
            &Convention::KukaAbc.fields(&quarter)[..3],
            &[90.0, 0.0, 0.0],
            1e-9
        ));
        assert!(close(
            &Convention::FanucWpr.fields(&quarter)[..3],
            &[0.0, 0.0, 90.0],
            1e-9
        ));
    }

    #[test]
    fn every_convention_round_trips_and_refuses_bad_input() {
        let q = UnitQuaternion::from_euler_angles(-0.7, 0.4, 2.5);
        for (name, c) in Convention::ALL {
            let back = c.rotation(&c.fields(&q)[..c.arity()]).unwrap();
            assert!(back.angle_to(&q) < 1e-9, "{name}");
            assert_eq!(c.name(), name);
            assert!(c.rotation(&[1.0, 2.0]).is_err(), "{name}: two numbers");
        }
        assert!(
            Convention::Quaternion
                .rotation(&[1.0, 1.0, 0.0, 0.0])
                .is_err()
        );
        assert!(Convention::KukaAbc.rotation(&[f64::NAN, 0.0, 0.0]).is_err());
        // The quaternion is written with w ≥ 0 (q and −q are the same rotation).
        let neg = UnitQuaternion::new_unchecked(-q.into_inner());
        assert!(Convention::Quaternion.fields(&neg)[0] >= 0.0);
    }
}
