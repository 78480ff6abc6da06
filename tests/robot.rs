//! The robot cell from the outside: `superpose handeye` on a stations file of a simulated
//! robot, its `[robot]` lines read back by the config checker.

mod common;

use std::process::Command;

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use superpose::robot::Convention;

/// The stations file of a fixed camera (eye-to-hand) whose pose in the base is `x`, the robot
/// holding the part at `y` in its flange, turned about three axes at nine stations; rows in
/// KUKA's convention for the flange.
fn stations_csv(x: &Isometry3<f64>, y: &Isometry3<f64>) -> String {
    let mut s = String::from(
        "flange_x_mm,flange_y_mm,flange_z_mm,flange_a,flange_b,flange_c,object_x_mm,object_y_mm,object_z_mm,object_qw,object_qx,object_qy,object_qz\n",
    );
    for i in 0..9 {
        let k = i as f64;
        let turn = UnitQuaternion::from_euler_angles(
            0.3 * (k - 4.0),
            0.25 * (k % 3.0 - 1.0),
            0.4 * (k - 4.0) / 4.0,
        );
        let co = Isometry3::from_parts(
            Translation3::new(0.02 * (k - 4.0), 0.015 * (k % 3.0 - 1.0), 0.5 + 0.01 * k),
            turn,
        );
        let bf = x * co * y.inverse();
        let t = bf.translation.vector * 1e3;
        let r = Convention::KukaAbc.fields(&bf.rotation);
        let o = co.translation.vector * 1e3;
        let q = co.rotation;
        s += &format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            t.x, t.y, t.z, r[0], r[1], r[2], o.x, o.y, o.z, q.w, q.i, q.j, q.k
        );
    }
    s
}

#[test]
fn handeye_prints_the_robot_section_the_config_reads() {
    let tmp = tempfile::tempdir().unwrap();
    let x = Isometry3::from_parts(
        Translation3::new(0.812, -0.1405, 1.25),
        UnitQuaternion::from_euler_angles(3.1, 0.05, 1.5),
    );
    let y = Isometry3::from_parts(
        Translation3::new(0.0, 0.01, 0.15),
        UnitQuaternion::from_euler_angles(0.2, -0.1, 0.7),
    );
    let csv = tmp.path().join("stations.csv");
    std::fs::write(&csv, stations_csv(&x, &y)).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_superpose"))
        .args(["handeye", "--convention", "kuka_abc"])
        .arg(&csv)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("9 stations"), "{text}");
    // The printed section is a valid [robot] section of the camera's true pose.
    let part = tmp.path().join("part.stl");
    std::fs::write(&part, "solid x\nendsolid x\n").unwrap();
    std::fs::create_dir_all(tmp.path().join("ds/test/000001")).unwrap();
    std::fs::write(tmp.path().join("ds/test/000001/scene_camera.json"), "{}").unwrap();
    let config = format!(
        "[camera]\nsource = \"sim\"\ndataset = \"ds\"\n\n[object]\nmesh = \"part.stl\"\nunits = \"mm\"\n\n{}",
        text.lines()
            .filter(|l| !l.starts_with('#'))
            .collect::<Vec<_>>()
            .join("\n")
    );
    let c = superpose::config::parse(&tmp.path().join("c.toml"), &config).unwrap();
    let got = *c
        .robot
        .expect("[robot]")
        .camera
        .expect("a camera pose")
        .isometry();
    let e = x.inverse() * got;
    assert!(
        e.translation.vector.norm() < 1e-5 && e.rotation.angle() < 1e-5,
        "{text}"
    );
    // A bad row names the file and the line.
    std::fs::write(&csv, stations_csv(&x, &y).replacen("\n", "\n1,2,3\n", 1)).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_superpose"))
        .args(["handeye", "--convention", "kuka_abc"])
        .arg(&csv)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("stations.csv:2:") && err.trim().lines().count() == 1,
        "{err}"
    );
}

