//! What the benches share: the small real gear of ../shared/data.

use std::path::PathBuf;

use superpose::mesh::{self, Mesh, Units};

/// The IndustReal small gear (`SUPERPOSE_SHARED_DATA`, default ../shared/data).
pub fn small_gear() -> Mesh {
    let data = std::env::var_os("SUPERPOSE_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data"));
    mesh::load(
        &data.join("gear_industreal_isaacgymenvs/industreal_gear_small.obj"),
        Units::Auto,
    )
    .expect("the shared gear mesh (set SUPERPOSE_SHARED_DATA)")
}
