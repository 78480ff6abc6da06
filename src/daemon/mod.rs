//! The daemon, `superpose run` (DESIGN.md sections 1, 3, 5 and 8).
//!
//! Threads: capture ([`capture`]: camera → [`slot::LatestSlot`], old frames dropped) → the
//! pipeline worker (`worker.rs`: one frame at a time through the
//! [`Pipeline`](crate::pipeline::Pipeline), PLC commands executed between frames) → the latest
//! result ([`publish`]), encoded once into the register image the Modbus server
//! ([`crate::plc::server`], on a tokio runtime) serves → the systemd notifier ([`notify`]). A
//! heartbeat thread (`heartbeat.rs`) advances register 0 each second while the worker is
//! alive. SIGTERM or SIGINT (or the caller's token) stops everything; the process then exits
//! with 0. The parts are built by [`crate::assemble`].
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
mod heartbeat;
pub mod inbox;
pub mod metrics;
pub mod notify;
pub mod priority;
pub mod publish;
mod recipe;
pub mod slot;
pub mod snapshot;
mod trigger;
mod worker;

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use thiserror::Error;
use tokio_util::sync::CancellationToken;

use crate::camera::{Clock, SystemClock};
use crate::config::Config;
use crate::frame::RgbdFrame;
use crate::pipeline::Request;
use crate::plc::registers::{InputImage, Snapshot, Status};
use crate::plc::server::{PlcState, serve};
use crate::state::{Reference, ReferenceStore, StateError};
use capture::{CameraHealth, SourceFactory};
use heartbeat::{Liveness, heartbeat};
use notify::Notifier;
use slot::LatestSlot;
use worker::Worker;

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
    /// Overrides `[web] listen` (`--web`).
    pub web: Option<SocketAddr>,
    /// Told the bound web address once it listens (tests bind port 0).
    pub web_bound: Option<std::sync::mpsc::Sender<SocketAddr>>,
    /// Told the bound OPC UA address once it serves (tests bind port 0).
    pub opcua_bound: Option<std::sync::mpsc::Sender<SocketAddr>>,
}

/// The robot's frame: the config's camera pose, or else the hand-eye calibration the PLC saved
/// in the state folder (with its status for registers 170–175).
fn robot_frame(
    config: &Config,
) -> (
    Option<crate::robot::RobotFrame>,
    crate::plc::registers::HandEyeStatus,
) {
    let mut status = crate::plc::registers::HandEyeStatus::default();
    let Some(mut robot) = config.robot else {
        return (None, status);
    };
    if robot.camera.is_none() {
        match crate::robot::handeye::load(&config.state_dir) {
            Ok(Some(camera)) if camera.mount() == robot.mount => {
                tracing::info!(
                    "robot: the camera's pose from the saved hand-eye calibration in {}",
                    config.state_dir.display()
                );
                robot.camera = Some(camera);
                status.state = 2;
            }
            Ok(Some(camera)) => tracing::warn!(
                "robot: the saved hand-eye calibration in {} is {}, [robot] mount is {}: ignored (the robot block stays 0 until the PLC calibrates)",
                config.state_dir.display(),
                camera.mount().name(),
                robot.mount.name()
            ),
            Ok(None) => tracing::warn!(
                "robot: no camera pose in [robot] and no saved hand-eye calibration: the robot block stays 0 until the PLC calibrates (commands 5-7)"
            ),
            Err(e) => tracing::warn!("robot: saved hand-eye calibration ignored: {e}"),
        }
    }
    (Some(robot), status)
}

