//! The ONNX Runtime backends with the tiny fixture models of `tests/fixtures/onnx` (made by
//! `scripts/make_onnx_fixtures.py`, same interfaces as the public SAM2 exports). They need the
//! ONNX Runtime library: `scripts/setup.sh` (run by the test command) fetches it from PyPI and
//! sets ORT_DYLIB_PATH; without it these tests fail and say so.

mod common;

use std::path::PathBuf;

use superpose::frame::RgbdFrame;
use superpose::geometry::Intrinsics;
use superpose::imaging::{DepthImage, Mask};
use superpose::onnx::{OnnxError, Provider, RuntimeOptions};
use superpose::segment::sam2::Sam2Segmenter;
use superpose::segment::{PartSize, Prompt, Segmenter};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/onnx")
        .join(name)
}

/// The ONNX Runtime library: ORT_DYLIB_PATH, or where `scripts/fetch_onnxruntime.sh` puts it.
fn library() -> PathBuf {
    let cached = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join(".cache/onnxruntime-cpu-1.31.1/libonnxruntime.so.1.31.1");
    let lib = std::env::var_os("ORT_DYLIB_PATH").map_or(cached, PathBuf::from);
    assert!(
        lib.is_file(),
        "{}: no ONNX Runtime library; run the tests through scripts/test.sh (it fetches it from PyPI) or scripts/fetch_onnxruntime.sh",
        lib.display()
    );
    lib
}

fn options() -> RuntimeOptions {
    RuntimeOptions {
        library: Some(library()),
        ..RuntimeOptions::default()
    }
}

fn frame(w: u32, h: u32, seq: u64) -> RgbdFrame {
    RgbdFrame {
        seq,
        stamp: Default::default(),
        color: image::RgbImage::from_pixel(w, h, image::Rgb([90, 120, 150])),
        depth: DepthImage::new(w, h),
        intrinsics: Intrinsics::new(500.0, 500.0, w as f64 / 2.0, h as f64 / 2.0, w, h),
        depth_edge_px: 0.0,
        depth_sigma_per_m2: 0.0,
    }
}

fn centroid(m: &Mask) -> (f64, f64) {
    let (mut sx, mut sy, mut n) = (0.0, 0.0, 0.0);
    for (i, &b) in m.data.iter().enumerate() {
        if b {
            sx += (i % m.width as usize) as f64;
            sy += (i / m.width as usize) as f64;
            n += 1.0;
        }
    }
    (sx / n, sy / n)
}

/// A part's size for the SAM2 segmenter, which takes none from it.
const SMALL: PartSize = PartSize {
    diameter_m: 0.02,
    thickness_m: 0.005,
};

#[test]
fn sam2_prompt_and_mask_coordinates_round_trip_in_both_decoder_layouts() {
    for decoder in ["sam2_decoder.onnx", "sam2_decoder_orig.onnx"] {
        let mut s =
            Sam2Segmenter::open(&options(), &fixture("sam2_encoder.onnx"), &fixture(decoder))
                .unwrap();
        assert_eq!(s.name(), "sam2");
        let f = frame(640, 480, 1);
        let seg = s.segment(&f, &Prompt::click(400.0, 100.0), SMALL).unwrap();
        // The fixture's best mask (predicted IoU 0.9) is the disc of radius 10 low-res pixels
        // around the first prompt: 25 × 18.75 image pixels on a 640×480 frame.
        let (cx, cy) = centroid(&seg.mask);
        assert!(
            (cx - 400.0).abs() < 0.6 && (cy - 100.0).abs() < 0.6,
            "{decoder}: centre ({cx:.2}, {cy:.2})"
        );
        let area = std::f64::consts::PI * 25.0 * 18.75;
        let n = seg.mask.count() as f64;
        assert!(
            (n / area - 1.0).abs() < 0.05,
            "{decoder}: {n} px, expected {area:.0}"
        );
        assert!(
            (seg.score - 0.9).abs() < 1e-6,
            "{decoder}: best of the three by IoU"
        );
        // Outside the image: refused before the model runs.
        assert!(s.segment(&f, &Prompt::click(700.0, 10.0), SMALL).is_err());
    }
}

