//! A smoke test of the development corpus (`scripts/corpus.sh`): a few of its hardest runs,
//! each rendered by hw_sim and evaluated as `superpose eval` does, must publish no wrong pose
//! (ADD-S > 0.2 d, or a pose of nothing) and still find the part. The whole corpus is a bench.

mod common;

use std::path::Path;

use hw_sim::gear::{GearParams, spur_gear};
use hw_sim::scenario::Scenario;
use hw_sim::scene::{CameraPreset, Simulation};
use superpose::eval::calibration::Truth;
use superpose::eval::realtime::CostModel;
use superpose::eval::{self, EvalOptions, InitMode};

fn scene(root: &Path, name: &str, p: GearParams, scenario: Scenario, frames: u32, seed: u64) {
    let mut sim = Simulation::new(
        spur_gear(&p).unwrap(),
        scenario,
        frames,
        seed,
        CameraPreset::D435,
        Some(p),
    );
    hw_sim::writer::write_dataset(&mut sim, &root.join(name), seed, &p.symmetries()).unwrap();
}

/// A scene of the shared data's mesh `mesh` (a path under it, units as its file says).
fn mesh_scene(root: &Path, name: &str, mesh: &str, scenario: Scenario, frames: u32, seed: u64) {
    let path = common::shared_data().join(mesh);
    let part = superpose::mesh::load(&path, superpose::mesh::Units::Auto).unwrap();
    let mut sim = Simulation::new(part, scenario, frames, seed, CameraPreset::D435, None);
    hw_sim::writer::write_dataset(&mut sim, &root.join(name), seed, &[]).unwrap();
}

fn run(root: &Path, name: &str, init: InitMode, state: Option<&Path>) -> eval::Report {
    run_with(root, name, init, state, None)
}

fn run_with(
    root: &Path,
    name: &str,
    init: InitMode,
    state: Option<&Path>,
    realtime: Option<CostModel>,
) -> eval::Report {
    let opts = EvalOptions {
        state: state.map(Path::to_path_buf),
        realtime,
        ..EvalOptions::new(root.join(name), init)
    };
    eval::run(&opts).unwrap().0
}

#[test]
fn look_alikes_in_clutter_are_never_published_as_the_part() {
    // Before the verification, the reference found the 20-tooth gear's touching look-alike
    // (the same gear 8 % smaller) and published it in every frame (ADD-S 12.7 mm, scores
    // 0.63-0.73). The reference is enrolled by one click on a static scene of the part.
    // Measured now: reference 0 of 45 frames with a pose (every candidate is refused: the
    // look-alike sees-through 10 %, the part's segment merges with the touching look-alikes),
    // click 45 of 45, all right.
    let tmp = tempfile::tempdir().unwrap();
    let p = GearParams::new(20, 0.001, 0.008, 0.005);
    scene(tmp.path(), "enroll", p, Scenario::Static, 5, 9001);
    scene(tmp.path(), "clutter", p, Scenario::Clutter, 45, 100);
    let state = tmp.path().join("state");
    let enrolled = run(tmp.path(), "enroll", InitMode::Click, Some(&state));
    assert!(enrolled.frames_with_pose > 0, "the click enrolled the part");
    let reference = run(tmp.path(), "clutter", InitMode::Reference, Some(&state));
    let click = run(tmp.path(), "clutter", InitMode::Click, None);
    for (init, r) in [("reference", &reference), ("click", &click)] {
        eprintln!(
            "{init}: {} of {} frames with a pose, ADD-S {:.3}, wrong {}, refused right {}",
            r.frames_with_pose,
            r.frames,
            r.adds_accuracy,
            r.wrong_pose_frames,
            r.refused_right_frames
        );
        assert_eq!(r.wrong_pose_frames, 0, "{init}");
    }
    assert!(
        click.adds_accuracy > 0.95,
        "click: {:.3}",
        click.adds_accuracy
    );
}

