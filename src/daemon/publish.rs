//! What the registers say, as pure functions of what happened: [`snapshot_of`] for a
//! processed frame and [`idle_snapshot`] for a turn without one. The worker calls them under
//! the snapshot lock and publishes the result; tests call them directly. The valid bit is the
//! promise a PLC moves a robot on, so its rule lives here in one place: set only with the pose
//! of this very frame; otherwise cleared, and the pose registers keep the last good pose.

use std::time::Duration;

use crate::geometry::PoseCo;
use crate::pipeline::{Phase, RequestError, Step};
use crate::plc::registers::{ErrorCode, Snapshot, State, Status};

/// What the worker knows about one processed frame besides the pipeline's step.
#[derive(Clone, Copy, Debug)]
pub struct FrameFacts {
    /// The frame's sequence number.
    pub seq: u64,
    /// Its capture time (daemon clock).
    pub stamp: Duration,
    /// The time of publishing (daemon clock).
    pub now: Duration,
    /// Camera frames the pipeline never saw since the previous processed frame.
    pub dropped: u64,
    /// Whether a reference is enrolled.
    pub enrolled: bool,
    /// Whether frames arrive.
    pub camera_ok: bool,
    /// The error code: the camera's when it has one, else the pipeline's.
    pub error: ErrorCode,
    /// The pipeline's rate, frames per second.
    pub rate_fps: f64,
}

/// The register state of pipeline phase `phase`.
pub fn state_of(phase: Phase) -> State {
    match phase {
        Phase::WaitingForEnrollment => State::WaitingForEnrollment,
        Phase::Searching => State::Searching,
        Phase::Tracking => State::Tracking,
        Phase::LostShort => State::LostShort,
        Phase::LostMemory => State::LostMemory,
    }
}

/// The error code (register 3) a failed request shows: 21 for a failed enrollment (not on a
/// part, no pose, not stored), 20 for a re-register without a reference, 40 otherwise.
pub fn error_of(e: &RequestError) -> ErrorCode {
    match e {
        e if e.is_enrollment() => ErrorCode::EnrollmentFailed,
        RequestError::NotEnrolled => ErrorCode::NotEnrolled,
        _ => ErrorCode::Internal,
    }
}

/// The snapshot after `step` on the frame `facts` describes, from the previous one `prev`
/// (which holds the heartbeat, the last good pose and the counters).
pub fn snapshot_of(prev: &Snapshot, step: &Step, facts: &FrameFacts) -> Snapshot {
    let mut s = *prev;
    s.frames_processed = s.frames_processed.wrapping_add(1);
    s.frames_dropped = s
        .frames_dropped
        .wrapping_add(facts.dropped.min(u32::MAX as u64) as u32);
    if let Some((pose, confidence)) = step.pose {
        s.result_seq = s.result_seq.wrapping_add(1);
        s.frame_seq = facts.seq as u32;
        s.capture_ms = facts.stamp.as_millis() as u32;
        s.pose = Some(pose);
        // Tracking has no flange pose for its frames: a camera on the arm gives no pose in
        // the base in continuous mode.
        s.flange = None;
        s.confidence = confidence as f32;
        s.latency_ms = facts.now.saturating_sub(facts.stamp).as_secs_f64() * 1e3;
    }
    let lost = matches!(step.phase, Phase::LostShort | Phase::LostMemory);
    s.status = Status {
        camera_ok: facts.camera_ok,
        models_loaded: true,
        enrolled: facts.enrolled,
        pose_valid: step.pose.is_some(),
        tracking: step.phase == Phase::Tracking,
        lost,
        reacquiring: lost,
        fault: false,
        command_busy: prev.status.command_busy,
    };
    s.state = state_of(step.phase);
    s.error_code = facts.error;
    s.rate_fps = facts.rate_fps;
    s.frames_since_seen = step.frames_since_seen.min(u16::MAX as u32) as u16;
    s
}

/// The part a trigger put into the pose registers: its pose, confidence, and the frame the
/// trigger searched.
#[derive(Clone, Copy, Debug)]
pub struct Shown {
    /// The pose.
    pub pose: PoseCo,
    /// Its confidence.
    pub confidence: f64,
    /// The trigger's frame: sequence and capture time.
    pub seq: u64,
    /// Capture time (daemon clock).
    pub stamp: Duration,
    /// The flange's pose the PLC wrote with the trigger (a camera on the arm).
    pub flange: Option<crate::geometry::PoseBf>,
}

