//! The search: the stored reference matched against the frame gives prompts, each is
//! segmented and registered (the oracle's ground-truth mask instead, with `--init gt-mask`);
//! while lost it runs on a duty cycle (`search_duty`) once the first `search_burst` after the
//! loss is over.

use std::time::{Duration, Instant};

use super::{Phase, Pipeline, SearchCandidate, Step, add};
use crate::frame::RgbdFrame;
use crate::imaging::Mask;
use crate::matching;

impl Pipeline {
    /// Whether the pixels of `mask` disagree in colour with the stored reference (below
    /// `min_colour_agreement`): a candidate of another colour, skipped before it costs a
    /// registration. `false` without a reference.
    pub(super) fn other_colour(&self, frame: &RgbdFrame, mask: &Mask) -> bool {
        let Some(r) = &self.reference else {
            return false;
        };
        match matching::colour_agreement(r, frame, mask) {
            Some(a) if a < self.supervisor.settings.min_colour_agreement => {
                tracing::debug!(
                    "frame {}: candidate colours agree {a:.2} with the reference: skipped",
                    frame.seq
                );
                true
            }
            _ => false,
        }
    }

    /// The credit at which a rationed search makes an attempt (a whole one, up to rounding).
    const WHOLE_ATTEMPT: f64 = 1.0 - 1e-9;

    /// Whether the search is rationed at `now` (while lost, `search_duty`, once the first
    /// `search_burst` after the loss is over: a part lost a moment ago is most likely a part
    /// that moved faster than the track, and still near).
    fn rationed(&self, now: Duration) -> bool {
        matches!(self.phase, Phase::LostShort | Phase::LostMemory)
            && self.lost_since.is_none_or(|since| {
                now.saturating_sub(since) >= self.supervisor.settings.search_burst
            })
    }

    /// The rationed search's credit once this frame's share is added.
    fn credit_now(&self) -> f64 {
        (self.search_credit + self.supervisor.settings.search_duty).min(1.0)
    }

    /// Whether a search in this frame would look for the part (not rationed, or its credit
    /// reaches a whole attempt).
    pub(super) fn search_runs(&self, now: Duration) -> bool {
        !self.rationed(now) || self.credit_now() >= Self::WHOLE_ATTEMPT
    }

    /// Looks for the part and registers it; the pose, when one is found, is in `step`.
    pub(super) fn search(&mut self, frame: &RgbdFrame, oracle: Option<&Mask>, step: &mut Step) {
        let rationed = self.rationed(frame.stamp);
        if rationed {
            self.search_credit = self.credit_now();
            if self.search_credit < Self::WHOLE_ATTEMPT {
                return;
            }
        }
        let mut attempted = false;
        if self.oracle {
            if let Some(mask) = oracle.filter(|m| m.count() > 0) {
                let t0 = Instant::now();
                let result = self.estimator.register(frame, mask, &self.model);
                add(&mut step.timings.register, t0);
                attempted = true;
                if let Ok(c) = result {
                    self.accept(&c, mask.clone(), step);
                }
            }
        } else {
            let d = self.model.diameter_m;
            let hint = self
                .last_published
                .and_then(|p| {
                    frame
                        .intrinsics
                        .project(&p.transform_point(&self.model.center))
                })
                .map(|uv| (uv.x, uv.y));
            let t0 = Instant::now();
            let prompts = self
                .matcher
                .locate(self.reference.as_deref(), frame, d, hint);
            add(&mut step.timings.matching, t0);
            tracing::debug!("frame {}: {} prompts", frame.seq, prompts.len());
            // Candidates of another colour are skipped before they cost a registration; up to
            // `max_candidates` of the part's colour are registered (look-alikes among them).
            let mut registered = 0;
            for prompt in &prompts {
                if registered >= self.supervisor.settings.max_candidates {
                    break;
                }
                let t0 = Instant::now();
                let seg = self.segmenter.segment(frame, prompt, self.model.size());
                add(&mut step.timings.segment, t0);
                let seg = match seg {
                    Ok(seg) => seg,
                    Err(e) => {
                        tracing::debug!(
                            "frame {}: prompt {prompt:?} not segmented: {e}",
                            frame.seq
                        );
                        continue;
                    }
                };
                if self.other_colour(frame, &seg.mask) {
                    continue;
                }
                step.mask = Some(seg.mask.clone());
                registered += 1;
                attempted = true;
                let judged = match self.register_judged(frame, seg.mask, step) {
                    Ok(judged) => judged,
                    Err(e) => {
                        tracing::debug!("frame {}: candidate not registered: {e}", frame.seq);
                        continue;
                    }
                };
                step.candidates.push(SearchCandidate {
                    pose: judged.cands[0].pose,
                    score: judged.cands[0].score,
                    evidence: judged.evidence,
                    verdict: judged.verdict,
                });
                // A look-alike registers too: only a candidate with the evidence is taken,
                // else the next one is tried.
                if let Err(r) = judged.verdict {
                    tracing::debug!("frame {}: candidate refused: {r}", frame.seq);
                    continue;
                }
                self.accept(&judged.cands, judged.mask, step);
                step.evidence = Some(judged.evidence);
                break;
            }
        }
        if attempted && rationed {
            self.search_credit -= 1.0;
        }
    }
}