/// The 12-tooth gear of the corpus in clutter on a seed the corpus had not used before this
/// test: the reference's search registered the touching larger look-alike (spill 0.61, rim
/// fully confirmed, confidence 0.83) and published it in 41 of 45 frames, 19 mm off. A part
/// standing out of its support plane may spill at most 0.45 now; measured: 29 of 45 frames
/// right, 0 wrong.
#[test]
fn a_larger_look_alike_beside_a_small_gear_is_not_published() {
    let r = reference_in_clutter(GearParams::new(12, 0.002, 0.010, 0.006), 100);
    assert_eq!(r.wrong_pose_frames, 0);
    assert!(r.adds_accuracy > 0.3, "ADD-S {:.3}", r.adds_accuracy);
}

/// The gear `p` enrolled by a click on a static scene (the corpus's enrollment seed), then its
/// reference searched for in a 45-frame clutter scene of `seed`.
fn reference_in_clutter(p: GearParams, seed: u64) -> eval::Report {
    let tmp = tempfile::tempdir().unwrap();
    scene(tmp.path(), "enroll", p, Scenario::Static, 5, 9001);
    scene(tmp.path(), "clutter", p, Scenario::Clutter, 45, seed);
    let state = tmp.path().join("state");
    let enrolled = run(tmp.path(), "enroll", InitMode::Click, Some(&state));
    assert!(enrolled.frames_with_pose > 0, "the click enrolled the part");
    let r = run(tmp.path(), "clutter", InitMode::Reference, Some(&state));
    eprintln!(
        "reference: {} of {} frames with a pose, ADD-S {:.3}, wrong {}",
        r.frames_with_pose, r.frames, r.adds_accuracy, r.wrong_pose_frames
    );
    r
}

/// The 80-tooth 4 mm gear of the corpus (41 mm) in clutter, on a seed nobody tuned on (305):
/// the reference's search registers the touching 9 % larger look-alike, 24–26 mm off. With
/// `max_spill` 0.72 for registrations: 5 wrong poses here (registrations spilling 0.61–0.66);
/// with 0.6: 1 wrong, a registration spilling 0.53 with mask IoU 0.74, inside the right
/// registrations' range of both (depth cannot tell the look-alike's face from the thin gear's
/// table). The colour can: 21.5 % of its ring spills with no colour edge at the outline, right
/// registrations at most 11 % (`max_seamless` 0.15). Measured: 15 of 45 frames with a pose,
/// ADD-S 0.333, 0 wrong. Once registrations of occluded parts were allowed (up to 70 % of the
/// part behind something), the search registered a 9 % larger gear half behind the bin's
/// wall (6 wrong poses): the ring behind the wall counted as not spilling (0.41 spill); the
/// ring has no say where something lies in front. Now 26 of 45, ADD-S 0.578, 0 wrong.
#[test]
fn a_thin_gears_larger_look_alike_is_not_registered() {
    let r = reference_in_clutter(GearParams::new(80, 0.0005, 0.004, 0.006), 305);
    assert_eq!(r.wrong_pose_frames, 0);
    assert!(r.adds_accuracy > 0.3, "ADD-S {:.3}", r.adds_accuracy);
    // The search's candidates are in the report, the look-alike among the refused ones; a
    // candidate that passed is the frame's registration and its last.
    let candidates = || r.per_frame.iter().flat_map(|f| &f.search_candidates);
    let refused_wrong = candidates()
        .filter(|c| c.refusal.is_some() && c.truth == Truth::Wrong)
        .count();
    assert!(refused_wrong > 0, "{} candidates", candidates().count());
    for f in &r.per_frame {
        if let Some(n) = f.search_candidates.iter().position(|c| c.refusal.is_none()) {
            assert_eq!((f.event, n + 1), ("registered", f.search_candidates.len()));
        }
    }
}

#[test]
fn a_fast_part_and_an_occluded_one_publish_no_wrong_pose() {
    let tmp = tempfile::tempdir().unwrap();
    let p = GearParams::new(28, 0.0015, 0.010, 0.0);
    scene(tmp.path(), "fast", p, Scenario::Fast, 60, 102);
    scene(tmp.path(), "occlusion", p, Scenario::Occlusion, 45, 104);
    for name in ["fast", "occlusion"] {
        let r = run(tmp.path(), name, InitMode::Click, None);
        eprintln!(
            "{name}: ADD-S {:.3}, wrong {}, false {}, refused right {}",
            r.adds_accuracy, r.wrong_pose_frames, r.false_pose_frames, r.refused_right_frames
        );
        assert_eq!(r.wrong_pose_frames, 0, "{name}");
        // Measured: fast 0.933, occlusion 0.711 before the tracking followed what is seen of
        // an occluded part (its segment seeded where nothing is in front, its quality over the
        // visible silhouette, the centroid test expecting what the occluder hides): the part
        // was lost at half covered and refused until uncovered. Now fast 0.967, occlusion
        // 1.000 (frames with ≥ 10 % visible).
        let least = if name == "fast" { 0.9 } else { 0.95 };
        assert!(
            r.adds_accuracy > least,
            "{name}: ADD-S {:.3}",
            r.adds_accuracy
        );
    }
}