/// Runs the daemon until SIGTERM, SIGINT or `opts.stop`.
pub fn run(config: &Config, mut opts: RunOptions) -> Result<(), DaemonError> {
    let clock: Arc<dyn Clock> = opts
        .clock
        .take()
        .unwrap_or_else(|| Arc::new(SystemClock::new()));
    // Every recipe's pipeline is built now: a switch reloads nothing.
    let mut recipes = Vec::new();
    for part in &config.parts {
        let (pipeline, fault) = with_reference(part, crate::assemble::pipeline_of(config, part)?)?;
        recipes.push(recipe::Parked {
            name: part.name.clone(),
            pipeline: Some(pipeline),
            enroll_point: part.enroll.point,
            pick: part.pick.clone(),
            reference_fault: fault,
        });
    }
    // The first is in use: the worker holds its pipeline, click, grasps and fault.
    let first = &mut recipes[0];
    let mut pipeline = first.pipeline.take().expect("built above");
    // Its part's index and its reference's features made before the operator's click or the
    // PLC's first trigger, without holding up the start (a parked recipe's when it is
    // switched to: its index is 10-30 MB).
    pipeline.prepare_in_background();
    let (reference_fault, enroll_point, pick) = (
        first.reference_fault.take(),
        first.enroll_point,
        first.pick.take(),
    );
    let source = match opts.source.take() {
        Some(s) => s,
        None => crate::assemble::source(config, clock.clone())?,
    };
    let listen = opts.listen.unwrap_or(config.modbus.listen);
    let stop_token = opts.stop.take().unwrap_or_default();
    let stop = Arc::new(AtomicBool::new(false));
    let slot: Arc<LatestSlot<RgbdFrame>> = Arc::new(LatestSlot::new());
    let health = Arc::new(Mutex::new(CameraHealth::default()));
    let order = config.modbus.word_order;
    let (robot, handeye) = robot_frame(config);
    let snapshot = Arc::new(Mutex::new(Snapshot {
        status: Status {
            models_loaded: true,
            ..Status::default()
        },
        robot,
        handeye,
        trigger: crate::plc::registers::TriggerStatus {
            mode: config.trigger.mode == crate::config::Mode::Trigger,
            ..Default::default()
        },
        ..Snapshot::default()
    }));
    let plc = Arc::new(PlcState::new(InputImage::encode(
        &snapshot.lock().unwrap_or_else(|p| p.into_inner()),
        order,
    )));
    let alive = Arc::new(Liveness::default());

    let realtime = config.modbus.realtime_priority;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .thread_name("modbus")
        .on_thread_start(move || {
            if realtime == 0 {
                return;
            }
            match priority::make_this_thread_realtime(realtime) {
                Ok(()) => tracing::debug!("modbus: server thread at real-time priority {realtime}"),
                Err(e) => tracing::warn!(
                    "modbus: [modbus] realtime_priority = {realtime} refused ({e}); the server runs at normal priority (give the service LimitRTPRIO={realtime}, or set 0)"
                ),
            }
        })
        .build()
        .map_err(|e| DaemonError::Runtime(format!("tokio runtime: {e}")))?;
    let listener = runtime
        .block_on(tokio::net::TcpListener::bind(listen))
        .map_err(|e| DaemonError::Runtime(format!("modbus: cannot listen on {listen}: {e}")))?;
    let bound = listener
        .local_addr()
        .map_err(|e| DaemonError::Runtime(format!("modbus: {e}")))?;
    tracing::info!(
        "modbus: serving on {bound} (unit id {})",
        config.modbus.server.unit_id
    );
    if let Some(tx) = opts.bound.take() {
        let _ = tx.send(bound);
    }

    let (mqtt, mqtt_thread) = match &config.mqtt {
        Some(m) => {
            let (publisher, thread) = crate::mqtt::start(m, stop.clone())
                .map_err(|e| DaemonError::Runtime(format!("mqtt thread: {e}")))?;
            tracing::info!(
                "mqtt: publishing to {}:{} as {}/{} (qos {}, queue {})",
                m.host,
                m.port,
                m.topic_prefix,
                m.cell_id,
                m.qos,
                m.queue
            );
            (Some(publisher), Some(thread))
        }
        None => (None, None),
    };
    let metrics = Arc::new(metrics::Metrics::default());
    let mut inboxes = Vec::new();
    let web_listen = opts.web.or(config.web.listen);
    let web = web_listen.map(|_| Arc::new(crate::web::WebShared::default()));
    inboxes.extend(web.as_ref().map(|w| w.commands.clone()));
    let web_thread = match (web_listen, &web) {
        (Some(addr), Some(shared)) => {
            let (listener, bound) = bind("web", addr)?;
            tracing::info!("web: the operator's page on http://{bound}/ (metrics on /metrics)");
            if let Some(tx) = opts.web_bound.take() {
                let _ = tx.send(bound);
            }
            let sources = crate::web::Sources {
                shared: shared.clone(),
                snapshot: snapshot.clone(),
                health: health.clone(),
                plc: plc.clone(),
                clock: clock.clone(),
                write_allow: Arc::new(config.modbus.server.write_allow.clone()),
                metrics: metrics.clone(),
                mqtt: mqtt.as_ref().map(|m| m.counters.clone()),
            };
            let (max, stop) = (config.web.max_clients, stop_token.clone());
            Some(spawn("web", move || {
                priority::lower_this_thread(priority::WEB_NICE);
                serve_web(listener, max, sources, stop)
            })?)
        }
        _ => None,
    };
    let opcua_thread = match &config.opcua {
        Some(o) => {
            let commands = Arc::new(inbox::Inbox::default());
            inboxes.push(commands.clone());
            let sources = crate::opcua::Sources {
                snapshot: snapshot.clone(),
                health: health.clone(),
                metrics: metrics.clone(),
                commands,
                cell: o.application_name.clone(),
                recipes: Arc::new(config.parts.iter().map(|p| p.name.clone()).collect()),
            };
            Some(start_opcua(
                o,
                sources,
                stop_token.clone(),
                opts.opcua_bound.take(),
            )?)
        }
        None => None,
    };

    let capture_thread = {
        let (slot, health, stop, clock) =
            (slot.clone(), health.clone(), stop.clone(), clock.clone());
        spawn("capture", move || {
            priority::lower_this_thread(priority::CAPTURE_NICE);
            capture::run(source, slot, health, stop, clock)
        })?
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
            enroll_point,
            last_enroll_try: None,
            reference_fault,
            command_fault: None,
            last_frame_at: None,
            rate: 0.0,
            last_phase: None,
            last_seq: None,
            pick,
            stations: Vec::new(),
            calibration: None,
            state_dir: config.state_dir.clone(),
            mode: config.trigger.mode,
            max_instances: config.trigger.max_instances,
            prefer: config.trigger.prefer,
            trigger: Default::default(),
            trigger_fresh: false,
            recipes,
            recipe: 0,
            reregister_pending: false,
            last_frame: None,
            snapshots: config.snapshots,
            web,
            inboxes,
            command_from: None,
            metrics,
            mqtt,
        };
        let stop = stop.clone();
        spawn("pipeline", move || {
            priority::lower_this_thread(priority::PIPELINE_NICE);
            worker.run(&stop)
        })?
    };
    let heartbeat_thread = {
        let (snapshot, plc, alive, stop, clock) = (
            snapshot.clone(),
            plc.clone(),
            alive.clone(),
            stop.clone(),
            clock.clone(),
        );
        spawn("heartbeat", move || {
            heartbeat(&snapshot, &plc, order, &alive, &stop, clock.as_ref())
        })?
    };

    let settings = config.modbus.server.clone();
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
    let mut threads = vec![
        ("pipeline", worker_thread),
        ("capture", capture_thread),
        ("heartbeat", heartbeat_thread),
    ];
    threads.extend(web_thread.map(|t| ("web", t)));
    threads.extend(mqtt_thread.map(|t| ("mqtt", t)));
    threads.extend(opcua_thread.map(|t| ("opcua", t)));
    join_all(threads)?;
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

