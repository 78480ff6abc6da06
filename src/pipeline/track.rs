//! Tracking (DESIGN.md section 9): the pose predicted from the last frames, refined in this
//! one, and the supervisor's checks on the result in the order they run — a doubtful step
//! retried from the last pose, the rotation filter, the jump check after a registration, then
//! the supervisor's verdict (the area memory and the Lorentzian centroid test, `supervisor.rs`)
//! with the quality-drop rescue (`rescue.rs`) before a kept or re-registered pose.

use std::time::Instant;

use super::supervisor::centroid_check;
use super::{Event, LossReason, Phase, Pipeline, Step, Verdict, add, visible_at};
use crate::frame::RgbdFrame;
use crate::geometry::PoseCo;
use crate::imaging::Mask;
use crate::pose::score::{WINDOW_RATIO, render_window};
use crate::pose::verify::{Evidence, Refusal};
use crate::pose::{NoPose, Tracked};

/// How far (pixels at the part's radius) a symmetric part's published turn is held from its
/// measured one (`Pipeline::steady_turn`): about the tracking's own precision.
const STEADY_TURN_PX: f64 = 1.0;

impl Pipeline {
    /// One tracking step: the pose predicted from the last frames, refined in this one, then
    /// the supervisor's checks on it in the order they run. `frame` may be a view taken every
    /// `decimation` pixels of the camera's (`view.rs`). `oracle`: the ground-truth mask of the
    /// frame in oracle mode, which stands in for the segmenter's tracking mask.
    pub(super) fn track(
        &mut self,
        frame: &RgbdFrame,
        decimation: u32,
        oracle: Option<&Mask>,
        step: &mut Step,
    ) {
        let d = self.model.diameter_m;
        let Some(predicted) = self.motion.predict().or(self.last_published) else {
            self.phase = Phase::Searching;
            return;
        };
        let mask_now = self.tracking_mask(frame, &predicted, oracle, step);
        let t0 = Instant::now();
        let result = self.refine(frame, &predicted, mask_now.as_ref());
        add(&mut step.timings.track, t0);
        step.mask = mask_now.clone();
        if let Verdict::Lost(reason) = self.supervisor.judge_fit(&result) {
            self.lose(frame, step, reason.clone());
            step.verdict = Some(Verdict::Lost(reason));
            return;
        }
        let Ok(mut tracked) = result else {
            unreachable!("judge_fit keeps only a fit")
        };
        self.filter_rotation(&predicted, &mut tracked);
        if self.jump_found_elsewhere(frame, &predicted, &tracked, step) {
            return;
        }
        let Some(mask) = mask_now else {
            // No tracking mask (the segmenter lost the part's outline): a fresh segment at
            // the pose is what the verification checks it against.
            if !self.oracle {
                step.mask = self.fresh_segment(frame, &tracked.pose, step);
            }
            let pose = self.steady_turn(frame, &tracked.pose);
            if let Some(fresh) = step.mask.clone() {
                let (evidence, off_edges) = self.tracked_evidence(frame, &fresh, &pose, &tracked);
                if off_edges && self.rescue(frame, &tracked, &fresh, true, step) {
                    return;
                }
                step.evidence = Some(evidence);
            }
            self.publish_tracked(&tracked, pose, step);
            return;
        };
        // The mask's area in the camera's pixels, normalised to the enrollment depth, for
        // the area memory.
        let z = tracked.pose.transform_point(&self.model.center).z;
        let scale = self.reference_depth.map_or(1.0, |z0| (z / z0).powi(2))
            * (decimation * decimation) as f64;
        // Where an occluder hides part of the silhouette, the mask (what is seen of the
        // part) has its centroid off the pose's centre by as much as the hidden part moves it.
        let shift = self.occlusion_shift(frame, &tracked.pose);
        let centroid = centroid_check(
            &mask,
            &tracked.pose,
            &self.model.center,
            &frame.intrinsics,
            d,
            &self.supervisor.settings,
            shift,
        );
        let verdict =
            self.supervisor
                .judge_mask(mask.count() as f64 * scale, frame.stamp, centroid);
        step.verdict = Some(verdict.clone());
        // Where the centroid test sent the track off the part: its offset.
        let off_centre = match verdict {
            Verdict::Lost(reason) => {
                self.lose(frame, step, reason);
                return;
            }
            Verdict::Keep => None,
            Verdict::Reregister { offset_m } => Some(offset_m),
        };
        // The pose a kept track publishes, and its evidence (gathered only for a track the
        // supervisor did not lose).
        let pose = self.steady_turn(frame, &tracked.pose);
        let (evidence, off_edges) = self.tracked_evidence(frame, &mask, &pose, &tracked);
        if self.rescue(frame, &tracked, &mask, off_edges, step) {
            return;
        }
        match off_centre {
            None => {
                self.prev_mask = Some(mask);
                step.evidence = Some(evidence);
                self.publish_tracked(&tracked, pose, step);
            }
            Some(offset_m) => {
                tracing::debug!(
                    "frame {}: centroid offset {:.1} mm: re-registering",
                    frame.seq,
                    offset_m * 1e3,
                );
                let t0 = Instant::now();
                let result = self.estimator.register(frame, &mask, &self.model);
                add(&mut step.timings.register, t0);
                match result {
                    Ok(cands) => self.accept(&cands, mask, step),
                    Err(e) => {
                        let reason = LossReason::CentroidOff {
                            offset_m,
                            registration: e.to_string(),
                        };
                        self.lose(frame, step, reason);
                    }
                }
            }
        }
    }

