//! The operator's view (`[web] listen`, `superpose run --web`): a page with the live image and
//! the pose drawn, click-to-enroll, re-register and forget, plots of the last minutes;
//! `/metrics` (Prometheus text) and `/healthz`.
//!
//! The pipeline never waits for a viewer. The worker hands the web server its latest frame
//! and result ([`View`]) only when a picture was asked for since the last one it handed over
//! (one clone of the frame per picture request, none without viewers); the pictures are
//! encoded here, on the web server's own thread (below the pipeline's priority), once per
//! frame however many viewers ask. Connections are bounded (`[web] max_clients`; more wait
//! in the kernel's backlog). Commands take the same path as the PLC's (the worker executes
//! them between frames) and are accepted only from `[modbus] write_allow`; everything else
//! is read-only and the pages hold no secrets.
//!
//! Routes: `GET /` (the page), `/api/status` (JSON: the result, the state, the last web
//! command, the history), `/frame.jpg` (colour with the overlay), `/depth.jpg` (false
//! colour), `/reference.png` (the enrolled part), `POST /api/enroll?x=&y=`,
//! `/api/reregister`, `/api/forget`, `GET /metrics`, `/healthz`.

mod history;
mod listener;

use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::Router;
use axum::extract::{ConnectInfo, Query, State as AxumState};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use serde::{Deserialize, Serialize};

use crate::camera::Clock;
use crate::daemon::capture::CameraHealth;
use crate::daemon::inbox::Inbox;
use crate::daemon::metrics::Metrics;
use crate::frame::RgbdFrame;
use crate::geometry::PoseCo;
use crate::imaging::Mask;
use crate::plc::registers::{Command, Snapshot};
use crate::plc::server::PlcState;
pub use history::{History, Sample, Second};
pub use listener::{Bounded, Peer};

/// The page, compiled into the binary.
const PAGE: &str = include_str!("page.html");

/// How long the history the page plots reaches back.
pub const HISTORY: Duration = Duration::from_secs(300);

/// The shortest time between two encoded pictures (the page asks for 5 a second).
const PICTURE_EVERY: Duration = Duration::from_millis(150);

/// A heartbeat older than this (daemon clock) makes `/healthz` fail.
const HEALTH_STALE: Duration = Duration::from_secs(3);

/// A frame and what the pipeline made of it, for the pictures.
pub struct View {
    /// The frame.
    pub frame: RgbdFrame,
    /// Its verified pose, if it has one.
    pub pose: Option<PoseCo>,
    /// The pose's visible silhouette, or the segmenter's mask without a pose.
    pub mask: Option<Mask>,
    /// Length of the drawn CAD axes, metres (half the part's diameter).
    pub axis_m: f64,
}

/// A view's picture (JPEG), its frame's sequence number and when it was encoded.
struct Encoded {
    seq: u64,
    at: std::time::Instant,
    jpeg: Arc<Vec<u8>>,
}

/// What the worker and the web server share.
pub struct WebShared {
    view: Mutex<Option<Arc<View>>>,
    /// A picture was asked for since the worker last handed a view over.
    wanted: AtomicBool,
    /// The enrolled reference image (the part on white), if any.
    reference: Mutex<Option<Arc<image::RgbImage>>>,
    history: Mutex<History>,
    /// The page's commands (taken by the worker).
    pub commands: Arc<Inbox>,
    /// The colour picture of a recent view (with the overlay).
    colour: Mutex<Option<Encoded>>,
    /// The depth picture of a recent view.
    depth: Mutex<Option<Encoded>>,
    /// Heartbeat value last seen by `/healthz` and when it changed (daemon clock).
    heartbeat_seen: Mutex<Option<(u16, Duration)>>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl Default for WebShared {
    fn default() -> Self {
        WebShared {
            view: Mutex::new(None),
            wanted: AtomicBool::new(true),
            reference: Mutex::new(None),
            history: Mutex::new(History::new(HISTORY)),
            commands: Arc::default(),
            colour: Mutex::new(None),
            depth: Mutex::new(None),
            heartbeat_seen: Mutex::new(None),
        }
    }
}

impl WebShared {
    /// Whether the worker should hand over a view of this frame (clears the request).
    pub fn wants_view(&self) -> bool {
        self.wanted.swap(false, Ordering::Relaxed)
    }

