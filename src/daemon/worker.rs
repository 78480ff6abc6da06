//! The pipeline worker thread: one frame at a time through the [`Pipeline`], PLC commands
//! executed between frames, the camera's health and the step published into the register
//! image (through [`super::publish`]) and to systemd.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use super::capture::{CameraFault, CameraHealth};
use super::heartbeat::Liveness;
use super::notify::Notifier;
use super::publish;
use super::slot::LatestSlot;
use crate::camera::Clock;
use crate::frame::RgbdFrame;
use crate::pipeline::{Phase, Pipeline, Request, Step};
use crate::plc::registers::{
    Command, CommandResult, ErrorCode, HandEyeCommand, InputImage, Snapshot, State, WordOrder,
};
use crate::plc::server::PlcState;

/// How long a transient fault (a corrupt frame, a resolution change, a failed command) stays
/// in the error register after it happened.
const FAULT_HOLD: Duration = Duration::from_secs(2);

/// The pipeline worker: takes the newest frame, runs the PLC's command or the config's click
/// with it, and publishes the step into the registers and the status line.
pub(super) struct Worker {
    pub(super) pipeline: Pipeline,
    pub(super) slot: Arc<LatestSlot<RgbdFrame>>,
    pub(super) health: Arc<Mutex<CameraHealth>>,
    pub(super) snapshot: Arc<Mutex<Snapshot>>,
    pub(super) plc: Arc<PlcState>,
    pub(super) order: WordOrder,
    pub(super) stale: Duration,
    pub(super) clock: Arc<dyn Clock>,
    pub(super) alive: Arc<Liveness>,
    pub(super) notifier: Notifier,
    pub(super) enroll_point: Option<(f64, f64)>,
    /// When the config's click was last tried (daemon clock).
    pub(super) last_enroll_try: Option<Duration>,
    pub(super) reference_fault: Option<String>,
    /// A failed command's error code and when it failed (daemon clock).
    pub(super) command_fault: Option<(ErrorCode, Duration)>,
    /// When the last frame was processed (daemon clock).
    pub(super) last_frame_at: Option<Duration>,
    pub(super) rate: f64,
    pub(super) last_phase: Option<Phase>,
    /// Sequence number of the last frame processed.
    pub(super) last_seq: Option<u64>,
    /// `[[pick]]`: grasps to publish for each pose.
    pub(super) pick: Option<crate::robot::pick::PickSettings>,
    /// The hand-eye stations the PLC added, and the last computed calibration.
    pub(super) stations: Vec<crate::robot::handeye::Station>,
    pub(super) calibration: Option<crate::robot::handeye::Calibration>,
    /// The state folder (where a saved calibration goes).
    pub(super) state_dir: std::path::PathBuf,
    /// Continuous tracking or the trigger handshake (`[trigger] mode`, commands 11 and 12).
    pub(super) mode: crate::config::Mode,
    /// Most parts one trigger finds.
    pub(super) max_instances: usize,
    /// Parts near this point first (`[trigger] near_mm`).
    pub(super) prefer: Option<crate::pipeline::Preference>,
    /// The trigger under way and the last one's parts.
    pub(super) trigger: super::trigger::TriggerRun,
    /// A trigger or a "next" put a new part into the pose registers this turn.
    pub(super) trigger_fresh: bool,
    /// The recipes (`[[part]]`): the ones not in use, parked; the one in use is above.
    pub(super) recipes: Vec<super::recipe::Parked>,
    /// Which recipe is in use (0-based).
    pub(super) recipe: usize,
    /// A recipe switched to: its pipeline registers afresh on the next frame.
    pub(super) reregister_pending: bool,
    /// The frame processed last (whose result the registers show in continuous mode).
    pub(super) last_frame: Option<RgbdFrame>,
    /// `[state] snapshots`: most kept (command 14).
    pub(super) snapshots: usize,
    /// The web page's share (`[web]`; `None`: no web server, nothing recorded).
    pub(super) web: Option<Arc<crate::web::WebShared>>,
    /// Command sources besides the PLC (the page, OPC UA clients), taken in this order
    /// after the PLC's.
    pub(super) inboxes: Vec<Arc<super::inbox::Inbox>>,
    /// The command being executed came from `inboxes[k]`, with this id (`None`: the PLC's).
    pub(super) command_from: Option<(usize, u64)>,
    /// The daemon's counters (`/metrics`, OPC UA).
    pub(super) metrics: Arc<super::metrics::Metrics>,
    /// `[mqtt]`: results and state changes to the broker.
    pub(super) mqtt: Option<crate::mqtt::Publisher>,
}

