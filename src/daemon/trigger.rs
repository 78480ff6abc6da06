//! Trigger mode (`[trigger] mode = "trigger"`, or command 11): the worker watches the frames
//! without tracking until the PLC's trigger (command 9, its id in holding 204). The first
//! frame the camera delivers after the command was taken is searched for every part
//! ([`Pipeline::find_instances`](crate::pipeline::Pipeline::find_instances)); the most
//! pickable goes into the pose registers (and the robot block and the pick), the others wait
//! for command 10 ("next"). Registers 180–186 carry the handshake: ready, busy, done, the id,
//! the outcome, how many, which one. A trigger that gets no new frame within the camera's
//! stale time fails (outcome 3). With a camera on the arm (`[robot] mount = "eye_in_hand"`)
//! the flange pose in 220–233 is taken with the trigger: the trigger's parts are in the base
//! through it.

use std::time::{Duration, Instant};

use super::publish::{self, Shown};
use super::worker::Worker;
use crate::config::Mode;
use crate::frame::RgbdFrame;
use crate::geometry::PoseBf;
use crate::pipeline::Found;
use crate::plc::decode;
use crate::plc::registers::{Command, CommandResult, InputImage, TriggerStatus};
use crate::robot::Mount;

/// Outcome register values (182).
const OUTCOME_PART: u16 = 1;
const OUTCOME_EMPTY: u16 = 2;
const OUTCOME_FAILED: u16 = 3;

/// The trigger under way and the last one's parts.
#[derive(Default)]
pub(super) struct TriggerRun {
    /// A trigger taken but not run yet: its id, the sequence of the frame in hand when it
    /// was taken, and when (daemon clock).
    pending: Option<(u16, u64, Duration)>,
    /// The last trigger's parts, most pickable first.
    found: Vec<Found>,
    /// Which of them the pose registers hold.
    shown: Option<usize>,
    /// The last trigger's frame: sequence and capture time.
    frame: (u64, Duration),
    /// The flange's pose written with the trigger (a camera on the arm).
    flange: Option<PoseBf>,
    /// The last trigger's frame and id (for a snapshot, command 14).
    image: Option<(RgbdFrame, u16)>,
    /// Who sent the pending trigger, when not the PLC (answered when it has run).
    from: Option<(usize, u64)>,
}

impl TriggerRun {
    /// The last trigger's frame, id and parts.
    pub(super) fn image(&self) -> Option<(&RgbdFrame, u16, &[Found])> {
        let (frame, id) = self.image.as_ref()?;
        Some((frame, *id, &self.found))
    }

    /// The frame of the part the pose registers hold, and its pose (the web page's view).
    pub(super) fn shown_view(&self) -> Option<(&RgbdFrame, crate::geometry::PoseCo)> {
        let (frame, _) = self.image.as_ref()?;
        Some((frame, self.found.get(self.shown?)?.pose))
    }

    fn shown(&self) -> Option<Shown> {
        let f = &self.found[self.shown?];
        Some(Shown {
            pose: f.pose,
            confidence: f.confidence,
            seq: self.frame.0,
            stamp: self.frame.1,
            flange: self.flange,
        })
    }
}

impl Worker {
    /// Whether this turn belongs to the trigger handshake rather than to tracking.
    pub(super) fn in_trigger_mode(&self) -> bool {
        self.mode == Mode::Trigger
    }

    /// Commands 9–12, taken by [`Worker::next_request`] with frame `seq` in hand: answered
    /// here, or (a trigger) when the trigger has run.
    pub(super) fn trigger_command(&mut self, cmd: Command, seq: u64) {
        match cmd {
            Command::Mode(mode) => {
                if mode != self.mode {
                    tracing::info!("command: {mode:?} mode");
                }
                self.mode = mode;
                self.replace_trigger(TriggerRun::default());
                // Tracking resumes from a fresh registration.
                self.reregister_pending |= mode == Mode::Continuous;
                self.update_trigger(|t| {
                    *t = TriggerStatus {
                        mode: mode == Mode::Trigger,
                        ready: mode == Mode::Trigger,
                        ..TriggerStatus::default()
                    }
                });
                self.answer(CommandResult::Ok);
            }
            Command::Trigger { .. } | Command::Next if self.mode != Mode::Trigger => {
                tracing::warn!("command {cmd:?}: not in trigger mode (command 11); rejected");
                self.answer(CommandResult::Rejected);
            }
            Command::Trigger { id, flange } => {
                // A camera on the arm: the flange's pose the PLC wrote with the trigger is
                // where the camera is for this trigger's frame.
                let robot = self
                    .snapshot
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .robot;
                let flange = match robot.filter(|r| r.mount == Mount::EyeInHand) {
                    None => None,
                    Some(r) => match decode::flange_pose(&flange, self.order, r.convention) {
                        Ok(f) => Some(f),
                        Err(e) => {
                            tracing::warn!("trigger {id}: {e}; rejected");
                            self.answer(CommandResult::Rejected);
                            return;
                        }
                    },
                };
                // The last trigger's parts are stale from now on.
                let from = self.command_from.take();
                self.replace_trigger(TriggerRun {
                    pending: Some((id, seq, self.clock.now())),
                    flange,
                    from,
                    ..TriggerRun::default()
                });
                self.update_trigger(|t| {
                    t.ready = false;
                    t.busy = true;
                    t.done = false;
                    t.error = false;
                });
            }
            Command::Next => {
                let next = self.trigger.shown.map_or(0, |i| i + 1);
                self.trigger.shown = (next < self.trigger.found.len()).then_some(next);
                let shown = self.trigger.shown;
                let pickability = shown.map_or(0.0, |i| self.trigger.found[i].pickability);
                self.update_trigger(|t| {
                    t.index = shown.map_or(0, |i| i as u16 + 1);
                    t.outcome = if shown.is_some() {
                        OUTCOME_PART
                    } else {
                        OUTCOME_EMPTY
                    };
                    t.pickability = pickability;
                });
                self.trigger_fresh = shown.is_some();
                self.answer(CommandResult::Ok);
            }
            _ => unreachable!("next_request hands over commands 9-12 only"),
        }
    }

