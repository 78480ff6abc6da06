//! The supervisor's verdicts, frame by frame: simulated frames go straight into
//! `Pipeline::process` (no daemon, no clock but the frames' stamps), and each step's verdict,
//! phase and pose are checked against the simulator's ground truth. Every published pose of
//! every test is checked too: none may be wrong (more than 0.2 d off, the eval report's
//! `wrong_pose_frames`).

use std::sync::Arc;
use std::time::Duration;

use hw_sim::gear::{GearParams, spur_gear};
use hw_sim::scenario::Scenario;
use hw_sim::scene::{CameraPreset, SimFrame, Simulation};
use superpose::mesh::Mesh;
use superpose::mesh::symmetry::SymmetrySpec;
use superpose::pipeline::{Event, LossReason, Phase, Pipeline, Request, Settings, Step, Verdict};
use superpose::pose::PoseModel;

/// A published pose this far off (ADD-S, fractions of the diameter) is a wrong pose.
const WRONG: f64 = 0.2;

fn gear() -> (Mesh, GearParams) {
    let p = GearParams::new(20, 0.001, 0.008, 0.005);
    (spur_gear(&p).unwrap(), p)
}

fn pipeline(part: &Mesh, settings: Settings) -> Pipeline {
    let model = PoseModel::new(Arc::new(part.clone()), &SymmetrySpec::Auto);
    let (estimator, segmenter, matcher) = superpose::assemble::stages(None).unwrap();
    Pipeline::new(model, estimator, segmenter, matcher, settings)
}

/// The click the operator gives: the most interior pixel of the part in `frame`.
fn click(frame: &SimFrame) -> Request {
    let part = frame.instances.iter().find(|i| i.obj_id == 1).unwrap();
    let (x, y) = part.mask_visib.most_interior_point().unwrap();
    Request::Enroll {
        x: x as f64,
        y: y as f64,
    }
}

/// ADD-S of the step's pose in fractions of the diameter, when it published one and the
/// part is in the frame (`Some(INFINITY)` for a pose published of a part that is not there).
fn error_d(step: &Step, frame: &SimFrame, part: &Mesh) -> Option<f64> {
    let (pose, _) = step.pose?;
    let Some(gt) = frame.instances.iter().find(|i| i.obj_id == 1) else {
        return Some(f64::INFINITY);
    };
    let points: Vec<_> = part.positions.iter().step_by(7).copied().collect();
    Some(superpose::eval::metrics::adds(&points, &pose, &gt.pose) / part.diameter())
}

/// Runs `frames` frames of `sim` through `p`, enrolling with a click on the first; returns
/// every frame with its step, after checking that no published pose is wrong.
fn run(sim: &mut Simulation, p: &mut Pipeline, part: &Mesh) -> Vec<(SimFrame, Step)> {
    let mut out = Vec::new();
    for i in 0..sim.frames {
        let frame = sim.frame(i);
        let request = (i == 0).then(|| click(&frame));
        let step = p.process(&frame.rgbd(), request, None);
        if let Some(e) = error_d(&step, &frame, part) {
            assert!(
                e < WRONG,
                "frame {i}: published a pose {e:.2} d off ({:?}, verdict {:?})",
                step.event,
                step.verdict
            );
        }
        out.push((frame, step));
    }
    out
}

fn visible(frame: &SimFrame) -> bool {
    frame
        .instances
        .iter()
        .any(|i| i.obj_id == 1 && i.info.visib_fract >= 0.3)
}

#[test]
fn a_still_part_is_kept_frame_after_frame() {
    let (part, params) = gear();
    let mut sim = Simulation::new(
        part.clone(),
        Scenario::Static,
        12,
        31,
        CameraPreset::D435,
        Some(params),
    );
    let mut p = pipeline(&part, Settings::default());
    let steps = run(&mut sim, &mut p, &part);
    assert_eq!(steps[0].1.event, Event::Enrolled);
    assert_eq!(
        steps[0].1.verdict, None,
        "an enrollment is not a tracked pose"
    );
    for (frame, step) in &steps[1..] {
        assert_eq!(step.verdict, Some(Verdict::Keep), "frame {}", frame.index);
        assert_eq!(step.event, Event::Tracked, "frame {}", frame.index);
        assert_eq!(step.phase, Phase::Tracking);
    }
}

