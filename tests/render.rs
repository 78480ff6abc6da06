//! The renderer against analytic truth: depth from the pinhole formula, silhouette areas,
//! occlusion, watertight coverage, crop windows and Lambertian shading.

mod common;

use nalgebra::{Matrix3, Point3, UnitQuaternion, Vector3};
use superpose::geometry::{Intrinsics, PoseCo};
use superpose::mesh::Mesh;
use superpose::mesh::primitives::{cuboid, grid, icosphere};
use superpose::render::{CropWindow, RenderOptions, Renderer, SceneObject};

fn d435() -> Intrinsics {
    Intrinsics::new(615.3, 615.7, 320.4, 239.6, 640, 480)
}

/// Depth at pixel (u, v) of the plane n·x = d (camera frame): the pinhole ray (u−cx)/fx, … hits
/// it at z = d / (n · ray).
fn plane_depth(k: &Intrinsics, n: &Vector3<f64>, d: f64, u: f64, v: f64) -> f64 {
    d / n.dot(&k.ray(u, v))
}

#[test]
fn tilted_plane_depth_equals_pinhole_formula() {
    let k = d435();
    let plane = grid(0.6, 0.4, 7, 5);
    let rot = UnitQuaternion::from_euler_angles(0.5, -0.3, 0.2);
    let pose = PoseCo::from_parts(rot, Vector3::new(0.01, -0.02, 0.7));
    let out = Renderer::new().render(
        &k,
        &[SceneObject {
            mesh: &plane,
            pose,
            id: 1,
        }],
        &RenderOptions::all(),
    );
    let n = rot * Vector3::z();
    let d = n.dot(&pose.translation());
    let mut checked = 0;
    let mut worst: f64 = 0.0;
    for y in 0..k.height {
        for x in 0..k.width {
            let i = (y * k.width + x) as usize;
            if out.object_id[i] == 1 {
                let truth = plane_depth(&k, &n, d, x as f64, y as f64);
                worst = worst.max((out.depth.data[i] as f64 - truth).abs());
                let xyz = out.xyz[i];
                assert!((xyz[2] as f64 - truth).abs() < 1e-6);
                checked += 1;
            }
        }
    }
    assert!(checked > 50_000, "plane covers {checked} pixels");
    assert!(worst < 1e-6, "worst depth error {worst} m");
}

#[test]
fn cube_faces_match_pinhole_depth() {
    let k = d435();
    let cube = cuboid([0.1, 0.1, 0.1]);
    let rot = UnitQuaternion::from_euler_angles(0.4, 0.6, 0.1);
    let pose = PoseCo::from_parts(rot, Vector3::new(0.0, 0.0, 0.5));
    let out = Renderer::new().render(
        &k,
        &[SceneObject {
            mesh: &cube,
            pose,
            id: 3,
        }],
        &RenderOptions::all(),
    );
    // Each visible pixel's depth must be the nearest intersection with the six face planes
    // that lies inside the cube.
    let faces: Vec<(Vector3<f64>, f64)> = [
        Vector3::x(),
        -Vector3::x(),
        Vector3::y(),
        -Vector3::y(),
        Vector3::z(),
        -Vector3::z(),
    ]
    .iter()
    .map(|n| {
        let nc = rot * n;
        (nc, nc.dot(&pose.translation()) + 0.05)
    })
    .collect();
    let inv = pose.inverse();
    let mut worst: f64 = 0.0;
    let (mut count, mut edge_pixels) = (0, 0);
    for y in 0..k.height {
        for x in 0..k.width {
            let i = (y * k.width + x) as usize;
            if out.object_id[i] != 3 {
                continue;
            }
            let ray = k.ray(x as f64, y as f64);
            let truth = faces
                .iter()
                .filter_map(|(n, d)| {
                    let z = d / n.dot(&ray);
                    let local = inv.transform_point(&Point3::from(ray * z));
                    (z > 0.0 && local.iter().all(|c| c.abs() <= 0.05 + 1e-9)).then_some(z)
                })
                .fold(f64::INFINITY, f64::min);
            count += 1;
            if truth.is_infinite() {
                // Coverage is decided on a 1/256-pixel grid: a pixel centre within that of the
                // silhouette may be drawn although its exact ray just misses the cube.
                edge_pixels += 1;
                continue;
            }
            worst = worst.max((out.depth.data[i] as f64 - truth).abs());
        }
    }
    assert!(count > 10_000);
    assert!(
        edge_pixels * 200 < count,
        "{edge_pixels} of {count} pixels off the exact cube"
    );
    assert!(worst < 1e-6, "worst cube depth error {worst} m");
}