    /// The evidence of `pose` (the tracked pose to publish) against `mask`, which the
    /// verification then reads, and whether it would refuse the pose as seen through off the
    /// colour's edges (a flat gear's track shifted in its plane, a slide onto a touching
    /// look-alike): then the rescue's registrations try to mend it first, as they do a
    /// quality drop.
    fn tracked_evidence(
        &mut self,
        frame: &RgbdFrame,
        mask: &Mask,
        pose: &PoseCo,
        tracked: &Tracked,
    ) -> (Evidence, bool) {
        let (evidence, judged) =
            self.judge_pose(frame, Some(mask), pose, tracked.quality, true, None);
        (evidence, matches!(judged, Err(Refusal::OffEdges { .. })))
    }

    /// Publishes `pose`, the tracked pose with its turn held (`steady_turn`).
    fn publish_tracked(&mut self, tracked: &Tracked, pose: PoseCo, step: &mut Step) {
        if pose != tracked.pose {
            self.measured = Some(tracked.pose);
        }
        step.pose = Some((pose, tracked.quality));
        step.event = Event::Tracked;
        if step.verdict.is_none() {
            step.verdict = Some(Verdict::Keep);
        }
    }

    /// A symmetric part's tracked pose with its turn about the axis held at the last
    /// published pose's as far as the measurement allows: moved toward it by at most
    /// `STEADY_TURN_PX` at the part's radius. A fine-toothed gear's turn is seen only in
    /// teeth a few pixels wide, and its measurement steps by degrees from frame to frame on a
    /// still part; within that pixel the measurement cannot tell the two apart, so the pose
    /// published stays still. It is what the verification then checks; the motion model
    /// follows the measurement (`Pipeline::measured`), so nothing of the hold feeds back into
    /// the next frame's tracking.
    fn steady_turn(&self, frame: &RgbdFrame, measured: &PoseCo) -> PoseCo {
        let symmetry = &self.model.symmetry;
        let Some(last) = self.last_published.filter(|_| symmetry.is_symmetric()) else {
            return *measured;
        };
        let last = symmetry.canonicalize(&last, &measured.rotation());
        let rel = measured.rotation().inverse() * last.rotation();
        let Some((_, turn)) = symmetry.swing_twist(&rel) else {
            return *measured;
        };
        let c = measured.transform_point(&self.model.center);
        let k = &frame.intrinsics;
        let radius_px = self.model.radius_m * k.fx.min(k.fy) / c.z.max(1e-6);
        let most = STEADY_TURN_PX / radius_px.max(1.0);
        let turn = if turn.angle() > most {
            turn.powf(most / turn.angle())
        } else {
            turn
        };
        let rot = measured.rotation() * turn;
        PoseCo::from_parts(rot, c.coords - rot * self.model.center.coords)
    }

