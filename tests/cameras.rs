//! Real RGB-D cameras through the V4L2 path: hw_sim renders a scene as a RealSense D435's and
//! a Kinect v1's two sensors see it and encodes their exact byte streams (YUYV + Z16, Bayer
//! GRBG + Y10B disparity, both lenses of the Kinect distorting); superpose's V4L2 source
//! decodes them and registers depth to colour on the host; the registered depth is checked
//! against the simulator's exact depth from the colour sensor.

mod common;

use std::sync::Arc;

use hw_sim::gear::{GearParams, spur_gear};
use hw_sim::streams::Rig;
use hw_sim::{CameraPreset, Scenario, Simulation};
use superpose::camera::register::Registration;
use superpose::camera::v4l2::{BufferStream, V4l2Source};
use superpose::camera::{Clock, ManualClock, RgbdSource};
use superpose::imaging::DepthImage;

/// Registered against exact depth: (median |Δz| mm over pixels with both, share of exact
/// pixels the registration gives a depth, share of edge pixels — an exact depth step of more
/// than 3 mm to a neighbour: the part's outline on the table — more than 3 mm off or missing).
fn compare(got: &DepthImage, truth: &DepthImage) -> (f64, f64, f64) {
    let (w, h) = (truth.width as i64, truth.height as i64);
    let at = |d: &DepthImage, x: i64, y: i64| d.data[(y * w + x) as usize];
    let (mut errs, mut exact, mut covered, mut edge, mut edge_bad) = (Vec::new(), 0, 0, 0, 0);
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let z = at(truth, x, y);
            if z <= 0.0 {
                continue;
            }
            exact += 1;
            let g = at(got, x, y);
            let is_edge = [(-1, 0), (1, 0), (0, -1), (0, 1)].iter().any(|(dx, dy)| {
                let n = at(truth, x + dx, y + dy);
                n <= 0.0 || (n - z).abs() > 0.003
            });
            if g > 0.0 {
                covered += 1;
                errs.push(((g - z).abs() * 1000.0) as f64);
            }
            if is_edge {
                edge += 1;
                edge_bad += usize::from(!(g > 0.0 && (g - z).abs() < 0.003));
            }
        }
    }
    errs.sort_by(f64::total_cmp);
    (
        errs[errs.len() / 2],
        covered as f64 / exact as f64,
        edge_bad as f64 / edge.max(1) as f64,
    )
}

