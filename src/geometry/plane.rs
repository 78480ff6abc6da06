//! Planes and their robust fit (RANSAC), for support-plane removal: the table or bin floor
//! under the part.

use nalgebra::{Point3, Vector3};

use super::Intrinsics;
use crate::imaging::DepthImage;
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

/// The plane the parts around `center` stand on (the table, a bin's floor), from the measured
/// depth within 2.5 × `radius_px` of it (pixels), with its band's half-width: at least
/// `base_tolerance_m`, wider for noisy depth (2.5 robust σ of the points near the plane). The
/// normal points towards the camera, so a positive distance is in front of the support.
/// `None` where no plane holds a good share of the surroundings.
pub fn support(
    k: &Intrinsics,
    depth: &DepthImage,
    center: (f64, f64),
    radius_px: f64,
    base_tolerance_m: f32,
) -> Option<(Plane, f32)> {
    let mut pts = Vec::new();
    let r = (radius_px * 2.5).max(20.0);
    let step = ((r / 40.0).ceil() as i64).max(1);
    let (cx, cy) = (center.0 as i64, center.1 as i64);
    let ri = r as i64;
    for y in (cy - ri..=cy + ri).step_by(step as usize) {
        for x in (cx - ri..=cx + ri).step_by(step as usize) {
            if x < 0 || y < 0 || x >= k.width as i64 || y >= k.height as i64 {
                continue;
            }
            if let Some(z) = depth.get(x as u32, y as u32) {
                pts.push(k.back_project(x as f64, y as f64, z as f64).cast::<f32>());
            }
        }
    }
    let base = base_tolerance_m;
    let mut rng = Rng::new(pts.len() as u64);
    let mut candidates = pts;
    // The support is the plane with the parts in front of it: a plane through the tops of
    // several parts has the floor behind it, so look again behind it (twice at most).
    for _ in 0..3 {
        let (plane, inliers) = ransac(&candidates, base, 80, &mut rng)?;
        // A support plane holds a good share of the surroundings.
        if inliers * 5 <= candidates.len() {
            return None;
        }
        // Noise grows with z²: widen the band to 2.5 robust σ of the points near the plane.
        let mut res: Vec<f32> = candidates
            .iter()
            .map(|p| plane.distance(p).abs())
            .filter(|d| *d <= 2.0 * base)
            .collect();
        let mid = res.len() / 2;
        let mad = *res.select_nth_unstable_by(mid, f32::total_cmp).1;
        let tol = (2.5 * 1.4826 * mad).max(base);
        // Towards the camera (the origin, at distance -offset).
        let plane = if plane.offset >= 0.0 {
            Plane {
                normal: -plane.normal,
                offset: -plane.offset,
            }
        } else {
            plane
        };
        let behind: Vec<Point3<f32>> = candidates
            .iter()
            .filter(|p| plane.distance(p) < -tol)
            .copied()
            .collect();
        if behind.len() * 7 < candidates.len() {
            return Some((plane, tol));
        }
        candidates = behind;
    }
    None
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
