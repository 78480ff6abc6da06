//! BOP files: a write/read round trip, the real LM-O frame, BOP19 results, and clear errors.

mod common;

use std::collections::BTreeMap;

use nalgebra::{UnitQuaternion, Vector3};
use superpose::bop::{
    self, CameraEntry, ContinuousSymmetry, GtEntry, GtInfo, ModelInfo, ResultRow, Scene,
    SceneWriter, scene::GtInstance,
};
use superpose::frame::RgbdFrame;
use superpose::geometry::{Intrinsics, PoseCo};
use superpose::imaging::{DepthImage, Mask};
use superpose::mesh::{self, Units};

#[test]
fn scene_round_trip_is_exact() {
    let tmp = tempfile::tempdir().unwrap();
    let k = Intrinsics::new(600.5, 601.25, 320.125, 240.0625, 64, 48);
    let mut writer = SceneWriter::create(tmp.path(), "test", 3, 0.1).unwrap();
    let mut expected = Vec::new();
    for im in 0..4u32 {
        let mut color = image::RgbImage::new(64, 48);
        color.put_pixel(im, 2, image::Rgb([im as u8 * 40, 7, 9]));
        let mut depth = DepthImage::new(64, 48);
        depth.data[100 + im as usize] = 0.5 + im as f32 * 0.01;
        let mut mask = Mask::new(64, 48);
        mask.data[100 + im as usize] = true;
        let pose = PoseCo::from_parts(
            UnitQuaternion::from_euler_angles(0.1 * im as f64, 0.2, -0.3),
            Vector3::new(0.01, -0.02, 0.5 + 0.001 * im as f64),
        );
        let info = GtInfo {
            bbox_obj: [1, 2, 3, 4],
            bbox_visib: [1, 2, 3, 3],
            px_count_all: 12,
            px_count_valid: 9,
            px_count_visib: 10,
            visib_fract: 10.0 / 12.0,
        };
        let gts = if im == 2 {
            vec![]
        } else {
            vec![GtInstance {
                gt: GtEntry::from_pose(1, &pose),
                info: info.clone(),
                mask: &mask,
                mask_visib: &mask,
            }]
        };
        // Frame 1's depth registered on the host, its outlines 0.8 colour pixels uncertain,
        // its noise a Kinect's.
        let depth_edge_px = if im == 1 { 0.8 } else { 0.0 };
        let depth_sigma_per_m2 = if im == 1 { 0.0022 } else { 0.0 };
        let frame = RgbdFrame {
            seq: im as u64,
            stamp: std::time::Duration::ZERO,
            color: color.clone(),
            depth: depth.clone(),
            intrinsics: k,
            depth_edge_px,
            depth_sigma_per_m2,
        };
        writer.write_frame(im, &frame, &gts).unwrap();
        expected.push((frame, pose, im != 2, info));
    }
    let dir = writer.finish().unwrap();
    assert!(dir.ends_with("test/000003"));
    let scene = Scene::open(&dir).unwrap();
    assert_eq!(scene.scene_id, 3);
    assert_eq!(scene.image_ids(), vec![0, 1, 2, 3]);
    for (im, (frame, pose, has_gt, info)) in expected.iter().enumerate() {
        let im = im as u32;
        let f = scene.read_frame(im).unwrap();
        assert_eq!(f.color, frame.color);
        assert_eq!(f.intrinsics, k);
        assert_eq!(f.depth_edge_px, frame.depth_edge_px);
        assert_eq!(f.depth_sigma_per_m2, frame.depth_sigma_per_m2);
        for (a, b) in f.depth.data.iter().zip(&frame.depth.data) {
            assert!((a - b).abs() <= 0.00005, "depth quantised to 0.1 mm");
        }
        match scene.gt_of(im, 1) {
            Some((i, p)) => {
                assert!(*has_gt);
                assert!(
                    p.rotation_angle_to(pose) < 1e-12 && p.translation_distance_to(pose) < 1e-12
                );
                assert_eq!(&scene.gt_info[&im][i], info);
                assert_eq!(scene.read_mask_visib(im, i).unwrap().count(), 1);
            }
            None => assert!(!has_gt, "absent frame has no entry"),
        }
    }
    // models_info with both kinds of symmetry.
    let mut models = BTreeMap::new();
    let mut info = ModelInfo::from_mesh(&mesh::primitives::cuboid([0.01, 0.02, 0.03]));
    info.symmetries_discrete.push([
        1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
    ]);
    info.symmetries_continuous.push(ContinuousSymmetry {
        axis: [0.0, 0.0, 1.0],
        offset: [0.0, 0.0, 0.0],
    });
    // Both declared (a cylinder with its ends alike, as BOP declares one): every sampled turn,
    // and every turn followed by the half-turn about x.
    let group = info.symmetry_group();
    let turns = superpose::mesh::symmetry::CONTINUOUS_STEPS as usize;
    assert_eq!(group.transforms.len(), 2 * turns, "{}", group.description);
    assert_eq!(group.axis, Some(nalgebra::Vector3::z()));
    let flipped = group.transforms[turns + 90] * nalgebra::Point3::new(0.0, 0.0, 0.01);
    assert!(
        (flipped.z + 0.01).abs() < 1e-12,
        "a turn then the flip: {flipped}"
    );
    models.insert(7u32, info);
    let p = tmp.path().join("models_info.json");
    bop::write_models_info(&p, &models).unwrap();
    assert_eq!(bop::read_models_info(&p).unwrap(), models);
}

