//! The classical RGB-D segmenter.
//!
//! 1. Support plane: RANSAC over the valid depth within reach of the prompts; pixels within
//!    its tolerance (at least 2 mm, wider for noisy depth: 2.5 robust σ of the inliers) are
//!    background. Where far depth is too noisy or too coarsely quantised for a 2 mm RANSAC
//!    band, the band is doubled while it stays under 4 mm per m² of depth
//!    ([`plane::SEGMENTER_WIDEST_PER_M2`]; from 0.7 m on). Where the band is still wider than
//!    20 mm (a harsh sensor at 2 m and more: as wide as a thin part is thick), or, for a
//!    prompt (not for tracking), wider than 0.6 of the part's thickness where the depth's
//!    pixel-to-pixel noise is that wide too, the depth around the prompts is smoothed (a median of 5×5 pixels) and the
//!    plane fitted on that, which the growth then reads.
//! 2. Region growing from the positive prompts over 4-neighbours with valid depth, off the
//!    plane, depth-continuous (a jump larger than 1.5 % of the depth + 1.5 mm stops it), inside
//!    a disc of 0.65 × the part's projected diameter around the prompts (the CAD model says how
//!    big the part can be), and not within 3 px of a negative prompt.
//! 3. A colour model (mean and spread of the pixels around the prompts) refuses pixels far from
//!    the part's colour, which cuts it from touching neighbours of another colour.
//! 4. Clean-up: the largest 4-connected component, holes closed (3×3 closing, then pixels
//!    without depth enclosed by the mask), and a one-pixel rim where the sensor drops depth at
//!    the part's edge.
//!
//! Tracking seeds the same growth from the previous mask's interior (or the projected pose's
//! silhouette) instead of a click.

use std::collections::VecDeque;

use nalgebra::Point3;

use super::{NoMask, PartSize, Prompt, Segmentation, Segmenter};
use crate::frame::RgbdFrame;
use crate::geometry::plane::{self, Plane};
use crate::imaging::{DepthImage, Mask};

/// Settings of the depth segmenter.
#[derive(Clone, Debug)]
pub struct DepthSegmenterParams {
    /// Points closer than this to the support plane are background, metres.
    pub plane_tolerance_m: f32,
    /// The widest plane band tried where the table's depth is too noisy for
    /// `plane_tolerance_m`, per squared metre of depth ([`plane::support`]).
    pub plane_widest_per_m2: f32,
    /// Relative depth jump that stops growth.
    pub jump_rel: f32,
    /// Absolute part of the depth jump, metres.
    pub jump_abs_m: f32,
    /// Region radius around the seeds, in projected diameters.
    pub radius_diameters: f64,
    /// Colour distance (0..255 units, per channel RMS) beyond which a pixel is refused.
    pub color_limit: f32,
    /// The plane band (metres) past which the growth reads the depth smoothed (a median of
    /// 5×5 pixels): there the noise buries a thin part's body in the band. The YCB banana
    /// at 2.3 m on the harsh sensor (35 mm thick, band 27 mm) had 37–51 % of its pixels
    /// inside it, and its click grew 15–91 of its 412 pixels (IoU 0.21 at best); smoothed,
    /// the band is 13 mm and the IoU 0.80–0.83. Smoothing moves a thin part's outline,
    /// though: at 2.4 m on the D435 model (band 14 mm) the banana's click segment grew from
    /// 397 to 556 pixels among its look-alikes (IoU 0.90 → 0.77), so below 20 mm it is not.
    pub smooth_from_m: f32,
    /// The plane band, as a share of the part's thickness, past which a prompt's growth (a
    /// click, the search's, the rescue's fresh segment; not the tracking's) reads the depth
    /// smoothed too, where the depth's noise is what widened it: a band of 0.6
    /// thicknesses (2.5 σ of the noise) holds about 5 % of a flat part's top.
    /// The 80-tooth, 4 mm gear at 0.49 m on the harsh sensor (band 3.7 mm) had 56 % of its
    /// pixels inside it and its click grew 64 of its 1798 pixels; smoothed, 1577 (IoU 0.86).
    pub smooth_from_thickness: f32,
}

