//! The capture thread and camera health (open → streaming → stale → reopen with backoff).
//!
//! The thread owns the camera source. It opens it through a factory (so a camera that was
//! unplugged is opened afresh), hands every good frame to the [`LatestSlot`], and records what
//! happened in [`CameraHealth`]: frames, corrupt frames, resolution changes, open failures.
//! Staleness (no frame for `stale` ms) is judged by the worker from the last frame's time, so
//! it is seen even while the source blocks. A source that reports itself closed is dropped and
//! reopened with a backoff of 100 ms doubling to 5 s.
//!
//! Times are the daemon's [`Clock`] (a manual one in tests), so what the registers say about
//! the camera never depends on how fast the machine is. A source that is paced by its consumer
//! ([`RgbdSource::paced_by_consumer`]) is read only once the worker has taken the last frame,
//! and neither that wait nor a replay's decoding ([`RgbdSource::read_is_host_work`]) counts
//! towards staleness: both are the host's time, and a loaded machine is not a stale camera.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use super::slot::LatestSlot;
use crate::camera::{CameraError, Clock, RgbdSource};
use crate::frame::RgbdFrame;

pub use crate::camera::SourceFactory;

/// A camera fault the registers report (error codes 1, 3, 4).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CameraFault {
    /// The camera cannot be opened (or was lost and is being reopened).
    Open,
    /// A frame could not be decoded.
    Corrupt,
    /// The image size changed.
    ResolutionChanged,
}

/// What the capture thread knows about the camera.
#[derive(Clone, Debug, Default)]
pub struct CameraHealth {
    /// Whether a source is open.
    pub open: bool,
    /// When the last good frame arrived (daemon clock), or when the pipeline took a
    /// consumer-paced source's frame, or when a replay finished reading its next one: the time
    /// spent waiting for the pipeline or decoding is not the camera's delay.
    pub last_frame: Option<Duration>,
    /// The camera is not what is being waited for (never stale): a consumer-paced source
    /// waits for the pipeline to take its frame, or a replay is decoding its next one
    /// ([`RgbdSource::read_is_host_work`]) — both the host's time, not the camera's.
    pub waiting_on_host: bool,
    /// When the pipeline last took a frame from the slot (daemon clock), recorded by it before
    /// it publishes that frame's result: a capture thread that notices late (a loaded machine)
    /// still counts staleness from then, not from when it noticed.
    pub taken: Option<Duration>,
    /// The last fault, its message and when it happened (daemon clock). A camera that comes
    /// back is a fault too (`Open`, "reopened"), held like the others, and a new size of a
    /// reopened camera is told in that message rather than as a resolution change that would
    /// hide the disconnect.
    pub fault: Option<(CameraFault, String, Duration)>,
    /// Size of the last good frame.
    pub size: Option<(u32, u32)>,
    /// The source was reopened and has not delivered a frame since.
    pub reopened: bool,
    /// Faults recorded since start, by [`CameraFault`] (`/metrics`; a failed reopen counts
    /// each retry).
    pub faults: [u64; 3],
}

impl CameraHealth {
    /// Whether the camera is stale at `now` (daemon clock): no frame for longer than `limit`
    /// while the camera, not the host, is what is being waited for.
    pub fn stale(&self, now: Duration, limit: Duration) -> bool {
        !self.waiting_on_host
            && self
                .last_frame
                .is_none_or(|t| now.saturating_sub(t) > limit)
    }

    /// Records a fault of `kind` at `at` (daemon clock) and counts it.
    pub fn record(&mut self, kind: CameraFault, msg: String, at: Duration) {
        self.faults[kind as usize] += 1;
        self.fault = Some((kind, msg, at));
    }
}

impl CameraFault {
    /// Every kind, in the order of [`CameraHealth::faults`].
    pub const ALL: [CameraFault; 3] = [
        CameraFault::Open,
        CameraFault::Corrupt,
        CameraFault::ResolutionChanged,
    ];

    /// Lower-case name (the metrics' label).
    pub fn label(self) -> &'static str {
        match self {
            CameraFault::Open => "open",
            CameraFault::Corrupt => "corrupt",
            CameraFault::ResolutionChanged => "resolution_changed",
        }
    }
}

