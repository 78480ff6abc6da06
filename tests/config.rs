//! Configuration: the example files, and errors that name the file, the line and the key.

use std::path::Path;
use std::process::Command;

use superpose::config::{self, CameraSource, raw::RawConfig};
use superpose::mesh::symmetry::SymmetrySpec;

#[test]
fn example_files_have_only_known_keys() {
    for name in [
        "demo.toml",
        "realsense.toml",
        "kinect.toml",
        "bop-replay.toml",
    ] {
        let p = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("config")
            .join(name);
        let text = std::fs::read_to_string(&p).unwrap();
        toml::from_str::<RawConfig>(&text).unwrap_or_else(|e| panic!("{name}: {e}"));
    }
}

/// A valid configuration around real files in a temporary folder.
fn valid(dir: &Path) -> String {
    let scene = dir.join("ds/test/000001");
    std::fs::create_dir_all(&scene).unwrap();
    std::fs::write(scene.join("scene_camera.json"), "{}").unwrap();
    std::fs::write(dir.join("part.stl"), "solid x\nendsolid x\n").unwrap();
    r#"
[camera]
source = "sim"
dataset = "ds"
width = 640
height = 480

[object]
mesh = "part.stl"
units = "mm"
symmetry = { discrete = 20, axis = [0, 0, 2] }

[enroll]
point = [320, 240]

[modbus]
listen = "127.0.0.1:5020"
word_order = "little"
write_allow = ["127.0.0.1", "10.0.0.7"]

[robot]
convention = "fanuc_wpr"
camera_position_mm = [812.0, -140.5, 1250.0]
camera_rotation = [180.0, 0.0, 90.0]
tool_direction = [0.0, 0.0, -1.0]

[[pick]]
position_mm = [0.0, 0.0, 4.0]
rotation = [180.0, 0.0, 0.0]
approach_mm = 40.0
"#
    .to_string()
}