#[test]
fn sam2_tracking_feeds_the_previous_low_res_mask() {
    let mut s = Sam2Segmenter::open(
        &options(),
        &fixture("sam2_encoder.onnx"),
        &fixture("sam2_decoder.onnx"),
    )
    .unwrap();
    let f = frame(512, 512, 1);
    let first = s.segment(&f, &Prompt::click(200.0, 200.0), SMALL).unwrap();
    // The part seems to have moved right by 12 px: the prompt follows it, and the previous
    // logits (mask_input) pull the new mask back towards the old place.
    let mut moved = Mask::new(512, 512);
    for y in 190..211 {
        for x in 202..223 {
            moved.data[y * 512 + x] = true;
        }
    }
    let next = s
        .track(&frame(512, 512, 2), &first.mask, Some(&moved), SMALL)
        .unwrap();
    let (cx, _) = centroid(&next.mask);
    assert!(
        cx > 201.0 && cx < 211.0,
        "between the old and the new place: {cx:.1}"
    );
    // Without a previous mask the disc would sit on the prompt (212): check the prior mattered.
    let fresh = s
        .segment(&frame(512, 512, 3), &Prompt::click(212.0, 200.0), SMALL)
        .unwrap();
    assert!((centroid(&fresh.mask).0 - 212.0).abs() < 0.6);
}

#[test]
fn onnx_errors_name_the_file_the_tensor_and_the_mismatch() {
    let opts = options();
    // The encoder given as the decoder: an interface mismatch.
    let e = Sam2Segmenter::open(
        &opts,
        &fixture("sam2_encoder.onnx"),
        &fixture("sam2_encoder.onnx"),
    )
    .err()
    .unwrap();
    let msg = e.to_string();
    assert!(matches!(e, OnnxError::Interface { .. }), "{msg}");
    assert!(
        msg.contains("sam2_encoder.onnx") && msg.contains("high_res_feats_0"),
        "{msg}"
    );
    assert!(msg.contains("expected") && msg.contains("found"), "{msg}");
    // A missing model file.
    let e = Sam2Segmenter::open(&opts, &fixture("nope.onnx"), &fixture("sam2_decoder.onnx"))
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("nope.onnx") && e.contains("no such model file"),
        "{e}"
    );
    // A file that is not a model.
    let junk = tempfile::NamedTempFile::new().unwrap();
    std::fs::write(junk.path(), b"not onnx").unwrap();
    let e = Sam2Segmenter::open(&opts, junk.path(), &fixture("sam2_decoder.onnx"))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains(&junk.path().display().to_string()), "{e}");
    // A GPU provider the CPU library lacks: an error naming it unless the config allows the CPU.
    let gpu = RuntimeOptions {
        provider: Provider::Cuda,
        ..options()
    };
    let e = Sam2Segmenter::open(
        &gpu,
        &fixture("sam2_encoder.onnx"),
        &fixture("sam2_decoder.onnx"),
    )
    .err()
    .unwrap()
    .to_string();
    assert!(
        e.contains("CUDAExecutionProvider") && e.contains("not in this ONNX Runtime library"),
        "{e}"
    );
    let fallback = RuntimeOptions {
        fallback_to_cpu: true,
        ..gpu
    };
    assert!(
        Sam2Segmenter::open(
            &fallback,
            &fixture("sam2_encoder.onnx"),
            &fixture("sam2_decoder.onnx")
        )
        .is_ok()
    );
}

