//! MQTT with real components: Debian's `mosquitto` broker started here on a free port, and
//! its `mosquitto_sub` as the line's subscriber. The daemon (in process, on an hw_sim scene
//! replayed at the pipeline's pace) starts with no broker at all and tracks; the broker comes
//! up and the results arrive, every one in order, none lost, with the schema; the queued
//! backlog respects `[mqtt] queue`; the broker is killed and tracking goes on; it comes back,
//! the daemon reconnects, says `online` again, and at its stop `offline`.
//!
//! No outcome depends on the machine's speed: every wait is for a condition, with a hang
//! guard; the reconnect time is printed, not asserted.

mod common;

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio_modbus::prelude::*;

const HANG: Duration = Duration::from_secs(300);
/// The daemon's `[mqtt] queue` here: small, so the bound shows.
const QUEUE: usize = 20;

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A process killed when the test ends, however it ends.
struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Debian's broker on `port` (localhost, anonymous, nothing kept on disk).
fn broker(dir: &Path, port: u16) -> Killed {
    broker_with(dir, port, None)
}

/// Debian's broker on `port`: anonymous, or only for the one `account` (user, password) in
/// a password file made by `mosquitto_passwd`.
fn broker_with(dir: &Path, port: u16, account: Option<(&str, &str)>) -> Killed {
    let conf = dir.join("mosquitto.conf");
    let access = match account {
        None => "allow_anonymous true\n".to_string(),
        Some((user, password)) => {
            let file = dir.join("passwd");
            let made = Command::new("mosquitto_passwd")
                .args(["-b", "-c"])
                .arg(&file)
                .args([user, password])
                .status()
                .expect("mosquitto_passwd (Debian's mosquitto)");
            assert!(made.success());
            format!("allow_anonymous false\npassword_file {}\n", file.display())
        }
    };
    std::fs::write(
        &conf,
        format!("listener {port} 127.0.0.1\n{access}persistence false\n"),
    )
    .unwrap();
    let child = Command::new("/usr/sbin/mosquitto")
        .arg("-c")
        .arg(&conf)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("mosquitto (scripts/setup.sh installs Debian's mosquitto)");
    let t0 = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(t0.elapsed() < HANG, "mosquitto did not listen on {port}");
        std::thread::sleep(Duration::from_millis(20));
    }
    Killed(child)
}

/// One message as `mosquitto_sub -v` prints it, and when it arrived.
#[derive(Clone, Debug)]
struct Message {
    topic: String,
    payload: String,
    at: Instant,
}

/// `mosquitto_sub` on every topic under `prefix` (QoS 1); its messages as they arrive.
fn subscriber(port: u16, prefix: &str) -> (Killed, Arc<Mutex<Vec<Message>>>) {
    subscriber_with(port, prefix, None)
}

/// [`subscriber`] with an account.
fn subscriber_with(
    port: u16,
    prefix: &str,
    account: Option<(&str, &str)>,
) -> (Killed, Arc<Mutex<Vec<Message>>>) {
    let mut cmd = Command::new("mosquitto_sub");
    if let Some((user, password)) = account {
        cmd.args(["-u", user, "-P", password]);
    }
    let mut child = cmd
        .args(["-h", "127.0.0.1", "-p", &port.to_string()])
        .args(["-t", &format!("{prefix}/#"), "-v", "-q", "1"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("mosquitto_sub (scripts/setup.sh installs Debian's mosquitto-clients)");
    let out = child.stdout.take().unwrap();
    let messages = Arc::new(Mutex::new(Vec::new()));
    let m = messages.clone();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            let (topic, payload) = line.split_once(' ').unwrap_or((&line, ""));
            m.lock().unwrap().push(Message {
                topic: topic.into(),
                payload: payload.into(),
                at: Instant::now(),
            });
        }
    });
    (Killed(child), messages)
}

fn results(messages: &Mutex<Vec<Message>>) -> Vec<(serde_json::Value, Instant)> {
    messages
        .lock()
        .unwrap()
        .iter()
        .filter(|m| m.topic.ends_with("/result"))
        .map(|m| (serde_json::from_str(&m.payload).unwrap(), m.at))
        .collect()
}

fn wait_until(what: &str, f: impl Fn() -> bool) {
    common::wait_until(what, HANG, f)
}

/// The result sequence and frames processed over Modbus.
fn modbus_counts(rt: &tokio::runtime::Runtime, addr: SocketAddr) -> (u32, u32) {
    rt.block_on(async {
        let mut ctx = tcp::connect(addr).await.unwrap();
        let d = common::read_registers(&mut ctx).await;
        (d.result_seq, d.frames_processed)
    })
}

