//! The daemon's counters and latency histograms, and their Prometheus text exposition
//! (`GET /metrics`, format 0.0.4).
//!
//! The worker counts (atomics, no lock on the frame path); the web server renders on request
//! together with the latest [`Snapshot`], the camera's fault counts and the Modbus server's.

use std::fmt::Write;
use std::sync::atomic::{AtomicU64, Ordering};

use super::capture::{CameraFault, CameraHealth};
use crate::pipeline::{Event, Step};
use crate::plc::registers::{Snapshot, State};
use crate::plc::server::PlcState;

/// Upper bounds of the latency buckets, seconds (the last, `+Inf`, is implied).
pub const BUCKETS_S: [f64; 12] = [
    0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0,
];

/// A latency histogram: counts per bucket (not cumulative; the exposition sums them) and the
/// sum in microseconds.
#[derive(Debug, Default)]
pub struct Histogram {
    buckets: [AtomicU64; BUCKETS_S.len() + 1],
    sum_us: AtomicU64,
}

impl Histogram {
    /// Counts one observation of `ms` milliseconds.
    pub fn observe_ms(&self, ms: f64) {
        let s = ms.max(0.0) / 1e3;
        let i = BUCKETS_S
            .iter()
            .position(|&b| s <= b)
            .unwrap_or(BUCKETS_S.len());
        self.buckets[i].fetch_add(1, Ordering::Relaxed);
        self.sum_us
            .fetch_add((ms.max(0.0) * 1e3).round() as u64, Ordering::Relaxed);
    }

    fn write(&self, out: &mut String, name: &str, labels: &str) {
        let mut cumulative = 0;
        for (i, b) in self.buckets.iter().enumerate() {
            cumulative += b.load(Ordering::Relaxed);
            let le = BUCKETS_S
                .get(i)
                .map_or_else(|| "+Inf".to_string(), |b| b.to_string());
            let _ = writeln!(out, "{name}_bucket{{{labels},le=\"{le}\"}} {cumulative}");
        }
        let sum = self.sum_us.load(Ordering::Relaxed) as f64 / 1e6;
        let _ = writeln!(out, "{name}_sum{{{labels}}} {sum}");
        let _ = writeln!(out, "{name}_count{{{labels}}} {cumulative}");
    }
}

/// The stages whose latency is measured, in the order of [`Metrics::stages`].
pub const STAGES: [&str; 5] = ["matching", "segment", "register", "track", "total"];

/// What the daemon counts since start.
#[derive(Debug, Default)]
pub struct Metrics {
    /// Frames the pipeline processed.
    pub frames: AtomicU64,
    /// Camera frames the pipeline never saw.
    pub dropped: AtomicU64,
    /// Frames with a valid pose published.
    pub poses: AtomicU64,
    /// Poses found and refused by the verification (never published).
    pub refused: AtomicU64,
    /// Tracking losses.
    pub losses: AtomicU64,
    /// Registrations that ended a loss (the part found again).
    pub reacquisitions: AtomicU64,
    /// Enrollments (a click).
    pub enrollments: AtomicU64,
    /// Stage latencies, by [`STAGES`].
    pub stages: [Histogram; 5],
    /// HTTP requests the web server answered.
    pub web_requests: AtomicU64,
    /// Set by a loss, cleared by the registration that ends it.
    lost: std::sync::atomic::AtomicBool,
}

impl Metrics {
    /// Counts one processed frame: its step, the frames missed before it and its total
    /// latency (capture → publish, ms).
    pub fn count_step(&self, step: &Step, dropped: u64, total_ms: f64) {
        let add = |c: &AtomicU64| {
            c.fetch_add(1, Ordering::Relaxed);
        };
        add(&self.frames);
        self.dropped.fetch_add(dropped, Ordering::Relaxed);
        if step.pose.is_some() {
            add(&self.poses);
        }
        if step.refused.is_some() {
            add(&self.refused);
        }
        if step.lost {
            add(&self.losses);
            self.lost.store(true, Ordering::Relaxed);
        }
        match step.event {
            Event::Enrolled => {
                add(&self.enrollments);
                self.lost.store(false, Ordering::Relaxed);
            }
            Event::Registered if self.lost.swap(false, Ordering::Relaxed) => {
                add(&self.reacquisitions)
            }
            _ => {}
        }
        let t = &step.timings;
        for (h, ms) in
            self.stages
                .iter()
                .zip([t.matching, t.segment, t.register, t.track, Some(total_ms)])
        {
            if let Some(ms) = ms {
                h.observe_ms(ms);
            }
        }
    }