#[test]
fn the_config_switches_the_segmenter_to_sam2_and_eval_says_so() {
    use hw_sim::gear::{GearParams, spur_gear};
    use hw_sim::{CameraPreset, Scenario, Simulation};
    options();
    let root = tempfile::tempdir().unwrap();
    let p = GearParams::new(20, 0.001, 0.008, 0.005);
    let gear = spur_gear(&p).unwrap();
    let mesh = root.path().join("gear.obj");
    hw_sim::gear::write_obj(&gear, &p, &mesh, [0.7, 0.5, 0.2]).unwrap();
    let mut sim = Simulation::new(gear, Scenario::Static, 4, 3, CameraPreset::D435, Some(p));
    let ds = root.path().join("ds");
    hw_sim::writer::write_dataset(&mut sim, &ds, 3, &p.symmetries()).unwrap();
    let write = |name: &str, pipeline: &str| {
        let cfg = root.path().join(name);
        std::fs::write(
            &cfg,
            format!(
                "[camera]\nsource = \"bop\"\ndataset = \"{}\"\n\n[object]\nmesh = \"{}\"\n\n[pipeline]\n{pipeline}\n",
                ds.display(),
                mesh.display()
            ),
        )
        .unwrap();
        cfg
    };
    let good = write(
        "onnx.toml",
        &format!(
            "segmenter = \"onnx\"\nsam2_encoder = \"{}\"\nsam2_decoder = \"{}\"\nmatcher = \"onnx\"\nmatcher_extractor = \"{}\"\nmatcher_lightglue = \"{}\"\npose = \"onnx\"\nfp_refiner = \"{}\"\nfp_scorer = \"{}\"\nexecution_provider = \"cuda\"\nprovider_fallback = \"warn\"",
            fixture("sam2_encoder.onnx").display(),
            fixture("sam2_decoder.onnx").display(),
            fixture("aliked.onnx").display(),
            fixture("lightglue_aliked.onnx").display(),
            fixture("fp_refiner_zero.onnx").display(),
            fixture("fp_scorer.onnx").display()
        ),
    );
    let bin = env!("CARGO_BIN_EXE_superpose");
    let out = common::run_ok(
        std::process::Command::new(bin)
            .args(["check-config"])
            .arg(&good)
            .env("ORT_DYLIB_PATH", library()),
    );
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("models checked"),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let report = root.path().join("report.json");
    let out = std::process::Command::new(bin)
        .args(["eval", "--dataset"])
        .arg(&ds)
        .arg("--config")
        .arg(&good)
        .arg("--report")
        .arg(&report)
        .env("ORT_DYLIB_PATH", library())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("running on the CPU"),
        "the provider fallback is logged: {err}"
    );
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    assert_eq!(r["segmenter"], "sam2");
    assert_eq!(r["backends"]["segmenter"], "sam2");
    assert_eq!(r["backends"]["matcher"], "aliked+lightglue");
    assert_eq!(r["backends"]["pose"], "foundationpose");
    // A model file with the wrong interface (the SAM2 encoder, or the scorer, given as the
    // FoundationPose refiner): check-config opens it and names the file and the mismatch,
    // exit 2, as the daemon would at start.
    for refiner in [fixture("sam2_encoder.onnx"), fixture("fp_scorer.onnx")] {
        let cfg = write(
            "wrong_model.toml",
            &format!(
                "pose = \"onnx\"\nfp_refiner = \"{}\"\nfp_scorer = \"{}\"",
                refiner.display(),
                fixture("fp_scorer.onnx").display()
            ),
        );
        let out = std::process::Command::new(bin)
            .args(["check-config"])
            .arg(&cfg)
            .env("ORT_DYLIB_PATH", library())
            .output()
            .unwrap();
        let e = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{}: {e}", refiner.display());
        let name = refiner.file_name().unwrap().to_string_lossy();
        assert!(
            e.contains(&*name) && e.contains("wrong_model.toml") && e.contains("expected"),
            "{e}"
        );
        assert_eq!(e.trim().lines().count(), 1, "one line: {e}");
    }
    // Errors name the key.
    for (pipeline, key) in [
        ("segmenter = \"onnx\"", "sam2_encoder"),
        ("matcher = \"onnx\"", "matcher_extractor"),
        ("pose = \"onnx\"", "fp_refiner"),
        (
            "segmenter = \"onnx\"\nsam2_encoder = \"missing.onnx\"\nsam2_decoder = \"missing.onnx\"",
            "sam2_encoder",
        ),
        (
            "onnxruntime = \"/nonexistent/libonnxruntime.so\"",
            "onnxruntime",
        ),
        ("provider_fallback = \"maybe\"", "provider_fallback"),
        (
            "matcher = \"onnx\"\nmatcher_fused = \"missing.onnx\"",
            "matcher_fused",
        ),
    ] {
        let cfg = write("bad.toml", pipeline);
        let out = std::process::Command::new(bin)
            .args(["check-config"])
            .arg(&cfg)
            .output()
            .unwrap();
        let e = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{pipeline}: {e}");
        assert!(e.contains(key), "{pipeline}: {e}");
    }
}

