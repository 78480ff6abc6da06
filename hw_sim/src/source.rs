//! The simulator as a live camera: [`SimSource`] implements superpose's `RgbdSource`, paced by
//! a [`Clock`] (the system clock for the daemon, a manual clock for tests), looping its run.

use std::sync::Arc;

use superpose::camera::{CameraError, Clock, RgbdFrame, RgbdSource};

use crate::scene::{SimFrame, Simulation};

/// A live RGB-D source backed by a [`Simulation`].
pub struct SimSource {
    sim: Simulation,
    clock: Arc<dyn Clock>,
    next: u32,
    last: Option<SimFrame>,
}

impl SimSource {
    /// Frames of `sim`, one every 1/30 s of `clock`, starting at frame 0.
    pub fn new(sim: Simulation, clock: Arc<dyn Clock>) -> Self {
        SimSource {
            sim,
            clock,
            next: 0,
            last: None,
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
        format!(
            "hw_sim {} ({}×{} @ 30 fps, {} frames looped)",
            self.sim.scenario, k.width, k.height, self.sim.frames
        )
    }

    fn next_frame(&mut self) -> Result<RgbdFrame, CameraError> {
        let index = self.next;
        self.next = self.next.wrapping_add(1);
        let frame = self.sim.frame(index);
        self.clock.sleep_until(frame.stamp);
        let out = frame.rgbd();
        self.last = Some(frame);
        Ok(out)
    }
}
