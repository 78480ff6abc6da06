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
use crate::pose::{NoPose, Tracked};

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
        let Some(predicted) = self
            .motion
            .predict(&self.model.center)
            .or(self.last_published)
        else {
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
            self.publish_tracked(&tracked, step);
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
        match verdict {
            Verdict::Lost(reason) => self.lose(frame, step, reason),
            _ if self.rescue(frame, &tracked, &mask, step) => {}
            Verdict::Keep => {
                self.prev_mask = Some(mask);
                self.publish_tracked(&tracked, step);
            }
            Verdict::Reregister { offset_m } => {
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

    fn publish_tracked(&mut self, tracked: &Tracked, step: &mut Step) {
        step.pose = Some((tracked.pose, tracked.quality));
        step.event = Event::Tracked;
        if step.verdict.is_none() {
            step.verdict = Some(Verdict::Keep);
        }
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
        let d = self.model.diameter_m;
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
                .and_then(|prev| self.segmenter.track(frame, prev, Some(&projected), d).ok())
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