/// 16 dark dots of distinct darkness (the fixture extractor's keypoints, darkest first) on a
/// grey part, at `place(i)`.
fn dots(w: u32, h: u32, place: impl Fn(usize) -> (f64, f64)) -> image::RgbImage {
    let mut img = image::RgbImage::from_pixel(w, h, image::Rgb([200, 200, 200]));
    for i in 0..16 {
        let (x, y) = place(i);
        let v = (5 * i) as u8;
        img.put_pixel(x.round() as u32, y.round() as u32, image::Rgb([v, v, v]));
    }
    img
}

#[test]
fn lightglue_matches_map_the_reference_into_the_turned_and_shifted_frame() {
    use superpose::geometry::PoseCo;
    use superpose::matching::lightglue::LightGlueMatcher;
    use superpose::state::Reference;
    let (w, h) = (320u32, 240u32);
    // The part: a 100 px square around (110, 100) with the dots on a 4×4 grid in it.
    let local = |i: usize| (((i % 4) as f64 - 1.5) * 22.0, ((i / 4) as f64 - 1.5) * 22.0);
    let (c0x, c0y) = (110.0, 100.0);
    let ref_img = dots(w, h, |i| (c0x + local(i).0, c0y + local(i).1));
    let mut mask = Mask::new(w, h);
    for y in 50..151 {
        for x in 60..161 {
            mask.data[(y * w + x) as usize] = true;
        }
    }
    let k = Intrinsics::new(300.0, 300.0, 160.0, 120.0, w, h);
    let reference = Reference::from_frame(&ref_img, &mask, PoseCo::identity(), k);
    // The frame: the part turned by 30° and moved to (200, 130).
    let (a, c1) = (30f64.to_radians(), (200.0, 130.0));
    let turn = |(x, y): (f64, f64)| (a.cos() * x - a.sin() * y, a.sin() * x + a.cos() * y);
    let frame_img = dots(w, h, |i| {
        let (x, y) = turn(local(i));
        (c1.0 + x, c1.1 + y)
    });
    let mut f = frame(w, h, 1);
    f.color = frame_img;
    for (extractor, glue, name) in [
        ("superpoint.onnx", "lightglue.onnx", "superpoint+lightglue"),
        ("aliked.onnx", "lightglue_aliked.onnx", "aliked+lightglue"),
        (
            "superpoint_lightglue_fused.onnx",
            "",
            "superpoint+lightglue",
        ),
    ] {
        let mut m = if glue.is_empty() {
            LightGlueMatcher::open_fused(&options(), &fixture(extractor), 0).unwrap()
        } else {
            LightGlueMatcher::open(&options(), &fixture(extractor), &fixture(glue), 0).unwrap()
        };
        assert_eq!(superpose::matching::Matcher::name(&m), name);
        let prompts = m.feature_prompts(&reference, &f, &[], 0.1).unwrap();
        let (px, py) = prompts.first().expect("found").positive[0];
        // The reference's most interior point, carried by the same turn and shift.
        let (ix, iy) = mask.most_interior_point().unwrap();
        let (tx, ty) = turn((ix as f64 - c0x, iy as f64 - c0y));
        let (ex, ey) = (c1.0 + tx, c1.1 + ty);
        assert!(
            (px - ex).abs() < 2.0 && (py - ey).abs() < 2.0,
            "{name}: prompt ({px:.1}, {py:.1}), expected ({ex:.1}, {ey:.1})"
        );
    }
    // Interfaces: SAM2's encoder is neither extractor; the file and tensor are named.
    let e = LightGlueMatcher::open(
        &options(),
        &fixture("sam2_encoder.onnx"),
        &fixture("lightglue.onnx"),
        0,
    )
    .err()
    .unwrap()
    .to_string();
    assert!(
        e.contains("sam2_encoder.onnx") && e.contains("neither"),
        "{e}"
    );
    // SuperPoint (256-D) with the ALIKED LightGlue (128-D): a descriptor size mismatch.
    let e = LightGlueMatcher::open(
        &options(),
        &fixture("superpoint.onnx"),
        &fixture("lightglue_aliked.onnx"),
        0,
    )
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("desc0") && e.contains("256"), "{e}");
}

