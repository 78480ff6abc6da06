//! A bounded randomised pass over every parser that takes outside input — the stable side of
//! the fuzzing, inside the test command (`fuzz/` holds the coverage-guided cargo-fuzz targets
//! over the same entry points, `scripts/fuzz.sh` runs them). Seeds are real files and small
//! hand-made ones; each is mutated with a fixed seed, so every run feeds the same inputs
//! (`SUPERPOSE_FUZZ_ITERS` per seed, default 1000). Zero panics; every refusal is one line. An
//! input that panics is saved under `target/fuzz-findings/` and named in the failure.

mod common;
mod inputs;

use std::panic::AssertUnwindSafe;
use std::path::PathBuf;
use std::time::Duration;

use inputs::{Scratch, Target, mutate};
use superpose::rng::Rng;

fn iterations() -> usize {
    std::env::var("SUPERPOSE_FUZZ_ITERS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1000)
}

/// The inputs cargo-fuzz found for `target` (`tests/fixtures/fuzz/<target>/`): each is fed
/// again and must be refused in one line (before the fix, the MJPG frame in `v4l2/` kept the
/// decoder busy for 12 s).
fn regressions(target: Target) {
    let dir = repo("tests/fixtures/fuzz").join(target.fuzz_name());
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return;
    };
    let root = tempfile::tempdir().unwrap();
    let scratch = Scratch::new(root.path(), target);
    for e in entries.flatten() {
        let input = read(e.path());
        match scratch.feed(target, &input) {
            Ok(()) => panic!("{}: accepted", e.path().display()),
            Err(msg) => {
                assert!(!msg.trim().contains('\n'), "{}: {msg}", e.path().display());
                eprintln!("{}: refused: {msg}", e.path().display());
            }
        }
    }
}

/// With `SUPERPOSE_FUZZ_CORPUS=DIR`, writes the seeds of `name` to `DIR/<name>/` (the seed
/// corpus `scripts/fuzz.sh` starts cargo-fuzz from).
fn export_seeds(name: &str, seeds: &[Vec<u8>]) {
    if let Some(dir) = std::env::var_os("SUPERPOSE_FUZZ_CORPUS") {
        let dir = PathBuf::from(dir).join(name);
        std::fs::create_dir_all(&dir).unwrap();
        for (k, s) in seeds.iter().enumerate() {
            std::fs::write(dir.join(format!("seed-{k}")), s).unwrap();
        }
    }
}

/// Feeds `iterations()` mutations of each seed to `target`; panics name the saved input.
fn pass(target: Target, seeds: &[Vec<u8>]) {
    export_seeds(&target.fuzz_name(), seeds);
    regressions(target);
    let root = tempfile::tempdir().unwrap();
    let scratch = Scratch::new(root.path(), target);
    let mut rng = Rng::new(0x5eed ^ seeds.len() as u64);
    let (mut accepted, mut refused) = (0, 0);
    for (k, seed) in seeds.iter().enumerate() {
        // The seed itself first: a good seed is accepted (so the mutations start from inputs
        // that reach deep into the parser), except where the test says it is a bad one.
        for i in 0..=iterations() {
            let input = if i == 0 {
                seed.clone()
            } else {
                mutate(&mut rng, seed)
            };
            let outcome =
                std::panic::catch_unwind(AssertUnwindSafe(|| scratch.feed(target, &input)));
            match outcome {
                Ok(Ok(())) => accepted += 1,
                Ok(Err(e)) => {
                    assert!(
                        !e.trim().contains('\n'),
                        "{target:?}: a refusal of more than one line: {e}"
                    );
                    assert!(!e.trim().is_empty(), "{target:?}: an empty error");
                    refused += 1;
                }
                Err(_) => {
                    let dir =
                        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/fuzz-findings");
                    std::fs::create_dir_all(&dir).unwrap();
                    let p = dir.join(format!(
                        "{}-seed{k}-{i}.bin",
                        format!("{target:?}").replace(['(', ')', '"'], "")
                    ));
                    std::fs::write(&p, &input).unwrap();
                    panic!("{target:?} panicked on {}", p.display());
                }
            }
        }
    }
    eprintln!("{target:?}: {accepted} accepted, {refused} refused, no panic");
    assert!(accepted > 0, "{target:?}: no seed was accepted");
}