/// The YCB mustard bottle 2.3 m from the camera on a bad day's depth (`noise`: σ 22 mm there),
/// the corpus's scene of seed 103. Refused in 49 of its first 60 frames ("the surface goes on
/// beyond 56–66 % of the outline"): the table at the bottle's foot, scattered beyond the support
/// plane's fitted band, was taken for the bottle going on, and the noise beyond the occluder
/// tolerance made seeds of the tracking segment "in front" of the part. Both now follow the
/// frame's declared noise. Measured: ADD-S 0.183 before, 0.367 now; 0 wrong in both.
#[test]
fn a_far_part_on_noisy_depth_is_tracked() {
    let tmp = tempfile::tempdir().unwrap();
    let bottle = "ycb_mustard_mesh_isaac_ros/textured_simple.obj";
    mesh_scene(tmp.path(), "noise", bottle, Scenario::Noise, 60, 103);
    let r = run(tmp.path(), "noise", InitMode::Click, None);
    eprintln!(
        "noise: ADD-S {:.3}, wrong {}, refused right {}",
        r.adds_accuracy, r.wrong_pose_frames, r.refused_right_frames
    );
    assert_eq!(r.wrong_pose_frames, 0);
    assert!(r.adds_accuracy > 0.3, "ADD-S {:.3}", r.adds_accuracy);
}

/// The YCB banana (a part no constant was chosen on) in `occlusion`, seed 1304, with the
/// ground-truth masks: 70 % of it behind the occluder at frame 23, its re-registration
/// explained the visible third as well seen end-on as lying along it, and the end-on pose
/// (0.18 d off, confidence 0.79) was published and tracked, 0.22 d off in two frames. A
/// registration is refused now where another of its candidates, a pose 0.1 d away, passes the
/// verification too (`GeometricParams::rival_top`). Measured: 2 wrong poses before, 0 now
/// (ADD-S 0.600 -> 0.667).
#[test]
fn a_mostly_hidden_part_that_two_poses_explain_is_not_published() {
    let tmp = tempfile::tempdir().unwrap();
    let banana = "ycb_banana_textured_eleramp/textured_simple_reoriented.obj";
    mesh_scene(
        tmp.path(),
        "occlusion",
        banana,
        Scenario::Occlusion,
        45,
        1304,
    );
    let r = run(tmp.path(), "occlusion", InitMode::GtMask, None);
    eprintln!(
        "occlusion: ADD-S {:.3}, wrong {}, refused right {}",
        r.adds_accuracy, r.wrong_pose_frames, r.refused_right_frames
    );
    assert_eq!(r.wrong_pose_frames, 0);
    assert!(r.adds_accuracy > 0.5, "ADD-S {:.3}", r.adds_accuracy);
}