#[test]
fn foundationpose_update_formula_and_registration_with_fixture_models() {
    use nalgebra::{UnitQuaternion, Vector3};
    use superpose::geometry::PoseCo;
    use superpose::mesh::symmetry::SymmetrySpec;
    use superpose::pose::foundationpose::FoundationPoseEstimator;
    use superpose::pose::{PoseEstimator, PoseModel};
    use superpose::render::{RenderOptions, Renderer, SceneObject};
    let p = hw_sim::gear::GearParams::new(20, 0.001, 0.008, 0.005);
    let gear = std::sync::Arc::new(hw_sim::gear::spur_gear(&p).unwrap());
    let model = PoseModel::new(gear.clone(), &SymmetrySpec::None);
    let truth = PoseCo::from_parts(
        UnitQuaternion::from_euler_angles(0.6, -0.3, 0.4),
        Vector3::new(0.01, -0.005, 0.42),
    );
    // A clean frame of the part alone (the renderer's colour and depth).
    let k = Intrinsics::new(615.0, 615.0, 320.0, 240.0, 640, 480);
    let out = Renderer::new().render(
        &k,
        &[SceneObject {
            mesh: &gear,
            pose: truth,
            id: 1,
        }],
        &RenderOptions::all(),
    );
    let f = RgbdFrame {
        seq: 0,
        stamp: Default::default(),
        color: out.color_image(),
        depth: out.depth.clone(),
        intrinsics: k,
        depth_edge_px: 0.0,
        depth_sigma_per_m2: 0.0,
    };
    let mask = out.mask(1);
    // The update: output1 = (0.1, 0, 0) × d/2 on the centre, output2 = (0, 0, 0.5) →
    // R ← exp(tanh(0.5)·0.3491 ẑ)ᵀ R, about the centre; two iterations apply it twice.
    for refiner in ["fp_refiner.onnx", "fp_refiner_named.onnx"] {
        let mut fp = FoundationPoseEstimator::open(
            &options(),
            &fixture(refiner),
            &fixture("fp_scorer.onnx"),
        )
        .unwrap();
        let after = fp.refine(&f, &model, vec![truth], 2).unwrap()[0];
        let c0 = truth.transform_point(&model.center);
        let c1 = after.transform_point(&model.center);
        let half_d = model.diameter_m / 2.0;
        assert!(
            (c1 - c0 - Vector3::new(0.2 * half_d, 0.0, 0.0)).norm() < 1e-9,
            "{refiner}"
        );
        let turn = UnitQuaternion::from_scaled_axis(Vector3::z() * (-2.0 * 0.5f64.tanh() * 0.3491));
        let expected = turn * truth.rotation();
        assert!(after.rotation().angle_to(&expected) < 1e-6, "{refiner}");
    }
    // Registration with a refiner that changes nothing: the scorer alone picks among the
    // hypotheses; the one that renders most like the frame must be close to the truth.
    let mut fp = FoundationPoseEstimator::open(
        &options(),
        &fixture("fp_refiner_zero.onnx"),
        &fixture("fp_scorer.onnx"),
    )
    .unwrap();
    assert_eq!(fp.name(), "foundationpose");
    let best = fp.register(&f, &mask, &model).unwrap()[0];
    // (ADD-S: the gear looks the same turned about its axis.)
    let adds = superpose::eval::metrics::adds(&model.points, &best.pose, &truth);
    assert!(adds < 0.15 * model.diameter_m, "ADD-S {:.2} mm", adds * 1e3);
    // Tracking runs two refiner iterations and reports the render-and-compare quality.
    let t = fp.track(&f, &truth, Some(&mask), &model).unwrap();
    assert!(t.quality > 0.8, "{}", t.quality);
    // A refiner given as the scorer: the interface check names the output.
    let e = FoundationPoseEstimator::open(
        &options(),
        &fixture("fp_refiner.onnx"),
        &fixture("fp_refiner.onnx"),
    )
    .err()
    .unwrap()
    .to_string();
    assert!(
        e.contains("fp_refiner.onnx") && e.contains("output1"),
        "{e}"
    );
}

