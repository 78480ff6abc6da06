//! A BOP scene replayed as a camera: at the recorded rate (real time, on a [`Clock`]) or as
//! fast as the consumer reads, once or looped. This is how the daemon reaches the hardware
//! simulator (a scene `hw-sim render` wrote) and how recorded sequences are re-run.
//!
//! Frame sequence numbers count on across loops: frame `seq` is image
//! `image_ids[seq % len]` of the scene. In real time, stamps are the clock's time when the
//! frame is handed out — what a live camera's capture time is. Otherwise the replay is paced by
//! its consumer (every frame is read, none dropped) and frame `seq` is stamped `seq` periods
//! after the first: the recorded timeline, whatever the machine's speed.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use super::{CameraError, Clock, RgbdSource};
use crate::bop::Scene;
use crate::frame::RgbdFrame;

/// A replayed BOP scene.
pub struct ReplaySource {
    dir: PathBuf,
    scene: Scene,
    ids: Vec<u32>,
    next: u64,
    period: Duration,
    realtime: bool,
    looping: bool,
    clock: Arc<dyn Clock>,
    start: Option<Duration>,
}

impl ReplaySource {
    /// Opens the scene folder `dir` (with `rgb/`, `depth/`, `scene_camera.json`).
    pub fn open(
        dir: &Path,
        fps: f64,
        realtime: bool,
        looping: bool,
        clock: Arc<dyn Clock>,
    ) -> Result<Self, CameraError> {
        let closed = |reason: String| CameraError::Closed {
            source_name: format!("replay {}", dir.display()),
            reason,
        };
        let scene = Scene::open(dir).map_err(|e| closed(e.to_string()))?;
        let ids = scene.image_ids();
        if ids.is_empty() {
            return Err(closed("the scene has no frames".into()));
        }
        if !(fps.is_finite() && fps > 0.0) {
            return Err(closed(format!("fps {fps} must be positive")));
        }
        Ok(ReplaySource {
            dir: dir.to_path_buf(),
            scene,
            ids,
            next: 0,
            period: Duration::from_secs_f64(1.0 / fps),
            realtime,
            looping,
            clock,
            start: None,
        })
    }

    /// Number of frames in one pass.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Whether the scene has no frames (never: `open` refuses those).
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// The image id that frame `seq` shows.
    pub fn image_of(&self, seq: u64) -> u32 {
        self.ids[(seq % self.ids.len() as u64) as usize]
    }
}

impl RgbdSource for ReplaySource {
    fn describe(&self) -> String {
        format!(
            "replay {} ({} frames, {:.1} fps{}{})",
            self.dir.display(),
            self.ids.len(),
            1.0 / self.period.as_secs_f64(),
            if self.realtime { ", real time" } else { "" },
            if self.looping { ", looped" } else { "" }
        )
    }

    fn next_frame(&mut self) -> Result<RgbdFrame, CameraError> {
        let seq = self.next;
        if !self.looping && seq >= self.ids.len() as u64 {
            return Err(CameraError::Closed {
                source_name: format!("replay {}", self.dir.display()),
                reason: "end of the sequence".into(),
            });
        }
        let im = self.image_of(seq);
        let mut frame = self
            .scene
            .read_frame(im)
            .map_err(|e| CameraError::BadFrame {
                source_name: format!("replay {}", self.dir.display()),
                seq,
                reason: e.to_string(),
            })?;
        self.next += 1;
        let start = *self.start.get_or_insert_with(|| self.clock.now());
        let due = start + self.period.mul_f64(seq as f64);
        frame.seq = seq;
        frame.stamp = if self.realtime {
            self.clock.sleep_until(due);
            self.clock.now()
        } else {
            due
        };
        Ok(frame)
    }

    fn paced_by_consumer(&self) -> bool {
        !self.realtime
    }

    fn read_is_host_work(&self) -> bool {
        !self.realtime
    }
}
