//! The gate every pose passes before it is published, whatever found it (registration,
//! tracking, search, rescue): its evidence in this frame (`pose::verify`) against the
//! registration's or the tracking's thresholds; a refused pose is a loss
//! (`LossReason::Unverified`) and is kept in the step as `refused`.

use super::{Event, LossReason, Pipeline, Step};
use crate::frame::RgbdFrame;
use crate::geometry::PoseCo;
use crate::imaging::Mask;
use crate::pose::verify::{self, Evidence, Refusal};

impl Pipeline {
    /// Verifies the step's pose: publishes it with its confidence, or refuses it.
    pub(super) fn verify(&mut self, frame: &RgbdFrame, step: &mut Step) {
        let Some((p, s)) = step.pose else { return };
        // Lent out of the step for the call (no copy of a frame-sized mask per frame).
        let mask = step.segmenter_mask.take();
        let tracked = step.event == Event::Tracked;
        let (e, verdict) = self.judge_pose(frame, mask.as_ref(), &p, s, tracked, step.evidence);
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