/// The daemon's config over the still gear: the click, `[mqtt]` to `port` (prefix `line`,
/// cell `cell-a`, QoS 1, `QUEUE`), and `extra` sections added.
fn config(
    root: &Path,
    ds: &Path,
    mesh: &Path,
    click: (u32, u32),
    port: u16,
    extra: &str,
) -> superpose::config::Config {
    let mqtt = format!(
        "[mqtt]\nbroker = \"127.0.0.1:{port}\"\ntopic_prefix = \"line\"\ncell_id = \"cell-a\"\nqos = 1\nqueue = {QUEUE}\n\n{extra}"
    );
    common::still_gear_config(root, ds, mesh, Some(click), &mqtt)
}

#[test]
fn results_reach_a_real_broker_in_order_and_a_dead_broker_never_disturbs_tracking() {
    let root = tempfile::tempdir().unwrap();
    let (ds, mesh, click) = common::still_gear(root.path(), 5);
    let port = free_port();
    let config = config(root.path(), &ds, &mesh, click, port, "");
    let common::Daemon {
        modbus,
        stop,
        thread: daemon,
        ..
    } = common::start_daemon(config, HANG);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();

    // No broker: the daemon tracks all the same.
    wait_until("60 poses without a broker", || {
        modbus_counts(&rt, modbus).0 >= 60
    });

    // The broker comes up: the daemon connects; the backlog is at most the queue.
    let broker_dir = root.path().join("broker");
    std::fs::create_dir_all(&broker_dir).unwrap();
    let (mut sub, mut messages) = {
        let b = broker(&broker_dir, port);
        let (s, m) = subscriber(port, "line");
        ((b, s), m)
    };
    let up = Instant::now();
    let seq_at_up = modbus_counts(&rt, modbus).0 as u64;
    wait_until("a result published after the broker came up", || {
        results(&messages)
            .iter()
            .any(|(r, _)| r["seq"].as_u64().unwrap() > seq_at_up)
    });
    let first_live = results(&messages)
        .into_iter()
        .find(|(r, _)| r["seq"].as_u64().unwrap() > seq_at_up)
        .unwrap();
    println!(
        "broker up → first live result {:.2} s",
        first_live.1.duration_since(up).as_secs_f64()
    );
    let backlog = results(&messages)
        .iter()
        .filter(|(r, _)| r["seq"].as_u64().unwrap() <= seq_at_up)
        .count();
    assert!(backlog <= QUEUE, "{backlog} queued results > queue {QUEUE}");
    // 200 results in order, none lost, each with the schema.
    let start = first_live.0["seq"].as_u64().unwrap();
    wait_until("200 results", || {
        results(&messages)
            .iter()
            .filter(|(r, _)| r["seq"].as_u64().unwrap() >= start)
            .count()
            >= 200
    });
    let live: Vec<serde_json::Value> = results(&messages)
        .into_iter()
        .map(|(r, _)| r)
        .filter(|r| r["seq"].as_u64().unwrap() >= start)
        .collect();
    for (i, r) in live.iter().enumerate() {
        assert_eq!(
            r["seq"].as_u64().unwrap(),
            start + i as u64,
            "in order, no gap"
        );
        assert_eq!(r["schema"], superpose::mqtt::schema::RESULT);
        assert_eq!(r["cell"], "cell-a");
        assert_eq!(r["state"], "tracking");
        let z = r["pose_camera"]["z_mm"].as_f64().unwrap();
        assert!((100.0..2000.0).contains(&z), "{r}");
        let q = &r["pose_camera"];
        let norm: f64 = ["qw", "qx", "qy", "qz"]
            .iter()
            .map(|k| q[k].as_f64().unwrap().powi(2))
            .sum();
        assert!((norm - 1.0).abs() < 1e-6, "{r}");
        assert!(r["confidence"].as_f64().unwrap() > 0.0);
        assert!(r["pose_base"].is_null());
    }
    {
        let m = messages.lock().unwrap();
        let status: Vec<&str> = m
            .iter()
            .filter(|m| m.topic == "line/cell-a/status")
            .map(|m| m.payload.as_str())
            .collect();
        assert_eq!(status.first(), Some(&"online"), "{status:?}");
        let state = m
            .iter()
            .find(|m| m.topic == "line/cell-a/state")
            .expect("the state, retained or sent on connection");
        let s: serde_json::Value = serde_json::from_str(&state.payload).unwrap();
        assert_eq!(s["schema"], superpose::mqtt::schema::STATE);
        assert!(s["enrolled"].as_bool().unwrap(), "{s}");
    }

    // The broker dies: tracking goes on.
    drop(sub);
    let (seq, frames) = modbus_counts(&rt, modbus);
    wait_until("60 more poses with the broker dead", || {
        let (s, f) = modbus_counts(&rt, modbus);
        s >= seq + 60 && f >= frames + 60
    });

    // It comes back: the daemon reconnects and says online again; at its stop, offline.
    (sub, messages) = {
        let b = broker(&broker_dir, port);
        let (s, m) = subscriber(port, "line");
        ((b, s), m)
    };
    let back = Instant::now();
    let seq_back = modbus_counts(&rt, modbus).0 as u64;
    wait_until("results after the broker's restart", || {
        results(&messages)
            .iter()
            .any(|(r, _)| r["seq"].as_u64().unwrap() > seq_back)
    });
    println!(
        "broker restart → first live result {:.2} s",
        back.elapsed().as_secs_f64()
    );
    wait_until("online after the restart", || {
        messages
            .lock()
            .unwrap()
            .iter()
            .any(|m| m.topic == "line/cell-a/status" && m.payload == "online")
    });
    stop.cancel();
    daemon.join().unwrap().unwrap();
    wait_until("offline at the daemon's stop", || {
        messages
            .lock()
            .unwrap()
            .iter()
            .any(|m| m.topic == "line/cell-a/status" && m.payload == "offline")
    });
    drop(sub);
}

