//! What the benches share: the small real gear of ../shared/data, and the pipeline enrolled
//! on a frame.

use std::path::PathBuf;

use superpose::frame::RgbdFrame;
use superpose::imaging::Mask;
use superpose::matching::ReferenceMatcher;
use superpose::mesh::{self, Mesh, Units};
use superpose::pipeline::{Pipeline, Request, Settings};
use superpose::pose::{GeometricEstimator, PoseModel};
use superpose::segment::DepthSegmenter;

use hw_sim::SimFrame;
use hw_sim::scene::SimInstance;

/// The IndustReal small gear (`SUPERPOSE_SHARED_DATA`, default ../shared/data).
#[allow(dead_code)] // the complexity bench makes its own gears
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

/// A simulated frame and the part in it (object 1).
#[allow(dead_code)] // not every bench simulates
pub fn with_part(f: SimFrame) -> (RgbdFrame, SimInstance) {
    let part = f
        .instances
        .iter()
        .find(|i| i.obj_id == 1)
        .cloned()
        .expect("part visible");
    (f.rgbd(), part)
}

/// The classical estimator on one thread (the benches' numbers are one thread's; the
/// daemon ranks a registration's hypotheses on every core).
#[allow(dead_code)] // not every bench registers
pub fn one_thread_estimator() -> GeometricEstimator {
    GeometricEstimator::new(superpose::pose::geometric::GeometricParams {
        threads: 1,
        ..Default::default()
    })
}

/// The classical pipeline over `model`, enrolled by a click at the most interior point of the
/// part's `mask` in `frame` (the benches' tracked frames follow from there).
#[allow(dead_code)] // not every bench tracks
pub fn enrolled_pipeline(model: PoseModel, frame: &RgbdFrame, mask: &Mask) -> Pipeline {
    let mut pipeline = Pipeline::new(
        model,
        Box::new(one_thread_estimator()),
        Box::new(DepthSegmenter::default()),
        Box::new(ReferenceMatcher::new(3)),
        Settings::default(),
    );
    let (x, y) = mask.most_interior_point().expect("the part is visible");
    pipeline.process(
        frame,
        Some(Request::Enroll {
            x: x as f64,
            y: y as f64,
        }),
        None,
    );
    pipeline
}