fn read(p: impl AsRef<std::path::Path>) -> Vec<u8> {
    std::fs::read(p.as_ref()).unwrap_or_else(|e| panic!("{}: {e}", p.as_ref().display()))
}

fn repo(p: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(p)
}

#[test]
fn configs() {
    let mut seeds = Vec::new();
    for e in std::fs::read_dir(repo("config")).unwrap().flatten() {
        if e.path().extension().is_some_and(|x| x == "toml") {
            seeds.push(read(e.path()));
        }
    }
    // Paths resolve against the fuzz folder, which holds `part.obj`: these parse.
    seeds.push(
        b"[camera]\nsource = \"v4l2\"\ndevice = \"/dev/video0\"\ndepth_device = \"/dev/video1\"\nintrinsics = [600.0, 600.0, 320.0, 240.0]\nfps = 30\n\n[object]\nmesh = \"part.obj\"\nunits = \"mm\"\nsymmetry = { discrete = 20, axis = [0, 0, 1] }\n\n[enroll]\npoint = [320, 240]\n\n[pipeline]\ntau = 0.2\nsigma_m = 0.01\n\n[modbus]\nlisten = \"127.0.0.1:5020\"\nword_order = \"little\"\nwrite_allow = [\"127.0.0.1\"]\n\n[state]\ndir = \"state\"\n"
            .to_vec(),
    );
    pass(Target::Config, &seeds);
}

const TETRA_PLY: &str = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement face 4\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n10 0 0\n0 10 0\n0 0 10\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n";
const TETRA_OBJ: &str =
    "v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\nvn 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";

fn tetra_stl_ascii() -> Vec<u8> {
    let v = [
        [0.0, 0.0, 0.0],
        [10.0, 0.0, 0.0],
        [0.0, 10.0, 0.0],
        [0.0, 0.0, 10.0],
    ];
    let mut s = String::from("solid t\n");
    for f in [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]] {
        s.push_str("facet normal 0 0 0\nouter loop\n");
        for i in f {
            let p: [f64; 3] = v[i];
            s.push_str(&format!("vertex {} {} {}\n", p[0], p[1], p[2]));
        }
        s.push_str("endloop\nendfacet\n");
    }
    s.push_str("endsolid t\n");
    s.into_bytes()
}

fn tetra_stl_binary() -> Vec<u8> {
    let v = [
        [0f32, 0.0, 0.0],
        [10.0, 0.0, 0.0],
        [0.0, 10.0, 0.0],
        [0.0, 0.0, 10.0],
    ];
    let mut b = vec![0u8; 80];
    b.extend_from_slice(&4u32.to_le_bytes());
    for f in [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]] {
        b.extend_from_slice(&[0u8; 12]);
        for i in f {
            for c in v[i] {
                b.extend_from_slice(&c.to_le_bytes());
            }
        }
        b.extend_from_slice(&[0, 0]);
    }
    b
}

#[test]
fn meshes() {
    let root = tempfile::tempdir().unwrap();
    let binary = root.path().join("ico.ply");
    superpose::mesh::ply::write(
        &superpose::mesh::primitives::icosphere(1, 0.01),
        &binary,
        1000.0,
    )
    .unwrap();
    pass(
        Target::Mesh("ply"),
        &[TETRA_PLY.as_bytes().to_vec(), read(&binary)],
    );
    let peg = common::shared_data()
        .join("pegs_industreal_isaacgymenvs/industreal_rectangular_peg_12mm.obj");
    pass(
        Target::Mesh("obj"),
        &[TETRA_OBJ.as_bytes().to_vec(), read(peg)],
    );
    pass(
        Target::Mesh("stl"),
        &[tetra_stl_ascii(), tetra_stl_binary()],
    );
}