#[test]
fn realsense_and_kinect_streams_register_to_the_colour_view() {
    let p = GearParams::new(20, 0.002, 0.008, 0.008);
    let gear = spur_gear(&p).unwrap();
    for (name, rig_of) in [
        ("realsense", Rig::realsense as fn(_) -> Rig),
        ("kinect", Rig::kinect as fn(_) -> Rig),
    ] {
        let mut sim = Simulation::new(
            gear.clone(),
            Scenario::Static,
            3,
            1,
            CameraPreset::D435,
            Some(p),
        );
        let rig = rig_of(sim.intrinsics);
        let (cf, df) = rig.formats();
        let (mut colour, mut depth, mut truth) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..3 {
            let (c, d) = rig.buffers(&mut sim, i);
            colour.push((c, 1.0 + i as f64 / 30.0));
            depth.push((d, 1.0 + i as f64 / 30.0 + 0.002));
            truth.push(sim.clean_depth(i));
        }
        let clock: Arc<dyn Clock> = Arc::new(ManualClock::new());
        let registered = |registration: Option<Registration>| {
            let mut src = V4l2Source::new(
                name.into(),
                BufferStream::new(colour.clone()),
                cf,
                BufferStream::new(depth.clone()),
                df,
                rig.encoding,
                registration,
                rig.color.intrinsics,
                30.0,
                clock.clone(),
            )
            .unwrap();
            (0..3)
                .map(|_| src.next_frame().unwrap())
                .collect::<Vec<_>>()
        };
        let frames = registered(Some(Registration::new(
            rig.depth,
            rig.color,
            rig.color_from_depth,
        )));
        for (f, t) in frames.iter().zip(&truth) {
            let (median_mm, coverage, edge_bad) = compare(&f.depth, t);
            println!(
                "{name} frame {}: median |Δz| {median_mm:.2} mm, {:.1} % covered, {:.1} % of edge pixels wrong",
                f.seq,
                100.0 * coverage,
                100.0 * edge_bad
            );
            assert_eq!(f.intrinsics, rig.color.intrinsics);
            // The frame says how far its depth's outlines may be off: half a depth pixel's
            // footprint in the colour view (D435 385 → 616 px focal: 0.8).
            let slack = 0.5 * (rig.color.intrinsics.fx / rig.depth.intrinsics.fx).max(1.0);
            assert!(
                (f.depth_edge_px as f64 - slack).abs() < 0.01,
                "{name}: {}",
                f.depth_edge_px
            );
            // And the noise its depth's steps bring: a Kinect's 10-bit disparity, |a| / √12
            // (1.8 mm at 1 m); none for a RealSense's millimetres.
            let steps = match name {
                "kinect" => 0.0061422 / 12f32.sqrt(),
                _ => 0.0,
            };
            assert!(
                (f.depth_sigma_per_m2 - steps).abs() < 1e-6,
                "{name}: {}",
                f.depth_sigma_per_m2
            );
            assert!(median_mm < 1.5, "{name}: median {median_mm} mm");
            assert!(coverage > 0.85, "{name}: {coverage} covered");
            assert!(
                edge_bad < 0.35,
                "{name}: {edge_bad} of the edge pixels wrong"
            );
        }
        // The pipeline on the registered frame poses the part as on the aligned render.
        let aligned = sim.frame(0);
        let gt = aligned.instances.iter().find(|i| i.obj_id == 1).unwrap();
        let (x, y) = gt.mask_visib.most_interior_point().unwrap();
        let points: Vec<_> = gear.positions.iter().step_by(5).copied().collect();
        let mut adds = Vec::new();
        for frame in [aligned.rgbd(), frames[0].clone()] {
            let mut pipeline = common::classical_pipeline(&gear);
            let click = superpose::pipeline::Request::Enroll {
                x: x as f64,
                y: y as f64,
            };
            let step = pipeline.process(&frame, Some(click), None);
            let (pose, _) = step.pose.expect("a pose");
            adds.push(superpose::eval::metrics::adds(&points, &pose, &gt.pose) * 1e3);
        }
        println!(
            "{name}: ADD-S {:.2} mm aligned, {:.2} mm registered",
            adds[0], adds[1]
        );
        assert!(adds[1] < 0.05 * gear.diameter() * 1e3, "{name}: {adds:?}");
        // The depth taken as aligned, as the V4L2 path did before: what registration fixes.
        let (cw, ch) = (rig.color.intrinsics.width, rig.color.intrinsics.height);
        if (cw, ch) == (rig.depth.intrinsics.width, rig.depth.intrinsics.height) {
            let raw = registered(None);
            assert_eq!(raw[0].depth_edge_px, 0.0);
            let (median_mm, _, edge_bad) = compare(&raw[0].depth, &truth[0]);
            println!(
                "{name} unregistered: median |Δz| {median_mm:.2} mm, {:.1} % of edge pixels wrong",
                100.0 * edge_bad
            );
        }
    }
}

/// `superpose cameras`: no nodes, "no V4L2 devices"; a `video0` that is no device is named
/// with why it cannot be queried.
#[test]
fn cameras_lists_what_it_finds() {
    let run = |dev: &std::path::Path| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_superpose"))
            .args(["cameras", "--dev"])
            .arg(dev)
            .output()
            .unwrap();
        assert!(out.status.success());
        String::from_utf8_lossy(&out.stdout).to_string()
    };
    let tmp = tempfile::tempdir().unwrap();
    assert_eq!(run(tmp.path()), "no V4L2 devices\n");
    std::fs::write(tmp.path().join("video0"), "").unwrap();
    let text = run(tmp.path());
    assert!(text.contains("video0: cannot be queried"), "{text}");
}