/// Checks what a source delivered before the pipeline sees it.
pub fn validate(frame: &RgbdFrame) -> Result<(), String> {
    let k = &frame.intrinsics;
    if !k.is_valid() {
        return Err("invalid intrinsics".into());
    }
    if (frame.color.width(), frame.color.height()) != (k.width, k.height)
        || (frame.depth.width, frame.depth.height) != (k.width, k.height)
        || frame.depth.data.len() != k.pixel_count()
    {
        return Err(format!(
            "colour {}×{}, depth {}×{}, intrinsics {}×{} do not agree",
            frame.color.width(),
            frame.color.height(),
            frame.depth.width,
            frame.depth.height,
            k.width,
            k.height
        ));
    }
    if frame.depth.data.iter().any(|z| !z.is_finite() || *z < 0.0) {
        return Err("depth holds NaN or negative values".into());
    }
    Ok(())
}

/// Waits `d` of real time (a reopen backoff), waking early on `stop`.
fn sleep_unless_stopped(d: Duration, stop: &AtomicBool) {
    let until = std::time::Instant::now() + d;
    while !stop.load(Ordering::Relaxed) {
        let left = until.saturating_duration_since(std::time::Instant::now());
        if left.is_zero() {
            break;
        }
        std::thread::sleep(Duration::from_millis(20).min(left));
    }
}

