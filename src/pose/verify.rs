//! The evidence a pose has in a frame, over the pose's expected silhouette: what the measured
//! depth says about each rendered pixel (confirmed, seen through = free space violated, in
//! front = an occluder or a pose sunk behind a surface, or no measurement), the same on the
//! silhouette's rim (where a pose on a smaller look-alike overhangs), the ring just outside it
//! (where a larger look-alike's surface goes on) and whether the colour image has an edge at
//! the outline there (depth alone cannot tell a thin part's table from a look-alike's face),
//! and the agreement of the pose's visible silhouette with the segmenter's mask (a larger
//! look-alike's mask overflows it). The pipeline verifies every pose with it before
//! publishing (`pipeline/verify.rs`, with the `verify_register` and `verify_track` thresholds
//! of `pipeline::Settings`).

use serde::Serialize;

use nalgebra::Point3;

use super::PoseModel;
use super::score::{DepthTolerance, SeeThrough, WINDOW_RATIO, Window, render_window};
use crate::frame::RgbdFrame;
use crate::geometry::PoseCo;
use crate::geometry::plane::{self, Plane};
use crate::imaging::Mask;
use crate::render::Renderer;

/// The ring's tolerance as a share of the depth tolerance. At 0.4 the ring of a 4 mm thin
/// gear's true pose spills at most 0.69 on the corpus, a larger look-alike's 0.82 there and
/// 0.74 on the real-geometry frame of `tests/pose.rs`; `max_spill` (0.72 tracked, 0.6
/// registered) sits in between.
const SPILL_TOLERANCE: f32 = 0.4;

/// The table is looked for under a pose when at least one in this many of its rendered pixels
/// is confirmed only loosely, the measurement well behind the surface (the fit costs a RANSAC).
const DEEP_SHARE: usize = 20;

/// The least band of that table: clean depth (σ 0.5 mm) gives a band of 1.25 mm, so a face
/// 4 mm up (a thin gear) is told from the table; noisy depth widens the band until the check
/// gives up (an 80-tooth gear in `noise` lost 40–75 points of ADD-S with a 2.4 mm floor).
const TABLE_BAND_M: f32 = 0.001;

/// How many σ of the frame's declared depth noise a measurement may lie off the support plane
/// and still be on it (the plane's own band is 2.5 robust σ of the points near it).
const NOISE_BAND_SIGMAS: f32 = 2.5;

/// The least colour difference across the outline for a colour edge: the sum of the three
/// channels' differences between the mean colours of two pixels on either side (8-bit).
const EDGE_CONTRAST: i32 = 36;

/// The four neighbours' offsets.
const FOUR_NEIGHBOURS: [(i64, i64); 4] = [(-1, 0), (1, 0), (0, -1), (0, 1)];

/// The pixels within `r` of `(x, y)` in both directions (the (2r + 1)² square), itself
/// included.
pub(super) fn square(x: i64, y: i64, r: i64) -> impl Iterator<Item = (i64, i64)> {
    (-r..=r).flat_map(move |b| (-r..=r).map(move |a| (x + a, y + b)))
}

/// Counts over the rendered silhouette of a pose.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Evidence {
    /// Rendered pixels of the part inside the image.
    pub rendered: usize,
    /// Measured depth agrees with the rendered surface.
    pub support: usize,
    /// Measured depth lies behind the rendered surface: the camera sees through the pose.
    pub behind: usize,
    /// Measured depth lies in front: an occluder, or the pose is sunk behind a surface.
    pub front: usize,
    /// Of those, the pixels inside the segmenter's mask: the segment says the part is there,
    /// yet something lies in front of the pose — no occluder explains them (a pose sunk
    /// behind the part's own surface, or behind a look-alike the segment took in).
    pub front_in_mask: usize,
    /// Silhouette pixels on its rim (a rendered pixel with a 4-neighbour that is not).
    pub rim: usize,
    /// Rim pixels the measurement confirms.
    pub rim_support: usize,
    /// Rim pixels the camera sees through.
    pub rim_behind: usize,
    /// Pixels just outside the outline (a 4-neighbour of a rim pixel) with a measurement not
    /// clearly in front of the part (an occluder there has no say on where the part ends).
    pub ring: usize,
    /// Ring pixels whose measurement continues the rendered surface next to them: the object
    /// extends beyond the pose's silhouette (a larger look-alike, or a pose too far).
    pub ring_spill: usize,
    /// Ring pixels that would spill but lie on the plane the posed part stands on (the table
    /// at the foot of a box): the support, not the part, goes on there. Not in `ring_spill`.
    pub ring_on_support: usize,
    /// Rendered pixels whose measurement agreed within the depth tolerance but lies on the
    /// support plane, nearer it than the rendered surface, which stands clearly above it: the
    /// camera sees the table there, not the part (a thin part's pose moved onto the table
    /// beside it). Counted in `behind` (and `rim_behind`), not in `support`.
    pub on_table: usize,
    /// The posed part stands clearly out of a support plane found around it, so the ring's
    /// pixels on that plane were taken out of the spill: what spills is the part's own
    /// surface going on (judged by [`Thresholds::max_spill_standing`]).
    pub standing: bool,
    /// Rim pixels the camera sees through, but a measurement near them confirms the surface:
    /// within the frame's outline slack ([`RgbdFrame::depth_edge_px`], depth registered on
    /// the host), or, for depth in the colour view, next to them with the colour's edge
    /// exactly on the outline there. The depth's edge is off, not the pose. No opinion: in
    /// neither `rim_support` nor `rim_behind` (nor `behind`).
    pub rim_excused: usize,
    /// Pixels the camera sees through that form a hollow inside the silhouette: a
    /// 4-connected patch of them with none on the rim, wholly enclosed by the part's rendered
    /// surface. A CAD that fills in what the part has open (a convex hull's cup, the gap
    /// behind a handle: the YCB-Video mug's interior was 23 % of its rendered pixels) is seen
    /// into there; a pose off the part overhangs at its outline instead. No opinion: not in
    /// `behind`.
    pub hollow: usize,
    /// Rim pixels with nothing measured in front of them (not occluded).
    pub rim_open: usize,
    /// Of those, the ones where the colour image has an edge across the outline (within a
    /// pixel of it): a pose whose outline lies inside a larger look-alike's face, which depth
    /// alone cannot tell from a thin part's table, has hardly any.
    pub rim_edge: usize,
    /// Pixels of the seam layer with a measurement: the ring, or, for depth registered on the
    /// host, the layer just beyond its outline slack ([`RgbdFrame::depth_edge_px`]).
    pub seam: usize,
    /// Seam pixels where the surface goes on (not on the support) next to no rim pixel on a
    /// colour edge: the part goes on there in depth and in colour, as a pose on a larger
    /// look-alike's face does. A thin part's true pose spills where its side wall meets the
    /// table, across a colour edge.
    pub ring_seamless: usize,
    /// Pixels in front outside the segmenter's mask (what the pose takes for an occluder)
    /// that are 4-neighbours of a confirmed pixel: where that occluder meets the part.
    pub occluder_rim: usize,
    /// Of those, the pixels measured clearly nearer (by the depth tolerance) than the
    /// confirmed neighbour: an occluder stands in front of the part it hides; where the
    /// measured surface goes on at the part's own depth instead, the pose hides itself behind
    /// the part's own surface (a segment that took in only some of it).
    pub occluder_step: usize,
    /// IoU of the visible silhouette (rendered, minus the pixels in front) with the mask.
    pub mask_iou: Option<f64>,
    /// The mask's area over the visible silhouette's.
    pub mask_ratio: Option<f64>,
}

impl Evidence {
    /// The fraction of the rendered part the measurement confirms.
    pub fn coverage(&self) -> f64 {
        self.support as f64 / self.rendered.max(1) as f64
    }

    /// Of the pixels with an opinion on the surface, the fraction that sees through it.
    pub fn free_space(&self) -> f64 {
        self.behind as f64 / (self.support + self.behind).max(1) as f64
    }

