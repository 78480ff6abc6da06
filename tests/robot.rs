//! The robot cell from the outside: `superpose handeye` on a stations file of a simulated
//! robot, its `[robot]` lines read back by the config checker.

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
        .camera_in_base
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
