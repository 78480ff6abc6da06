//! The daemon, `superpose run` (DESIGN.md sections 1, 3, 5 and 8).
//!
//! Threads: capture ([`capture`]: camera → [`slot::LatestSlot`], old frames dropped) → the pipeline worker (one frame at a time through the [`Pipeline`], PLC commands
//! executed between frames) → the latest result, encoded once into the register image the
//! Modbus server ([`crate::plc::server`], on a tokio runtime) serves → the systemd notifier
//! ([`notify`]). A heartbeat thread advances register 0 each second while the worker loop is
//! alive. SIGTERM or SIGINT (or the caller's token) stops everything; the process then exits
//! with 0.
//!
//! Every time the daemon judges (heartbeat, camera staleness, how long a fault is shown, the
//! click retry, the rate) is read from one [`Clock`]: the system's in production, a
//! [`crate::camera::ManualClock`] in tests, so no outcome depends on the machine's speed. The
//! worker counts the frames it processed and the camera frames it never saw (gaps in the
//! frame sequence: overwritten in the slot while the pipeline was busy, or lost by the camera),
//! registers 35–38.
//!
//! Start-up order: the config is already checked; the mesh is loaded and prepared (a failure
//! is an input error, exit 2: no half-working daemon); the stored reference is loaded (corrupt
//! or foreign: reported in the log and in register 3, then ignored); without one, the config's
//! `[enroll] reference` image or `[enroll] point` click is used (the click is retried every
//! second until it enrolls the part); the Modbus port is bound; then frames flow.

pub mod capture;
pub mod notify;
pub mod priority;
pub mod publish;
pub mod slot;

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use thiserror::Error;
use tokio_util::sync::CancellationToken;

use crate::camera::{Clock, SystemClock};
use crate::config::Config;
use crate::frame::RgbdFrame;
use crate::pipeline::{Phase, Pipeline, Request, Step};
use crate::plc::registers::{
    Command, CommandResult, ErrorCode, InputImage, Snapshot, State, Status, WordOrder,
};
use crate::plc::server::{PlcState, ServerSettings, serve};
use crate::state::{Reference, ReferenceStore, StateError};
use capture::{CameraFault, CameraHealth, SourceFactory};
use notify::Notifier;
use slot::LatestSlot;

