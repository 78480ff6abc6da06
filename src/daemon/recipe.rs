//! Recipes (`[[part]]`): every part's pipeline is built at start, with its stored reference;
//! command 13 switches to recipe N (register 201), swapping in its pipeline, its click, its
//! grasps and its reference state. Nothing is loaded or written on a switch, and a part
//! switched away from keeps its reference for when it comes back; its old track is not
//! trusted then: it registers afresh on the next frame.

use super::worker::Worker;
use crate::pipeline::Pipeline;
use crate::plc::registers::{CommandResult, InputImage, TriggerStatus};
use crate::robot::pick::PickSettings;

/// A recipe not in use.
pub(super) struct Parked {
    /// `[[part]] name`.
    pub(super) name: String,
    /// Its pipeline (`None` for the one in use: the worker holds it).
    pub(super) pipeline: Option<Pipeline>,
    /// Its click.
    pub(super) enroll_point: Option<(f64, f64)>,
    /// Its grasps.
    pub(super) pick: Option<PickSettings>,
    /// Why its stored reference was ignored at start, if it was.
    pub(super) reference_fault: Option<String>,
}

impl Worker {
    /// Command 13: recipe `n` (1-based) in use from the next frame on.
    pub(super) fn switch_recipe(&mut self, n: u16) -> CommandResult {
        let k = n as usize;
        if k == 0 || k > self.recipes.len() {
            tracing::warn!(
                "command: recipe {n} in 201: the config has {} (1-{}); rejected",
                self.recipes.len(),
                self.recipes.len()
            );
            return CommandResult::Rejected;
        }
        let to = k - 1;
        if to == self.recipe {
            return CommandResult::Ok;
        }
        let Some(pipeline) = self.recipes[to].pipeline.take() else {
            return CommandResult::Failed;
        };
        let from = self.recipe;
        let parked = &mut self.recipes[from];
        parked.pipeline = Some(std::mem::replace(&mut self.pipeline, pipeline));
        // Its part's index and reference's features, if this is their first use, without
        // holding up the next frame.
        self.pipeline.prepare_in_background();
        parked.enroll_point = self.enroll_point;
        parked.pick = self.pick.take();
        parked.reference_fault = self.reference_fault.take();
        let next = &mut self.recipes[to];
        self.enroll_point = next.enroll_point;
        self.pick = next.pick.take();
        self.reference_fault = next.reference_fault.take();
        self.recipe = to;
        self.reregister_pending = true;
        self.last_enroll_try = None;
        self.replace_trigger(Default::default());
        self.show_reference();
        tracing::info!("recipe {n} ({}) in use", self.recipes[to].name);
        let mut s = self.snapshot.lock().unwrap_or_else(|p| p.into_inner());
        s.recipe = to as u16;
        // The pose of the other part is no pose of this one, nor its trigger's result.
        s.status.pose_valid = false;
        s.status.tracking = false;
        s.pick = None;
        s.trigger = TriggerStatus {
            mode: s.trigger.mode,
            ready: s.trigger.mode && s.status.camera_ok,
            ..TriggerStatus::default()
        };
        self.plc.publish(InputImage::encode(&s, self.order));
        CommandResult::Ok
    }
}
