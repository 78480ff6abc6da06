//! Planes and their robust fit (RANSAC), for support-plane removal: the table or bin floor
//! under the part.

use nalgebra::{Point3, Vector3};

use super::Intrinsics;
use crate::imaging::{DepthImage, median};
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

/// The widest support-plane band the segmenters try, per squared metre of depth (see
/// [`support`]): 4 mm at 1 m, 19 mm at 2.2 m — about 2.5 σ of a Kinect's depth noise there —
/// and under the 2 mm base band nearer than 0.7 m, where a thin part's height above the table
/// would vanish in a wider band.
pub const SEGMENTER_WIDEST_PER_M2: f32 = 0.004;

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

/// How far (pixels) from its centre [`support`] samples the depth for a region of
/// `radius_px`.
pub fn reach(radius_px: f64) -> f64 {
    (radius_px * 2.5).max(20.0)
}

/// The plane the parts around `center` stand on (the table, a bin's floor), from the measured
/// depth within [`reach`] of it (2.5 × `radius_px`, pixels), with its band's half-width: at least
/// `base_tolerance_m`, wider for noisy depth (2.5 robust σ of the points near the plane). The
/// normal points towards the camera, so a positive distance is in front of the support.
///
/// Where no plane holds a good share of the surroundings within `base_tolerance_m`, the fit is
/// tried again with the tolerance doubled, while it stays within `widest_per_m2` × the square
/// of the median depth there: a triangulating sensor's noise grows with z² (a Kinect's σ is
/// 1.4 mm at 1 m, 7 mm at 2.2 m, where its 11-bit disparity steps lie 15 mm apart), which scatters a
/// far table over more than the base band. `widest_per_m2` 0 keeps the base tolerance.
/// `None` where no plane holds a good share of the surroundings.
pub fn support(
    k: &Intrinsics,
    depth: &DepthImage,
    center: (f64, f64),
    radius_px: f64,
    base_tolerance_m: f32,
    widest_per_m2: f32,
) -> Option<(Plane, f32)> {
    // The measured points on a grid of `step` pixels, with their cell on it.
    let mut pts = Vec::new();
    let mut cells = Vec::new();
    let r = reach(radius_px);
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
                cells.push(((x - cx + ri) / step, (y - cy + ri) / step));
            }
        }
    }
    let cells_across = (2 * ri / step + 1) as usize;
    let widest = if widest_per_m2 > 0.0 && !pts.is_empty() {
        widest_per_m2 * (median(pts.iter().map(|p| p.z).collect()) as f32).powi(2)
    } else {
        0.0
    };
    let mut rng = Rng::new(pts.len() as u64);
    let mut candidates = pts;
    // The support is the plane with the parts in front of it: a plane through the tops of
    // several parts has the floor behind it, seen between them, so look again behind it
    // (twice at most). The floor beyond a table's edge lies behind the table but not between
    // its points: the table is the support.
    for _ in 0..3 {
        let mut base = base_tolerance_m;
        let behind = loop {
            let (plane, inliers) = ransac(&candidates, base, 80, &mut rng)?;
            // A support plane holds a good share of the surroundings.
            let holds = inliers * 5 > candidates.len();
            let mut behind = (Vec::new(), Vec::new());
            if holds {
                let (plane, tol) = facing_camera(&candidates, plane, base);
                let side = |p: &Point3<f32>| {
                    let d = plane.distance(p);
                    if d < -tol {
                        Side::Behind
                    } else if d <= tol {
                        Side::On
                    } else {
                        Side::Front
                    }
                };
                let sides: Vec<Side> = candidates.iter().map(side).collect();
                let between = behind_between(&sides, &cells, cells_across);
                if between * 7 < candidates.len() {
                    return Some((plane, tol));
                }
                behind = candidates
                    .iter()
                    .zip(&cells)
                    .zip(&sides)
                    .filter(|(_, s)| **s == Side::Behind)
                    .map(|((p, c), _)| (*p, *c))
                    .unzip();
            }
            // Too few points in the band, or too many behind it: noisier depth than the
            // band, or a plane through one of its quantisation steps.
            if 2.0 * base <= widest {
                base *= 2.0;
            } else if holds {
                break behind;
            } else {
                return None;
            }
        };
        (candidates, cells) = behind;
    }
    None
}