    /// The fraction of the rendered part with a measurement in front of it.
    pub fn front_fraction(&self) -> f64 {
        self.front as f64 / self.rendered.max(1) as f64
    }

    /// The fraction of the rendered part with a measurement in front of it inside the
    /// segmenter's mask: what no occluder explains.
    pub fn unexplained_front(&self) -> f64 {
        self.front_in_mask as f64 / self.rendered.max(1) as f64
    }

    /// Of the ring pixels, the fraction where the surface goes on.
    pub fn spill(&self) -> f64 {
        self.ring_spill as f64 / self.ring.max(1) as f64
    }

    /// Of the rim pixels with an opinion, the fraction confirmed.
    pub fn rim_agreement(&self) -> f64 {
        self.rim_support as f64 / (self.rim_support + self.rim_behind).max(1) as f64
    }

    /// Of the seam pixels, the fraction where the part goes on in depth and in colour.
    pub fn seamless_spill(&self) -> f64 {
        self.ring_seamless as f64 / self.seam.max(1) as f64
    }

    /// Of the rim pixels not occluded, the fraction on a colour edge.
    pub fn edge_agreement(&self) -> f64 {
        self.rim_edge as f64 / self.rim_open.max(1) as f64
    }

    /// The fraction of the rendered part behind what the pose takes for an occluder: a
    /// measurement in front, outside the segmenter's mask.
    pub fn occluder_fraction(&self) -> f64 {
        (self.front - self.front_in_mask) as f64 / self.rendered.max(1) as f64
    }

    /// Of the pixels where the occluder meets the part, the fraction where it stands clearly
    /// in front of it (1 with no such pixel).
    pub fn occluder_in_front(&self) -> f64 {
        if self.occluder_rim == 0 {
            1.0
        } else {
            self.occluder_step as f64 / self.occluder_rim as f64
        }
    }
}

/// The evidence for `pose` in `frame`, against `mask` when there is one.
pub fn evidence(
    renderer: &mut Renderer,
    model: &PoseModel,
    frame: &RgbdFrame,
    mask: Option<&Mask>,
    pose: &PoseCo,
) -> Evidence {
    match render_window(renderer, model, &frame.intrinsics, pose, WINDOW_RATIO) {
        Some(w) => evidence_in(&w, model, frame, mask),
        None => Evidence::default(),
    }
}

/// The evidence from `w`, the part rendered at the pose (by [`render_window`] with
/// [`WINDOW_RATIO`]).
pub fn evidence_in(
    w: &Window,
    model: &PoseModel,
    frame: &RgbdFrame,
    mask: Option<&Mask>,
) -> Evidence {
    let k = &frame.intrinsics;
    let tol = DepthTolerance::new(model.diameter_m, frame);
    // The surface "goes on" only when it continues the rendered one closely: a thin part's
    // own support plane lies within `tol` of its top face, but not within this.
    let spill_tol = |zr: f32| SPILL_TOLERANCE * tol.at(zr);
    let inside = |x: i64, y: i64| x >= 0 && y >= 0 && x < k.width as i64 && y < k.height as i64;
    let on_part = |i: i64, j: i64| w.covers(i, j);
    let mut e = Evidence::default();
    let (mut visible, mut inter) = (0usize, 0usize);
    // Whether a measurement within `reach` pixels of `(x, y)` confirms the surface at `zr`.
    let confirmed_near = |x: i64, y: i64, zr: f32, reach: i64| {
        square(x, y, reach)
            .filter(|&(a, b)| inside(a, b))
            .filter_map(|(a, b)| frame.depth.get(a as u32, b as u32))
            .any(|zo| (zo - zr).abs() <= tol.at(zr))
    };
    // How far the depth's outline may lie from the colour's, whole pixels: 0 for depth in
    // the colour view, 1 for a D435's or a Kinect's depth registered on the host.
    let edge_slack = frame.depth_edge_px.max(0.0).ceil() as i64;
    // A rim pixel the camera sees through is no evidence against the pose where the depth's
    // outline may lie that far inside the colour's and a measurement that near confirms the
    // surface; in depth of the colour view itself, only where the colour's edge lies exactly
    // on the outline and a neighbour confirms the surface (the depth's edge a pixel off).
    let edge_off = |i: i64, j: i64, x: i64, y: i64, zr: f32| {
        if edge_slack > 0 {
            confirmed_near(x, y, zr, edge_slack)
        } else {
            confirmed_near(x, y, zr, 1) && colour_edge_on_outline(&frame.color, w, i, j)
        }
    };
    // Confirmed pixels whose measurement lies well behind the rendered surface (but within
    // the tolerance): where a thin part's face could be the table under it.
    let mut deep = Vec::new();
    let at = |i: i64, j: i64| (j * w.side + i) as usize;
    // The rim pixels on a colour edge.
    let mut edged = vec![false; w.depth.len()];
    // The measured depth of each confirmed pixel, and of each pixel in front outside the
    // mask (as its negative): where an occluder meets the part.
    let mut seen = vec![0.0f32; w.depth.len()];
    // The pixels the camera sees through, for the hollows among them.
    let mut through = SeeThrough::new(w, k.width, k.height);
    // The outline's two sides: a pixel with a 4-neighbour across it. (The layer next in
    // would be spared a real sensor's flying pixels at depth edges, but a look-alike 8 %
    // smaller than the part overhangs by only 1–2 pixels at 0.45 m: on the corpus its rim
    // agreement is 0.55 here and 0.83 one layer in, a true pose's ≥ 0.8 in both.)
    let across = |i: i64, j: i64| {
        let on = on_part(i, j);
        FOUR_NEIGHBOURS
            .into_iter()
            .any(|(a, b)| on_part(i + a, j + b) != on)
    };
    for j in 0..w.side {
        for i in 0..w.side {
            let zr = w.depth[at(i, j)];
            let (x, y) = (w.x0 + i, w.y0 + j);
            if zr <= 0.0 || !inside(x, y) {
                continue;
            }
            e.rendered += 1;
            let rim = across(i, j);
            e.rim += usize::from(rim);
            let measured = frame.depth.get(x as u32, y as u32);
            let in_front = measured.is_some_and(|zo| zo < zr - tol.at(zr));
            match measured {
                Some(zo) if (zo - zr).abs() <= tol.at(zr) => {
                    e.support += 1;
                    seen[at(i, j)] = zo;
                    e.rim_support += usize::from(rim);
                    if zo - zr > spill_tol(zr) {
                        deep.push((x, y, zo, zr, rim));
                    }
                }
                Some(zo) if zo > zr && rim && edge_off(i, j, x, y, zr) => e.rim_excused += 1,
                Some(zo) if zo > zr => {
                    e.behind += 1;
                    e.rim_behind += usize::from(rim);
                    through.mark(i, j, rim);
                }
                Some(zo) => {
                    e.front += 1;
                    if mask.is_some_and(|m| m.get(x as u32, y as u32)) {
                        e.front_in_mask += 1;
                    } else {
                        seen[at(i, j)] = -zo;
                    }
                }
                None => {}
            }
            if rim && !in_front {
                e.rim_open += 1;
                if colour_edge(&frame.color, w, i, j) {
                    e.rim_edge += 1;
                    edged[at(i, j)] = true;
                }
            }
            if !in_front {
                visible += 1;
                if mask.is_some_and(|m| m.get(x as u32, y as u32)) {
                    inter += 1;
                }
            }
        }
    }
    e.hollow = through.hollow();
    e.behind -= e.hollow;
    // An occluder's pixels next to a confirmed one: nearer than it, or the part going on.
    if mask.is_some() {
        for j in 0..w.side {
            for i in 0..w.side {
                let zf = -seen[at(i, j)];
                if zf <= 0.0 {
                    continue;
                }
                let nearest = FOUR_NEIGHBOURS
                    .into_iter()
                    .map(|(a, b)| (i + a, j + b))
                    .filter(|&(a, b)| on_part(a, b) && seen[at(a, b)] > 0.0)
                    .map(|(a, b)| seen[at(a, b)])
                    .reduce(f32::min);
                if let Some(zs) = nearest {
                    e.occluder_rim += 1;
                    e.occluder_step += usize::from(zf < zs - tol.at(zs));
                }
            }
        }
    }
    if deep.len() * DEEP_SHARE >= e.rendered
        && let Some((plane, band)) = support_plane(frame, w, TABLE_BAND_M)
    {
        for &(x, y, zo, zr, rim) in &deep {
            let height = |z: f32| {
                let q: Point3<f32> = k.back_project(x as f64, y as f64, z as f64).cast();
                plane.distance(&q)
            };
            let (measured, rendered) = (height(zo), height(zr));
            // The face more than two bands (5 σ of the depth noise) above the plane: a face
            // pixel's noise takes it below halfway about once in 200.
            if rendered > 2.0 * band && measured.abs() < rendered / 2.0 {
                e.on_table += 1;
                e.support -= 1;
                e.behind += 1;
                e.rim_support -= usize::from(rim);
                e.rim_behind += usize::from(rim);
            }
        }
    }
    // The ring outside the outline, against the nearest rendered depth (3 × 3). Whether the
    // part goes on there in colour too is read on the same ring; where the depth's outline may
    // lie `edge_slack` pixels off the colour's, on the layer just beyond that band instead (a
    // registered depth's outline grows onto whatever is next to the part by up to that much,
    // so next to a true pose the ring itself continues the surface; a look-alike's face goes
    // on beyond it).
    let nearest_rendered = |i: i64, j: i64, r: i64| {
        square(i, j, r)
            .filter(|&(a, b)| on_part(a, b))
            .map(|(a, b)| w.depth[at(a, b)])
            .reduce(f32::min)
    };
    let beyond_slack =
        |i: i64, j: i64| edge_slack > 0 && !square(i, j, edge_slack).any(|(a, b)| on_part(a, b));
    // Spilling pixels: (x, y, measured depth, in the ring, seamless on the seam layer).
    let mut spilled = Vec::new();
    for j in 0..w.side {
        for i in 0..w.side {
            let (x, y) = (w.x0 + i, w.y0 + j);
            if on_part(i, j) || !inside(x, y) {
                continue;
            }
            let ring = across(i, j);
            let seam = if edge_slack == 0 {
                ring
            } else {
                beyond_slack(i, j)
            };
            let (Some(zo), true) = (frame.depth.get(x as u32, y as u32), ring || seam) else {
                continue;
            };
            let reach = if ring { 1 } else { edge_slack + 1 };
            let Some(zr) = nearest_rendered(i, j, reach) else {
                continue;
            };
            // Something in front of the part there (an occluder, a bin's wall) says nothing
            // of whether the part's surface goes on behind it: as an occluded rim pixel, no
            // opinion. (Counted, it made a pose on a larger look-alike half behind a wall
            // spill 0.41 where its open ring spills 0.8.)
            if zo < zr - tol.at(zr) {
                continue;
            }
            e.ring += usize::from(ring);
            e.seam += usize::from(seam);
            if (zo - zr).abs() <= spill_tol(zr) {
                // No rim pixel on a colour edge next to it (within the slack's reach).
                let unedged = |(a, b): (i64, i64)| !on_part(a, b) || !edged[at(a, b)];
                let seamless = seam
                    && if edge_slack == 0 {
                        FOUR_NEIGHBOURS
                            .into_iter()
                            .map(|(a, b)| (i + a, j + b))
                            .all(unedged)
                    } else {
                        square(i, j, edge_slack + 1).all(unedged)
                    };
                spilled.push((x, y, zo, ring, seamless));
            }
        }
    }
    let support = if spilled.is_empty() {
        None
    } else {
        standing_on(frame, w, SPILL_TOLERANCE * tol.part())
    };
    e.standing = support.is_some();
    // A measured pixel lies on the plane within the plane's band or within its own noise (far,
    // noisy depth scatters the table at a standing part's foot beyond the fit's band).
    let noise_band = |z: f32| NOISE_BAND_SIGMAS * frame.depth_sigma_at(z);
    for (x, y, zo, ring, seamless) in spilled {
        let q: Point3<f32> = k.back_project(x as f64, y as f64, zo as f64).cast();
        match support {
            Some((plane, band)) if plane.distance(&q).abs() <= band.max(noise_band(zo)) => {
                e.ring_on_support += usize::from(ring)
            }
            _ => {
                e.ring_spill += usize::from(ring);
                e.ring_seamless += usize::from(seamless);
            }
        }
    }
    if let Some(m) = mask {
        let area = m.count();
        e.mask_iou = Some(inter as f64 / (visible + area - inter).max(1) as f64);
        e.mask_ratio = Some(area as f64 / visible.max(1) as f64);
    }
    e
}