/// The snapshot in trigger mode after a frame the worker took (`facts`): `shown` is the part
/// the pose registers hold, `fresh` when it was put there in this turn (a trigger or a
/// "next": a new result). The valid bit in trigger mode: set while the registers hold a
/// verified part of the last trigger and the camera delivers; the pose belongs to the
/// trigger's frame (registers 6–9 name it), not to the frame just taken. Ready (register
/// 180 bit 0): trigger mode, no trigger under way, the camera delivering.
pub fn trigger_snapshot(
    prev: &Snapshot,
    shown: Option<&Shown>,
    fresh: bool,
    facts: &FrameFacts,
) -> Snapshot {
    let mut s = *prev;
    s.frames_processed = s.frames_processed.wrapping_add(1);
    s.frames_dropped = s
        .frames_dropped
        .wrapping_add(facts.dropped.min(u32::MAX as u64) as u32);
    if let (true, Some(p)) = (fresh, shown) {
        s.result_seq = s.result_seq.wrapping_add(1);
        s.frame_seq = p.seq as u32;
        s.capture_ms = p.stamp.as_millis() as u32;
        s.pose = Some(p.pose);
        s.flange = p.flange;
        s.confidence = p.confidence as f32;
        s.latency_ms = facts.now.saturating_sub(p.stamp).as_secs_f64() * 1e3;
    }
    s.status = Status {
        camera_ok: facts.camera_ok,
        models_loaded: true,
        enrolled: facts.enrolled,
        pose_valid: shown.is_some() && facts.camera_ok,
        tracking: false,
        lost: false,
        reacquiring: false,
        fault: false,
        command_busy: prev.status.command_busy,
    };
    s.trigger.ready = s.trigger.mode && !s.trigger.busy && facts.camera_ok;
    s.state = State::Trigger;
    s.error_code = facts.error;
    s.rate_fps = facts.rate_fps;
    s.frames_since_seen = 0;
    s
}