impl Worker {
    pub(super) fn run(&mut self, stop: &AtomicBool) {
        self.show_reference();
        self.work(stop);
        self.notifier.stopping();
    }

    fn work(&mut self, stop: &AtomicBool) {
        while !stop.load(Ordering::Relaxed) {
            self.alive.turn();
            let frame = self.slot.take(Duration::from_millis(100));
            let Some(frame) = frame else {
                self.trigger_timeout();
                self.publish_idle();
                continue;
            };
            self.health.lock().unwrap_or_else(|p| p.into_inner()).taken = Some(self.clock.now());
            let (request, command) = self.next_request(&frame);
            if request.is_none() && self.in_trigger_mode() {
                self.trigger_turn(&frame);
                // The part in the registers is drawn on the trigger's frame, its pose's own.
                match self.trigger.shown_view() {
                    Some((image, pose)) => self.offer_view(image, Some(pose), None),
                    None => self.offer_view(&frame, None, None),
                }
                self.last_frame = Some(frame);
                continue;
            }
            self.alive.begin_step(self.clock.now());
            let step = self.pipeline.process(&frame, request, None);
            self.alive.end_step();
            if let Some(Err(e)) = &step.request {
                tracing::warn!("frame {}: {e}", frame.seq);
            }
            if let Some(cmd) = command {
                self.finish_command(cmd, &step);
            } else if let (Some(Request::Enroll { .. }), Some(Ok(()))) = (request, &step.request) {
                self.reference_fault = None;
            }
            if let (Some(Request::Enroll { .. } | Request::Forget), Some(Ok(()))) =
                (request, &step.request)
            {
                self.show_reference();
            }
            self.publish_step(&frame, &step);
            self.last_frame = Some(frame);
        }
    }

    /// The PLC's pending command, or the config's click while waiting for enrollment.
    fn next_request(&mut self, frame: &RgbdFrame) -> (Option<Request>, Option<Command>) {
        let mut cmd = self.plc.with_commands(|c| c.take_pending());
        self.command_from = None;
        if cmd.is_none() {
            for (k, inbox) in self.inboxes.iter().enumerate() {
                if let Some((id, c)) = inbox.take() {
                    self.command_from = Some((k, id));
                    cmd = Some(c);
                    break;
                }
            }
        }
        if let Some(cmd) = cmd {
            tracing::info!("command {cmd:?}");
            let request = match cmd {
                Command::HandEye(cmd) => {
                    let result = self.handeye_command(cmd);
                    self.answer(result);
                    return (None, None);
                }
                Command::Trigger { .. } | Command::Next | Command::Mode(_) => {
                    self.trigger_command(cmd, frame.seq);
                    return (None, None);
                }
                Command::Recipe { n } => {
                    let result = self.switch_recipe(n);
                    self.answer(result);
                    return (None, None);
                }
                Command::Snapshot => {
                    let result = self.save_snapshot(frame);
                    self.answer(result);
                    return (None, None);
                }
                Command::Reregister => Some(Request::Reregister),
                Command::Forget => Some(Request::Forget),
                Command::Acknowledge => None,
                Command::Enroll { x, y } => {
                    if !frame.intrinsics.contains(x as f64, y as f64) {
                        tracing::warn!(
                            "command: enroll point ({x}, {y}) is outside the {}×{} image; rejected",
                            frame.intrinsics.width,
                            frame.intrinsics.height
                        );
                        self.answer(CommandResult::Rejected);
                        self.command_fault = Some((ErrorCode::EnrollmentFailed, self.clock.now()));
                        return (None, None);
                    }
                    Some(Request::Enroll {
                        x: x as f64,
                        y: y as f64,
                    })
                }
            };
            if request.is_none() {
                self.answer(CommandResult::Ok);
                return (None, None);
            }
            self.set_busy(true);
            return (request, Some(cmd));
        }
        // A recipe switched to, or tracking resumed after triggers: the track it had is
        // not trusted (a trigger does not use it).
        if !self.in_trigger_mode()
            && std::mem::take(&mut self.reregister_pending)
            && self.pipeline.enrolled()
        {
            return (Some(Request::Reregister), None);
        }
        if self.pipeline.awaits_click()
            && let Some((x, y)) = self.enroll_point
            && self
                .last_enroll_try
                .is_none_or(|t| self.clock.now().saturating_sub(t) >= Duration::from_secs(1))
        {
            self.last_enroll_try = Some(self.clock.now());
            return (Some(Request::Enroll { x, y }), None);
        }
        (None, None)
    }

