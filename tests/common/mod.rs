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