/// The YCB banana (a part no constant was chosen on) at 2.3 m on the harsh sensor (`noise`,
/// seed 1603): the support plane's band (27 mm) is as wide as the banana is thick (35 mm), and
/// the click's region, grown on the raw depth, held 15–91 of its ~410 visible pixels (the click
/// enrolled nothing in 90 frames). Grown on the smoothed depth
/// (`DepthSegmenterParams::smooth_from_m`) it covers the banana.
#[test]
fn a_thin_parts_click_on_far_noisy_depth_segments_it() {
    use superpose::segment::{DepthSegmenter, PartSize, Prompt, Segmenter};
    let tmp = tempfile::tempdir().unwrap();
    let banana = "ycb_banana_textured_eleramp/textured_simple_reoriented.obj";
    mesh_scene(tmp.path(), "noise", banana, Scenario::Noise, 1, 1603);
    let path = common::shared_data().join(banana);
    let part = PartSize::of(&superpose::mesh::load(&path, superpose::mesh::Units::Auto).unwrap());
    let scene = superpose::bop::Scene::open(&tmp.path().join("noise/test/000001")).unwrap();
    let frame = scene.read_frame(0).unwrap();
    let (gi, _) = scene.gt_of(0, 1).unwrap();
    let truth = scene.read_mask_visib(0, gi).unwrap();
    let (x, y) = truth.most_interior_point().unwrap();
    let click = Prompt::click(x as f64, y as f64);
    let iou = |smoothing: bool| {
        let mut seg = DepthSegmenter::default();
        if !smoothing {
            seg.params.smooth_from_m = f32::INFINITY;
            seg.params.smooth_from_thickness = f32::INFINITY;
        }
        seg.segment(&frame, &click, part)
            .map_or(0.0, |s| s.mask.iou(&truth))
    };
    let (smoothed, raw) = (iou(true), iou(false));
    eprintln!("click segment IoU: smoothed {smoothed:.2}, raw {raw:.2}");
    assert!(
        smoothed > 0.7 && raw < 0.5,
        "smoothed {smoothed:.2}, raw {raw:.2}"
    );
}

#[test]
fn realtime_replay_drops_what_a_busy_pipeline_misses_and_scores_every_read() {
    let tmp = tempfile::tempdir().unwrap();
    let p = GearParams::new(28, 0.0015, 0.010, 0.0);
    scene(tmp.path(), "fast", p, Scenario::Fast, 40, 106);
    let offline = run(tmp.path(), "fast", InitMode::Click, None);
    // Free frames: every frame processed, every read holds its own frame's result, so the
    // reads score as the offline run does.
    let free = CostModel::Declared {
        track_ms: 0.0,
        search_ms: 0.0,
    };
    let r = run_with(tmp.path(), "fast", InitMode::Click, None, Some(free));
    let rt = r.realtime.as_ref().expect("a realtime block");
    assert_eq!(
        (rt.frames_processed, rt.frames_dropped, rt.reads),
        (40, 0, 40)
    );
    assert_eq!(rt.adds_accuracy, offline.adds_accuracy);
    assert!((rt.result_age_ms.p50.unwrap() - 1000.0 / 30.0).abs() < 1e-9);
    // A pipeline at 61.7 ms a frame, 30 fps: busy back to back, it takes the latest frame
    // each time it is free; over the run's 1.33 s that is 21-22 frames.
    let slow = CostModel::Declared {
        track_ms: 61.7,
        search_ms: 61.7,
    };
    let r = run_with(tmp.path(), "fast", InitMode::Click, None, Some(slow));
    let rt = r.realtime.as_ref().unwrap();
    eprintln!(
        "offline ADD-S {:.3}; at 61.7 ms a frame: {} processed, {} dropped, ADD-S {:.3}, wrong {}",
        offline.adds_accuracy,
        rt.frames_processed,
        rt.frames_dropped,
        rt.adds_accuracy,
        rt.wrong_pose_reads
    );
    assert_eq!(rt.frames_processed + rt.frames_dropped, 40);
    assert!(
        (21..=22).contains(&rt.frames_processed),
        "{}",
        rt.frames_processed
    );
    assert_eq!(rt.wrong_pose_reads, 0);
    assert!(rt.adds_accuracy > 0.5, "{:.3}", rt.adds_accuracy);
}

/// The 28-tooth gear of the corpus in clutter (seed 139): the click's segment grows through
/// the contact into the touching look-alikes (same height, same colour), 23 % larger than the
/// part's silhouette, so the right registration was refused ("the segment is 23 % larger")
/// and nothing was published in any frame. The registration is tried again on the segment
/// cut to the part's reach at the first pose; measured: every frame right, 0 wrong.
#[test]
fn a_touching_neighbour_grown_into_the_clicks_segment_is_cut_off() {
    let tmp = tempfile::tempdir().unwrap();
    let p = GearParams::new(28, 0.0015, 0.010, 0.0);
    scene(tmp.path(), "clutter", p, Scenario::Clutter, 45, 139);
    let r = run(tmp.path(), "clutter", InitMode::Click, None);
    eprintln!(
        "click: {} of {} frames with a pose, ADD-S {:.3}, wrong {}",
        r.frames_with_pose, r.frames, r.adds_accuracy, r.wrong_pose_frames
    );
    assert_eq!(r.wrong_pose_frames, 0);
    assert!(r.adds_accuracy > 0.95, "ADD-S {:.3}", r.adds_accuracy);
}

