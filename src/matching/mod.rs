//! Matching the stored reference against a live frame (DESIGN.md sections 1 and 9): the
//! [`Matcher`] trait — reference + frame → point prompts where the part is — and the
//! appearance check that keeps a prompt off look-alike clutter.
//!
//! The classical matcher is [`ReferenceMatcher`]: first [`orb`] (FAST + rotated BRIEF over a
//! pyramid, ratio test, RANSAC similarity) between the stored reference and the frame, whose
//! mapped reference centre is the first prompt; then [`BlobMatcher`]: blobs of valid depth off
//! the support plane whose area fits the part at their depth (down to its least silhouette,
//! [`Matcher::fit_part`]), nearest the last known position first, prompted at their most
//! interior point — what finds a part with too little texture for features. The pipeline
//! segments each prompt, refuses masks whose colour does not agree with the reference
//! ([`colour_agreement`]), and registers the first that explains the observation. [`lightglue`] (ONNX) implements the same trait.

pub mod lightglue;
pub mod orb;

use std::sync::{Arc, OnceLock};

use crate::frame::RgbdFrame;
use crate::imaging::Mask;
use crate::reference::Reference;
use crate::segment::{DepthSegmenter, Prompt};

/// Finds where the reference part is in a frame.
pub trait Matcher: Send {
    /// Short name for reports ("blob", "orb", "lightglue").
    fn name(&self) -> &'static str;

    /// Prompts for places where the part may be, best first; empty when it is not found.
    /// `hint` is where the part was last seen (pixels).
    fn locate(
        &mut self,
        reference: Option<&Reference>,
        frame: &RgbdFrame,
        diameter_m: f64,
        hint: Option<(f64, f64)>,
    ) -> Vec<Prompt>;

    /// Starts preparing what the matcher takes from `reference` (its features) on a thread
    /// of its own, so that neither the enrollment nor the first search after it (or after a
    /// start) waits for it; the pipeline calls it for an enrolled reference and for a stored
    /// one put to use (`Pipeline::prepare_in_background`). A matcher prepares on first use as
    /// well (the default does nothing until then).
    fn prepare_reference(&mut self, reference: &Arc<Reference>) {
        let _ = reference;
    }

    /// The part's least silhouette, as a share of its diameter's disc
    /// ([`PoseModel::least_area_fraction`](crate::pose::PoseModel::least_area_fraction)): how
    /// small a depth blob may be and still be the part (a peg seen end-on). Until told, a blob
    /// covers at least [`LEAST_BLOB`] of the disc.
    fn fit_part(&mut self, least_area_fraction: f64) {
        let _ = least_area_fraction;
    }

    /// The reference match alone, without the depth-blob fallback: prompts, or empty when the
    /// part is not found; `None` for a matcher without an appearance stage. What
    /// `superpose eval --match-only` scores.
    fn appearance(
        &mut self,
        reference: &Reference,
        frame: &RgbdFrame,
        diameter_m: f64,
    ) -> Option<Vec<Prompt>> {
        let _ = (reference, frame, diameter_m);
        None
    }
}

/// The least share of a part's diameter's disc its depth blob covers, for a part of unknown
/// shape (a gear seen edge-on covers 0.1–0.3 of it).
pub const LEAST_BLOB: f64 = 0.15;

/// Of the part's least silhouette, the share its blob keeps at the least: the sensor drops
/// depth at its outline and on dark or shiny patches (the IndustReal peg end-on, 1.3 m/s:
/// 84–93 % of its visible mask has depth).
const BLOB_DEPTH_SHARE: f64 = 0.7;

/// Part-sized depth blobs (see the module documentation).
pub struct BlobMatcher {
    segmenter: DepthSegmenter,
    /// Most prompts returned per frame.
    pub max_candidates: usize,
    /// The least share of the part's diameter's disc a blob covers ([`Matcher::fit_part`]).
    least_blob: f64,
}

impl Default for BlobMatcher {
    fn default() -> Self {
        BlobMatcher::new(0)
    }
}

impl BlobMatcher {
    /// A matcher returning at most `max_candidates` prompts per frame.
    pub fn new(max_candidates: usize) -> Self {
        BlobMatcher {
            segmenter: DepthSegmenter::default(),
            max_candidates,
            least_blob: LEAST_BLOB,
        }
    }
}