#[test]
fn a_part_that_leaves_is_lost_at_once_and_registered_again_when_it_returns() {
    let (part, params) = gear();
    let mut sim = Simulation::new(
        part.clone(),
        Scenario::OutOfView,
        60,
        32,
        CameraPreset::D435,
        Some(params),
    );
    let mut p = pipeline(&part, Settings::default());
    let steps = run(&mut sim, &mut p, &part);
    let gone = steps
        .iter()
        .position(|(f, _)| !f.instances.iter().any(|i| i.obj_id == 1))
        .expect("the part leaves the view");
    // The loss is declared by the time the part is gone, with a reason.
    let lost = steps
        .iter()
        .position(|(_, s)| s.lost)
        .expect("the loss is declared");
    assert!(lost <= gone, "lost at frame {lost}, gone at {gone}");
    let (_, at_loss) = &steps[lost];
    assert!(matches!(at_loss.verdict, Some(Verdict::Lost(_))));
    assert!(at_loss.loss_reason.is_some());
    for (frame, step) in &steps[gone..] {
        if !visible(frame) {
            assert!(
                step.pose.is_none(),
                "frame {}: a pose of nothing",
                frame.index
            );
        }
    }
    // Back in view: registered again within 5 frames of being visible.
    let back = gone
        + steps[gone..]
            .iter()
            .position(|(f, _)| visible(f))
            .expect("the part returns");
    let found = steps[back..]
        .iter()
        .position(|(_, s)| s.pose.is_some())
        .expect("found again");
    assert!(
        found <= 5,
        "found {found} frames after it was visible again"
    );
}

#[test]
fn a_long_absence_turns_to_the_memory_search_which_finds_the_part() {
    let (part, params) = gear();
    let mut sim = Simulation::new(
        part.clone(),
        Scenario::LongAbsence,
        60,
        33,
        CameraPreset::D435,
        Some(params),
    );
    // t = 0.4 s: the 1.2 s absence is a long one.
    let settings = Settings {
        memory: Duration::from_millis(400),
        ..Settings::default()
    };
    let mut p = pipeline(&part, settings);
    let steps = run(&mut sim, &mut p, &part);
    let phases: Vec<Phase> = steps.iter().map(|(_, s)| s.phase).collect();
    let short = phases.iter().position(|&ph| ph == Phase::LostShort);
    let memory = phases.iter().position(|&ph| ph == Phase::LostMemory);
    assert!(
        matches!((short, memory), (Some(s), Some(m)) if s < m),
        "lost, then the memory search: {phases:?}"
    );
    // The memory search starts once the part has been lost longer than t.
    let (s, m) = (short.unwrap(), memory.unwrap());
    let lost_for = steps[m].0.stamp - steps[s].0.stamp;
    assert!(lost_for > Duration::from_millis(400), "{lost_for:?}");
    assert_eq!(
        phases.last(),
        Some(&Phase::Tracking),
        "found again: {phases:?}"
    );
}

#[test]
fn a_part_moved_while_tracked_is_never_published_where_it_was() {
    // Ten frames of the part in one place, then the part somewhere else (another seed puts
    // it elsewhere on the table, turned otherwise): the tracked pose no longer explains the
    // frame, and what the supervisor decides must not publish the old place.
    let (part, params) = gear();
    let sim = |seed| {
        Simulation::new(
            part.clone(),
            Scenario::Static,
            10,
            seed,
            CameraPreset::D435,
            Some(params),
        )
    };
    let mut p = pipeline(&part, Settings::default());
    run(&mut sim(41), &mut p, &part);
    let mut moved = sim(42);
    let mut verdicts = Vec::new();
    for i in 0..moved.frames {
        let frame = moved.frame(i);
        let step = p.process(&frame.rgbd(), None, None);
        if let Some(e) = error_d(&step, &frame, &part) {
            assert!(e < WRONG, "frame {i} after the move: a pose {e:.2} d off");
        }
        verdicts.push(step.verdict.clone());
    }
    assert_eq!(p.phase(), Phase::Tracking, "found again: {verdicts:?}");
    let reasons = verdicts
        .iter()
        .filter(|v| {
            matches!(
                v,
                Some(Verdict::Reregister { .. })
                    | Some(Verdict::Lost(
                        LossReason::LowQuality { .. }
                            | LossReason::TrackingFailed(_)
                            | LossReason::CentroidOff { .. }
                    ))
            )
        })
        .count();
    assert!(
        reasons >= 1,
        "the move is noticed (a re-registration or a loss): {verdicts:?}"
    );
}

