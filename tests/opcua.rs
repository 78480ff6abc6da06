//! The OPC UA server with a real client: Python's `asyncua` (PyPI, in the venv
//! `scripts/setup.sh` makes) against the daemon running in process on an hw_sim scene.
//! `tests/opcua/session.py` tries the security defaults (no `None` endpoint, an unknown
//! certificate refused and put into `rejected/`, a wrong password refused), then, with the
//! certificate trusted, browses the tree, reads the pose, subscribes, and calls methods —
//! anonymous refused, the user's answered through the worker. Garbage on the port first
//! must not take the server down, and tracking and the Modbus server go on throughout.
//!
//! No outcome depends on the machine's speed: every wait is for a condition, with a hang
//! guard.

mod common;

use std::io::Write;
use std::net::SocketAddr;
use std::path::Path;
use std::time::Duration;

use tokio_modbus::prelude::*;

const HANG: Duration = Duration::from_secs(300);
const USER: &str = "mes";
const PASSWORD: &str = "correct horse battery";

fn config(root: &Path, ds: &Path, mesh: &Path, click: (u32, u32)) -> superpose::config::Config {
    use std::os::unix::fs::PermissionsExt;
    let users = root.join("opcua-users");
    std::fs::write(
        &users,
        format!("# who may call methods\n{USER}:{PASSWORD}\n"),
    )
    .unwrap();
    std::fs::set_permissions(&users, std::fs::Permissions::from_mode(0o600)).unwrap();
    common::still_gear_config(
        root,
        ds,
        mesh,
        Some(click),
        "[opcua]\nlisten = \"127.0.0.1:0\"\nusers_file = \"opcua-users\"\napplication_name = \"cell-a\"\n",
    )
}

fn wait_until(what: &str, f: impl Fn() -> bool) {
    common::wait_until(what, HANG, f)
}

/// (pose valid, frames processed) over Modbus.
fn modbus_state(rt: &tokio::runtime::Runtime, addr: SocketAddr) -> (bool, u32) {
    rt.block_on(async {
        let mut ctx = tcp::connect(addr).await.unwrap();
        let d = common::read_registers(&mut ctx).await;
        (d.status_bits & (1 << 3) != 0, d.frames_processed)
    })
}

