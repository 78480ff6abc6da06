//! The simulator end to end: gear → scene → BOP files that superpose's BOP reader reads, the
//! same bytes for the same seed, and ground truth consistent with the rendered depth.

use std::path::Path;
use std::process::Command;

use hw_sim::gear::{GearParams, spur_gear};
use hw_sim::scenario::Scenario;
use hw_sim::scene::{CameraPreset, Simulation};
use hw_sim::sensor::SensorParams;
use nalgebra::Point3;
use superpose::bop::{Scene, read_models_info};
use superpose::mesh::{self, Units};

fn hw_sim(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_hw-sim"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "hw-sim {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((
                    p.strip_prefix(dir).unwrap().display().to_string(),
                    std::fs::read(&p).unwrap(),
                ));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn render_cli_writes_a_bop_scene_that_reads_back() {
    let tmp = tempfile::tempdir().unwrap();
    let obj = tmp.path().join("gear.obj");
    let obj_s = obj.to_str().unwrap();
    hw_sim(&[
        "gear", "--teeth", "24", "--module", "1.0", "--width", "6", "--bore", "5", "--out", obj_s,
    ]);
    let out = tmp.path().join("fast");
    let printed = hw_sim(&[
        "render",
        "--mesh",
        obj_s,
        "--scenario",
        "fast",
        "--frames",
        "90",
        "--seed",
        "7",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(printed.contains("90 frames of fast"), "{printed}");

    // Exactly the BOP layout: zero-padded names, the JSON keys of DESIGN.md 6.
    let scene_dir = out.join("test/000001");
    for sub in [
        "rgb/000000.png",
        "rgb/000089.png",
        "depth/000045.png",
        "mask_visib/000045_000000.png",
        "mask/000045_000000.png",
    ] {
        assert!(scene_dir.join(sub).is_file(), "{sub}");
    }
    assert!(out.join("models/obj_000001.ply").is_file());
    let gt: serde_json::Value =
        serde_json::from_slice(&std::fs::read(scene_dir.join("scene_gt.json")).unwrap()).unwrap();
    let first = &gt["0"][0];
    for key in ["obj_id", "cam_R_m2c", "cam_t_m2c"] {
        assert!(!first[key].is_null(), "scene_gt.json key {key}");
    }
    let cam: serde_json::Value =
        serde_json::from_slice(&std::fs::read(scene_dir.join("scene_camera.json")).unwrap())
            .unwrap();
    assert_eq!(cam["0"]["cam_K"].as_array().unwrap().len(), 9);
    assert!(cam["0"]["depth_scale"].as_f64().is_some());
    let info: serde_json::Value =
        serde_json::from_slice(&std::fs::read(scene_dir.join("scene_gt_info.json")).unwrap())
            .unwrap();
    for key in [
        "bbox_obj",
        "bbox_visib",
        "px_count_all",
        "px_count_valid",
        "px_count_visib",
        "visib_fract",
    ] {
        assert!(!info["0"][0][key].is_null(), "scene_gt_info.json key {key}");
    }

    let scene = Scene::open(&scene_dir).unwrap();
    assert_eq!(scene.image_ids().len(), 90);
    let frame = scene.read_frame(45).unwrap();
    assert_eq!(frame.color.dimensions(), (640, 480));
    let (gt_index, pose) = scene.gt_of(45, 1).unwrap();
    let mask = scene.read_mask_visib(45, gt_index).unwrap();
    assert!(mask.count() > 100);
    // The ground-truth pose projects the gear's centre inside its visible mask's box.
    let uv = frame
        .intrinsics
        .project(&pose.transform_point(&Point3::origin()))
        .unwrap();
    let b = mask.bbox().unwrap();
    assert!(
        uv.x >= b[0] as f64
            && uv.x <= (b[0] + b[2]) as f64
            && uv.y >= b[1] as f64
            && uv.y <= (b[1] + b[3]) as f64
    );

    let models = read_models_info(&out.join("models/models_info.json")).unwrap();
    let m1 = &models[&1];
    // Tip to opposite tip across the face width: hypot(outer diameter 26, width 6) mm.
    assert!(
        (m1.diameter - 26f64.hypot(6.0)).abs() < 0.05,
        "diameter {} mm",
        m1.diameter
    );
    assert_eq!(m1.symmetries_discrete.len(), 2 * 24 - 1);
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("scenario.json")).unwrap()).unwrap();
    assert!(summary["peak_speed_m_s"].as_f64().unwrap() >= 1.0);
    assert!(summary["peak_angular_speed_deg_s"].as_f64().unwrap() >= 180.0);
}

/// `--symmetry-flip` declares the half-turn across the axis with each turn: for a box, the
/// group superpose's `symmetry = "auto"` finds (its three half-turns about the centre).
#[test]
fn render_cli_declares_a_box_flipped_as_auto_finds_it() {
    let tmp = tempfile::tempdir().unwrap();
    let ply = tmp.path().join("box.ply");
    // Off the origin, as a CAD's part often is: the turns are about its centre.
    let mut part = mesh::primitives::cuboid([0.012, 0.008, 0.05]);
    for p in &mut part.positions {
        p.z += 0.028;
    }
    mesh::ply::write(&part, &ply, 1000.0).unwrap();
    let out = tmp.path().join("scene");
    let args = |extra: &[&'static str]| {
        let mut a = vec!["render", "--mesh", ply.to_str().unwrap(), "--units", "mm"];
        a.extend_from_slice(extra);
        a.extend_from_slice(&["--scenario", "static", "--frames", "1", "--out"]);
        a.push(out.to_str().unwrap());
        a.into_iter().map(String::from).collect::<Vec<_>>()
    };
    let alone = Command::new(env!("CARGO_BIN_EXE_hw-sim"))
        .args(args(&["--symmetry-flip"]))
        .output()
        .unwrap();
    assert!(!alone.status.success());
    assert!(
        String::from_utf8_lossy(&alone.stderr).contains("--symmetry-flip adds to"),
        "{}",
        String::from_utf8_lossy(&alone.stderr)
    );
    let a = args(&["--symmetry-teeth", "2", "--symmetry-flip"]);
    hw_sim(&a.iter().map(String::as_str).collect::<Vec<_>>());
    let models = read_models_info(&out.join("models/models_info.json")).unwrap();
    let declared = models[&1].symmetry_group();
    assert_eq!(declared.transforms.len(), 4, "{}", declared.description);
    let read = mesh::load(&out.join("models/obj_000001.ply"), Units::Millimetres).unwrap();
    let found = superpose::mesh::symmetry::detect(&read);
    assert_eq!(found.transforms.len(), 4, "{}", found.description);
    for t in &found.transforms {
        assert!(
            declared
                .transforms
                .iter()
                .any(|d| d.rotation.angle_to(&t.rotation) < 1e-6
                    && (d.translation.vector - t.translation.vector).norm() < 1e-6),
            "auto found {t}, which is not declared"
        );
    }
}

#[test]
fn same_seed_same_bytes_other_seed_other_bytes() {
    let tmp = tempfile::tempdir().unwrap();
    let obj = tmp.path().join("g.obj");
    hw_sim(&[
        "gear",
        "--teeth",
        "16",
        "--module",
        "1.5",
        "--width",
        "8",
        "--out",
        obj.to_str().unwrap(),
    ]);
    let run = |seed: &str, name: &str| {
        let out = tmp.path().join(name);
        hw_sim(&[
            "render",
            "--mesh",
            obj.to_str().unwrap(),
            "--scenario",
            "noise",
            "--frames",
            "6",
            "--seed",
            seed,
            "--out",
            out.to_str().unwrap(),
        ]);
        files(&out)
    };
    let (a, b, c) = (run("3", "a"), run("3", "b"), run("4", "c"));
    assert_eq!(a.len(), b.len());
    for ((na, da), (nb, db)) in a.iter().zip(&b) {
        assert_eq!(na, nb);
        assert!(da == db, "{na} differs between two runs with the same seed");
    }
    let rgb = |v: &[(String, Vec<u8>)]| {
        v.iter()
            .find(|(n, _)| n.ends_with("rgb/000003.png"))
            .unwrap()
            .1
            .clone()
    };
    assert_ne!(rgb(&a), rgb(&c));
}

#[test]
fn ground_truth_agrees_with_noise_free_depth() {
    // Back-projected masked depth of a perfect sensor lies on the mesh at the GT pose.
    let p = GearParams::new(20, 0.001, 0.008, 0.005);
    let gear = spur_gear(&p).unwrap();
    let samples = gear.sample_surface(200_000, 1);
    let mut sim = Simulation::new(gear, Scenario::Slow, 30, 2, CameraPreset::D435, Some(p));
    sim.sensor = SensorParams::perfect();
    let frame = sim.frame(17);
    let part = frame.instances.iter().find(|i| i.obj_id == 1).unwrap();
    let inv = part.pose.inverse();
    let mut dists = Vec::new();
    for y in 0..frame.intrinsics.height {
        for x in (0..frame.intrinsics.width).step_by(1) {
            if !part.mask_visib.get(x, y) {
                continue;
            }
            let Some(z) = frame.depth.get(x, y) else {
                continue;
            };
            let q = inv
                .transform_point(&frame.intrinsics.back_project(x as f64, y as f64, z as f64))
                .cast::<f32>();
            let d = samples
                .iter()
                .map(|s| (s.position - q).norm_squared())
                .fold(f32::INFINITY, f32::min)
                .sqrt();
            dists.push(d as f64);
        }
    }
    assert!(dists.len() > 200, "{} masked pixels", dists.len());
    dists.sort_by(f64::total_cmp);
    let median = dists[dists.len() / 2];
    assert!(median < 0.001, "median distance to the surface {median} m");
    // Depth is exact, so the median is far below a millimetre (sample spacing ≈ 0.1 mm).
    assert!(median < 0.0003, "median {median} m");
}

#[test]
fn every_scenario_fits_its_frames() {
    let p = GearParams::new(20, 0.001, 0.008, 0.005);
    let gear = spur_gear(&p).unwrap();
    // 30 frames each: cheap, but every scenario is built and rendered once.
    for scenario in Scenario::ALL {
        let mut sim = Simulation::new(
            gear.clone(),
            scenario,
            30,
            5,
            CameraPreset::KinectNfov,
            Some(p),
        );
        let visible: Vec<bool> = (0..30)
            .map(|i| sim.frame(i).instances.iter().any(|s| s.obj_id == 1))
            .collect();
        match scenario {
            Scenario::OutOfView => {
                assert!(
                    visible[..9].iter().all(|&v| v)
                        && visible[11..20].iter().all(|&v| !v)
                        && visible[27..].iter().all(|&v| v),
                    "{visible:?}"
                );
            }
            Scenario::LongAbsence => assert!(
                visible[7..24].iter().all(|&v| !v) && visible[0] && visible[29],
                "{visible:?}"
            ),
            _ => assert!(visible.iter().all(|&v| v), "{scenario}: {visible:?}"),
        }
        if scenario == Scenario::Occlusion {
            let mid = sim.frame(15);
            let part = mid.instances.iter().find(|s| s.obj_id == 1).unwrap();
            let hidden = 1.0 - part.mask_visib.count() as f64 / part.mask.count() as f64;
            assert!((hidden - 0.70).abs() < 0.05, "peak occlusion {hidden}");
        }
        if scenario == Scenario::Clutter {
            let f = sim.frame(0);
            assert!(
                f.instances.len() >= 4,
                "clutter has distractors in the ground truth"
            );
        }
    }
}

/// A part as tall as it is wide (a bottle standing, 190 mm) among clutter scaled to it: the
/// distractors stand around it, none in front of it (the LM-O-sized box and a cylinder 1.5 times
/// its height once hid 79 % of the YCB mustard bottle in every frame; this one, seed 1490, 35 %).
#[test]
fn clutter_stands_around_a_tall_part_without_hiding_it() {
    let bottle = mesh::primitives::cylinder(0.045, 0.19, 32);
    let mut sim = Simulation::new(
        bottle,
        Scenario::Clutter,
        30,
        1490,
        CameraPreset::KinectNfov,
        None,
    );
    for i in [0, 15, 29] {
        let f = sim.frame(i);
        assert!(
            f.instances.len() >= 4,
            "frame {i}: distractors in the ground truth"
        );
        let part = f.instances.iter().find(|s| s.obj_id == 1).unwrap();
        assert!(
            part.info.visib_fract > 0.9,
            "frame {i}: visible {}",
            part.info.visib_fract
        );
    }
}

#[test]
fn real_gear_mesh_renders_with_its_offset_origin() {
    let data = std::env::var("SUPERPOSE_SHARED_DATA")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|_| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"));
    let data = if data.exists() {
        data
    } else {
        "/work/shared/data".into()
    };
    let gear = mesh::load(
        &data.join("gear_industreal_isaacgymenvs/industreal_gear_small.obj"),
        Units::Auto,
    )
    .unwrap();
    let center = gear.bbox_center();
    let mut sim = Simulation::new(gear, Scenario::Static, 3, 1, CameraPreset::D435, None);
    let f = sim.frame(1);
    let part = &f.instances[0];
    // The projected bbox centre (not the far-away origin) is inside the visible mask's box.
    let uv = f
        .intrinsics
        .project(&part.pose.transform_point(&center))
        .unwrap();
    let b = part.mask_visib.bbox().unwrap();
    assert!(
        uv.x > b[0] as f64 && uv.x < (b[0] + b[2]) as f64,
        "{uv:?} {b:?}"
    );
    assert!(part.info.visib_fract > 0.95);
}

#[test]
fn live_source_serves_the_scenario_on_a_simulated_clock() {
    use std::sync::Arc;
    use std::time::Duration;
    use superpose::camera::{Clock, ManualClock, RgbdSource};

    let p = GearParams::new(20, 0.001, 0.008, 0.005);
    let sim = Simulation::new(
        spur_gear(&p).unwrap(),
        Scenario::Slow,
        4,
        9,
        CameraPreset::D435,
        Some(p),
    );
    let clock = Arc::new(ManualClock::new());
    let mut source = hw_sim::source::SimSource::new(sim, clock.clone());
    assert!(source.describe().contains("slow"));
    let mut last_seq = None;
    for i in 0..6u64 {
        let f = source.next_frame().unwrap();
        assert_eq!(f.seq, i);
        // 30 fps time stamps, and the simulated clock was advanced to each frame's time.
        assert_eq!(f.stamp, Duration::from_secs_f64(i as f64 / 30.0));
        assert!(clock.now() >= f.stamp);
        let gt = source.last_frame().unwrap();
        assert_eq!(gt.instances[0].obj_id, 1);
        last_seq = Some(f.seq);
    }
    // The 4-frame run loops: frame 4 shows the scene of frame 0 (fresh sensor noise).
    assert_eq!(last_seq, Some(5));
}