    /// The Prometheus text exposition of the counters, `s` (the latest result), the camera's
    /// fault counts, the Modbus server's and the MQTT client's.
    pub fn render(
        &self,
        s: &Snapshot,
        camera: &CameraHealth,
        plc: &PlcState,
        mqtt: Option<&crate::mqtt::MqttCounters>,
    ) -> String {
        let mut out = String::with_capacity(8 * 1024);
        let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
        let mut counter = |name: &str, help: &str, v: u64| {
            let _ = writeln!(
                out,
                "# HELP {name} {help}\n# TYPE {name} counter\n{name} {v}"
            );
        };
        counter(
            "superpose_frames_processed_total",
            "Frames the pipeline processed.",
            get(&self.frames),
        );
        counter(
            "superpose_frames_dropped_total",
            "Camera frames the pipeline never saw (replaced while it was busy, or lost).",
            get(&self.dropped),
        );
        counter(
            "superpose_poses_published_total",
            "Frames with a verified pose published as valid.",
            get(&self.poses),
        );
        counter(
            "superpose_poses_refused_total",
            "Poses found but refused by the verification (not published).",
            get(&self.refused),
        );
        counter(
            "superpose_losses_total",
            "Tracking losses.",
            get(&self.losses),
        );
        counter(
            "superpose_reacquisitions_total",
            "Registrations that found the part again after a loss.",
            get(&self.reacquisitions),
        );
        counter(
            "superpose_enrollments_total",
            "Enrollments (clicks) that registered the part.",
            get(&self.enrollments),
        );
        counter(
            "superpose_modbus_requests_total",
            "Modbus requests answered.",
            plc.requests.load(Ordering::Relaxed),
        );
        counter(
            "superpose_http_requests_total",
            "HTTP requests answered by the web server.",
            get(&self.web_requests),
        );
        if let Some(m) = mqtt {
            counter(
                "superpose_mqtt_queued_total",
                "MQTT messages handed to the client.",
                get(&m.queued),
            );
            counter(
                "superpose_mqtt_dropped_total",
                "MQTT messages dropped: the queue was full (the broker away).",
                get(&m.dropped),
            );
            counter(
                "superpose_mqtt_connects_total",
                "Connections to the MQTT broker (the first and each reconnect).",
                get(&m.connects),
            );
        }
        let _ = writeln!(
            out,
            "# HELP superpose_camera_faults_total Camera faults since start (a failed reopen counts each retry).\n# TYPE superpose_camera_faults_total counter"
        );
        for kind in CameraFault::ALL {
            let _ = writeln!(
                out,
                "superpose_camera_faults_total{{kind=\"{}\"}} {}",
                kind.label(),
                camera.faults[kind as usize]
            );
        }
        let name = "superpose_stage_latency_seconds";
        let _ = writeln!(
            out,
            "# HELP {name} Stage latency per frame (total: capture to publish).\n# TYPE {name} histogram"
        );
        for (stage, h) in STAGES.iter().zip(&self.stages) {
            h.write(&mut out, name, &format!("stage=\"{stage}\""));
        }
        let mut gauge = |name: &str, help: &str, v: f64| {
            let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} gauge\n{name} {v}");
        };
        gauge(
            "superpose_modbus_clients",
            "Modbus clients connected.",
            plc.clients.load(Ordering::Relaxed) as f64,
        );
        if let Some(m) = mqtt {
            gauge(
                "superpose_mqtt_connected",
                "1 while connected to the MQTT broker.",
                f64::from(u8::from(m.connected.load(Ordering::Relaxed))),
            );
        }
        gauge(
            "superpose_pose_valid",
            "1 while the pose registers hold a verified pose of the current frame.",
            f64::from(u8::from(s.status.pose_valid)),
        );
        gauge(
            "superpose_confidence",
            "Confidence 0..1 of the last pose.",
            f64::from(s.confidence),
        );
        gauge(
            "superpose_pipeline_rate_fps",
            "Frames the pipeline processes per second.",
            s.rate_fps,
        );
        gauge(
            "superpose_latency_seconds",
            "Capture to publish latency of the last result.",
            s.latency_ms / 1e3,
        );
        gauge(
            "superpose_camera_ok",
            "1 while frames arrive.",
            f64::from(u8::from(s.status.camera_ok)),
        );
        gauge(
            "superpose_error_code",
            "The error register (DESIGN.md section 5; 0: none).",
            f64::from(s.error_code as u16),
        );
        let _ = writeln!(
            out,
            "# HELP superpose_state 1 for the pipeline's state (register 2).\n# TYPE superpose_state gauge"
        );
        for state in State::ALL {
            let _ = writeln!(
                out,
                "superpose_state{{state=\"{}\"}} {}",
                state.label(),
                u8::from(state == s.state)
            );
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_histogram_puts_each_observation_in_the_first_bucket_that_holds_it() {
        let h = Histogram::default();
        for ms in [0.5, 1.0, 1.5, 30.0, 9000.0] {
            h.observe_ms(ms);
        }
        let mut out = String::new();
        h.write(&mut out, "x", "stage=\"t\"");
        let line = |le: &str| {
            out.lines()
                .find(|l| l.contains(&format!("le=\"{le}\"")))
                .unwrap()
                .rsplit(' ')
                .next()
                .unwrap()
                .to_string()
        };
        // 0.5 and 1.0 ms fall in le=0.001 (bounds are inclusive), 1.5 in 0.002, 30 in 0.05.
        assert_eq!(line("0.001"), "2");
        assert_eq!(line("0.002"), "3");
        assert_eq!(line("0.02"), "3");
        assert_eq!(line("0.05"), "4");
        assert_eq!(line("5"), "4");
        assert_eq!(line("+Inf"), "5");
        assert!(out.contains("x_count{stage=\"t\"} 5"), "{out}");
        assert!(out.contains("x_sum{stage=\"t\"} 9.033"), "{out}");
    }
}
