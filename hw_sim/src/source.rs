//! The simulator as a live camera: [`SimSource`] implements superpose's `RgbdSource`, paced by
//! a [`Clock`] (the system clock for the daemon, a manual clock for tests), looping its run.
//!
//! [`SimSource::stepped`] is the deterministic form tests drive: it hands out one frame per
//! permit of a [`Gate`] and waits for its consumer (the daemon reads it only when the pipeline
//! took the last frame), so the frames the pipeline sees are the same on any machine. Its
//! `every` stands in for a pipeline slower than the camera: with `every = 3` the camera's
//! clock runs three frames per frame handed out, and the two in between are the ones a live
//! camera would have overwritten in the latest-frame slot while the pipeline was busy.

use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use superpose::camera::{CameraError, Clock, RgbdSource};
use superpose::frame::RgbdFrame;

use crate::scene::{SimFrame, Simulation};

/// Permits for a stepped source: a test allows frames, the source hands out one per permit.
#[derive(Clone, Debug, Default)]
pub struct Gate {
    permits: Arc<(Mutex<u64>, Condvar)>,
}

impl Gate {
    /// A gate with no permits.
    pub fn new() -> Self {
        Self::default()
    }

    /// Allows `n` more frames.
    pub fn allow(&self, n: u64) {
        let (m, c) = &*self.permits;
        *m.lock().unwrap_or_else(|p| p.into_inner()) += n;
        c.notify_all();
    }

    /// Takes a permit, waiting up to `timeout`; whether one was taken.
    fn take(&self, timeout: Duration) -> bool {
        let (m, c) = &*self.permits;
        let g = m.lock().unwrap_or_else(|p| p.into_inner());
        let (mut g, _) = c
            .wait_timeout_while(g, timeout, |n| *n == 0)
            .unwrap_or_else(|p| p.into_inner());
        if *g == 0 {
            return false;
        }
        *g -= 1;
        true
    }
}

/// Time between two frames of the simulated camera.
fn frame_period() -> Duration {
    Duration::from_secs_f64(1.0 / crate::scenario::FPS)
}

/// A live RGB-D source backed by a [`Simulation`].
pub struct SimSource {
    sim: Simulation,
    clock: Arc<dyn Clock>,
    next: u32,
    last: Option<SimFrame>,
    /// Stepped mode: the gate and the camera frames per frame handed out.
    stepped: Option<(Gate, u32)>,
}

impl SimSource {
    /// Frames of `sim`, one every 1/30 s of `clock`, starting at frame 0.
    pub fn new(sim: Simulation, clock: Arc<dyn Clock>) -> Self {
        SimSource {
            sim,
            clock,
            next: 0,
            last: None,
            stepped: None,
        }
    }

    /// Frames `every − 1`, `2·every − 1`, … of `sim`, one per permit of `gate`, each when
    /// `clock` reaches its time (a manual clock jumps there), paced by the consumer.
    pub fn stepped(sim: Simulation, clock: Arc<dyn Clock>, gate: Gate, every: u32) -> Self {
        SimSource {
            stepped: Some((gate, every.max(1))),
            ..Self::new(sim, clock)
        }
    }

    /// Ground truth of the frame returned last.
    pub fn last_frame(&self) -> Option<&SimFrame> {
        self.last.as_ref()
    }
}

impl RgbdSource for SimSource {
    fn describe(&self) -> String {
        let k = self.sim.intrinsics;
        let mode = match &self.stepped {
            Some((_, every)) => format!(", stepped, every {every}. frame"),
            None => String::new(),
        };
        format!(
            "hw_sim {} ({}×{} @ 30 fps, {} frames looped{mode})",
            self.sim.scenario, k.width, k.height, self.sim.frames
        )
    }

    fn next_frame(&mut self) -> Result<RgbdFrame, CameraError> {
        let Some((gate, every)) = &self.stepped else {
            let frame = self.sim.frame(self.next);
            self.next = self.next.wrapping_add(1);
            self.clock.sleep_until(frame.stamp);
            let out = frame.rgbd();
            self.last = Some(frame);
            return Ok(out);
        };
        if !gate.take(Duration::from_millis(100)) {
            return Err(CameraError::Timeout {
                source_name: "hw_sim stepped".into(),
                waited_ms: 100,
            });
        }
        // The camera runs `every` periods per frame handed out, from wherever the clock
        // stands (a test that moves the clock on has paused the camera that long).
        let every = *every;
        let index = self.next.wrapping_add(every - 1);
        self.next = self.next.wrapping_add(every);
        let frame = self.sim.frame(index);
        let due = if index + 1 == every {
            frame.stamp
        } else {
            self.clock.now() + frame_period().mul_f64(every as f64)
        };
        self.clock.sleep_until(due);
        let mut out = frame.rgbd();
        out.stamp = self.clock.now();
        self.last = Some(frame);
        Ok(out)
    }

    fn paced_by_consumer(&self) -> bool {
        self.stepped.is_some()
    }
}