/// The real ALIKED + LightGlue export (`scripts/export_aliked_lightglue.sh`, 6 GB of torch, so
/// not in CI): on a hw_sim `out_of_view` scene of a 20-tooth gear not seen at enrollment
/// (seed 17), the first appearance prompt lies inside the visible mask on ≥ 95 % of the frames
/// with the part and the matcher says "not found" on every frame without it. Run with
/// `cargo test --release --test onnx -- --ignored` after the export (models in `out/models` or
/// `SUPERPOSE_ALIKED_DIR`); about a minute on 2 cores.
#[test]
#[ignore = "needs the exported ALIKED + LightGlue models (scripts/export_aliked_lightglue.sh)"]
fn real_aliked_lightglue_prompts_inside_the_part_and_not_on_an_empty_table() {
    use hw_sim::gear::{GearParams, spur_gear};
    use hw_sim::{CameraPreset, Scenario, Simulation};
    use superpose::matching::lightglue::LightGlueMatcher;
    use superpose::state::Reference;
    let models = std::env::var_os("SUPERPOSE_ALIKED_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("out/models"));
    let mut m = LightGlueMatcher::open(
        &options(),
        &models.join("aliked-n16.onnx"),
        &models.join("aliked_lightglue.onnx"),
        3,
    )
    .unwrap();
    let p = GearParams::new(20, 0.001, 0.008, 0.005);
    let gear = spur_gear(&p).unwrap();
    let d = gear.diameter();
    // Enrolled on a static scene, matched on another seed's out_of_view.
    let mut enrol = Simulation::new(
        gear.clone(),
        Scenario::Static,
        1,
        5,
        CameraPreset::D435,
        None,
    );
    let f0 = enrol.frame(0);
    let part = f0.instances.iter().find(|i| i.obj_id == 1).unwrap();
    let reference = Reference::from_frame(&f0.color, &part.mask_visib, part.pose, f0.intrinsics);
    let mut sim = Simulation::new(gear, Scenario::OutOfView, 30, 17, CameraPreset::D435, None);
    let frames: Vec<_> = (0..30).map(|i| sim.frame(i).labelled(1)).collect();
    let r = superpose::eval::matching::score(&mut m, &reference, &frames, d);
    assert!(r.frames_visible >= 15 && r.frames_absent >= 5, "{r:?}");
    assert!(
        r.appearance.prompt_inside_rate >= 0.95,
        "prompt inside on {} of {} visible frames",
        r.appearance.prompt_inside,
        r.frames_visible
    );
    assert_eq!(r.appearance.found_absent, 0, "{r:?}");
}