/// Runs the capture loop until `stop` is set.
pub fn run(
    mut open: SourceFactory,
    slot: Arc<LatestSlot<RgbdFrame>>,
    health: Arc<Mutex<CameraHealth>>,
    stop: Arc<AtomicBool>,
    clock: Arc<dyn Clock>,
) {
    let lock = || health.lock().unwrap_or_else(|p| p.into_inner());
    let mut source: Option<Box<dyn RgbdSource>> = None;
    let mut backoff = Duration::from_millis(100);
    let mut last_open_error = String::new();
    while !stop.load(Ordering::Relaxed) {
        let Some(s) = source.as_mut() else {
            match open() {
                Ok(s) => {
                    let d = s.describe();
                    tracing::info!("camera open: {d}");
                    let mut h = lock();
                    h.open = true;
                    // A camera that was open before (and lost) is back.
                    h.reopened = h.size.is_some();
                    drop(h);
                    source = Some(s);
                    backoff = Duration::from_millis(100);
                    last_open_error.clear();
                }
                Err(e) => {
                    let msg = e.to_string();
                    if msg != last_open_error {
                        tracing::warn!("{msg}; retrying every {:?} up to 5 s", backoff);
                        last_open_error = msg.clone();
                    }
                    {
                        let mut h = lock();
                        h.open = false;
                        h.record(CameraFault::Open, msg, clock.now());
                    }
                    sleep_unless_stopped(backoff, &stop);
                    backoff = (backoff * 2).min(Duration::from_secs(5));
                }
            }
            continue;
        };
        if s.paced_by_consumer() && !slot.wait_empty(Duration::ZERO) {
            // The pipeline has not taken the last frame yet: wait for it; the time waited is
            // the pipeline's, not the camera's, so staleness counts from when it took it.
            lock().waiting_on_host = true;
            let empty = slot.wait_empty(Duration::from_millis(100));
            let mut h = lock();
            h.waiting_on_host = !empty;
            if !empty {
                continue;
            }
            if let Some(put) = h.last_frame {
                h.last_frame = Some(h.taken.map_or_else(|| clock.now(), |t| t.max(put)));
            }
        }
        let host_work = s.paced_by_consumer() && s.read_is_host_work();
        if host_work {
            lock().waiting_on_host = true;
        }
        let read = s.next_frame();
        if host_work {
            // The decoding was the host's time: staleness counts from its end.
            let mut h = lock();
            h.waiting_on_host = false;
            if h.last_frame.is_some() {
                h.last_frame = Some(clock.now());
            }
        }
        match read {
            Ok(frame) => {
                if let Err(reason) = validate(&frame) {
                    tracing::warn!("camera: frame {}: {reason}; dropped", frame.seq);
                    lock().record(
                        CameraFault::Corrupt,
                        format!("frame {}: {reason}", frame.seq),
                        clock.now(),
                    );
                    continue;
                }
                let size = (frame.intrinsics.width, frame.intrinsics.height);
                {
                    let mut h = lock();
                    let old = h.size.unwrap_or(size);
                    let now = clock.now();
                    if std::mem::take(&mut h.reopened) {
                        let msg = if old == size {
                            format!("camera reopened at frame {}", frame.seq)
                        } else {
                            format!(
                                "camera reopened at {}×{} (was {}×{}) at frame {}",
                                size.0, size.1, old.0, old.1, frame.seq
                            )
                        };
                        tracing::warn!("{msg}");
                        h.record(CameraFault::Open, msg, now);
                    } else if old != size {
                        let msg = format!(
                            "resolution changed from {}×{} to {}×{} at frame {}",
                            old.0, old.1, size.0, size.1, frame.seq
                        );
                        tracing::warn!("camera: {msg}");
                        h.record(CameraFault::ResolutionChanged, msg, now);
                    }
                    h.size = Some(size);
                    h.last_frame = Some(clock.now());
                }
                slot.put(frame);
            }
            Err(CameraError::Timeout { .. }) => {}
            Err(e @ CameraError::BadFrame { .. }) => {
                tracing::warn!("{e}; dropped");
                lock().record(CameraFault::Corrupt, e.to_string(), clock.now());
            }
            Err(e @ CameraError::Closed { .. }) => {
                tracing::warn!("{e}; reopening");
                source = None;
                let mut h = lock();
                h.open = false;
                h.record(CameraFault::Open, e.to_string(), clock.now());
                drop(h);
                sleep_unless_stopped(backoff, &stop);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::ManualClock;
    use crate::geometry::Intrinsics;
    use crate::imaging::DepthImage;
    use std::sync::mpsc;

    /// A consumer-paced source whose every read takes 2 s of the clock and then waits for the
    /// test: a replay decoding on a loaded machine (`host`), or a stepped camera that stalls.
    struct SlowRead {
        clock: Arc<ManualClock>,
        host: bool,
        inside: mpsc::Sender<()>,
        release: mpsc::Receiver<()>,
        seq: u64,
    }

    impl RgbdSource for SlowRead {
        fn describe(&self) -> String {
            "slow read".into()
        }

        fn next_frame(&mut self) -> Result<RgbdFrame, CameraError> {
            self.clock.advance(Duration::from_secs(2));
            let _ = self.inside.send(());
            let _ = self.release.recv();
            self.seq += 1;
            Ok(RgbdFrame {
                seq: self.seq,
                stamp: self.clock.now(),
                color: image::RgbImage::new(4, 4),
                depth: DepthImage::new(4, 4),
                intrinsics: Intrinsics::new(4.0, 4.0, 2.0, 2.0, 4, 4),
                depth_edge_px: 0.0,
                depth_sigma_per_m2: 0.0,
            })
        }

        fn paced_by_consumer(&self) -> bool {
            true
        }

        fn read_is_host_work(&self) -> bool {
            self.host
        }
    }

    /// Whether the camera looks stale (limit 0.5 s) while the source is inside its second
    /// read, 2 s of the clock after the pipeline took the first frame.
    fn stale_during_second_read(host: bool) -> bool {
        let clock = Arc::new(ManualClock::new());
        let (inside_tx, inside) = mpsc::channel();
        let (release, release_rx) = mpsc::channel();
        let mut source = Some(SlowRead {
            clock: clock.clone(),
            host,
            inside: inside_tx,
            release: release_rx,
            seq: 0,
        });
        let factory: SourceFactory = Box::new(move || match source.take() {
            Some(s) => Ok(Box::new(s) as Box<dyn RgbdSource>),
            None => Err(CameraError::Closed {
                source_name: "slow read".into(),
                reason: "opened once".into(),
            }),
        });
        let slot = Arc::new(LatestSlot::new());
        let health = Arc::new(Mutex::new(CameraHealth::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (slot, health, stop) = (slot.clone(), health.clone(), stop.clone());
            let clock: Arc<dyn Clock> = clock.clone();
            std::thread::spawn(move || run(factory, slot, health, stop, clock))
        };
        inside.recv().unwrap();
        release.send(()).unwrap();
        let first = slot.take(Duration::from_secs(30)).expect("the first frame");
        assert_eq!(first.seq, 1);
        health.lock().unwrap().taken = Some(clock.now());
        // The capture thread is now blocked in the second read, 2 s of the clock on.
        inside.recv().unwrap();
        let stale = health
            .lock()
            .unwrap()
            .stale(clock.now(), Duration::from_millis(500));
        stop.store(true, Ordering::Relaxed);
        release.send(()).unwrap();
        thread.join().unwrap();
        stale
    }

    #[test]
    fn a_replay_decoding_slowly_is_not_a_stale_camera_but_a_stalled_camera_is() {
        assert!(
            !stale_during_second_read(true),
            "a slow decode made it stale"
        );
        assert!(stale_during_second_read(false), "a 2 s stall was not stale");
    }
}
