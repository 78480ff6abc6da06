//! `eval --realtime`: the scene played at its recorded rate against a pipeline that takes time
//! (issue 13). Frames arrive every `1/fps`; the pipeline, when free, takes the latest frame
//! that has arrived, as the daemon's latest-frame slot does, and frames that arrive while it
//! works are dropped. A frame's cost is its measured processing time, or a declared cost model
//! for reproducible runs.
//!
//! The PLC reads once per frame period, just before the next frame arrives, and holds the
//! latest result published by then. Each read is scored: while the part is visible, the held
//! pose against the ground truth of the frame it was computed on (a result carries its frame's
//! capture time and sequence, which is how a PLC uses it); a held pose is wrong (ADD-S over
//! 0.2 d, or a pose of a part absent from its frame) on every read that returns it.

use serde::Serialize;

use super::Percentiles;
use super::metrics;
use crate::geometry::PoseCo;
use crate::pipeline::Step;

/// What a frame costs the pipeline.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CostModel {
    /// The measured wall time of the frame's processing.
    Measured,
    /// Declared: a frame that ran a registration or a search costs `search_ms`, any other
    /// `track_ms`.
    Declared {
        /// Tracked (or idle) frame, ms.
        track_ms: f64,
        /// Frame with a registration or a search, ms.
        search_ms: f64,
    },
}

impl std::str::FromStr for CostModel {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "measured" {
            return Ok(CostModel::Measured);
        }
        let bad =
            || format!("--realtime {s:?}: expected `measured` or `TRACK_MS,SEARCH_MS` (e.g. 8,60)");
        let (a, b) = s.split_once(',').ok_or_else(bad)?;
        let parse = |v: &str| {
            v.trim()
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite() && *x >= 0.0)
                .ok_or_else(bad)
        };
        Ok(CostModel::Declared {
            track_ms: parse(a)?,
            search_ms: parse(b)?,
        })
    }
}

impl CostModel {
    /// The cost of `step`, whose processing took `measured_ms`.
    pub fn cost_ms(&self, step: &Step, measured_ms: f64) -> f64 {
        match *self {
            CostModel::Measured => measured_ms,
            CostModel::Declared {
                track_ms,
                search_ms,
            } => {
                let t = step.timings;
                if t.register.is_some() || t.matching.is_some() {
                    search_ms
                } else {
                    track_ms
                }
            }
        }
    }

    fn describe(&self) -> String {
        match self {
            CostModel::Measured => "measured".into(),
            CostModel::Declared {
                track_ms,
                search_ms,
            } => format!("declared: {track_ms} ms a tracked frame, {search_ms} ms a search"),
        }
    }
}

/// The real-time block of the report.
#[derive(Clone, Debug, Serialize)]
pub struct RealtimeReport {
    /// How frames were costed.
    pub cost_model: String,
    /// Frames the pipeline processed.
    pub frames_processed: usize,
    /// Frames that arrived while it was busy and were replaced by a newer one.
    pub frames_dropped: usize,
    /// PLC reads (one per frame).
    pub reads: usize,
    /// Reads with the part visible.
    pub reads_with_gt: usize,
    /// Of those, reads holding a pose within 0.1 d (ADD-S) of its frame's truth.
    #[serde(rename = "adds_accuracy_0.1d")]
    pub adds_accuracy: f64,
    /// Reads holding a wrong pose (ADD-S > 0.2 d, or a pose of an absent part).
    pub wrong_pose_reads: usize,
    /// Age of the held result at the read (read time − its frame's capture time), ms.
    pub result_age_ms: Percentiles,
}

/// A published result as the PLC holds it.
#[derive(Clone, Copy)]
struct Held {
    pose: Option<PoseCo>,
    truth: Option<PoseCo>,
    captured_s: f64,
}

/// The recorded clock, the busy pipeline and the PLC's reads.
pub(super) struct Realtime {
    cost: CostModel,
    period_s: f64,
    points: Vec<nalgebra::Point3<f32>>,
    d: f64,
    /// When the pipeline is free again, seconds on the recorded timeline.
    busy_until: f64,
    /// Results not yet read: (publication time, result), oldest first.
    pending: std::collections::VecDeque<(f64, Held)>,
    held: Option<Held>,
    processed: usize,
    dropped: usize,
    errors: Vec<f64>,
    wrong: usize,
    ages: Vec<f64>,
}

impl Realtime {
    pub fn new(cost: CostModel, fps: f64, points: Vec<nalgebra::Point3<f32>>, d: f64) -> Self {
        Realtime {
            cost,
            period_s: 1.0 / fps,
            points,
            d,
            busy_until: 0.0,
            pending: Default::default(),
            held: None,
            processed: 0,
            dropped: 0,
            errors: Vec::new(),
            wrong: 0,
            ages: Vec::new(),
        }
    }