fn png(img: image::DynamicImage) -> Vec<u8> {
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

#[test]
fn images() {
    let colour = png(image::RgbImage::from_pixel(16, 8, image::Rgb([10, 200, 30])).into());
    let depth = png(
        image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(16, 8, image::Luma([450]))
            .into(),
    );
    pass(Target::Png, &[colour, depth]);
}

#[test]
fn bop_files() {
    let root = tempfile::tempdir().unwrap();
    let scratch = Scratch::new(root.path(), Target::BopScene);
    drop(scratch);
    let scene = root.path().join("BopScene/test/000001");
    let seeds: Vec<Vec<u8>> = ["scene_camera.good", "scene_gt.good", "scene_gt_info.good"]
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let mut v = vec![i as u8];
            v.extend(read(scene.join(name)));
            v
        })
        .collect();
    pass(Target::BopScene, &seeds);

    let info = root.path().join("models_info.json");
    let mesh = superpose::mesh::primitives::cuboid([0.02, 0.03, 0.01]);
    let infos =
        std::collections::BTreeMap::from([(1, superpose::bop::ModelInfo::from_mesh(&mesh))]);
    superpose::bop::write_models_info(&info, &infos).unwrap();
    pass(Target::ModelsInfo, &[read(&info)]);

    let csv = root.path().join("results.csv");
    let pose = superpose::geometry::PoseCo::from_parts(
        nalgebra::UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
        nalgebra::Vector3::new(0.01, -0.02, 0.45),
    );
    let rows = [1, 2].map(|im| superpose::bop::ResultRow {
        scene_id: 1,
        im_id: im,
        obj_id: 1,
        score: 0.9,
        pose,
        time_s: 0.05,
    });
    superpose::bop::write_results(&csv, &rows).unwrap();
    pass(Target::Results, &[read(&csv)]);
}

#[test]
fn stored_reference() {
    let root = tempfile::tempdir().unwrap();
    drop(Scratch::new(root.path(), Target::Manifest));
    let state = root.path().join("Manifest/state");
    let manifest = read(state.join("reference.json"));
    let folder = std::fs::read_dir(&state)
        .unwrap()
        .flatten()
        .find(|e| e.file_name().to_string_lossy().starts_with("reference-"))
        .unwrap()
        .path();
    let seeds = [
        [vec![0u8], manifest].concat(),
        [vec![1u8], read(folder.join("image.png"))].concat(),
        [vec![2u8], read(folder.join("mask.png"))].concat(),
    ];
    pass(Target::Manifest, &seeds);
}

#[test]
fn v4l2_buffers() {
    // Format byte, size flags, width, height, stride (LE u16), then the buffer.
    let header = |fourcc: u8, w: u16, h: u16, stride: u16| {
        let mut v = vec![fourcc, 0];
        for x in [w, h, stride] {
            v.extend_from_slice(&x.to_le_bytes());
        }
        v
    };
    let mut jpeg = std::io::Cursor::new(Vec::new());
    image::DynamicImage::from(image::RgbImage::from_pixel(8, 4, image::Rgb([90, 90, 90])))
        .write_to(&mut jpeg, image::ImageFormat::Jpeg)
        .unwrap();
    let seeds = [
        [header(0, 8, 4, 0), vec![128u8; 8 * 4 * 2]].concat(),
        [header(1, 8, 4, 0), jpeg.into_inner()].concat(),
        [header(2, 8, 4, 0), vec![7u8; 8 * 4 * 3]].concat(),
        [header(3, 8, 4, 20), vec![1u8; 20 * 4]].concat(),
    ];
    pass(Target::V4l2, &seeds);
}

#[test]
fn modbus_frames() {
    use inputs::modbus::{healthy, mbap, raw, start};
    let (addr, _) = start(superpose::plc::server::ServerSettings {
        idle_timeout: Duration::from_millis(300),
        write_allow: vec!["127.0.0.1".parse().unwrap()],
        ..Default::default()
    });
    let seeds = [
        mbap(1, 0, 6, 1, &[0x03, 0, 0, 0, 39]),
        mbap(2, 0, 6, 1, &[0x04, 0, 100, 0, 16]),
        mbap(3, 0, 6, 1, &[0x06, 0, 200, 0, 1]),
        mbap(4, 0, 13, 1, &[0x10, 0, 200, 0, 3, 6, 0, 2, 0, 5, 0, 6]),
        mbap(5, 0, 15, 1, &[0x17, 0, 0, 0, 2, 0, 200, 0, 1, 2, 0, 1]),
    ];
    export_seeds("modbus", &seeds);
    let mut rng = Rng::new(0x30d);
    let n = iterations();
    for i in 0..n {
        let seed = &seeds[i % seeds.len()];
        // Several frames on one connection, as a confused client would send them.
        let mut burst = Vec::new();
        for _ in 0..1 + rng.below(3) {
            burst.extend(mutate(&mut rng, seed));
        }
        raw(addr, &burst, Duration::from_millis(5));
        if i % 25 == 24 {
            healthy(addr);
        }
    }
    healthy(addr);
    eprintln!("modbus: {n} bursts of mutated frames, the server answers");
}
