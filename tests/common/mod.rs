//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::PathBuf;

/// The project's shared real data (`../shared/data` beside the repository). Set
/// `SUPERPOSE_SHARED_DATA` to point elsewhere. Tests that need it fail with this message
/// rather than pass without it.
pub fn shared_data() -> PathBuf {
    let candidates = [
        std::env::var_os("SUPERPOSE_SHARED_DATA").map(PathBuf::from),
        Some(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data")),
        Some(PathBuf::from("/work/shared/data")),
    ];
    candidates
        .into_iter()
        .flatten()
        .find(|p| p.join("gear_industreal_isaacgymenvs").is_dir())
        .expect("shared data not found: set SUPERPOSE_SHARED_DATA to the folder holding gear_industreal_isaacgymenvs/")
}

pub fn gear_obj() -> PathBuf {
    shared_data().join("gear_industreal_isaacgymenvs/industreal_gear_small.obj")
}

pub fn can_ply() -> PathBuf {
    shared_data().join("lmo_can_example_sam6d/obj_000005.ply")
}

/// The real LM-O frame of ../shared/data laid out as a one-frame BOP scene (image 0) under
/// `root`, so it is read by the same scene reader as every dataset. Returns the scene folder.
pub fn lmo_scene(root: &std::path::Path) -> PathBuf {
    let dir = shared_data().join("lmo_can_example_sam6d");
    let scene_dir = superpose::bop::Scene::path(root, "test", 2);
    for sub in ["rgb", "depth"] {
        std::fs::create_dir_all(scene_dir.join(sub)).unwrap();
        std::fs::copy(
            dir.join(format!("{sub}.png")),
            scene_dir.join(sub).join("000000.png"),
        )
        .unwrap();
    }
    let cam: superpose::bop::CameraEntry =
        serde_json::from_slice(&std::fs::read(dir.join("camera.json")).unwrap()).unwrap();
    let cams = std::collections::BTreeMap::from([(0u32, cam)]);
    std::fs::write(
        scene_dir.join("scene_camera.json"),
        serde_json::to_vec(&cams).unwrap(),
    )
    .unwrap();
    scene_dir
}

/// Runs `cmd` and returns its output; panics with its stderr unless it exited with 0.
pub fn run_ok(cmd: &mut std::process::Command) -> std::process::Output {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("{:?}: {e}", cmd.get_program()));
    assert!(
        out.status.success(),
        "{:?} failed ({}): {}",
        cmd.get_program(),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// The classical (weight-free) pipeline over `part`, its symmetry found from the mesh,
/// default thresholds.
pub fn classical_pipeline(part: &superpose::mesh::Mesh) -> superpose::pipeline::Pipeline {
    let model = superpose::pose::PoseModel::new(
        std::sync::Arc::new(part.clone()),
        &superpose::mesh::symmetry::SymmetrySpec::Auto,
    );
    let (estimator, segmenter, matcher) = superpose::assemble::stages(None).unwrap();
    superpose::pipeline::Pipeline::new(model, estimator, segmenter, matcher, Default::default())
}