/// The colour profiles across the outline at the rim pixel `(i, j)` of `w`: along each
/// 4-neighbour direction that leaves the silhouette, the five pixels from 2 inside to 2
/// outside (the rim pixel at index 2), where all five are in the image.
fn profiles<'a>(
    color: &'a image::RgbImage,
    w: &'a Window,
    i: i64,
    j: i64,
) -> impl Iterator<Item = [[i32; 3]; 5]> + 'a {
    let (width, height) = (color.width() as i64, color.height() as i64);
    let pixel = move |a: i64, b: i64| {
        let (x, y) = (w.x0 + a, w.y0 + b);
        (x >= 0 && y >= 0 && x < width && y < height).then(|| color.get_pixel(x as u32, y as u32).0)
    };
    FOUR_NEIGHBOURS
        .into_iter()
        .filter(move |&(di, dj)| w.depth_at(w.x0 + i + di, w.y0 + j + dj) <= 0.0)
        .filter_map(move |(di, dj)| {
            let mut profile = [[0i32; 3]; 5];
            for (n, p) in profile.iter_mut().enumerate() {
                let k = n as i64 - 2;
                *p = pixel(i + di * k, j + dj * k)?.map(i32::from);
            }
            Some(profile)
        })
}

/// The sum over the channels of `a − b`'s magnitude.
fn contrast(a: [i32; 3], b: [i32; 3]) -> i32 {
    (0..3).map(|ch| (a[ch] - b[ch]).abs()).sum()
}

/// Whether the colour image has an edge across the outline at the rim pixel `(i, j)` of `w`:
/// the mean colour of two pixels differs from the next two's by [`EDGE_CONTRAST`], split at
/// the rendered outline or a pixel inside it. Means of two damp the colour noise and take an
/// edge a pixel off either way at half its contrast (a sensor's depth-to-colour registration
/// moves the pose by a pixel or two). An edge two or more pixels outside does not count: that
/// is where a 9 % larger look-alike's outline lies around a pose on its face.
fn colour_edge(color: &image::RgbImage, w: &Window, i: i64, j: i64) -> bool {
    let sum = |a: [i32; 3], b: [i32; 3]| std::array::from_fn(|ch| a[ch] + b[ch]);
    profiles(color, w, i, j).any(|p| {
        (1..=2).any(|s| contrast(sum(p[s - 1], p[s]), sum(p[s + 1], p[s + 2])) >= 2 * EDGE_CONTRAST)
    })
}

/// Whether the colour image's edge lies exactly on the outline at the rim pixel `(i, j)`:
/// the step from the rim pixel to the one outside it is at least [`EDGE_CONTRAST`] and larger
/// than the steps a pixel in and a pixel out. A pose on a smaller look-alike overhangs its
/// edge by a pixel or more, so the step lies inside.
fn colour_edge_on_outline(color: &image::RgbImage, w: &Window, i: i64, j: i64) -> bool {
    profiles(color, w, i, j).any(|p| {
        let step = contrast(p[2], p[3]);
        step >= EDGE_CONTRAST && step > contrast(p[1], p[2]) && step >= contrast(p[3], p[4])
    })
}

/// The support plane around the window `w` (the table, a bin's floor), with its band.
fn support_plane(frame: &RgbdFrame, w: &Window, band_m: f32) -> Option<(Plane, f32)> {
    let half = w.side as f64 / 2.0;
    let centre = (w.x0 as f64 + half, w.y0 as f64 + half);
    plane::support(&frame.intrinsics, &frame.depth, centre, half, band_m, 0.0)
}

