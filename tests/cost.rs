//! What keeps the per-frame cost independent of the CAD (issue 13) does not change the answers:
//! the level of detail a render picks stays within half a pixel and scores as the full mesh
//! does, and the nearest-sample grid finds what the k-d tree finds on a real part's ICP queries.
//! A part larger in the image than tracking needs is tracked and searched for at a coarser
//! level of the image and stays right. (The costs themselves are in `cargo bench --bench
//! complexity`.)

mod common;

use std::sync::Arc;

use hw_sim::gear::{GearParams, spur_gear};
use hw_sim::scenario::Scenario;
use hw_sim::scene::{CameraPreset, Simulation};
use nalgebra::Point3;
use superpose::mesh::symmetry::SymmetrySpec;
use superpose::pose::{PoseModel, score};
use superpose::render::Renderer;

/// The bench's CAD-like gear: 42 mm, 40 teeth, a keyway, chamfers, ~52 k triangles.
fn cad_gear() -> superpose::mesh::Mesh {
    let mut p = GearParams::new(40, 0.001, 0.006, 0.008);
    p.keyway = Some((0.002, 0.001));
    p.chamfer_m = 0.0004;
    p.detail = 3;
    spur_gear(&p).unwrap()
}

#[test]
fn the_level_of_detail_follows_the_pixel_and_scores_as_the_full_mesh() {
    let mesh = cad_gear();
    let mut sim = Simulation::new(mesh.clone(), Scenario::Slow, 5, 3, CameraPreset::D435, None);
    let f = sim.frame(1);
    let truth = f.instances.iter().find(|i| i.obj_id == 1).unwrap().pose;
    let frame = f.rgbd();
    let model = PoseModel::new(Arc::new(mesh), &SymmetrySpec::None);
    assert!(!model.levels.is_empty());
    let k = &frame.intrinsics;
    let chosen = model.mesh_at(k, &truth);
    let full = model.mesh.triangles.len();
    eprintln!(
        "{} triangles; levels {:?}; at {:.2} m: {}",
        full,
        model
            .levels
            .iter()
            .map(|l| (l.cell_m * 1e3, l.mesh.triangles.len()))
            .collect::<Vec<_>>(),
        truth.translation().z,
        chosen.triangles.len()
    );
    // At the scene's 0.5 m a pixel is ~0.8 mm: a level well below the full mesh is chosen,
    // and its cell is at most half the pixel at the part's nearest depth.
    assert!(chosen.triangles.len() * 2 < full);
    let level = model
        .levels
        .iter()
        .find(|l| std::ptr::eq(&l.mesh, chosen))
        .unwrap();
    let near = truth.transform_point(&model.center).z - model.diameter_m / 2.0;
    assert!(level.cell_m <= 0.5 * near / k.fx.max(k.fy));
    // Ten times closer in pixels (fx × 10): a finer level or the full mesh.
    let mut k10 = *k;
    k10.fx *= 10.0;
    k10.fy *= 10.0;
    assert!(model.mesh_at(&k10, &truth).triangles.len() > chosen.triangles.len());

    // The true pose and one 2 mm off score the same with the chosen level and the full mesh.
    let mut only_full = PoseModel::new(model.mesh.clone(), &SymmetrySpec::None);
    only_full.levels.clear();
    let off = superpose::geometry::PoseCo::from_parts(
        truth.rotation(),
        truth.translation() + nalgebra::Vector3::new(0.002, 0.0, 0.0),
    );
    let mut r = Renderer::new();
    for pose in [truth, off] {
        let a = score::score(
            &mut r,
            &model,
            &frame,
            None,
            &pose,
            score::Silhouette::Visible,
        );
        let b = score::score(
            &mut r,
            &only_full,
            &frame,
            None,
            &pose,
            score::Silhouette::Visible,
        );
        eprintln!("score level {:.4} full {:.4}", a.score, b.score);
        assert!((a.score - b.score).abs() < 0.02, "{a:?} vs {b:?}");
        let px = a.rendered_pixels as f64 / b.rendered_pixels as f64;
        assert!((px - 1.0).abs() < 0.03, "rendered pixels {px}");
    }
}

