//! ORB-style matching of the stored reference against a frame: FAST-9 corners on an image
//! pyramid (scale step 1.25, 6 levels, so a part at 0.5–2× the reference size is matched),
//! orientation from the intensity centroid, 256-bit rotated BRIEF on a 5×5 box-smoothed image
//! (the pattern rotated ahead of time to 64 orientations, as OpenCV's ORB does to 30),
//! Hamming distance with the ratio test, and RANSAC on a similarity transform (rotation, scale,
//! translation: the 2-point model is robust with the few dozen matches a small part gives; a
//! full homography needs four). The reference's most interior pixel, mapped through the
//! transform, becomes the prompt, followed by inlier points spread over the part. Too few
//! inliers (or too small a share of the matches) is "not found": no prompt on clutter.
//!
//! Cost (issue 13, `scripts/baselines.py`): every pass over the pixels (grey, pyramid, blur,
//! FAST) is integer arithmetic on whole rows that baseline x86-64 (SSE2) vectorises — 16-bit
//! lanes where the values fit, no libm rounding, no division per pixel, no clamped reads
//! inside the border margin — compiled for AVX2 as well and chosen at run time; per keypoint,
//! slices and whole words rather than ranges and bits. On the baseline frame the stage takes
//! about what OpenCV's ORB takes describing the frame alone (1.02–1.04×, same run).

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
    /// The grey image of `img`, into `v` (a kept buffer: every value is overwritten).
    #[inline(always)]
    fn from_rgb(img: &image::RgbImage, mut v: Vec<i16>) -> Gray {
        v.resize(img.as_raw().len() / 3, 0);
        for (g, p) in v.iter_mut().zip(img.as_raw().chunks_exact(3)) {
            *g = ((77 * p[0] as u32 + 150 * p[1] as u32 + 29 * p[2] as u32) >> 8) as i16;
        }
        Gray {
            w: img.width() as i32,
            h: img.height() as i32,
            v,
        }
    }

    /// Bilinear resampling to `w`×`h` (each level is at most 1.25× smaller than the one it
    /// comes from, so bilinear does not alias), in fixed point: weights in 1/256, the result
    /// rounded to the nearest level. The two rows are blended first (the products are exact
    /// integers, so the order of the two passes does not change the result). Into `v` (a kept
    /// buffer: every value is overwritten).
    #[inline(always)]
    fn resized(&self, w: i32, h: i32, mut v: Vec<i16>) -> Gray {
        let (sx, sy) = (self.w as f64 / w as f64, self.h as f64 / h as f64);
        let tap = |i: i32, scale: f64, n: i32| {
            let f = ((i as f64 + 0.5) * scale - 0.5).max(0.0);
            let i0 = f as i32;
            (
                i0.min(n - 1) as usize,
                (i0 + 1).min(n - 1) as usize,
                round((f - i0 as f64) * 256.0),
            )
        };
        // Each column's left tap and the right one's weight; the right tap is the next pixel
        // (the row is padded by a copy of its last pixel for the clamped edge).
        let (lefts, weights): (Vec<usize>, Vec<i32>) = (0..w)
            .map(|x| {
                let (x0, x1, wx) = tap(x, sx, self.w);
                (x0, if x1 == x0 { 0 } else { wx })
            })
            .unzip();
        let stride = self.w as usize;
        // 255·256 fits 16 bits: the row blend runs on u16 lanes (SSE2 has no 32-bit multiply).
        let mut blend = vec![0u16; stride + 1];
        v.resize((w * h) as usize, 0);
        for (y, out) in v.chunks_exact_mut(w as usize).enumerate() {
            let (y0, y1, wy) = tap(y as i32, sy, self.h);
            let top = &self.v[y0 * stride..(y0 + 1) * stride];
            let bottom = &self.v[y1 * stride..(y1 + 1) * stride];
            let (wt, wb) = ((256 - wy) as u16, wy as u16);
            for ((b, &t), &u) in blend.iter_mut().zip(top).zip(bottom) {
                *b = t as u16 * wt + u as u16 * wb;
            }
            blend[stride] = blend[stride - 1];
            for ((o, &x0), &wx) in out.iter_mut().zip(&lefts).zip(&weights) {
                let pair = &blend[x0..x0 + 2];
                let sum = pair[0] as i32 * (256 - wx) + pair[1] as i32 * wx;
                *o = ((sum + (1 << 15)) >> 16) as i16;
            }
        }
        Gray { w, h, v }
    }

    /// 5×5 box blur (what BRIEF compares), the window cut at the border: running sums of
    /// five rows per column, then of five columns along the row. Into `v` (a kept buffer:
    /// every value is overwritten).
    #[inline(always)]
    fn smoothed(&self, mut v: Vec<i16>) -> Gray {
        let (w, h) = (self.w as usize, self.h as usize);
        // Five rows of 0..=255 and five such columns fit 16 bits.
        let mut columns = vec![0u16; w];
        for row in self.v.chunks_exact(w).take(2) {
            columns
                .iter_mut()
                .zip(row)
                .for_each(|(c, &v)| *c += v as u16);
        }
        v.resize(self.v.len(), 0);
        for y in 0..h {
            if y + 2 < h {
                let row = &self.v[(y + 2) * w..(y + 3) * w];
                columns
                    .iter_mut()
                    .zip(row)
                    .for_each(|(c, &v)| *c += v as u16);
            }
            if y >= 3 {
                let row = &self.v[(y - 3) * w..(y - 2) * w];
                columns
                    .iter_mut()
                    .zip(row)
                    .for_each(|(c, &v)| *c -= v as u16);
            }
            let rows = ((y + 3).min(h) - y.saturating_sub(2)) as i32;
            let out = &mut v[y * w..(y + 1) * w];
            let window = |x: usize| {
                let (x0, x1) = (x.saturating_sub(2), (x + 3).min(w));
                let sum: u16 = columns[x0..x1].iter().sum();
                divide_small(sum as i32, rows * (x1 - x0) as i32)
            };
            if w < 6 {
                (0..w).for_each(|x| out[x] = window(x));
                continue;
            }
            for x in (0..2).chain(w - 2..w) {
                out[x] = window(x);
            }
            // The interior: five neighbouring column sums each, divided by the reciprocal's
            // product on 16-bit lanes (no chain from one pixel to the next, so it runs a
            // register of pixels at a time).
            let r = reciprocal_u16(rows * 5) as u32;
            for (o, c) in out[2..w - 2].iter_mut().zip(columns.windows(5)) {
                let sum = c[0] + c[1] + c[2] + c[3] + c[4];
                *o = ((sum as u32 * r) >> RECIPROCAL_SHIFT) as i16;
            }
        }
        Gray {
            w: self.w,
            h: self.h,
            v,
        }
    }
}

