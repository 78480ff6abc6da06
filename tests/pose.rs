//! Pose from a mask on hw_sim frames, bad input, and `superpose eval --init gt-mask` end to end.

mod common;

use std::process::Command;
use std::sync::Arc;

use hw_sim::gear::{GearParams, spur_gear};
use hw_sim::scenario::Scenario;
use hw_sim::scene::{CameraPreset, Simulation};
use superpose::eval::metrics;
use superpose::frame::RgbdFrame;
use superpose::imaging::Mask;
use superpose::mesh::symmetry::SymmetryGroup;
use superpose::pose::{GeometricEstimator, NoPose, PoseEstimator, PoseModel};

fn gear_frame(teeth: u32, seed: u64) -> (PoseModel, RgbdFrame, Mask, superpose::geometry::PoseCo) {
    gear_frame_of(GearParams::new(teeth, 0.001, 0.008, 0.005), seed)
}

/// [`gear_frame`] for any gear.
fn gear_frame_of(
    p: GearParams,
    seed: u64,
) -> (PoseModel, RgbdFrame, Mask, superpose::geometry::PoseCo) {
    let teeth = p.teeth;
    let mesh = spur_gear(&p).unwrap();
    let mut sim = Simulation::new(
        mesh.clone(),
        Scenario::Static,
        10,
        seed,
        CameraPreset::D435,
        Some(p),
    );
    let f = sim.frame(3);
    let part = f.instances.iter().find(|i| i.obj_id == 1).unwrap().clone();
    let frame = RgbdFrame {
        seq: 3,
        stamp: f.stamp,
        color: f.color,
        depth: f.depth,
        intrinsics: f.intrinsics,
        depth_edge_px: 0.0,
        depth_sigma_per_m2: 0.0,
    };
    let mut group =
        SymmetryGroup::discrete(teeth, nalgebra::Vector3::z(), nalgebra::Point3::origin());
    // A plain gear is also symmetric under the face flip.
    let flips: Vec<_> = p
        .symmetries()
        .iter()
        .filter(|m| m[(2, 2)] < 0.0)
        .map(|m| {
            nalgebra::Isometry3::from_parts(
                nalgebra::Translation3::identity(),
                nalgebra::UnitQuaternion::from_matrix(&m.fixed_view::<3, 3>(0, 0).into_owned()),
            )
        })
        .collect();
    group.transforms.extend(flips);
    (
        PoseModel::with_group(Arc::new(mesh), group),
        frame,
        part.mask_visib,
        part.pose,
    )
}

#[test]
fn registers_gears_from_the_ground_truth_mask() {
    let mut est = GeometricEstimator::default();
    // Seeds and tooth counts other than the 20-tooth, seed-11 scenes the defaults were tuned on.
    for (teeth, seed) in [(24, 101), (17, 202), (31, 303)] {
        let (model, frame, mask, gt) = gear_frame(teeth, seed);
        let best = est.register(&frame, &mask, &model).unwrap()[0];
        let err = metrics::sym_add(&model.points, &best.pose, &gt, &model.symmetry);
        assert!(
            err < 0.1 * model.diameter_m,
            "{teeth} teeth: sym-ADD {err} m"
        );
        assert!(best.score > 0.7, "confidence {}", best.score);
    }
}

#[test]
fn bad_masks_and_depth_give_reasons_not_poses() {
    let (model, frame, mask, _) = gear_frame(20, 7);
    let mut est = GeometricEstimator::default();
    let empty = Mask::new(frame.depth.width, frame.depth.height);
    assert_eq!(
        est.register(&frame, &empty, &model).unwrap_err(),
        NoPose::EmptyMask
    );
    // The part's depth is a hole (or NaN): too few valid pixels, not a guess.
    for hole in [0.0f32, f32::NAN] {
        let mut holed = frame.clone();
        for (d, m) in holed.depth.data.iter_mut().zip(&mask.data) {
            if *m {
                *d = hole;
            }
        }
        assert!(matches!(
            est.register(&holed, &mask, &model),
            Err(NoPose::TooFewDepthPixels { .. })
        ));
    }
    let small = Mask::new(10, 10);
    assert!(matches!(
        est.register(&frame, &small, &model),
        Err(NoPose::SizeMismatch { .. })
    ));
    // A mask on the empty table: whatever the best pose is, it does not explain the data.
    let mut table = Mask::new(frame.depth.width, frame.depth.height);
    for y in 400..440 {
        for x in 40..80 {
            table.data[y * frame.depth.width as usize + x] = true;
        }
    }
    match est.register(&frame, &table, &model) {
        Err(NoPose::LowScore { score, .. }) => assert!(score < 0.3),
        Ok(c) => panic!("a pose on the bare table, score {}", c[0].score),
        Err(e) => panic!("unexpected {e}"),
    }
}