/// The stored reference, if there is a good one; else the config's `[enroll] reference`
/// image. A corrupt or foreign store is reported (the returned fault, register 3) and
/// ignored.
fn with_reference(
    part: &crate::config::PartConfig,
    mut pipeline: crate::pipeline::Pipeline,
) -> Result<(crate::pipeline::Pipeline, Option<String>), DaemonError> {
    let store = ReferenceStore::new(&part.state_dir);
    let mut fault = None;
    match store.load() {
        Ok(r) => {
            tracing::info!("stored reference loaded from {}", store.dir().display());
            return Ok((pipeline.with_reference(r), None));
        }
        Err(e) => {
            if let StateError::Corrupt { .. } = e {
                tracing::warn!("{e}");
                fault = Some(e.to_string());
            } else {
                tracing::info!("{e}");
            }
        }
    }
    if let Some(p) = &part.enroll.reference {
        let r =
            Reference::from_segmented_image(p).map_err(|e| DaemonError::Input(e.to_string()))?;
        tracing::info!("reference image {} ({} px)", p.display(), r.mask().count());
        pipeline = pipeline.with_reference(r);
    }
    Ok((pipeline, fault))
}

/// The web server's thread: its own single-threaded runtime (the Modbus server's real-time
/// thread never runs a web request), until `stop`.
fn serve_web(
    listener: std::net::TcpListener,
    max_clients: usize,
    sources: crate::web::Sources,
    stop: CancellationToken,
) {
    // Pictures are encoded on at most two blocking threads (they inherit this thread's nice).
    let runtime = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .max_blocking_threads(2)
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            tracing::error!("web: no runtime: {e}; the page is off");
            return;
        }
    };
    let served = runtime.block_on(async move {
        let listener = tokio::net::TcpListener::from_std(listener)?;
        let bounded = crate::web::Bounded::new(listener, max_clients);
        crate::web::serve(bounded, sources, async move { stop.cancelled().await }).await
    });
    if let Err(e) = served {
        tracing::error!("web: the server stopped: {e}; the page is off");
    }
    runtime.shutdown_timeout(Duration::from_millis(200));
}