#[test]
fn the_nearest_sample_grid_finds_what_the_tree_finds_on_icp_queries() {
    let model = PoseModel::new(Arc::new(cad_gear()), &SymmetrySpec::None);
    let tree = model.nearest.tree();
    let d = model.diameter_m as f32;
    // Queries as ICP makes them: surface samples pushed off along random directions by up to a
    // quarter diameter (the registration's first gate), and far points.
    let mut seed = 7u64;
    let mut next = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 11) as f64 / (1u64 << 53) as f64) as f32 - 0.5
    };
    let mut answered = 0;
    for i in 0..20_000 {
        let p = model.points[i % model.points.len()];
        let q = Point3::new(
            p.x + next() * 0.5 * d,
            p.y + next() * 0.5 * d,
            p.z + next() * 0.5 * d,
        );
        let gate = [0.02f32, 0.05, 0.1, 0.25][i % 4] * d;
        let want = tree.nearest_within(&q, gate * gate);
        let got = model.nearest.nearest_within(&q, gate * gate);
        assert_eq!(
            got.map(|g| g.1),
            want.map(|w| w.1),
            "query {q:?} gate {gate}"
        );
        answered += usize::from(got.is_some());
    }
    assert!(answered > 5_000, "{answered}");
}

/// Issue 13's crop pyramid: on a 1920×1080 camera the 42 mm gear is ~115 pixels across, more
/// than twice what tracking needs, so it is tracked in a view every second pixel around its
/// predicted pose, and a search (here after a re-register command) looks at the whole frame
/// every second pixel. The poses stay right, and every mask leaves the pipeline in the
/// camera's pixels.
#[test]
fn a_large_part_is_tracked_at_the_resolution_it_needs_and_stays_right() {
    use superpose::pipeline::{Event, Request};

    let mesh = cad_gear();
    let frames = 16;
    let mut sim = Simulation::new(
        mesh.clone(),
        Scenario::Slow,
        frames,
        5,
        CameraPreset::D415Hd,
        None,
    );
    let mut pipeline = common::classical_pipeline(&mesh);
    let d = pipeline.model().diameter_m;
    let points = pipeline.model().points.clone();
    let mut decimated = 0;
    for i in 0..frames {
        let f = sim.frame(i);
        let part = f.instances.iter().find(|p| p.obj_id == 1).unwrap().clone();
        let (x, y) = part.mask_visib.most_interior_point().unwrap();
        let request = match i {
            0 => Some(Request::Enroll {
                x: x as f64,
                y: y as f64,
            }),
            // The search from the stored reference, on the whole frame at the part's level.
            8 => Some(Request::Reregister),
            _ => None,
        };
        let step = pipeline.process(&f.rgbd(), request, None);
        let (pose, _) = step
            .pose
            .unwrap_or_else(|| panic!("frame {i}: no pose: {step:?}"));
        let err = superpose::eval::metrics::adds(&points, &pose, &part.pose);
        eprintln!(
            "frame {i}: {} at 1/{}, ADD-S {:.2} mm",
            step.event.name(),
            step.decimation,
            err * 1e3
        );
        assert!(err < 0.03 * d, "frame {i}: ADD-S {:.2} mm", err * 1e3);
        let mask = step.mask.as_ref().expect("the pose's mask");
        assert_eq!((mask.width, mask.height), (1920, 1080), "frame {i}");
        if i == 8 {
            assert_eq!((step.event, step.decimation), (Event::Registered, 2));
        } else if step.decimation > 1 {
            assert_eq!(step.event, Event::Tracked);
            decimated += 1;
        }
    }
    // Every tracked frame but the first after the enrollment and after the search (no
    // velocity yet).
    assert!(decimated >= frames - 4, "{decimated} frames in a view");
}