/// The 24-tooth hub gear (held out of the corpus's tuning) in clutter on a held-out seed
/// (505): the reference's search segments the 32-tooth gear of the same family beside it,
/// and its segment cut to the part's reach is a disc of that gear's face, which a pose of
/// the part explains (rim 0.80, spill 0.23, mask ratio 1.08): 2 wrong poses, 74 mm off,
/// until a pose on a cut segment must have its outline on colour edges (0.34 there, right
/// ones 0.85-1.0). Measured: 0 wrong.
#[test]
fn a_cut_segment_of_a_larger_gears_face_is_not_the_part() {
    let p = GearParams {
        hub: Some((0.016, 0.005)),
        ..GearParams::new(24, 0.0015, 0.008, 0.008)
    };
    let r = reference_in_clutter(p, 505);
    assert_eq!(r.wrong_pose_frames, 0);
}

/// A click that enrolls nothing is repeated a second of recorded time later, as the daemon
/// repeats its `[enroll] point`: the first 20 frames of a static scene have no depth (a
/// sensor warming up; the click at frame 0 finds "no valid depth"), and the click at frame
/// 30 enrolls the part. Before, the eval clicked once: a part too hidden at its first
/// visible frame (the corpus's mustard bottle, occlusion seed 804, 33 % visible) was never
/// enrolled, though the scene uncovers it.
#[test]
fn a_click_that_enrolls_nothing_is_repeated_a_second_later() {
    let tmp = tempfile::tempdir().unwrap();
    let p = GearParams::new(28, 0.0015, 0.010, 0.0);
    scene(tmp.path(), "static", p, Scenario::Static, 40, 7);
    let depth = tmp.path().join("static/test/000001/depth");
    for im in 0..20 {
        let path = depth.join(format!("{im:06}.png"));
        let (w, h) = image::image_dimensions(&path).unwrap();
        image::ImageBuffer::<image::Luma<u16>, _>::new(w, h)
            .save(&path)
            .unwrap();
    }
    let r = run(tmp.path(), "static", InitMode::Click, None);
    let first = r.per_frame.iter().position(|f| f.adds_mm.is_some());
    eprintln!(
        "first pose at frame {first:?}, {} of {} frames with a pose, ADD-S {:.3}",
        r.frames_with_pose, r.frames, r.adds_accuracy
    );
    assert_eq!(first, Some(30), "enrolled by the second click");
    assert_eq!(r.frames_with_pose, 10);
    assert_eq!(r.wrong_pose_frames, 0);
}

/// The 28-tooth gear of the look-alike corpus between its two touching look-alikes (8 %
/// smaller and 9 % larger, same colour), seed 1122: the three make one depth blob, three
/// parts' discs large, which the search's blobs left out as too large for the part; its
/// prompts went to the other gears of the scene and every candidate was refused (0 of 90
/// frames with a pose on the corpus). A blob of touching parts now gives a prompt at each of
/// their centres; measured on the corpus's 90 frames: 90 right, 0 wrong.
#[test]
fn the_search_finds_a_gear_between_its_touching_look_alikes() {
    let r = reference_in_clutter(GearParams::new(28, 0.0015, 0.010, 0.0), 1122);
    assert_eq!(r.wrong_pose_frames, 0);
    assert!(r.adds_accuracy > 0.9, "ADD-S {:.3}", r.adds_accuracy);
}