/// The hand-eye calibration on `n` stations of hw_sim's robot cell (`seed`): each station's
/// frame registered by the pipeline from a click on the part (its own pose errors), the
/// stations it refuses left out as a PLC would; the recovered camera's error (mm, degrees),
/// the stations used, and the worst station pose's rotation error (degrees).
fn rendered_calibration(
    mount: superpose::robot::Mount,
    part: &superpose::mesh::Mesh,
    family: Option<hw_sim::gear::GearParams>,
    n: usize,
    seed: u64,
) -> Result<(f64, f64, usize, usize, f64), superpose::robot::handeye::HandEyeError> {
    use hw_sim::robot::Cell;
    use superpose::pipeline::Request;
    let mut sim = hw_sim::Simulation::new(
        part.clone(),
        hw_sim::Scenario::Static,
        n as u32,
        seed,
        hw_sim::CameraPreset::D435,
        family,
    );
    let cell = Cell::new(mount, &sim, seed);
    let shots = cell.stations(&mut sim, n, seed);
    let mut pipeline = common::classical_pipeline(part);
    let mut stations = Vec::new();
    let mut worst = 0.0f64;
    for shot in &shots {
        let truth = shot.frame.instances.iter().find(|i| i.obj_id == 1).unwrap();
        let (x, y) = truth.mask_visib.most_interior_point().unwrap();
        let click = Request::Enroll {
            x: x as f64,
            y: y as f64,
        };
        let step = pipeline.process(&shot.frame.rgbd(), Some(click), None);
        let Some((pose, _)) = step.pose else {
            continue;
        };
        worst = worst.max(pose.rotation_angle_to(&truth.pose).to_degrees());

        stations.push(superpose::robot::handeye::Station {
            flange_in_base: shot.flange_in_base,
            object_in_camera: pose,
        });
    }
    let cal = superpose::robot::handeye::calibrate(mount, &stations)?;
    let e = cell.camera.inverse() * cal.camera.isometry();
    Ok((
        e.translation.vector.norm() * 1e3,
        e.rotation.angle().to_degrees(),
        stations.len(),
        cal.rejected.len(),
        worst,
    ))
}

fn mustard() -> superpose::mesh::Mesh {
    superpose::mesh::load(
        &common::shared_data().join("ycb_mustard_mesh_isaac_ros/textured_simple.obj"),
        superpose::mesh::Units::Metres,
    )
    .unwrap()
}

/// The hand-eye calibration on rendered frames (hw_sim's robot cell, the pipeline's own pose
/// errors, the robot's repeatability 0.03 mm and 0.01°), the YCB mustard bottle at 20
/// stations: the camera within 0.5 mm and 0.15° for both mounts (the goal, 0.1°, is met by the
/// median of five cells, `handeye_table`; this cell is the worst of them in rotation: 8 of its
/// 18 poses are the bottle seen flipped about its long axis, left out). A keyed gear does not
/// show its orientation to the pipeline (its teeth and flat faces look the same turned by a
/// tooth or upside down): seen from around with the camera on the arm, its stations do not
/// agree, and the calibration is refused rather than returned wrong.
#[test]
fn handeye_on_rendered_frames_recovers_the_camera() {
    use superpose::robot::Mount;
    use superpose::robot::handeye::HandEyeError;
    let part = mustard();
    for mount in [Mount::EyeToHand, Mount::EyeInHand] {
        let (mm, deg, posed, left_out, _) =
            rendered_calibration(mount, &part, None, 20, 1).unwrap();
        println!("{mount:?}: {mm:.3} mm {deg:.4}°, {posed} posed, {left_out} left out");
        assert!(mm < 0.5 && deg < 0.15, "{mount:?}: {mm:.3} mm {deg:.4}°");
        assert!(
            posed - left_out >= 10,
            "{mount:?}: {posed} posed, {left_out} left out"
        );
    }
    let mut p = hw_sim::gear::GearParams::new(20, 0.002, 0.010, 0.010);
    p.keyway = Some((0.003, 0.0015));
    let gear = hw_sim::gear::spur_gear(&p).unwrap();
    let r = rendered_calibration(Mount::EyeInHand, &gear, Some(p), 10, 1);
    assert!(
        matches!(r, Err(HandEyeError::Disagree { .. })),
        "a keyed gear from around: {r:?}"
    );
}

/// The table of the closing note: both mounts, 6, 10 and 20 stations, five cells each, the
/// YCB mustard bottle as the calibration part. Opt-in (about three minutes):
/// `cargo test --release --test robot handeye_table -- --ignored --nocapture`.
#[test]
#[ignore]
fn handeye_table() {
    use superpose::robot::Mount;
    let part = mustard();
    for mount in [Mount::EyeToHand, Mount::EyeInHand] {
        for n in [6, 10, 20] {
            let mut runs: Vec<_> = (1..=5)
                .map(|seed| rendered_calibration(mount, &part, None, n, seed).unwrap())
                .collect();
            let used: Vec<(usize, usize)> = runs.iter().map(|r| (r.2, r.3)).collect();
            runs.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mm: Vec<f64> = runs.iter().map(|r| r.0).collect();
            let mut deg: Vec<f64> = runs.iter().map(|r| r.1).collect();
            deg.sort_by(f64::total_cmp);
            println!(
                "{mount:?} {n:2} stations: median {:.3} mm {:.4}°, worst {:.3} mm {:.4}°; (posed, left out) {used:?}",
                mm[2], deg[2], mm[4], deg[4]
            );
        }
    }
}
