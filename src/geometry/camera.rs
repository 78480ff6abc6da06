//! Pinhole intrinsics: projection, back-projection and crop windows.
//!
//! Pixel convention (OpenCV, BOP): the centre of pixel `(i, j)` is at image coordinates
//! `(u, v) = (i, j)`; pixel `(i, j)` covers `[i − ½, i + ½) × [j − ½, j + ½)`.

use nalgebra::{Matrix3, Point2, Point3, Vector3};
use serde::{Deserialize, Serialize};

/// Pinhole camera intrinsics with the image size they belong to. No lens distortion: the
/// pipeline sees an ideal pinhole image (a distorting camera's frames are undistorted and
/// registered on capture, [`crate::camera::register`], with [`super::Distortion`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

impl Intrinsics {
    /// Intrinsics from focal lengths, principal point and image size.
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64, width: u32, height: u32) -> Self {
        Intrinsics {
            fx,
            fy,
            cx,
            cy,
            width,
            height,
        }
    }

    /// From a row-major 3×3 K (as BOP's `cam_K`). Skew is ignored.
    pub fn from_k(k: &[f64; 9], width: u32, height: u32) -> Self {
        Intrinsics::new(k[0], k[4], k[2], k[5], width, height)
    }

    /// Row-major 3×3 K, as BOP's `cam_K`.
    pub fn to_k(&self) -> [f64; 9] {
        [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0]
    }

    /// K as a matrix.
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::from_row_slice(&self.to_k())
    }

    /// Whether the values can describe a camera (positive finite focal lengths, non-empty image).
    pub fn is_valid(&self) -> bool {
        [self.fx, self.fy, self.cx, self.cy]
            .iter()
            .all(|v| v.is_finite())
            && self.fx > 0.0
            && self.fy > 0.0
            && self.width > 0
            && self.height > 0
    }

    /// Projects a camera-frame point; `None` behind or on the camera plane.
    pub fn project(&self, p: &Point3<f64>) -> Option<Point2<f64>> {
        (p.z > 0.0)
            .then(|| Point2::new(self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }

    /// The camera-frame point at image coordinates `(u, v)` with depth `z` (metres along the
    /// optical axis, not along the ray).
    pub fn back_project(&self, u: f64, v: f64, z: f64) -> Point3<f64> {
        Point3::new((u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z)
    }

    /// The viewing ray through `(u, v)`, scaled so that its z component is 1.
    pub fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        Vector3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }

    /// How far the viewing ray through `(u, v)` passes from the camera-frame point `p`, metres.
    pub fn ray_distance(&self, u: f64, v: f64, p: &Point3<f64>) -> f64 {
        let d = self.ray(u, v).normalize();
        (p.coords - d * d.dot(&p.coords)).norm()
    }

    /// Whether image coordinates fall on a pixel of the image.
    pub fn contains(&self, u: f64, v: f64) -> bool {
        u >= -0.5 && v >= -0.5 && u < self.width as f64 - 0.5 && v < self.height as f64 - 0.5
    }

    /// Intrinsics of a crop window resampled to `out_width × out_height` pixels.
    ///
    /// The window's top-left pixel edge is at image coordinates `(x0, y0)` (so a window over the
    /// whole image has `x0 = y0 = −½`) and it spans `width × height` source pixels. Rendering
    /// with the returned intrinsics draws the window directly at the output resolution.
    pub fn cropped(
        &self,
        x0: f64,
        y0: f64,
        width: f64,
        height: f64,
        out_width: u32,
        out_height: u32,
    ) -> Intrinsics {
        let sx = out_width as f64 / width;
        let sy = out_height as f64 / height;
        Intrinsics {
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx - x0) * sx - 0.5,
            cy: (self.cy - y0) * sy - 0.5,
            width: out_width,
            height: out_height,
        }
    }

    /// Number of pixels.
    pub fn pixel_count(&self) -> usize {
        self.width as usize * self.height as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn a_ray_through_a_points_image_passes_through_it() {
        let k = Intrinsics::new(600.0, 610.0, 319.5, 239.5, 640, 480);
        let p = Point3::new(0.05, -0.02, 0.7);
        let uv = k.project(&p).unwrap();
        assert!(k.ray_distance(uv.x, uv.y, &p) < 1e-12);
        // 6 px to the side at 0.7 m: 6 × 0.7 / 600 = 7 mm off (to first order).
        let d = k.ray_distance(uv.x + 6.0, uv.y, &p);
        assert!((d - 0.007).abs() < 2e-4, "{d}");
    }

    #[test]
    fn project_back_project_round_trip() {
        let k = Intrinsics::new(600.0, 610.0, 319.5, 239.5, 640, 480);
        let p = Point3::new(0.05, -0.02, 0.7);
        let uv = k.project(&p).unwrap();
        assert_relative_eq!(k.back_project(uv.x, uv.y, p.z), p, epsilon = 1e-12);
        assert!(k.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
        assert_eq!(Intrinsics::from_k(&k.to_k(), 640, 480), k);
    }

    #[test]
    fn crop_maps_pixels_like_the_window() {
        let k = Intrinsics::new(600.0, 600.0, 320.0, 240.0, 640, 480);
        // A 80×80 window starting at pixel edge (99.5, 49.5), resampled to 160×160.
        let c = k.cropped(99.5, 49.5, 80.0, 80.0, 160, 160);
        let p = Point3::new(0.01, 0.02, 0.5);
        let uv = k.project(&p).unwrap();
        let uv_crop = c.project(&p).unwrap();
        assert_relative_eq!(uv_crop.x, (uv.x - 99.5) * 2.0 - 0.5, epsilon = 1e-9);
        assert_relative_eq!(uv_crop.y, (uv.y - 49.5) * 2.0 - 0.5, epsilon = 1e-9);
        // The whole image as a window, same size: identity.
        let same = k.cropped(-0.5, -0.5, 640.0, 480.0, 640, 480);
        assert_relative_eq!(same.cx, k.cx, epsilon = 1e-12);
    }
}