/// `sum / n` for 0 ≤ sum ≤ 25·255 and 1 ≤ n ≤ 25 (a box sum and its pixel count), by a
/// multiplication: ⌈2¹⁸/n⌉ errs by less than 1 per 2¹⁸, so the product's error stays below
/// sum/2¹⁸ < 1/n, which cannot carry floor(sum/n) to the next integer. An integer division
/// per pixel was half of the smoothing's time.
fn divide_small(sum: i32, n: i32) -> i16 {
    ((sum as u32 * RECIPROCALS[n as usize]) >> RECIPROCAL_SHIFT) as i16
}

const RECIPROCAL_SHIFT: u32 = 18;

/// ⌈2¹⁸/n⌉ for n = 1..=25.
const RECIPROCALS: [u32; 26] = {
    let mut r = [0u32; 26];
    let mut n = 1;
    while n < 26 {
        r[n] = (1u32 << RECIPROCAL_SHIFT).div_ceil(n as u32);
        n += 1;
    }
    r
};

/// [`RECIPROCALS`]`[n]` as 16 bits, which it fits for n ≥ 5 (a box of five rows or more), so
/// that the product with a 16-bit sum is a 16 × 16-bit multiplication.
fn reciprocal_u16(n: i32) -> u16 {
    assert!((5..=25).contains(&n), "a box of {n} pixels");
    RECIPROCALS[n as usize] as u16
}