impl Default for DepthSegmenterParams {
    fn default() -> Self {
        DepthSegmenterParams {
            plane_tolerance_m: 0.002,
            plane_widest_per_m2: plane::SEGMENTER_WIDEST_PER_M2,
            jump_rel: 0.015,
            jump_abs_m: 0.0015,
            radius_diameters: 0.65,
            color_limit: 90.0,
            smooth_from_m: 0.02,
            smooth_from_thickness: 0.6,
        }
    }
}

/// The classical segmenter.
#[derive(Default)]
pub struct DepthSegmenter {
    /// Settings.
    pub params: DepthSegmenterParams,
}

struct Region {
    mask: Mask,
    expected_px: f64,
}

impl DepthSegmenter {
    fn support_plane(
        &self,
        frame: &RgbdFrame,
        depth: &DepthImage,
        center: (f64, f64),
        radius_px: f64,
    ) -> Option<(Plane, f32)> {
        plane::support(
            &frame.intrinsics,
            depth,
            center,
            radius_px,
            self.params.plane_tolerance_m,
            self.params.plane_widest_per_m2,
        )
    }

    /// Grows the region from `seeds` (pixels), cut by the seeds' colour model where
    /// `by_colour`; `by_thickness`: on the smoothed depth where the part's thickness asks
    /// for it (`smooth_from_thickness`).
    fn grow(
        &self,
        frame: &RgbdFrame,
        seeds: &[(u32, u32)],
        negative: &[(f64, f64)],
        part: PartSize,
        (by_colour, by_thickness): (bool, bool),
    ) -> Result<Region, NoMask> {
        let k = &frame.intrinsics;
        let (w, h) = (k.width as i64, k.height as i64);
        let (sx, sy) = seeds
            .iter()
            .fold((0.0, 0.0), |a, s| (a.0 + s.0 as f64, a.1 + s.1 as f64));
        let center = (sx / seeds.len() as f64, sy / seeds.len() as f64);
        let zs: Vec<f32> = seeds
            .iter()
            .filter_map(|&(x, y)| frame.depth.get(x, y))
            .collect();
        if zs.is_empty() {
            return Err(NoMask::Background {
                x: center.0,
                y: center.1,
            });
        }
        let z0 = zs.iter().sum::<f32>() as f64 / zs.len() as f64;
        let diameter_px = k.fx * part.diameter_m / z0;
        let radius = self.params.radius_diameters * diameter_px;
        let mut plane = self.support_plane(frame, &frame.depth, center, radius);
        // Where the depth's noise widens the plane's band past `smooth_from_m`, or past
        // `smooth_from_thickness` of the part's thickness, a thin part's body lies inside it:
        // the growth reads the depth smoothed (a median of its 5×5 pixels) around the
        // prompts, and the plane is fitted again on that. Against the thickness, the noise
        // must be the cause: its own band (2.5 σ of the pixel-to-pixel noise, as the plane's)
        // is that wide too — a plane fitted among parts on a table takes their tops' height
        // into its spread (among the 80-tooth gear's look-alikes, bands of 2.0–3.4 mm on
        // depth of σ 0.5 mm).
        let p = &self.params;
        let thin = |tol: f32| {
            let least = (p.smooth_from_thickness as f64 * part.thickness_m) as f32;
            by_thickness
                && tol > least
                && (frame.depth)
                    .pixel_noise(center, 0.5 * diameter_px)
                    .is_some_and(|sigma| 2.5 * sigma as f32 > least)
        };
        let smoothed = plane
            .filter(|&(_, tol)| tol > p.smooth_from_m || thin(tol))
            .map(|_| smoothed_around(&frame.depth, center, plane::reach(radius) + 3.0));
        if let Some(d) = &smoothed {
            plane = self.support_plane(frame, d, center, radius);
        }
        let depth = smoothed.as_ref().unwrap_or(&frame.depth);
        let on_plane = |x: i64, y: i64, z: f32| {
            plane.is_some_and(|(p, tol)| {
                let q: Point3<f32> = k.back_project(x as f64, y as f64, z as f64).cast();
                p.distance(&q).abs() <= tol
            })
        };
        // Colour model from the seeds' neighbourhood, off the plane.
        let mut samples = Vec::new();
        for &(x, y) in seeds {
            for dy in -2i64..=2 {
                for dx in -2i64..=2 {
                    let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                    if nx < 0 || ny < 0 || nx >= w || ny >= h {
                        continue;
                    }
                    if let Some(z) = depth.get(nx as u32, ny as u32)
                        && !on_plane(nx, ny, z)
                    {
                        samples.push(frame.color.get_pixel(nx as u32, ny as u32).0.map(f32::from));
                    }
                }
            }
        }
        if samples.is_empty() {
            return Err(NoMask::Background {
                x: center.0,
                y: center.1,
            });
        }
        let mean = samples
            .iter()
            .fold([0.0f32; 3], |a, c| [a[0] + c[0], a[1] + c[1], a[2] + c[2]])
            .map(|v| v / samples.len() as f32);
        let limit2 = self.params.color_limit * self.params.color_limit;
        let mut mask = Mask::new(k.width, k.height);
        let mut queue = VecDeque::new();
        for &(x, y) in seeds {
            // A click can land where the part meets the support (a bore's wall, the foot of a
            // side): take the nearest pixel within 3 px that is off the plane.
            let seed = (0..=3i64).find_map(|r| {
                (-r..=r)
                    .flat_map(|dy| (-r..=r).map(move |dx| (x as i64 + dx, y as i64 + dy)))
                    .find_map(|(px, py)| {
                        if px < 0 || py < 0 || px >= w || py >= h {
                            return None;
                        }
                        let z = depth.get(px as u32, py as u32)?;
                        (!on_plane(px, py, z)).then_some((px, py, z))
                    })
            });
            if let Some((px, py, z)) = seed {
                mask.data[(py * w + px) as usize] = true;
                queue.push_back((px, py, z));
            }
        }
        if queue.is_empty() {
            return Err(NoMask::Background {
                x: center.0,
                y: center.1,
            });
        }
        let r2 = radius * radius;
        while let Some((x, y, z)) = queue.pop_front() {
            for (dx, dy) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= w || ny >= h {
                    continue;
                }
                let i = (ny * w + nx) as usize;
                if mask.data[i] {
                    continue;
                }
                if ((nx as f64 - center.0).powi(2) + (ny as f64 - center.1).powi(2)) > r2 {
                    continue;
                }
                if negative
                    .iter()
                    .any(|&(px, py)| (nx as f64 - px).abs() <= 3.0 && (ny as f64 - py).abs() <= 3.0)
                {
                    continue;
                }
                let Some(zn) = depth.get(nx as u32, ny as u32) else {
                    continue;
                };
                if (zn - z).abs() > self.params.jump_rel * z + self.params.jump_abs_m
                    || on_plane(nx, ny, zn)
                {
                    continue;
                }
                let c = frame.color.get_pixel(nx as u32, ny as u32).0;
                let d2: f32 = (0..3)
                    .map(|ch| (c[ch] as f32 - mean[ch]).powi(2))
                    .sum::<f32>()
                    / 3.0;
                if by_colour && d2 > limit2 {
                    continue;
                }
                mask.data[i] = true;
                queue.push_back((nx, ny, zn));
            }
        }
        let expected_px = std::f64::consts::PI * (diameter_px / 2.0).powi(2);
        Ok(Region {
            mask: clean(&largest_component(&mask), frame),
            expected_px,
        })
    }

    fn finish(region: Region) -> Result<Segmentation, NoMask> {
        let n = region.mask.count();
        // A part seen from any side covers between a few percent and about all of its
        // diameter's disc.
        if (n as f64) < 0.03 * region.expected_px || (n as f64) > ONE_PART * region.expected_px {
            return Err(NoMask::WrongSize {
                pixels: n,
                expected: region.expected_px as usize,
            });
        }
        let fill = (n as f64 / (0.5 * region.expected_px)).min(1.0);
        Ok(Segmentation {
            mask: region.mask,
            score: fill,
        })
    }
}

