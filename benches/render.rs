//! Renderer benches (one thread): a 640×480 depth + mask of the small real gear (~20 k
//! triangles), the 252 FoundationPose-style 160×160 crops (RGB + XYZ) of registration, and
//! the networks' whole inputs for them (rendered and observed crops).

mod common;

use criterion::{Criterion, criterion_group, criterion_main};
use std::sync::Arc;
use std::time::Duration;

use nalgebra::{UnitQuaternion, Vector3};
use superpose::frame::RgbdFrame;
use superpose::geometry::{Intrinsics, PoseCo, so3};
use superpose::imaging::DepthImage;
use superpose::mesh::symmetry::SymmetrySpec;
use superpose::mesh::{self, primitives::icosphere_points};
use superpose::pose::PoseModel;
use superpose::pose::foundationpose::CropInputs;
use superpose::render::{
    CropWindow, RenderOptions, RenderOutput, Renderer, SceneObject, render_crops,
};

fn gear() -> mesh::Mesh {
    common::small_gear()
}

/// A pose that puts the gear's centre 0.45 m in front of the camera, rotated by `rot`.
fn pose_at(mesh: &mesh::Mesh, rot: UnitQuaternion<f64>) -> PoseCo {
    let c = mesh.bbox_center().coords;
    PoseCo::from_parts(rot, Vector3::new(0.0, 0.0, 0.45) - rot * c)
}

/// The 252 registration hypotheses: 42 icosphere viewpoints × 6 in-plane rotations.
fn hypotheses(mesh: &mesh::Mesh) -> Vec<PoseCo> {
    let (views, _) = icosphere_points(1);
    let mut poses = Vec::new();
    for v in &views {
        // Rotate the model so that the viewpoint direction points at the camera.
        let look =
            UnitQuaternion::rotation_between(&v.normalize(), &-Vector3::z()).unwrap_or_else(|| {
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
            });
        for k in 0..6 {
            let inplane = so3::about_axis(&Vector3::z(), k as f64 * std::f64::consts::TAU / 6.0);
            poses.push(pose_at(mesh, inplane * look));
        }
    }
    poses
}

fn bench(c: &mut Criterion) {
    let gear = gear();
    let k = Intrinsics::new(615.0, 615.0, 320.0, 240.0, 640, 480);
    let pose = pose_at(&gear, UnitQuaternion::from_euler_angles(0.5, 0.2, 0.1));
    let mut renderer = Renderer::new();
    let mut out: RenderOutput = renderer.render(&k, &[], &RenderOptions::depth_only());
    c.bench_function("render_gear_640x480_depth_mask", |b| {
        b.iter(|| {
            renderer.render_into(
                &k,
                &[SceneObject {
                    mesh: &gear,
                    pose,
                    id: 1,
                }],
                &RenderOptions::depth_only(),
                &mut out,
            );
        })
    });

    let poses = hypotheses(&gear);
    assert_eq!(poses.len(), 252);
    let center = gear.bbox_center();
    let diameter = gear.diameter();
    let opts = RenderOptions {
        color: true,
        xyz: true,
        cull_back_faces: true,
        ..RenderOptions::default()
    };
    let mut crop_out = renderer.render(&k, &[], &opts);
    let depth_opts = RenderOptions {
        cull_back_faces: true,
        ..RenderOptions::default()
    };
    c.bench_function("render_252_crops_160_depth_only", |b| {
        b.iter(|| {
            for p in &poses {
                let win = CropWindow::around(&k, p, &center, diameter, 1.2).unwrap();
                let kc = win.intrinsics(&k, 160);
                renderer.render_into(
                    &kc,
                    &[SceneObject {
                        mesh: &gear,
                        pose: *p,
                        id: 1,
                    }],
                    &depth_opts,
                    &mut crop_out,
                );
            }
        })
    });
    c.bench_function("render_252_crops_160_rgb_xyz", |b| {
        b.iter(|| {
            for p in &poses {
                let win = CropWindow::around(&k, p, &center, diameter, 1.2).unwrap();
                let kc = win.intrinsics(&k, 160);
                renderer.render_into(
                    &kc,
                    &[SceneObject {
                        mesh: &gear,
                        pose: *p,
                        id: 1,
                    }],
                    &opts,
                    &mut crop_out,
                );
            }
        })
    });
}

fn bench_batch(c: &mut Criterion) {
    let gear = gear();
    let k = Intrinsics::new(615.0, 615.0, 320.0, 240.0, 640, 480);
    let poses = hypotheses(&gear);
    let diameter = gear.diameter();
    let opts = RenderOptions {
        color: true,
        xyz: true,
        cull_back_faces: true,
        ..RenderOptions::default()
    };
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    c.bench_function(
        &format!("render_crops_252_rgb_xyz_{threads}_threads"),
        |b| b.iter(|| render_crops(&gear, &k, &poses, diameter, 1.2, 160, &opts, threads)),
    );
    // A level of detail for the crops: 160 px span 1.2 diameters, a pixel is about 0.2 mm;
    // clustering at half a pixel keeps depth and silhouette within a pixel (tests/render.rs).
    let cell = diameter * 1.2 / 160.0 / 2.0;
    let lod = gear.clustered(cell);
    eprintln!(
        "crop level of detail: {} → {} triangles at {:.3} mm",
        gear.triangles.len(),
        lod.triangles.len(),
        cell * 1e3
    );
    c.bench_function("render_crops_252_rgb_xyz_1_thread_lod", |b| {
        b.iter(|| render_crops(&lod, &k, &poses, diameter, 1.2, 160, &opts, 1))
    });
    c.bench_function(
        &format!("render_crops_252_rgb_xyz_{threads}_threads_lod"),
        |b| b.iter(|| render_crops(&lod, &k, &poses, diameter, 1.2, 160, &opts, threads)),
    );
}

/// The FoundationPose networks' inputs for the 252 hypotheses (rendered RGB + XYZ and the
/// frame's crops, NHWC), as the refiner gets them: the part's level of detail for what the
/// crops resolve, on one thread and on the machine's cores (issue 13's goal: ≤ 100 ms on two).
fn bench_network_inputs(c: &mut Criterion) {
    let gear = gear();
    let k = Intrinsics::new(615.0, 615.0, 320.0, 240.0, 640, 480);
    let poses = hypotheses(&gear);
    let model = PoseModel::new(Arc::new(gear), &SymmetrySpec::None);
    let mut depth = DepthImage::new(k.width, k.height);
    depth.data.fill(0.46);
    let frame = RgbdFrame {
        seq: 0,
        stamp: Duration::ZERO,
        color: image::RgbImage::from_pixel(k.width, k.height, image::Rgb([120, 110, 90])),
        depth,
        intrinsics: k,
        depth_edge_px: 0.0,
        depth_sigma_per_m2: 0.0,
    };
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    // As the estimator builds them: into the buffers of the previous batch.
    let mut inputs = CropInputs::default();
    for t in [1, threads] {
        c.bench_function(&format!("foundationpose_inputs_252_{t}_threads"), |b| {
            b.iter(|| inputs.build(&frame, &model, &poses, 1.2, t))
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench, bench_batch, bench_network_inputs
}
criterion_main!(benches);
