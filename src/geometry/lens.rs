//! Lens distortion, Brown–Conrady (OpenCV's `k1, k2, p1, p2, k3`, ROS's `plumb_bob`), on
//! normalised image coordinates (`x = X/Z`, `y = Y/Z`).
//!
//! The appliance works on an ideal pinhole image: a camera whose colour lens distorts has its
//! colour image undistorted and its depth registered into that pinhole view
//! ([`crate::camera::register`]). RealSense depth streams are undistorted already (their
//! coefficients are 0); a Kinect's IR and colour lenses have small radial terms.

use serde::{Deserialize, Serialize};

/// Brown–Conrady coefficients.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Distortion {
    /// Radial, r².
    pub k1: f64,
    /// Radial, r⁴.
    pub k2: f64,
    /// Tangential.
    pub p1: f64,
    /// Tangential.
    pub p2: f64,
    /// Radial, r⁶.
    pub k3: f64,
}

impl Distortion {
    /// From OpenCV's order `[k1, k2, p1, p2, k3]` (four values: `k3 = 0`).
    pub fn from_slice(c: &[f64]) -> Option<Distortion> {
        if !(c.len() == 4 || c.len() == 5) || !c.iter().all(|v| v.is_finite()) {
            return None;
        }
        Some(Distortion {
            k1: c[0],
            k2: c[1],
            p1: c[2],
            p2: c[3],
            k3: c.get(4).copied().unwrap_or(0.0),
        })
    }

    /// Whether every coefficient is 0 (an ideal lens).
    pub fn is_none(&self) -> bool {
        *self == Distortion::default()
    }

    /// Where the lens puts the ideal point `(x, y)`.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        (
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// The ideal point the lens put at `(xd, yd)`: fixed-point iteration (OpenCV's), which
    /// converges for the distortions of real RGB-D lenses within their field of view.
    pub fn undistort(&self, xd: f64, yd: f64) -> (f64, f64) {
        if self.is_none() {
            return (xd, yd);
        }
        let (mut x, mut y) = (xd, yd);
        for _ in 0..20 {
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
            let dx = 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
            let dy = self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
            let (nx, ny) = ((xd - dx) / radial, (yd - dy) / radial);
            let step = (nx - x).abs() + (ny - y).abs();
            (x, y) = (nx, ny);
            if step < 1e-12 {
                break;
            }
        }
        (x, y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undistort_inverts_distort_across_the_field() {
        // A Kinect v1 IR lens (Burrus's calibration) and a stronger wide-angle one.
        for d in [
            Distortion::from_slice(&[-0.2639, 0.9992, -0.00076, 0.00504, -1.3046]).unwrap(),
            Distortion::from_slice(&[-0.35, 0.12, 0.001, -0.002]).unwrap(),
        ] {
            for (x, y) in [(0.0, 0.0), (0.3, -0.2), (-0.5, 0.35), (0.55, 0.4)] {
                let (xd, yd) = d.distort(x, y);
                let (xu, yu) = d.undistort(xd, yd);
                assert!(
                    (xu - x).abs() < 1e-7 && (yu - y).abs() < 1e-7,
                    "{d:?} ({x}, {y})"
                );
            }
        }
        assert_eq!(Distortion::default().distort(0.2, 0.1), (0.2, 0.1));
        assert!(Distortion::from_slice(&[0.1, 0.2, 0.3]).is_none());
        assert!(Distortion::from_slice(&[0.1, f64::NAN, 0.0, 0.0]).is_none());
    }
}