#[test]
fn a_valid_file_gives_checked_values() {
    let tmp = tempfile::tempdir().unwrap();
    let text = valid(tmp.path());
    let c = config::parse(&tmp.path().join("c.toml"), &text).unwrap();
    assert!(matches!(
        c.camera.source,
        CameraSource::Replay {
            simulated: true,
            looping: true,
            ..
        }
    ));
    assert_eq!(
        c.part().object.symmetry,
        SymmetrySpec::Discrete {
            order: 20,
            axis: nalgebra::Vector3::z(),
            flip: None,
        }
    );
    // Both ends alike: a half-turn across the axis as well (a round peg).
    let flipped = text.replacen(
        "symmetry = { discrete = 20, axis = [0, 0, 2] }",
        "symmetry = { continuous = true, axis = [0, 0, 2], flip = [3, 0, 0] }",
        1,
    );
    assert_eq!(
        config::parse(&tmp.path().join("c.toml"), &flipped)
            .unwrap()
            .part()
            .object
            .symmetry,
        SymmetrySpec::Continuous {
            axis: nalgebra::Vector3::z(),
            flip: Some(nalgebra::Vector3::x()),
        }
    );
    assert_eq!(c.part().enroll.point, Some((320.0, 240.0)));
    assert_eq!(c.modbus.listen.port(), 5020);
    assert_eq!(c.modbus.server.write_allow.len(), 2);
    let pick = c.part().pick.as_ref().expect("[[pick]]");
    assert_eq!(pick.points.len(), 1);
    assert!((pick.points[0].approach_m - 0.04).abs() < 1e-12);
    assert_eq!(pick.max_tilt_deg, 30.0, "the default cone");
    let robot = c.robot.expect("[robot]");
    assert_eq!(robot.convention, superpose::robot::Convention::FanucWpr);
    let Some(superpose::robot::CameraMount::InBase(camera_in_base)) = robot.camera else {
        panic!("the camera's pose in the base: {robot:?}");
    };
    let t = camera_in_base.translation() * 1000.0;
    assert!((t - nalgebra::Vector3::new(812.0, -140.5, 1250.0)).norm() < 1e-9);
    // W = 180 (about x), then R = 90 (about z): the camera's z axis points down (−z of the
    // base) and its x axis along the base's y.
    let r = camera_in_base.rotation_matrix();
    assert!(
        (r.column(2) - nalgebra::Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-9,
        "{r}"
    );
    assert!(
        (r.column(0) - nalgebra::Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-9,
        "{r}"
    );
    assert_eq!(
        c.modbus.realtime_priority, 10,
        "the server's thread in the FIFO class by default"
    );
    assert_eq!(
        (c.trigger.mode, c.trigger.max_instances),
        (config::Mode::Continuous, 8),
        "continuous tracking by default"
    );
    assert_eq!(
        (
            c.pipeline.supervisor.tau,
            c.pipeline.supervisor.alpha,
            c.pipeline.supervisor.memory.as_secs()
        ),
        (0.2, 0.6, 10),
        "the paper's constants by default"
    );
    assert_eq!(
        c.pipeline.supervisor.verify_register,
        superpose::pose::verify::Thresholds::REGISTER,
        "the corpus's thresholds by default"
    );
}

#[test]
fn errors_name_file_line_and_key() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("c.toml");
    let good = valid(tmp.path());
    let cases: [(&str, &str, &str, usize); 22] = [
        (
            "height = 480",
            "height = 480\ndepth_sigma_per_m2 = 0.002",
            "camera.depth_sigma_per_m2",
            7,
        ),
        (
            "convention = \"fanuc_wpr\"",
            "convention = \"fanuc_wpr\"\nmount = \"wrist\"",
            "robot.mount",
            23,
        ),
        (
            "approach_mm = 40.0",
            "approach_mm = -1.0",
            "pick.approach_mm",
            30,
        ),
        (
            "convention = \"fanuc_wpr\"",
            "convention = \"abb\"",
            "robot.convention",
            22,
        ),
        (
            "camera_rotation = [180.0, 0.0, 90.0]",
            "camera_rotation = [180.0, 0.0]",
            "robot.camera_rotation",
            24,
        ),
        ("width = 640", "widht = 640", "widht", 5),
        ("units = \"mm\"", "units = \"inch\"", "object.units", 10),
        (
            "mesh = \"part.stl\"",
            "mesh = \"missing.stl\"",
            "object.mesh",
            9,
        ),
        ("height = 480", "height = 480\nfps = 1000", "camera.fps", 7),
        (
            "symmetry = { discrete = 20, axis = [0, 0, 2] }",
            "symmetry = { discrete = 20, axis = [0, 0, 0] }",
            "object.symmetry",
            11,
        ),
        (
            "symmetry = { discrete = 20, axis = [0, 0, 2] }",
            "symmetry = { discrete = 20, axis = [0, 0, 2], flip = [0, 1, 1] }",
            "object.symmetry",
            11,
        ),
        (
            "point = [320, 240]",
            "point = [700, 240]",
            "enroll.point",
            14,
        ),
        (
            "listen = \"127.0.0.1:5020\"",
            "listen = \"localhost\"",
            "modbus.listen",
            17,
        ),
        (
            "word_order = \"little\"",
            "word_order = \"cdab\"",
            "modbus.word_order",
            18,
        ),
        (
            "word_order = \"little\"",
            "word_order = \"little\"\nrealtime_priority = 100",
            "modbus.realtime_priority",
            19,
        ),
        (
            "[enroll]",
            "[pipeline]\naccept_confidence = 1.5\n\n[enroll]",
            "pipeline.accept_confidence",
            14,
        ),
        (
            "[enroll]",
            "[pipeline]\npose = \"cnn\"\n\n[enroll]",
            "pipeline.pose",
            14,
        ),
        (
            "[enroll]",
            "[trigger]\nmode = \"burst\"\n\n[enroll]",
            "trigger.mode",
            14,
        ),
        (
            "[enroll]",
            "[trigger]\nmode = \"trigger\"\nmax_instances = 0\n\n[enroll]",
            "trigger.max_instances",
            15,
        ),
        (
            "[enroll]",
            "[trigger]\nmode = \"trigger\"\nnear_radius_mm = 100\n\n[enroll]",
            "trigger.near_radius_mm",
            15,
        ),
        (
            "[enroll]",
            "[pipeline]\nsegmenter = \"onnx\"\n\n[enroll]",
            "pipeline.sam2_encoder",
            13,
        ),
        (
            "[enroll]",
            "[state]\nsnapshots = 20000\n\n[enroll]",
            "state.snapshots",
            14,
        ),
    ];
    for (from, to, key, line) in cases {
        let text = good.replacen(from, to, 1);
        assert_ne!(text, good, "{from}");
        let e = config::parse(&file, &text).unwrap_err();
        assert!(e.key.contains(key) || e.reason.contains(key), "{to}: {e}");
        assert_eq!(e.line, line, "{to}: {e}");
        let msg = e.to_string();
        assert!(
            msg.starts_with(&file.display().to_string()) && !msg.contains('\n'),
            "{msg}"
        );
    }
    // A wrong type.
    let e = config::parse(&file, &good.replacen("width = 640", "width = \"wide\"", 1)).unwrap_err();
    assert_eq!(e.line, 5, "{e}");
}

#[test]
fn check_config_exits_0_or_2_with_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("c.toml");
    std::fs::write(&file, valid(tmp.path())).unwrap();
    let ok = Command::new(env!("CARGO_BIN_EXE_superpose"))
        .args(["check-config", file.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    std::fs::write(
        &file,
        "[camera]\nsource = \"usb\"\n[object]\nmesh = \"x\"\n",
    )
    .unwrap();
    let bad = Command::new(env!("CARGO_BIN_EXE_superpose"))
        .args(["check-config", file.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("c.toml:2: camera.source"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}

#[test]
fn recipes_are_parts_with_their_own_state_folders() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("c.toml");
    let good = valid(tmp.path());
    std::fs::write(tmp.path().join("other.stl"), "solid y\nendsolid y\n").unwrap();
    let one_part = "[object]\nmesh = \"part.stl\"\nunits = \"mm\"\nsymmetry = { discrete = 20, axis = [0, 0, 2] }\n\n[enroll]\npoint = [320, 240]\n";
    let recipes = "[state]\ndir = \"st\"\n\n[[part]]\nname = \"gear-20\"\n[part.object]\nmesh = \"part.stl\"\nunits = \"mm\"\n[part.enroll]\npoint = [100, 200]\n[[part.pick]]\nposition_mm = [0.0, 0.0, 4.0]\nrotation = [180.0, 0.0, 0.0]\n\n[[part]]\nname = \"gear_32\"\n[part.object]\nmesh = \"other.stl\"\n";
    assert!(good.contains(one_part));
    let text = good
        .replacen(one_part, "", 1)
        .replacen(
            "[[pick]]\nposition_mm = [0.0, 0.0, 4.0]\nrotation = [180.0, 0.0, 0.0]\napproach_mm = 40.0\n",
            recipes,
            1,
        );
    let c = config::parse(&file, &text).unwrap();
    let names: Vec<&str> = c.parts.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(names, ["gear-20", "gear_32"]);
    assert_eq!(c.parts[0].state_dir, tmp.path().join("st/gear-20"));
    assert_eq!(c.parts[1].state_dir, tmp.path().join("st/gear_32"));
    assert_eq!(c.parts[0].enroll.point, Some((100.0, 200.0)));
    assert!(c.parts[0].pick.is_some() && c.parts[1].pick.is_none());
    assert_eq!(c.part().name, "gear-20", "the first in use at start");
    // The one part: its state is the state folder itself.
    let one = config::parse(&file, &good).unwrap();
    assert_eq!((one.parts.len(), one.part().name.as_str()), (1, ""));
    assert_eq!(one.part().state_dir, one.state_dir);
    // Errors name the key.
    let both = format!("{good}\n{recipes}");
    let e = config::parse(&file, &both).unwrap_err();
    assert!(e.to_string().contains("exclude each other"), "{e}");
    let twice = text.replacen("gear_32", "gear-20", 1);
    let e = config::parse(&file, &twice).unwrap_err();
    assert!(e.key == "part.name" && e.reason.contains("twice"), "{e}");
    for bad in ["../etc", "snapshots"] {
        let bad_name = text.replacen("gear_32", bad, 1);
        let e = config::parse(&file, &bad_name).unwrap_err();
        assert_eq!(e.key, "part.name", "{e}");
    }
    let missing = text.replacen("other.stl", "nothing.stl", 1);
    let e = config::parse(&file, &missing).unwrap_err();
    assert_eq!(e.key, "part.object.mesh", "{e}");
    let none = good.replacen(one_part, "", 1);
    let e = config::parse(&file, &none).unwrap_err();
    assert!(e.reason.contains("[object]"), "{e}");
}

/// The camera examples parse into what they say: the RealSense's Z16 depth registered here
/// from its depth sensor 14.7 mm to the colour sensor's left, the Kinect's Y10B disparity with
/// its model and both lenses. Bad camera keys name themselves.
#[test]
fn camera_examples_register_depth_on_the_host() {
    use superpose::camera::v4l2::DepthEncoding;
    use superpose::config::CameraSource;
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("part.stl"), "solid x\nendsolid x\n").unwrap();
    let example = |name: &str| {
        let text = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("config")
                .join(name),
        )
        .unwrap()
        .replace("/etc/superpose/gear.stl", "part.stl")
        .replace("/var/lib/superpose", "state");
        (tmp.path().join(name), text)
    };
    let (file, text) = example("realsense.toml");
    let c = config::parse(&file, &text).unwrap();
    let CameraSource::V4l2(v) = &c.camera.source else {
        panic!("v4l2");
    };
    assert_eq!(
        (v.format.as_str(), v.depth_format.as_str()),
        ("YUYV", "Z16")
    );
    assert_eq!(v.depth_encoding, DepthEncoding::Depth { scale_m: 0.001 });
    let (depth, pose) = v.depth_sensor.expect("registered on the host");
    assert_eq!(depth.intrinsics.fx, 385.4);
    assert_eq!(v.declared.depth_sigma_per_m2, Some(0.004));
    assert_eq!(v.declared.depth_edge_px, None);
    for (to, key) in [
        ("depth_sigma_per_m2 = 0.4", "camera.depth_sigma_per_m2"),
        (
            "depth_sigma_per_m2 = 0.004\ndepth_edge_px = -1",
            "camera.depth_edge_px",
        ),
    ] {
        let bad = text.replacen("depth_sigma_per_m2 = 0.004", to, 1);
        let e = config::parse(&file, &bad).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains(key) && !msg.contains('\n'), "{to}: {msg}");
    }
    assert!((pose.translation.vector.x + 0.0147).abs() < 1e-12);
    let (file, text) = example("kinect.toml");
    let c = config::parse(&file, &text).unwrap();
    let CameraSource::V4l2(v) = &c.camera.source else {
        panic!("v4l2");
    };
    assert_eq!(
        (v.format.as_str(), v.depth_format.as_str()),
        ("GRBG", "Y10B")
    );
    assert!(matches!(
        v.depth_encoding,
        DepthEncoding::KinectDisparity { invalid: 1023, .. }
    ));
    assert!(!v.color.distortion.is_none());
    assert!(!v.depth_sensor.unwrap().0.distortion.is_none());
    for (from, to, key) in [
        (
            "depth_format = \"Y10B\"",
            "depth_format = \"Y12\"",
            "camera.depth_format",
        ),
        (
            "depth_encoding = \"kinect_disparity\"",
            "depth_encoding = \"depth\"",
            "camera.kinect_disparity",
        ),
        (
            "distortion = [-0.2639, 0.9992, -0.00076, 0.00504, -1.3046]",
            "distortion = [-0.2639, 0.9992]",
            "camera.depth_sensor.distortion",
        ),
        (
            "rotation_wxyz = [1.0, 0.0, 0.0, 0.0]",
            "rotation_wxyz = [2.0, 0.0, 0.0, 0.0]",
            "camera.depth_sensor.rotation_wxyz",
        ),
        ("width = 640\nheight = 480\nfps", "fps", "camera.width"),
    ] {
        let bad = text.replacen(from, to, 1);
        assert_ne!(bad, text, "{from}");
        let e = config::parse(&file, &bad).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains(key) && msg.contains("kinect.toml") && !msg.contains('\n'),
            "{to}: {msg}"
        );
    }
}