    /// Commands 5–8, the hand-eye calibration through the PLC, answered at once. The
    /// snapshot is read first and updated after: saving touches the disk, which the heartbeat
    /// (that locks the snapshot every second) must not wait for.
    fn handeye_command(&mut self, cmd: HandEyeCommand) -> CommandResult {
        use crate::robot::handeye::{self, Station};
        let (robot, pose) = {
            let s = self.snapshot.lock().unwrap_or_else(|p| p.into_inner());
            (s.robot, s.pose.filter(|_| s.status.pose_valid))
        };
        let mut saved = None;
        let result = match cmd {
            HandEyeCommand::AddStation { flange } => match (robot, pose) {
                (Some(robot), Some(pose)) => {
                    match crate::plc::decode::flange_pose(&flange, self.order, robot.convention) {
                        Ok(flange_in_base) => {
                            self.stations.push(Station {
                                flange_in_base,
                                object_in_camera: pose,
                            });
                            tracing::info!("hand-eye: station {} added", self.stations.len());
                            CommandResult::Ok
                        }
                        Err(e) => {
                            tracing::warn!("hand-eye: {e}; rejected");
                            CommandResult::Rejected
                        }
                    }
                }
                (None, _) => {
                    tracing::warn!("hand-eye: no [robot] section; station rejected");
                    CommandResult::Rejected
                }
                (Some(_), None) => {
                    tracing::warn!("hand-eye: no valid pose now; station rejected");
                    CommandResult::Rejected
                }
            },
            HandEyeCommand::Compute => {
                match robot.map(|r| handeye::calibrate(r.mount, &self.stations)) {
                    None => {
                        tracing::warn!("hand-eye: no [robot] section; rejected");
                        CommandResult::Rejected
                    }
                    Some(Ok(cal)) => {
                        tracing::info!(
                            "hand-eye: {} stations, spread {:.3} mm and {:.4}°",
                            cal.stations,
                            cal.translation_rms_mm,
                            cal.rotation_rms_deg
                        );
                        self.calibration = Some(cal);
                        CommandResult::Ok
                    }
                    Some(Err(e)) => {
                        tracing::warn!("{e}");
                        CommandResult::Failed
                    }
                }
            }
            HandEyeCommand::Save => match (&self.calibration, robot) {
                (Some(cal), Some(_)) => match handeye::save(&self.state_dir, cal) {
                    Ok(()) => {
                        saved = Some(cal.camera);
                        tracing::info!("hand-eye: saved in {}, in use", self.state_dir.display());
                        CommandResult::Ok
                    }
                    Err(e) => {
                        tracing::warn!("hand-eye: cannot save: {e}");
                        CommandResult::Failed
                    }
                },
                _ => {
                    tracing::warn!("hand-eye: nothing computed to save; rejected");
                    CommandResult::Rejected
                }
            },
            HandEyeCommand::Clear => {
                self.stations.clear();
                self.calibration = None;
                CommandResult::Ok
            }
        };
        let mut s = self.snapshot.lock().unwrap_or_else(|p| p.into_inner());
        let ok = result == CommandResult::Ok;
        match (cmd, &self.calibration) {
            (HandEyeCommand::Save, _) if ok => {
                if let Some(robot) = s.robot.as_mut() {
                    robot.camera = saved;
                }
                s.handeye.state = 2;
            }
            (HandEyeCommand::Compute, Some(cal)) if ok => {
                s.handeye.state = 1;
                s.handeye.translation_rms_mm = cal.translation_rms_mm as f32;
                s.handeye.rotation_rms_deg = cal.rotation_rms_deg as f32;
                s.handeye.rejected = cal.rejected.len().min(u16::MAX as usize) as u16;
            }
            (HandEyeCommand::Clear, _) => s.handeye = Default::default(),
            _ => {}
        }
        s.handeye.stations = self.stations.len().min(u16::MAX as usize) as u16;
        self.plc.publish(InputImage::encode(&s, self.order));
        result
    }

    pub(super) fn set_busy(&self, busy: bool) {
        let mut s = self.snapshot.lock().unwrap_or_else(|p| p.into_inner());
        s.status.command_busy = busy;
        self.plc.publish(InputImage::encode(&s, self.order));
    }

