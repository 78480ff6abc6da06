//! `superpose eval --match-only`: the configured matcher alone, run on every frame of a
//! sequence against a stored reference and scored against the ground-truth visible mask.
//!
//! Two scores per run, because the matchers have two stages: `appearance` is the reference
//! match alone (ORB, or SuperPoint/ALIKED + LightGlue) — it is what can tell the part from
//! look-alike clutter and must say "not found" on frames without the part; `with_blobs` is what
//! the pipeline's search gets (the appearance prompt, else the depth blobs of
//! [`crate::matching::BlobMatcher`]). A frame counts as a hit when the first prompt lies inside
//! the visible mask. Frames with visib_fract ≥ 0.1 are "visible", frames without the part in
//! view (no ground truth or visib_fract 0) are "absent"; slivers in between count in neither.

use std::time::Instant;

use serde::Serialize;

use super::{EvalError, EvalOptions, Percentiles};
use crate::bop::Scene;
use crate::frame::RgbdFrame;
use crate::imaging::Mask;
use crate::matching::{BlobMatcher, Matcher};
use crate::segment::Prompt;
use crate::state::{Reference, ReferenceStore};

/// Hits and misses of one matcher stage.
#[derive(Clone, Debug, Default, Serialize)]
pub struct MatchScore {
    /// Visible frames with any prompt.
    pub found_visible: usize,
    /// Visible frames whose first prompt is inside the visible mask.
    pub prompt_inside: usize,
    /// `prompt_inside` / visible frames.
    pub prompt_inside_rate: f64,
    /// Absent frames with a prompt anyway (a false "found").
    pub found_absent: usize,
    /// Absent frames with "not found" / absent frames.
    pub not_found_absent_rate: f64,
}

/// The report of a `--match-only` run.
#[derive(Clone, Debug, Serialize)]
pub struct MatchReport {
    /// The matcher (`orb+blob`, `aliked+lightglue`, …).
    pub matcher: String,
    /// Frames processed.
    pub frames: usize,
    /// Frames with visib_fract ≥ 0.1.
    pub frames_visible: usize,
    /// Frames without the part in view.
    pub frames_absent: usize,
    /// The reference match alone.
    pub appearance: MatchScore,
    /// The appearance prompt, else the depth blobs (what the pipeline searches with).
    pub with_blobs: MatchScore,
    /// Time of the appearance match per frame, ms (the first frame includes the reference's
    /// feature extraction).
    pub latency_ms: Percentiles,
    /// One line per frame.
    pub per_frame: Vec<MatchFrame>,
}

/// One frame of a `--match-only` run.
#[derive(Clone, Debug, Serialize)]
pub struct MatchFrame {
    /// Image id.
    pub im_id: u32,
    /// Ground-truth visible fraction (0 when absent).
    pub visib_fract: f64,
    /// First appearance prompt, pixels.
    pub appearance: Option<(f64, f64)>,
    /// First prompt with the blobs, pixels.
    pub with_blobs: Option<(f64, f64)>,
    /// Whether the appearance prompt is inside the visible mask.
    pub appearance_inside: bool,
    /// Milliseconds of the appearance match.
    pub ms: f64,
}

/// One frame for [`score`]: the image and its ground truth.
pub struct Labelled {
    /// Image id.
    pub im_id: u32,
    /// The frame.
    pub frame: RgbdFrame,
    /// The visible mask, when the part is in view.
    pub mask: Option<Mask>,
    /// Its visible fraction (0 without the part).
    pub visib_fract: f64,
}

/// Reads a scene's frames with their ground truth for `obj_id`.
pub fn labelled_frames(scene: &Scene, obj_id: u32) -> Result<Vec<Labelled>, EvalError> {
    let mut out = Vec::new();
    for im in scene.image_ids() {
        let frame = scene.read_frame(im)?;
        let (mask, visib_fract) = match scene.gt_of(im, obj_id) {
            Some((gi, _)) => (
                Some(scene.read_mask_visib(im, gi)?),
                scene.visib_fract(im, gi).unwrap_or(1.0),
            ),
            None => (None, 0.0),
        };
        out.push(Labelled {
            im_id: im,
            frame,
            mask,
            visib_fract,
        });
    }
    Ok(out)
}