    /// The mask of the part in this frame, tracked from the last one with the predicted pose's
    /// silhouette as a guide; with the oracle, its ground-truth mask of the frame (`None`
    /// where the part is not visible), so that oracle mode is the upper bound of what a
    /// perfect segmenter gives the tracking as well as the registration.
    fn tracking_mask(
        &mut self,
        frame: &RgbdFrame,
        predicted: &PoseCo,
        oracle: Option<&Mask>,
        step: &mut Step,
    ) -> Option<Mask> {
        if self.oracle {
            oracle.filter(|m| m.count() > 0).cloned()
        } else {
            let t0 = Instant::now();
            let k = &frame.intrinsics;
            // The predicted pose's silhouette where nothing is in front of it: seeded on an
            // occluder's pixels, the segment would grow over the occluder. The prediction is
            // uncertain by about as far as it moved the part from the last pose (a fast part's
            // surface lies nearer than the predicted one where the prediction lags), so what
            // is in front must be that much farther in front.
            let c = &self.model.center;
            let moved = self.last_published.map_or(0.0, |last| {
                (predicted.transform_point(c) - last.transform_point(c)).norm()
            });
            let projected =
                render_window(&mut self.renderer, &self.model, k, predicted, WINDOW_RATIO)
                    .map_or_else(
                        || Mask::new(k.width, k.height),
                        |w| {
                            let visible = visible_at(&self.model, frame, moved);
                            w.silhouette(k.width, k.height, visible)
                        },
                    );
            let m = self
                .prev_mask
                .as_ref()
                .and_then(|prev| {
                    self.segmenter
                        .track(frame, prev, Some(&projected), self.model.size())
                        .ok()
                })
                .map(|s| s.mask);
            add(&mut step.timings.segment, t0);
            m
        }
    }

    /// The estimator's step from the prediction; a doubtful one (below `confident_quality`)
    /// is retried from where the part was last seen, the better kept.
    fn refine(
        &mut self,
        frame: &RgbdFrame,
        predicted: &PoseCo,
        mask: Option<&Mask>,
    ) -> Result<Tracked, NoPose> {
        let mut result = self.estimator.track(frame, predicted, mask, &self.model);
        let quality = |r: &Result<crate::pose::Tracked, _>| r.as_ref().map_or(0.0, |t| t.quality);
        if quality(&result) < self.supervisor.settings.confident_quality
            && let Some(last) = self.last_published
        {
            // A doubtful step: the part may have stopped or turned back (the velocity misled
            // the prediction). Try from where it was last seen and keep the better one.
            let still = self.estimator.track(frame, &last, mask, &self.model);
            if quality(&still) > quality(&result) {
                result = still;
            }
        }
        result
    }

    /// The α filter on the orientation (`rotation_gain`).
    fn filter_rotation(&self, predicted: &PoseCo, tracked: &mut Tracked) {
        if self.supervisor.settings.rotation_gain < 1.0 {
            // Measurement noise on the turn about a gear's axis is a few degrees a frame: blend
            // the measured rotation with the predicted one (an α filter on the orientation;
            // the prediction already carries the velocity, so a turning part does not lag).
            // The blend is about the part's centre, so the centre stays where ICP put it.
            // (A smaller weight, 0.2, for the turn about a symmetric part's axis alone halved
            // the published turn's jitter, but the track's tilt then ran away: a 12-tooth
            // gear's axis 0.4° off growing to 12° in nine frames, refused every ~30 frames,
            // on slow scenes in gt-mask mode. Not kept: the swing–twist split was blended
            // into the state the next frame's ICP starts from.)
            let c = tracked.pose.transform_point(&self.model.center);
            let rot = predicted.rotation().slerp(
                &tracked.pose.rotation(),
                self.supervisor.settings.rotation_gain,
            );
            let t = c.coords - rot * self.model.center.coords;
            tracked.pose = PoseCo::from_parts(rot, t);
        }
    }

    /// The first step after a registration jumped over a quarter diameter: a search is
    /// tried; whether it published a pose (then this frame is done).
    fn jump_found_elsewhere(
        &mut self,
        frame: &RgbdFrame,
        predicted: &PoseCo,
        tracked: &Tracked,
        step: &mut Step,
    ) -> bool {
        let d = self.model.diameter_m;
        // The first step after a fresh registration has no velocity: a part that moved far
        // (it came back into view moving) may have been followed only partly. A jump of more
        // than a quarter diameter is checked with a search, whose registration wins if it
        // succeeds.
        if !self.oracle
            && !self.motion.has_velocity()
            && (tracked.pose.transform_point(&self.model.center)
                - predicted.transform_point(&self.model.center))
            .norm()
                > 0.25 * d
        {
            tracing::debug!(
                "frame {}: first step after a registration jumped: searching",
                frame.seq
            );
            self.search(frame, None, step);
            return step.pose.is_some();
        }
        false
    }
}