/// Why the daemon did not start or stopped with an error; [`DaemonError::exit_code`] is
/// what the process exits with.
#[derive(Debug, Error)]
pub enum DaemonError {
    /// The parts cannot be built from the config: mesh, models, camera settings (exit 2).
    #[error(transparent)]
    Assemble(#[from] crate::assemble::AssembleError),
    /// Bad input: a reference image, an enroll point outside the image (exit 2).
    #[error("{0}")]
    Input(String),
    /// A runtime failure: the port cannot be bound, a thread died (exit 1).
    #[error("{0}")]
    Runtime(String),
}

impl DaemonError {
    /// 2 for bad input (the config and what it names), 1 for a runtime failure (DESIGN.md 3).
    pub fn exit_code(&self) -> i32 {
        match self {
            DaemonError::Assemble(_) | DaemonError::Input(_) => 2,
            DaemonError::Runtime(_) => 1,
        }
    }
}

/// How to run, beyond the config.
#[derive(Default)]
pub struct RunOptions {
    /// Overrides `[modbus] listen` (`--listen`).
    pub listen: Option<SocketAddr>,
    /// A camera to use instead of the config's (tests: the hw_sim live source).
    pub source: Option<SourceFactory>,
    /// Stops the daemon when cancelled (besides SIGTERM and SIGINT).
    pub stop: Option<CancellationToken>,
    /// Told the bound Modbus address once it listens (tests bind port 0).
    pub bound: Option<std::sync::mpsc::Sender<SocketAddr>>,
    /// Where time comes from (the system clock when `None`; tests: a manual clock).
    pub clock: Option<Arc<dyn Clock>>,
}

/// How long a transient fault (a corrupt frame, a resolution change, a failed command) stays
/// in the error register after it happened.
const FAULT_HOLD: Duration = Duration::from_secs(2);

/// Runs the daemon until SIGTERM, SIGINT or `opts.stop`.
pub fn run(config: &Config, mut opts: RunOptions) -> Result<(), DaemonError> {
    let clock: Arc<dyn Clock> = opts
        .clock
        .take()
        .unwrap_or_else(|| Arc::new(SystemClock::new()));
    let store = ReferenceStore::new(&config.state_dir);
    let mut pipeline = crate::assemble::pipeline(config)?;
    let mut reference_fault = None;
    match store.load() {
        Ok(r) => {
            tracing::info!("stored reference loaded from {}", store.dir().display());
            pipeline = pipeline.with_reference(r);
        }
        Err(e) => {
            if let StateError::Corrupt { .. } = e {
                tracing::warn!("{e}");
                reference_fault = Some(e.to_string());
            } else {
                tracing::info!("{e}");
            }
            if let Some(p) = &config.enroll_reference {
                let r = Reference::from_segmented_image(p)
                    .map_err(|e| DaemonError::Input(e.to_string()))?;
                tracing::info!("reference image {} ({} px)", p.display(), r.mask.count());
                pipeline = pipeline.with_reference(r);
            }
        }
    }
    let source = match opts.source.take() {
        Some(s) => s,
        None => crate::assemble::source(config, clock.clone())?,
    };
    let listen = opts.listen.unwrap_or(config.listen);
    let stop_token = opts.stop.take().unwrap_or_default();
    let stop = Arc::new(AtomicBool::new(false));
    let slot: Arc<LatestSlot<RgbdFrame>> = Arc::new(LatestSlot::new());
    let health = Arc::new(Mutex::new(CameraHealth::default()));
    let order = config.word_order;
    let snapshot = Arc::new(Mutex::new(Snapshot {
        status: Status {
            models_loaded: true,
            ..Status::default()
        },
        ..Snapshot::default()
    }));
    let plc = Arc::new(PlcState::new(InputImage::encode(
        &snapshot.lock().unwrap_or_else(|p| p.into_inner()),
        order,
    )));
    let alive = Arc::new(Liveness::default());

    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .thread_name("modbus")
        .build()
        .map_err(|e| DaemonError::Runtime(format!("tokio runtime: {e}")))?;
    let listener = runtime
        .block_on(tokio::net::TcpListener::bind(listen))
        .map_err(|e| DaemonError::Runtime(format!("modbus: cannot listen on {listen}: {e}")))?;
    let bound = listener
        .local_addr()
        .map_err(|e| DaemonError::Runtime(format!("modbus: {e}")))?;
    tracing::info!("modbus: serving on {bound} (unit id {})", config.unit_id);
    if let Some(tx) = opts.bound.take() {
        let _ = tx.send(bound);
    }

    let capture_thread = {
        let (slot, health, stop, clock) =
            (slot.clone(), health.clone(), stop.clone(), clock.clone());
        std::thread::Builder::new()
            .name("capture".into())
            .spawn(move || {
                priority::lower_this_thread(priority::CAPTURE_NICE);
                capture::run(source, slot, health, stop, clock)
            })
            .map_err(|e| DaemonError::Runtime(format!("capture thread: {e}")))?
    };
    let worker_thread = {
        let mut worker = Worker {
            pipeline,
            slot: slot.clone(),
            health: health.clone(),
            snapshot: snapshot.clone(),
            plc: plc.clone(),
            order,
            stale: config.camera.stale,
            clock: clock.clone(),
            alive: alive.clone(),
            notifier: Notifier::from_env(),
            enroll_point: config.enroll_point,
            last_enroll_try: None,
            reference_fault,
            command_fault: None,
            last_frame_at: None,
            rate: 0.0,
            last_phase: None,
            last_seq: None,
        };
        let stop = stop.clone();
        std::thread::Builder::new()
            .name("pipeline".into())
            .spawn(move || {
                priority::lower_this_thread(priority::PIPELINE_NICE);
                worker.run(&stop)
            })
            .map_err(|e| DaemonError::Runtime(format!("pipeline thread: {e}")))?
    };
    let heartbeat_thread = {
        let (snapshot, plc, alive, stop, clock) = (
            snapshot.clone(),
            plc.clone(),
            alive.clone(),
            stop.clone(),
            clock.clone(),
        );
        std::thread::Builder::new()
            .name("heartbeat".into())
            .spawn(move || heartbeat(&snapshot, &plc, order, &alive, &stop, clock.as_ref()))
            .map_err(|e| DaemonError::Runtime(format!("heartbeat thread: {e}")))?
    };

    let settings = ServerSettings {
        write_allow: config.write_allow.clone(),
        max_clients: config.max_clients,
        idle_timeout: config.idle_timeout,
        unit_id: config.unit_id,
    };
    let server_stop = stop_token.clone();
    let served = runtime.block_on(async move {
        let server = tokio::spawn(serve(listener, plc, settings, async move {
            server_stop.cancelled().await
        }));
        wait_for_stop(&stop_token).await;
        stop_token.cancel();
        server.await
    });
    stop.store(true, Ordering::Relaxed);
    slot.close();
    // The capture thread may sit in a blocking read of a stalled camera: give every thread a
    // moment, then leave (the process exits and takes them along).
    let deadline = Instant::now() + Duration::from_millis(1200);
    for (name, t) in [
        ("pipeline", worker_thread),
        ("capture", capture_thread),
        ("heartbeat", heartbeat_thread),
    ] {
        while !t.is_finished() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(10));
        }
        if t.is_finished() {
            if t.join().is_err() {
                return Err(DaemonError::Runtime(format!("the {name} thread panicked")));
            }
        } else {
            tracing::warn!("{name} thread still busy at shutdown; leaving it");
        }
    }
    runtime.shutdown_timeout(Duration::from_millis(300));
    match served {
        Ok(Ok(())) => {
            tracing::info!("stopped");
            Ok(())
        }
        Ok(Err(e)) => Err(DaemonError::Runtime(format!("modbus server: {e}"))),
        Err(e) => Err(DaemonError::Runtime(format!("modbus server: {e}"))),
    }
}