/// `depth` with the pixels within `radius` of `center` (a square) replaced by the median of
/// their 5×5 neighbourhood's valid depths (a pixel without depth stays without).
fn smoothed_around(depth: &DepthImage, center: (f64, f64), radius: f64) -> DepthImage {
    let mut out = depth.clone();
    let (w, h) = (depth.width as i64, depth.height as i64);
    let (x0, x1) = (
        (center.0 - radius).floor() as i64,
        (center.0 + radius).ceil() as i64,
    );
    let (y0, y1) = (
        (center.1 - radius).floor() as i64,
        (center.1 + radius).ceil() as i64,
    );
    for y in y0.max(0)..=y1.min(h - 1) {
        for x in x0.max(0)..=x1.min(w - 1) {
            if depth.get(x as u32, y as u32).is_none() {
                continue;
            }
            if let Some(z) = depth.median_around(x as f64, y as f64, 2) {
                out.data[(y * w + x) as usize] = z as f32;
            }
        }
    }
    out
}

/// The most of its diameter's disc one part's region covers (with the segmenter's rim of a
/// pixel and depth noise); a larger region holds more than the part.
const ONE_PART: f64 = 1.6;

/// The most parts' discs a blob of touching parts may cover for the search to prompt inside
/// it (the clutter corpus's gear with its two touching look-alikes: about 3).
pub const MERGED_PARTS: f64 = 4.0;