    /// Whether frame `n` is taken by the pipeline: it is dropped when the pipeline is still
    /// busy when frame `n + 1` arrives.
    pub fn takes(&mut self, n: usize) -> bool {
        let next = (n + 1) as f64 * self.period_s;
        let take = self.busy_until < next;
        if !take {
            self.dropped += 1;
        }
        take
    }

    /// Frame `n` was processed into `step` in `measured_ms`; `truth` is its ground truth.
    pub fn processed(&mut self, n: usize, step: &Step, measured_ms: f64, truth: Option<PoseCo>) {
        let arrival = n as f64 * self.period_s;
        let start = arrival.max(self.busy_until);
        let done = start + self.cost.cost_ms(step, measured_ms) / 1e3;
        self.busy_until = done;
        self.processed += 1;
        self.pending.push_back((
            done,
            Held {
                pose: step.pose.map(|p| p.0),
                truth,
                captured_s: arrival,
            },
        ));
    }

    /// The PLC's read after frame `n` (just before frame `n + 1` arrives); `visible` is
    /// whether the part is visible in frame `n`.
    pub fn read(&mut self, n: usize, visible: bool) {
        let at = (n + 1) as f64 * self.period_s;
        while let Some(&(done, held)) = self.pending.front()
            && done <= at + 1e-9
        {
            self.held = Some(held);
            self.pending.pop_front();
        }
        let held = self.held;
        if let Some(h) = held {
            self.ages.push((at - h.captured_s) * 1e3);
        }
        let pose = held.and_then(|h| h.pose.map(|p| (p, h.truth)));
        let error = pose.map(|(p, truth)| truth.map(|g| metrics::adds(&self.points, &p, &g)));
        if let Some(e) = error
            && e.is_none_or(|e| e > 0.2 * self.d)
        {
            self.wrong += 1;
        }
        if visible {
            self.errors.push(error.flatten().unwrap_or(f64::INFINITY));
        }
    }

    pub fn report(&self, reads: usize) -> RealtimeReport {
        RealtimeReport {
            cost_model: self.cost.describe(),
            frames_processed: self.processed,
            frames_dropped: self.dropped,
            reads,
            reads_with_gt: self.errors.len(),
            adds_accuracy: metrics::accuracy(&self.errors, 0.1 * self.d),
            wrong_pose_reads: self.wrong,
            result_age_ms: Percentiles::of(&self.ages),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::{Phase, Step};

    #[test]
    fn cost_models_parse_or_say_what_is_expected() {
        assert_eq!("measured".parse::<CostModel>(), Ok(CostModel::Measured));
        assert_eq!(
            "8,60".parse::<CostModel>(),
            Ok(CostModel::Declared {
                track_ms: 8.0,
                search_ms: 60.0
            })
        );
        for bad in ["", "8", "8,x", "-1,5", "fast"] {
            let e = bad.parse::<CostModel>().unwrap_err();
            assert!(e.contains("TRACK_MS,SEARCH_MS"), "{e}");
        }
    }

    #[test]
    fn a_busy_pipeline_takes_the_latest_frame_and_reads_hold_the_last_result() {
        // 30 fps, 50.0 ms a frame: frame 0 [0, 50], frame 1 (33.3) [50, 100], frame 2
        // (66.7) dropped (frame 3 arrives at 100 as the pipeline frees), frame 3 [100, 150].
        let cost = CostModel::Declared {
            track_ms: 50.0,
            search_ms: 50.0,
        };
        let mut rt = Realtime::new(cost, 30.0, vec![nalgebra::Point3::origin()], 0.05);
        let step = Step::nothing(Phase::Tracking);
        let mut taken = Vec::new();
        for n in 0..4 {
            if rt.takes(n) {
                taken.push(n);
                rt.processed(n, &step, 1.0, None);
            }
            rt.read(n, false);
        }
        assert_eq!(taken, vec![0, 1, 3]);
        let r = rt.report(4);
        assert_eq!((r.frames_processed, r.frames_dropped), (3, 1));
        // Reads at 33.3 (nothing yet), 66.7 (frame 0's, 66.7 ms old), 100 (frame 1's, 66.7),
        // 133.3 (frame 1's, 100).
        assert_eq!(r.result_age_ms.count, 3);
        assert!((r.result_age_ms.p50.unwrap() - 200.0 / 3.0).abs() < 1e-6);
    }
}