/// `superpose record`: a replayed hw_sim scene (the config's camera) written as a BOP scene,
/// frame by frame the same images (colour exactly, depth to its 0.1 mm steps) with their
/// intrinsics; a size limit stops it early with the scene still valid.
#[test]
fn record_writes_what_the_camera_sees_as_a_bop_scene() {
    let tmp = tempfile::tempdir().unwrap();
    let p = GearParams::new(20, 0.002, 0.008, 0.008);
    let gear = spur_gear(&p).unwrap();
    let mut sim = Simulation::new(
        gear.clone(),
        Scenario::Slow,
        4,
        2,
        CameraPreset::D435,
        Some(p),
    );
    let ds = tmp.path().join("ds");
    hw_sim::writer::write_dataset(&mut sim, &ds, 2, &p.symmetries()).unwrap();
    let mesh = tmp.path().join("gear.obj");
    hw_sim::gear::write_obj(&gear, &p, &mesh, [0.75, 0.55, 0.2]).unwrap();
    let cfg = tmp.path().join("c.toml");
    std::fs::write(
        &cfg,
        "[camera]\nsource = \"bop\"\ndataset = \"ds\"\nrealtime = false\nloop = false\n\n[object]\nmesh = \"gear.obj\"\nunits = \"mm\"\n\n[enroll]\npoint = [320, 240]\n",
    )
    .unwrap();
    let record = |out: &std::path::Path, frames: &str, max_mb: &str| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_superpose"))
            .args(["record", "--config"])
            .arg(&cfg)
            .args(["--frames", frames, "--max-mb", max_mb, "--out"])
            .arg(out)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).to_string()
    };
    let out = tmp.path().join("rec");
    let text = record(&out, "3", "100");
    assert!(text.contains("recorded 3 frames"), "{text}");
    let original =
        superpose::bop::Scene::open(&superpose::bop::Scene::path(&ds, "test", 1)).unwrap();
    let copy = superpose::bop::Scene::open(&superpose::bop::Scene::path(&out, "test", 1)).unwrap();
    assert_eq!(copy.image_ids(), vec![0, 1, 2]);
    for (a, b) in original.image_ids().iter().zip(copy.image_ids()) {
        let (fa, fb) = (
            original.read_frame(*a).unwrap(),
            copy.read_frame(b).unwrap(),
        );
        assert_eq!(fa.color, fb.color);
        assert_eq!(fa.intrinsics, fb.intrinsics);
        let worst = fa
            .depth
            .data
            .iter()
            .zip(&fb.depth.data)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        assert!(worst <= 0.00006, "depth off by {worst} m");
    }
    // A limit of 0.3 MB, less than one frame's PNGs: the first is written (the size of a
    // frame is known once one is), the second is not begun.
    let small = tmp.path().join("small");
    let text = record(&small, "3", "0.3");
    assert!(
        text.contains("recorded 1 frames") && text.contains("size limit"),
        "{text}"
    );
    let s = superpose::bop::Scene::open(&superpose::bop::Scene::path(&small, "test", 1)).unwrap();
    assert_eq!(s.image_ids(), vec![0]);
}

/// `superpose eval` on scenes written through the cameras' streams (`hw-sim render --streams`),
/// clicked once: a slowly moving gear is tracked as well as on the aligned render (ADD-S
/// accuracy within one point), a fast one (in the air, a wide depth shadow at its outline,
/// re-registered most frames) within a few points — the registered depth's outline read with
/// its slack (`RgbdFrame::depth_edge_px`; without it 5 % and 3 % against 95 % on the 22 mm
/// gear of issue 16's note) — and no wrong pose anywhere.
#[test]
fn eval_through_the_streams_matches_the_aligned_render() {
    use superpose::eval::{EvalOptions, InitMode};
    let tmp = tempfile::tempdir().unwrap();
    let p = GearParams::new(20, 0.002, 0.008, 0.008);
    let gear = spur_gear(&p).unwrap();
    for (scenario, frames, within) in [(Scenario::Slow, 20, 0.01), (Scenario::Fast, 45, FAST_GAP)] {
        let mut accuracy = Vec::new();
        for streams in ["aligned", "realsense", "kinect"] {
            let mut sim = Simulation::new(
                gear.clone(),
                scenario,
                frames,
                3,
                CameraPreset::D435,
                Some(p),
            );
            let rig = match streams {
                "realsense" => Some(Rig::realsense(sim.intrinsics)),
                "kinect" => Some(Rig::kinect(sim.intrinsics)),
                _ => None,
            };
            let ds = tmp.path().join(format!("{scenario}_{streams}"));
            hw_sim::writer::write_dataset_through(
                &mut sim,
                &ds,
                3,
                &p.symmetries(),
                None,
                rig.as_ref(),
            )
            .unwrap();
            let opts = EvalOptions::new(ds, InitMode::Click);
            let (report, _) = superpose::eval::run(&opts).unwrap();
            println!(
                "{scenario} {streams}: ADD-S accuracy {:.3}, {} of {} frames posed, {} wrong",
                report.adds_accuracy,
                report.frames_with_pose,
                report.frames,
                report.wrong_pose_frames
            );
            assert_eq!(report.wrong_pose_frames, 0, "{scenario} {streams}");
            accuracy.push(report.adds_accuracy);
        }
        for a in &accuracy[1..] {
            assert!(accuracy[0] - a <= within, "{scenario}: {accuracy:?}");
        }
    }
}

/// How far below the aligned render a fast scene's accuracy through the streams may be.
const FAST_GAP: f64 = 0.07;
