//! ORB-style matching of the stored reference against a frame: FAST-9 corners on an image
//! pyramid (scale step 1.25, 6 levels, so a part at 0.5–2× the reference size is matched),
//! orientation from the intensity centroid, 256-bit rotated BRIEF on a 5×5 box-smoothed image,
//! Hamming distance with the ratio test, and RANSAC on a similarity transform (rotation, scale,
//! translation: the 2-point model is robust with the few dozen matches a small part gives; a
//! full homography needs four). The reference's most interior pixel, mapped through the
//! transform, becomes the prompt, followed by inlier points spread over the part. Too few
//! inliers (or too small a share of the matches) is "not found": no prompt on clutter.

use nalgebra::{Point2, Vector2};

use crate::imaging::Mask;
use crate::rng::Rng;

/// Settings of the ORB matcher.
#[derive(Clone, Debug)]
pub struct OrbParams {
    /// FAST intensity threshold.
    pub fast_threshold: i16,
    /// Most keypoints kept per image.
    pub max_keypoints: usize,
    /// Pyramid levels.
    pub levels: usize,
    /// Scale between levels.
    pub scale_step: f64,
    /// Lowe's ratio.
    pub ratio: f64,
    /// Inlier distance, pixels at full resolution.
    pub inlier_px: f64,
    /// Fewest inliers for "found".
    pub min_inliers: usize,
}

impl Default for OrbParams {
    fn default() -> Self {
        OrbParams {
            fast_threshold: 18,
            max_keypoints: 800,
            levels: 6,
            scale_step: 1.25,
            ratio: 0.8,
            inlier_px: 4.0,
            min_inliers: 8,
        }
    }
}

/// A keypoint with its descriptor, in full-resolution pixels.
#[derive(Clone, Debug)]
pub struct Feature {
    /// Position, full-resolution pixels.
    pub at: Point2<f64>,
    /// Orientation, radians.
    pub angle: f64,
    /// Pyramid scale (1 = full resolution).
    pub scale: f64,
    /// 256-bit descriptor.
    pub bits: [u64; 4],
}

const PATCH: i32 = 15;
const CIRCLE: [(i32, i32); 16] = [
    (0, -3),
    (1, -3),
    (2, -2),
    (3, -1),
    (3, 0),
    (3, 1),
    (2, 2),
    (1, 3),
    (0, 3),
    (-1, 3),
    (-2, 2),
    (-3, 1),
    (-3, 0),
    (-3, -1),
    (-2, -2),
    (-1, -3),
];

struct Gray {
    w: i32,
    h: i32,
    v: Vec<i16>,
}

impl Gray {
    fn at(&self, x: i32, y: i32) -> i16 {
        self.v[(y.clamp(0, self.h - 1) * self.w + x.clamp(0, self.w - 1)) as usize]
    }

    fn from_rgb(img: &image::RgbImage) -> Gray {
        Gray {
            w: img.width() as i32,
            h: img.height() as i32,
            v: img
                .pixels()
                .map(|p| ((77 * p[0] as u32 + 150 * p[1] as u32 + 29 * p[2] as u32) >> 8) as i16)
                .collect(),
        }
    }

    /// Bilinear resampling to `w`×`h` (each level is at most 1.25× smaller than the one it
    /// comes from, so bilinear does not alias).
    fn resized(&self, w: i32, h: i32) -> Gray {
        let (sx, sy) = (self.w as f64 / w as f64, self.h as f64 / h as f64);
        let mut v = Vec::with_capacity((w * h) as usize);
        for y in 0..h {
            let fy = ((y as f64 + 0.5) * sy - 0.5).max(0.0);
            let (y0, ty) = (fy as i32, fy.fract());
            for x in 0..w {
                let fx = ((x as f64 + 0.5) * sx - 0.5).max(0.0);
                let (x0, tx) = (fx as i32, fx.fract());
                let top = self.at(x0, y0) as f64 * (1.0 - tx) + self.at(x0 + 1, y0) as f64 * tx;
                let bottom =
                    self.at(x0, y0 + 1) as f64 * (1.0 - tx) + self.at(x0 + 1, y0 + 1) as f64 * tx;
                v.push((top * (1.0 - ty) + bottom * ty).round() as i16);
            }
        }
        Gray { w, h, v }
    }