#[test]
fn eval_gt_mask_writes_every_report_key() {
    let tmp = tempfile::tempdir().unwrap();
    let p = GearParams::new(22, 0.001, 0.007, 0.004);
    let mut sim = Simulation::new(
        spur_gear(&p).unwrap(),
        Scenario::Slow,
        30,
        42,
        CameraPreset::D435,
        Some(p),
    );
    hw_sim::writer::write_dataset(&mut sim, tmp.path(), 42, &p.symmetries()).unwrap();
    let report = tmp.path().join("report.json");
    let results = tmp.path().join("results.csv");
    let out = Command::new(env!("CARGO_BIN_EXE_superpose"))
        .args([
            "eval",
            "--dataset",
            tmp.path().to_str().unwrap(),
            "--init",
            "gt-mask",
        ])
        .args([
            "--report",
            report.to_str().unwrap(),
            "--results",
            results.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    for key in [
        "frames",
        "frames_with_gt",
        "frames_with_pose",
        "add_accuracy_0.1d",
        "adds_accuracy_0.1d",
        "sym_add_accuracy_0.1d",
        "auc_add",
        "auc_adds",
        "mean_iou",
        "false_pose_frames",
        "loss_events",
        "recoveries",
        "max_frames_to_recover",
        "latency_ms",
        "symmetry_jumps",
        "segmenter",
    ] {
        assert!(r.get(key).is_some(), "report key {key}");
    }
    for stage in ["match", "segment", "register", "track", "end_to_end"] {
        assert!(r["latency_ms"].get(stage).is_some(), "latency {stage}");
    }
    assert_eq!(r["segmenter"], "oracle");
    assert_eq!(r["frames"], 30);
    assert!(
        r["adds_accuracy_0.1d"].as_f64().unwrap() >= 0.9,
        "{}",
        r["adds_accuracy_0.1d"]
    );
    assert_eq!(r["false_pose_frames"], 0);
    let rows = superpose::bop::read_results(&results).unwrap();
    assert_eq!(rows.len() as u64, r["frames_with_pose"].as_u64().unwrap());
    // `--init click`: one click, then the depth segmenter; no oracle. The enrolled reference
    // goes to --state.
    let state = tmp.path().join("state");
    let eval = |init: &str, state: Option<&std::path::Path>, report: &std::path::Path| {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_superpose"));
        cmd.args(["eval", "--dataset", tmp.path().to_str().unwrap()])
            .args(["--init", init, "--report", report.to_str().unwrap()]);
        if let Some(s) = state {
            cmd.arg("--state").arg(s);
        }
        cmd.output().unwrap()
    };
    let click_report = tmp.path().join("click.json");
    let out = eval("click", Some(&state), &click_report);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let c: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&click_report).unwrap()).unwrap();
    assert_eq!(c["segmenter"], "depth");
    assert!(
        c["adds_accuracy_0.1d"].as_f64().unwrap() >= 0.9,
        "{}",
        c["adds_accuracy_0.1d"]
    );
    assert!(c["mean_iou"].as_f64().unwrap() >= 0.8, "{}", c["mean_iou"]);
    assert_eq!(c["false_pose_frames"], 0);
    assert!(state.join("reference.json").is_file());
    // `--init reference`: no click; the stored reference starts the search.
    let ref_report = tmp.path().join("reference.json");
    let out = eval("reference", Some(&state), &ref_report);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&ref_report).unwrap()).unwrap();
    assert_eq!(r["backends"]["matcher"], "orb+blob");
    assert_eq!(r["per_frame"][0]["event"], "registered");
    assert_eq!(r["false_pose_frames"], 0);
    // Without a state directory, or with a broken reference: exit 2, the file named.
    let out = eval("reference", None, &ref_report);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--state"));
    std::fs::write(state.join("reference.json"), b"{ not json").unwrap();
    let out = eval("reference", Some(&state), &ref_report);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("reference.json"));
}