/// Where a sampled point lies against a plane's band.
#[derive(Clone, Copy, PartialEq)]
enum Side {
    Behind,
    On,
    Front,
}

/// How many of the points behind a plane (`sides`, their grid cells `cells` on a grid
/// `across` cells wide) lie between points on it along their grid row or column: the floor
/// seen between parts, not beyond the plane's edge.
fn behind_between(sides: &[Side], cells: &[(i64, i64)], across: usize) -> usize {
    // Per row and per column, the first and last cell on the plane.
    let mut rows = vec![(i64::MAX, i64::MIN); across];
    let mut cols = vec![(i64::MAX, i64::MIN); across];
    for (&(x, y), _) in cells.iter().zip(sides).filter(|(_, s)| **s == Side::On) {
        let (row, col) = (&mut rows[y as usize], &mut cols[x as usize]);
        *row = (row.0.min(x), row.1.max(x));
        *col = (col.0.min(y), col.1.max(y));
    }
    let within = |(lo, hi): (i64, i64), v: i64| lo < v && v < hi;
    cells
        .iter()
        .zip(sides)
        .filter(|&(&(x, y), s)| {
            *s == Side::Behind && (within(rows[y as usize], x) || within(cols[x as usize], y))
        })
        .count()
}

/// `plane` turned towards the camera, with its band: at least `base`, wider for noisy depth.
fn facing_camera(points: &[Point3<f32>], plane: Plane, base: f32) -> (Plane, f32) {
    // Noise grows with z²: widen the band to 2.5 robust σ of the points near the plane.
    let mad = median(
        points
            .iter()
            .map(|p| plane.distance(p).abs())
            .filter(|d| *d <= 2.0 * base)
            .collect(),
    ) as f32;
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
    (plane, tol)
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

    /// A table seen from `distance` metres at 35° (as `hw-sim render` places it), through a
    /// coarse Kinect-like sensor: disparity in 1/2 px steps of a 75 mm × 580 px stereo pair
    /// (56 mm apart at 2.2 m), noise σ 1.2 mm per m², and a 60 mm box standing at the centre.
    fn kinect_table(distance: f64, rng: &mut Rng) -> (Intrinsics, DepthImage, Plane) {
        let k = Intrinsics::new(580.0, 580.0, 319.5, 239.5, 640, 480);
        let tilt = 35f64.to_radians();
        let normal = Vector3::new(0.0, -tilt.cos(), -tilt.sin());
        let centre = Vector3::new(0.0, 0.0, distance);
        let table = Plane {
            normal: normal.cast(),
            offset: normal.dot(&centre) as f32,
        };
        let bf = 0.075 * 580.0;
        let mut depth = DepthImage::new(k.width, k.height);
        for v in 0..k.height {
            for u in 0..k.width {
                let ray = Vector3::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0);
                let mut z = normal.dot(&centre) / normal.dot(&ray);
                let (du, dv) = (u as f64 - k.cx, v as f64 - k.cy);
                if du.abs() < 25.0 && dv.abs() < 25.0 {
                    // The box's top, 60 mm towards the camera along the table's normal.
                    z = (normal.dot(&centre) + 0.06) / normal.dot(&ray);
                }
                z += rng.normal() * 0.0012 * z * z;
                let disparity = (bf / z * 2.0).round() / 2.0;
                depth.data[(v * k.width + u) as usize] = (bf / disparity) as f32;
            }
        }
        (k, depth, table)
    }

    #[test]
    fn a_far_quantised_table_is_found_with_a_band_its_noise_needs() {
        let (k, depth, table) = kinect_table(2.2, &mut Rng::new(5));
        let centre = (319.5, 239.5);
        assert_eq!(support(&k, &depth, centre, 40.0, 0.002, 0.0), None);
        let (plane, band) = support(&k, &depth, centre, 40.0, 0.002, SEGMENTER_WIDEST_PER_M2)
            .expect("the table, in a wider band");
        assert!(plane.normal.dot(&table.normal).abs() > 0.999, "{plane:?}");
        // Wider than the base band's widest try (4 mm: the RANSAC at 2 mm found nothing), and
        // the box's top, 60 mm above the table, stays off it.
        assert!(band > 0.004, "{band}");
        let top = k.back_project(319.5, 239.5, depth.get(320, 240).unwrap() as f64);
        assert!(plane.distance(&top.cast()) > band, "{band}");
    }

    /// Noise-free depth of a 35° tilted plane `distance` metres along the optical axis, and
    /// a plane `drop` metres behind it (farther along its normal) where `beyond(u, v)`.
    fn two_planes(
        distance: f64,
        drop: f64,
        beyond: impl Fn(u32, u32) -> bool,
    ) -> (Intrinsics, DepthImage, Plane) {
        let k = Intrinsics::new(580.0, 580.0, 319.5, 239.5, 640, 480);
        let tilt = 35f64.to_radians();
        let normal = Vector3::new(0.0, -tilt.cos(), -tilt.sin());
        let offset = normal.dot(&Vector3::new(0.0, 0.0, distance));
        let mut depth = DepthImage::new(k.width, k.height);
        for v in 0..k.height {
            for u in 0..k.width {
                let ray = Vector3::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0);
                let d = if beyond(u, v) { offset - drop } else { offset };
                depth.data[(v * k.width + u) as usize] = (d / normal.dot(&ray)) as f32;
            }
        }
        let near = Plane {
            normal: normal.cast(),
            offset: offset as f32,
        };
        (k, depth, near)
    }

    /// A table whose front edge crosses the surroundings, the floor 0.7 m below it beyond:
    /// the floor lies behind the table on a quarter of them, but beyond its edge, not between
    /// its points: the table is the support (the real YCB-Video desk and round table, where
    /// the floor was taken for it and the ring of every part on them spilled).
    #[test]
    fn the_floor_beyond_a_tables_edge_is_not_the_support() {
        let (k, depth, table) = two_planes(0.6, 0.7, |_, v| v > 300);
        let (plane, _) = support(&k, &depth, (319.5, 239.5), 40.0, 0.002, 0.0).unwrap();
        assert!(
            (plane.offset.abs() - table.offset.abs()).abs() < 0.002,
            "{plane:?}"
        );
    }

    /// Boxes packed on the floor, their tops in one plane over two thirds of the view and
    /// the floor seen between them: the tops are not the support, the floor behind is.
    #[test]
    fn the_floor_between_parts_with_their_tops_in_a_plane_is_the_support() {
        let gap = |c: u32| c % 62 >= 50;
        let (k, depth, tops) = two_planes(0.6, 0.03, |u, v| gap(u) || gap(v));
        let (plane, _) = support(&k, &depth, (319.5, 239.5), 40.0, 0.002, 0.0).unwrap();
        assert!(
            (plane.offset.abs() - (tops.offset.abs() + 0.03)).abs() < 0.002,
            "{plane:?} {tops:?}"
        );
    }

    #[test]
    fn a_near_table_is_found_in_the_base_band_as_before() {
        let (k, depth, _) = kinect_table(0.45, &mut Rng::new(5));
        let fixed = support(&k, &depth, (319.5, 239.5), 40.0, 0.002, 0.0);
        assert!(fixed.is_some());
        let widening = support(
            &k,
            &depth,
            (319.5, 239.5),
            40.0,
            0.002,
            SEGMENTER_WIDEST_PER_M2,
        );
        assert_eq!(widening, fixed);
    }
}
