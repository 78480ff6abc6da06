//! The evidence a pose has in a frame, over the pose's expected silhouette: what the measured
//! depth says about each rendered pixel (confirmed, seen through = free space violated, in
//! front = an occluder or a pose sunk behind a surface, or no measurement), the same on the
//! silhouette's rim (where a pose on a smaller look-alike overhangs), and the agreement of the
//! pose's visible silhouette with the segmenter's mask (a larger look-alike's mask overflows
//! it). The pipeline verifies every pose with it before publishing (`pipeline/verify.rs`,
//! with the `verify_register` and `verify_track` thresholds of `pipeline::Settings`).

use serde::Serialize;

use nalgebra::Point3;

use super::PoseModel;
use super::score::{WINDOW_RATIO, Window, depth_tolerance, render_window};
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
    /// Silhouette pixels on its rim (a rendered pixel with a 4-neighbour that is not).
    pub rim: usize,
    /// Rim pixels the measurement confirms.
    pub rim_support: usize,
    /// Rim pixels the camera sees through.
    pub rim_behind: usize,
    /// Pixels just outside the outline (a 4-neighbour of a rim pixel) with a measurement.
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

    /// Of the ring pixels, the fraction where the surface goes on.
    pub fn spill(&self) -> f64 {
        self.ring_spill as f64 / self.ring.max(1) as f64
    }

    /// Of the rim pixels with an opinion, the fraction confirmed.
    pub fn rim_agreement(&self) -> f64 {
        self.rim_support as f64 / (self.rim_support + self.rim_behind).max(1) as f64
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
    let tol = depth_tolerance(model.diameter_m) as f32;
    // The surface "goes on" only when it continues the rendered one closely: a thin part's
    // own support plane lies within `tol` of its top face, but not within this.
    let spill_tol = SPILL_TOLERANCE * tol;
    let inside = |x: i64, y: i64| x >= 0 && y >= 0 && x < k.width as i64 && y < k.height as i64;
    let on_part = |i: i64, j: i64| {
        i >= 0 && j >= 0 && i < w.side && j < w.side && w.depth[(j * w.side + i) as usize] > 0.0
    };
    let mut e = Evidence::default();
    let (mut visible, mut inter) = (0usize, 0usize);
    // Confirmed pixels whose measurement lies well behind the rendered surface (but within
    // the tolerance): where a thin part's face could be the table under it.
    let mut deep = Vec::new();
    let at = |i: i64, j: i64| (j * w.side + i) as usize;
    // The outline's two sides: a pixel with a 4-neighbour across it. (The layer next in
    // would be spared a real sensor's flying pixels at depth edges, but a look-alike 8 %
    // smaller than the part overhangs by only 1–2 pixels at 0.45 m: on the corpus its rim
    // agreement is 0.55 here and 0.83 one layer in, a true pose's ≥ 0.8 in both.)
    let across = |i: i64, j: i64| {
        let on = on_part(i, j);
        [(i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1)]
            .into_iter()
            .any(|(a, b)| on_part(a, b) != on)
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
            let in_front = measured.is_some_and(|zo| zo < zr - tol);
            match measured {
                Some(zo) if (zo - zr).abs() <= tol => {
                    e.support += 1;
                    e.rim_support += usize::from(rim);
                    if zo - zr > spill_tol {
                        deep.push((x, y, zo, zr, rim));
                    }
                }
                Some(zo) if zo > zr => {
                    e.behind += 1;
                    e.rim_behind += usize::from(rim);
                }
                Some(_) => e.front += 1,
                None => {}
            }
            if !in_front {
                visible += 1;
                if mask.is_some_and(|m| m.get(x as u32, y as u32)) {
                    inter += 1;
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
    // The ring outside the outline, against the nearest rendered depth (3 × 3).
    let mut spilled = Vec::new();
    for j in 0..w.side {
        for i in 0..w.side {
            let (x, y) = (w.x0 + i, w.y0 + j);
            if on_part(i, j) || !across(i, j) || !inside(x, y) {
                continue;
            }
            let Some(zr) = (-1..=1)
                .flat_map(|b| (-1..=1).map(move |a| (i + a, j + b)))
                .filter(|&(a, b)| on_part(a, b))
                .map(|(a, b)| w.depth[at(a, b)])
                .reduce(f32::min)
            else {
                continue;
            };
            if let Some(zo) = frame.depth.get(x as u32, y as u32) {
                e.ring += 1;
                if (zo - zr).abs() <= spill_tol {
                    spilled.push((x, y, zo));
                }
            }
        }
    }
    let support = if spilled.is_empty() {
        None
    } else {
        standing_on(frame, w, spill_tol)
    };
    e.standing = support.is_some();
    for (x, y, zo) in spilled {
        let q: Point3<f32> = k.back_project(x as f64, y as f64, zo as f64).cast();
        match support {
            Some((plane, band)) if plane.distance(&q).abs() <= band => e.ring_on_support += 1,
            _ => e.ring_spill += 1,
        }
    }
    if let Some(m) = mask {
        let area = m.count();
        e.mask_iou = Some(inter as f64 / (visible + area - inter).max(1) as f64);
        e.mask_ratio = Some(area as f64 / visible.max(1) as f64);
    }
    e
}

/// The support plane around the window `w` (the table, a bin's floor), with its band.
fn support_plane(frame: &RgbdFrame, w: &Window, band_m: f32) -> Option<(Plane, f32)> {
    let half = w.side as f64 / 2.0;
    let centre = (w.x0 as f64 + half, w.y0 as f64 + half);
    plane::support(&frame.intrinsics, &frame.depth, centre, half, band_m)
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
    /// Most fraction of the rendered part with a measurement in front of it: an occluder, or a
    /// pose sunk behind the surfaces the camera sees. A registration must see its part.
    pub max_front: f64,
    /// Least published confidence ([`confidence`]). For a registration: 0.7. The checks above
    /// do not stop every look-alike: in the corpus's clutter a 40-tooth gear's search
    /// registered a touching look-alike at 0.585 that passed them all (mask ratio 0.78, IoU
    /// 0.78, spill 0.28; `out/corpus_v7` with 0.5: 70 wrong poses, all that one). It costs
    /// right poses: 57 in the final corpus (0.45–0.69), and on real YCB-V depth right poses
    /// score 0.52–0.64 (their rims lose 1–2 px to the sensor's depth-to-colour registration).
    pub min_confidence: f64,
}

impl Thresholds {
    /// For a registration (a search, a re-registration, an enrollment): the pose must prove
    /// itself — its outline confirmed, nothing seen through, the segment explained.
    pub const REGISTER: Thresholds = Thresholds {
        min_rim_agreement: 0.7,
        max_free_space: 0.07,
        min_coverage: 0.25,
        min_mask_iou: 0.4,
        max_mask_ratio: 1.15,
        max_spill: 0.6,
        max_spill_standing: 0.45,
        max_front: 0.3,
        min_confidence: 0.7,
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
        max_spill: 0.72,
        max_spill_standing: 0.45,
        max_front: 1.0,
        min_confidence: 0.0,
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
            Refusal::NoSegment => write!(f, "no segment of the part to confirm the pose"),
            Refusal::Overflow { ratio } => write!(
                f,
                "the segment is {:.0} % larger than the silhouette",
                (ratio - 1.0) * 100.0
            ),
            Refusal::Mask { iou } => write!(
                f,
                "the silhouette agrees with the segment at IoU {iou:.2} only"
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
        max_spill: 1.0,
        max_spill_standing: 1.0,
        max_front: 1.0,
        min_confidence: 0.0,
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
        if e.free_space() > self.max_free_space {
            return Err(Refusal::FreeSpace {
                fraction: e.free_space(),
            });
        }
        if let Some(iou) = e.mask_iou.filter(|&i| i < self.min_mask_iou) {
            return Err(Refusal::Mask { iou });
        }
        if let Some(ratio) = e.mask_ratio.filter(|&r| r > self.max_mask_ratio) {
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
            rim: 150,
            rim_support: 140,
            rim_behind: 5,
            ring: 150,
            ring_spill: (spill * 150.0).round() as usize,
            ring_on_support: if standing { 40 } else { 0 },
            on_table: 0,
            standing,
            mask_iou: Some(0.85),
            mask_ratio: Some(1.02),
        }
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
}