/// `superpose enroll`: takes frame `frame_index` of the config's camera (the first when
/// `None`), segments the part at `point` (or `[enroll] point`), registers it and stores the
/// reference in the state directory (atomically). Returns the pose's confidence.
pub fn enroll(
    config: &Config,
    point: Option<(f64, f64)>,
    frame_index: Option<u64>,
) -> Result<f64, DaemonError> {
    let (x, y) = point.or(config.enroll_point).ok_or_else(|| {
        DaemonError::Input(format!(
            "{}: no click: give --point X,Y or set [enroll] point",
            config.file.display()
        ))
    })?;
    let mut pipeline = crate::assemble::pipeline(config)?;
    let clock: Arc<dyn Clock> = Arc::new(SystemClock::new());
    let mut open = crate::assemble::source(config, clock)?;
    let mut source = open().map_err(|e| DaemonError::Runtime(e.to_string()))?;
    let skip = frame_index.unwrap_or(0);
    let mut frame = None;
    for _ in 0..=skip {
        frame = Some(
            source
                .next_frame()
                .map_err(|e| DaemonError::Runtime(e.to_string()))?,
        );
    }
    let frame = frame.expect("at least one frame was read");
    if !frame.intrinsics.contains(x, y) {
        return Err(DaemonError::Input(format!(
            "enroll point ({x}, {y}) is outside the {}×{} image",
            frame.intrinsics.width, frame.intrinsics.height
        )));
    }
    let step = pipeline.process(&frame, Some(Request::Enroll { x, y }), None);
    match (step.request, step.pose) {
        (Some(Ok(())), Some((_, score))) => Ok(score),
        (Some(Err(e)), _) => Err(DaemonError::Runtime(format!("frame {}: {e}", frame.seq))),
        _ => Err(DaemonError::Runtime("enrollment produced no pose".into())),
    }
}

async fn wait_for_stop(token: &CancellationToken) {
    use tokio::signal::unix::{SignalKind, signal};
    let (Ok(mut term), Ok(mut int)) = (
        signal(SignalKind::terminate()),
        signal(SignalKind::interrupt()),
    ) else {
        tracing::warn!("cannot install signal handlers; stop with the token only");
        token.cancelled().await;
        return;
    };
    tokio::select! {
        _ = term.recv() => tracing::info!("SIGTERM: stopping"),
        _ = int.recv() => tracing::info!("SIGINT: stopping"),
        _ = token.cancelled() => tracing::info!("stop requested"),
    }
}

