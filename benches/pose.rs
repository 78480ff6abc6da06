//! Pose benches (one thread, 640×480, the small real gear of ../shared/data on a hw_sim
//! table): registration from the ground-truth mask, and one tracking step from the previous
//! frame's pose.

use std::path::PathBuf;
use std::sync::Arc;

use criterion::{Criterion, criterion_group, criterion_main};
use hw_sim::scenario::Scenario;
use hw_sim::scene::{CameraPreset, Simulation};
use superpose::camera::RgbdFrame;
use superpose::mesh::{self, Units, symmetry::SymmetrySpec};
use superpose::pose::{GeometricEstimator, PoseEstimator, PoseModel};

fn bench(c: &mut Criterion) {
    let data = std::env::var_os("SUPERPOSE_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data"));
    let gear = mesh::load(
        &data.join("gear_industreal_isaacgymenvs/industreal_gear_small.obj"),
        Units::Auto,
    )
    .expect("the shared gear mesh (set SUPERPOSE_SHARED_DATA)");
    let mut sim = Simulation::new(
        gear.clone(),
        Scenario::Slow,
        30,
        9,
        CameraPreset::D435,
        None,
    );
    let to_frame = |f: hw_sim::SimFrame| {
        let part = f
            .instances
            .iter()
            .find(|i| i.obj_id == 1)
            .cloned()
            .expect("part visible");
        (
            RgbdFrame {
                seq: f.index as u64,
                stamp: f.stamp,
                color: f.color,
                depth: f.depth,
                intrinsics: f.intrinsics,
            },
            part,
        )
    };
    let (f0, p0) = to_frame(sim.frame(0));
    let (f1, _) = to_frame(sim.frame(1));
    let model = PoseModel::new(Arc::new(gear), &SymmetrySpec::Auto);
    let mut est = GeometricEstimator::default();
    c.bench_function("register_small_gear_640x480", |b| {
        b.iter(|| est.register(&f0, &p0.mask_visib, &model).unwrap())
    });
    let start = est.register(&f0, &p0.mask_visib, &model).unwrap()[0].pose;
    c.bench_function("track_step_small_gear_640x480", |b| {
        b.iter(|| est.track(&f1, &start, None, &model).unwrap())
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench
}
criterion_main!(benches);