#[test]
fn sphere_silhouette_area_within_half_a_percent() {
    let k = Intrinsics::new(600.0, 600.0, 320.0, 240.0, 640, 480);
    let (r, d) = (0.05, 0.6);
    let sphere = icosphere(5, r);
    let pose = PoseCo::from_parts(UnitQuaternion::identity(), Vector3::new(0.0, 0.0, d));
    let out = Renderer::new().render(
        &k,
        &[SceneObject {
            mesh: &sphere,
            pose,
            id: 1,
        }],
        &RenderOptions::depth_only(),
    );
    // A sphere on the optical axis projects to a circle of radius f·r / sqrt(d² − r²).
    let radius_px = 600.0 * r / (d * d - r * r).sqrt();
    let truth = std::f64::consts::PI * radius_px * radius_px;
    let area = out.count(1) as f64;
    assert!(
        (area - truth).abs() / truth < 0.005,
        "area {area} vs {truth}"
    );
}

#[test]
fn nearer_object_occludes_farther_one() {
    let k = d435();
    let far = cuboid([0.2, 0.2, 0.01]);
    let near = cuboid([0.05, 0.05, 0.05]);
    let id = UnitQuaternion::identity();
    let objects = [
        SceneObject {
            mesh: &near,
            pose: PoseCo::from_parts(id, Vector3::new(0.0, 0.0, 0.4)),
            id: 2,
        },
        SceneObject {
            mesh: &far,
            pose: PoseCo::from_parts(id, Vector3::new(0.0, 0.0, 0.8)),
            id: 1,
        },
    ];
    let mut renderer = Renderer::new();
    let out = renderer.render(&k, &objects, &RenderOptions::depth_only());
    let centre = (240 * 640 + 320) as usize;
    assert_eq!(out.object_id[centre], 2);
    assert!((out.depth.data[centre] - 0.375).abs() < 1e-6);
    // Swapping the draw order changes nothing.
    let swapped = [objects[1], objects[0]];
    let out2 = renderer.render(&k, &swapped, &RenderOptions::depth_only());
    assert_eq!(out.object_id, out2.object_id);
    assert_eq!(out.depth, out2.depth);
    // The far plate is still visible around the near cube.
    let far_alone = renderer
        .render(&k, &objects[1..], &RenderOptions::depth_only())
        .count(1);
    assert!(out.count(1) < far_alone && out.count(1) > far_alone / 2);
}

#[test]
fn shared_edges_leave_no_cracks_and_no_double_coverage() {
    // A finely split plane must cover exactly the pixels of its two-triangle twin.
    let k = d435();
    let pose = PoseCo::from_parts(
        UnitQuaternion::from_euler_angles(0.3, 0.2, 0.7),
        Vector3::new(0.0, 0.0, 0.6),
    );
    let coarse = grid(0.3, 0.2, 1, 1);
    let fine = grid(0.3, 0.2, 37, 23);
    let mut r = Renderer::new();
    let a = r.render(
        &k,
        &[SceneObject {
            mesh: &coarse,
            pose,
            id: 1,
        }],
        &RenderOptions::depth_only(),
    );
    let b = r.render(
        &k,
        &[SceneObject {
            mesh: &fine,
            pose,
            id: 1,
        }],
        &RenderOptions::depth_only(),
    );
    let differ = a
        .object_id
        .iter()
        .zip(&b.object_id)
        .filter(|(x, y)| x != y)
        .count();
    assert!(
        differ <= 2,
        "{differ} pixels differ between coarse and fine tessellations"
    );
}