impl Matcher for BlobMatcher {
    fn name(&self) -> &'static str {
        "blob"
    }

    fn locate(
        &mut self,
        _reference: Option<&Reference>,
        frame: &RgbdFrame,
        diameter_m: f64,
        hint: Option<(f64, f64)>,
    ) -> Vec<Prompt> {
        self.segmenter
            .candidates(frame, diameter_m, self.least_blob, hint)
            .into_iter()
            .take(self.max_candidates.max(1))
            .map(|(x, y)| Prompt::click(x, y))
            .collect()
    }

    fn fit_part(&mut self, least_area_fraction: f64) {
        // Never stricter than for a part of unknown shape; never below the segmenter's 3 %.
        self.least_blob = (BLOB_DEPTH_SHARE * least_area_fraction).clamp(0.03, LEAST_BLOB);
    }
}

/// ORB prompts first, then the depth blobs.
pub struct ReferenceMatcher {
    blob: BlobMatcher,
    params: orb::OrbParams,
    /// What the matcher takes from the reference, with the key of the reference it belongs
    /// to; made by whoever needs it first (the thread [`Matcher::prepare_reference`] starts,
    /// or the search, which waits for that thread if it is at work).
    prepared: Option<(u64, Arc<OnceLock<Prepared>>)>,
    rng: crate::rng::Rng,
}

impl ReferenceMatcher {
    /// At most `max_blobs` blob prompts after the feature match.
    pub fn new(max_blobs: usize) -> Self {
        ReferenceMatcher {
            blob: BlobMatcher::new(max_blobs),
            params: orb::OrbParams::default(),
            prepared: None,
            rng: crate::rng::Rng::new(0x5eed),
        }
    }

    /// Prompts from the feature match alone; empty when the part is not found.
    pub fn feature_prompts(&mut self, reference: &Reference, frame: &RgbdFrame) -> Vec<Prompt> {
        let cell = self.prepare(reference);
        let prepared = cell.get_or_init(|| Prepared::of(reference, &self.params));
        let (reference_features, centre) = (&prepared.features, prepared.centre);
        if reference_features.len() < self.params.min_inliers {
            return Vec::new();
        }
        let frame_features = orb::features(&frame.color, None, &self.params);
        let matches = orb::match_features(reference_features, &frame_features, self.params.ratio);
        let Some((sim, inliers)) = orb::ransac_similarity(
            reference_features,
            &frame_features,
            &matches,
            self.params.inlier_px,
            &mut self.rng,
        ) else {
            return Vec::new();
        };
        if inliers.len() < self.params.min_inliers || inliers.len() * 4 < matches.len() {
            return Vec::new();
        }
        let points: Vec<nalgebra::Point2<f64>> =
            inliers.iter().map(|m| frame_features[m.1].at).collect();
        prompts_from(&sim, centre, &points, frame)
    }

    /// The slot of `reference`'s features (a new one for a new reference).
    fn prepare(&mut self, reference: &Reference) -> Arc<OnceLock<Prepared>> {
        let key = reference.fingerprint();
        if let Some((k, cell)) = &self.prepared
            && *k == key
        {
            return cell.clone();
        }
        let cell = Arc::new(OnceLock::new());
        self.prepared = Some((key, cell.clone()));
        cell
    }
}

/// The reference's features and its most interior point (the first prompt's source).
struct Prepared {
    features: Vec<orb::Feature>,
    centre: (f64, f64),
}

impl Prepared {
    fn of(reference: &Reference, params: &orb::OrbParams) -> Prepared {
        Prepared {
            features: orb::features(reference.image(), Some(reference.mask()), params),
            centre: reference
                .mask()
                .most_interior_point()
                .map_or((0.0, 0.0), |(x, y)| (x as f64, y as f64)),
        }
    }
}

/// The feature match's best prompt, then the depth blobs' (the search of every matcher that
/// works from the reference's appearance).
pub(crate) fn then_blobs(mut prompts: Vec<Prompt>, blobs: Vec<Prompt>) -> Vec<Prompt> {
    prompts.truncate(1);
    prompts.extend(blobs);
    prompts
}

/// The prompts a found similarity gives: the reference's interior point mapped into the frame,
/// then two inliers spread over the part (farthest from those taken), inside the image.
pub(crate) fn prompts_from(
    sim: &orb::Similarity,
    centre: (f64, f64),
    inliers: &[nalgebra::Point2<f64>],
    frame: &RgbdFrame,
) -> Vec<Prompt> {
    let c = sim.apply(&nalgebra::Point2::new(centre.0, centre.1));
    let mut prompts = vec![Prompt::click(c.x, c.y)];
    let mut taken = vec![c];
    for _ in 0..2 {
        let far = inliers.iter().max_by(|a, b| {
            let d = |p: &nalgebra::Point2<f64>| {
                taken
                    .iter()
                    .map(|t| (p - t).norm())
                    .fold(f64::INFINITY, f64::min)
            };
            d(a).total_cmp(&d(b))
        });
        if let Some(p) = far {
            taken.push(*p);
            prompts.push(Prompt::click(p.x, p.y));
        }
    }
    prompts
        .into_iter()
        .filter(|p| frame.intrinsics.contains(p.positive[0].0, p.positive[0].1))
        .collect()
}

