//! Camera faults on demand: a wrapper around any [`RgbdSource`] that stalls, stops delivering,
//! delivers corrupt frames, changes resolution or disconnects at given frames — what real
//! USB RGB-D cameras do on a factory line, so the daemon's camera health is tested without one.

use std::sync::Arc;
use std::time::Duration;

use superpose::camera::{CameraError, Clock, RgbdSource};
use superpose::frame::RgbdFrame;
use superpose::imaging::DepthImage;

/// One fault, starting when the wrapper has delivered `at` frames.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fault {
    /// `next_frame` blocks for this long of the clock once (a USB stall), then frames resume.
    Stall {
        /// Frames delivered before.
        at: u64,
        /// How long.
        duration: Duration,
    },
    /// No frames for this long of the clock: every call times out after 100 ms of real time
    /// (a stopped stream).
    Stop {
        /// Frames delivered before.
        at: u64,
        /// How long.
        duration: Duration,
    },
    /// `count` corrupt frames: alternately a decode error and a depth buffer of the wrong size.
    Corrupt {
        /// Frames delivered before.
        at: u64,
        /// How many.
        count: u64,
    },
    /// From here on frames are half the size (colour, depth and intrinsics).
    HalfResolution {
        /// Frames delivered before.
        at: u64,
    },
    /// The device goes away once (`Closed`); the source must be reopened.
    Disconnect {
        /// Frames delivered before.
        at: u64,
    },
}

impl Fault {
    fn at(&self) -> u64 {
        match *self {
            Fault::Stall { at, .. }
            | Fault::Stop { at, .. }
            | Fault::Corrupt { at, .. }
            | Fault::HalfResolution { at }
            | Fault::Disconnect { at } => at,
        }
    }
}

/// A source with a fault schedule. Stalls and stops last a duration of its [`Clock`]: with
/// the system clock they are real time, with a manual clock they last until the test moves
/// the clock on (the source waits for it, it never moves the clock itself).
pub struct FaultySource<S> {
    inner: S,
    faults: Vec<Fault>,
    clock: Arc<dyn Clock>,
    delivered: u64,
    stop_until: Option<Duration>,
    corrupt_left: u64,
    half: bool,
}

impl<S: RgbdSource> FaultySource<S> {
    /// Wraps `inner` with `faults` (any order), timed on `clock`.
    pub fn new(inner: S, mut faults: Vec<Fault>, clock: Arc<dyn Clock>) -> Self {
        faults.sort_by_key(|f| std::cmp::Reverse(f.at()));
        FaultySource {
            inner,
            faults,
            clock,
            delivered: 0,
            stop_until: None,
            corrupt_left: 0,
            half: false,
        }
    }

    /// Good frames delivered so far.
    pub fn delivered(&self) -> u64 {
        self.delivered
    }
}

fn halve(frame: RgbdFrame) -> RgbdFrame {
    let k = frame.intrinsics;
    let (w, h) = (k.width / 2, k.height / 2);
    let color = image::imageops::resize(&frame.color, w, h, image::imageops::FilterType::Nearest);
    let mut depth = DepthImage::new(w, h);
    for y in 0..h {
        for x in 0..w {
            depth.data[(y * w + x) as usize] = frame.depth.data[(2 * y * k.width + 2 * x) as usize];
        }
    }
    let intrinsics = superpose::geometry::Intrinsics::new(
        k.fx / 2.0,
        k.fy / 2.0,
        (k.cx + 0.5) / 2.0 - 0.5,
        (k.cy + 0.5) / 2.0 - 0.5,
        w,
        h,
    );
    RgbdFrame {
        color,
        depth,
        intrinsics,
        ..frame
    }
}

impl<S: RgbdSource> RgbdSource for FaultySource<S> {
    fn describe(&self) -> String {
        format!(
            "{} with {} scheduled faults",
            self.inner.describe(),
            self.faults.len()
        )
    }

    fn paced_by_consumer(&self) -> bool {
        self.inner.paced_by_consumer()
    }

    fn read_is_host_work(&self) -> bool {
        self.inner.read_is_host_work()
    }

    fn next_frame(&mut self) -> Result<RgbdFrame, CameraError> {
        let name = || "hw_sim faulty camera".to_string();
        if let Some(until) = self.stop_until {
            if self.clock.now() < until {
                std::thread::sleep(Duration::from_millis(100));
                return Err(CameraError::Timeout {
                    source_name: name(),
                    waited_ms: 100,
                });
            }
            self.stop_until = None;
        }
        while self.faults.last().is_some_and(|f| f.at() <= self.delivered) {
            match self.faults.pop().expect("checked") {
                Fault::Stall { duration, .. } => {
                    let until = self.clock.now() + duration;
                    while self.clock.now() < until {
                        std::thread::sleep(Duration::from_millis(5));
                    }
                }
                Fault::Stop { duration, .. } => {
                    self.stop_until = Some(self.clock.now() + duration);
                    return self.next_frame();
                }
                Fault::Corrupt { count, .. } => self.corrupt_left = count,
                Fault::HalfResolution { .. } => self.half = true,
                Fault::Disconnect { .. } => {
                    return Err(CameraError::Closed {
                        source_name: name(),
                        reason: "device disconnected (simulated)".into(),
                    });
                }
            }
        }
        let mut frame = self.inner.next_frame()?;
        if self.corrupt_left > 0 {
            self.corrupt_left -= 1;
            if self.corrupt_left.is_multiple_of(2) {
                return Err(CameraError::BadFrame {
                    source_name: name(),
                    seq: frame.seq,
                    reason: "truncated buffer (simulated)".into(),
                });
            }
            frame.depth.data.truncate(frame.depth.data.len() / 2);
            return Ok(frame);
        }
        self.delivered += 1;
        Ok(if self.half { halve(frame) } else { frame })
    }
}
