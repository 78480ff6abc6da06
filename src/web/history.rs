//! The last minutes of the pipeline for the page's plots: one bucket per second of the daemon
//! clock (frames processed, poses published, mean confidence, mean and worst latency),
//! bounded by the time it reaches back.

use std::collections::VecDeque;
use std::time::Duration;

use serde::Serialize;

/// One processed frame, as the worker reports it.
#[derive(Clone, Copy, Debug)]
pub struct Sample {
    /// When it was processed (daemon clock).
    pub at: Duration,
    /// Its published pose's confidence; `None`: no valid pose.
    pub confidence: Option<f32>,
    /// Capture → publish, ms.
    pub latency_ms: f64,
}

/// One second of the history.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Second {
    /// The second (daemon clock, whole seconds since start).
    pub t_s: u64,
    /// Frames processed in it (the pipeline rate).
    pub frames: u32,
    /// Frames with a valid pose.
    pub poses: u32,
    /// Mean confidence of those poses (0 without any).
    pub confidence: f32,
    /// Mean latency, ms.
    pub latency_ms: f64,
    /// Worst latency, ms.
    pub latency_max_ms: f64,
}

/// Seconds, oldest first, reaching back `span`.
#[derive(Debug)]
pub struct History {
    span: u64,
    seconds: VecDeque<Second>,
}

impl History {
    /// An empty history reaching back `span` (whole seconds).
    pub fn new(span: Duration) -> Self {
        History {
            span: span.as_secs().max(1),
            seconds: VecDeque::new(),
        }
    }

    /// Adds a frame; seconds older than the span before it are dropped.
    pub fn push(&mut self, s: Sample) {
        let t_s = s.at.as_secs();
        if self.seconds.back().is_none_or(|b| b.t_s < t_s) {
            self.seconds.push_back(Second {
                t_s,
                ..Second::default()
            });
        }
        // A sample older than the newest second (a clock that stepped back) joins it.
        let b = self.seconds.back_mut().expect("pushed above");
        let n = b.frames as f64;
        b.latency_ms = (b.latency_ms * n + s.latency_ms) / (n + 1.0);
        b.latency_max_ms = b.latency_max_ms.max(s.latency_ms);
        b.frames += 1;
        if let Some(c) = s.confidence {
            b.confidence = (b.confidence * b.poses as f32 + c) / (b.poses + 1) as f32;
            b.poses += 1;
        }
        while self
            .seconds
            .front()
            .is_some_and(|f| f.t_s + self.span <= t_s)
        {
            self.seconds.pop_front();
        }
    }

    /// The seconds, oldest first.
    pub fn seconds(&self) -> impl Iterator<Item = Second> + '_ {
        self.seconds.iter().copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(ms: u64, confidence: Option<f32>, latency_ms: f64) -> Sample {
        Sample {
            at: Duration::from_millis(ms),
            confidence,
            latency_ms,
        }
    }

    #[test]
    fn frames_fall_into_their_second_and_old_seconds_go() {
        let mut h = History::new(Duration::from_secs(3));
        h.push(at(100, Some(0.8), 10.0));
        h.push(at(900, None, 30.0));
        h.push(at(1500, Some(0.6), 20.0));
        let s: Vec<Second> = h.seconds().collect();
        assert_eq!(s.len(), 2);
        assert_eq!((s[0].t_s, s[0].frames, s[0].poses), (0, 2, 1));
        assert!((s[0].confidence - 0.8).abs() < 1e-6);
        assert!((s[0].latency_ms - 20.0).abs() < 1e-9);
        assert_eq!(s[0].latency_max_ms, 30.0);
        // Seconds 0 and 1 are more than 3 s before second 4.
        h.push(at(4200, Some(0.9), 5.0));
        let s: Vec<u64> = h.seconds().map(|b| b.t_s).collect();
        assert_eq!(s, vec![4]);
    }
}