/// `x.round()` (half away from zero) for |x| < 2³¹, without the libm call that baseline x86-64
/// makes of `f64::round`.
fn round(x: f64) -> i32 {
    let t = x as i32;
    let f = x - t as f64;
    t + i32::from(f >= 0.5) - i32::from(f <= -0.5)
}

/// Whether the 16-bit circular mask has a run of at least 9 set bits.
fn has_arc_of_nine(bits: u32) -> bool {
    let doubled = bits | (bits << 16);
    let mut run = doubled;
    for k in 1..9 {
        run &= doubled >> k;
    }
    run != 0
}

/// The indices of the bytes of `flags` (each 0 or 1) that are 1, read eight at a time: most
/// are 0 (FAST's quick rejection passes about one pixel in thirty).
fn set_indices(flags: &[u8]) -> impl Iterator<Item = usize> + '_ {
    flags.chunks(8).enumerate().flat_map(|(k, chunk)| {
        let mut word = match <[u8; 8]>::try_from(chunk) {
            Ok(bytes) => u64::from_le_bytes(bytes),
            Err(_) => chunk
                .iter()
                .rev()
                .fold(0, |word, &f| (word << 8) | f as u64),
        };
        std::iter::from_fn(move || {
            (word != 0).then(|| {
                let at = word.trailing_zeros() as usize / 8;
                word &= word - 1;
                8 * k + at
            })
        })
    })
}

/// FAST-9 corners with a score (sum of the ring's contrast), 3×3 non-maximum suppression;
/// only where `allowed` (one flag per pixel) holds, when given. `score` is scratch of at least
/// the image's size, all 0, and left so (zeroing a fresh one per pyramid level cost a
/// twentieth of the features' time).
#[inline(always)]
fn fast(g: &Gray, t: i16, allowed: Option<&[bool]>, score: &mut [i32]) -> Vec<(i32, i32, i32)> {
    let margin = (PATCH + 3) as usize;
    let (w, h) = (g.w as usize, g.h as usize);
    let ring: [isize; 16] = CIRCLE.map(|(dx, dy)| dy as isize * w as isize + dx as isize);
    let mut scored = Vec::new();
    let mut candidate = vec![0u8; w];
    for y in margin..h - margin {
        let row = &g.v[y * w..(y + 1) * w];
        let (up, down) = (
            &g.v[(y - 3) * w..(y - 2) * w],
            &g.v[(y + 3) * w..(y + 4) * w],
        );
        // Quick rejection on the four compass points, a pass over the row without branches:
        // nine consecutive ring pixels cover two neighbouring compass points.
        let span = margin..w - margin;
        for (x, flag) in candidate[span.clone()].iter_mut().enumerate() {
            let x = x + margin;
            let (hi, lo) = (row[x] + t, row[x] - t);
            let (n, e, s, w) = (up[x], row[x + 3], down[x], row[x - 3]);
            let two = |f: &dyn Fn(i16) -> bool| {
                (f(n) & f(e)) | (f(e) & f(s)) | (f(s) & f(w)) | (f(w) & f(n))
            };
            *flag = u8::from(two(&|v| v > hi) | two(&|v| v < lo));
        }
        for x in set_indices(&candidate[span]).map(|x| x + margin) {
            let i = y * w + x;
            if allowed.is_some_and(|a| !a[i]) {
                continue;
            }
            let c = g.v[i];
            let (hi, lo) = (c + t, c - t);
            let values: [i16; 16] = std::array::from_fn(|k| g.v[(i as isize + ring[k]) as usize]);
            let (mut bright, mut dark) = (0u32, 0u32);
            for (k, &v) in values.iter().enumerate() {
                bright |= u32::from(v > hi) << k;
                dark |= u32::from(v < lo) << k;
            }
            if !(has_arc_of_nine(bright) || has_arc_of_nine(dark)) {
                continue;
            }
            let contrast: i32 = values
                .iter()
                .map(|&v| (v - c).abs() as i32 - t as i32)
                .sum();
            if contrast > 0 {
                score[i] = contrast;
                scored.push(i);
            }
        }
    }
    let corners = scored
        .iter()
        .filter(|&&i| {
            let s = score[i];
            [
                i - w - 1,
                i - w,
                i - w + 1,
                i - 1,
                i + 1,
                i + w - 1,
                i + w,
                i + w + 1,
            ]
            .iter()
            .all(|&j| score[j] <= s)
        })
        .map(|&i| ((i % w) as i32, (i / w) as i32, score[i]))
        .collect();
    for i in scored {
        score[i] = 0;
    }
    corners
}