/// The plane the posed part stands on, with its band, when the part clearly stands out of
/// it: most of the rendered surface more than two bands in front of it and hardly any behind
/// it. `None` for a flat part on it (its top face within two bands: a thin look-alike's face
/// could then pass for the table) or a pose sunk into it.
fn standing_on(frame: &RgbdFrame, w: &Window, band_m: f32) -> Option<(Plane, f32)> {
    let k = &frame.intrinsics;
    let (plane, band) = support_plane(frame, w, band_m)?;
    let mut heights: Vec<f32> = (0..w.side * w.side)
        .filter(|&n| w.depth[n as usize] > 0.0)
        .map(|n| {
            let (i, j) = (n % w.side, n / w.side);
            let z = w.depth[n as usize] as f64;
            let p = k.back_project((w.x0 + i) as f64, (w.y0 + j) as f64, z);
            plane.distance(&p.cast())
        })
        .collect();
    if heights.is_empty() {
        return None;
    }
    heights.sort_by(f32::total_cmp);
    let quantile = |q: f64| heights[((heights.len() - 1) as f64 * q) as usize];
    (quantile(0.5) > 2.0 * band && quantile(0.1) > -band).then_some((plane, band))
}

/// The least evidence a pose must have to be published (chosen on the development corpus:
/// `scripts/corpus.sh --no-verify` and `scripts/evidence_stats.py`, held-out parts apart).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Thresholds {
    /// Least fraction of the rim the measurement confirms: a pose on a smaller look-alike, or
    /// shifted off the part, overhangs its rim onto what lies behind.
    pub min_rim_agreement: f64,
    /// Most fraction of the surface the camera sees through.
    pub max_free_space: f64,
    /// Least fraction of the rendered part the measurement confirms (occlusion included: a
    /// part less than this visible is not published).
    pub min_coverage: f64,
    /// Least IoU of the visible silhouette with the segmenter's mask, when there is one: a
    /// pose sunk behind other parts, whose measurement lies in front, explains none of it.
    pub min_mask_iou: f64,
    /// Most area of the segmenter's mask over the pose's visible silhouette, when there is a
    /// mask: the segment of a larger look-alike overflows the pose of the smaller part there
    /// (8 % larger: area 1.18, on real YCB-V depth 1.19). Right registrations on the
    /// no-verify corpora: median 1.03, 95 % ≤ 1.06, 99 % ≤ 1.11–1.28 (a refused one is
    /// retried).
    pub max_mask_ratio: f64,
    /// The band, pixels, the mask may overflow the visible silhouette by all around it
    /// whatever `max_mask_ratio` says, the outline taken as a disc's of the visible area: a
    /// small part's segment is a pixel off its outline as a large one's is, and that pixel is
    /// a larger share of its area (the YCB mustard at 2.3 m on σ 22 mm depth, 660 pixels: its
    /// right poses' segments overflowed by 16–28 %, and the search refused it for 38 frames;
    /// 1.5 pixels allow 21 %). A look-alike 8 % larger overflows a part 90 pixels across (a
    /// 40 mm gear at 0.45 m) by 3.6 pixels; there the band allows 6 %.
    /// Only for a part hidden by at most [`BAND_MOST_HIDDEN`]: the visible fragment of one
    /// behind an occluder is judged on `max_mask_ratio` alone (the YCB banana 60 % hidden at
    /// 2.4 m, 144 pixels seen and 35 on their rim, overflowed by 22 % and was registered
    /// 0.12 d off with the band).
    pub mask_band_px: f64,
    /// Most fraction of the ring just outside the silhouette where the measured surface goes
    /// on: a pose on a larger look-alike leaves its outline all around. A tracked thin gear's
    /// true pose spills up to 0.70 where no support plane is found (`out/corpus_v9`, the
    /// 80-tooth gear), so tracking allows 0.72. Right registrations of a part not standing out
    /// of a plane spill at most 0.57 on five corpora (`out/corpus_v9`, `_t1`–`_t4`: 10 457
    /// registrations); the 80-tooth gear's search in clutter registered a touching larger
    /// look-alike at 0.66 (mask IoU 0.75, ratio 0.81: 2 wrong poses, the last in
    /// `out/corpus_t4`), so a registration allows 0.6.
    pub max_spill: f64,
    /// The same for a part that stands out of its support plane ([`Evidence::standing`]):
    /// the table's pixels are out of the spill then, so the bound can be tight. Right poses
    /// on the corpora (`out/corpus_v9`, `out/corpus_t1`: 8 692 standing) spill at most 0.32
    /// (registrations 0.13); a 12-tooth gear's search registered a touching 5–15 % larger
    /// look-alike that spilled 0.61 (then tracked at 0.59–0.66: 41 wrong poses, under
    /// `max_spill`'s 0.72, which a thin gear's true pose needs where no plane is found).
    pub max_spill_standing: f64,
    /// Most fraction of the ring where the part goes on in depth *and* in colour
    /// ([`Evidence::seamless_spill`]): what depth alone cannot tell — a thin part's true pose
    /// spills onto the table across a colour edge, a pose on a larger look-alike's face onto
    /// the same face. Right registrations on `out/corpus_t4` and `out/corpus_o1` (4 279, blurred
    /// fast scenes included) at most 0.114, on real YCB-V depth 0.00–0.04; the 80-tooth gear's
    /// registration on its 9 % larger look-alike (`out/corpus_o1`, clutter seed 305: spill 0.53,
    /// mask IoU 0.74, inside the right ones' range of both) 0.215.
    pub max_seamless: f64,
    /// Most fraction of the rendered part with a measurement in front of it: an occluder, or a
    /// pose sunk behind the surfaces the camera sees. A registration must see 30 % of its part
    /// (0.7; it was 0.3, when a registration's score took its IoU over the whole silhouette:
    /// on the occlusion corpora, seeds 704 and 804/821, ADD-S over the frames ≥ 30 % visible
    /// went from 89.0 and 85.2 % to 97.4 and 97.8 %, no pose published off by more than 0.1 d).
    pub max_front: f64,
    /// Most fraction of the rendered part with a measurement in front of it *inside the
    /// segment* ([`Evidence::unexplained_front`]): an occluder is seen as one — the segmenter
    /// leaves it out — so what lies in front within the segment is the part's own surface (or a
    /// look-alike's the segment took in) and the pose is sunk behind it. Right search
    /// candidates on the occlusion and clutter corpora (seeds 704–705, 804–822): at most
    /// 0.022; wrong ones median 0.025, 90 % ≤ 0.10.
    pub max_unexplained_front: f64,
    /// Most fraction of the surface the camera may see through ([`Evidence::free_space`])
    /// while less than `min_outline_on_edges` of the open outline lies on a colour edge
    /// ([`Evidence::edge_agreement`]): a pose off its part on both counts at once. On the
    /// final reports of the corpora c_A3, c_H3 and c_S (49 844 tracked poses within 0.1 d in
    /// ADD-S, click, reference and gt-mask) the rule holds for 130 (0.3 %), nearly all the
    /// 80-tooth gear's in clutter a frame at a time: seen through by a fifth and a fifth of
    /// the outline on edges where the frame before read 0 and 95 % — its track shifted 8–11 mm
    /// in its plane beside a touching look-alike (0.2–0.27 d in ADD against its symmetries;
    /// ADD-S reads a flat part's in-plane shift as 2 mm). It holds too for both transition
    /// frames of the one slide onto a look-alike seen (c_S g40 seed 1122, reference, the
    /// published turn held: 0.23 / 0.28 and 0.25 / 0.44), after which the slid pose looked
    /// ordinary (0.11 / 0.77) and 32 frames were published 12 mm off. The tracking tries the
    /// rescue's registrations on such a pose first; a refused one is a loss the same frame's
    /// search repairs. A registration's `max_free_space` is below it.
    pub max_free_space_off_edges: f64,
    /// See `max_free_space_off_edges`.
    pub min_outline_on_edges: f64,
    /// Where what the pose takes for an occluder (measured in front, outside the segment)
    /// covers at least `occluder_share` of the rendered part, the least fraction of that
    /// occluder's edge against the part where it stands clearly in front of it
    /// ([`Evidence::occluder_in_front`]). An occluder is nearer than what it hides; a
    /// measured surface that goes on at the part's own depth is the part itself, which the
    /// segment took in only some of, and the pose hides behind it. On the corpora of seed-bases
    /// 1500 and 1600 (occlusion, clutter, noise; 12 hypotheses refined, as registrations) the
    /// right registrations behind such an occluder read 0.60-1.0 (and 0.23 a mustard's behind
    /// an occluder close to it, a pose refused as seen through by 21 % anyway); a banana's
    /// registration seen end-on on noisy depth (`noise` seed 1603, click: 0.21 d off,
    /// confidence 0.61) 0.08, its body beyond a segment of a third of it taken for an occluder
    /// over 32 % of the pose. With 6 hypotheses (and 6 rivals) the check changes none of those
    /// 240 runs.
    pub min_occluder_in_front: f64,
    /// See `min_occluder_in_front`: right registrations with an occluder that does not stand
    /// in front had at most 15 % of the part behind it (noisy depth's scatter), the banana 32 %.
    pub occluder_share: f64,
    /// Least published confidence ([`confidence`]). For a registration: 0.6, chosen on every
    /// search candidate's confidence and truth (`superpose eval --accept-confidence 0.3`, the
    /// reports' `search_candidates`; `scripts/corpus.sh --accept-confidence`) over 520 corpus
    /// runs (20 parts; clutter with touching look-alikes, fast, noise, occlusion, out of view,
    /// long absence; seeds 700–1224): of 3 761 right candidates that pass the checks above, 5 %
    /// score under 0.69 (fast scenes' motion blur, thin gears' noisy segments), the least
    /// 0.39; of ~3 000 wrong ones two pass them — a 40-tooth gear's pose on a touching
    /// look-alike at 0.52 (its segment covers 57 % of the silhouette) and an 80-tooth gear's
    /// at 0.83 (which no threshold stops). Earlier, before the seamless-spill check, a 40-tooth
    /// gear's look-alike passed at 0.585 (mask ratio 0.78, IoU 0.78, spill 0.28; the
    /// threshold was 0.7 since). On real YCB-V depth right poses score 0.38–0.61 (their rims
    /// lose 1–2 px to the sensor's depth-to-colour registration): a cell whose own eval runs
    /// show it can set `[pipeline] accept_confidence` lower.
    pub min_confidence: f64,
    /// No other of the registration's candidates, a different pose (0.1 d away in ADD-S),
    /// may pass these thresholds too (`pipeline/verify.rs`): where two do, the frame does not
    /// tell which pose the part is in.
    pub unrivalled: bool,
}