/// A step longer than this (of the daemon clock) counts as a stuck pipeline: the heartbeat
/// stops until it ends.
const STUCK: Duration = Duration::from_secs(5);

/// Whether the worker is alive: its loop turns (at least every 100 ms while idle), or it is
/// inside a step that began less than [`STUCK`] ago (a registration may take over a second
/// on a loaded machine; that is work, not a hang).
#[derive(Debug, Default)]
struct Liveness {
    turns: AtomicU64,
    /// Clock time in ms + 1 when the running step began; 0 between steps.
    step_since: AtomicU64,
}

impl Liveness {
    fn turn(&self) {
        self.turns.fetch_add(1, Ordering::Relaxed);
    }

    fn begin_step(&self, now: Duration) {
        self.step_since
            .store(now.as_millis() as u64 + 1, Ordering::Relaxed);
    }

    fn end_step(&self) {
        self.step_since.store(0, Ordering::Relaxed);
    }

    /// Whether the worker made progress since `*seen` turns (updated), or works on a step
    /// that is not stuck at `now`.
    fn alive(&self, seen: &mut u64, now: Duration) -> bool {
        let turns = self.turns.load(Ordering::Relaxed);
        let since = self.step_since.load(Ordering::Relaxed);
        let turned = turns != *seen;
        *seen = turns;
        turned || (since != 0 && now.saturating_sub(Duration::from_millis(since - 1)) < STUCK)
    }
}

/// Advances register 0 once a second of `clock` while the worker is alive ([`Liveness`];
/// checked every 50 ms of real time; a clock that jumps ahead gives one beat, not a burst).
fn heartbeat(
    snapshot: &Mutex<Snapshot>,
    plc: &PlcState,
    order: WordOrder,
    alive: &Liveness,
    stop: &AtomicBool,
    clock: &dyn Clock,
) {
    const BEAT: Duration = Duration::from_secs(1);
    let mut seen = alive.turns.load(Ordering::Relaxed);
    let mut next = clock.now() + BEAT;
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(50));
        let now = clock.now();
        if now < next {
            continue;
        }
        next = (next + BEAT).max(now);
        if !alive.alive(&mut seen, now) {
            // The worker is stuck: no heartbeat.
            continue;
        }
        let mut s = snapshot.lock().unwrap_or_else(|p| p.into_inner());
        s.heartbeat = s.heartbeat.wrapping_add(1);
        plc.publish(InputImage::encode(&s, order));
    }
}

struct Worker {
    pipeline: Pipeline,
    slot: Arc<LatestSlot<RgbdFrame>>,
    health: Arc<Mutex<CameraHealth>>,
    snapshot: Arc<Mutex<Snapshot>>,
    plc: Arc<PlcState>,
    order: WordOrder,
    stale: Duration,
    clock: Arc<dyn Clock>,
    alive: Arc<Liveness>,
    notifier: Notifier,
    enroll_point: Option<(f64, f64)>,
    /// When the config's click was last tried (daemon clock).
    last_enroll_try: Option<Duration>,
    reference_fault: Option<String>,
    /// A failed command's error code and when it failed (daemon clock).
    command_fault: Option<(ErrorCode, Duration)>,
    /// When the last frame was processed (daemon clock).
    last_frame_at: Option<Duration>,
    rate: f64,
    last_phase: Option<Phase>,
    /// Sequence number of the last frame processed.
    last_seq: Option<u64>,
}

impl Worker {
    fn run(&mut self, stop: &AtomicBool) {
        self.work(stop);
        self.notifier.stopping();
    }

    fn work(&mut self, stop: &AtomicBool) {
        while !stop.load(Ordering::Relaxed) {
            self.alive.turn();
            let frame = self.slot.take(Duration::from_millis(100));
            let Some(frame) = frame else {
                self.publish_idle();
                continue;
            };
            let (request, command) = self.next_request(&frame);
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
            self.publish_step(&frame, &step);
        }
    }