/// Trigger mode: the PLC's trigger (command 9) puts the part into the pose registers, and
/// that result reaches the broker with the registers' sequence and the trigger state.
#[test]
fn a_triggers_part_is_a_result_on_the_broker() {
    let root = tempfile::tempdir().unwrap();
    let (ds, mesh, click) = common::still_gear(root.path(), 6);
    let port = free_port();
    let broker_dir = root.path().join("broker");
    std::fs::create_dir_all(&broker_dir).unwrap();
    let _broker = broker(&broker_dir, port);
    let (_sub, messages) = subscriber(port, "line");
    let config = config(
        root.path(),
        &ds,
        &mesh,
        click,
        port,
        "\n[trigger]\nmode = \"trigger\"\n",
    );
    let common::Daemon {
        modbus,
        stop,
        thread: daemon,
        ..
    } = common::start_daemon(config, HANG);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let seq = rt.block_on(async {
        let mut ctx = tcp::connect(modbus).await.unwrap();
        let t0 = Instant::now();
        while ctx.read_input_registers(180, 1).await.unwrap().unwrap()[0] & 1 == 0 {
            assert!(t0.elapsed() < HANG, "trigger never ready");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        ctx.write_multiple_registers(200, &[9, 0, 0, 1, 77])
            .await
            .unwrap()
            .unwrap();
        loop {
            let t = ctx.read_input_registers(180, 7).await.unwrap().unwrap();
            if t[0] & 0b100 != 0 && t[1] == 77 {
                assert_eq!(t[2], 1, "a part found: {t:?}");
                break;
            }
            assert!(t0.elapsed() < HANG, "trigger never done: {t:?}");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        common::read_registers(&mut ctx).await.result_seq as u64
    });
    wait_until("the trigger's result on the broker", || {
        results(&messages)
            .iter()
            .any(|(r, _)| r["seq"].as_u64() == Some(seq))
    });
    let (r, _) = results(&messages)
        .into_iter()
        .find(|(r, _)| r["seq"].as_u64() == Some(seq))
        .unwrap();
    assert_eq!(r["state"], "trigger", "{r}");
    let z = r["pose_camera"]["z_mm"].as_f64().unwrap();
    assert!((100.0..2000.0).contains(&z), "{r}");
    stop.cancel();
    daemon.join().unwrap().unwrap();
}

#[test]
fn a_broker_with_accounts_takes_the_cells_and_a_wrong_password_never_disturbs_tracking() {
    use std::os::unix::fs::PermissionsExt;
    const ACCOUNT: (&str, &str) = ("cell-a", "s3cret-pass");
    let root = tempfile::tempdir().unwrap();
    let (ds, mesh, click) = common::still_gear(root.path(), 7);
    let port = free_port();
    let broker_dir = root.path().join("broker");
    std::fs::create_dir_all(&broker_dir).unwrap();
    let _broker = broker_with(&broker_dir, port, Some(ACCOUNT));
    let (_sub, messages) = subscriber_with(port, "line", Some(ACCOUNT));
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let password_file = root.path().join("mqtt-password");
    let account = "username = \"cell-a\"\npassword_file = \"mqtt-password\"\n";
    for (password, accepted) in [("wrong-pass", false), (ACCOUNT.1, true)] {
        std::fs::write(&password_file, format!("{password}\n")).unwrap();
        std::fs::set_permissions(&password_file, std::fs::Permissions::from_mode(0o600)).unwrap();
        let config = config(root.path(), &ds, &mesh, click, port, account);
        assert_eq!(
            config.mqtt.as_ref().unwrap().credentials,
            Some(("cell-a".to_string(), password.to_string()))
        );
        let common::Daemon {
            modbus,
            stop,
            thread: daemon,
            ..
        } = common::start_daemon(config, HANG);
        if accepted {
            wait_until("a result through the account", || {
                !results(&messages).is_empty()
            });
        } else {
            // Refused by the broker: tracking goes on, nothing is published.
            wait_until("60 poses with the broker refusing", || {
                modbus_counts(&rt, modbus).0 >= 60
            });
            assert!(
                results(&messages).is_empty(),
                "published with a wrong password"
            );
        }
        stop.cancel();
        daemon.join().unwrap().unwrap();
    }
}