/// Half-widths of the circular patch's rows: row `dy` spans |dx| ≤ `REACH[dy + PATCH]`
/// (dx² + dy² ≤ PATCH²).
const REACH: [i32; 2 * PATCH as usize + 1] = {
    let mut reach = [0; 2 * PATCH as usize + 1];
    let mut dy = -PATCH;
    while dy <= PATCH {
        let mut dx = 0;
        while (dx + 1) * (dx + 1) + dy * dy <= PATCH * PATCH {
            dx += 1;
        }
        reach[(dy + PATCH) as usize] = dx;
        dy += 1;
    }
    reach
};

/// The intensity-centroid orientation of the patch at (x, y), at least `PATCH` from the border.
#[inline(always)]
fn orientation(g: &Gray, x: i32, y: i32) -> f64 {
    let (mut m10, mut m01) = (0i64, 0i64);
    for (dy, &reach) in (-PATCH..=PATCH).zip(&REACH) {
        let centre = ((y + dy) * g.w + x) as usize;
        let span = &g.v[centre - reach as usize..=centre + reach as usize];
        // The moment about the span's left end, moved to its centre afterwards (a slice and
        // its index, which run several pixels at a time; an inclusive range of offsets does
        // not).
        let (mut sum, mut moment) = (0i32, 0i32);
        for (k, &v) in span.iter().enumerate() {
            sum += v as i32;
            moment += k as i32 * v as i32;
        }
        m10 += moment as i64 - reach as i64 * sum as i64;
        m01 += dy as i64 * sum as i64;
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

/// Orientations the pattern is rotated to ahead of time (5.6° apart: a point of the pattern
/// moves at most 0.64 px from where the exact angle puts it). OpenCV's ORB uses 30.
const ANGLE_BINS: usize = 64;

/// The pattern rotated to each bin's angle, as whole-pixel offsets (dx, dy): within
/// 13·√2 < 18.5 px of the keypoint, which is at least PATCH + 3 = 18 px from the border.
type RotatedPattern = [[[(i8, i8); 2]; 256]; ANGLE_BINS];

fn rotated_patterns() -> &'static RotatedPattern {
    static TABLE: std::sync::OnceLock<Box<RotatedPattern>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let pairs = pattern();
        let mut table = Box::new([[[(0i8, 0i8); 2]; 256]; ANGLE_BINS]);
        for (bin, rotated) in table.iter_mut().enumerate() {
            let angle = bin as f64 * std::f64::consts::TAU / ANGLE_BINS as f64;
            let (c, s) = (angle.cos(), angle.sin());
            let turn =
                |(px, py): (f64, f64)| (round(c * px - s * py) as i8, round(s * px + c * py) as i8);
            for (out, &[a, b]) in rotated.iter_mut().zip(&pairs) {
                *out = [turn(a), turn(b)];
            }
        }
        table
    })
}

/// The bin of an angle in radians.
fn angle_bin(angle: f64) -> usize {
    let turns = angle / std::f64::consts::TAU;
    round((turns - turns.floor()) * ANGLE_BINS as f64) as usize % ANGLE_BINS
}

/// Features of `img` (only where `mask` holds, when given), over the pyramid.
pub fn features(img: &image::RgbImage, mask: Option<&Mask>, params: &OrbParams) -> Vec<Feature> {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, checked just above.
        #[allow(unsafe_code)]
        return unsafe { features_avx2(img, mask, params) };
    }
    features_portable(img, mask, params)
}

/// [`features_portable`] compiled for AVX2: the pixel passes run on twice SSE2's lanes. The
/// same integer arithmetic (and no fused multiply-add), so the same features.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn features_avx2(img: &image::RgbImage, mask: Option<&Mask>, params: &OrbParams) -> Vec<Feature> {
    features_portable(img, mask, params)
}