impl Matcher for ReferenceMatcher {
    fn name(&self) -> &'static str {
        "orb+blob"
    }

    fn locate(
        &mut self,
        reference: Option<&Reference>,
        frame: &RgbdFrame,
        diameter_m: f64,
        hint: Option<(f64, f64)>,
    ) -> Vec<Prompt> {
        let first = match reference {
            Some(r) => self.feature_prompts(r, frame),
            None => Vec::new(),
        };
        then_blobs(first, self.blob.locate(reference, frame, diameter_m, hint))
    }

    fn fit_part(&mut self, least_area_fraction: f64) {
        self.blob.fit_part(least_area_fraction);
    }

    fn prepare_reference(&mut self, reference: &Arc<Reference>) {
        let cell = self.prepare(reference);
        if cell.get().is_none() {
            let (reference, params) = (reference.clone(), self.params.clone());
            let spawned = std::thread::Builder::new()
                .name("reference-features".into())
                .spawn(move || {
                    cell.get_or_init(|| Prepared::of(&reference, &params));
                });
            if let Err(e) = spawned {
                // The first search makes them.
                tracing::warn!("cannot start the thread that prepares the reference: {e}");
            }
        }
    }

    fn appearance(
        &mut self,
        reference: &Reference,
        frame: &RgbdFrame,
        _diameter_m: f64,
    ) -> Option<Vec<Prompt>> {
        Some(self.feature_prompts(reference, frame))
    }
}

/// Bins per chromaticity axis of the colour signature.
const BINS: usize = 8;

/// A normalised histogram of rg-chromaticity (r/(r+g+b), g/(r+g+b)) over masked pixels:
/// independent of brightness, so exposure drift does not change it. Dark pixels (sum < 30)
/// carry no colour and are skipped.
fn signature(color: &image::RgbImage, mask: &Mask) -> Option<[f64; BINS * BINS]> {
    let mut h = [0.0; BINS * BINS];
    let mut n = 0.0;
    for (i, p) in color.pixels().enumerate() {
        if !mask.data.get(i).copied().unwrap_or(false) {
            continue;
        }
        let [r, g, b] = p.0.map(f64::from);
        let s = r + g + b;
        if s < 30.0 {
            continue;
        }
        let bin = |v: f64| ((v / s) * BINS as f64).min(BINS as f64 - 1.0) as usize;
        h[bin(r) * BINS + bin(g)] += 1.0;
        n += 1.0;
    }
    (n >= 20.0).then(|| h.map(|v| v / n))
}

/// How well the colours under `mask` in `frame` agree with the reference's part: the
/// Bhattacharyya coefficient of their chromaticity histograms, 0 (disjoint) .. 1 (same).
/// `None` when either side has too few coloured pixels to say.
pub fn colour_agreement(reference: &Reference, frame: &RgbdFrame, mask: &Mask) -> Option<f64> {
    let a = signature(reference.image(), reference.mask())?;
    let b = signature(&frame.color, mask)?;
    Some(a.iter().zip(&b).map(|(x, y)| (x * y).sqrt()).sum())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Intrinsics, PoseCo};
    use crate::imaging::DepthImage;

    fn frame(rgb: [u8; 3]) -> RgbdFrame {
        let k = Intrinsics::new(500.0, 500.0, 16.0, 16.0, 32, 32);
        RgbdFrame {
            seq: 0,
            stamp: Default::default(),
            color: image::RgbImage::from_pixel(32, 32, image::Rgb(rgb)),
            depth: DepthImage::new(32, 32),
            intrinsics: k,
            depth_edge_px: 0.0,
            depth_sigma_per_m2: 0.0,
        }
    }

    #[test]
    fn colour_agreement_ignores_brightness_and_sees_hue() {
        let mut mask = Mask::new(32, 32);
        mask.data[..300].iter_mut().for_each(|b| *b = true);
        let f = frame([40, 90, 160]);
        let r = Reference::from_frame(&f.color, &mask, PoseCo::identity(), f.intrinsics);
        let same_darker = frame([20, 45, 80]);
        let other = frame([160, 90, 40]);
        let same = colour_agreement(&r, &same_darker, &mask).unwrap();
        let diff = colour_agreement(&r, &other, &mask).unwrap();
        assert!(same > 0.99, "{same}");
        assert!(diff < 0.1, "{diff}");
        assert_eq!(colour_agreement(&r, &frame([0, 0, 0]), &mask), None);
    }
}