    /// 5×5 box blur (what BRIEF compares), from an integral image.
    fn smoothed(&self) -> Gray {
        let (w, h) = (self.w as usize, self.h as usize);
        let mut integral = vec![0i32; (w + 1) * (h + 1)];
        for y in 0..h {
            let mut row = 0i32;
            for x in 0..w {
                row += self.v[y * w + x] as i32;
                integral[(y + 1) * (w + 1) + x + 1] = integral[y * (w + 1) + x + 1] + row;
            }
        }
        let mut v = vec![0i16; self.v.len()];
        for y in 0..h {
            let (y0, y1) = (y.saturating_sub(2), (y + 3).min(h));
            for x in 0..w {
                let (x0, x1) = (x.saturating_sub(2), (x + 3).min(w));
                let sum = integral[y1 * (w + 1) + x1]
                    - integral[y0 * (w + 1) + x1]
                    - integral[y1 * (w + 1) + x0]
                    + integral[y0 * (w + 1) + x0];
                v[y * w + x] = (sum / ((y1 - y0) * (x1 - x0)) as i32) as i16;
            }
        }
        Gray {
            w: self.w,
            h: self.h,
            v,
        }
    }
}

/// FAST-9 corners with a score (sum of the arc's contrast), 3×3 non-maximum suppression.
fn fast(g: &Gray, t: i16, allowed: &dyn Fn(i32, i32) -> bool) -> Vec<(i32, i32, i32)> {
    let margin = PATCH + 3;
    let mut score = vec![0i32; g.v.len()];
    for y in margin..g.h - margin {
        for x in margin..g.w - margin {
            if !allowed(x, y) {
                continue;
            }
            let c = g.at(x, y);
            let brighter = |v: i16| v > c + t;
            let darker = |v: i16| v < c - t;
            // Quick rejection on the four compass points: a run of 9 covers at least two.
            let compass = [
                g.at(x, y - 3),
                g.at(x + 3, y),
                g.at(x, y + 3),
                g.at(x - 3, y),
            ];
            if compass.iter().filter(|&&v| brighter(v)).count() < 2
                && compass.iter().filter(|&&v| darker(v)).count() < 2
            {
                continue;
            }
            let ring: [i16; 16] = CIRCLE.map(|(dx, dy)| g.at(x + dx, y + dy));
            let mut best = 0;
            for test in [&brighter as &dyn Fn(i16) -> bool, &darker] {
                let mut run = 0;
                for i in 0..25 {
                    if test(ring[i % 16]) {
                        run += 1;
                        if run >= 9 {
                            best = ring.iter().map(|&v| (v - c).abs() as i32 - t as i32).sum();
                            break;
                        }
                    } else {
                        run = 0;
                    }
                }
            }
            score[(y * g.w + x) as usize] = best;
        }
    }
    let mut out = Vec::new();
    for y in margin..g.h - margin {
        for x in margin..g.w - margin {
            let s = score[(y * g.w + x) as usize];
            if s > 0
                && (-1..=1).all(|dy| {
                    (-1..=1).all(|dx| {
                        (dx == 0 && dy == 0) || score[((y + dy) * g.w + x + dx) as usize] <= s
                    })
                })
            {
                out.push((x, y, s));
            }
        }
    }
    out
}

/// The intensity-centroid orientation of the patch at (x, y).
fn orientation(g: &Gray, x: i32, y: i32) -> f64 {
    let (mut m10, mut m01) = (0i64, 0i64);
    for dy in -PATCH..=PATCH {
        for dx in -PATCH..=PATCH {
            if dx * dx + dy * dy <= PATCH * PATCH {
                let v = g.at(x + dx, y + dy) as i64;
                m10 += dx as i64 * v;
                m01 += dy as i64 * v;
            }
        }
    }
    (m01 as f64).atan2(m10 as f64)
}

