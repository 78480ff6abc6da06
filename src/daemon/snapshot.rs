//! Command 14: the evidence of a moment saved in the state folder — the frame whose result
//! the registers show (in trigger mode, the last trigger's frame) and what the daemon made of
//! it — so that a failed pick can be looked at later and replayed.
//!
//! Each snapshot is a folder `<[state] dir>/snapshots/snapshot-<unix ms>-<frame>`, itself a
//! BOP dataset of one frame (`test/000001/`: `rgb/000000.png`, `depth/000000.png` at 0.1 mm,
//! `scene_camera.json`), with `results.csv` (the published poses in the BOP19 results format)
//! and `snapshot.json` (the registers' state at that moment). It is written under a hidden
//! name and renamed when complete, so a folder that is there is whole; past `[state]
//! snapshots` folders the oldest go.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::bop::{ResultRow, SceneWriter, write_results};
use crate::frame::RgbdFrame;
use crate::geometry::PoseCo;
use crate::state::unix_ms;

/// The snapshots' folder inside the state folder (a recipe may not take this name).
pub const FOLDER: &str = "snapshots";

/// One published pose in `snapshot.json`: rotation row-major, translation in mm.
#[derive(Clone, Debug, Serialize)]
pub struct PoseRecord {
    /// Rotation, row-major.
    pub r: [f64; 9],
    /// Translation, mm.
    pub t_mm: [f64; 3],
}

impl PoseRecord {
    /// `pose` (camera or base frame) as it is written.
    pub fn of(pose: &nalgebra::Isometry3<f64>) -> PoseRecord {
        let m = pose.rotation.to_rotation_matrix().into_inner();
        let t = pose.translation.vector * 1e3;
        PoseRecord {
            r: std::array::from_fn(|k| m[(k / 3, k % 3)]),
            t_mm: [t.x, t.y, t.z],
        }
    }
}

/// A part the registers show or a trigger found.
#[derive(Clone, Debug, Serialize)]
pub struct PartRecord {
    /// In the camera's frame.
    pub pose: PoseRecord,
    /// In the robot's base (`[robot]` with a camera pose).
    pub base: Option<PoseRecord>,
    /// Confidence 0..1.
    pub confidence: f64,
    /// Pickability 0..1 (a trigger's parts).
    pub pickability: Option<f64>,
    /// The camera-frame pose itself (for `results.csv`).
    #[serde(skip)]
    pub pose_co: PoseCo,
}

/// `snapshot.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Record {
    /// When it was written, ms since the Unix epoch.
    pub written_unix_ms: u64,
    /// The image's frame sequence number and capture time (ms since start).
    pub frame_seq: u64,
    /// Capture time of the image, ms since the daemon started.
    pub capture_ms: u64,
    /// The pipeline state (register 2) and its name.
    pub state: u16,
    /// Its name.
    pub state_name: String,
    /// Register 3.
    pub error_code: u16,
    /// Register 1's "pose valid" bit.
    pub pose_valid: bool,
    /// Registers 4–5.
    pub result_seq: u32,
    /// Registers 6–7: the frame the pose registers belong to (the image's in continuous
    /// mode; the trigger's in trigger mode).
    pub pose_frame_seq: u32,
    /// "continuous" or "trigger".
    pub mode: String,
    /// The recipe in use (empty for a config's one `[object]`).
    pub recipe: String,
    /// The trigger id whose parts these are (trigger mode).
    pub trigger_id: Option<u16>,
    /// The pose registers' part (when valid), or every part of the trigger, most pickable
    /// first.
    pub parts: Vec<PartRecord>,
}

/// Why a snapshot was not written.
#[derive(Debug, thiserror::Error)]
#[error("snapshot {path}: {reason}")]
pub struct SnapshotError {
    path: PathBuf,
    reason: String,
}

fn fail(path: &Path, reason: impl std::fmt::Display) -> SnapshotError {
    SnapshotError {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    }
}

/// Writes `frame` and `record` as a new snapshot in `state_dir`, then keeps the newest
/// `keep`; returns the new folder. On any failure nothing half-written stays.
pub fn save(
    state_dir: &Path,
    keep: usize,
    frame: &RgbdFrame,
    record: &Record,
) -> Result<PathBuf, SnapshotError> {
    let root = state_dir.join(FOLDER);
    std::fs::create_dir_all(&root).map_err(|e| fail(&root, e))?;
    let name = format!(
        "snapshot-{:013}-{:06}",
        record.written_unix_ms, record.frame_seq
    );
    let partial = root.join(format!(".{name}.partial"));
    let done = root.join(&name);
    let _ = std::fs::remove_dir_all(&partial);
    let written = write(&partial, frame, record)
        .and_then(|()| std::fs::rename(&partial, &done).map_err(|e| fail(&done, e)));
    if let Err(e) = written {
        let _ = std::fs::remove_dir_all(&partial);
        return Err(e);
    }
    prune(&root, keep);
    Ok(done)
}

