//! The gate every pose passes before it is published, whatever found it (registration,
//! tracking, search, rescue): its evidence in this frame (`pose::verify`) against the
//! registration's or the tracking's thresholds; a refused pose is a loss
//! (`LossReason::Unverified`) and is kept in the step as `refused`. A registration from a
//! segment is judged here too, and tried once more on the segment cut to the part's reach
//! when a neighbour grown into the segment is what refused it.

use std::time::Instant;

use nalgebra::Point3;

use super::{Event, LossReason, Pipeline, Step, add};
use crate::eval::metrics;
use crate::frame::RgbdFrame;
use crate::geometry::PoseCo;
use crate::imaging::Mask;
use crate::pose::verify::{self, Evidence, Refusal};
use crate::pose::{Candidate, NoPose};

/// The least fraction of a refused registration's segment that must lie beyond the part's
/// reach for the registration to be tried again on the rest.
const MIN_CUT: f64 = 0.03;

/// Slack around the part's bounding sphere, pixels: the segmenter adds a rim of a pixel where
/// the sensor drops depth at the part's edge.
const REACH_MARGIN_PX: f64 = 2.0;

/// The least fraction of the outline on a colour edge ([`Evidence::edge_agreement`]) of a
/// pose verified against a segment cut to its reach. The cut follows the pose, so the
/// segment no longer tells where the part ends; the colour must. On the clutter corpora
/// (seeds 105-139 and 505-539, click and reference, 20 parts) the right registrations on a
/// cut segment have 0.85-1.0, the one wrong (a 24-tooth gear's pose on a touching 32-tooth
/// gear's face, spill 0.23, rim 0.80) 0.34.
const MIN_CUT_EDGE_AGREEMENT: f64 = 0.6;

/// Two registrations further apart than this in ADD-S, in part diameters, are two poses:
/// the accuracy a published pose is counted right at.
const RIVAL_DISTANCE: f64 = 0.1;

/// One in this many of the part's surface samples measure how far apart two candidates are
/// (500 of 4000).
const RIVAL_STRIDE: usize = 8;

/// `verdict` on a pose judged against a cut segment, with the colour's say on its outline.
fn cut_outline(e: &Evidence, verdict: Result<(), Refusal>) -> Result<(), Refusal> {
    verdict.and_then(|()| {
        let agreement = e.edge_agreement();
        if agreement >= MIN_CUT_EDGE_AGREEMENT {
            Ok(())
        } else {
            Err(Refusal::CutOutline { agreement })
        }
    })
}

/// A registration from a segment, and the verdict on its best candidate.
pub(super) struct Judged {
    /// The candidates, best first.
    pub cands: Vec<Candidate>,
    /// The segment it was registered on (cut to the part's reach, when it was retried).
    pub mask: Mask,
    /// The best candidate's evidence.
    pub evidence: Evidence,
    /// The registration thresholds' verdict.
    pub verdict: Result<(), Refusal>,
}

