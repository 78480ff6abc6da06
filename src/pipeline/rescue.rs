//! The quality-drop rescue: a tracked pose whose quality falls below `quality_drop` of the
//! track's usual quality may be sliding into a wrong fit (a tilt, a hub on the wrong side)
//! that still scores above the loss threshold; registrations from the tracking mask and from a
//! fresh segmentation compete with it, each verified as a registration first, under the guards
//! that keep an occluder's pixels from winning.

use std::time::Instant;

use super::supervisor::centroid_check;
use super::{FRESH_MARGIN, FRESH_TURN, Pipeline, Step, add};
use crate::frame::RgbdFrame;
use crate::geometry::PoseCo;
use crate::imaging::Mask;
use crate::pose::verify::Evidence;
use crate::pose::{Candidate, Tracked};
use crate::segment::Prompt;

/// A fresh segmentation this close to the tracking mask (IoU) is taken as the same mask.
pub(super) const SAME_MASK_IOU: f64 = 0.9;

/// Which of the rescue's guards a registration is judged by.
#[derive(Clone, Copy)]
enum Guards {
    /// The tracking mask's: its centre stays near the track (and, when the fresh segmentation
    /// agreed with that mask, the fresh mask's guards may pass it instead).
    Tracking { also_fresh: bool },
    /// A fresh segmentation's.
    Fresh,
}

impl Pipeline {
    /// A fresh segmentation from a click at `pose`'s projected centre, as a search would
    /// segment the part there (`None`: the centre is out of view or nothing was segmented).
    pub(super) fn fresh_segment(
        &mut self,
        frame: &RgbdFrame,
        pose: &PoseCo,
        step: &mut Step,
    ) -> Option<Mask> {
        let uv = frame
            .intrinsics
            .project(&pose.transform_point(&self.model.center))?;
        let t0 = Instant::now();
        let seg = self
            .segmenter
            .segment(frame, &Prompt::click(uv.x, uv.y), self.model.size());
        add(&mut step.timings.segment, t0);
        seg.ok().map(|s| s.mask)
    }

    /// Whether a registration replaced the tracked pose (then published in `step`); else the
    /// track's usual quality is updated with this one. `doomed`: the verification would
    /// refuse the tracked pose (seen through off the colour's edges), so the rescue runs
    /// whatever its quality, and any registration that passes its guards beats it.
    pub(super) fn rescue(
        &mut self,
        frame: &RgbdFrame,
        tracked: &Tracked,
        mask: &Mask,
        doomed: bool,
        step: &mut Step,
    ) -> bool {
        let d = self.model.diameter_m;
        // A quality drop against the track's usual quality: the pose may be sliding into a
        // wrong fit (a tilt, a hub on the wrong side) that still scores above the loss
        // threshold. A registration from the current mask is tried; the better one is kept.
        // The tracking mask was seeded from the last frame's and may carry its error (a fast
        // part's motion blur), so a fresh segmentation from the tracked pose's centre competes
        // too, as a search would segment it.
        let usual = self.usual_quality.unwrap_or(tracked.quality);
        if doomed || tracked.quality < self.supervisor.settings.quality_drop * usual {
            let to_beat = if doomed { 0.0 } else { tracked.quality };
            let mut best: Option<(Vec<Candidate>, Mask, Evidence)> = None;
            let fresh = if self.oracle {
                None
            } else {
                self.fresh_segment(frame, &tracked.pose, step)
            };
            // Two masks that agree register alike: the fresh one is not registered again, and
            // the tracking mask's registration is judged as either (a registration is the
            // frame's costliest step, and a rescue that holds up the camera's frames loses
            // the fast part it is there for).
            let (fresh, both) = match fresh {
                Some(f) if f.iou(mask) >= SAME_MASK_IOU => (None, true),
                f => (f, false),
            };
            let tries = std::iter::once((mask.clone(), Guards::Tracking { also_fresh: both }))
                .chain(fresh.map(|f| (f, Guards::Fresh)));
            for (m, guards) in tries {
                // Verified as any registration before it competes: one that would be refused
                // (a part half behind an occluder registers well but is not a registration's
                // to publish) leaves the track to its own, looser verification instead of
                // ending it.
                let Ok(judged) = self.register_judged(frame, m, step) else {
                    continue;
                };
                if judged.verdict.is_err() {
                    continue;
                }
                let (cands, m, evidence) = (judged.cands, judged.mask, judged.evidence);
                // A registration whose centre is off its own mask (Lorentzian test) explains
                // something else (an occluder taken into the mask).
                let off = centroid_check(
                    &m,
                    &cands[0].pose,
                    &self.model.center,
                    &frame.intrinsics,
                    d,
                    &self.supervisor.settings,
                    (0.0, 0.0),
                );
                if off.is_some_and(|c| c.lost()) {
                    continue;
                }
                // The tracking mask's registration is there to fix how the part is turned; its
                // centre stays within half a diameter of the track (an occluder's pixels in
                // the mask pull it onto the occluder's depth, diameters away).
                let centre = |p: &PoseCo| p.transform_point(&self.model.center);
                let as_tracking =
                    (centre(&cands[0].pose) - centre(&tracked.pose)).norm() <= 0.5 * d;
                // The fresh mask corrects where the part is and a lagging turn (a fast part's
                // 10–30°), not a flip: a turn of more than FRESH_TURN from the track (an
                // occluder's cut read as the hub on the other side) is not taken from it.
                // It must also clearly beat the track (by FRESH_MARGIN): a marginal gain is
                // as likely an occluder's cut as a correction.
                let as_fresh = || {
                    let r = tracked.pose.rotation();
                    let c = self.model.symmetry.canonicalize(&cands[0].pose, &r);
                    (r.inverse() * c.rotation()).angle() <= FRESH_TURN
                        && cands[0].score >= tracked.quality + FRESH_MARGIN
                };
                let passes = match guards {
                    Guards::Tracking { also_fresh } => as_tracking || (also_fresh && as_fresh()),
                    Guards::Fresh => as_fresh(),
                };
                if !passes {
                    continue;
                }
                if cands[0].score > best.as_ref().map_or(to_beat, |b| b.0[0].score) {
                    best = Some((cands, m, evidence));
                }
            }
            if let Some((cands, m, evidence)) = best {
                tracing::debug!(
                    "frame {}: quality {:.2} against the usual {usual:.2}{}: re-registered ({:.2})",
                    frame.seq,
                    tracked.quality,
                    if doomed {
                        ", off the colour's edges"
                    } else {
                        ""
                    },
                    cands[0].score
                );
                // The verification (in `process`) reads this evidence.
                step.evidence = Some(evidence);
                self.accept(&cands, m, step);
                return true;
            }
        }
        self.usual_quality = Some(0.9 * usual + 0.1 * tracked.quality);
        false
    }
}