fn write(dir: &Path, frame: &RgbdFrame, record: &Record) -> Result<(), SnapshotError> {
    let mut scene = SceneWriter::create(dir, "test", 1, 0.1).map_err(|e| fail(dir, e))?;
    scene.write_frame(0, frame, &[]).map_err(|e| fail(dir, e))?;
    scene.finish().map_err(|e| fail(dir, e))?;
    let rows: Vec<ResultRow> = record
        .parts
        .iter()
        .map(|p| ResultRow {
            scene_id: 1,
            im_id: 0,
            obj_id: 1,
            score: p.confidence,
            pose: p.pose_co,
            time_s: 0.0,
        })
        .collect();
    let csv = dir.join("results.csv");
    write_results(&csv, &rows).map_err(|e| fail(&csv, e))?;
    let json = dir.join("snapshot.json");
    let text = serde_json::to_vec_pretty(record).map_err(|e| fail(&json, e))?;
    crate::atomic::write_atomic(&json, &text).map_err(|e| fail(&json, e))
}

/// Removes the oldest snapshots past the newest `keep` (names sort by time); a folder that
/// cannot be removed is left with a warning.
fn prune(root: &Path, keep: usize) {
    let Ok(entries) = std::fs::read_dir(root) else {
        return;
    };
    let mut names: Vec<String> = entries
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.starts_with("snapshot-"))
        .collect();
    names.sort();
    let excess = names.len().saturating_sub(keep);
    for old in &names[..excess] {
        if let Err(e) = std::fs::remove_dir_all(root.join(old)) {
            tracing::warn!("snapshot {}: cannot remove: {e}", root.join(old).display());
        }
    }
}

impl super::worker::Worker {
    /// Command 14, answered at once: the frame the registers' result belongs to (the last
    /// trigger's in trigger mode, else the last processed; `in_hand` before any) saved with
    /// what the daemon made of it. Writing touches the disk: the snapshot lock is not held
    /// meanwhile (the heartbeat takes it every second).
    pub(super) fn save_snapshot(
        &mut self,
        in_hand: &RgbdFrame,
    ) -> crate::plc::registers::CommandResult {
        use crate::plc::registers::CommandResult;
        if self.snapshots == 0 {
            tracing::warn!("modbus command 14: [state] snapshots = 0; rejected");
            return CommandResult::Rejected;
        }
        let s = *self.snapshot.lock().unwrap_or_else(|p| p.into_inner());
        let in_trigger = self.in_trigger_mode();
        let (frame, trigger_id, parts) = match self.trigger.image() {
            Some((frame, id, found)) if in_trigger => {
                let parts = found
                    .iter()
                    .map(|f| PartRecord::of(&s, f.pose, f.confidence, Some(f.pickability)))
                    .collect();
                (frame, Some(id), parts)
            }
            _ => {
                let frame = self.last_frame.as_ref().unwrap_or(in_hand);
                let parts = s
                    .pose
                    .filter(|_| s.status.pose_valid)
                    .map(|pose| PartRecord::of(&s, pose, s.confidence as f64, None))
                    .into_iter()
                    .collect();
                (frame, None, parts)
            }
        };
        let record = Record {
            written_unix_ms: unix_ms(),
            frame_seq: frame.seq,
            capture_ms: frame.stamp.as_millis() as u64,
            state: s.state as u16,
            state_name: format!("{:?}", s.state),
            error_code: s.error_code as u16,
            pose_valid: s.status.pose_valid,
            result_seq: s.result_seq,
            pose_frame_seq: s.frame_seq,
            mode: if in_trigger { "trigger" } else { "continuous" }.into(),
            recipe: self
                .recipes
                .get(self.recipe)
                .map(|r| r.name.clone())
                .unwrap_or_default(),
            trigger_id,
            parts,
        };
        match save(&self.state_dir, self.snapshots, frame, &record) {
            Ok(dir) => {
                tracing::info!(
                    "snapshot of frame {} ({} parts) in {}",
                    record.frame_seq,
                    record.parts.len(),
                    dir.display()
                );
                CommandResult::Ok
            }
            Err(e) => {
                use crate::plc::registers::{ErrorCode, InputImage};
                tracing::warn!("{e}");
                self.command_fault = Some((ErrorCode::SnapshotFailed, self.clock.now()));
                // The error register with the result (211), not a frame later.
                let mut s = self.snapshot.lock().unwrap_or_else(|p| p.into_inner());
                s.error_code = ErrorCode::SnapshotFailed;
                self.plc.publish(InputImage::encode(&s, self.order));
                CommandResult::Failed
            }
        }
    }
}

impl PartRecord {
    /// A part at `pose` (camera frame), in the base too when the registers `s` give one.
    fn of(
        s: &crate::plc::registers::Snapshot,
        pose: PoseCo,
        confidence: f64,
        pickability: Option<f64>,
    ) -> PartRecord {
        PartRecord {
            pose: PoseRecord::of(pose.isometry()),
            base: robot_pose(s, &pose),
            confidence,
            pickability,
            pose_co: pose,
        }
    }
}

/// `pose` in the robot's base, when the registers give one (`[robot]` with a camera pose; a
/// camera on the arm needs the trigger's flange pose).
fn robot_pose(s: &crate::plc::registers::Snapshot, pose: &PoseCo) -> Option<PoseRecord> {
    let base = s.robot?.pose_of(pose, s.flange.as_ref())?;
    Some(PoseRecord::of(base.isometry()))
}