#[test]
fn an_opcua_client_browses_reads_and_commands_within_the_security_defaults() {
    let root = tempfile::tempdir().unwrap();
    let (ds, mesh, click) = common::still_gear(root.path(), 11);
    let config = config(root.path(), &ds, &mesh, click);
    let pki = config.opcua.as_ref().unwrap().pki_dir.clone();
    let daemon = common::start_daemon(config, HANG);
    let opcua = daemon.opcua.expect("[opcua] is set");
    let rt = tokio::runtime::Runtime::new().unwrap();
    wait_until("a tracked pose", || modbus_state(&rt, daemon.modbus).0);

    // Garbage and a silent connection: the server refuses them and goes on.
    {
        let mut s = std::net::TcpStream::connect(opcua).unwrap();
        let _ = s.write_all(b"GET / HTTP/1.1\r\nHost: x\r\n\r\n\x00\xff\x13\x37");
        let _silent = std::net::TcpStream::connect(opcua).unwrap();
    }

    let (_, frames_before) = modbus_state(&rt, daemon.modbus);
    let work = root.path().join("client");
    std::fs::create_dir_all(&work).unwrap();
    let out = std::process::Command::new(common::python())
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/opcua/session.py"))
        .arg(format!("opc.tcp://127.0.0.1:{}/", opcua.port()))
        .arg(&pki)
        .args([USER, PASSWORD])
        .arg(&work)
        .output()
        .expect("the venv's python (scripts/setup.sh installs asyncua)");
    assert!(
        out.status.success(),
        "session.py failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value =
        serde_json::from_slice(&out.stdout).expect("session.py prints one JSON object");
    let text = |k: &str| r[k].as_str().unwrap_or_default().to_string();

    // The security defaults.
    assert!(
        text("none_refused").contains("No matching endpoints"),
        "{r}"
    );
    assert!(
        text("untrusted_refused").contains("BadCertificateUntrusted"),
        "{r}"
    );
    assert_eq!(r["rejected_dir"].as_array().unwrap().len(), 1, "{r}");
    assert!(
        text("wrong_password_refused").contains("BadIdentityTokenRejected"),
        "{r}"
    );
    assert_eq!(text("anonymous_call"), "BadUserAccessDenied", "{r}");

    // The tree.
    let tree = r["tree"].as_object().unwrap();
    for (path, class) in [
        ("Superpose/VisionStateMachine/CurrentState", "Variable"),
        (
            "Superpose/ResultManagement/LatestResult/PositionCameraMm",
            "Variable",
        ),
        (
            "Superpose/ResultManagement/LatestResult/ResultJson",
            "Variable",
        ),
        ("Superpose/RecipeManagement/SelectRecipe", "Method"),
        ("Superpose/Faults/ErrorCode", "Variable"),
        ("Superpose/Statistics/PosesPublished", "Variable"),
        ("Superpose/Trigger/Outcome", "Variable"),
        ("Superpose/Commands/Enroll", "Method"),
        ("Superpose/Commands/Trigger", "Method"),
    ] {
        assert_eq!(
            tree.get(path).and_then(|c| c.as_str()),
            Some(class),
            "{path}"
        );
    }

    // What an anonymous client reads: the tracked pose, consistent with itself.
    let v = &r["anonymous_values"];
    let value = |p: &str| &v[p]["value"];
    assert_eq!(value("VisionStateMachine/CurrentState"), "Operational");
    assert_eq!(value("VisionStateMachine/PipelineState"), "tracking");
    assert_eq!(value("ResultManagement/LatestResult/IsValid"), true);
    assert_eq!(value("Faults/ErrorCode"), 0);
    let p = value("ResultManagement/LatestResult/PositionCameraMm")
        .as_array()
        .unwrap();
    assert_eq!(p.len(), 3);
    let z = p[2].as_f64().unwrap();
    assert!((100.0..2000.0).contains(&z), "{p:?}");
    let q = value("ResultManagement/LatestResult/OrientationCamera")
        .as_array()
        .unwrap();
    let norm: f64 = q.iter().map(|c| c.as_f64().unwrap().powi(2)).sum();
    assert!((norm - 1.0).abs() < 1e-6, "{q:?}");
    let json: serde_json::Value = serde_json::from_str(
        value("ResultManagement/LatestResult/ResultJson")
            .as_str()
            .unwrap(),
    )
    .unwrap();
    assert_eq!(json["schema"], superpose::mqtt::schema::RESULT);
    assert_eq!(json["cell"], "cell-a");
    assert_eq!(
        r["base_status"], "BadNoData",
        "no [robot]: no pose in a base"
    );

    // A subscription sees the result id advance.
    let seen: Vec<u64> = r["subscription_values"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap())
        .collect();
    assert!(seen.len() >= 2, "{seen:?}");
    assert!(seen.windows(2).all(|w| w[0] < w[1]), "{seen:?}");

    // The user's methods, answered by the worker.
    assert_eq!(r["reregister"]["result"], "ok", "{r}");
    assert_eq!(r["enroll_outside"]["result"], "rejected", "{r}");
    assert_eq!(
        r["recipe_7"]["result"], "rejected",
        "one part, no recipe 7: {r}"
    );
    assert_eq!(r["enroll_bad_argument"], "BadInvalidArgument", "{r}");
    // A trigger over OPC UA: answered once it ran, the part found (outcome 1).
    assert_eq!(r["trigger_mode"], "ok", "{r}");
    let t = &r["trigger"];
    assert_eq!(t["result"], "ok", "{r}");
    assert_eq!(
        (t["Done"].as_bool(), t["Id"].as_u64()),
        (Some(true), Some(5)),
        "{r}"
    );
    assert_eq!(t["Outcome"], 1, "{r}");
    assert!(t["Found"].as_u64().unwrap() >= 1, "{r}");
    assert_eq!(t["state"], "trigger", "{r}");
    assert_eq!(r["continuous_mode"], "ok", "{r}");
    assert_eq!(r["valid_after"], true, "{r}");
    println!(
        "opcua: re-register answered in {} s",
        r["reregister"]["seconds"]
    );

    // Tracking and the Modbus server went on.
    wait_until("frames processed after the session", || {
        let (valid, frames) = modbus_state(&rt, daemon.modbus);
        valid && frames > frames_before + 10
    });
    daemon.stop.cancel();
    daemon.thread.join().unwrap().unwrap();
}
