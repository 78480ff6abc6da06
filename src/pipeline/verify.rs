//! The gate every pose passes before it is published, whatever found it (registration,
//! tracking, search, rescue): its evidence in this frame (`pose::verify`) against the
//! registration's or the tracking's thresholds; a refused pose is a loss
//! (`LossReason::Unverified`) and is kept in the step as `refused`.

use super::{Event, LossReason, Pipeline, Step};
use crate::frame::RgbdFrame;
use crate::pose::verify;

impl Pipeline {
    /// Verifies the step's pose: publishes it with its confidence, or refuses it.
    pub(super) fn verify(&mut self, frame: &RgbdFrame, step: &mut Step) {
        if let Some((p, s)) = step.pose {
            let e = match step.evidence {
                Some(e) => e,
                None => verify::evidence(
                    &mut self.renderer,
                    &self.model,
                    frame,
                    step.segmenter_mask.as_ref(),
                    &p,
                ),
            };
            step.evidence = Some(e);
            let thresholds = if step.event == Event::Tracked {
                &self.supervisor.settings.verify_track
            } else {
                &self.supervisor.settings.verify_register
            };
            match thresholds.check(&e, !self.oracle, s) {
                Ok(()) => step.pose = Some((p, verify::confidence(s, &e))),
                Err(r) => {
                    self.lose(frame, step, LossReason::Unverified(r));
                    step.refused = Some((p, r));
                }
            }
        }
    }
}