    fn finish_command(&mut self, cmd: Command, step: &Step) {
        let result = match &step.request {
            Some(Ok(())) => CommandResult::Ok,
            Some(Err(e)) => {
                self.command_fault = Some((publish::error_of(e), self.clock.now()));
                CommandResult::Failed
            }
            None => CommandResult::Ok,
        };
        if matches!(cmd, Command::Enroll { .. }) && result == CommandResult::Ok {
            self.reference_fault = None;
        }
        if cmd == Command::Forget {
            // The operator wants a new click: the config's is not used again.
            self.enroll_point = None;
        }
        self.answer(result);
        self.set_busy(false);
    }

    /// Tells whoever sent the command being executed (the PLC, the page, an OPC UA client)
    /// how it ended.
    pub(super) fn answer(&mut self, result: CommandResult) {
        match self.command_from.take() {
            Some((k, id)) => self.inboxes[k].finish(id, result),
            None => self.plc.with_commands(|c| c.finish(result)),
        }
    }

    /// The enrolled reference image for the web page (none: forgotten).
    pub(super) fn show_reference(&self) {
        if let Some(web) = &self.web {
            web.set_reference(self.pipeline.reference());
        }
    }

    /// Hands the web page `frame` and its result when a picture was asked for.
    fn offer_view(
        &self,
        frame: &RgbdFrame,
        pose: Option<crate::geometry::PoseCo>,
        mask: Option<&crate::imaging::Mask>,
    ) {
        if let Some(web) = &self.web
            && web.wants_view()
        {
            web.set_view(crate::web::View {
                frame: frame.clone(),
                pose,
                mask: mask.cloned(),
                axis_m: self.pipeline.model().diameter_m / 2.0,
            });
        }
    }

    /// Camera-side status: `(camera ok, error code, fault)`.
    fn camera_status(&self) -> (bool, Option<ErrorCode>, String) {
        let now = self.clock.now();
        let since = |t: Duration| now.saturating_sub(t);
        let h = self.health.lock().unwrap_or_else(|p| p.into_inner());
        let stale = h.stale(now, self.stale);
        let recent = h
            .fault
            .as_ref()
            .filter(|(_, _, at)| since(*at) < FAULT_HOLD);
        let code = match recent {
            Some((CameraFault::Open, ..)) if !h.open => Some(ErrorCode::CameraOpen),
            _ if stale => Some(ErrorCode::CameraStale),
            // Reopened: the disconnect stays in the register for the hold time, so a PLC
            // polling slower than the camera came back still sees it happened.
            Some((CameraFault::Open, ..)) => Some(ErrorCode::CameraOpen),
            Some((CameraFault::Corrupt, ..)) => Some(ErrorCode::CameraCorruptFrame),
            Some((CameraFault::ResolutionChanged, ..)) => Some(ErrorCode::CameraResolutionChanged),
            None => None,
        };
        let text = match (code, h.last_frame) {
            (Some(ErrorCode::CameraStale), Some(t)) => {
                format!("camera stale: no frame for {:.1} s", since(t).as_secs_f64())
            }
            (Some(ErrorCode::CameraStale), None) => "camera: waiting for the first frame".into(),
            (Some(_), _) => recent.map(|f| f.1.clone()).unwrap_or_default(),
            (None, _) => String::new(),
        };
        (!stale, code, text)
    }

    fn pipeline_error(&self) -> ErrorCode {
        if let Some((code, at)) = self.command_fault
            && self.clock.now().saturating_sub(at) < FAULT_HOLD
        {
            return code;
        }
        if !self.pipeline.enrolled() {
            return if self.reference_fault.is_some() {
                ErrorCode::ReferenceCorrupt
            } else if self.in_trigger_mode() {
                // A trigger needs the CAD only (a reference adds the colour check).
                ErrorCode::None
            } else {
                ErrorCode::NotEnrolled
            };
        }
        ErrorCode::None
    }

    /// No frame this turn: only the camera state can change.
    fn publish_idle(&mut self) {
        let (camera_ok, code, text) = self.camera_status();
        let status = {
            let mut s = self.snapshot.lock().unwrap_or_else(|p| p.into_inner());
            let any_frame_yet = self.last_frame_at.is_some();
            if let Some(next) = publish::idle_snapshot(&s, camera_ok, code, any_frame_yet) {
                *s = next;
                publish_everywhere(&self.plc, self.order, &mut self.mqtt, &s);
            }
            if text.is_empty() {
                status_line(&s)
            } else {
                text
            }
        };
        self.notifier.status(&status);
    }