/// Calibration files instead of inline numbers: a ROS `camera_info` for the colour sensor and
/// an OpenCV `FileStorage` file for the depth sensor give the same camera as config/kinect.toml
/// says inline; a file beside inline intrinsics, or of another size, is an error that names
/// the key.
#[test]
fn calibration_files_give_the_sensors() {
    use superpose::config::CameraSource;
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("part.stl"), "solid x\nendsolid x\n").unwrap();
    std::fs::write(
        tmp.path().join("rgb.yaml"),
        "image_width: 640\nimage_height: 480\ncamera_name: rgb\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [525.0, 0.0, 319.5, 0.0, 525.0, 239.5, 0.0, 0.0, 1.0]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0.2624, -0.9531, -0.0054, 0.0026, 1.1633]\n",
    )
    .unwrap();
    std::fs::write(
        tmp.path().join("depth.yaml"),
        "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 594.2, 0., 339.3, 0., 591.0,\n       242.7, 0., 0., 1. ]\ndistortion_coefficients: !!opencv-matrix\n   rows: 5\n   cols: 1\n   dt: d\n   data: [ -0.2639, 0.9992, -0.00076, 0.00504, -1.3046 ]\n",
    )
    .unwrap();
    let inline =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("config/kinect.toml"))
            .unwrap()
            .replace("/etc/superpose/gear.stl", "part.stl")
            .replace("/var/lib/superpose", "state");
    let files = inline
        .replace(
            "width = 640\nheight = 480\nfps = 30",
            "fps = 30\ncalibration = \"rgb.yaml\"",
        )
        .replace("intrinsics = [525.0, 525.0, 319.5, 239.5]\n", "")
        .replace("distortion = [0.2624, -0.9531, -0.0054, 0.0026, 1.1633]\n", "")
        .replace(
            "intrinsics = [594.2, 591.0, 339.3, 242.7]\nwidth = 640\nheight = 480\ndistortion = [-0.2639, 0.9992, -0.00076, 0.00504, -1.3046]\n",
            "calibration = \"depth.yaml\"\n",
        );
    assert!(!files.contains("594.2"), "{files}");
    let file = tmp.path().join("k.toml");
    let a = config::parse(&file, &inline).unwrap();
    let b = config::parse(&file, &files).unwrap();
    let (CameraSource::V4l2(a), CameraSource::V4l2(b)) = (&a.camera.source, &b.camera.source)
    else {
        panic!("v4l2");
    };
    assert_eq!(a, b);
    for (from, to, key) in [
        (
            "calibration = \"rgb.yaml\"",
            "calibration = \"rgb.yaml\"\nintrinsics = [525.0, 525.0, 319.5, 239.5]",
            "camera.intrinsics",
        ),
        (
            "calibration = \"rgb.yaml\"",
            "calibration = \"rgb.yaml\"\nwidth = 1280\nheight = 720",
            "camera.calibration",
        ),
        (
            "calibration = \"depth.yaml\"",
            "calibration = \"missing.yaml\"",
            "camera.depth_sensor.calibration",
        ),
    ] {
        let bad = files.replacen(from, to, 1);
        assert_ne!(bad, files, "{from}");
        let e = config::parse(&file, &bad).unwrap_err().to_string();
        assert!(e.contains(key) && !e.contains('\n'), "{to}: {e}");
    }
}