/// The 256 test pairs of rotated BRIEF: a fixed, seeded Gaussian pattern within the patch.
fn pattern() -> Vec<[(f64, f64); 2]> {
    let mut rng = Rng::new(0x0b1e_f00d);
    let s = PATCH as f64 / 2.5;
    let lim = (PATCH - 2) as f64;
    let mut p = || (rng.normal() * s).clamp(-lim, lim);
    (0..256).map(|_| [(p(), p()), (p(), p())]).collect()
}

/// Features of `img` (only where `mask` holds, when given), over the pyramid.
pub fn features(img: &image::RgbImage, mask: Option<&Mask>, params: &OrbParams) -> Vec<Feature> {
    let base = Gray::from_rgb(img);
    let pairs = pattern();
    let mut all = Vec::new();
    for level in 0..params.levels {
        let scale = params.scale_step.powi(level as i32);
        let (w, h) = (
            (base.w as f64 / scale).round() as i32,
            (base.h as f64 / scale).round() as i32,
        );
        if w < 2 * (PATCH + 4) || h < 2 * (PATCH + 4) {
            break;
        }
        let g = if level == 0 {
            Gray {
                w: base.w,
                h: base.h,
                v: base.v.clone(),
            }
        } else {
            base.resized(w, h)
        };
        let smooth = g.smoothed();
        let allowed = |x: i32, y: i32| {
            mask.is_none_or(|m| {
                let (fx, fy) = ((x as f64 * scale) as u32, (y as f64 * scale) as u32);
                fx < m.width && fy < m.height && m.get(fx, fy)
            })
        };
        let mut corners = fast(&g, params.fast_threshold, &allowed);
        corners.sort_by_key(|c| std::cmp::Reverse(c.2));
        // Fewer keypoints at the coarser levels (their area is smaller).
        let quota = ((params.max_keypoints as f64) / scale.powi(2) / 2.5).ceil() as usize;
        for &(x, y, _) in corners.iter().take(quota.max(20)) {
            let angle = orientation(&g, x, y);
            let (c, s) = (angle.cos(), angle.sin());
            let mut bits = [0u64; 4];
            for (i, [(ax, ay), (bx, by)]) in pairs.iter().enumerate() {
                let rot = |px: f64, py: f64| {
                    (
                        x + (c * px - s * py).round() as i32,
                        y + (s * px + c * py).round() as i32,
                    )
                };
                let (p, q) = (rot(*ax, *ay), rot(*bx, *by));
                if smooth.at(p.0, p.1) < smooth.at(q.0, q.1) {
                    bits[i / 64] |= 1 << (i % 64);
                }
            }
            all.push(Feature {
                at: Point2::new(x as f64 * scale, y as f64 * scale),
                angle,
                scale,
                bits,
            });
        }
    }
    all
}

fn hamming(a: &[u64; 4], b: &[u64; 4]) -> u32 {
    a.iter().zip(b).map(|(x, y)| (x ^ y).count_ones()).sum()
}

/// Ratio-test matches from `a` to `b`: (index in a, index in b).
pub fn match_features(a: &[Feature], b: &[Feature], ratio: f64) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    for (i, fa) in a.iter().enumerate() {
        let (mut best, mut second, mut at) = (u32::MAX, u32::MAX, 0);
        for (j, fb) in b.iter().enumerate() {
            let d = hamming(&fa.bits, &fb.bits);
            if d < best {
                second = best;
                best = d;
                at = j;
            } else if d < second {
                second = d;
            }
        }
        if best < 80 && (best as f64) < ratio * second as f64 {
            out.push((i, at));
        }
    }
    out
}

/// A similarity transform x' = s R x + t.
#[derive(Clone, Copy, Debug)]
pub struct Similarity {
    /// Scale.
    pub scale: f64,
    /// Rotation, radians.
    pub angle: f64,
    /// Translation, pixels.
    pub t: Vector2<f64>,
}

impl Similarity {
    /// Applies the transform.
    pub fn apply(&self, p: &Point2<f64>) -> Point2<f64> {
        let (c, s) = (self.angle.cos(), self.angle.sin());
        Point2::new(
            self.scale * (c * p.x - s * p.y) + self.t.x,
            self.scale * (s * p.x + c * p.y) + self.t.y,
        )
    }