    /// What the worker knows about `frame` besides the pipeline's step (the rate, the frames
    /// it never saw, the camera), updated for this frame.
    pub(super) fn frame_facts(&mut self, frame: &RgbdFrame) -> publish::FrameFacts {
        let now = self.clock.now();
        if let Some(t) = self.last_frame_at {
            let dt = now.saturating_sub(t).as_secs_f64().max(1e-6);
            self.rate = if self.rate == 0.0 {
                1.0 / dt
            } else {
                0.9 * self.rate + 0.1 / dt
            };
        }
        self.last_frame_at = Some(now);
        let (camera_ok, camera_code, _) = self.camera_status();
        // Camera frames the pipeline never saw: a gap in the sequence (a source that was
        // reopened starts its sequence again, which is no gap).
        let gap = match self.last_seq {
            Some(last) if frame.seq > last => frame.seq - last - 1,
            _ => 0,
        };
        self.last_seq = Some(frame.seq);
        publish::FrameFacts {
            seq: frame.seq,
            stamp: frame.stamp,
            now: self.clock.now(),
            dropped: gap,
            enrolled: self.pipeline.enrolled(),
            camera_ok,
            error: camera_code.unwrap_or_else(|| self.pipeline_error()),
            rate_fps: self.rate,
        }
    }

    /// The pick (registers 140–169) for the snapshot's pose, in the robot's frame.
    pub(super) fn with_pick(&self, s: &mut Snapshot) {
        let pose_bo = s
            .robot
            .zip(s.pose)
            .and_then(|(r, p)| r.pose_of(&p, s.flange.as_ref()));
        s.pick = match (&self.pick, pose_bo) {
            (Some(pick), Some(pose_bo)) => crate::robot::pick::choose(
                pick,
                &self.pipeline.model().symmetry.transforms,
                &pose_bo,
            ),
            _ => None,
        };
    }

    fn publish_step(&mut self, frame: &RgbdFrame, step: &Step) {
        let phase = step.phase;
        if self.last_phase != Some(phase) {
            tracing::info!("frame {}: state {:?}", frame.seq, phase);
            self.last_phase = Some(phase);
        }
        let facts = self.frame_facts(frame);
        let line = {
            let mut s = self.snapshot.lock().unwrap_or_else(|p| p.into_inner());
            *s = publish::snapshot_of(&s, step, &facts);
            self.with_pick(&mut s);
            publish_everywhere(&self.plc, self.order, &mut self.mqtt, &s);
            (status_line(&s), s.latency_ms)
        };
        let (line, latency_ms) = line;
        self.metrics.count_step(step, facts.dropped, latency_ms);
        if let Some(web) = &self.web {
            web.record(crate::web::Sample {
                at: facts.now,
                confidence: step.pose.map(|(_, c)| c as f32),
                latency_ms,
            });
        }
        self.offer_view(
            frame,
            step.pose.map(|(p, _)| p),
            step.mask.as_ref().or(step.segmenter_mask.as_ref()),
        );
        self.notifier.frame_processed(&line);
    }
}

/// Publishes a changed result to the PLC's register image and, with `[mqtt]`, to the broker
/// (every path that changes what a result says goes through here).
pub(super) fn publish_everywhere(
    plc: &PlcState,
    order: WordOrder,
    mqtt: &mut Option<crate::mqtt::Publisher>,
    s: &Snapshot,
) {
    plc.publish(InputImage::encode(s, order));
    if let Some(m) = mqtt {
        m.publish(s);
    }
}

/// The STATUS line systemd shows.
pub(super) fn status_line(s: &Snapshot) -> String {
    let state = match s.state {
        State::Starting => "starting",
        State::WaitingForEnrollment => "waiting for enrollment (click)",
        State::Searching => "searching for the part",
        State::Registering => "registering",
        State::Tracking => "tracking",
        State::LostShort => "lost, re-acquiring",
        State::LostMemory => "lost, searching with the stored reference",
        State::Fault => "fault",
        State::Trigger => "trigger mode",
    };
    format!(
        "{state}; pose {}; {:.1} fps; {} results; {} frames dropped; error {}",
        if s.status.pose_valid {
            "valid"
        } else {
            "not valid"
        },
        s.rate_fps,
        s.result_seq,
        s.frames_dropped,
        s.error_code as u16
    )
}