    /// A frame in trigger mode: the pending trigger runs on it when the camera delivered it
    /// after the command was taken (not the frame in hand then, captured before it; a
    /// reopened camera counts its frames from 0 again, so any other one), then the registers
    /// are published.
    pub(super) fn trigger_turn(&mut self, frame: &RgbdFrame) {
        if let Some((id, taken_with, _)) = self.trigger.pending
            && frame.seq != taken_with
        {
            self.alive.begin_step(self.clock.now());
            let t0 = Instant::now();
            let result =
                self.pipeline
                    .find_instances(frame, self.max_instances, self.prefer.as_ref());
            let time_ms = t0.elapsed().as_secs_f64() * 1e3;
            self.alive.end_step();
            self.command_from = self.trigger.from.take();
            tracing::info!(
                "trigger {id}: frame {}: {} parts ({} regions, {} refused) in {time_ms:.0} ms",
                frame.seq,
                result.found.len(),
                result.regions,
                result.refused
            );
            let flange = self.trigger.flange;
            self.replace_trigger(TriggerRun {
                pending: None,
                shown: (!result.found.is_empty()).then_some(0),
                found: result.found,
                frame: (frame.seq, frame.stamp),
                flange,
                image: Some((frame.clone(), id)),
                from: None,
            });
            let (found, first) = (self.trigger.found.len(), self.trigger.found.first());
            let pickability = first.map_or(0.0, |f| f.pickability);
            self.update_trigger(|t| {
                *t = TriggerStatus {
                    mode: true,
                    ready: true,
                    busy: false,
                    done: true,
                    error: false,
                    id,
                    outcome: if found > 0 {
                        OUTCOME_PART
                    } else {
                        OUTCOME_EMPTY
                    },
                    found: found.min(u16::MAX as usize) as u16,
                    index: u16::from(found > 0),
                    pickability,
                    time_ms,
                }
            });
            self.trigger_fresh = found > 0;
            self.answer(CommandResult::Ok);
            self.set_busy(false);
        }
        let facts = self.frame_facts(frame);
        let shown = self.trigger.shown();
        let fresh = std::mem::take(&mut self.trigger_fresh);
        let line = {
            let mut s = self.snapshot.lock().unwrap_or_else(|p| p.into_inner());
            *s = publish::trigger_snapshot(&s, shown.as_ref(), fresh, &facts);
            self.with_pick(&mut s);
            super::worker::publish_everywhere(&self.plc, self.order, &mut self.mqtt, &s);
            super::worker::status_line(&s)
        };
        self.notifier.frame_processed(&line);
    }

    /// A turn without a frame: a trigger waiting longer than the camera's stale time for a
    /// frame fails.
    pub(super) fn trigger_timeout(&mut self) {
        let Some((id, _, since)) = self.trigger.pending else {
            return;
        };
        if self.clock.now().saturating_sub(since) <= self.stale {
            return;
        }
        tracing::warn!("trigger {id}: no frame from the camera; failed");
        self.command_from = self.trigger.from.take();
        self.replace_trigger(TriggerRun::default());
        self.update_trigger(|t| {
            *t = TriggerStatus {
                mode: true,
                done: true,
                error: true,
                id,
                outcome: OUTCOME_FAILED,
                ..TriggerStatus::default()
            }
        });
        self.answer(CommandResult::Failed);
        self.set_busy(false);
    }

    /// Puts `run` in place of the trigger run. A pending trigger replaced before it ran (a
    /// new trigger, a mode change, a recipe switch) fails for its sender, so that no sender
    /// waits for ever; one that ran or timed out has been answered and its sender taken.
    pub(super) fn replace_trigger(&mut self, run: TriggerRun) {
        let old = std::mem::replace(&mut self.trigger, run);
        if let Some((k, id)) = old.from {
            self.inboxes[k].finish(id, CommandResult::Failed);
        }
    }

    fn update_trigger(&self, f: impl FnOnce(&mut TriggerStatus)) {
        let mut s = self.snapshot.lock().unwrap_or_else(|p| p.into_inner());
        f(&mut s.trigger);
        if self.mode == Mode::Trigger {
            // Nothing shown (a new trigger under way, "next" past the last): the valid bit
            // drops at once, not with the next frame.
            s.status.pose_valid &= self.trigger.shown.is_some();
        }
        self.plc.publish(InputImage::encode(&s, self.order));
    }
}