/// The most of a part's rendered pixels an occluder may hide for its segment to be allowed
/// [`Thresholds::mask_band_px`].
pub const BAND_MOST_HIDDEN: f64 = 0.1;

impl Thresholds {
    /// For a registration (a search, a re-registration, an enrollment): the pose must prove
    /// itself — its outline confirmed, nothing seen through, the segment explained.
    pub const REGISTER: Thresholds = Thresholds {
        min_rim_agreement: 0.7,
        max_free_space: 0.07,
        min_coverage: 0.25,
        min_mask_iou: 0.4,
        max_mask_ratio: 1.15,
        mask_band_px: 1.5,
        max_spill: 0.6,
        max_spill_standing: 0.45,
        max_seamless: 0.15,
        max_front: 0.7,
        max_unexplained_front: 0.05,
        max_free_space_off_edges: 0.15,
        min_outline_on_edges: 0.5,
        min_occluder_in_front: 0.2,
        occluder_share: 0.2,
        min_confidence: 0.6,
        unrivalled: true,
    };

    /// For a tracked pose, which follows a verified one: it must not contradict the
    /// measurement (a fast part's motion blur softens its outline and the segment, so the rim,
    /// the free space and the segment's agreement are looser).
    pub const TRACK: Thresholds = Thresholds {
        min_rim_agreement: 0.45,
        max_free_space: 0.25,
        min_coverage: 0.25,
        min_mask_iou: 0.45,
        max_mask_ratio: f64::INFINITY,
        mask_band_px: 0.0,
        max_spill: 0.72,
        max_spill_standing: 0.45,
        max_seamless: 1.0,
        max_front: 1.0,
        max_unexplained_front: 1.0,
        max_free_space_off_edges: 0.15,
        min_outline_on_edges: 0.5,
        min_occluder_in_front: 0.0,
        occluder_share: 1.0,
        min_confidence: 0.0,
        unrivalled: false,
    };
}

/// Why a pose was not published.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Refusal {
    /// Too little of the rim is confirmed.
    Rim {
        /// The rim's agreement.
        agreement: f64,
    },
    /// The camera sees through too much of the surface.
    FreeSpace {
        /// The fraction seen through.
        fraction: f64,
    },
    /// Too little of the part is confirmed.
    Coverage {
        /// The fraction confirmed.
        coverage: f64,
    },
    /// The measured surface goes on beyond the silhouette.
    Spill {
        /// The fraction of the ring where it does.
        fraction: f64,
    },
    /// The measured surface goes on beyond the silhouette in depth and in colour.
    Seamless {
        /// The fraction of the ring where it does.
        fraction: f64,
    },
    /// The confidence is below the threshold.
    Confidence {
        /// The confidence.
        confidence: f64,
    },
    /// Too much of the part has a measurement in front of it.
    Front {
        /// The fraction.
        fraction: f64,
    },
    /// Too much of the part lies behind what its own segment shows.
    UnexplainedFront {
        /// The fraction.
        fraction: f64,
    },
    /// The camera sees through the surface and the outline is off the colour's edges.
    OffEdges {
        /// The fraction seen through.
        free_space: f64,
        /// The fraction of the open rim on a colour edge ([`Evidence::edge_agreement`]).
        agreement: f64,
    },
    /// The pipeline segments the part, but had no segment for this pose to agree with.
    NoSegment,
    /// The visible silhouette and the segmenter's mask disagree.
    Mask {
        /// Their IoU.
        iou: f64,
    },
    /// The segment is larger than the pose's visible silhouette (a larger look-alike).
    Overflow {
        /// The mask's area over the silhouette's.
        ratio: f64,
    },
    /// The segment was cut to the part's reach and too little of the outline lies on a
    /// colour edge to stand in for the segment's own outline there.
    CutOutline {
        /// The fraction of the open rim on a colour edge ([`Evidence::edge_agreement`]).
        agreement: f64,
    },
    /// What the pose takes for an occluder goes on at the part's own depth where it meets
    /// the part, instead of standing in front of it.
    OccluderBehind {
        /// The fraction of the rendered part behind it.
        share: f64,
        /// The fraction of its edge against the part where it stands in front.
        in_front: f64,
    },
    /// Another of the registration's candidates, a different pose, passes the verification
    /// too: the frame does not single out one pose.
    Ambiguous {
        /// ADD-S between the two poses, part diameters.
        apart_d: f64,
        /// The other pose's confidence.
        confidence: f64,
    },
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Refusal::Rim { agreement } => {
                write!(f, "only {:.0} % of the rim confirmed", agreement * 100.0)
            }
            Refusal::FreeSpace { fraction } => write!(
                f,
                "the camera sees through {:.0} % of the surface",
                fraction * 100.0
            ),
            Refusal::Coverage { coverage } => {
                write!(f, "only {:.0} % of the part confirmed", coverage * 100.0)
            }
            Refusal::Spill { fraction } => write!(
                f,
                "the surface goes on beyond {:.0} % of the outline",
                fraction * 100.0
            ),
            Refusal::Seamless { fraction } => write!(
                f,
                "the part's surface and colour go on beyond {:.0} % of the outline",
                fraction * 100.0
            ),
            Refusal::Confidence { confidence } => {
                write!(
                    f,
                    "confidence {confidence:.2} below the acceptance threshold"
                )
            }
            Refusal::Front { fraction } => write!(
                f,
                "{:.0} % of the part lies behind what the camera sees",
                fraction * 100.0
            ),
            Refusal::UnexplainedFront { fraction } => write!(
                f,
                "{:.0} % of the part lies behind its own segment",
                fraction * 100.0
            ),
            Refusal::OffEdges {
                free_space,
                agreement,
            } => write!(
                f,
                "the camera sees through {:.0} % of the surface and only {:.0} % of the outline lies on a colour edge",
                free_space * 100.0,
                agreement * 100.0
            ),
            Refusal::NoSegment => write!(f, "no segment of the part to confirm the pose"),
            Refusal::Overflow { ratio } => write!(
                f,
                "the segment is {:.0} % larger than the silhouette",
                (ratio - 1.0) * 100.0
            ),
            Refusal::CutOutline { agreement } => write!(
                f,
                "the segment was cut to the part's reach and only {:.0} % of the outline lies on a colour edge",
                agreement * 100.0
            ),
            Refusal::Mask { iou } => write!(
                f,
                "the silhouette agrees with the segment at IoU {iou:.2} only"
            ),
            Refusal::OccluderBehind { share, in_front } => write!(
                f,
                "{:.0} % of the part lies behind a surface that goes on at its own depth (in front of it along {:.0} % of their edge)",
                share * 100.0,
                in_front * 100.0
            ),
            Refusal::Ambiguous {
                apart_d,
                confidence,
            } => write!(
                f,
                "another pose {apart_d:.2} diameters away explains the frame too (confidence {confidence:.2})"
            ),
        }
    }
}