#[test]
fn real_lmo_frame_and_can_model() {
    let dir = common::shared_data().join("lmo_can_example_sam6d");
    let cam: CameraEntry =
        serde_json::from_slice(&std::fs::read(dir.join("camera.json")).unwrap()).unwrap();
    assert_eq!(cam.depth_scale, 1.0);
    // The frame laid out as a BOP scene, read with the scene reader.
    let tmp = tempfile::tempdir().unwrap();
    let scene_dir = common::lmo_scene(tmp.path());
    let scene = Scene::open(&scene_dir).unwrap();
    let f = scene.read_frame(0).unwrap();
    assert_eq!(f.color.dimensions(), (640, 480));
    assert!(
        (f.intrinsics.fx - 572.4114).abs() < 1e-9 && (f.intrinsics.cy - 242.04899).abs() < 1e-9
    );
    let valid: Vec<f32> = f.depth.data.iter().copied().filter(|&z| z > 0.0).collect();
    assert!(valid.len() > 200_000, "{} valid depth pixels", valid.len());
    let mut sorted = valid.clone();
    sorted.sort_by(f32::total_cmp);
    let median = sorted[sorted.len() / 2];
    // LM-O scenes are shot from about a metre: millimetre PNG → metres.
    assert!(median > 0.5 && median < 1.5, "median depth {median} m");
    assert!(scene.gt.is_empty(), "the example frame has no ground truth");
    let can = mesh::load(&dir.join("obj_000005.ply"), Units::Auto).unwrap();
    let info = ModelInfo::from_mesh(&can);
    assert!(
        info.diameter > 190.0 && info.diameter < 240.0,
        "can diameter {} mm",
        info.diameter
    );
}

#[test]
fn results_csv_round_trip_and_errors_name_the_line() {
    let tmp = tempfile::tempdir().unwrap();
    let rows: Vec<ResultRow> = (0..3)
        .map(|i| ResultRow {
            scene_id: 1,
            im_id: i,
            obj_id: 1,
            score: 0.5 + i as f64 * 0.1,
            pose: PoseCo::from_parts(
                UnitQuaternion::from_euler_angles(0.3, 0.1 * i as f64, 2.0),
                Vector3::new(0.1, -0.2, 0.45),
            ),
            time_s: 0.004,
        })
        .collect();
    let p = tmp.path().join("r.csv");
    bop::write_results(&p, &rows).unwrap();
    let text = std::fs::read_to_string(&p).unwrap();
    assert!(text.starts_with("scene_id,im_id,obj_id,score,R,t,time\n"));
    let back = bop::read_results(&p).unwrap();
    assert_eq!(back.len(), 3);
    for (a, b) in back.iter().zip(&rows) {
        assert_eq!(
            (a.scene_id, a.im_id, a.obj_id, a.score, a.time_s),
            (b.scene_id, b.im_id, b.obj_id, b.score, b.time_s)
        );
        assert!(
            a.pose.rotation_angle_to(&b.pose) < 1e-9
                && a.pose.translation_distance_to(&b.pose) < 1e-12
        );
    }
    std::fs::write(&p, format!("{text}1,2,1,0.9,1 0 0 0 1 0 0 0,0 0 1,0.1\n")).unwrap();
    let err = bop::read_results(&p).unwrap_err().to_string();
    assert!(
        err.contains("r.csv") && err.contains("line 5") && err.contains("R needs 9"),
        "{err}"
    );
}

#[test]
fn corrupt_json_errors_name_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = Scene::path(tmp.path(), "test", 1);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("scene_camera.json"),
        b"{\"0\": {\"cam_K\": [1,2,3]",
    )
    .unwrap();
    let err = Scene::open(&dir).unwrap_err().to_string();
    assert!(err.contains("scene_camera.json"), "{err}");
    std::fs::write(
        dir.join("scene_camera.json"),
        b"{\"0\": {\"cam_K\": [0,0,0,0,0,0,0,0,1], \"depth_scale\": 1}}",
    )
    .unwrap();
    let scene = Scene::open(&dir).unwrap();
    let err = scene.read_frame(0).unwrap_err().to_string();
    assert!(err.contains("000000.png"), "{err}");
}

#[test]
fn a_depth_edge_or_noise_out_of_range_names_the_file_image_and_key() {
    let tmp = tempfile::tempdir().unwrap();
    let k = Intrinsics::new(100.0, 100.0, 16.0, 12.0, 32, 24);
    let mut writer = SceneWriter::create(tmp.path(), "test", 1, 0.1).unwrap();
    let frame = RgbdFrame {
        seq: 0,
        stamp: std::time::Duration::ZERO,
        color: image::RgbImage::new(32, 24),
        depth: DepthImage::new(32, 24),
        intrinsics: k,
        depth_edge_px: 0.8,
        depth_sigma_per_m2: 0.0022,
    };
    writer.write_frame(0, &frame, &[]).unwrap();
    let dir = writer.finish().unwrap();
    let path = dir.join("scene_camera.json");
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains("\"depth_edge_px\": 0.8"), "{text}");
    assert!(text.contains("\"depth_sigma_per_m2\": 0.0022"), "{text}");
    for (good, bad, key) in [
        ("0.8", "-3.0", "depth_edge_px"),
        ("0.0022", "0.5", "depth_sigma_per_m2"),
    ] {
        std::fs::write(&path, text.replace(good, bad)).unwrap();
        let err = Scene::open(&dir)
            .unwrap()
            .read_frame(0)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("scene_camera.json") && err.contains("image 0") && err.contains(key),
            "{err}"
        );
    }
}