    /// `self` after `inner`: p ↦ self(inner(p)).
    pub fn after(&self, inner: &Similarity) -> Similarity {
        Similarity {
            scale: self.scale * inner.scale,
            angle: self.angle + inner.angle,
            t: self.apply(&Point2::from(inner.t)).coords,
        }
    }

    fn from_pairs(
        a0: &Point2<f64>,
        a1: &Point2<f64>,
        b0: &Point2<f64>,
        b1: &Point2<f64>,
    ) -> Option<Self> {
        let (da, db) = (a1 - a0, b1 - b0);
        let na = da.norm();
        if na < 3.0 {
            return None;
        }
        let scale = db.norm() / na;
        let angle = db.y.atan2(db.x) - da.y.atan2(da.x);
        let mut s = Similarity {
            scale,
            angle,
            t: Vector2::zeros(),
        };
        s.t = b0.coords - s.apply(a0).coords;
        Some(s)
    }
}

/// RANSAC over the matches: the similarity with the most inliers and those inliers.
pub fn ransac_similarity(
    a: &[Feature],
    b: &[Feature],
    matches: &[(usize, usize)],
    inlier_px: f64,
    rng: &mut Rng,
) -> Option<(Similarity, Vec<(usize, usize)>)> {
    let pa: Vec<Point2<f64>> = a.iter().map(|f| f.at).collect();
    let pb: Vec<Point2<f64>> = b.iter().map(|f| f.at).collect();
    let tol: Vec<f64> = b.iter().map(|f| inlier_px * f.scale).collect();
    ransac_points(&pa, &pb, &tol, matches, ANY_SCALE, rng)
}

/// Scales a feature match may have when nothing tells the part's size.
pub const ANY_SCALE: std::ops::RangeInclusive<f64> = 0.3..=3.5;

/// RANSAC on point matches `a[i] ↔ b[j]`; match (i, j) is an inlier when the transform puts
/// `a[i]` within `tol[j]` of `b[j]`. Hypotheses with a scale outside `scales` are refused (a
/// known size then picks the part over a look-alike of another size).
pub fn ransac_points(
    a: &[Point2<f64>],
    b: &[Point2<f64>],
    tol: &[f64],
    matches: &[(usize, usize)],
    scales: std::ops::RangeInclusive<f64>,
    rng: &mut Rng,
) -> Option<(Similarity, Vec<(usize, usize)>)> {
    if matches.len() < 2 {
        return None;
    }
    let inliers_of = |s: &Similarity| {
        matches
            .iter()
            .copied()
            .filter(|m| (s.apply(&a[m.0]) - b[m.1]).norm() < tol[m.1])
            .collect::<Vec<_>>()
    };
    let mut best: Option<(Similarity, usize)> = None;
    for _ in 0..400 {
        let (i, j) = (rng.below(matches.len()), rng.below(matches.len()));
        if i == j {
            continue;
        }
        let (m0, m1) = (matches[i], matches[j]);
        let Some(s) = Similarity::from_pairs(&a[m0.0], &a[m1.0], &b[m0.1], &b[m1.1]) else {
            continue;
        };
        if !scales.contains(&s.scale) {
            continue;
        }
        let n = inliers_of(&s).len();
        if best.is_none_or(|(_, k)| n > k) {
            best = Some((s, n));
        }
    }
    let (s, _) = best?;
    Some((s, inliers_of(&s)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_similarity_after_another_applies_both_in_order() {
        let inner = Similarity {
            scale: 2.0,
            angle: 0.3,
            t: Vector2::new(5.0, -1.0),
        };
        let outer = Similarity {
            scale: 0.25,
            angle: -1.1,
            t: Vector2::new(-7.0, 4.0),
        };
        let both = outer.after(&inner);
        for p in [
            Point2::new(0.0, 0.0),
            Point2::new(3.0, -8.0),
            Point2::new(120.0, 45.0),
        ] {
            let (a, b) = (both.apply(&p), outer.apply(&inner.apply(&p)));
            assert!((a - b).norm() < 1e-9, "{a} vs {b}");
        }
    }
}