/// Binds `[opcua] listen` and starts the OPC UA server on its own thread (below the
/// pipeline's priority); returns once the address space is built, or with why not.
fn start_opcua(
    config: &crate::config::OpcuaConfig,
    sources: crate::opcua::Sources,
    stop: CancellationToken,
    bound_tx: Option<std::sync::mpsc::Sender<SocketAddr>>,
) -> Result<std::thread::JoinHandle<()>, DaemonError> {
    let (listener, bound) = bind("opcua", config.listen)?;
    let (tx, rx) = std::sync::mpsc::channel();
    let settings = config.clone();
    let thread = spawn("opcua", move || {
        priority::lower_this_thread(priority::OPCUA_NICE);
        crate::opcua::run(&settings, listener, sources, stop, tx)
    })?;
    match rx.recv() {
        Ok(Ok(url)) => {
            tracing::info!(
                "opcua: serving {url} (listening on {bound}): Basic256Sha256 and Aes128-Sha256-RsaOaep{}; client certificates {}; {} user(s) may call methods, anonymous reads",
                if config.allow_none {
                    ", and None (allow_none)"
                } else {
                    ""
                },
                if config.trust_client_certs {
                    "all trusted (trust_client_certs)".to_string()
                } else {
                    format!("from {}", config.pki_dir.join("trusted").display())
                },
                config.users.len()
            );
            if let Some(tx) = bound_tx {
                let _ = tx.send(bound);
            }
            Ok(thread)
        }
        Ok(Err(e)) => Err(DaemonError::Runtime(format!("opcua: {e}"))),
        Err(_) => Err(DaemonError::Runtime(
            "opcua: the server thread ended".into(),
        )),
    }
}

/// A non-blocking listener on `addr` for a server's own runtime, and the address it got
/// (port 0: a free one); `what` names the server in the error.
fn bind(what: &str, addr: SocketAddr) -> Result<(std::net::TcpListener, SocketAddr), DaemonError> {
    let listener = std::net::TcpListener::bind(addr)
        .and_then(|l| l.set_nonblocking(true).map(|()| l))
        .map_err(|e| DaemonError::Runtime(format!("{what}: cannot listen on {addr}: {e}")))?;
    let bound = listener
        .local_addr()
        .map_err(|e| DaemonError::Runtime(format!("{what}: {e}")))?;
    Ok((listener, bound))
}

/// A named thread.
fn spawn<T: Send + 'static>(
    name: &str,
    f: impl FnOnce() -> T + Send + 'static,
) -> Result<std::thread::JoinHandle<T>, DaemonError> {
    std::thread::Builder::new()
        .name(name.into())
        .spawn(f)
        .map_err(|e| DaemonError::Runtime(format!("{name} thread: {e}")))
}

/// Joins the threads at shutdown. The capture thread may sit in a blocking read of a stalled
/// camera: every thread gets a moment, then is left (the process exits and takes it along).
fn join_all(threads: Vec<(&str, std::thread::JoinHandle<()>)>) -> Result<(), DaemonError> {
    let deadline = Instant::now() + Duration::from_millis(1200);
    for (name, t) in threads {
        while !t.is_finished() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(10));
        }
        if !t.is_finished() {
            tracing::warn!("{name} thread still busy at shutdown; leaving it");
        } else if t.join().is_err() {
            return Err(DaemonError::Runtime(format!("the {name} thread panicked")));
        }
    }
    Ok(())
}

/// `superpose enroll`: takes frame `frame_index` of the config's camera (the first when
/// `None`), segments `part` at `point` (or its `[enroll] point`), registers it and stores the
/// reference in its state folder (atomically). Returns the pose's confidence.
pub fn enroll(
    config: &Config,
    part: &crate::config::PartConfig,
    point: Option<(f64, f64)>,
    frame_index: Option<u64>,
) -> Result<f64, DaemonError> {
    let (x, y) = point.or(part.enroll.point).ok_or_else(|| {
        DaemonError::Input(format!(
            "{}: no click: give --point X,Y or set [enroll] point",
            config.file.display()
        ))
    })?;
    let mut pipeline = crate::assemble::pipeline_of(config, part)?;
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