/// A part lost a moment ago is most likely one that moved faster than the track: for
/// `search_burst` after the loss every frame is searched, then the duty cycle rations the
/// search. On a fast scene, the rationed search left 3 frames of 4 unsearched right after
/// each loss (on the corpus's fast scenes: 68–77 % ADD-S for the 21–41 mm gears, 83–88 % with
/// the burst).
#[test]
fn a_part_just_lost_is_searched_in_every_frame_then_at_the_duty_cycle() {
    let (part, params) = gear();
    let burst = Duration::from_millis(200);
    // Frames lost and not searched: within the burst after a loss, and later.
    let unsearched = |search_burst: Duration| {
        let mut sim = Simulation::new(
            part.clone(),
            Scenario::Fast,
            60,
            102,
            CameraPreset::D435,
            Some(params),
        );
        // Registrations held to a confidence of 0.7 (fast scenes' right ones score 0.6–0.7),
        // so that losses last long enough to be rationed.
        let mut settings = Settings {
            search_burst,
            ..Settings::default()
        };
        settings.verify_register.min_confidence = 0.7;
        let mut p = pipeline(&part, settings);
        let (mut early, mut late, mut lost_at) = (0, 0, None);
        for (frame, step) in run(&mut sim, &mut p, &part) {
            if step.lost {
                // (A pose refused by the verification is lost after the frame's search.)
                lost_at = Some(frame.stamp);
                continue;
            }
            if step.pose.is_some() {
                lost_at = None;
            }
            let Some(t) = lost_at.filter(|_| step.pose.is_none()) else {
                continue;
            };
            if step.timings.matching.is_none() {
                if frame.stamp - t < burst {
                    early += 1;
                } else {
                    late += 1;
                }
            }
        }
        (early, late)
    };
    let rationed = unsearched(Duration::ZERO);
    let bursting = unsearched(burst);
    eprintln!(
        "unsearched (within {burst:?} of a loss, later): rationed {rationed:?}, with the burst {bursting:?}"
    );
    assert!(rationed.0 > 0, "{rationed:?}");
    assert_eq!(bursting.0, 0, "{bursting:?}");
}

/// A click whose pose the verification refuses enrolls nothing: the operator clicked a gear
/// 10 % larger than the configured part (a look-alike on the line). The part's model
/// registers on its segment, but no pose of it explains the larger gear: the request fails
/// (error code 21 for the PLC), nothing is written to the state directory, no pose is
/// published and the pipeline still awaits a click (its search, with the refused segment in
/// memory, verifies nothing). The same click on the part itself enrolls.
#[test]
fn a_click_on_a_look_alike_enrolls_nothing_and_stores_nothing() {
    use superpose::pipeline::RequestError;
    use superpose::state::ReferenceStore;
    let (part, _) = gear();
    let larger_params = GearParams::new(22, 0.001, 0.008, 0.005);
    let larger = spur_gear(&larger_params).unwrap();
    let mut sim = Simulation::new(
        larger,
        Scenario::Static,
        1,
        31,
        CameraPreset::D435,
        Some(larger_params),
    );
    let frame = sim.frame(0);
    let state = tempfile::tempdir().unwrap();
    let mut p = pipeline(&part, Settings::default()).with_store(ReferenceStore::new(state.path()));
    let step = p.process(&frame.rgbd(), Some(click(&frame)), None);
    let Some(Err(e)) = &step.request else {
        panic!("the click on the look-alike enrolled: {:?}", step.request)
    };
    assert!(
        matches!(e, RequestError::NotVerified { .. }) && e.is_enrollment(),
        "{e}"
    );
    assert!(e.to_string().contains("not verified"), "{e}");
    assert!(step.pose.is_none() && step.refused.is_some(), "{step:?}");
    assert!(!p.enrolled() && p.awaits_click());
    assert_eq!(std::fs::read_dir(state.path()).unwrap().count(), 0);

    let (part, params) = gear();
    let mut sim = Simulation::new(
        part.clone(),
        Scenario::Static,
        1,
        31,
        CameraPreset::D435,
        Some(params),
    );
    let frame = sim.frame(0);
    let step = p.process(&frame.rgbd(), Some(click(&frame)), None);
    assert_eq!(step.event, Event::Enrolled, "{:?}", step.request);
    assert!(p.enrolled() && std::fs::read_dir(state.path()).unwrap().count() > 0);
}
