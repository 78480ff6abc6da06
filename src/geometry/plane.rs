//! Planes and their robust fit (RANSAC), for support-plane removal: the table or bin floor
//! under the part.

use nalgebra::{Point3, Vector3};

use crate::rng::Rng;

/// The plane `normal · p = offset` (unit normal).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plane {
    /// Unit normal.
    pub normal: Vector3<f32>,
    /// Signed offset along the normal, metres.
    pub offset: f32,
}

impl Plane {
    /// Through three points; `None` when they are (nearly) collinear.
    pub fn through(a: &Point3<f32>, b: &Point3<f32>, c: &Point3<f32>) -> Option<Plane> {
        let n = (b - a).cross(&(c - a));
        let len = n.norm();
        if len < 1e-12 {
            return None;
        }
        let normal = n / len;
        Some(Plane {
            normal,
            offset: normal.dot(&a.coords),
        })
    }

    /// Signed distance of `p`, metres.
    pub fn distance(&self, p: &Point3<f32>) -> f32 {
        self.normal.dot(&p.coords) - self.offset
    }
}

/// The plane with the most points within `tolerance_m`, by `iterations` RANSAC trials drawn
/// from `rng`; with its inlier count. `None` for fewer than 3 points.
pub fn ransac(
    points: &[Point3<f32>],
    tolerance_m: f32,
    iterations: u32,
    rng: &mut Rng,
) -> Option<(Plane, usize)> {
    if points.len() < 3 {
        return None;
    }
    let mut best: Option<(Plane, usize)> = None;
    for _ in 0..iterations {
        let (i, j, k) = (
            rng.below(points.len()),
            rng.below(points.len()),
            rng.below(points.len()),
        );
        let Some(plane) = Plane::through(&points[i], &points[j], &points[k]) else {
            continue;
        };
        let count = points
            .iter()
            .filter(|p| plane.distance(p).abs() <= tolerance_m)
            .count();
        if best.is_none_or(|b| count > b.1) {
            best = Some((plane, count));
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_the_floor_among_clutter() {
        let mut rng = Rng::new(2);
        let mut pts: Vec<Point3<f32>> = (0..700)
            .map(|_| {
                Point3::new(
                    rng.range(-0.2, 0.2) as f32,
                    rng.range(-0.2, 0.2) as f32,
                    0.5 + rng.normal() as f32 * 0.0005,
                )
            })
            .collect();
        pts.extend((0..300).map(|_| {
            Point3::new(
                rng.range(-0.05, 0.05) as f32,
                rng.range(-0.05, 0.05) as f32,
                rng.range(0.40, 0.49) as f32,
            )
        }));
        let (plane, inliers) = ransac(&pts, 0.002, 100, &mut Rng::new(3)).unwrap();
        assert!(inliers >= 690, "{inliers}");
        assert!(plane.normal.z.abs() > 0.999 && (plane.offset.abs() - 0.5).abs() < 0.002);
    }
}