impl Thresholds {
    /// No verification: every pose passes (`superpose eval --no-verify`, for measuring).
    pub const NONE: Thresholds = Thresholds {
        min_rim_agreement: 0.0,
        max_free_space: 1.0,
        min_coverage: 0.0,
        min_mask_iou: 0.0,
        max_mask_ratio: f64::INFINITY,
        mask_band_px: 0.0,
        max_spill: 1.0,
        max_spill_standing: 1.0,
        max_seamless: 1.0,
        max_front: 1.0,
        max_unexplained_front: 1.0,
        max_free_space_off_edges: 1.0,
        min_outline_on_edges: 0.0,
        min_occluder_in_front: 0.0,
        occluder_share: 1.0,
        min_confidence: 0.0,
        unrivalled: false,
    };

    /// Whether `e` is enough to publish the pose; the first check it fails. `segmented`:
    /// the pipeline segments the part itself (not the oracle's masks), so a pose must agree
    /// with a segment of this frame — a tracked pose without one may have slid onto a flat
    /// surface that confirms any flat part lying in it.
    /// `score` is the pose's render-and-compare score.
    pub fn check(&self, e: &Evidence, segmented: bool, score: f64) -> Result<(), Refusal> {
        if segmented && e.mask_iou.is_none() {
            return Err(Refusal::NoSegment);
        }
        if e.coverage() < self.min_coverage {
            return Err(Refusal::Coverage {
                coverage: e.coverage(),
            });
        }
        if e.front_fraction() > self.max_front {
            return Err(Refusal::Front {
                fraction: e.front_fraction(),
            });
        }
        if e.unexplained_front() > self.max_unexplained_front {
            return Err(Refusal::UnexplainedFront {
                fraction: e.unexplained_front(),
            });
        }
        if e.occluder_fraction() >= self.occluder_share
            && e.occluder_in_front() < self.min_occluder_in_front
        {
            return Err(Refusal::OccluderBehind {
                share: e.occluder_fraction(),
                in_front: e.occluder_in_front(),
            });
        }
        if e.free_space() > self.max_free_space {
            return Err(Refusal::FreeSpace {
                fraction: e.free_space(),
            });
        }
        if e.free_space() > self.max_free_space_off_edges
            && e.edge_agreement() < self.min_outline_on_edges
        {
            return Err(Refusal::OffEdges {
                free_space: e.free_space(),
                agreement: e.edge_agreement(),
            });
        }
        if let Some(iou) = e.mask_iou.filter(|&i| i < self.min_mask_iou) {
            return Err(Refusal::Mask { iou });
        }
        let visible = e.rendered.saturating_sub(e.front).max(1) as f64;
        let band = if e.front_fraction() <= BAND_MOST_HIDDEN {
            // The outline of a disc of the visible area: a toothed outline's pixels do not
            // count (the 36-tooth gear's click segment took in a touching look-alike, 16 %
            // over; its rim allowed 30 %).
            self.mask_band_px * 2.0 * (std::f64::consts::PI * visible).sqrt() / visible
        } else {
            0.0
        };
        let max_ratio = self.max_mask_ratio.max(1.0 + band);
        if let Some(ratio) = e.mask_ratio.filter(|&r| r > max_ratio) {
            return Err(Refusal::Overflow { ratio });
        }
        if e.rim_agreement() < self.min_rim_agreement {
            return Err(Refusal::Rim {
                agreement: e.rim_agreement(),
            });
        }
        let max_spill = if e.standing {
            self.max_spill.min(self.max_spill_standing)
        } else {
            self.max_spill
        };
        if e.spill() > max_spill {
            return Err(Refusal::Spill {
                fraction: e.spill(),
            });
        }
        if e.seamless_spill() > self.max_seamless {
            return Err(Refusal::Seamless {
                fraction: e.seamless_spill(),
            });
        }
        let c = confidence(score, e);
        if c < self.min_confidence {
            return Err(Refusal::Confidence { confidence: c });
        }
        Ok(())
    }
}