impl Pipeline {
    /// Verifies the step's pose: publishes it with its confidence, or refuses it.
    pub(super) fn verify(&mut self, frame: &RgbdFrame, step: &mut Step) {
        let rivals = std::mem::take(&mut step.rivals);
        let Some((p, s)) = step.pose else { return };
        // Lent out of the step for the call (no copy of a frame-sized mask per frame).
        let mask = step.segmenter_mask.take();
        let tracked = step.event == Event::Tracked;
        // The oracle's mask is the tracking mask where the part is visible (`track.rs`); a
        // tracked pose without one — the part is not visible — is held to an empty mask, as
        // a lost segment holds it in the other modes. Held to none, a thin gear's pose slid
        // onto noisy table beside it, and an occluded bottle's tracked behind its occluder,
        // were published (`--init gt-mask`: 550 wrong frames in 120 runs of the corpus).
        let nothing = (self.oracle && tracked && mask.is_none())
            .then(|| Mask::new(frame.intrinsics.width, frame.intrinsics.height));
        let (mut e, mut verdict) = self.judge_pose(
            frame,
            mask.as_ref().or(nothing.as_ref()),
            &p,
            s,
            tracked,
            step.evidence,
        );
        // A registration that did not pass through `register_judged` (the rescue's, a
        // re-registration on the tracking mask) is judged against its segment cut to the
        // part's reach too.
        let mut mask = mask;
        if verdict.is_err()
            && !tracked
            && let Some(cut) = mask.as_ref().and_then(|m| self.beyond_reach(frame, m, &p))
        {
            let (e2, v2) = self.judge_pose(frame, Some(&cut), &p, s, false, None);
            if cut_outline(&e2, v2).is_ok() {
                (e, verdict) = (e2, v2);
                mask = Some(cut);
            }
        }
        if verdict.is_ok() && !tracked {
            verdict = self.unrivalled(frame, mask.as_ref(), &p, &rivals);
        }
        step.segmenter_mask = mask;
        step.evidence = Some(e);
        match verdict {
            Ok(()) => step.pose = Some((p, verify::confidence(s, &e))),
            Err(r) => {
                self.lose(frame, step, LossReason::Unverified(r));
                step.refused = Some((p, r));
            }
        }
    }

    /// Registers the part on the segment `mask` and judges the best candidate with the
    /// registration's thresholds. The segmenter grows a region up to 0.65 diameters from its
    /// prompt, so a touching neighbour of the part's height and colour can grow into it; the
    /// right pose then fails on a segment no pose of the part explains (it overflows the
    /// silhouette). A refused pose whose segment lies at least `MIN_CUT` beyond the part's
    /// reach at that pose (the viewing rays that miss its bounding sphere) is registered once
    /// more on the segment cut to that reach and judged against the cut segment with every
    /// check. The cut takes only where the first pose is, not its outline, from the segment.
    pub(super) fn register_judged(
        &mut self,
        frame: &RgbdFrame,
        mask: Mask,
        step: &mut Step,
    ) -> Result<Judged, NoPose> {
        let first = self.register_on(frame, mask, step)?;
        if first.verdict.is_ok() {
            return Ok(first);
        }
        let Some(cut) = self.beyond_reach(frame, &first.mask, &first.cands[0].pose) else {
            return Ok(first);
        };
        match self.register_on(frame, cut, step) {
            Ok(mut second) => {
                second.verdict = cut_outline(&second.evidence, second.verdict);
                let at = frame
                    .intrinsics
                    .project(&second.cands[0].pose.transform_point(&self.model.center))
                    .map_or((f64::NAN, f64::NAN), |uv| (uv.x, uv.y));
                tracing::debug!(
                    "frame {}: segment cut to the part's reach at ({:.0}, {:.0}): {} -> {}",
                    frame.seq,
                    at.0,
                    at.1,
                    first
                        .verdict
                        .map_or_else(|r| r.to_string(), |_| "verified".into()),
                    second
                        .verdict
                        .map_or_else(|r| r.to_string(), |_| "verified".into()),
                );
                Ok(second)
            }
            Err(_) => Ok(first),
        }
    }

    /// One registration on `mask`, judged (the registration's thresholds).
    fn register_on(
        &mut self,
        frame: &RgbdFrame,
        mask: Mask,
        step: &mut Step,
    ) -> Result<Judged, NoPose> {
        let t0 = Instant::now();
        let cands = self.estimator.register(frame, &mask, &self.model);
        add(&mut step.timings.register, t0);
        let mut cands = cands?;
        let best = cands[0];
        let (evidence, mut verdict) =
            self.judge_pose(frame, Some(&mask), &best.pose, best.score, false, None);
        if verdict.is_ok() {
            verdict = self.unrivalled(frame, Some(&mask), &best.pose, &cands[1..]);
        }
        // The others are weighed: none is left to the gate (`verify`).
        cands.truncate(1);
        Ok(Judged {
            cands,
            mask,
            evidence,
            verdict,
        })
    }