#[test]
fn near_plane_clipping_keeps_the_visible_part() {
    // A floor plane that passes behind the camera: only its part in front is drawn.
    let k = d435();
    let floor = grid(4.0, 4.0, 4, 4);
    // Plane y = 0.3 (below the camera), normal facing up (−y in camera frame).
    let pose = PoseCo::from_parts(
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2),
        Vector3::new(0.0, 0.3, 0.0),
    );
    let out = Renderer::new().render(
        &k,
        &[SceneObject {
            mesh: &floor,
            pose,
            id: 1,
        }],
        &RenderOptions::depth_only(),
    );
    for y in 0..k.height {
        for x in 0..k.width {
            let i = (y * k.width + x) as usize;
            let ray = k.ray(x as f64, y as f64);
            if ray.y > 1e-3 {
                let truth = 0.3 / ray.y;
                if truth < 2.0 {
                    assert_eq!(out.object_id[i], 1, "pixel {x},{y}");
                    assert!((out.depth.data[i] as f64 - truth).abs() < 1e-5 * truth);
                }
            } else {
                assert_eq!(out.object_id[i], 0, "pixel {x},{y} above the horizon");
            }
        }
    }
}

#[test]
fn crop_render_matches_full_render() {
    // Rendering a window at its own resolution (scale 1) equals cutting it from the full image.
    let k = d435();
    let sphere = icosphere(3, 0.03);
    let pose = PoseCo::from_parts(UnitQuaternion::identity(), Vector3::new(0.05, 0.02, 0.5));
    let obj = [SceneObject {
        mesh: &sphere,
        pose,
        id: 1,
    }];
    let mut r = Renderer::new();
    let full = r.render(&k, &obj, &RenderOptions::depth_only());
    let win = CropWindow::around(&k, &pose, &Point3::origin(), 0.06, 1.2).unwrap();
    let side = win.size.round();
    let x0 = (win.x0 + 0.5).round() - 0.5;
    let y0 = (win.y0 + 0.5).round() - 0.5;
    let kc = k.cropped(x0, y0, side, side, side as u32, side as u32);
    let crop = r.render(&kc, &obj, &RenderOptions::depth_only());
    let mut coverage_differs = 0;
    for j in 0..side as u32 {
        for i in 0..side as u32 {
            let (u, v) = ((x0 + 0.5) as u32 + i, (y0 + 0.5) as u32 + j);
            let a = full.depth.data[(v * k.width + u) as usize];
            let b = crop.depth.data[(j * kc.width + i) as usize];
            if (a == 0.0) != (b == 0.0) {
                // A silhouette pixel whose centre sits on the 1/256-pixel rounding boundary.
                coverage_differs += 1;
            } else {
                assert!((a - b).abs() < 1e-6, "({i},{j}): {a} vs {b}");
            }
        }
    }
    assert!(
        coverage_differs <= 3,
        "{coverage_differs} silhouette pixels differ"
    );
    // And at 160×160 the part fills the window: its silhouette spans about 1/1.2 of it.
    let k160 = win.intrinsics(&k, 160);
    let c160 = r.render(&k160, &obj, &RenderOptions::all());
    let frac = c160.count(1) as f64 / (160.0 * 160.0);
    let expect = std::f64::consts::PI / 4.0 / (1.2 * 1.2);
    assert!((frac - expect).abs() < 0.03, "{frac} vs {expect}");
}

#[test]
fn clustered_level_of_detail_renders_within_a_pixel() {
    let gear = superpose::mesh::load(&common::gear_obj(), superpose::mesh::Units::Auto).unwrap();
    let k = d435();
    let d = gear.diameter();
    let cell = d * 1.2 / 160.0 / 2.0;
    let lod = gear.clustered(cell);
    assert!(
        lod.triangles.len() * 2 < gear.triangles.len(),
        "{} → {}",
        gear.triangles.len(),
        lod.triangles.len()
    );
    let rot = UnitQuaternion::from_euler_angles(0.7, 0.3, 0.2);
    let pose = PoseCo::from_parts(
        rot,
        Vector3::new(0.0, 0.0, 0.45) - rot * gear.bbox_center().coords,
    );
    let win = CropWindow::around(&k, &pose, &gear.bbox_center(), d, 1.2).unwrap();
    let kc = win.intrinsics(&k, 160);
    let mut r = Renderer::new();
    let a = r.render(
        &kc,
        &[SceneObject {
            mesh: &gear,
            pose,
            id: 1,
        }],
        &RenderOptions::depth_only(),
    );
    let b = r.render(
        &kc,
        &[SceneObject {
            mesh: &lod,
            pose,
            id: 1,
        }],
        &RenderOptions::depth_only(),
    );
    let iou = a.mask(1).iou(&b.mask(1));
    assert!(iou > 0.97, "silhouette IoU {iou}");
    let mut dz: Vec<f32> = a
        .depth
        .data
        .iter()
        .zip(&b.depth.data)
        .filter(|(x, y)| **x > 0.0 && **y > 0.0)
        .map(|(x, y)| (x - y).abs())
        .collect();
    dz.sort_by(f32::total_cmp);
    assert!(
        dz[dz.len() / 2] < 0.0002,
        "median depth difference {} m",
        dz[dz.len() / 2]
    );
}