/// The published confidence: the render-and-compare score weighted by the rim's agreement
/// (a pose that explains the part's inside but not its outline is worth less).
pub fn confidence(score: f64, e: &Evidence) -> f64 {
    (score * e.rim_agreement()).clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A registration's evidence that passes every check, its ring spilling `spill`.
    fn spilling(spill: f64, standing: bool) -> Evidence {
        Evidence {
            rendered: 1000,
            support: 950,
            behind: 10,
            front: 20,
            front_in_mask: 0,
            rim: 150,
            rim_support: 140,
            rim_behind: 5,
            ring: 150,
            ring_spill: (spill * 150.0).round() as usize,
            ring_on_support: if standing { 40 } else { 0 },
            on_table: 0,
            standing,
            rim_open: 145,
            rim_edge: 130,
            rim_excused: 0,
            hollow: 0,
            seam: 150,
            ring_seamless: 0,
            occluder_rim: 0,
            occluder_step: 0,
            mask_iou: Some(0.85),
            mask_ratio: Some(1.02),
        }
    }

    /// A disc of radius 10 px about frame pixel (60, 40) rendered at `z` in a 40 px window.
    fn disc_window(z: f32) -> Window {
        let (x0, y0, side) = (40i64, 20i64, 40i64);
        Window {
            x0,
            y0,
            side,
            depth: (0..side * side)
                .map(|n| {
                    let (x, y) = (x0 + n % side - 60, y0 + n / side - 40);
                    if x * x + y * y <= 100 { z } else { 0.0 }
                })
                .collect(),
        }
    }

    /// The part `disc_window` renders: a disc 17 mm across, 2 mm thick.
    fn disc_model() -> PoseModel {
        PoseModel::new(
            std::sync::Arc::new(crate::mesh::primitives::cylinder(0.0085, 0.002, 24)),
            &crate::mesh::symmetry::SymmetrySpec::None,
        )
    }

    /// A 160 × 120 frame of `depth` and `color` (fx = fy = 600, the discs' camera), its depth
    /// in the colour's view and its noise undeclared.
    fn disc_frame(depth: crate::imaging::DepthImage, color: image::RgbImage) -> RgbdFrame {
        RgbdFrame {
            seq: 0,
            stamp: std::time::Duration::ZERO,
            color,
            depth,
            intrinsics: crate::geometry::Intrinsics::new(600.0, 600.0, 80.0, 60.0, 160, 120),
            depth_edge_px: 0.0,
            depth_sigma_per_m2: 0.0,
        }
    }

    /// A disc of radius 10 px rendered at 0.5 m in a 40 px window, against a frame where the
    /// measured surface (at the same depth: a thin part's table is within the spill's
    /// tolerance at worst) is `part_px` in radius and coloured grey inside `grey_px`, brown
    /// outside.
    fn disc_evidence(part_px: f64, grey_px: f64) -> Evidence {
        disc_evidence_on(part_px, grey_px, 0.5005)
    }

    /// The same with the background at `behind_m`.
    fn disc_evidence_on(part_px: f64, grey_px: f64, behind_m: f32) -> Evidence {
        disc_evidence_registered(part_px, grey_px, behind_m, 0.0)
    }

    /// The same with the depth's outline `depth_edge_px` uncertain (registered on the host).
    fn disc_evidence_registered(
        part_px: f64,
        grey_px: f64,
        behind_m: f32,
        depth_edge_px: f32,
    ) -> Evidence {
        let (cx, cy) = (60.0, 40.0);
        let r = |x: i64, y: i64| ((x as f64 - cx).powi(2) + (y as f64 - cy).powi(2)).sqrt();
        let w = disc_window(0.5);
        let mut depth = crate::imaging::DepthImage::new(160, 120);
        let mut color = image::RgbImage::new(160, 120);
        for y in 0..120 {
            for x in 0..160 {
                let d = r(x, y);
                depth.data[(y * 160 + x) as usize] = if d <= part_px { 0.5 } else { behind_m };
                let c = if d <= grey_px {
                    [160, 162, 170]
                } else {
                    [120, 80, 50]
                };
                color.put_pixel(x as u32, y as u32, image::Rgb(c));
            }
        }
        let frame = RgbdFrame {
            depth_edge_px,
            ..disc_frame(depth, color)
        };
        evidence_in(&w, &disc_model(), &frame, None)
    }

    /// A 17 mm disc at 0.5 m whose measurement is 30 mm deeper over a patch of it (beyond the
    /// 4.9 mm tolerance): enclosed by the confirmed face, a hollow its CAD fills in (a cup's
    /// inside, a handle's gap) and no evidence against the pose, in the verification and the
    /// score alike; reaching the outline, a pose the camera sees through.
    #[test]
    fn a_hollow_inside_the_silhouette_is_seen_into_not_through() {
        let w = disc_window(0.5);
        let model = disc_model();
        let seen = |deep: &dyn Fn(i64, i64) -> bool| {
            let mut depth = crate::imaging::DepthImage::new(160, 120);
            for y in 0..120i64 {
                for x in 0..160i64 {
                    let on = (x - 60).pow(2) + (y - 40).pow(2) <= 100;
                    depth.data[(y * 160 + x) as usize] = match (on, deep(x - 60, y - 40)) {
                        (true, true) => 0.53,
                        (true, false) => 0.5,
                        (false, _) => 0.6,
                    };
                }
            }
            let frame = disc_frame(depth, image::RgbImage::new(160, 120));
            let score = crate::pose::score::score_in(
                &w,
                &model,
                &frame,
                None,
                crate::pose::score::Silhouette::Visible,
            );
            (evidence_in(&w, &model, &frame, None), score)
        };
        // A round patch 4 px in radius in the middle: 49 pixels.
        let (cup, score) = seen(&|x, y| x * x + y * y <= 16);
        assert_eq!((cup.hollow, cup.behind), (49, 0), "{cup:?}");
        assert_eq!(cup.free_space(), 0.0);
        assert_eq!(score.depth_agreement, 1.0, "{score:?}");
        // A notch from the middle out through the outline on the right: the same depth, but
        // the camera sees past the pose's edge.
        let (notch, score) = seen(&|x, y| x >= 0 && y.abs() <= 3);
        assert_eq!(notch.hollow, 0, "{notch:?}");
        assert!(notch.free_space() > 0.1, "{notch:?}");
        assert!(score.depth_agreement < 0.9, "{score:?}");
    }

    /// A 17 mm disc at 2.2 m whose measurement steps 12 mm about its face (a Kinect's
    /// disparity steps there lie 30 mm apart): a third of it lies beyond the part's own 4.9 mm
    /// tolerance behind the face; within the frame's declared noise, none does.
    #[test]
    fn far_depth_is_read_within_the_noise_the_frame_declares() {
        let within = |x: i64, y: i64| (x - 60).pow(2) + (y - 40).pow(2) <= 100;
        let w = disc_window(2.2);
        let mut depth = crate::imaging::DepthImage::new(160, 120);
        for y in 0..120i64 {
            for x in 0..160i64 {
                depth.data[(y * 160 + x) as usize] = if within(x, y) {
                    2.2 + 0.012 * (x % 3 - 1) as f32
                } else {
                    3.0
                };
            }
        }
        let model = disc_model();
        let evidence = |sigma: f32| {
            let frame = RgbdFrame {
                depth_sigma_per_m2: sigma,
                ..disc_frame(depth.clone(), image::RgbImage::new(160, 120))
            };
            evidence_in(&w, &model, &frame, None)
        };
        let undeclared = evidence(0.0);
        assert!(undeclared.free_space() > 0.25, "{undeclared:?}");
        let kinect = evidence(0.0022);
        assert!(
            kinect.free_space() == 0.0 && kinect.coverage() > 0.99,
            "{kinect:?}"
        );
    }

    /// Depth cannot tell a thin part on its table from a pose on a larger look-alike's face:
    /// both spill all around. The colour can: the part's outline lies on a colour edge (also a
    /// pixel off, as a sensor's registration leaves it), the look-alike's face goes on.
    #[test]
    fn the_colour_tells_a_larger_look_alike_from_the_table() {
        let table = disc_evidence(10.0, 10.0);
        let off_by_one = disc_evidence(10.0, 11.0);
        let look_alike = disc_evidence(13.0, 13.0);
        for e in [&table, &off_by_one, &look_alike] {
            assert!(e.spill() > 0.9, "spill {}", e.spill());
        }
        assert!(table.edge_agreement() > 0.95, "{table:?}");
        assert!(off_by_one.edge_agreement() > 0.95, "{off_by_one:?}");
        assert_eq!(table.seamless_spill(), 0.0);
        assert_eq!(off_by_one.seamless_spill(), 0.0);
        assert!(look_alike.edge_agreement() < 0.05, "{look_alike:?}");
        assert!(look_alike.seamless_spill() > 0.9, "{look_alike:?}");
        let t = Thresholds {
            max_spill: 1.0,
            ..Thresholds::REGISTER
        };
        assert!(matches!(
            t.check(&look_alike, false, 1.0),
            Err(Refusal::Seamless { .. })
        ));
        assert!(!matches!(
            t.check(&table, false, 1.0),
            Err(Refusal::Seamless { .. })
        ));
    }

    /// A registered camera's depth edge a pixel short of the colour's: the rim pixels it sees
    /// through are excused where the colour's edge lies exactly on the outline. A pose on a
    /// part a pixel smaller (a 5–10 % smaller look-alike at the working distance) overhangs
    /// both edges, and nothing is excused.
    #[test]
    fn a_depth_edge_a_pixel_off_is_excused_only_where_the_colour_edge_is_on_the_outline() {
        let short_depth = disc_evidence_on(9.0, 10.0, 0.6);
        assert_eq!(short_depth.rim_excused, short_depth.rim, "{short_depth:?}");
        assert_eq!(short_depth.rim_behind, 0, "{short_depth:?}");
        let smaller = disc_evidence_on(9.0, 9.0, 0.6);
        assert_eq!(smaller.rim_excused, 0, "{smaller:?}");
        assert_eq!(smaller.rim_behind, smaller.rim, "{smaller:?}");
    }

    /// Depth registered on the host (a D435's: 0.8 colour pixels of slack): its outline a
    /// pixel inside the colour's is no evidence against the pose even where the colour has no
    /// sharp edge (a fast part's motion blur), and its outline a pixel outside spills (the
    /// spill's bound still holds) but is not taken for a look-alike's face going on, edge or
    /// no edge; two pixels either way (a look-alike 10–20 % smaller or larger at the working
    /// distance) still count. Depth in the colour view itself has no such slack.
    #[test]
    fn a_registered_depths_outline_is_read_with_its_slack() {
        let blurred = 40.0;
        let short = disc_evidence_registered(9.0, blurred, 0.6, 0.8);
        assert_eq!(short.rim_excused, short.rim, "{short:?}");
        let aligned = disc_evidence_registered(9.0, blurred, 0.6, 0.0);
        assert_eq!(aligned.rim_behind, aligned.rim, "{aligned:?}");
        let smaller = disc_evidence_registered(8.0, blurred, 0.6, 0.8);
        assert!(smaller.rim_agreement() < 0.1, "{smaller:?}");
        let wide = disc_evidence_registered(11.0, blurred, 0.6, 0.8);
        assert!(wide.spill() > 0.9, "{wide:?}");
        assert_eq!(wide.seamless_spill(), 0.0, "{wide:?}");
        assert!(wide.seam > 50, "{wide:?}");
        let wide_aligned = disc_evidence_registered(11.0, blurred, 0.6, 0.0);
        assert!(wide_aligned.seamless_spill() > 0.9, "{wide_aligned:?}");
        let larger = disc_evidence_registered(13.0, 13.0, 0.6, 0.8);
        assert!(larger.spill() > 0.9, "{larger:?}");
        assert!(larger.seamless_spill() > 0.9, "{larger:?}");
    }

    /// A thin part's true pose spills onto the table it lies on (no plane is found that it
    /// stands out of): up to `max_spill`. A part standing out of its plane has the table taken
    /// out of the spill: what is left is its own surface going on, bounded tighter — the
    /// larger look-alike the 12-tooth gear's search registered (0.61) is refused.
    #[test]
    fn a_standing_part_spills_less_than_a_thin_one_may() {
        for t in [Thresholds::REGISTER, Thresholds::TRACK] {
            assert_eq!(t.check(&spilling(0.55, false), true, 0.9), Ok(()));
            assert!(matches!(
                t.check(&spilling(0.55, true), true, 0.9),
                Err(Refusal::Spill { .. })
            ));
            assert_eq!(t.check(&spilling(0.3, true), true, 0.9), Ok(()));
            assert!(matches!(
                t.check(&spilling(0.75, false), true, 0.9),
                Err(Refusal::Spill { .. })
            ));
        }
    }

    /// A tracked thin gear's true pose spills up to 0.70 (no plane under it); a registration
    /// must prove itself: the 80-tooth gear's larger look-alike (0.66) is refused there.
    #[test]
    fn a_registration_spills_less_than_a_tracked_pose_may() {
        let look_alike = spilling(0.66, false);
        assert!(matches!(
            Thresholds::REGISTER.check(&look_alike, true, 0.9),
            Err(Refusal::Spill { .. })
        ));
        assert_eq!(Thresholds::TRACK.check(&look_alike, true, 0.9), Ok(()));
        assert_eq!(
            Thresholds::REGISTER.check(&spilling(0.57, false), true, 0.9),
            Ok(())
        );
    }

    /// A segment may overflow the visible silhouette by `mask_band_px` all around it (the
    /// outline of a disc of its area): a share of a small part's area (660 pixels: 21 %), of
    /// a large one's hardly any (there `max_mask_ratio` holds), however toothed its outline;
    /// not for a part largely hidden.
    #[test]
    fn a_small_parts_segment_may_overflow_it_by_a_pixel() {
        let part = |rendered: usize, front: usize, rim_open: usize, ratio: f64| Evidence {
            rendered,
            support: (rendered - front) * 95 / 100,
            behind: rendered / 100,
            front,
            rim_open,
            mask_ratio: Some(ratio),
            ..spilling(0.3, false)
        };
        let t = Thresholds::REGISTER;
        let overflows =
            |e: &Evidence| matches!(t.check(e, true, 0.9), Err(Refusal::Overflow { .. }));
        assert_eq!(t.check(&part(660, 0, 100, 1.2), true, 0.9), Ok(()));
        assert!(overflows(&part(660, 0, 100, 1.25)));
        // 90 pixels across: 6400 pixels; a look-alike 8 % larger, 1.17, with any rim.
        assert_eq!(t.check(&part(6400, 0, 280, 1.15), true, 0.9), Ok(()));
        assert!(overflows(&part(6400, 0, 280, 1.17)));
        assert!(overflows(&part(6400, 0, 1200, 1.17)));
        // A third of the small part hidden: the ratio alone.
        assert!(overflows(&part(990, 330, 100, 1.2)));
    }

    /// A tracked pose may be seen through by up to `max_free_space` (motion blur), or have
    /// its outline off the colour's edges (a part without contrast to its table), but not
    /// both beyond `max_free_space_off_edges` and `min_outline_on_edges`: the first frame of
    /// the look-alike slide (c_S g40 seed 1122) read 23 % seen through and 28 % on edges.
    #[test]
    fn a_tracked_pose_seen_through_off_the_colours_edges_is_refused() {
        let seen = |behind: usize, rim_edge: usize| Evidence {
            support: 760,
            behind,
            rim_edge,
            ..spilling(0.3, false)
        };
        let t = Thresholds::TRACK;
        let slide = seen(230, 40);
        assert!(
            matches!(t.check(&slide, true, 0.9), Err(Refusal::OffEdges { .. })),
            "{:?}",
            t.check(&slide, true, 0.9)
        );
        assert_eq!(t.check(&seen(230, 100), true, 0.9), Ok(()));
        assert_eq!(t.check(&seen(80, 40), true, 0.9), Ok(()));
        assert_eq!(Thresholds::NONE.check(&slide, true, 0.9), Ok(()));
    }

    /// The 17 mm disc of `disc_window` at 0.5 m, its right half (x ≥ 60) measured on it and
    /// segmented, its left half measured `left(x)` and outside the segment.
    fn half_hidden(left: impl Fn(i64) -> f32) -> Evidence {
        let mut depth = crate::imaging::DepthImage::new(160, 120);
        let mut mask = Mask::new(160, 120);
        for y in 0..120i64 {
            for x in 0..160i64 {
                let i = (y * 160 + x) as usize;
                let on = (x - 60).pow(2) + (y - 40).pow(2) <= 100;
                depth.data[i] = if x >= 60 { 0.5 } else { left(x) };
                mask.data[i] = on && x >= 60;
            }
        }
        let frame = disc_frame(depth, image::RgbImage::new(160, 120));
        evidence_in(&disc_window(0.5), &disc_model(), &frame, Some(&mask))
    }

    #[test]
    fn an_occluder_stands_in_front_of_the_part_it_hides() {
        let behind = |e: &Evidence| {
            matches!(
                Thresholds::REGISTER.check(e, true, 0.9),
                Err(Refusal::OccluderBehind { .. })
            )
        };
        // A bar 10 cm nearer hides the left half: it steps in front all along their edge.
        let occluded = half_hidden(|_| 0.4);
        assert!(occluded.occluder_fraction() > 0.4, "{occluded:?}");
        assert_eq!(occluded.occluder_in_front(), 1.0, "{occluded:?}");
        assert!(!behind(&occluded));
        // The measured surface goes on from the segment's edge, 4 mm nearer per pixel (within
        // the 4.9 mm tolerance from one pixel to the next): the part itself, turned, not an
        // occluder — the pose hides half of itself behind its own surface.
        let itself = half_hidden(|x| 0.5 - 0.004 * (60 - x) as f32);
        assert!(itself.occluder_fraction() > 0.4, "{itself:?}");
        assert!(itself.occluder_in_front() < 0.1, "{itself:?}");
        assert!(behind(&itself));
        // Where little of the part lies behind it, the scatter of noisy depth, it is not judged.
        let t = Thresholds {
            occluder_share: 0.9,
            ..Thresholds::REGISTER
        };
        assert!(!matches!(
            t.check(&itself, true, 0.9),
            Err(Refusal::OccluderBehind { .. })
        ));
    }
}