    /// `Ok` unless one of `rivals` (the registration's other candidates of `best`, best
    /// first) is another pose — further than `RIVAL_DISTANCE` from `best` in ADD-S — that
    /// passes the registration's verification against `mask` too: the frame then does not
    /// single out one pose, and neither is published. A part mostly hidden is where this
    /// happens: a banana 70 % behind an occluder, its visible third explained as well by a
    /// pose seen end-on, the rest of it behind the occluder (0.18 d off, published).
    pub(super) fn unrivalled(
        &mut self,
        frame: &RgbdFrame,
        mask: Option<&Mask>,
        best: &PoseCo,
        rivals: &[Candidate],
    ) -> Result<(), Refusal> {
        let thresholds = self.supervisor.settings.verify_register;
        if !thresholds.unrivalled {
            return Ok(());
        }
        let d = self.model.diameter_m;
        let samples: Vec<Point3<f32>> = self
            .model
            .points
            .iter()
            .step_by(RIVAL_STRIDE)
            .copied()
            .collect();
        // A confidence is at most the score: a rival scored below the least confidence
        // cannot pass.
        for r in rivals
            .iter()
            .filter(|r| r.score >= thresholds.min_confidence)
        {
            let apart_d = metrics::adds(&samples, &r.pose, best) / d;
            if apart_d <= RIVAL_DISTANCE {
                continue;
            }
            let e = verify::evidence(&mut self.renderer, &self.model, frame, mask, &r.pose);
            if thresholds.check(&e, !self.oracle, r.score).is_ok() {
                let confidence = verify::confidence(r.score, &e);
                tracing::debug!(
                    "frame {}: a candidate {apart_d:.2} d away verifies too (confidence {confidence:.2})",
                    frame.seq
                );
                return Err(Refusal::Ambiguous {
                    apart_d,
                    confidence,
                });
            }
        }
        Ok(())
    }

    /// `mask` cut to the part's reach at `pose` — the pixels whose viewing ray passes within
    /// the part's bounding sphere there, with `REACH_MARGIN_PX` of slack: all that any pose of
    /// the part there can cover — when at least `MIN_CUT` of the mask lies beyond.
    fn beyond_reach(&self, frame: &RgbdFrame, mask: &Mask, pose: &PoseCo) -> Option<Mask> {
        let k = &frame.intrinsics;
        let c = pose.transform_point(&self.model.center);
        if c.z <= self.model.radius_m {
            return None;
        }
        let reach = self.model.radius_m + REACH_MARGIN_PX * c.z / k.fx.min(k.fy);
        let [x0, y0, w, h] = mask.bbox()?;
        let mut cut = Mask::new(mask.width, mask.height);
        for y in y0..y0 + h {
            for x in x0..x0 + w {
                let i = (y * mask.width + x) as usize;
                cut.data[i] = mask.data[i] && k.ray_distance(x as f64, y as f64, &c) <= reach;
            }
        }
        let (kept, all) = (cut.count(), mask.count());
        tracing::debug!(
            "frame {}: {kept} of {all} segment pixels within the part's reach",
            frame.seq
        );
        ((kept as f64) <= (1.0 - MIN_CUT) * all as f64).then_some(cut)
    }

    /// The evidence for `pose` (scored `score`) in `frame` against `mask` — `evidence` when it
    /// was gathered already — and the tracking's (`tracked`) or the registration's verdict on
    /// it. The search asks this of each candidate; the gate above of every pose.
    pub(super) fn judge_pose(
        &mut self,
        frame: &RgbdFrame,
        mask: Option<&Mask>,
        pose: &PoseCo,
        score: f64,
        tracked: bool,
        evidence: Option<Evidence>,
    ) -> (Evidence, Result<(), Refusal>) {
        let e = evidence.unwrap_or_else(|| {
            self.with_window(frame, pose, |w, model| {
                verify::evidence_in(w, model, frame, mask)
            })
            .unwrap_or_default()
        });
        let settings = &self.supervisor.settings;
        let thresholds = if tracked {
            &settings.verify_track
        } else {
            &settings.verify_register
        };
        (e, thresholds.check(&e, !self.oracle, score))
    }
}