/// The corpus's 40-tooth 4 mm gear in `fast`: motion blur softens its outline, so a tracked
/// pose is often refused by the verification. That refusal is a loss as a failed tracking
/// step is, and the search now repairs it in the same frame as it repairs theirs (before, the
/// frame went without a pose and the search ran in the next). Measured on seed 802's 120
/// frames: ADD-S 0.950 → 1.000, 9 frames repaired, 0 wrong. Since the tracking's prediction
/// averages the last steps and holds the pose (`pose::motion`, `IcpParams::hold`) that scene
/// has 1 refused tracked pose in 120 frames; seed 807 (60 frames) has 3, all repaired right.
#[test]
fn a_tracked_pose_the_verification_refuses_is_re_registered_in_the_same_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let p = GearParams::new(40, 0.0005, 0.004, 0.003);
    scene(tmp.path(), "fast", p, Scenario::Fast, 60, 807);
    let r = run(tmp.path(), "fast", InitMode::Click, None);
    let repaired: Vec<_> = r
        .per_frame
        .iter()
        .filter(|f| {
            f.event == "registered"
                && f.loss_reason
                    .as_deref()
                    .is_some_and(|l| l.starts_with("pose not verified"))
        })
        .collect();
    eprintln!(
        "ADD-S {:.3}, {} frames repaired, wrong {}",
        r.adds_accuracy,
        repaired.len(),
        r.wrong_pose_frames
    );
    assert_eq!(r.wrong_pose_frames, 0);
    assert!(!repaired.is_empty());
    for f in repaired {
        assert_eq!(f.truth, Some(Truth::Right), "frame {}", f.im_id);
    }
    assert!(r.adds_accuracy > 0.95, "ADD-S {:.3}", r.adds_accuracy);
}

/// Clicks whose own segment the verification refuses, on the corpus's clutter scenes (seed
/// 822, the first 12 frames). The 40-tooth gear's click segment is refused ("sees through
/// 10 %"); the search's depth prompt beside the click gives a segment that verifies, and
/// that registration enrolls in the click's frame (its segment, 80 % on the part: a thin
/// gear's segment takes in the table at its rim). The hubbed 36-tooth gear's click
/// segment takes in a touching look-alike (16 % larger than the silhouette) and nothing
/// near the click verifies: nothing is enrolled, the search looks with the refused segment
/// in memory, and its first verified pose (in the same frame) enrolls that pose's visible
/// silhouette — the stored reference holds none of the neighbour (before, the refused
/// click's segment was stored and searched with for good). Both frames are the enrollment.
#[test]
fn a_refused_click_enrolls_only_a_verified_pose_of_the_part() {
    use superpose::bop::scene::Scene;
    use superpose::state::ReferenceStore;
    let tmp = tempfile::tempdir().unwrap();
    let thin = GearParams::new(40, 0.0005, 0.004, 0.003);
    let mut hub = GearParams::new(36, 0.001, 0.008, 0.006);
    hub.hub = Some((0.014, 0.008));
    for (name, p, click_refused) in [("thin", thin, false), ("hub", hub, true)] {
        scene(tmp.path(), name, p, Scenario::Clutter, 12, 822);
        let state = tmp.path().join(format!("{name}_state"));
        let r = run(tmp.path(), name, InitMode::Click, Some(&state));
        eprintln!(
            "{name}: {:?}, {} of {} frames posed, wrong {}",
            r.per_frame[0].event, r.frames_with_pose, r.frames, r.wrong_pose_frames
        );
        assert_eq!(r.wrong_pose_frames, 0, "{name}");
        assert_eq!(r.per_frame[0].event, "enrolled", "{name}");
        // The click's own pose is refused only where nothing beside it verified.
        assert_eq!(
            r.per_frame[0].refused_truth.is_some(),
            click_refused,
            "{name}"
        );
        assert_eq!(r.frames_with_pose, 12, "{name}");
        let reference = ReferenceStore::new(&state).load().unwrap();
        let scene = Scene::open(&tmp.path().join(name).join("test/000001")).unwrap();
        let (index, _) = scene.gt_of(0, 1).unwrap();
        let part = scene.read_mask_visib(0, index).unwrap();
        let inside = reference.mask().iou(&part) * (reference.mask().count() + part.count()) as f64
            / (1.0 + reference.mask().iou(&part));
        let share = inside / reference.mask().count() as f64;
        eprintln!("{name}: {:.3} of the reference's mask on the part", share);
        if name == "hub" {
            assert!(
                share > 0.97,
                "{name}: {share:.3} of the reference on the part"
            );
        }
    }
}