/// The features on the baseline instruction set; inlined, with the passes it calls, into
/// [`features_avx2`] too.
#[inline(always)]
fn features_portable(
    img: &image::RgbImage,
    mask: Option<&Mask>,
    params: &OrbParams,
) -> Vec<Feature> {
    // The buffers of the last call on this thread (taken, so that a call that panics leaves
    // fresh ones to the next).
    let mut kept = SCRATCH.take();
    let base = Gray::from_rgb(img, std::mem::take(&mut kept.base));
    kept.score.resize(base.v.len(), 0);
    let score = &mut kept.score;
    let patterns = rotated_patterns();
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
        // Not `bool::then` with a closure: a closure is not inlined into `features_avx2`, so
        // the resampling would run on the baseline instruction set.
        let resized = if level > 0 {
            Some(base.resized(w, h, std::mem::take(&mut kept.resized)))
        } else {
            None
        };
        let g = resized.as_ref().unwrap_or(&base);
        let smooth = g.smoothed(std::mem::take(&mut kept.smooth));
        // The mask at this level: a pixel is allowed where the full-resolution pixel it
        // starts in is on the part.
        let allowed: Option<Vec<bool>> = mask.map(|m| {
            let columns: Vec<u32> = (0..w).map(|x| (x as f64 * scale) as u32).collect();
            let mut allowed = Vec::with_capacity((w * h) as usize);
            for y in 0..h {
                let fy = (y as f64 * scale) as u32;
                allowed.extend(
                    columns
                        .iter()
                        .map(|&fx| fx < m.width && fy < m.height && m.get(fx, fy)),
                );
            }
            allowed
        });
        let mut corners = fast(g, params.fast_threshold, allowed.as_deref(), score);
        // Fewer keypoints at the coarser levels (their area is smaller).
        let quota = (((params.max_keypoints as f64) / scale.powi(2) / 2.5).ceil() as usize).max(20);
        // The strongest `quota`, strongest first, ties in row order: a stable sort of them
        // all by strength would give the same, but sorts the thousands left out too.
        let strongest = |c: &(i32, i32, i32)| (std::cmp::Reverse(c.2), c.1, c.0);
        if corners.len() > quota {
            corners.select_nth_unstable_by_key(quota, strongest);
            corners.truncate(quota);
        }
        corners.sort_unstable_by_key(strongest);
        for &(x, y, _) in &corners {
            let angle = orientation(g, x, y);
            let centre = (y * g.w + x) as isize;
            let at = |(dx, dy): (i8, i8)| {
                smooth.v[(centre + dy as isize * g.w as isize + dx as isize) as usize]
            };
            // A word of 64 tests at a time, each test a bit without a branch.
            let mut bits = [0u64; 4];
            for (word, pairs) in bits
                .iter_mut()
                .zip(patterns[angle_bin(angle)].chunks_exact(64))
            {
                *word = pairs
                    .iter()
                    .enumerate()
                    .fold(0, |w, (k, &[a, b])| w | u64::from(at(a) < at(b)) << k);
            }
            all.push(Feature {
                at: Point2::new(x as f64 * scale, y as f64 * scale),
                angle,
                scale,
                bits,
            });
        }
        kept.smooth = smooth.v;
        if let Some(resized) = resized {
            kept.resized = resized.v;
        }
    }
    kept.base = base.v;
    SCRATCH.set(kept);
    all
}

/// The buffers [`features_portable`] keeps between calls on a thread: the grey image, one
/// resampled level and one smoothed level (each overwritten in full before it is read), and
/// FAST's scores (all zeros between calls). Zeroing fresh ones was a twentieth of the
/// features' time.
#[derive(Default)]
struct Scratch {
    base: Vec<i16>,
    resized: Vec<i16>,
    smooth: Vec<i16>,
    score: Vec<i32>,
}

