//! Cameras: the [`RgbdSource`] trait every source implements (V4L2 devices, BOP replay, the
//! hw_sim simulator), delivering [`RgbdFrame`]s (`crate::frame`, re-exported here), and the
//! [`Clock`] time comes from.

pub mod calibration;
pub mod record;
pub mod register;
pub mod replay;
pub mod v4l2;

use std::time::{Duration, Instant};

use thiserror::Error;

pub use crate::frame::RgbdFrame;

/// Errors from a camera source.
#[derive(Debug, Error)]
pub enum CameraError {
    /// No frame arrived in time; the source may recover.
    #[error("camera {source_name}: no frame for {waited_ms} ms")]
    Timeout {
        /// Which source.
        source_name: String,
        /// How long it waited.
        waited_ms: u64,
    },
    /// The source delivered something unusable (wrong size, corrupt data).
    #[error("camera {source_name}: frame {seq}: {reason}")]
    BadFrame {
        /// Which source.
        source_name: String,
        /// Sequence number of the bad frame.
        seq: u64,
        /// What is wrong.
        reason: String,
    },
    /// The source is gone (device unplugged, end of a finite sequence).
    #[error("camera {source_name}: {reason}")]
    Closed {
        /// Which source.
        source_name: String,
        /// Why.
        reason: String,
    },
}

/// A source of RGB-D frames. `next_frame` blocks until a frame is available or fails.
pub trait RgbdSource: Send {
    /// Human-readable description (device, format, resolution).
    fn describe(&self) -> String;
    /// The next frame.
    fn next_frame(&mut self) -> Result<RgbdFrame, CameraError>;
    /// Whether the source waits for its consumer instead of for the clock: a recorded scene
    /// replayed as fast as it is read, or a test's stepped simulator. The daemon's capture
    /// thread then reads the next frame only once the pipeline has taken the last one, so no
    /// frame is dropped and the frames the pipeline sees do not depend on the machine's
    /// speed. A live camera (the default, `false`) runs on its own and the newest frame wins.
    fn paced_by_consumer(&self) -> bool {
        false
    }
    /// Whether reading a frame is the host's own work, never a wait for a camera: a recorded
    /// scene decoded from disk as fast as it is consumed. The time the daemon's capture thread
    /// spends in [`RgbdSource::next_frame`] is then not the camera's delay, so a loaded machine
    /// that decodes slowly never shows a stale camera. Only for sources paced by their
    /// consumer; a stepped simulator is not one (its wait is a stalled camera, as a test
    /// means it).
    fn read_is_host_work(&self) -> bool {
        false
    }
}

/// Opens (or reopens) a camera: the daemon's capture thread calls it at start and after the
/// camera is lost.
pub type SourceFactory = Box<dyn FnMut() -> Result<Box<dyn RgbdSource>, CameraError> + Send>;

/// Where time comes from, so that simulated sources and tests run on a simulated clock.
pub trait Clock: Send + Sync {
    /// Time since the clock's epoch.
    fn now(&self) -> Duration;
    /// Waits until `t` on this clock (returns at once if `t` has passed).
    fn sleep_until(&self, t: Duration);
}

/// The system's monotonic clock, with its epoch at creation.
#[derive(Clone, Debug)]
pub struct SystemClock {
    epoch: Instant,
}

impl SystemClock {
    /// A clock starting now.
    pub fn new() -> Self {
        SystemClock {
            epoch: Instant::now(),
        }
    }
}

impl Default for SystemClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for SystemClock {
    fn now(&self) -> Duration {
        self.epoch.elapsed()
    }
    fn sleep_until(&self, t: Duration) {
        let now = self.now();
        if t > now {
            std::thread::sleep(t - now);
        }
    }
}

/// A clock that only moves when told to (or when something sleeps on it): tests and
/// as-fast-as-possible simulation.
#[derive(Debug, Default)]
pub struct ManualClock {
    now_ns: std::sync::atomic::AtomicU64,
}

impl ManualClock {
    /// A clock at zero.
    pub fn new() -> Self {
        Self::default()
    }
    /// Moves the clock forward.
    pub fn advance(&self, d: Duration) {
        self.now_ns
            .fetch_add(d.as_nanos() as u64, std::sync::atomic::Ordering::SeqCst);
    }
}

impl Clock for ManualClock {
    fn now(&self) -> Duration {
        Duration::from_nanos(self.now_ns.load(std::sync::atomic::Ordering::SeqCst))
    }
    fn sleep_until(&self, t: Duration) {
        self.now_ns
            .fetch_max(t.as_nanos() as u64, std::sync::atomic::Ordering::SeqCst);
    }
}