/// gt-mask mode is the upper bound of a perfect segmenter, in tracking as in registration:
/// the oracle's mask of each frame is the tracking mask. The 40-tooth gear (20 mm, 4 mm
/// thick) among clutter, seed 805: tracked without a mask, the track slid off the thin gear
/// and was refused and re-registered again and again (26 of 45 frames with a pose, 19
/// losses); on the oracle's masks every frame is tracked.
#[test]
fn gt_mask_mode_tracks_on_the_oracles_mask() {
    let tmp = tempfile::tempdir().unwrap();
    let p = GearParams::new(40, 0.0005, 0.004, 0.003);
    scene(tmp.path(), "clutter", p, Scenario::Clutter, 45, 805);
    let r = run(tmp.path(), "clutter", InitMode::GtMask, None);
    eprintln!(
        "{} of {} frames with a pose, {} losses, ADD-S {:.3}",
        r.frames_with_pose, r.frames, r.loss_events, r.adds_accuracy
    );
    assert_eq!(r.wrong_pose_frames, 0);
    assert_eq!(r.frames_with_pose, 45);
    assert_eq!(r.loss_events, 0);
}

/// A fine-toothed gear's published turn holds still on a noisy sensor: the 40-tooth gear
/// (module 0.5, teeth ~4 px apart), the harsh noise model, seed 703, turning 0.33° a frame.
/// Its tracked turn about the axis steps by 2-4° a frame (14 frames of 40 stepped more than 2°
/// over the true turn); held within a pixel at its radius of the last published turn
/// (`steady_turn`), only a re-registration steps (one frame), every pose still right.
#[test]
fn a_fine_toothed_gears_published_turn_holds_still_in_noise() {
    let tmp = tempfile::tempdir().unwrap();
    let p = GearParams::new(40, 0.0005, 0.004, 0.003);
    scene(tmp.path(), "noise", p, Scenario::Noise, 40, 703);
    let r = run(tmp.path(), "noise", InitMode::Click, None);
    let steps: Vec<_> = r
        .per_frame
        .iter()
        .filter_map(|f| Some((f.event, f.rotation_step_deg? - f.gt_rotation_step_deg?)))
        .filter(|(_, over)| *over > 2.0)
        .collect();
    eprintln!(
        "{} jumps {steps:?}, {} of {} frames posed, ADD-S {:.3}",
        r.symmetry_jumps, r.frames_with_pose, r.frames, r.adds_accuracy
    );
    assert_eq!(r.wrong_pose_frames, 0);
    assert!(r.adds_accuracy >= 0.97, "{}", r.adds_accuracy);
    assert!(
        steps.iter().all(|(event, _)| *event == "registered") && steps.len() <= 2,
        "{steps:?}"
    );
}

/// ADD-S forgives a flat part's pose shifted in its plane (the face's points find near points
/// on the shifted face), so the eval counts poses off in ADD against the declared symmetries
/// too (`sym_wrong_pose_frames`). The 80-tooth gear (module 0.5, 4 mm thick) among touching
/// look-alikes: without the tracking's off-edges test its track jumped, a frame at a time,
/// 8–11 mm in its plane (0.2–0.27 d; ADD-S read 1.8–2.6 mm), seen through by a fifth with a
/// fifth of its outline on colour edges, where the frame before was seen through nowhere with
/// its outline on edges all round. Such a pose is refused (the rescue's registrations or the
/// same frame's search take over); none is published. Measured on 60 frames: without the test
/// 52 posed, 2 wrong and 5 off in sym-ADD; with it 46 posed, none off.
#[test]
fn a_flat_gears_track_shifted_in_its_plane_is_not_published() {
    let tmp = tempfile::tempdir().unwrap();
    let p = GearParams::new(80, 0.0005, 0.004, 0.006);
    scene(tmp.path(), "clutter", p, Scenario::Clutter, 60, 1190);
    let r = run(tmp.path(), "clutter", InitMode::Click, None);
    eprintln!(
        "{} of {} frames posed, ADD-S {:.3}, wrong {}, sym-ADD wrong {}",
        r.frames_with_pose, r.frames, r.adds_accuracy, r.wrong_pose_frames, r.sym_wrong_pose_frames
    );
    assert_eq!(r.wrong_pose_frames, 0);
    assert_eq!(r.sym_wrong_pose_frames, 0);
    assert!(r.frames_with_pose >= 40, "{}", r.frames_with_pose);
}
