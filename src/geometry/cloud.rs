//! Depth image → organised point cloud and normals.

use nalgebra::{Point3, Vector3};

use super::Intrinsics;
use crate::imaging::DepthImage;

/// Camera-frame points laid out like the depth image they came from; invalid pixels are `None`.
#[derive(Clone, Debug)]
pub struct OrganizedCloud {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Row-major points, metres, camera frame.
    pub points: Vec<Option<Point3<f32>>>,
}

impl OrganizedCloud {
    /// Back-projects every valid depth pixel. The depth image and `k` must have the same size.
    pub fn from_depth(depth: &DepthImage, k: &Intrinsics) -> Self {
        debug_assert_eq!((depth.width, depth.height), (k.width, k.height));
        let mut points = Vec::with_capacity(depth.data.len());
        for y in 0..depth.height {
            for x in 0..depth.width {
                points.push(
                    depth
                        .get(x, y)
                        .map(|z| k.back_project(x as f64, y as f64, z as f64).cast::<f32>()),
                );
            }
        }
        OrganizedCloud {
            width: depth.width,
            height: depth.height,
            points,
        }
    }

    /// Point at pixel `(x, y)`.
    pub fn get(&self, x: i64, y: i64) -> Option<Point3<f32>> {
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return None;
        }
        self.points[(y * self.width as i64 + x) as usize]
    }

    /// Unit normals by central differences, oriented towards the camera. A pixel gets no normal
    /// when a neighbour is missing or lies further than `max_jump` (relative to its depth, e.g.
    /// 0.05) in depth, so normals never straddle a depth discontinuity.
    pub fn normals(&self, max_jump: f32) -> Vec<Option<Vector3<f32>>> {
        let mut out = Vec::with_capacity(self.points.len());
        for y in 0..self.height as i64 {
            for x in 0..self.width as i64 {
                out.push(self.normal_at(x, y, max_jump));
            }
        }
        out
    }

    fn normal_at(&self, x: i64, y: i64, max_jump: f32) -> Option<Vector3<f32>> {
        let p = self.get(x, y)?;
        let near = |q: Option<Point3<f32>>| q.filter(|q| (q.z - p.z).abs() <= max_jump * p.z);
        let (l, r) = (near(self.get(x - 1, y))?, near(self.get(x + 1, y))?);
        let (u, d) = (near(self.get(x, y - 1))?, near(self.get(x, y + 1))?);
        let n = (r - l).cross(&(d - u));
        let norm = n.norm();
        if norm <= f32::EPSILON {
            return None;
        }
        let n = n / norm;
        Some(if n.dot(&p.coords) > 0.0 { -n } else { n })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fronto_parallel_plane_has_normal_towards_camera() {
        let k = Intrinsics::new(500.0, 500.0, 16.0, 12.0, 32, 24);
        let depth = DepthImage {
            width: 32,
            height: 24,
            data: vec![0.8; 32 * 24],
        };
        let cloud = OrganizedCloud::from_depth(&depth, &k);
        let p = cloud.get(16, 12).unwrap();
        assert!((p.x.abs() + p.y.abs()) < 1e-6 && (p.z - 0.8).abs() < 1e-6);
        let n = cloud.normals(0.05)[12 * 32 + 16].unwrap();
        assert!((n - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-5);
        assert!(
            cloud.normals(0.05)[0].is_none(),
            "border pixels lack neighbours"
        );
    }
}