/// A renderer keeps scratch state between renders (its depth-test buffer is cleared only where
/// the last render drew): renders in any order, of any size, give what a fresh renderer gives.
#[test]
fn a_reused_renderer_renders_what_a_fresh_one_does() {
    let k = d435();
    let small = Intrinsics::new(300.0, 300.0, 80.0, 60.0, 160, 120);
    let cube = cuboid([0.1, 0.1, 0.1]);
    let sphere = icosphere(3, 0.03);
    let at = |x: f64, z: f64, rot: f64| {
        PoseCo::from_parts(
            UnitQuaternion::from_euler_angles(rot, 0.4, 0.1),
            Vector3::new(x, 0.02, z),
        )
    };
    // Each scene behind the last one's pixels, then elsewhere, smaller, and empty.
    let scenes = [
        (k, vec![(&cube, at(0.0, 0.4, 0.3))]),
        (k, vec![(&cube, at(0.01, 0.8, 0.9))]),
        (k, vec![(&sphere, at(0.15, 0.9, 0.0))]),
        (small, vec![(&cube, at(-0.02, 0.6, 0.7))]),
        (
            small,
            vec![(&sphere, at(-0.01, 0.9, 0.0)), (&cube, at(0.1, 0.9, 1.1))],
        ),
        (k, vec![]),
    ];
    let mut reused = Renderer::new();
    for (i, (k, objects)) in scenes.iter().enumerate() {
        let objects: Vec<SceneObject> = objects
            .iter()
            .enumerate()
            .map(|(n, (mesh, pose))| SceneObject {
                mesh,
                pose: *pose,
                id: n as u16 + 1,
            })
            .collect();
        let a = reused.render(k, &objects, &RenderOptions::all());
        let b = Renderer::new().render(k, &objects, &RenderOptions::all());
        assert!(a.depth.data == b.depth.data, "scene {i}: depth");
        assert!(a.object_id == b.object_id, "scene {i}: ids");
        assert!(a.triangle == b.triangle && a.color == b.color, "scene {i}");
        assert_eq!(a.count(1) > 0, !objects.is_empty(), "scene {i}");
    }
}

/// `render_visiting` hands each covered pixel, once, the attributes `render_into` stores for
/// it, with the index of the object seen there; it stores no attribute images.
#[test]
fn a_visiting_render_hands_out_what_a_stored_render_stores() {
    let k = Intrinsics::new(300.0, 300.0, 80.0, 60.0, 160, 120);
    let (cube, sphere) = (cuboid([0.1, 0.1, 0.1]), icosphere(3, 0.03));
    let objects = [
        SceneObject {
            mesh: &sphere,
            pose: PoseCo::from_parts(UnitQuaternion::identity(), Vector3::new(-0.01, 0.0, 0.5)),
            id: 4,
        },
        SceneObject {
            mesh: &cube,
            pose: PoseCo::from_parts(
                UnitQuaternion::from_euler_angles(0.3, 0.4, 0.1),
                Vector3::new(0.06, 0.02, 0.7),
            ),
            id: 9,
        },
    ];
    let mut renderer = Renderer::new();
    let stored = renderer.render(&k, &objects, &RenderOptions::all());
    let mut out = renderer.render(&k, &[], &RenderOptions::depth_only());
    let mut seen = vec![false; k.pixel_count()];
    renderer.render_visiting(&k, &objects, &RenderOptions::all(), &mut out, |i, o, a| {
        assert!(!seen[i], "pixel {i} visited twice");
        seen[i] = true;
        assert_eq!(objects[o].id, stored.object_id[i], "pixel {i}");
        assert_eq!(a.normal, stored.normals[i], "pixel {i}");
        assert_eq!(a.color, stored.color[i], "pixel {i}");
        assert_eq!(a.xyz, stored.xyz[i], "pixel {i}");
    });
    let covered: Vec<bool> = stored.object_id.iter().map(|&id| id != 0).collect();
    assert!(seen == covered);
    assert!(stored.count(4) > 100 && stored.count(9) > 100);
    assert!(out.depth.data == stored.depth.data && out.object_id == stored.object_id);
    assert!(out.color.is_empty() && out.xyz.is_empty() && out.normals.is_empty());
}