    /// The PLC's pending command, or the config's click while waiting for enrollment.
    fn next_request(&mut self, frame: &RgbdFrame) -> (Option<Request>, Option<Command>) {
        let cmd = self.plc.with_commands(|c| c.take_pending());
        if let Some(cmd) = cmd {
            tracing::info!("modbus command {cmd:?}");
            let request = match cmd {
                Command::Reregister => Some(Request::Reregister),
                Command::Forget => Some(Request::Forget),
                Command::Acknowledge => None,
                Command::Enroll { x, y } => {
                    if !frame.intrinsics.contains(x as f64, y as f64) {
                        tracing::warn!(
                            "modbus command: enroll point ({x}, {y}) is outside the {}×{} image; rejected",
                            frame.intrinsics.width,
                            frame.intrinsics.height
                        );
                        self.plc
                            .with_commands(|c| c.finish(CommandResult::Rejected));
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
                self.plc.with_commands(|c| c.finish(CommandResult::Ok));
                return (None, None);
            }
            self.set_busy(true);
            return (request, Some(cmd));
        }
        if self.pipeline.phase() == Phase::WaitingForEnrollment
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

    fn set_busy(&self, busy: bool) {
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
        self.plc.with_commands(|c| c.finish(result));
        self.set_busy(false);
    }

    /// Camera-side status: `(camera ok, error code, fault)`.
    fn camera_status(&self) -> (bool, Option<ErrorCode>, String) {
        let now = self.clock.now();
        let since = |t: Duration| now.saturating_sub(t);
        let h = self.health.lock().unwrap_or_else(|p| p.into_inner());
        let stale = !h.waiting_for_consumer && h.last_frame.is_none_or(|t| since(t) > self.stale);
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
                self.plc.publish(InputImage::encode(&s, self.order));
            }
            if text.is_empty() {
                status_line(&s)
            } else {
                text
            }
        };
        self.notifier.status(&status);
    }

    fn publish_step(&mut self, frame: &RgbdFrame, step: &Step) {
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
        let phase = step.phase;
        if self.last_phase != Some(phase) {
            tracing::info!("frame {}: state {:?}", frame.seq, phase);
            self.last_phase = Some(phase);
        }
        // Camera frames the pipeline never saw: a gap in the sequence (a source that was
        // reopened starts its sequence again, which is no gap).
        let gap = match self.last_seq {
            Some(last) if frame.seq > last => frame.seq - last - 1,
            _ => 0,
        };
        self.last_seq = Some(frame.seq);
        let facts = publish::FrameFacts {
            seq: frame.seq,
            stamp: frame.stamp,
            now: self.clock.now(),
            dropped: gap,
            enrolled: self.pipeline.enrolled(),
            camera_ok,
            error: camera_code.unwrap_or_else(|| self.pipeline_error()),
            rate_fps: self.rate,
        };
        let line = {
            let mut s = self.snapshot.lock().unwrap_or_else(|p| p.into_inner());
            *s = publish::snapshot_of(&s, step, &facts);
            self.plc.publish(InputImage::encode(&s, self.order));
            status_line(&s)
        };
        self.notifier.frame_processed(&line);
    }
}

/// The STATUS line systemd shows.
fn status_line(s: &Snapshot) -> String {
    let state = match s.state {
        State::Starting => "starting",
        State::WaitingForEnrollment => "waiting for enrollment (click)",
        State::Searching => "searching for the part",
        State::Registering => "registering",
        State::Tracking => "tracking",
        State::LostShort => "lost, re-acquiring",
        State::LostMemory => "lost, searching with the stored reference",
        State::Fault => "fault",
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alive_while_the_loop_turns_or_a_step_is_young_stuck_otherwise() {
        let l = Liveness::default();
        let mut seen = 0;
        let t = Duration::from_secs;
        assert!(!l.alive(&mut seen, t(1)), "no turn, no step");
        l.turn();
        assert!(l.alive(&mut seen, t(2)));
        assert!(!l.alive(&mut seen, t(3)), "the same turns again");
        l.begin_step(t(3));
        assert!(l.alive(&mut seen, t(4)), "a step of 1 s is work");
        assert!(l.alive(&mut seen, t(7)));
        assert!(!l.alive(&mut seen, t(8)), "a step of 5 s is stuck");
        l.end_step();
        l.turn();
        assert!(l.alive(&mut seen, t(9)));
    }
}