/// Prompts in a blob of touching parts: the deepest interior point (chamfer distance), then
/// each next deepest farther than 1.5 times that depth from every one taken and at least half
/// as deep — the centres of touching discs of about one size lie two depths apart, and the
/// neck where they touch is shallow. At most one per [`MERGED_PARTS`].
fn merged_prompts(blob: &Mask) -> Vec<(u32, u32)> {
    let d = blob.chamfer_distance();
    let w = blob.width as usize;
    let mut order: Vec<usize> = (0..d.len()).filter(|&i| d[i] > 0).collect();
    order.sort_by(|&a, &b| d[b].cmp(&d[a]).then(a.cmp(&b)));
    let Some(&deepest) = order.first() else {
        return Vec::new();
    };
    // Chamfer 3-4 units: 3 per pixel.
    let depth_px = d[deepest] as f64 / 3.0;
    let apart = 1.5 * depth_px;
    let mut taken: Vec<(u32, u32)> = Vec::new();
    for i in order {
        if (d[i] as f64) < 0.5 * d[deepest] as f64 || taken.len() >= MERGED_PARTS as usize {
            break;
        }
        let (x, y) = ((i % w) as u32, (i / w) as u32);
        let far = taken.iter().all(|&(tx, ty)| {
            let (dx, dy) = (tx as f64 - x as f64, ty as f64 - y as f64);
            dx.hypot(dy) > apart
        });
        if far {
            taken.push((x, y));
        }
    }
    taken
}