thread_local! {
    static SCRATCH: std::cell::Cell<Scratch> = std::cell::Cell::new(Scratch::default());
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

    fn noise(w: i32, h: i32, seed: u64) -> Gray {
        let mut rng = Rng::new(seed);
        let v = (0..w * h).map(|_| rng.below(256) as i16).collect();
        Gray { w, h, v }
    }

    #[test]
    fn a_small_division_by_multiplication_is_exact() {
        for n in 1..=25 {
            for sum in 0..=25 * 255 {
                assert_eq!(divide_small(sum, n), (sum / n) as i16, "{sum} / {n}");
            }
        }
    }

    #[test]
    fn rounding_without_libm_is_rounding() {
        for i in -4000i32..=4000 {
            let x = i as f64 / 16.0 + [0.0, 1e-9, -1e-9][i.rem_euclid(3) as usize];
            assert_eq!(round(x), x.round() as i32, "{x}");
        }
    }

    #[test]
    fn the_set_flags_are_found_a_word_at_a_time() {
        let mut flags = vec![0u8; 21];
        for i in [0, 7, 8, 9, 15, 16, 20] {
            flags[i] = 1;
        }
        assert_eq!(
            set_indices(&flags).collect::<Vec<_>>(),
            vec![0, 7, 8, 9, 15, 16, 20]
        );
        assert_eq!(set_indices(&[0; 5]).count(), 0);
    }

    #[test]
    fn an_arc_of_nine_is_found_across_the_wrap() {
        let naive =
            |bits: u32| (0..16).any(|start| (0..9).all(|k| bits & (1 << ((start + k) % 16)) != 0));
        for bits in 0..1u32 << 16 {
            assert_eq!(has_arc_of_nine(bits), naive(bits), "{bits:016b}");
        }
    }

    #[test]
    fn the_box_blur_is_the_mean_of_the_window_cut_at_the_border() {
        for (w, h) in [(40, 30), (5, 7), (3, 3), (6, 2)] {
            let g = noise(w, h, 7 + w as u64);
            // Into a buffer that held other values: every one is overwritten.
            let smooth = g.smoothed(vec![-77; 3000]);
            for y in 0..h {
                for x in 0..w {
                    let (mut sum, mut n) = (0i32, 0i32);
                    for yy in (y - 2).max(0)..(y + 3).min(h) {
                        for xx in (x - 2).max(0)..(x + 3).min(w) {
                            sum += g.v[(yy * w + xx) as usize] as i32;
                            n += 1;
                        }
                    }
                    assert_eq!(
                        smooth.v[(y * w + x) as usize],
                        (sum / n) as i16,
                        "{w}x{h} ({x}, {y})"
                    );
                }
            }
        }
    }

    #[test]
    fn the_fixed_point_resampling_is_bilinear_within_one_level() {
        let g = noise(64, 48, 3);
        let small = g.resized(51, 38, vec![-77; 5000]);
        let (sx, sy) = (64.0 / 51.0, 48.0 / 38.0);
        let at = |x: i32, y: i32| g.v[(y.min(47) * 64 + x.min(63)) as usize] as f64;
        for y in 0..38 {
            for x in 0..51 {
                let fx = ((x as f64 + 0.5) * sx - 0.5).max(0.0);
                let fy = ((y as f64 + 0.5) * sy - 0.5).max(0.0);
                let (x0, y0, tx, ty) = (fx as i32, fy as i32, fx.fract(), fy.fract());
                let top = at(x0, y0) * (1.0 - tx) + at(x0 + 1, y0) * tx;
                let bottom = at(x0, y0 + 1) * (1.0 - tx) + at(x0 + 1, y0 + 1) * tx;
                let exact = top * (1.0 - ty) + bottom * ty;
                let got = small.v[(y * 51 + x) as usize] as f64;
                assert!((got - exact).abs() <= 1.0, "({x}, {y}): {got} vs {exact}");
            }
        }
    }

    #[test]
    fn a_rotated_pattern_bin_turns_the_pattern_by_its_angle() {
        let pairs = pattern();
        let table = rotated_patterns();
        assert_eq!(angle_bin(0.0), 0);
        assert_eq!(angle_bin(-std::f64::consts::FRAC_PI_2), 3 * ANGLE_BINS / 4);
        assert_eq!(angle_bin(std::f64::consts::PI - 1e-6), ANGLE_BINS / 2);
        // A quarter turn: (x, y) -> (-y, x).
        for (&[a, _], [ra, _]) in pairs.iter().zip(&table[ANGLE_BINS / 4]) {
            assert_eq!((ra.0 as i32, ra.1 as i32), (round(-a.1), round(a.0)));
        }
    }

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