    /// The worker's latest view.
    pub fn set_view(&self, view: View) {
        *lock(&self.view) = Some(Arc::new(view));
    }

    /// The enrolled reference changed (`None`: forgotten): its image, cropped to the part
    /// with a margin of a quarter of its size.
    pub fn set_reference(&self, reference: Option<&crate::reference::Reference>) {
        let cropped = reference.map(|r| match r.mask().bbox() {
            Some([x, y, w, h]) => {
                let (mx, my) = (w / 4 + 4, h / 4 + 4);
                let (x0, y0) = (x.saturating_sub(mx), y.saturating_sub(my));
                let x1 = (x + w + mx).min(r.image().width());
                let y1 = (y + h + my).min(r.image().height());
                image::imageops::crop_imm(r.image(), x0, y0, x1 - x0, y1 - y0).to_image()
            }
            None => r.image().clone(),
        });
        *lock(&self.reference) = cropped.map(Arc::new);
    }

    /// One processed frame for the plots.
    pub fn record(&self, sample: Sample) {
        lock(&self.history).push(sample);
    }

    /// The latest view's picture in `cache`, made by `encode` once per frame. Several
    /// viewers share the encoding: a picture younger than [`PICTURE_EVERY`] is served again,
    /// so the web server encodes at most 1 / [`PICTURE_EVERY`] of each kind a second however
    /// many viewers ask.
    fn picture(
        &self,
        cache: &Mutex<Option<Encoded>>,
        encode: fn(&View) -> Vec<u8>,
    ) -> Option<Arc<Vec<u8>>> {
        self.wanted.store(true, Ordering::Relaxed);
        let view = lock(&self.view).clone()?;
        if let Some(e) = lock(cache).as_ref()
            && (e.seq == view.frame.seq || e.at.elapsed() < PICTURE_EVERY)
        {
            return Some(e.jpeg.clone());
        }
        let jpeg = Arc::new(encode(&view));
        *lock(cache) = Some(Encoded {
            seq: view.frame.seq,
            at: std::time::Instant::now(),
            jpeg: jpeg.clone(),
        });
        Some(jpeg)
    }
}

fn jpeg(img: &image::RgbImage) -> Vec<u8> {
    let mut out = Vec::with_capacity(64 * 1024);
    let mut enc = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 80);
    // Encoding into memory fails only on a zero-sized image, which no frame is.
    let _ = enc.encode_image(img);
    out
}

fn colour_jpeg(view: &View) -> Vec<u8> {
    let mut img = view.frame.color.clone();
    let k = &view.frame.intrinsics;
    match (&view.pose, &view.mask) {
        (Some(pose), Some(mask)) => crate::overlay::pose(
            &mut img,
            k,
            mask,
            pose,
            crate::overlay::ESTIMATE,
            view.axis_m,
        ),
        (Some(pose), None) => crate::overlay::axes(&mut img, k, pose, view.axis_m, 2),
        (None, Some(mask)) => {
            crate::overlay::tint(&mut img, mask, crate::overlay::MASK, 0.35);
            crate::overlay::outline(&mut img, mask, crate::overlay::MASK, 1);
        }
        (None, None) => {}
    }
    jpeg(&img)
}

fn depth_jpeg(view: &View) -> Vec<u8> {
    jpeg(&crate::overlay::depth_colour(&view.frame.depth))
}

/// What the web server reads besides [`WebShared`].
#[derive(Clone)]
pub struct Sources {
    /// What the worker shares with the page.
    pub shared: Arc<WebShared>,
    /// The latest result (what the registers show).
    pub snapshot: Arc<Mutex<Snapshot>>,
    /// The camera's health and fault counts.
    pub health: Arc<Mutex<CameraHealth>>,
    /// The Modbus server's state (its counters).
    pub plc: Arc<PlcState>,
    /// The daemon clock.
    pub clock: Arc<dyn Clock>,
    /// Who may send commands (`[modbus] write_allow`).
    pub write_allow: Arc<Vec<IpAddr>>,
    /// The daemon's counters (`/metrics`).
    pub metrics: Arc<Metrics>,
    /// The MQTT client's counters, with `[mqtt]`.
    pub mqtt: Option<Arc<crate::mqtt::MqttCounters>>,
}