impl DepthSegmenter {
    /// Where a part of `diameter_m` could be: one prompt per blob of valid depth off the
    /// support plane whose area fits the part at its depth (`least` to 160 % of its diameter's
    /// disc), at the blob's most interior point, nearest to `hint` first; a blob of up to
    /// [`MERGED_PARTS`] parts' discs (parts touching at the same height, which depth does not
    /// part: a gear between its look-alikes) gives a prompt at each interior point that is
    /// deepest within its neighbourhood ([`merged_prompts`]). The search a lost tracker runs
    /// when it has no reference image to match, and the one after the reference's match.
    pub fn candidates(
        &self,
        frame: &RgbdFrame,
        diameter_m: f64,
        least: f64,
        hint: Option<(f64, f64)>,
    ) -> Vec<(f64, f64)> {
        let k = &frame.intrinsics;
        let (w, h) = (k.width as i64, k.height as i64);
        let center = hint.unwrap_or((w as f64 / 2.0, h as f64 / 2.0));
        let Some((plane, tol)) = self.support_plane(
            frame,
            &frame.depth,
            (w as f64 / 2.0, h as f64 / 2.0),
            w.max(h) as f64 / 5.0,
        ) else {
            return Vec::new();
        };
        let off: Vec<bool> = (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .map(|(x, y)| {
                frame.depth.get(x as u32, y as u32).is_some_and(|z| {
                    let q: Point3<f32> = k.back_project(x as f64, y as f64, z as f64).cast();
                    plane.distance(&q).abs() > tol
                })
            })
            .collect();
        let depth_at = |i: usize| frame.depth.data[i];
        let continuous = |i: usize, j: usize| {
            let (z, zn) = (depth_at(i), depth_at(j));
            (zn - z).abs() <= self.params.jump_rel * z + self.params.jump_abs_m
        };
        let mut found = Vec::new();
        let all = [0, 0, k.width, k.height];
        for pixels in components(k.width, k.height, all, |i| off[i], continuous) {
            let n = pixels.len();
            let zsum: f64 = pixels.iter().map(|&i| depth_at(i) as f64).sum();
            let z = zsum / n as f64;
            let expected = std::f64::consts::PI * (k.fx * diameter_m / z / 2.0).powi(2);
            if (n as f64) < least * expected || (n as f64) > MERGED_PARTS * expected {
                continue;
            }
            // The blob's most interior point, found over its own box: outside the box every
            // pixel is outside the blob, as the image border is, so the chamfer distances and
            // the point are those of the whole image (noisy depth makes thousands of specks,
            // and a frame-sized mask each cost seconds at 1920×1080).
            let xy = |i: usize| ((i % w as usize) as u32, (i / w as usize) as u32);
            let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
            for &i in &pixels {
                let (x, y) = xy(i);
                (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
            }
            let mut blob = Mask::new(x1 - x0 + 1, y1 - y0 + 1);
            for &i in &pixels {
                let (x, y) = xy(i);
                blob.data[((y - y0) * blob.width + x - x0) as usize] = true;
            }
            let points = if (n as f64) > ONE_PART * expected {
                merged_prompts(&blob)
            } else {
                blob.most_interior_point().into_iter().collect()
            };
            found.extend(
                points
                    .into_iter()
                    .map(|(x, y)| ((x + x0) as f64, (y + y0) as f64)),
            );
        }
        let dist = |p: &(f64, f64)| (p.0 - center.0).powi(2) + (p.1 - center.1).powi(2);
        found.sort_by(|a, b| dist(a).total_cmp(&dist(b)));
        found
    }
}

impl Segmenter for DepthSegmenter {
    fn name(&self) -> &'static str {
        "depth"
    }

    fn segment(
        &mut self,
        frame: &RgbdFrame,
        prompt: &Prompt,
        part: PartSize,
    ) -> Result<Segmentation, NoMask> {
        let seeds = click_seeds(frame, prompt)?;
        Self::finish(self.grow(frame, &seeds, &prompt.negative, part, (true, true))?)
    }

    /// The region grown by depth alone: a click on a printed label, or on one face of a box
    /// whose faces differ in colour, gives a colour model that cuts the part itself (on the
    /// real YCB-Video frames the master chef can's click on a pink stripe of its label covered
    /// 11 % of it, the gelatin box's on its front face 53 %; by depth alone 85 % and 93 %).
    fn alternatives(
        &mut self,
        frame: &RgbdFrame,
        prompt: &Prompt,
        part: PartSize,
    ) -> Vec<Segmentation> {
        click_seeds(frame, prompt)
            .and_then(|seeds| self.grow(frame, &seeds, &prompt.negative, part, (false, true)))
            .and_then(Self::finish)
            .into_iter()
            .collect()
    }

    fn track(
        &mut self,
        frame: &RgbdFrame,
        previous: &Mask,
        projected: Option<&Mask>,
        part: PartSize,
    ) -> Result<Segmentation, NoMask> {
        let source = projected.unwrap_or(previous);
        let mut inner = source.eroded().eroded();
        if inner.count() < 5 {
            inner = source.clone();
        }
        let [x0, y0, bw, bh] = inner.bbox().ok_or(NoMask::NothingToTrack)?;
        let seeds: Vec<(u32, u32)> = (y0..y0 + bh)
            .flat_map(|y| (x0..x0 + bw).map(move |x| (x, y)))
            .filter(|&(x, y)| inner.get(x, y) && frame.depth.get(x, y).is_some())
            .step_by(3)
            .collect();
        if seeds.is_empty() {
            return Err(NoMask::NothingToTrack);
        }
        // Not by the thickness: tracked on the smoothed depth, the 80-tooth gear in noise lost
        // its track once in 90 frames instead of 15, but the 40-tooth one's quality-drop
        // rescues re-registered it 5 times in 40 frames (its turn stepping 3–4° at four of
        // them, where `steady_turn` holds a tracked turn still) — until a rescue's
        // registration holds its turn as a tracked pose does, the click alone is smoothed.
        Self::finish(self.grow(frame, &seeds, &[], part, (true, false))?)
    }
}

/// The pixels the positive prompts seed a region at: each the nearest pixel with depth within
/// 3 px of its prompt.
fn click_seeds(frame: &RgbdFrame, prompt: &Prompt) -> Result<Vec<(u32, u32)>, NoMask> {
    let k = &frame.intrinsics;
    let mut seeds = Vec::new();
    for &(x, y) in &prompt.positive {
        if !k.contains(x, y) {
            return Err(NoMask::OutsideImage {
                x,
                y,
                width: k.width,
                height: k.height,
            });
        }
        // The nearest pixel with depth within 3 px of the click.
        let (xi, yi) = (x.round() as i64, y.round() as i64);
        let found = (0..=3i64).find_map(|r| {
            (-r..=r)
                .flat_map(|dy| (-r..=r).map(move |dx| (xi + dx, yi + dy)))
                .find(|&(px, py)| {
                    px >= 0
                        && py >= 0
                        && px < k.width as i64
                        && py < k.height as i64
                        && frame.depth.get(px as u32, py as u32).is_some()
                })
        });
        match found {
            Some((px, py)) => seeds.push((px as u32, py as u32)),
            None => return Err(NoMask::Background { x, y }),
        }
    }
    if seeds.is_empty() {
        return Err(NoMask::NothingToTrack);
    }
    Ok(seeds)
}

/// The 4-connected components of the pixels where `member` holds, two neighbours joined when
/// `joined` holds for them; each component as its pixel indices. Every member lies in `bbox`
/// (`[x, y, w, h]`, the whole image for a search), which is all that is scanned.
pub(super) fn components(
    width: u32,
    height: u32,
    bbox: [u32; 4],
    member: impl Fn(usize) -> bool,
    joined: impl Fn(usize, usize) -> bool,
) -> Vec<Vec<usize>> {
    let (w, h) = (width as i64, height as i64);
    let mut seen = vec![false; (w * h) as usize];
    let mut out = Vec::new();
    let starts = (bbox[1]..bbox[1] + bbox[3])
        .flat_map(|y| (bbox[0]..bbox[0] + bbox[2]).map(move |x| (y * width + x) as usize));
    for start in starts {
        if seen[start] || !member(start) {
            continue;
        }
        seen[start] = true;
        let mut stack = vec![start];
        let mut pixels = Vec::new();
        while let Some(i) = stack.pop() {
            pixels.push(i);
            let (x, y) = ((i as i64) % w, (i as i64) / w);
            for (dx, dy) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= w || ny >= h {
                    continue;
                }
                let j = (ny * w + nx) as usize;
                if !seen[j] && member(j) && joined(i, j) {
                    seen[j] = true;
                    stack.push(j);
                }
            }
        }
        out.push(pixels);
    }
    out
}