/// The tooth count and the axis itself: with the samples' mean as the centre a 12-tooth
/// gear came out 2-fold about an in-plane axis, and 40 chamfered teeth at 52 000 triangles
/// 42-fold; an axis from the samples' covariance was up to 0.9° off.
#[test]
fn auto_symmetry_finds_the_tooth_count() {
    for (teeth, module, bore, hub, chamfer, detail) in [
        (17, 0.0012, 0.003, None, 0.0, 1),
        (20, 0.001, 0.003, None, 0.0, 1),
        (32, 0.0008, 0.003, Some((0.012, 0.004)), 0.0, 1),
        (47, 0.0005, 0.003, None, 0.0, 1),
        (12, 0.001, 0.008, None, 0.0, 1),
        (40, 0.001, 0.008, None, 0.0004, 3),
        (41, 0.001, 0.008, None, 0.0004, 3),
    ] {
        let p = GearParams {
            hub,
            chamfer_m: chamfer,
            detail,
            ..GearParams::new(teeth, module, 0.006, bore)
        };
        let g = superpose::mesh::symmetry::detect(&spur_gear(&p).unwrap());
        // Its turns, and (both faces alike without a hub) as many half-turns that flip it:
        // each one of the gear's own, as `hw-sim gear` declares them (within 0.2°, 20 µm).
        let declared = p.symmetries();
        let faces = if hub.is_none() { 2 } else { 1 };
        assert_eq!(
            g.transforms.len(),
            faces * teeth as usize,
            "{teeth} teeth: {}",
            g.description
        );
        assert!(g.axis.unwrap().z.abs() > 0.99999, "{}", g.description);
        for t in g.transforms.iter().skip(1) {
            let m = t.to_homogeneous();
            let close = declared.iter().any(|d| {
                let rotation = |m: &nalgebra::Matrix4<f64>| m.fixed_view::<3, 3>(0, 0).into_owned();
                // Both are rotations: the angle of Rᵀ·R' from its trace.
                let rel = rotation(d).transpose() * rotation(&m);
                let turn = ((rel.trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos();
                let shift = (d.fixed_view::<3, 1>(0, 3) - m.fixed_view::<3, 1>(0, 3)).norm();
                turn < 0.2f64.to_radians() && shift < 2e-5
            });
            assert!(close, "{teeth} teeth: {t} is none of the gear's symmetries");
        }
    }
    let real = superpose::mesh::load(&common::gear_obj(), superpose::mesh::Units::Auto).unwrap();
    assert_eq!(
        superpose::mesh::symmetry::detect(&real).transforms.len(),
        20
    );
}

/// A point-in-polygon test (even–odd rule) for the hand-drawn mask below.
fn inside(poly: &[(f64, f64)], x: f64, y: f64) -> bool {
    let mut c = false;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        if (a.1 > y) != (b.1 > y) && x < a.0 + (y - a.1) * (b.0 - a.0) / (b.1 - a.1) {
            c = !c;
        }
    }
    c
}

#[test]
fn real_lmo_frame_can_registers_onto_a_hand_drawn_mask() {
    let dir = common::shared_data().join("lmo_can_example_sam6d");
    let tmp = tempfile::tempdir().unwrap();
    let scene_dir = common::lmo_scene(tmp.path());
    let frame = superpose::bop::Scene::open(&scene_dir)
        .unwrap()
        .read_frame(0)
        .unwrap();
    // The white watering can ("can", LM-O object 5), outlined by eye on a 5× zoom of rgb.png.
    let outline = [
        (384.0, 234.0),
        (395.0, 229.0),
        (410.0, 227.0),
        (418.0, 225.0),
        (426.0, 229.0),
        (430.0, 240.0),
        (431.0, 260.0),
        (430.0, 286.0),
        (428.0, 300.0),
        (420.0, 306.0),
        (405.0, 309.0),
        (400.0, 318.0),
        (392.0, 321.0),
        (382.0, 318.0),
        (378.0, 305.0),
        (379.0, 290.0),
        (380.0, 260.0),
        (381.0, 240.0),
    ];
    let mut mask = Mask::new(640, 480);
    for y in 0..480u32 {
        for x in 0..640u32 {
            mask.data[(y * 640 + x) as usize] = inside(&outline, x as f64, y as f64);
        }
    }
    let can =
        superpose::mesh::load(&dir.join("obj_000005.ply"), superpose::mesh::Units::Auto).unwrap();
    let model = PoseModel::new(
        Arc::new(can),
        &superpose::mesh::symmetry::SymmetrySpec::None,
    );
    let mut est = GeometricEstimator::default();
    let best = est.register(&frame, &mask, &model).unwrap()[0];
    let out = superpose::render::Renderer::new().render(
        &frame.intrinsics,
        &[superpose::render::SceneObject {
            mesh: &model.mesh,
            pose: best.pose,
            id: 1,
        }],
        &superpose::render::RenderOptions::depth_only(),
    );
    let iou = out.mask(1).iou(&mask);
    eprintln!("LM-O can: silhouette IoU {iou:.3}, score {:.3}", best.score);
    assert!(
        iou >= 0.8,
        "silhouette IoU {iou:.3} (score {:.3})",
        best.score
    );
}

/// The verification on one real frame of a 20-tooth gear: the true pose passes; a pose off
/// to the side, a pose sunk behind the part, and the poses of a look-alike 8 % larger or 9 %
/// smaller than the object seen (the part's model where a look-alike lies) are refused.
#[test]
fn verification_refuses_shifted_sunk_and_lookalike_poses() {
    use superpose::pose::verify::{Thresholds, evidence};
    let (model, frame, mask, truth) = gear_frame(20, 7);
    let mut renderer = superpose::render::Renderer::new();
    let t = Thresholds::REGISTER;
    let d = model.diameter_m;
    let scaled = |f: f64| {
        let p = GearParams::new(20, 0.001 * f, 0.008, 0.005);
        PoseModel::new(
            Arc::new(spur_gear(&p).unwrap()),
            &superpose::mesh::symmetry::SymmetrySpec::None,
        )
    };
    let moved = |dx: f64, dz: f64| {
        superpose::geometry::PoseCo::from_parts(
            truth.rotation(),
            truth.translation() + nalgebra::Vector3::new(dx, 0.0, dz),
        )
    };
    let e = evidence(&mut renderer, &model, &frame, Some(&mask), &truth);
    println!("true {e:?}");
    assert_eq!(t.check(&e, true, 0.9), Ok(()), "{e:?}");
    for (what, m, pose) in [
        ("shifted 0.15 d", &model, moved(0.15 * d, 0.0)),
        ("sunk 0.5 d", &model, moved(0.0, 0.5 * d)),
        ("an 8 % larger model", &scaled(1.08), truth),
        ("a 9 % smaller model", &scaled(1.0 / 1.09), truth),
    ] {
        let e = evidence(&mut renderer, m, &frame, Some(&mask), &pose);
        println!(
            "{what}: {e:?} spill {:.2} rim {:.2}",
            e.spill(),
            e.rim_agreement()
        );
        assert!(t.check(&e, true, 0.9).is_err(), "{what} passed: {e:?}");
    }
}

/// A thin gear (80 teeth, module 0.5 mm, 4 mm wide: thinner than the depth tolerance) lying
/// on the table: its true pose passes; the pose moved 0.3 d across the table sees the table
/// where its face should be — within the tolerance of the face, but nearer the table than
/// the face — and is refused.
#[test]
fn a_thin_parts_pose_on_the_table_beside_it_is_refused() {
    use superpose::pose::verify::{Thresholds, evidence};
    let (model, frame, mask, truth) = gear_frame_of(GearParams::new(80, 0.0005, 0.004, 0.006), 5);
    let mut renderer = superpose::render::Renderer::new();
    let e = evidence(&mut renderer, &model, &frame, Some(&mask), &truth);
    println!("true {e:?}");
    assert_eq!(Thresholds::REGISTER.check(&e, true, 0.9), Ok(()), "{e:?}");
    let beside = superpose::geometry::PoseCo::from_parts(
        truth.rotation(),
        truth.translation() + nalgebra::Vector3::new(0.3 * model.diameter_m, 0.0, 0.0),
    );
    let e = evidence(&mut renderer, &model, &frame, None, &beside);
    println!("beside {e:?}");
    assert!(e.on_table * 10 > e.rendered, "the table seen: {e:?}");
    assert!(Thresholds::REGISTER.check(&e, false, 0.9).is_err(), "{e:?}");
}

/// The verification on real YCB-Video depth: the foam brick stands upright on the table, and
/// at its foot the ring just outside the outline meets the table at the brick's own depth.
/// The table is the plane the part stands on, so it does not count as the part going on: the
/// true pose passes. A model 8 % smaller at the same place (a pose on a larger look-alike):
/// its ring lies on the brick's faces, which the support does not explain (spill 0.47, under
/// the threshold: 2–4 mm inside a face is beyond the ring's tolerance), and the brick's
/// segment overflows its silhouette by 19 %: refused.
#[test]
fn verification_takes_the_table_at_a_standing_part_for_its_support() {
    use superpose::bop::scene::Scene;
    use superpose::mesh::symmetry::SymmetrySpec;
    use superpose::mesh::{self, Units};
    use superpose::pose::verify::{Thresholds, evidence};
    let data = common::shared_data().join("ycbv_real_bop");
    let scene = Scene::open(&data.join("test/000001")).unwrap();
    let frame = scene.read_frame(0).unwrap();
    let (index, truth) = scene.gt_of(0, 21).expect("the foam brick's ground truth");
    let mask = scene.read_mask_visib(0, index).unwrap();
    let brick = mesh::load(&data.join("models/obj_000021.ply"), Units::Millimetres).unwrap();
    let model = PoseModel::new(Arc::new(brick.clone()), &SymmetrySpec::None);
    let mut renderer = superpose::render::Renderer::new();
    let e = evidence(&mut renderer, &model, &frame, Some(&mask), &truth);
    println!("true {e:?} spill {:.2}", e.spill());
    assert!(
        e.ring_on_support > e.ring / 4,
        "the table at the brick's foot is its support: {e:?}"
    );
    let score = superpose::pose::score::score(
        &mut renderer,
        &model,
        &frame,
        Some(&mask),
        &truth,
        superpose::pose::score::Silhouette::Occluded,
    );
    assert_eq!(
        Thresholds::REGISTER.check(&e, true, score.score),
        Ok(()),
        "{e:?}, score {score:?}"
    );
    let centre = brick.bbox_center().cast::<f32>();
    let mut smaller = brick;
    for p in &mut smaller.positions {
        *p = centre + (*p - centre) * 0.92;
    }
    let small = PoseModel::new(Arc::new(smaller), &SymmetrySpec::None);
    let e = evidence(&mut renderer, &small, &frame, Some(&mask), &truth);
    println!("8 % smaller {e:?} spill {:.2}", e.spill());
    assert_eq!(e.ring_on_support, 0, "{e:?}");
    assert!(
        matches!(
            Thresholds::REGISTER.check(&e, true, 0.9),
            Err(superpose::pose::verify::Refusal::Overflow { .. })
        ),
        "{e:?}"
    );
}

/// `superpose eval --overlay DIR --plot FILE`: one PNG per frame, the size of the frame, with
/// the estimate's green and the ground truth's magenta drawn on the part; an SVG with one
/// truth mark per published pose; an overlay folder that cannot be made is a one-line error
/// naming `--overlay` (exit 1).
#[test]
fn eval_draws_every_frame_and_plots_the_run() {
    let tmp = tempfile::tempdir().unwrap();
    let p = GearParams::new(22, 0.001, 0.007, 0.004);
    let mut sim = Simulation::new(
        spur_gear(&p).unwrap(),
        Scenario::Slow,
        8,
        43,
        CameraPreset::D435,
        Some(p),
    );
    hw_sim::writer::write_dataset(&mut sim, tmp.path(), 43, &p.symmetries()).unwrap();
    let (overlay, plot, report) = (
        tmp.path().join("overlay"),
        tmp.path().join("plot.svg"),
        tmp.path().join("report.json"),
    );
    let eval = |overlay: &std::path::Path| {
        Command::new(env!("CARGO_BIN_EXE_superpose"))
            .args(["eval", "--dataset", tmp.path().to_str().unwrap()])
            .arg("--overlay")
            .arg(overlay)
            .arg("--plot")
            .arg(&plot)
            .arg("--report")
            .arg(&report)
            .output()
            .unwrap()
    };
    let out = eval(&overlay);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    let scene = superpose::bop::Scene::open(&tmp.path().join("test/000001")).unwrap();
    let colour =
        |c: &image::Rgb<u8>, want: [u8; 3]| c.0.iter().zip(want).all(|(&a, b)| a.abs_diff(b) < 8);
    for im in scene.image_ids() {
        let png = superpose::imaging::read_rgb(&overlay.join(format!("{im:06}.png"))).unwrap();
        let frame = scene.read_frame(im).unwrap();
        assert_eq!(png.dimensions(), frame.color.dimensions());
        let green = png
            .pixels()
            .filter(|c| colour(c, superpose::overlay::ESTIMATE))
            .count();
        let magenta = png
            .pixels()
            .filter(|c| colour(c, superpose::overlay::GROUND_TRUTH))
            .count();
        assert!(
            magenta > 20,
            "frame {im}: the ground truth drawn ({magenta} px)"
        );
        let posed = r["per_frame"][im as usize]["score"].is_number();
        assert_eq!(
            green > 50,
            posed,
            "frame {im}: {green} green px, pose {posed}"
        );
    }
    let svg = std::fs::read_to_string(&plot).unwrap();
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    let marks = svg.matches(r##"r="2" fill="#"##).count();
    assert_eq!(
        marks as u64,
        r["frames_with_pose"].as_u64().unwrap(),
        "{svg}"
    );
    // A file where the overlay folder should be.
    let blocked = tmp.path().join("blocked");
    std::fs::write(&blocked, "x").unwrap();
    let out = eval(&blocked.join("sub"));
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    let errors: Vec<&str> = err
        .lines()
        .filter(|l| l.starts_with("superpose:"))
        .collect();
    assert!(
        errors.len() == 1 && errors[0].contains("--overlay"),
        "{err}"
    );
}

/// A part half behind an occluder: its score is that of what is seen of it. The 20-tooth
/// gear's left half is covered by something 5 cm in front, and the mask is the right half
/// (what a tracking segment follows, and what the segmenter gives a registration). Over the
/// whole silhouette the IoU would halve the score — the supervisor would read a loss (quality
/// 0.35) at a third visible, a registration could never pass (its accept score 0.3, its
/// confidence 0.6); over the visible silhouette (tracking) and over the silhouette without
/// the occluder seen outside the segment (registration) the score stays the unoccluded one.
/// When the segment takes in what lies in front (the pose sunk behind the part's own surface,
/// as a pose behind a look-alike the segment grew onto), the registration's score counts it.
/// A pose sunk behind the part sees only surfaces in front of it and scores nothing.
#[test]
fn an_occluded_parts_score_is_that_of_what_is_seen_of_it() {
    use superpose::pose::score::{Silhouette, score};
    use superpose::pose::verify::{Refusal, Thresholds, evidence};
    let (model, mut frame, mask, truth) = gear_frame(20, 7);
    let mut renderer = superpose::render::Renderer::new();
    let clear = score(
        &mut renderer,
        &model,
        &frame,
        Some(&mask),
        &truth,
        Silhouette::Visible,
    );
    let [x0, y0, w, h] = mask.bbox().unwrap();
    let mut seen = mask.clone();
    for y in y0.saturating_sub(5)..y0 + h + 5 {
        for x in x0.saturating_sub(5)..x0 + w / 2 {
            if let Some(z) = frame.depth.get(x, y) {
                frame.depth.data[(y * frame.depth.width + x) as usize] = z - 0.05;
            }
            seen.data[(y * mask.width + x) as usize] = false;
        }
    }
    let mut scored = |mask: &Mask, pose: &superpose::geometry::PoseCo, silhouette| {
        score(&mut renderer, &model, &frame, Some(mask), pose, silhouette)
    };
    let visible = scored(&seen, &truth, Silhouette::Visible);
    let occluded = scored(&seen, &truth, Silhouette::Occluded);
    println!("clear {clear:?}\nvisible {visible:?}\noccluded {occluded:?}");
    assert!(clear.score > 0.8, "{clear:?}");
    for s in [visible, occluded] {
        assert!((s.score - clear.score).abs() < 0.05, "{s:?}");
    }
    assert_eq!(visible.depth_agreement, occluded.depth_agreement);
    let sunk = superpose::geometry::PoseCo::from_parts(
        truth.rotation(),
        truth.translation() + nalgebra::Vector3::new(0.0, 0.0, 0.5 * model.diameter_m),
    );
    for silhouette in [Silhouette::Visible, Silhouette::Occluded] {
        let s = scored(&seen, &sunk, silhouette);
        assert!(s.score < 0.1, "sunk {silhouette:?} {s:?}");
    }
    // The registration is published on the segment that leaves the occluder out; on one that
    // takes it in, nothing explains what lies in front of the pose.
    let mut verdict = |mask: &Mask| {
        let e = evidence(&mut renderer, &model, &frame, Some(mask), &truth);
        println!("{e:?}");
        Thresholds::REGISTER.check(&e, true, occluded.score)
    };
    assert_eq!(verdict(&seen), Ok(()));
    assert!(
        matches!(verdict(&mask), Err(Refusal::UnexplainedFront { fraction }) if fraction > 0.3),
        "{:?}",
        verdict(&mask)
    );
}

/// Real YCB-Video depth (Kinect-style holes and noise, depth registered to colour by the
/// sensor): what the pipeline publishes of each of the seven instances, from its ground-truth
/// mask and from a click, is right, at the default acceptance threshold and at 0.35.
///
/// From the mask, six of seven are published. The models are convex hulls (SOURCE.txt): the
/// mug's fills in its cavity, which the camera sees into over 23 % of the rendered pixels —
/// a hollow enclosed by its rim, no evidence against the pose (`pose::score::SeeThrough`;
/// before, the mug was refused, seen through by 35 %). The pitcher's hull runs straight from
/// its spout and its handle down to its foot, where the camera sees the table past its
/// outline: refused (rim 43 % confirmed). The gelatin box and the sugar box are published
/// since the support plane under them is the desk and the round table, not the floor seen
/// beyond their edges (`geometry::plane::support`), so the ring at their feet lies on it.
/// From a click, three (four at 0.35: the potted meat can's right pose scores 0.39): the
/// master chef can's click lands on a pink stripe of its label and the gelatin box's on its
/// front face, whose colour models cut the parts to 11 % and 53 %; the segment grown by depth
/// alone (`Segmenter::alternatives`) registers and verifies.
#[test]
fn real_ycbv_depth_publishes_only_right_poses() {
    use superpose::eval::{EvalOptions, InitMode};
    let data = common::shared_data().join("ycbv_real_bop");
    let cases = [
        (
            InitMode::GtMask,
            None,
            &[(1, 8), (1, 14), (1, 21), (2, 1), (2, 3), (2, 9)][..],
        ),
        (InitMode::Click, None, &[(1, 8), (1, 21), (2, 1)]),
        (
            InitMode::Click,
            Some(0.35),
            &[(1, 8), (1, 21), (2, 1), (2, 9)],
        ),
    ];
    for (init, accept, expected) in cases {
        let mut published = Vec::new();
        for (scene, obj) in [(1, 8), (1, 14), (1, 21), (2, 1), (2, 3), (2, 9), (2, 11)] {
            let mut opts = EvalOptions::new(data.clone(), init);
            (opts.scene_id, opts.obj_id) = (scene, obj);
            if let Some(c) = accept {
                opts.settings.verify_register.min_confidence = c;
            }
            let (report, _) = superpose::eval::run(&opts).unwrap();
            let frame = &report.per_frame[0];
            println!(
                "{init:?} accept {accept:?} scene {scene} obj {obj}: {} ADD-S {:?} mm \
                 confidence {:?} {:?}",
                frame.event, frame.adds_mm, frame.score, frame.loss_reason
            );
            assert_eq!(report.wrong_pose_frames, 0, "scene {scene} obj {obj}");
            if let Some(adds) = frame.adds_mm {
                assert!(
                    adds < 0.1 * report.diameter_mm,
                    "scene {scene} obj {obj}: published {adds:.1} mm off"
                );
                published.push((scene, obj));
            }
        }
        assert_eq!(published, expected, "{init:?} accept {accept:?}");
    }
}

/// The IndustReal round peg (12 mm × 51 mm, a smooth mesh) seen from the side, 120 noisy
/// points as the registration's coarse stage takes them: rotation about the peg's axis is
/// unconstrained, and a hypothesis started off the part has few matches at first. No start
/// throws the pose away (before each step was bounded by the gate, the coarse ICP sent the
/// round peg's hypotheses metres off in the corpus's fast scenes, and none registered).
#[test]
fn icp_never_throws_a_peg_seen_from_the_side_away() {
    use nalgebra::{Point3, UnitQuaternion, Vector3};
    use superpose::mesh::symmetry::SymmetrySpec;
    use superpose::mesh::{self, Units};
    use superpose::pose::icp::{IcpParams, align};
    let path =
        common::shared_data().join("pegs_industreal_isaacgymenvs/industreal_round_peg_12mm.obj");
    let peg = mesh::load(&path, Units::Metres).unwrap();
    let model = PoseModel::new(Arc::new(peg), &SymmetrySpec::None);
    let d = model.diameter_m;
    let truth = superpose::geometry::PoseCo::from_parts(
        UnitQuaternion::from_euler_angles(1.4, 0.2, 0.5),
        Vector3::new(0.02, -0.01, 0.55),
    );
    let rot = truth.rotation().cast::<f32>();
    let iso = truth.isometry().cast::<f32>();
    let mut rng = superpose::rng::Rng::new(7);
    let visible: Vec<Point3<f32>> = model
        .points
        .iter()
        .zip(&model.normals)
        .filter(|(p, n)| (rot * *n).dot(&(iso * *p).coords) < 0.0)
        .map(|(p, _)| iso * p + Vector3::new(0.0, 0.0, (rng.normal() * 0.001) as f32))
        .collect();
    let step = visible.len().div_ceil(120);
    let observed: Vec<Point3<f32>> = visible.iter().step_by(step).copied().collect();
    let centre = truth.transform_point(&model.center);
    let mut worst = 0.0f64;
    for k in 0..60 {
        let r = UnitQuaternion::from_euler_angles(
            rng.range(-3.1, 3.1),
            rng.range(-1.5, 1.5),
            rng.range(-3.1, 3.1),
        );
        let start = centre.coords
            + Vector3::new(
                rng.range(-0.2, 0.2),
                rng.range(-0.2, 0.2),
                rng.range(-0.2, 0.2),
            ) * d;
        let init = superpose::geometry::PoseCo::from_parts(r, start - r * model.center.coords);
        let out = align(&model, &observed, &init, &IcpParams::for_diameter(d, 5));
        let off = (out.pose.transform_point(&model.center) - centre).norm();
        worst = worst.max(off);
        // Bounded steps: 0.91 d at worst (a local fit); unbounded: 14.8 m.
        assert!(off < 1.5 * d, "start {k}: the centre ends {off:.3} m off");
    }
    println!(
        "{} points; worst centre offset {worst:.4} m (d {d:.3} m)",
        observed.len()
    );
}

/// A part whose shape has more symmetries than its colours (a box red on one half, blue on the
/// other: its shape has four half-turns, its colours two) is registered in the turn its
/// colours show. Depth cannot tell the two shape twins apart; without the colours' check the
/// registration took the twin on 4 of these 6 scenes (every frame of them wrong by ADD over
/// the declared symmetries).
#[test]
fn the_colours_pick_which_of_a_shapes_twins_the_camera_sees() {
    use nalgebra::{Matrix4, Rotation3, Vector3};
    use superpose::eval::{EvalOptions, InitMode};
    let tmp = tempfile::tempdir().unwrap();
    let mut part = superpose::mesh::primitives::cuboid([0.07, 0.035, 0.045]);
    part.colors = Some(
        part.positions
            .iter()
            .map(|p| {
                if p.x > 0.0 {
                    [0.85, 0.15, 0.1]
                } else {
                    [0.1, 0.2, 0.85]
                }
            })
            .collect(),
    );
    // Declared as the colours have it: the half-turn about x only.
    let flip_x = Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let declared: [Matrix4<f64>; 1] = [flip_x.to_homogeneous()];
    let part = Arc::new(part);
    let group = superpose::mesh::symmetry::detect(&part);
    let model = PoseModel::with_group(part.clone(), SymmetryGroup::none());
    assert_eq!(group.transforms.len(), 4, "{}", group.description);
    assert_eq!(
        model.twins().len(),
        3,
        "no symmetry declared: every shape turn is a twin"
    );
    for seed in 1..=6u64 {
        let dir = tmp.path().join(format!("box{seed}"));
        let mut sim = Simulation::new(
            (*part).clone(),
            Scenario::Static,
            2,
            seed,
            CameraPreset::D435,
            None,
        );
        hw_sim::writer::write_dataset(&mut sim, &dir, seed, &declared).unwrap();
        let (report, _) =
            superpose::eval::run(&EvalOptions::new(dir.clone(), InitMode::GtMask)).unwrap();
        assert_eq!(report.frames_with_pose, 2, "seed {seed}: {report:?}");
        assert_eq!(
            (report.wrong_pose_frames, report.sym_wrong_pose_frames),
            (0, 0),
            "seed {seed}: the twin's turn published"
        );
    }
}