/// Serves the page on `listener` until `shutdown` completes.
pub async fn serve(
    listener: Bounded,
    sources: Sources,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let app = Router::new()
        .route("/", get(page))
        .route("/api/status", get(status))
        .route("/frame.jpg", get(frame_jpg))
        .route("/depth.jpg", get(depth_jpg))
        .route("/reference.png", get(reference_png))
        .route("/api/enroll", post(enroll))
        .route("/api/reregister", post(reregister))
        .route("/api/forget", post(forget))
        .route("/metrics", get(metrics))
        .route("/healthz", get(healthz))
        .with_state(sources);
    axum::serve(listener, app.into_make_service_with_connect_info::<Peer>())
        .with_graceful_shutdown(shutdown)
        .await
}

type Ctx = AxumState<Sources>;

fn counted(s: &Sources) {
    s.metrics.web_requests.fetch_add(1, Ordering::Relaxed);
}

async fn page(AxumState(s): Ctx) -> Response {
    counted(&s);
    (
        [
            (header::CONTENT_TYPE, "text/html; charset=utf-8"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        PAGE,
    )
        .into_response()
}

fn picture(body: Arc<Vec<u8>>, kind: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, kind),
            (header::CACHE_CONTROL, "no-store"),
        ],
        body.as_ref().clone(),
    )
        .into_response()
}

fn not_yet(what: &str) -> Response {
    (
        StatusCode::SERVICE_UNAVAILABLE,
        format!("no {what} yet: the pipeline has not processed a frame since the page asked\n"),
    )
        .into_response()
}

async fn frame_jpg(AxumState(s): Ctx) -> Response {
    counted(&s);
    let shared = s.shared.clone();
    match tokio::task::spawn_blocking(move || shared.picture(&shared.colour, colour_jpeg)).await {
        Ok(Some(p)) => picture(p, "image/jpeg"),
        _ => not_yet("image"),
    }
}

async fn depth_jpg(AxumState(s): Ctx) -> Response {
    counted(&s);
    let shared = s.shared.clone();
    match tokio::task::spawn_blocking(move || shared.picture(&shared.depth, depth_jpeg)).await {
        Ok(Some(p)) => picture(p, "image/jpeg"),
        _ => not_yet("depth image"),
    }
}

async fn reference_png(AxumState(s): Ctx) -> Response {
    counted(&s);
    let Some(img) = lock(&s.shared.reference).clone() else {
        return (StatusCode::NOT_FOUND, "no reference is enrolled\n").into_response();
    };
    let png = tokio::task::spawn_blocking(move || {
        let mut out = std::io::Cursor::new(Vec::new());
        img.write_to(&mut out, image::ImageFormat::Png)
            .map(|()| out.into_inner())
    })
    .await;
    match png {
        Ok(Ok(bytes)) => picture(Arc::new(bytes), "image/png"),
        _ => (
            StatusCode::INTERNAL_SERVER_ERROR,
            "cannot encode the reference\n",
        )
            .into_response(),
    }
}

/// The page's status: the result, the last web command, the history.
#[derive(Serialize)]
struct StatusJson {
    state: &'static str,
    state_code: u16,
    error_code: u16,
    pose_valid: bool,
    enrolled: bool,
    camera_ok: bool,
    confidence: f32,
    latency_ms: f64,
    rate_fps: f64,
    result_seq: u32,
    frame_seq: u32,
    frames_processed: u32,
    frames_dropped: u32,
    /// x, y, z mm and rx, ry, rz degrees (Z-Y-X), as registers 10–31.
    pose: Option<[f64; 6]>,
    may_write: bool,
    command: Option<CommandJson>,
    history: Vec<Second>,
}

#[derive(Serialize)]
struct CommandJson {
    id: u64,
    /// `pending`, `ok`, `rejected` or `failed`.
    result: &'static str,
}