/// One tilted grey triangle, lit by its face normal or by vertex normals of its own: each
/// pixel's colour is the albedo times ambient + diffuse × the cosine between the normal and
/// the light from the camera, taken at the pixel with the normal interpolated there (per
/// pixel) or at the three corners with their normals and interpolated (per vertex, as
/// FoundationPose's renderer does), both at the exact ray–plane intersection.
#[test]
fn shading_is_lambert_per_pixel_or_interpolated_from_the_vertices() {
    let k = d435();
    let corners = [
        Point3::new(-0.15f32, -0.1, 0.0),
        Point3::new(0.2, -0.05, 0.1),
        Point3::new(-0.05, 0.15, -0.1),
    ];
    let flat = Mesh::from_triangles("triangle", corners.to_vec(), vec![[0, 1, 2]]);
    let mut smooth = flat.clone();
    smooth.normals = Some(vec![
        Vector3::new(0.3, 0.1, 1.0),
        Vector3::new(-0.2, 0.4, 1.0),
        Vector3::new(0.1, -0.5, 0.8),
    ]);
    let rot = UnitQuaternion::from_euler_angles(0.3, -0.4, 0.2);
    let pose = PoseCo::from_parts(rot, Vector3::new(0.02, 0.01, 0.6));
    let v = corners.map(|c| pose.transform_point(&c.cast::<f64>()).coords);
    let face = (v[1] - v[0]).cross(&(v[2] - v[0]));
    let cosine = |n: &Vector3<f64>, d: &Vector3<f64>| n.dot(d).abs() / (n.norm() * d.norm());
    let to_bary = Matrix3::from_columns(&v).try_inverse().unwrap();
    let options = RenderOptions {
        color: true,
        ..RenderOptions::default()
    };
    for mesh in [&flat, &smooth] {
        // The camera-frame normal at each corner.
        let normals: [Vector3<f64>; 3] = std::array::from_fn(|i| match &mesh.normals {
            Some(ns) => rot * ns[i].cast::<f64>(),
            None => face,
        });
        let lit = |per_pixel: bool, ray: &Vector3<f64>| {
            let hit = ray * (face.dot(&v[0]) / face.dot(ray));
            let b = to_bary * hit;
            let light = if per_pixel {
                let n = (0..3).map(|i| normals[i] * b[i]).sum::<Vector3<f64>>();
                cosine(&n, ray)
            } else {
                (0..3).map(|i| b[i] * cosine(&normals[i], &v[i])).sum()
            };
            let interior = b.iter().all(|&w| w > 0.01);
            (
                0.7 * (options.ambient as f64 + options.diffuse as f64 * light),
                interior,
            )
        };
        for vertex_light in [false, true] {
            let opts = RenderOptions {
                vertex_light,
                ..options
            };
            let object = SceneObject { mesh, pose, id: 1 };
            let out = Renderer::new().render(&k, &[object], &opts);
            let (mut checked, mut worst) = (0, 0.0f64);
            // How far the two lightings differ here: the test tells them apart.
            let mut apart = 0.0f64;
            for y in 0..k.height {
                for x in 0..k.width {
                    let i = (y * k.width + x) as usize;
                    let ray = k.ray(x as f64, y as f64);
                    let (expected, interior) = lit(!vertex_light, &ray);
                    if out.object_id[i] != 1 || !interior {
                        continue;
                    }
                    for c in out.color[i] {
                        worst = worst.max((c as f64 - expected).abs());
                    }
                    apart = apart.max((lit(vertex_light, &ray).0 - expected).abs());
                    checked += 1;
                }
            }
            let what = format!(
                "normals {}, vertex light {vertex_light}",
                mesh.normals.is_some()
            );
            assert!(checked > 20_000, "{what}: {checked} pixels");
            assert!(worst < 2e-6, "{what}: worst colour error {worst}");
            assert!(apart > 0.01, "{what}: the lightings differ by {apart} only");
        }
    }
}