fn first(prompts: &[Prompt]) -> Option<(f64, f64)> {
    prompts.first().and_then(|p| p.positive.first().copied())
}

fn inside(mask: Option<&Mask>, at: Option<(f64, f64)>) -> bool {
    match (mask, at) {
        (Some(m), Some((x, y))) if x >= 0.0 && y >= 0.0 => m.get(x as u32, y as u32),
        _ => false,
    }
}

/// Scores `matcher` on `frames` against `reference`. `diameter_m` sizes the depth blobs.
pub fn score(
    matcher: &mut dyn Matcher,
    reference: &Reference,
    frames: &[Labelled],
    diameter_m: f64,
) -> MatchReport {
    let mut blobs = BlobMatcher::new(1);
    let (mut app, mut all) = (MatchScore::default(), MatchScore::default());
    let (mut visible, mut absent) = (0, 0);
    let mut times = Vec::new();
    let mut per_frame = Vec::with_capacity(frames.len());
    for f in frames {
        let start = Instant::now();
        let prompts = matcher
            .appearance(reference, &f.frame, diameter_m)
            .unwrap_or_default();
        let ms = start.elapsed().as_secs_f64() * 1e3;
        times.push(ms);
        let a = first(&prompts);
        let b = a.or_else(|| first(&blobs.locate(Some(reference), &f.frame, diameter_m, None)));
        let is_visible = f.mask.is_some() && f.visib_fract >= 0.1;
        let is_absent = f.mask.is_none() || f.visib_fract <= 0.0;
        let a_in = inside(f.mask.as_ref(), a);
        for (s, at, hit) in [
            (&mut app, a, a_in),
            (&mut all, b, inside(f.mask.as_ref(), b)),
        ] {
            if is_visible {
                s.found_visible += usize::from(at.is_some());
                s.prompt_inside += usize::from(hit);
            } else if is_absent {
                s.found_absent += usize::from(at.is_some());
            }
        }
        visible += usize::from(is_visible);
        absent += usize::from(is_absent);
        per_frame.push(MatchFrame {
            im_id: f.im_id,
            visib_fract: f.visib_fract,
            appearance: a,
            with_blobs: b,
            appearance_inside: a_in,
            ms,
        });
    }
    for s in [&mut app, &mut all] {
        s.prompt_inside_rate = s.prompt_inside as f64 / visible.max(1) as f64;
        s.not_found_absent_rate = if absent == 0 {
            1.0
        } else {
            1.0 - s.found_absent as f64 / absent as f64
        };
    }
    MatchReport {
        matcher: matcher.name().to_string(),
        frames: frames.len(),
        frames_visible: visible,
        frames_absent: absent,
        appearance: app,
        with_blobs: all,
        latency_ms: Percentiles::of(&times),
        per_frame,
    }
}

/// `superpose eval --match-only`: the configured matcher on every frame of the scene against
/// the reference stored in `--state`.
pub fn run(opts: &EvalOptions) -> Result<MatchReport, EvalError> {
    let dir = opts.state.as_ref().ok_or_else(|| {
        EvalError::Dataset("--match-only needs --state DIR with an enrolled reference".into())
    })?;
    let reference = ReferenceStore::new(dir).load()?;
    let model = super::load_model(opts)?;
    let scene = Scene::open(&Scene::path(&opts.dataset, &opts.split, opts.scene_id))?;
    let frames = labelled_frames(&scene, opts.obj_id)?;
    let (_, _, mut matcher) = crate::assemble::stages(opts.config.as_ref())?;
    Ok(score(
        matcher.as_mut(),
        &reference,
        &frames,
        model.diameter_m,
    ))
}
