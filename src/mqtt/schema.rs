//! The JSON the appliance publishes (`docs/mqtt.md` documents it): one home, so the broker's
//! subscribers and the tests agree on every field.

use serde::Serialize;

use crate::geometry::PoseCo;
use crate::plc::registers::Snapshot;

/// `schema` of a result message.
pub const RESULT: &str = "superpose/result/1";
/// `schema` of a state message.
pub const STATE: &str = "superpose/state/1";

/// A pose in millimetres and a unit quaternion (w, x, y, z).
#[derive(Debug, Serialize)]
pub struct PoseJson {
    /// Position, mm.
    pub x_mm: f64,
    /// Position, mm.
    pub y_mm: f64,
    /// Position, mm.
    pub z_mm: f64,
    /// Rotation quaternion, w.
    pub qw: f64,
    /// x.
    pub qx: f64,
    /// y.
    pub qy: f64,
    /// z.
    pub qz: f64,
}

fn pose_json<A: crate::geometry::pose::Frame, B: crate::geometry::pose::Frame>(
    p: &crate::geometry::Pose<A, B>,
) -> PoseJson {
    let [x_mm, y_mm, z_mm] = p.position_mm();
    let [qw, qx, qy, qz] = p.quaternion_wxyz();
    PoseJson {
        x_mm,
        y_mm,
        z_mm,
        qw,
        qx,
        qy,
        qz,
    }
}

/// A result: one new pose (what registers 4–31 and the robot block hold).
#[derive(Debug, Serialize)]
pub struct ResultJson<'a> {
    /// [`RESULT`].
    pub schema: &'static str,
    /// The cell.
    pub cell: &'a str,
    /// The result's sequence number (registers 4–5): +1 per new pose.
    pub seq: u32,
    /// The frame it belongs to.
    pub frame_seq: u32,
    /// That frame's capture time, ms since the daemon started.
    pub capture_ms: u32,
    /// When it was published, ms since 1970 (the appliance's clock).
    pub time_unix_ms: u64,
    /// The state's name (register 2).
    pub state: &'static str,
    /// Confidence 0..1.
    pub confidence: f32,
    /// Capture → publish, ms.
    pub latency_ms: f64,
    /// The part in the camera's frame (object → camera).
    pub pose_camera: PoseJson,
    /// The part in the robot's base frame, with `[robot]` and a camera pose.
    pub pose_base: Option<PoseJson>,
    /// The recipe in use, 1-based.
    pub recipe: u16,
}

/// A state: what a line's dashboard shows for the cell.
#[derive(Debug, Serialize)]
pub struct StateJson<'a> {
    /// [`STATE`].
    pub schema: &'static str,
    /// The cell.
    pub cell: &'a str,
    /// The state's name.
    pub state: &'static str,
    /// The state's number (register 2).
    pub state_code: u16,
    /// The error code (register 3; 0: none).
    pub error_code: u16,
    /// The status bits (register 1).
    pub status_bits: u16,
    /// The pose registers hold a verified pose of the current frame.
    pub pose_valid: bool,
    /// A reference is enrolled.
    pub enrolled: bool,
    /// Frames arrive.
    pub camera_ok: bool,
    /// Frames processed since start.
    pub frames_processed: u32,
    /// Camera frames the pipeline never saw.
    pub frames_dropped: u32,
    /// The recipe in use, 1-based.
    pub recipe: u16,
    /// ms since 1970.
    pub time_unix_ms: u64,
}

/// What makes a state message new (the counters alone do not).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StateKey {
    state: u16,
    error: u16,
    bits: u16,
    recipe: u16,
}

impl StateKey {
    /// The key of `s`. The command-busy bit is left out (every command would send two).
    pub fn of(s: &Snapshot) -> StateKey {
        let mut status = s.status;
        status.command_busy = false;
        StateKey {
            state: s.state as u16,
            error: s.error_code as u16,
            bits: status.bits(),
            recipe: s.recipe,
        }
    }
}

/// The result message of `s` (its pose must be set).
pub fn result(cell: &str, s: &Snapshot) -> Vec<u8> {
    let pose = s.pose.unwrap_or_else(PoseCo::identity);
    let base = s.robot.and_then(|r| r.pose_of(&pose, s.flange.as_ref()));
    let body = ResultJson {
        schema: RESULT,
        cell,
        seq: s.result_seq,
        frame_seq: s.frame_seq,
        capture_ms: s.capture_ms,
        time_unix_ms: crate::state::unix_ms(),
        state: s.state.label(),
        confidence: s.confidence,
        latency_ms: s.latency_ms,
        pose_camera: pose_json(&pose),
        pose_base: base.as_ref().map(pose_json),
        recipe: s.recipe + 1,
    };
    serde_json::to_vec(&body).unwrap_or_default()
}

/// The state message of `s`.
pub fn state(cell: &str, s: &Snapshot) -> Vec<u8> {
    let body = StateJson {
        schema: STATE,
        cell,
        state: s.state.label(),
        state_code: s.state as u16,
        error_code: s.error_code as u16,
        status_bits: s.status.bits(),
        pose_valid: s.status.pose_valid,
        enrolled: s.status.enrolled,
        camera_ok: s.status.camera_ok,
        frames_processed: s.frames_processed,
        frames_dropped: s.frames_dropped,
        recipe: s.recipe + 1,
        time_unix_ms: crate::state::unix_ms(),
    };
    serde_json::to_vec(&body).unwrap_or_default()
}