async fn status(AxumState(s): Ctx, ConnectInfo(peer): ConnectInfo<Peer>) -> Response {
    counted(&s);
    let snap = *lock(&s.snapshot);
    let command = s.shared.commands.last().map(|last| CommandJson {
        id: last.id(),
        result: last.label(),
    });
    let history: Vec<Second> = lock(&s.shared.history).seconds().collect();
    let body = StatusJson {
        state: snap.state.label(),
        state_code: snap.state as u16,
        error_code: snap.error_code as u16,
        pose_valid: snap.status.pose_valid,
        enrolled: snap.status.enrolled,
        camera_ok: snap.status.camera_ok,
        confidence: snap.confidence,
        latency_ms: snap.latency_ms,
        rate_fps: snap.rate_fps,
        result_seq: snap.result_seq,
        frame_seq: snap.frame_seq,
        frames_processed: snap.frames_processed,
        frames_dropped: snap.frames_dropped,
        pose: snap.pose.map(|p| {
            let (t, _, r) = crate::plc::registers::pose_fields(&p);
            [t[0], t[1], t[2], r[0], r[1], r[2]]
        }),
        may_write: s.write_allow.contains(&peer.0.ip()),
        command,
        history,
    };
    ([(header::CACHE_CONTROL, "no-store")], axum::Json(body)).into_response()
}

/// A command from the page: 403 unless the client may write, 409 while one is pending,
/// else 202 with its id.
fn command(s: &Sources, peer: SocketAddr, cmd: Command) -> Response {
    counted(s);
    if !s.write_allow.contains(&peer.ip()) {
        tracing::warn!(peer = %peer, "web: {cmd:?} refused: the address is not in [modbus] write_allow");
        return (
            StatusCode::FORBIDDEN,
            format!(
                "{} may not send commands: not in [modbus] write_allow\n",
                peer.ip()
            ),
        )
            .into_response();
    }
    match s.shared.commands.submit(cmd) {
        Some(id) => {
            tracing::info!(peer = %peer, "web command {id}: {cmd:?}");
            (
                StatusCode::ACCEPTED,
                axum::Json(serde_json::json!({ "id": id })),
            )
                .into_response()
        }
        None => (StatusCode::CONFLICT, "another command is pending\n").into_response(),
    }
}

#[derive(Deserialize)]
struct Point {
    x: f64,
    y: f64,
}

async fn enroll(
    AxumState(s): Ctx,
    ConnectInfo(peer): ConnectInfo<Peer>,
    Query(p): Query<Point>,
) -> Response {
    if !(p.x.is_finite()
        && p.y.is_finite()
        && (0.0..65536.0).contains(&p.x)
        && (0.0..65536.0).contains(&p.y))
    {
        counted(&s);
        return (
            StatusCode::BAD_REQUEST,
            format!("enroll point ({}, {}) is not a pixel\n", p.x, p.y),
        )
            .into_response();
    }
    let (x, y) = (p.x.round() as u16, p.y.round() as u16);
    command(&s, peer.0, Command::Enroll { x, y })
}

async fn reregister(AxumState(s): Ctx, ConnectInfo(peer): ConnectInfo<Peer>) -> Response {
    command(&s, peer.0, Command::Reregister)
}

async fn forget(AxumState(s): Ctx, ConnectInfo(peer): ConnectInfo<Peer>) -> Response {
    command(&s, peer.0, Command::Forget)
}

async fn metrics(AxumState(s): Ctx) -> Response {
    counted(&s);
    let snap = *lock(&s.snapshot);
    let health = lock(&s.health).clone();
    let text = s.metrics.render(&snap, &health, &s.plc, s.mqtt.as_deref());
    (
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        text,
    )
        .into_response()
}

/// 200 while the worker's heartbeat advances and the camera delivers; 503 with the reason
/// otherwise. A pipeline that waits for its click is healthy (its error register says so).
async fn healthz(AxumState(s): Ctx) -> Response {
    counted(&s);
    let snap = *lock(&s.snapshot);
    let now = s.clock.now();
    let beat_age = {
        let mut seen = lock(&s.shared.heartbeat_seen);
        match *seen {
            Some((beat, at)) if beat == snap.heartbeat => now.saturating_sub(at),
            _ => {
                *seen = Some((snap.heartbeat, now));
                Duration::ZERO
            }
        }
    };
    let mut problems = Vec::new();
    if beat_age > HEALTH_STALE {
        problems.push(format!(
            "the pipeline worker is stuck (no heartbeat for {:.1} s)",
            beat_age.as_secs_f64()
        ));
    }
    if !snap.status.camera_ok {
        problems.push("no frames from the camera".to_string());
    }
    if problems.is_empty() {
        (StatusCode::OK, "ok\n").into_response()
    } else {
        (
            StatusCode::SERVICE_UNAVAILABLE,
            format!("{}\n", problems.join("; ")),
        )
            .into_response()
    }
}