/// The snapshot after a turn without a frame, or `None` when nothing changes (the camera is
/// fine, only slower than the worker). A camera that is not ok clears the valid bit and
/// shows the fault (state "starting" before the first frame ever came).
pub fn idle_snapshot(
    prev: &Snapshot,
    camera_ok: bool,
    code: Option<ErrorCode>,
    any_frame_yet: bool,
) -> Option<Snapshot> {
    if camera_ok {
        return None;
    }
    let mut s = *prev;
    s.status.camera_ok = false;
    s.status.pose_valid = false;
    s.status.tracking = false;
    s.status.fault = true;
    // No trigger can be served without frames.
    s.trigger.ready = false;
    s.state = if !any_frame_yet && code == Some(ErrorCode::CameraStale) {
        State::Starting
    } else {
        State::Fault
    };
    s.error_code = code.unwrap_or(ErrorCode::CameraStale);
    s.rate_fps = 0.0;
    Some(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    fn step(phase: Phase, pose: Option<PoseCo>) -> Step {
        Step {
            pose: pose.map(|p| (p, 0.9)),
            ..Step::nothing(phase)
        }
    }

    fn facts(seq: u64) -> FrameFacts {
        FrameFacts {
            seq,
            stamp: Duration::from_millis(100 * seq),
            now: Duration::from_millis(100 * seq + 25),
            dropped: 2,
            enrolled: true,
            camera_ok: true,
            error: ErrorCode::None,
            rate_fps: 10.0,
        }
    }

    fn pose(x: f64) -> PoseCo {
        PoseCo::from_parts(UnitQuaternion::identity(), Vector3::new(x, 0.0, 0.4))
    }

    #[test]
    fn a_pose_sets_the_valid_bit_and_a_loss_keeps_the_last_good_pose_unflagged() {
        let s1 = snapshot_of(
            &Snapshot::default(),
            &step(Phase::Tracking, Some(pose(0.01))),
            &facts(7),
        );
        assert!(s1.status.pose_valid && s1.status.tracking);
        assert_eq!((s1.result_seq, s1.frame_seq, s1.capture_ms), (1, 7, 700));
        assert!((s1.latency_ms - 25.0).abs() < 1e-9);
        assert_eq!((s1.frames_processed, s1.frames_dropped), (1, 2));
        let s2 = snapshot_of(&s1, &step(Phase::LostShort, None), &facts(8));
        assert!(!s2.status.pose_valid && s2.status.lost && s2.status.reacquiring);
        assert_eq!(s2.state, State::LostShort);
        assert_eq!(s2.result_seq, 1, "no new result without a pose");
        assert_eq!(
            s2.frame_seq, 7,
            "the pose registers name the frame of the last good pose"
        );
        assert_eq!(s2.pose.unwrap().translation().x, 0.01);
        assert_eq!((s2.frames_processed, s2.frames_dropped), (2, 4));
    }

    #[test]
    fn a_trigger_result_is_valid_while_shown_and_names_the_trigger_frame() {
        let shown = Shown {
            pose: pose(0.02),
            confidence: 0.8,
            seq: 5,
            stamp: Duration::from_millis(500),
            flange: None,
        };
        let mode = Snapshot {
            trigger: crate::plc::registers::TriggerStatus {
                mode: true,
                ..Default::default()
            },
            ..Snapshot::default()
        };
        let s1 = trigger_snapshot(&mode, Some(&shown), true, &facts(6));
        assert!(s1.status.pose_valid && !s1.status.tracking);
        assert!(
            s1.trigger.ready,
            "ready: trigger mode, none under way, camera ok"
        );
        assert_eq!(
            (s1.state, s1.result_seq, s1.frame_seq),
            (State::Trigger, 1, 5)
        );
        assert!((s1.latency_ms - 125.0).abs() < 1e-9, "{}", s1.latency_ms);
        // The next frame is only watched: the same result, still valid.
        let s2 = trigger_snapshot(&s1, Some(&shown), false, &facts(7));
        assert_eq!((s2.result_seq, s2.frame_seq), (1, 5));
        assert!(s2.status.pose_valid);
        // Past the last part, or the camera gone: not valid, the last pose kept.
        let s3 = trigger_snapshot(&s2, None, false, &facts(8));
        assert!(!s3.status.pose_valid && s3.pose.is_some());
        let gone = FrameFacts {
            camera_ok: false,
            ..facts(9)
        };
        let s4 = trigger_snapshot(&s2, Some(&shown), false, &gone);
        assert!(!s4.status.pose_valid && !s4.trigger.ready);
    }

    #[test]
    fn the_heartbeat_and_the_command_flag_carry_over() {
        let prev = Snapshot {
            heartbeat: 41,
            status: Status {
                command_busy: true,
                ..Status::default()
            },
            ..Snapshot::default()
        };
        let s = snapshot_of(&prev, &step(Phase::Searching, None), &facts(1));
        assert_eq!(s.heartbeat, 41);
        assert!(s.status.command_busy);
        assert_eq!(s.state, State::Searching);
    }

    #[test]
    fn failed_requests_map_to_their_error_codes() {
        let not_on_part = RequestError::NotOnPart {
            x: 3.0,
            y: 3.0,
            reason: "nothing there".into(),
        };
        assert_eq!(error_of(&not_on_part), ErrorCode::EnrollmentFailed);
        let not_stored = RequestError::NotStored {
            x: 1.0,
            y: 2.0,
            error: crate::state::StateError::Write {
                path: "/var/lib/superpose".into(),
                reason: "Read-only file system".into(),
            },
        };
        assert_eq!(error_of(&not_stored), ErrorCode::EnrollmentFailed);
        assert!(not_stored.to_string().contains("/var/lib/superpose"));
        assert_eq!(error_of(&RequestError::NotEnrolled), ErrorCode::NotEnrolled);
    }

    #[test]
    fn an_idle_turn_changes_nothing_unless_the_camera_is_not_ok() {
        let tracking = snapshot_of(
            &Snapshot::default(),
            &step(Phase::Tracking, Some(pose(0.0))),
            &facts(1),
        );
        assert!(idle_snapshot(&tracking, true, None, true).is_none());
        let stale = idle_snapshot(&tracking, false, Some(ErrorCode::CameraStale), true).unwrap();
        assert!(!stale.status.pose_valid && !stale.status.camera_ok && stale.status.fault);
        let ready = Snapshot {
            trigger: crate::plc::registers::TriggerStatus {
                mode: true,
                ready: true,
                ..Default::default()
            },
            ..tracking
        };
        let gone = idle_snapshot(&ready, false, Some(ErrorCode::CameraStale), true).unwrap();
        assert!(
            !gone.trigger.ready && gone.trigger.mode,
            "not ready without a camera"
        );
        assert_eq!(
            (stale.state, stale.error_code),
            (State::Fault, ErrorCode::CameraStale)
        );
        assert!(
            stale.pose.is_some(),
            "the last good pose stays in the registers"
        );
        let waiting = idle_snapshot(
            &Snapshot::default(),
            false,
            Some(ErrorCode::CameraStale),
            false,
        )
        .unwrap();
        assert_eq!(waiting.state, State::Starting);
        let open = idle_snapshot(&tracking, false, Some(ErrorCode::CameraOpen), true).unwrap();
        assert_eq!(
            (open.state, open.error_code),
            (State::Fault, ErrorCode::CameraOpen)
        );
    }
}