#[test]
fn opcua_users_and_defaults_are_checked() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let users = dir.path().join("opcua-users");
    std::fs::write(&users, "# the MES\nmes:correct horse\n").unwrap();
    let with = |extra: &str| {
        format!(
            "{}\n[opcua]\nlisten = \"0.0.0.0:4840\"\n{extra}",
            valid(dir.path())
        )
    };
    let cfg = dir.path().join("superpose.toml");
    let load = |text: String| {
        std::fs::write(&cfg, text).unwrap();
        config::load(&cfg)
    };

    // Readable by others: refused, naming the file, the key and the fix.
    std::fs::set_permissions(&users, std::fs::Permissions::from_mode(0o644)).unwrap();
    let e = load(with("users_file = \"opcua-users\"\n")).expect_err("world-readable");
    let msg = e.to_string();
    assert!(
        msg.contains("users_file") && msg.contains("chmod 600"),
        "{msg}"
    );
    assert!(!msg.contains('\n'), "one line: {msg}");

    std::fs::set_permissions(&users, std::fs::Permissions::from_mode(0o600)).unwrap();
    let c = load(with("users_file = \"opcua-users\"\n")).unwrap();
    let o = c.opcua.expect("[opcua]");
    assert_eq!(
        o.users,
        vec![("mes".to_string(), "correct horse".to_string())]
    );
    assert!(!o.allow_none && !o.trust_client_certs, "secure by default");
    assert_eq!(
        o.host, "localhost",
        "0.0.0.0 is no host name for the endpoint URLs"
    );
    assert_eq!(o.pki_dir, c.state_dir.join("opcua-pki"));

    let e = load(with("allow_none = \"yes\"\n")).expect_err("not a boolean");
    assert!(e.to_string().contains("expected a boolean"), "{e}");
    let e = load(with("application_name = \"cell a\"\n")).expect_err("a space");
    assert!(e.to_string().contains("application_name"), "{e}");
}
