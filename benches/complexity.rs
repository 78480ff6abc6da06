//! Cost against the CAD's complexity (issue 13): the same 42 mm, 40-tooth gear with a keyway (no
//! exact symmetry, so every one of the 252 hypotheses is tried) tessellated from ~11 k to ~272 k
//! triangles, at 640×480 on a hw_sim D435 `slow` scene. For each: registration from the
//! ground-truth mask (and the first one after load, `register_cold`; the index's warming,
//! `warm`; on every core, `register_all_cores`; without the rival hypotheses,
//! `register_without_rivals`), one tracking step, the score's render window,
//! one whole tracked frame through the pipeline from a click enrollment, and one
//! re-acquisition from the stored reference (a search's whole frame after a re-register
//! command). One thread unless the row says otherwise. Read the growth from the smallest mesh
//! to the largest, in the same run.
//!
//! The image-size axis: the ~52 k-triangle gear also at 1920×1080 (a D415's colour stream).
//! `SUPERPOSE_BENCH_DETAILS=1,3,8,hd` picks the tessellations at 640×480 and `hd` the
//! 1920×1080 row (default 1,3,6,8,hd).

mod common;

use std::sync::Arc;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use hw_sim::gear::{GearParams, spur_gear};
use hw_sim::scenario::Scenario;
use hw_sim::scene::{CameraPreset, Simulation};
use superpose::mesh::symmetry::SymmetrySpec;
use superpose::pipeline::Request;
use superpose::pose::{GeometricEstimator, PoseEstimator, PoseModel, score};
use superpose::render::Renderer;

fn cad_gear(detail: u32) -> superpose::mesh::Mesh {
    let mut p = GearParams::new(40, 0.001, 0.006, 0.008);
    p.keyway = Some((0.002, 0.001));
    p.chamfer_m = 0.0004;
    p.detail = detail;
    spur_gear(&p).expect("a valid gear")
}

/// The rows: (tessellation, camera, image size).
fn rows() -> Vec<(u32, CameraPreset, &'static str)> {
    let spec = std::env::var("SUPERPOSE_BENCH_DETAILS").unwrap_or_else(|_| "1,3,6,8,hd".into());
    spec.split(',')
        .filter_map(|t| match t.trim() {
            "hd" => Some((3, CameraPreset::D415Hd, "1920x1080")),
            d => d.parse().ok().map(|d| (d, CameraPreset::D435, "640x480")),
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("cad_complexity");
    for (detail, camera, size) in rows() {
        let mesh = cad_gear(detail);
        let tris = mesh.triangles.len();
        let label = format!("{}k_triangles_{size}", (tris + 500) / 1000);
        let mut sim = Simulation::new(mesh.clone(), Scenario::Slow, 30, 9, camera, None);
        let (f0, p0) = common::with_part(sim.frame(0));
        let (f1, _) = common::with_part(sim.frame(1));
        let (f2, _) = common::with_part(sim.frame(2));
        let mesh = Arc::new(mesh);
        let model = PoseModel::new(mesh.clone(), &SymmetrySpec::None);
        let mut est = common::one_thread_estimator();
        // The first registration after the part is loaded, its nearest-point index still
        // empty (what `PoseModel::warm` saves the daemon's and eval's first frames), and the
        // warming itself.
        group.bench_function(BenchmarkId::new("register_cold", &label), |b| {
            b.iter_batched(
                || PoseModel::new(mesh.clone(), &SymmetrySpec::None),
                |cold| est.register(&f0, &p0.mask_visib, &cold).unwrap(),
                criterion::BatchSize::PerIteration,
            )
        });
        group.bench_function(BenchmarkId::new("warm", &label), |b| {
            b.iter_batched(
                || PoseModel::new(mesh.clone(), &SymmetrySpec::None),
                |cold| cold.warm(),
                criterion::BatchSize::PerIteration,
            )
        });
        model.warm();
        group.bench_function(BenchmarkId::new("register", &label), |b| {
            b.iter(|| est.register(&f0, &p0.mask_visib, &model).unwrap())
        });
        // The baseline of the rival hypotheses' cost (`GeometricParams::rival_top`): the same
        // registration without them, in the same run.
        let mut no_rivals = common::one_thread_estimator();
        no_rivals.params.rival_top = 0;
        group.bench_function(BenchmarkId::new("register_without_rivals", &label), |b| {
            b.iter(|| no_rivals.register(&f0, &p0.mask_visib, &model).unwrap())
        });
        // The same on every core, as the daemon registers (the ranking is the same).
        let mut all_cores = GeometricEstimator::default();
        group.bench_function(BenchmarkId::new("register_all_cores", &label), |b| {
            b.iter(|| all_cores.register(&f0, &p0.mask_visib, &model).unwrap())
        });
        let start = est.register(&f0, &p0.mask_visib, &model).unwrap()[0].pose;
        group.bench_function(BenchmarkId::new("track_step", &label), |b| {
            b.iter(|| est.track(&f1, &start, None, &model).unwrap())
        });
        let mut renderer = Renderer::new();
        group.bench_function(BenchmarkId::new("score", &label), |b| {
            b.iter(|| {
                score::score(
                    &mut renderer,
                    &model,
                    &f1,
                    None,
                    &start,
                    score::Silhouette::Visible,
                )
            })
        });
        let mut pipeline = common::enrolled_pipeline(
            PoseModel::new(mesh.clone(), &SymmetrySpec::None),
            &f0,
            &p0.mask_visib,
        );
        let mut flip = false;
        group.bench_function(BenchmarkId::new("tracked_frame", &label), |b| {
            b.iter(|| {
                flip = !flip;
                pipeline.process(if flip { &f1 } else { &f2 }, None, None)
            })
        });
        // Re-acquisition from the stored reference: the whole frame of a search (the matcher's
        // prompts, their segments, registration and verification) after a re-register command.
        group.bench_function(BenchmarkId::new("reacquire", &label), |b| {
            b.iter(|| {
                let step = pipeline.process(&f1, Some(Request::Reregister), None);
                assert!(step.pose.is_some(), "the part is found again");
                step
            })
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