/// The largest 4-connected component.
fn largest_component(mask: &Mask) -> Mask {
    let mut out = Mask::new(mask.width, mask.height);
    let Some(bbox) = mask.bbox() else {
        return out;
    };
    let parts = components(mask.width, mask.height, bbox, |i| mask.data[i], |_, _| true);
    if let Some(best) = parts.iter().max_by_key(|p| p.len()) {
        for &i in best {
            out.data[i] = true;
        }
    }
    out
}

/// Closes small holes (3×3 closing) and adds the rim of pixels without depth next to the mask
/// (the sensor drops depth at the part's edge).
fn clean(mask: &Mask, frame: &RgbdFrame) -> Mask {
    let (w, h) = (mask.width as i64, mask.height as i64);
    let Some(b) = mask.bbox() else {
        return mask.clone();
    };
    // Only the mask's box, two pixels wider, can change.
    let (x0, y0) = ((b[0] as i64 - 2).max(0), (b[1] as i64 - 2).max(0));
    let (x1, y1) = (
        (b[0] as i64 + b[2] as i64 + 1).min(w - 1),
        (b[1] as i64 + b[3] as i64 + 1).min(h - 1),
    );
    let at = |m: &Mask, x: i64, y: i64| {
        x >= 0 && y >= 0 && x < w && y < h && m.data[(y * w + x) as usize]
    };
    let mut dilated = Mask::new(mask.width, mask.height);
    for y in y0..=y1 {
        for x in x0..=x1 {
            dilated.data[(y * w + x) as usize] =
                (-1..=1).any(|dy| (-1..=1).any(|dx| at(mask, x + dx, y + dy)));
        }
    }
    let mut out = mask.clone();
    for y in y0..=y1 {
        for x in x0..=x1 {
            let i = (y * w + x) as usize;
            let closed = (-1..=1).all(|dy| (-1..=1).all(|dx| at(&dilated, x + dx, y + dy)));
            // Keep closing only where it fills, and the rim only where depth is missing.
            out.data[i] = mask.data[i]
                || closed
                || (dilated.data[i] && frame.depth.get(x as u32, y as u32).is_none());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A mask with discs of radius `r` about `centres`.
    fn discs(centres: &[(f64, f64)], r: f64) -> Mask {
        let mut m = Mask::new(200, 100);
        for y in 0..100u32 {
            for x in 0..200u32 {
                let inside = centres
                    .iter()
                    .any(|&(cx, cy)| (x as f64 - cx).hypot(y as f64 - cy) <= r);
                m.data[(y * 200 + x) as usize] = inside;
            }
        }
        m
    }

    /// A part on a table facing the camera at `table_m`, 320 × 240 pixels (focal length
    /// `f`), its depth with noise of σ `sigma_m` (seeded with `seed`): `height(x, y)` is the
    /// part's height above the table at a pixel, `None` off the part; the part is coloured
    /// `rgb` on a grey checked table. The frame and the part's pixels.
    fn on_table(
        f: f64,
        table_m: f64,
        sigma_m: f64,
        seed: u64,
        rgb: [u8; 3],
        height: impl Fn(u32, u32) -> Option<f64>,
    ) -> (RgbdFrame, Mask) {
        let k = crate::geometry::Intrinsics::new(f, f, 160.0, 120.0, 320, 240);
        let (mut depth, mut part) = (DepthImage::new(320, 240), Mask::new(320, 240));
        let mut color = image::RgbImage::new(320, 240);
        let mut rng = crate::rng::Rng::new(seed);
        for y in 0..240u32 {
            for x in 0..320u32 {
                let h = height(x, y);
                let z = table_m - h.unwrap_or(0.0) + rng.normal() * sigma_m;
                let i = (y * 320 + x) as usize;
                (depth.data[i], part.data[i]) = (z as f32, h.is_some());
                let grey = 110 + ((x / 7 + y / 5) % 3) as u8 * 20;
                color.put_pixel(x, y, image::Rgb(if h.is_some() { rgb } else { [grey; 3] }));
            }
        }
        let frame = RgbdFrame {
            seq: 0,
            stamp: std::time::Duration::ZERO,
            color,
            depth,
            intrinsics: k,
            depth_edge_px: 0.0,
            depth_sigma_per_m2: (sigma_m / table_m / table_m) as f32,
        };
        (frame, part)
    }

    /// A bar 200 × 41 mm of round section, 35 mm thick, on a table facing the camera at
    /// 2.3 m, its depth with noise of σ `sigma_m`; the bar's pixels.
    fn thin_bar(sigma_m: f64) -> (RgbdFrame, Mask) {
        on_table(500.0, 2.3, sigma_m, 3, [220, 200, 40], |x, y| {
            let on = (138..182).contains(&x) && (116..125).contains(&y);
            // A round section: 35 mm high along its middle, less towards its sides.
            let across = (y as f64 - 120.0) / 4.5;
            on.then(|| 0.035 * (1.0 - across * across).max(0.0).sqrt())
        })
    }

    /// A thin part on far, noisy depth (the YCB banana's case, `tests/corpus.rs` has its
    /// render): the plane's band is about as wide as the part is thick, and the region grown
    /// on the smoothed depth covers the part; on clean depth nothing is smoothed.
    #[test]
    fn a_thin_part_on_noisy_depth_is_grown_on_the_smoothed_depth() {
        let click = Prompt::click(160.0, 120.0);
        let mut seg = DepthSegmenter::default();
        let bar_size = PartSize {
            diameter_m: 0.2,
            thickness_m: 0.035,
        };
        let (frame, bar) = thin_bar(0.011);
        let noisy = seg
            .segment(&frame, &click, bar_size)
            .unwrap()
            .mask
            .iou(&bar);
        assert!(noisy > 0.8, "noisy: IoU {noisy:.2}");
        let (clean, bar) = thin_bar(0.0);
        let clean = seg
            .segment(&clean, &click, bar_size)
            .unwrap()
            .mask
            .iou(&bar);
        assert!(clean > 0.95, "clean: IoU {clean:.2}");
    }

    /// A flat disc 41 mm across and 4 mm high (the 80-tooth gear of the corpus) on a table at
    /// 0.49 m, its depth with noise of σ `sigma_m`; the disc's pixels.
    fn flat_disc(sigma_m: f64) -> (RgbdFrame, Mask) {
        let radius_px = 615.0 * 0.0205 / 0.49;
        on_table(615.0, 0.49, sigma_m, 5, [200, 170, 60], |x, y| {
            let on = (x as f64 - 160.0).hypot(y as f64 - 120.0) <= radius_px;
            on.then_some(0.004)
        })
    }

    /// A flat part on depth whose noise widens the plane's band to most of its thickness
    /// (σ 1.5 mm, band about 3.7 mm, the part 4 mm high): grown on the raw depth the region
    /// breaks up in the band; the part's thickness says to smooth it first. On clean depth
    /// the band stays at its 2 mm and nothing is smoothed.
    #[test]
    fn a_flat_part_whose_top_the_noise_buries_in_the_band_is_grown_on_the_smoothed_depth() {
        let click = Prompt::click(163.0, 118.0);
        let mut seg = DepthSegmenter::default();
        let gear = PartSize {
            diameter_m: 0.041,
            thickness_m: 0.004,
        };
        let as_if_thick = PartSize {
            thickness_m: 0.041,
            ..gear
        };
        let (frame, disc) = flat_disc(0.0015);
        let iou = |seg: &mut DepthSegmenter, frame: &RgbdFrame, part: PartSize| {
            seg.segment(frame, &click, part)
                .map_or(0.0, |s| s.mask.iou(&disc))
        };
        let thin = iou(&mut seg, &frame, gear);
        let thick = iou(&mut seg, &frame, as_if_thick);
        eprintln!("IoU {thin:.2}, as if thick {thick:.2}");
        assert!(
            thin > 0.8 && thick < 0.5,
            "IoU {thin:.2}, as if thick {thick:.2}"
        );
        let (clean, _) = flat_disc(0.0);
        let clean = iou(&mut seg, &clean, gear);
        assert!(clean > 0.95, "clean: IoU {clean:.2}");
    }

    #[test]
    fn touching_parts_get_a_prompt_at_each_centre() {
        let near = |p: &[(u32, u32)], c: (f64, f64)| {
            p.iter()
                .any(|&(x, y)| (x as f64 - c.0).hypot(y as f64 - c.1) <= 3.0)
        };
        for centres in [
            vec![(50.0, 50.0)],
            vec![(50.0, 50.0), (90.0, 50.0)],
            vec![(50.0, 50.0), (90.0, 50.0), (130.0, 52.0)],
        ] {
            let prompts = merged_prompts(&discs(&centres, 20.0));
            assert_eq!(prompts.len(), centres.len(), "{prompts:?}");
            for &c in &centres {
                assert!(near(&prompts, c), "{c:?}: {prompts:?}");
            }
        }
    }
}
