//! Pose and pipeline benches (one thread, 640×480, the small real gear of ../shared/data on a
//! hw_sim table): registration from the ground-truth mask, one tracking step from the previous
//! frame's pose, the segmenter's tracking step, the reference matcher (ORB + blobs) on a
//! frame, and one whole tracked frame through the pipeline (segment + track + loss tests).

mod common;

use std::sync::Arc;

use criterion::{Criterion, criterion_group, criterion_main};
use hw_sim::scenario::Scenario;
use hw_sim::scene::{CameraPreset, Simulation};
use superpose::matching::{Matcher, ReferenceMatcher};
use superpose::mesh::symmetry::SymmetrySpec;
use superpose::pose::{PoseEstimator, PoseModel};
use superpose::segment::{DepthSegmenter, Segmenter};
use superpose::state::Reference;

fn bench(c: &mut Criterion) {
    let gear = common::small_gear();
    let mut sim = Simulation::new(
        gear.clone(),
        Scenario::Slow,
        30,
        9,
        CameraPreset::D435,
        None,
    );
    let (f0, p0) = common::with_part(sim.frame(0));
    let (f1, _) = common::with_part(sim.frame(1));
    let model = PoseModel::new(Arc::new(gear), &SymmetrySpec::Auto);
    let mut est = common::one_thread_estimator();
    c.bench_function("register_small_gear_640x480", |b| {
        b.iter(|| est.register(&f0, &p0.mask_visib, &model).unwrap())
    });
    let start = est.register(&f0, &p0.mask_visib, &model).unwrap()[0].pose;
    c.bench_function("track_step_small_gear_640x480", |b| {
        b.iter(|| est.track(&f1, &start, None, &model).unwrap())
    });
    let mut seg = DepthSegmenter::default();
    let size = model.size();
    c.bench_function("segment_track_small_gear_640x480", |b| {
        b.iter(|| seg.track(&f1, &p0.mask_visib, None, size).unwrap())
    });
    let reference = Reference::from_frame(&f0.color, &p0.mask_visib, start, f0.intrinsics);
    let mut matcher = ReferenceMatcher::new(3);
    c.bench_function("match_reference_small_gear_640x480", |b| {
        b.iter(|| matcher.locate(Some(&reference), &f1, model.diameter_m, None))
    });
    // The pipeline: enrolled on frame 0, then frames 1 and 2 alternately (a tracked frame
    // each time: the part moves little).
    let (f2, _) = common::with_part(sim.frame(2));
    let mut pipeline = common::enrolled_pipeline(
        PoseModel::new(model.mesh.clone(), &SymmetrySpec::Auto),
        &f0,
        &p0.mask_visib,
    );
    let mut flip = false;
    c.bench_function("pipeline_tracked_frame_small_gear_640x480", |b| {
        b.iter(|| {
            flip = !flip;
            pipeline.process(if flip { &f1 } else { &f2 }, None, None)
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench
}
criterion_main!(benches);
