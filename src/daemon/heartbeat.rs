//! The heartbeat (register 0): +1 each second of the daemon clock while the pipeline worker
//! is alive — its loop turns, or it works on a step that is not stuck — so a PLC can tell a
//! living appliance from a hung one.

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use crate::camera::Clock;
use crate::plc::registers::{InputImage, Snapshot, WordOrder};
use crate::plc::server::PlcState;

/// A step longer than this (of the daemon clock) counts as a stuck pipeline: the heartbeat
/// stops until it ends.
const STUCK: Duration = Duration::from_secs(5);

/// Whether the worker is alive: its loop turns (at least every 100 ms while idle), or it is
/// inside a step that began less than [`STUCK`] ago (a registration may take over a second
/// on a loaded machine; that is work, not a hang).
#[derive(Debug, Default)]
pub(super) struct Liveness {
    turns: AtomicU64,
    /// Clock time in ms + 1 when the running step began; 0 between steps.
    step_since: AtomicU64,
}

impl Liveness {
    pub(super) fn turn(&self) {
        self.turns.fetch_add(1, Ordering::Relaxed);
    }

    pub(super) fn begin_step(&self, now: Duration) {
        self.step_since
            .store(now.as_millis() as u64 + 1, Ordering::Relaxed);
    }

    pub(super) fn end_step(&self) {
        self.step_since.store(0, Ordering::Relaxed);
    }

    /// Whether the worker made progress since `*seen` turns (updated), or works on a step
    /// that is not stuck at `now`.
    fn alive(&self, seen: &mut u64, now: Duration) -> bool {
        let turns = self.turns.load(Ordering::Relaxed);
        let since = self.step_since.load(Ordering::Relaxed);
        let turned = turns != *seen;
        *seen = turns;
        turned || (since != 0 && now.saturating_sub(Duration::from_millis(since - 1)) < STUCK)
    }
}

/// Advances register 0 once a second of `clock` while the worker is alive ([`Liveness`];
/// checked every 50 ms of real time; a clock that jumps ahead gives one beat, not a burst).
pub(super) fn heartbeat(
    snapshot: &Mutex<Snapshot>,
    plc: &PlcState,
    order: WordOrder,
    alive: &Liveness,
    stop: &AtomicBool,
    clock: &dyn Clock,
) {
    const BEAT: Duration = Duration::from_secs(1);
    let mut seen = alive.turns.load(Ordering::Relaxed);
    let mut next = clock.now() + BEAT;
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(50));
        let now = clock.now();
        if now < next {
            continue;
        }
        next = (next + BEAT).max(now);
        if !alive.alive(&mut seen, now) {
            // The worker is stuck: no heartbeat.
            continue;
        }
        let mut s = snapshot.lock().unwrap_or_else(|p| p.into_inner());
        s.heartbeat = s.heartbeat.wrapping_add(1);
        plc.publish(InputImage::encode(&s, order));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alive_while_the_loop_turns_or_a_step_is_young_stuck_otherwise() {
        let l = Liveness::default();
        let mut seen = 0;
        let t = Duration::from_secs;
        assert!(!l.alive(&mut seen, t(1)), "no turn, no step");
        l.turn();
        assert!(l.alive(&mut seen, t(2)));
        assert!(!l.alive(&mut seen, t(3)), "the same turns again");
        l.begin_step(t(3));
        assert!(l.alive(&mut seen, t(4)), "a step of 1 s is work");
        assert!(l.alive(&mut seen, t(7)));
        assert!(!l.alive(&mut seen, t(8)), "a step of 5 s is stuck");
        l.end_step();
        l.turn();
        assert!(l.alive(&mut seen, t(9)));
    }
}
