//! The daemon end to end: `superpose run` on an hw_sim scene (replayed frame by frame,
//! looped), poses read back over Modbus by tokio-modbus and by pymodbus and checked against
//! the ground truth, the status following the part leaving and returning, sd_notify, SIGTERM;
//! the daemon in process on hw_sim's stepped live source (every frame, and a third of them as a
//! pipeline slower than the camera would see), every processed frame's pose checked; camera
//! faults reported in the registers and recovered from without a restart; the PLC's command
//! block (re-register, enroll, forget); and `superpose enroll` with bad clicks and killed at
//! random points (the stored reference is the old or the new one, never broken).
//!
//! No outcome depends on the machine's speed: the in-process daemons run on a manual clock
//! and a source that hands out a frame when the test allows one; the subprocess replays its
//! scene paced by the pipeline (no frame dropped). Waits are for a condition, with a hang
//! guard (`HANG`) far above any step's time, never a count of results per second.

mod common;

use std::net::SocketAddr;
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::process::{Command as Process, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use hw_sim::faults::{Fault, FaultySource};
use hw_sim::gear::{GearParams, spur_gear};
use hw_sim::source::{Gate, SimSource};
use hw_sim::{CameraPreset, Scenario, Simulation};
use nalgebra::{Point3, Quaternion, UnitQuaternion, Vector3};
use superpose::bop::Scene;
use superpose::camera::{Clock, ManualClock, RgbdSource};
use superpose::geometry::PoseCo;
use superpose::plc::registers::{Decoded, WordOrder};
use tokio_modbus::prelude::*;

/// A 20-tooth gear and a rendered scene of it: (dataset, scene folder, mesh).
fn scene(root: &Path, scenario: Scenario, frames: u32, seed: u64) -> (PathBuf, PathBuf, PathBuf) {
    let p = GearParams::new(20, 0.001, 0.008, 0.005);
    let gear = spur_gear(&p).unwrap();
    let mesh = root.join("gear.obj");
    hw_sim::gear::write_obj(&gear, &p, &mesh, [0.75, 0.55, 0.2]).unwrap();
    let mut sim = Simulation::new(gear, scenario, frames, seed, CameraPreset::D435, Some(p));
    let ds = root.join("ds");
    let (dir, _) = hw_sim::writer::write_dataset(&mut sim, &ds, seed, &p.symmetries()).unwrap();
    (ds, dir, mesh)
}

fn config(root: &Path, ds: &Path, mesh: &Path, click: (u32, u32)) -> PathBuf {
    let text = format!(
        r#"
[camera]
source = "sim"
dataset = "{ds}"
scene = 1
realtime = false
loop = true
stale_ms = 500

[object]
mesh = "{mesh}"
units = "mm"
symmetry = "auto"

[enroll]
point = [{x}, {y}]

[modbus]
listen = "127.0.0.1:5020"
write_allow = ["127.0.0.1"]

[robot]
convention = "ur_rotvec"
camera_position_mm = [400.0, -250.0, 900.0]
camera_rotation = [3.0, 0.2, 0.0]

[[pick]]
position_mm = [0.0, 0.0, 4.0]
rotation = [0.0, 0.0, 0.0]
approach_mm = 50.0

[state]
dir = "{state}"
"#,
        ds = ds.display(),
        mesh = mesh.display(),
        x = click.0,
        y = click.1,
        state = root.join("state").display()
    );
    let p = root.join("superpose.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// The click an operator would make: the most interior pixel of the first visible mask.
fn click_of(scene_dir: &Path) -> (u32, u32) {
    let s = Scene::open(scene_dir).unwrap();
    let im = s.image_ids()[0];
    let (gi, _) = s.gt_of(im, 1).expect("visible in the first frame");
    s.read_mask_visib(im, gi)
        .unwrap()
        .most_interior_point()
        .unwrap()
}

fn pose_of(d: &Decoded) -> PoseCo {
    let q = d.quaternion_wxyz.map(|v| v as f64);
    PoseCo::from_parts(
        UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3])),
        Vector3::from(d.xyz_mm.map(|v| v as f64)) / 1000.0,
    )
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
}

async fn connect(addr: SocketAddr) -> tokio_modbus::client::Context {
    let t0 = Instant::now();
    loop {
        match tcp::connect(addr).await {
            Ok(c) => return c,
            Err(e) if t0.elapsed() < HANG => {
                let _ = e;
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            Err(e) => panic!("daemon did not listen on {addr}: {e}"),
        }
    }
}

/// How long a wait for a condition may take before the test calls the daemon hung: far above
/// any step's time on the slowest machine of this kind; no assertion is about speed.
const HANG: Duration = Duration::from_secs(180);

async fn read(ctx: &mut tokio_modbus::client::Context) -> Decoded {
    let r = ctx.read_holding_registers(0, 39).await.unwrap().unwrap();
    let m = ctx.read_input_registers(100, 16).await.unwrap().unwrap();
    Decoded::from_registers(&r, &m, WordOrder::Big).unwrap()
}

/// Kills the daemon when a failed assertion unwinds the test.
struct KillOnDrop(Option<std::process::Child>);

impl KillOnDrop {
    fn disarm(mut self) -> std::process::Child {
        self.0.take().expect("armed")
    }
}

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        if let Some(c) = &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

const POSE_BIT: u16 = 1 << 3;
const LOST_BIT: u16 = 1 << 5;

#[test]
fn daemon_on_the_simulated_camera_serves_true_poses_and_stops_on_sigterm() {
    let root = tempfile::tempdir().unwrap();
    // 90 frames looped at 30 fps: the part is gone for the middle second of every three.
    let (ds, scene_dir, mesh) = scene(root.path(), Scenario::OutOfView, 90, 4);
    let cfg = config(root.path(), &ds, &mesh, click_of(&scene_dir));
    let gt = Scene::open(&scene_dir).unwrap();
    let ids = gt.image_ids();
    let part = superpose::mesh::load(&mesh, superpose::mesh::Units::Millimetres).unwrap();
    let points: Vec<Point3<f32>> = part
        .sample_surface(2000, 1)
        .iter()
        .map(|s| s.position)
        .collect();
    let d = part.diameter();

    let notify_path = root.path().join("notify.sock");
    let notify = UnixDatagram::bind(&notify_path).unwrap();
    // Drained like systemd does; the messages are checked at the end.
    notify
        .set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let done = Arc::new(AtomicBool::new(false));
    let listening = done.clone();
    let messages = std::thread::spawn(move || {
        let mut all = String::new();
        let mut buf = [0u8; 4096];
        while !listening.load(Ordering::SeqCst) {
            if let Ok(n) = notify.recv(&mut buf) {
                all.push_str(&String::from_utf8_lossy(&buf[..n]));
            }
        }
        all
    });
    let port = free_port();
    // The daemon's log, shown when an assertion fails.
    let log_path = root.path().join("daemon.log");
    let log = || std::fs::read_to_string(&log_path).unwrap_or_default();
    let addr: SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();
    let child = Process::new(env!("CARGO_BIN_EXE_superpose"))
        .args(["run", "--config"])
        .arg(&cfg)
        .args(["--listen", &addr.to_string()])
        .env("NOTIFY_SOCKET", &notify_path)
        .env("WATCHDOG_USEC", "2000000")
        .env("RUST_LOG", "info,superpose::pipeline=debug")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log_path).unwrap())
        .spawn()
        .unwrap();
    let guard = KillOnDrop(Some(child));

    let mut checked = 0;
    let mut worst_adds: f64 = 0.0;
    let mut saw_lost = false;
    let mut valid_after_lost = false;
    let mut heartbeats = Vec::new();
    let mut last_seq = 0;
    // The scene is replayed paced by the pipeline: every frame is processed, in order, however
    // fast the machine is. Read until everything was seen: two passes of the scene, the part
    // lost and found again, 40 checked poses, heartbeats.
    rt().block_on(async {
        let mut ctx = connect(addr).await;
        let t0 = Instant::now();
        loop {
            let r = read(&mut ctx).await;
            heartbeats.push(r.heartbeat);
            let beats = r.heartbeat.wrapping_sub(heartbeats[0]);
            if checked >= 40 && valid_after_lost && beats >= 3 && r.frames_processed >= 180 {
                assert_eq!(r.frames_dropped, 0, "a paced replay drops no frame: {r:?}");
                break;
            }
            assert!(
                t0.elapsed() < HANG,
                "hung: {checked} poses checked, lost seen {saw_lost}, found again \
                 {valid_after_lost}, {beats} heartbeats, last {r:?}\n{}",
                log()
            );
            assert!(r.result_seq >= last_seq, "result sequence went back");
            last_seq = r.result_seq;
            if r.status_bits & POSE_BIT != 0 {
                let im = ids[(r.frame_seq as usize) % ids.len()];
                let (_, truth) = gt.gt_of(im, 1).unwrap_or_else(|| {
                    panic!(
                        "valid pose for frame {} (image {im}) where the part is absent",
                        r.frame_seq
                    )
                });
                let e = superpose::eval::metrics::adds(&points, &pose_of(&r), &truth);
                worst_adds = worst_adds.max(e);
                checked += 1;
                valid_after_lost |= saw_lost;
                if r.result_seq as u16 == r.result_seq_low {
                    assert!(r.blocks_agree(), "{r:?}");
                }
            } else if r.status_bits & LOST_BIT != 0 || r.state == 5 || r.state == 6 {
                saw_lost = true;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    });
    assert!(
        worst_adds < 0.1 * d,
        "worst ADD-S {:.2} mm over {checked} reads (0.1 d = {:.2} mm)",
        worst_adds * 1e3,
        0.1 * d * 1e3
    );
    assert!(
        saw_lost,
        "the part left the view but the state never said lost"
    );
    assert!(valid_after_lost, "no valid pose after the part came back");

    // A real external client: the integrators' pymodbus example decodes the same map.
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/pymodbus_client.py");
    let py = common::python();
    let out = Process::new(&py)
        .args([script, "--port", &port.to_string()])
        .output()
        .unwrap_or_else(|e| panic!("{}: {e} (run scripts/setup.sh)", py.display()));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["status"].as_u64().unwrap() & 8 != 0, "{v}\n{}", log());
    let num = |a: &serde_json::Value| -> Vec<f64> {
        a.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let (t, q) = (num(&v["xyz_mm"]), num(&v["quaternion_wxyz"]));
    let pose = PoseCo::from_parts(
        UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3])),
        Vector3::new(t[0], t[1], t[2]) / 1000.0,
    );
    let im = ids[(v["frame"].as_u64().unwrap() as usize) % ids.len()];
    let (_, truth) = gt.gt_of(im, 1).unwrap();
    let e = superpose::eval::metrics::adds(&points, &pose, &truth);
    assert!(e < 0.1 * d, "pymodbus pose ADD-S {:.2} mm", e * 1e3);
    // The robot block: the same pose in the base frame of `[robot]` (the camera 0.9 m up,
    // looking down, tilted), its rotation as a UR rotation vector.
    assert_eq!(v["robot"]["convention"].as_u64(), Some(4), "ur_rotvec");
    assert_eq!(v["robot"]["seq"], v["seq"], "the same result: {v}");
    let camera_in_base = superpose::geometry::PoseBc::from_parts(
        UnitQuaternion::from_scaled_axis(Vector3::new(3.0, 0.2, 0.0)),
        Vector3::new(0.4, -0.25, 0.9),
    );
    let want = camera_in_base * pose;
    let (bt, rv) = (num(&v["robot"]["xyz_mm"]), num(&v["robot"]["rotation"]));
    let got = superpose::geometry::PoseBo::from_parts(
        UnitQuaternion::from_scaled_axis(Vector3::new(rv[0], rv[1], rv[2])),
        Vector3::new(bt[0], bt[1], bt[2]) / 1000.0,
    );
    assert!(
        got.translation_distance_to(&want) < 1e-5 && got.rotation_angle_to(&want) < 1e-4,
        "robot block {got:?}, expected {want:?}"
    );
    // The pick of the same result: the grasp 4 mm along the gear's axis (either face: the
    // plain gear's flip is a symmetry), the approach 50 mm back along the tool axis.
    assert_eq!(v["pick"]["seq"], v["seq"], "{v}");
    assert_eq!(v["pick"]["point"].as_u64(), Some(1), "{v}");
    let (pick, approach) = (num(&v["pick"]["xyz_mm"]), num(&v["pick"]["approach_mm"]));
    let pick = Vector3::new(pick[0], pick[1], pick[2]) / 1000.0;
    let approach = Vector3::new(approach[0], approach[1], approach[2]) / 1000.0;
    let axis = want.rotation() * Vector3::z();
    let offset = pick - want.translation();
    assert!(
        (offset.norm() - 0.004).abs() < 1e-5 && offset.normalize().dot(&axis).abs() > 0.9999,
        "pick {pick} vs the part at {}",
        want.translation()
    );
    assert!(
        ((approach - pick).norm() - 0.05).abs() < 1e-5,
        "approach {approach}"
    );

    // systemd saw READY, a status line and watchdog pings.
    done.store(true, Ordering::SeqCst);
    let messages = messages.join().unwrap();
    assert!(messages.contains("READY=1"), "{messages}");
    assert!(messages.contains("STATUS=tracking"), "{messages}");
    assert!(messages.contains("0 frames dropped"), "{messages}");
    assert!(messages.contains("WATCHDOG=1"), "{messages}");

    // SIGTERM: a clean stop within 5 s (the daemon leaves a busy thread after 1.2 s), exit 0.
    let t0 = Instant::now();
    let mut child = guard.disarm();
    let killed = Process::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "still running 5 s after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(status.code(), Some(0), "{}", log());
    // The click enrolled the part and stored the reference.
    assert!(root.path().join("state/reference.json").is_file());
}

/// A 20-tooth gear (its mesh written under `root`) and a maker of simulations of it.
fn gear_sim(
    root: &Path,
    scenario: Scenario,
    frames: u32,
    seed: u64,
) -> (
    PathBuf,
    superpose::mesh::Mesh,
    impl Fn() -> Simulation + use<>,
) {
    let p = GearParams::new(20, 0.001, 0.008, 0.005);
    let gear = spur_gear(&p).unwrap();
    let mesh = root.join("gear.obj");
    hw_sim::gear::write_obj(&gear, &p, &mesh, [0.75, 0.55, 0.2]).unwrap();
    let part = gear.clone();
    let make = move || {
        Simulation::new(
            gear.clone(),
            scenario,
            frames,
            seed,
            CameraPreset::D435,
            Some(p),
        )
    };
    (mesh, part, make)
}

/// A config for an in-process daemon that is handed its camera: the camera section is not
/// used; the click is the most interior pixel of the part in frame `first` of `sim`.
fn handed_camera_config(
    root: &Path,
    mesh: &Path,
    sim: &mut Simulation,
    first: u32,
) -> superpose::config::Config {
    let f = sim.frame(first);
    let part = f.instances.iter().find(|i| i.obj_id == 1).unwrap();
    let (cx, cy) = part.mask_visib.most_interior_point().unwrap();
    let cfg = root.join("sim.toml");
    std::fs::write(
        &cfg,
        format!(
            "[camera]\nsource = \"v4l2\"\ndevice = \"unused\"\ndepth_device = \"unused\"\nintrinsics = [600.0, 600.0, 320.0, 240.0]\nstale_ms = 500\n\n[object]\nmesh = \"{}\"\nunits = \"mm\"\nsymmetry = \"auto\"\n\n[enroll]\npoint = [{cx}, {cy}]\n\n[modbus]\nwrite_allow = [\"127.0.0.1\"]\n\n[state]\ndir = \"{}\"\n",
            mesh.display(),
            root.join("state").display()
        ),
    )
    .unwrap();
    superpose::config::load(&cfg).unwrap()
}

/// ADD-S of the pose the registers hold against the simulator's ground truth of its frame.
fn adds_of(r: &Decoded, truth: &mut Simulation, points: &[Point3<f32>]) -> f64 {
    let f = truth.frame(r.frame_seq);
    let gt = f.instances.iter().find(|i| i.obj_id == 1).unwrap().pose;
    superpose::eval::metrics::adds(points, &pose_of(r), &gt)
}

fn surface_points(part: &superpose::mesh::Mesh) -> Vec<Point3<f32>> {
    part.sample_surface(2000, 1)
        .iter()
        .map(|s| s.position)
        .collect()
}

/// Lets the stepped camera hand out one frame and returns the registers once the pipeline has
/// processed it.
async fn step(ctx: &mut tokio_modbus::client::Context, gate: &Gate) -> Decoded {
    let before = read(ctx).await.frames_processed;
    gate.allow(1);
    wait_for(ctx, "the frame to be processed", |r| {
        r.frames_processed > before
    })
    .await
}

#[test]
fn camera_faults_reach_the_registers_and_the_daemon_recovers_without_a_restart() {
    let root = tempfile::tempdir().unwrap();
    let (mesh, part, make) = gear_sim(root.path(), Scenario::Static, 30, 8);
    let config = handed_camera_config(root.path(), &mesh, &mut make(), 0);
    let points = surface_points(&part);
    let d = part.diameter();
    let mut truth = make();
    // Time moves only with the frames and when the test says: a stall is the test moving the
    // clock on without a frame, so what the registers show does not depend on the machine.
    let clock = Arc::new(ManualClock::new());
    let gate = Gate::new();
    // The first camera has corrupt frames after 30 frames, changes to half resolution after
    // 45 and is unplugged after 60; it comes back (at half resolution, as a reconfigured
    // device would) once the test plugs it in.
    let plugged = Arc::new(AtomicBool::new(false));
    let (c, g, p) = (clock.clone(), gate.clone(), plugged.clone());
    let mut opens = 0;
    let factory: superpose::daemon::capture::SourceFactory = Box::new(move || {
        opens += 1;
        let faults = if opens == 1 {
            vec![
                Fault::Corrupt { at: 30, count: 6 },
                Fault::HalfResolution { at: 45 },
                Fault::Disconnect { at: 60 },
            ]
        } else if p.load(Ordering::SeqCst) {
            vec![Fault::HalfResolution { at: 0 }]
        } else {
            return Err(superpose::camera::CameraError::Closed {
                source_name: "hw_sim faulty camera".into(),
                reason: "no such device (simulated)".into(),
            });
        };
        let sim = SimSource::stepped(make(), c.clone(), g.clone(), 1);
        Ok(Box::new(FaultySource::new(sim, faults, c.clone())) as Box<dyn RgbdSource>)
    });
    let (addr, stop, daemon) = start_in_process(config, Some(factory), Some(clock.clone()));
    rt().block_on(async {
        let mut ctx = connect(addr).await;
        let mut valid = 0;
        for _ in 0..30 {
            let r = step(&mut ctx, &gate).await;
            assert_eq!(r.error_code, 0, "{r:?}");
            if r.status_bits & POSE_BIT != 0 {
                assert!(adds_of(&r, &mut truth, &points) < 0.1 * d);
                valid += 1;
            }
        }
        assert!(valid >= 29, "{valid} of 30 frames with a pose");

        // Six corrupt frames, then a good one: error 3 shown with it, the six counted as
        // dropped, the pose still valid.
        gate.allow(6);
        let r = step(&mut ctx, &gate).await;
        assert_eq!(r.error_code, 3, "corrupt frames: {r:?}");
        assert_eq!(r.frames_dropped, 6, "{r:?}");
        assert_ne!(r.status_bits & POSE_BIT, 0, "{r:?}");

        // A stall: no frame for 1 s of the clock (stale after 0.5 s).
        clock.advance(Duration::from_secs(1));
        let r = wait_for(&mut ctx, "camera stale", |r| r.error_code == 2).await;
        assert_eq!(r.state, 7, "stale camera: state fault: {r:?}");
        assert_eq!(
            r.status_bits & (POSE_BIT | 1),
            0,
            "stale but pose valid: {r:?}"
        );
        // Frames again: the pose comes back within a few frames.
        let mut back = None;
        for k in 0..10 {
            let r = step(&mut ctx, &gate).await;
            if r.status_bits & POSE_BIT != 0 {
                assert!(adds_of(&r, &mut truth, &points) < 0.1 * d);
                back = Some(k);
                break;
            }
        }
        assert!(back.is_some(), "no valid pose after the stall");
        // Half resolution from the 46th frame: error 4 with it, then the part registered
        // afresh at the new size.
        let mut codes = std::collections::BTreeSet::new();
        while read(&mut ctx).await.frames_processed < 60 {
            let r = step(&mut ctx, &gate).await;
            codes.insert(r.error_code);
            if r.frames_processed > 46 && r.status_bits & POSE_BIT != 0 {
                let e = adds_of(&r, &mut truth, &points);
                assert!(e < 0.1 * d, "half resolution ADD-S {:.2} mm", e * 1e3);
            }
        }
        assert!(
            codes.contains(&4),
            "resolution change never shown: {codes:?}"
        );

        // Unplugged after 60 good frames: error 1 once the clock has moved on.
        clock.advance(Duration::from_secs(1));
        let r = wait_for(&mut ctx, "camera open error", |r| {
            r.error_code == 1 && r.state == 7
        })
        .await;
        assert_eq!(r.status_bits & (POSE_BIT | 1), 0, "{r:?}");
        plugged.store(true, Ordering::SeqCst);

        // Back: its first frame shows the reconnection (error 1, held 2 s of the clock), the
        // pose valid again within a few frames and for the rest.
        let r = step(&mut ctx, &gate).await;
        assert_eq!(r.error_code, 1, "reconnected: {r:?}");
        let mut valid = 0;
        for _ in 0..30 {
            let r = step(&mut ctx, &gate).await;
            if r.status_bits & POSE_BIT != 0 {
                let e = adds_of(&r, &mut truth, &points);
                assert!(e < 0.1 * d, "after reconnecting: ADD-S {:.2} mm", e * 1e3);
                valid += 1;
            }
        }
        assert!(
            valid >= 25,
            "{valid} of 30 frames with a pose after reconnecting"
        );
    });
    stop.cancel();
    daemon.join().unwrap().unwrap();
}

/// Runs the daemon in this process on `source` (the config's camera when `None`) and `clock`
/// (the system's when `None`); returns its Modbus address, the stop token and the thread.
fn start_in_process(
    config: superpose::config::Config,
    source: Option<superpose::daemon::capture::SourceFactory>,
    clock: Option<Arc<ManualClock>>,
) -> (
    SocketAddr,
    tokio_util::sync::CancellationToken,
    std::thread::JoinHandle<Result<(), superpose::daemon::DaemonError>>,
) {
    let stop = tokio_util::sync::CancellationToken::new();
    let (tx, rx) = std::sync::mpsc::channel();
    let opts = superpose::daemon::RunOptions {
        listen: Some("127.0.0.1:0".parse().unwrap()),
        source,
        stop: Some(stop.clone()),
        bound: Some(tx),
        clock: clock.map(|c| c as Arc<dyn Clock>),
        ..Default::default()
    };
    let t = std::thread::spawn(move || superpose::daemon::run(&config, opts));
    (rx.recv_timeout(HANG).unwrap(), stop, t)
}

/// An in-process daemon on `make`'s simulation as a stepped camera (one frame per
/// `Gate::allow`) on a manual clock: the address, the stop token, the thread and the gate.
fn start_stepped(
    config: superpose::config::Config,
    make: impl Fn() -> Simulation + Send + 'static,
) -> (
    SocketAddr,
    tokio_util::sync::CancellationToken,
    std::thread::JoinHandle<Result<(), superpose::daemon::DaemonError>>,
    Gate,
) {
    let clock = Arc::new(ManualClock::new());
    let gate = Gate::new();
    let (c, g) = (clock.clone(), gate.clone());
    let factory: superpose::daemon::capture::SourceFactory = Box::new(move || {
        Ok(Box::new(SimSource::stepped(make(), c.clone(), g.clone(), 1)) as Box<dyn RgbdSource>)
    });
    let (addr, stop, daemon) = start_in_process(config, Some(factory), Some(clock));
    (addr, stop, daemon, gate)
}

/// The bins' 20-tooth gear (module 2 mm, 44 mm across), written as `root/gear.obj`.
fn bin_gear(root: &Path) -> (GearParams, superpose::mesh::Mesh, PathBuf) {
    let p = GearParams::new(20, 0.002, 0.008, 0.008);
    let gear = spur_gear(&p).unwrap();
    let mesh = root.join("gear.obj");
    hw_sim::gear::write_obj(&gear, &p, &mesh, [0.75, 0.55, 0.2]).unwrap();
    (p, gear, mesh)
}

async fn command(ctx: &mut tokio_modbus::client::Context, code: u16, x: u16, y: u16) -> u16 {
    let seq = ctx.read_holding_registers(203, 1).await.unwrap().unwrap()[0].wrapping_add(1);
    ctx.write_multiple_registers(200, &[code, x, y])
        .await
        .unwrap()
        .unwrap();
    ctx.write_single_register(203, seq).await.unwrap().unwrap();
    let t0 = Instant::now();
    while t0.elapsed() < HANG {
        let r = ctx.read_holding_registers(210, 2).await.unwrap().unwrap();
        if r[0] == seq && r[1] != 1 {
            return r[1];
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    panic!("command {code} not acknowledged: the daemon hangs");
}

async fn wait_for(
    ctx: &mut tokio_modbus::client::Context,
    what: &str,
    f: impl Fn(&Decoded) -> bool,
) -> Decoded {
    let t0 = Instant::now();
    loop {
        let r = read(ctx).await;
        if f(&r) {
            return r;
        }
        assert!(t0.elapsed() < HANG, "hung waiting for {what}: {r:?}");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}

/// A manual clock moved on with the machine's time, 20 ms at a time, except while paused.
struct Ticker {
    paused: Arc<AtomicBool>,
    done: Arc<AtomicBool>,
}

impl Ticker {
    fn start(clock: Arc<ManualClock>) -> Ticker {
        let (paused, done) = (
            Arc::new(AtomicBool::new(false)),
            Arc::new(AtomicBool::new(false)),
        );
        let (p, d) = (paused.clone(), done.clone());
        std::thread::spawn(move || {
            while !d.load(Ordering::SeqCst) {
                std::thread::sleep(Duration::from_millis(20));
                if !p.load(Ordering::SeqCst) {
                    clock.advance(Duration::from_millis(20));
                }
            }
        });
        Ticker { paused, done }
    }

    fn pause(&self, paused: bool) {
        self.paused.store(paused, Ordering::SeqCst);
    }
}

impl Drop for Ticker {
    fn drop(&mut self) {
        self.done.store(true, Ordering::SeqCst);
    }
}

#[test]
fn plc_commands_re_register_enroll_and_forget() {
    const ENROLLED_BIT: u16 = 1 << 2;
    let root = tempfile::tempdir().unwrap();
    let (ds, scene_dir, mesh) = scene(root.path(), Scenario::Static, 30, 9);
    let click = click_of(&scene_dir);
    let config = superpose::config::load(&config(root.path(), &ds, &mesh, click)).unwrap();
    // The daemon's clock keeps time with the machine's (the simulated PLC checks its
    // heartbeat, the click's retry time is waited out) but stands still from the failed
    // enrollment's command to the read of its error, which it holds `FAULT_HOLD` (2 s of
    // that clock): on a loaded machine the read may come later than that.
    let clock = Arc::new(ManualClock::new());
    let ticker = Ticker::start(clock.clone());
    let (addr, stop, daemon) = start_in_process(config, None, Some(clock));
    let (cx, cy) = (click.0 as u16, click.1 as u16);
    rt().block_on(async {
        let mut ctx = connect(addr).await;
        wait_for(&mut ctx, "first pose", |r| r.status_bits & POSE_BIT != 0).await;
        // The simulated PLC's round trip: re-register now.
        let opts = hw_sim::plc::PlcOptions {
            addr,
            hz: 20.0,
            // Long enough for heartbeats even when a registration holds the worker a while.
            seconds: 3.0,
            word_order: WordOrder::Big,
            command: Some((1, 0, 0)),
        };
        let mut log = Vec::new();
        let report = hw_sim::plc::run(&opts, &mut log).await.unwrap();
        let log = String::from_utf8(log).unwrap();
        assert!(report.ok(true), "{log}");
        assert_eq!(report.command.map(|c| c.1), Some(0), "{log}");
        wait_for(&mut ctx, "pose after re-register", |r| {
            r.status_bits & POSE_BIT != 0
        })
        .await;
        // Outside the image: rejected; on the background: failed, and the old reference stays.
        assert_eq!(command(&mut ctx, 2, 5000, 5000).await, 2);
        ticker.pause(true);
        assert_eq!(command(&mut ctx, 2, 3, 3).await, 3);
        let r = read(&mut ctx).await;
        ticker.pause(false);
        assert_eq!(r.error_code, 21, "enrollment failed: {r:?}");
        assert!(r.status_bits & ENROLLED_BIT != 0);
        wait_for(&mut ctx, "still tracking", |r| {
            r.status_bits & POSE_BIT != 0
        })
        .await;
        // An unknown command code: rejected.
        assert_eq!(command(&mut ctx, 9, 0, 0).await, 2);
        // Forget: waiting for enrollment, and it stays so (the config's click is not reused).
        assert_eq!(command(&mut ctx, 3, 0, 0).await, 0);
        wait_for(&mut ctx, "waiting for enrollment", |r| {
            r.state == 1 && r.status_bits & (POSE_BIT | ENROLLED_BIT) == 0 && r.error_code == 20
        })
        .await;
        // Over a second (the click's retry time) and some frames later, still waiting.
        let seen = read(&mut ctx).await.frames_processed;
        tokio::time::sleep(Duration::from_millis(1500)).await;
        let r = wait_for(&mut ctx, "frames after forget", |r| {
            r.frames_processed >= seen + 5
        })
        .await;
        assert_eq!(r.state, 1, "{r:?}");
        assert!(!root.path().join("state/reference.json").exists());
        // Enroll at the click: tracking again, the reference stored.
        assert_eq!(command(&mut ctx, 2, cx, cy).await, 0);
        wait_for(&mut ctx, "tracking after enrollment", |r| {
            r.state == 4 && r.status_bits & (POSE_BIT | ENROLLED_BIT) == POSE_BIT | ENROLLED_BIT
        })
        .await;
        assert!(root.path().join("state/reference.json").is_file());
    });
    stop.cancel();
    daemon.join().unwrap().unwrap();
}

#[test]
fn enroll_refuses_bad_clicks_and_a_killed_enroll_never_breaks_the_stored_reference() {
    let root = tempfile::tempdir().unwrap();
    let (ds, scene_dir, mesh) = scene(root.path(), Scenario::Static, 5, 12);
    let click = click_of(&scene_dir);
    let cfg = config(root.path(), &ds, &mesh, click);
    let enroll = |point: &str| {
        let mut c = Process::new(env!("CARGO_BIN_EXE_superpose"));
        c.args(["enroll", "--config"])
            .arg(&cfg)
            .args(["--point", point])
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        c
    };
    let out = enroll("5000,10").output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("outside"));
    let out = enroll("3,3").output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(
        err.contains("not on a part") || err.contains("no pose"),
        "{err}"
    );
    let store = superpose::state::ReferenceStore::new(root.path().join("state"));
    assert!(store.load().is_err(), "a failed click stores nothing");

    let good = format!("{},{}", click.0, click.1);
    let t0 = Instant::now();
    let out = enroll(&good).output().unwrap();
    let full = t0.elapsed();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let manifest = root.path().join("state/reference.json");
    let mut seen = std::collections::BTreeSet::new();
    seen.insert(std::fs::read(&manifest).unwrap());
    // Power cuts: SIGKILL at points spread over the second half of an enroll run (where the
    // reference is written). Each time the store holds the old or a new complete reference.
    let mut rng = superpose::rng::Rng::new(77);
    for _ in 0..12 {
        let mut child = enroll(&good).spawn().unwrap();
        let at = full.mul_f64(0.5 + 0.6 * rng.uniform());
        std::thread::sleep(at);
        let _ = child.kill();
        let _ = child.wait();
        let r = store
            .load()
            .unwrap_or_else(|e| panic!("killed after {at:?}: the stored reference is broken: {e}"));
        assert!(r.pose().is_some() && r.mask().count() > 100);
        seen.insert(std::fs::read(&manifest).unwrap());
    }
    eprintln!(
        "{} distinct references seen over 12 kills (enroll takes {full:?})",
        seen.len()
    );
}

#[test]
fn a_missing_v4l2_camera_is_a_fault_in_the_registers_not_a_dead_daemon() {
    let root = tempfile::tempdir().unwrap();
    let mesh = root.path().join("gear.obj");
    let p = GearParams::new(20, 0.001, 0.008, 0.005);
    hw_sim::gear::write_obj(&spur_gear(&p).unwrap(), &p, &mesh, [0.7, 0.5, 0.2]).unwrap();
    let cfg = root.path().join("v4l2.toml");
    std::fs::write(
        &cfg,
        format!(
            r#"
[camera]
source = "v4l2"
device = "{0}/video-colour"
depth_device = "{0}/video-depth"
intrinsics = [615.0, 615.0, 320.0, 240.0]

[object]
mesh = "{1}"

[state]
dir = "{0}/state"
"#,
            root.path().display(),
            mesh.display()
        ),
    )
    .unwrap();
    let config = superpose::config::load(&cfg).unwrap();
    let (addr, stop, daemon) = start_in_process(config, None, None);
    rt().block_on(async {
        let mut ctx = connect(addr).await;
        let r = wait_for(&mut ctx, "camera open error", |r| r.error_code == 1).await;
        assert_eq!(r.state, 7, "fault");
        assert_eq!(r.status_bits & 1, 0, "camera not ok");
        assert_eq!(r.status_bits & POSE_BIT, 0);
        // Still alive: the heartbeat advances while the camera is retried.
        let hb = r.heartbeat;
        wait_for(&mut ctx, "heartbeat", |r| r.heartbeat != hb).await;
    });
    stop.cancel();
    daemon.join().unwrap().unwrap();
}

/// Runs the in-process daemon on a stepped simulator that hands out every `every`th camera
/// frame — `every = 3` is a pipeline at a third of the camera's rate, the two frames in
/// between dropped — and checks the pose of every processed frame against the simulator's
/// twin. Returns (frames processed, frames with a valid pose).
fn stepped_run(scenario: Scenario, frames: u32, seed: u64, every: u32) -> (u32, u32) {
    let root = tempfile::tempdir().unwrap();
    let (mesh, part, make) = gear_sim(root.path(), scenario, frames, seed);
    let config = handed_camera_config(root.path(), &mesh, &mut make(), every - 1);
    let points = surface_points(&part);
    let d = part.diameter();
    let mut truth = make();
    let clock = Arc::new(ManualClock::new());
    let gate = Gate::new();
    let mut once = Some(SimSource::stepped(
        make(),
        clock.clone(),
        gate.clone(),
        every,
    ));
    let factory: superpose::daemon::capture::SourceFactory = Box::new(move || {
        once.take()
            .map(|s| Box::new(s) as Box<dyn RgbdSource>)
            .ok_or_else(|| superpose::camera::CameraError::Closed {
                source_name: "hw_sim".into(),
                reason: "opened once".into(),
            })
    });
    let (addr, stop, daemon) = start_in_process(config, Some(factory), Some(clock));
    let steps = frames / every;
    let mut valid = 0;
    rt().block_on(async {
        let mut ctx = connect(addr).await;
        for k in 0..steps {
            let r = step(&mut ctx, &gate).await;
            assert_eq!(r.frames_processed, k + 1);
            assert_eq!(r.frames_dropped, (every - 1) * k, "{r:?}");
            if r.status_bits & POSE_BIT != 0 {
                assert_eq!(r.frame_seq, k * every + every - 1, "the pose of this frame");
                let e = adds_of(&r, &mut truth, &points);
                assert!(
                    e < 0.1 * d,
                    "{scenario} every {every}: frame {}: ADD-S {:.2} mm (0.1 d = {:.2} mm)",
                    r.frame_seq,
                    e * 1e3,
                    0.1 * d * 1e3
                );
                valid += 1;
            }
        }
    });
    stop.cancel();
    daemon.join().unwrap().unwrap();
    eprintln!("{scenario}, every {every}. frame: {valid} of {steps} processed frames with a pose");
    (steps, valid)
}

#[test]
fn daemon_on_the_live_hw_sim_source_tracks_the_true_pose() {
    let (steps, valid) = stepped_run(Scenario::Slow, 60, 6, 1);
    assert_eq!(valid, steps, "a pose for every frame");
}

#[test]
fn a_pipeline_at_a_third_of_the_camera_rate_keeps_publishing_true_poses() {
    // Every published pose is checked against the truth in `stepped_run`. Measured: slow,
    // a pose for each of the 30 frames seen; fast (peaks ≥ 1 m/s and ≥ 180°/s, so ≥ 10 cm and
    // ≥ 18° between two frames seen), 26 of 30: the verification refuses a tracked pose with
    // no segment to agree with (before it, one such pose was published 108 mm off).
    for (scenario, seed, least) in [(Scenario::Slow, 6, 30), (Scenario::Fast, 7, 24)] {
        let (steps, valid) = stepped_run(scenario, 90, seed, 3);
        assert!(
            valid >= least,
            "{scenario}: {valid} of {steps} frames seen with a pose"
        );
    }
}

/// A small tmpfs mounted over `dir` for the test's life (the state-fault test needs root, as
/// CI and the set-up script run; it fails, not skips, without it).
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(dir: &Path, size: &str) -> Tmpfs {
        std::fs::create_dir_all(dir).unwrap();
        // Needs root (as CI and the set-up script run): the test fails, not skips, without.
        let options = format!("size={size},mode=0755");
        common::run_ok(
            Process::new("mount")
                .args(["-t", "tmpfs", "-o", &options, "tmpfs"])
                .arg(dir),
        );
        Tmpfs(dir.to_path_buf())
    }

    fn remount(&self, mode: &str) {
        common::run_ok(
            Process::new("mount")
                .args(["-o", &format!("remount,{mode}")])
                .arg(&self.0),
        );
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Process::new("umount").arg("-l").arg(&self.0).status();
    }
}

/// A state-directory fault and how to undo it.
#[derive(Clone, Copy, Debug)]
enum StateFault {
    Full,
    ReadOnly,
    ManifestIsADirectory,
}

#[test]
fn state_directory_faults_fail_the_enrollment_and_keep_the_previous_reference() {
    const ENROLLED_BIT: u16 = 1 << 2;
    let root = tempfile::tempdir().unwrap();
    // Readable by the unprivileged user of the permission case.
    std::fs::set_permissions(
        root.path(),
        std::os::unix::fs::PermissionsExt::from_mode(0o755),
    )
    .unwrap();
    let (ds, scene_dir, mesh) = scene(root.path(), Scenario::Static, 10, 14);
    let click = click_of(&scene_dir);
    let cfg = config(root.path(), &ds, &mesh, click);
    let state = root.path().join("state");
    let tmpfs = Tmpfs::mount(&state, "2m");
    let manifest = state.join("reference.json");
    let store = superpose::state::ReferenceStore::new(&state);
    let folders = || {
        std::fs::read_dir(&state)
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with("reference-"))
            .count()
    };
    // `superpose enroll` on the same config: exit 1 and one line naming the state path.
    let enroll_cli = |user: Option<&str>| {
        let bin = env!("CARGO_BIN_EXE_superpose");
        let mut c = match user {
            Some(uid) => {
                let mut c = Process::new("setpriv");
                c.args([
                    &format!("--reuid={uid}"),
                    &format!("--regid={uid}"),
                    "--clear-groups",
                    bin,
                ]);
                c
            }
            None => Process::new(bin),
        };
        let out = c
            .args(["enroll", "--config"])
            .arg(&cfg)
            .env("RUST_LOG", "off")
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).trim().to_string(),
        )
    };
    let config = superpose::config::load(&cfg).unwrap();
    // A manual clock that never moves: the failed command's error stays in its register however
    // long the machine takes between the command and the read (`FAULT_HOLD` is 2 s of the
    // daemon's clock; on a loaded machine the read came later and found it gone).
    let clock = Arc::new(ManualClock::new());
    let (addr, stop, daemon) = start_in_process(config, None, Some(clock));
    let (cx, cy) = (click.0 as u16, click.1 as u16);
    rt().block_on(async {
        let mut ctx = connect(addr).await;
        wait_for(&mut ctx, "enrolled and tracking", |r| {
            r.status_bits & (POSE_BIT | ENROLLED_BIT) == POSE_BIT | ENROLLED_BIT
        })
        .await;
        let good = std::fs::read(&manifest).unwrap();
        for fault in [
            StateFault::Full,
            StateFault::ReadOnly,
            StateFault::ManifestIsADirectory,
        ] {
            match fault {
                StateFault::Full => {
                    use std::io::Write;
                    let mut f = std::fs::File::create(state.join("filler")).unwrap();
                    while f.write_all(&[0u8; 65536]).is_ok() {}
                }
                StateFault::ReadOnly => tmpfs.remount("ro"),
                StateFault::ManifestIsADirectory => {
                    std::fs::remove_file(&manifest).unwrap();
                    std::fs::create_dir_all(manifest.join("inside")).unwrap();
                }
            }
            // The PLC's enroll command fails (3), error 21, the part still tracked with the
            // reference it had.
            assert_eq!(command(&mut ctx, 2, cx, cy).await, 3, "{fault:?}");
            let r = read(&mut ctx).await;
            assert_eq!(r.error_code, 21, "{fault:?}: {r:?}");
            assert_ne!(r.status_bits & ENROLLED_BIT, 0, "{fault:?}: {r:?}");
            wait_for(&mut ctx, "still tracking", |r| {
                r.status_bits & POSE_BIT != 0
            })
            .await;
            // The command line names the path, in one line.
            let (code, err) = enroll_cli(None);
            assert_eq!(code, Some(1), "{fault:?}: {err}");
            assert!(
                err.contains(&state.display().to_string()) && err.lines().count() == 1,
                "{fault:?}: {err}"
            );
            assert!(err.contains("reference not stored"), "{fault:?}: {err}");
            // Nothing half-written is left; the previous reference loads (where the fault did
            // not take its manifest away).
            assert_eq!(folders(), 1, "{fault:?}: a failed save leaves no folder");
            match fault {
                StateFault::ManifestIsADirectory => {
                    let e = store.load().expect_err("a directory is no manifest");
                    assert!(e.to_string().contains("reference.json"), "{e}");
                }
                _ => {
                    assert_eq!(std::fs::read(&manifest).unwrap(), good, "{fault:?}");
                    store.load().unwrap_or_else(|e| panic!("{fault:?}: {e}"));
                }
            }
            match fault {
                StateFault::Full => std::fs::remove_file(state.join("filler")).unwrap(),
                StateFault::ReadOnly => tmpfs.remount("rw"),
                StateFault::ManifestIsADirectory => {
                    std::fs::remove_dir_all(&manifest).unwrap();
                    superpose::atomic::write_atomic(&manifest, &good).unwrap();
                }
            }
        }
        // No permission: `superpose enroll` as an unprivileged user (root may write anywhere).
        let (code, err) = enroll_cli(Some("65534"));
        assert_eq!(code, Some(1), "{err}");
        assert!(
            err.contains(&state.display().to_string()) && err.contains("ermission denied"),
            "{err}"
        );
        assert_eq!(std::fs::read(&manifest).unwrap(), good);
        // The faults gone, enrollment works again and replaces the reference.
        assert_eq!(command(&mut ctx, 2, cx, cy).await, 0);
        assert_ne!(std::fs::read(&manifest).unwrap(), good);
        store.load().unwrap();
        assert_eq!(folders(), 1);
    });
    stop.cancel();
    daemon.join().unwrap().unwrap();
}

/// Writes `values` into the command block and a new sequence, lets one frame through (the
/// worker takes commands between frames) and returns the command's result (register 211).
async fn command_stepped(
    ctx: &mut tokio_modbus::client::Context,
    gate: &Gate,
    at: u16,
    values: &[u16],
    seq: u16,
) -> u16 {
    ctx.write_multiple_registers(at, values)
        .await
        .unwrap()
        .unwrap();
    ctx.write_single_register(203, seq).await.unwrap().unwrap();
    step(ctx, gate).await;
    let r = ctx.read_holding_registers(210, 2).await.unwrap().unwrap();
    assert_eq!(r[0], seq, "command {seq} not taken");
    r[1]
}

/// The hand-eye calibration through the PLC: `[robot]` without a camera pose (the robot block
/// stays 0), the PLC adds six stations — the flange pose where a robot holding the part at
/// `y` would have it, written into 220–233 with command 5 — computes (6) and saves (7); the
/// camera's pose is then `x` to float precision (the stations are consistent by
/// construction: this checks the plumbing, `robot::handeye` tests the accuracy under noise),
/// the robot block gives `x · pose`, and `handeye.json` is in the state folder.
#[test]
fn plc_calibrates_the_hand_eye_and_the_robot_block_uses_it() {
    use nalgebra::{Isometry3, Translation3};
    let root = tempfile::tempdir().unwrap();
    let (mesh, _, make) = gear_sim(root.path(), Scenario::Fast, 150, 12);
    // The handed camera's config, with a [robot] section that has no camera pose yet.
    handed_camera_config(root.path(), &mesh, &mut make(), 0);
    let cfg = root.path().join("sim.toml");
    let text = std::fs::read_to_string(&cfg).unwrap() + "\n[robot]\nconvention = \"ur_rotvec\"\n";
    std::fs::write(&cfg, text).unwrap();
    let config = superpose::config::load(&cfg).unwrap();
    let (addr, stop, daemon, gate) = start_stepped(config, make);
    let x = Isometry3::from_parts(
        Translation3::new(0.4, -0.25, 0.9),
        UnitQuaternion::from_scaled_axis(Vector3::new(3.0, 0.2, 0.0)),
    );
    let y = Isometry3::from_parts(
        Translation3::new(0.0, 0.01, 0.12),
        UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1),
    );
    rt().block_on(async {
        let mut ctx = connect(addr).await;
        let mut seq = 100;
        let mut taken: Vec<PoseCo> = Vec::new();
        for _ in 0..150 {
            if taken.len() == 6 {
                break;
            }
            let r = step(&mut ctx, &gate).await;
            if r.status_bits & POSE_BIT == 0 {
                continue;
            }
            let b = ctx.read_input_registers(120, 60).await.unwrap().unwrap();
            assert!(b[2..8].iter().all(|&v| v == 0), "no camera pose yet: {b:?}");
            assert_eq!(b[16], 4, "ur_rotvec");
            let pose = pose_of(&r);
            if taken.iter().any(|p| p.rotation_angle_to(&pose) < 0.25) {
                continue;
            }
            let bf = x * pose.isometry() * y.inverse();
            let t = bf.translation.vector * 1000.0;
            let w = bf.rotation.scaled_axis();
            let regs = f32_regs(&[t.x, t.y, t.z, w.x, w.y, w.z, 0.0]);
            ctx.write_multiple_registers(220, &regs)
                .await
                .unwrap()
                .unwrap();
            seq += 1;
            assert_eq!(
                command_stepped(&mut ctx, &gate, 200, &[5, 0, 0], seq).await,
                0
            );
            taken.push(pose);
            let b = ctx.read_input_registers(170, 6).await.unwrap().unwrap();
            assert_eq!(b[0] as usize, taken.len(), "stations counted");
        }
        assert_eq!(
            taken.len(),
            6,
            "six distinct poses tracked in 150 fast frames"
        );
        seq += 1;
        assert_eq!(
            command_stepped(&mut ctx, &gate, 200, &[6, 0, 0], seq).await,
            0
        );
        let b = ctx.read_input_registers(170, 6).await.unwrap().unwrap();
        assert_eq!((b[0], b[1]), (6, 1), "six stations, computed");
        assert!(
            f32_at(&b, 2) < 0.01 && f32_at(&b, 4) < 0.001,
            "spread {b:?}"
        );
        seq += 1;
        assert_eq!(
            command_stepped(&mut ctx, &gate, 200, &[7, 0, 0], seq).await,
            0
        );
        assert!(root.path().join("state/handeye.json").is_file());
        // The robot block now: the part in the base through the calibrated camera.
        let r = wait_for(&mut ctx, "a valid pose", |r| r.status_bits & POSE_BIT != 0).await;
        let b = ctx.read_input_registers(120, 60).await.unwrap().unwrap();
        assert_eq!(b[51], 2, "saved and in use");
        let want = x * pose_of(&r).isometry();
        let got = Isometry3::from_parts(
            Translation3::from(
                Vector3::new(
                    f32_at(&b, 2) as f64,
                    f32_at(&b, 4) as f64,
                    f32_at(&b, 6) as f64,
                ) * 1e-3,
            ),
            UnitQuaternion::from_scaled_axis(Vector3::new(
                f32_at(&b, 8) as f64,
                f32_at(&b, 10) as f64,
                f32_at(&b, 12) as f64,
            )),
        );
        let e = want.inverse() * got;
        assert!(
            e.translation.vector.norm() < 2e-5 && e.rotation.angle() < 1e-4,
            "robot block {got:?} vs {want:?}"
        );
    });
    stop.cancel();
    daemon.join().unwrap().unwrap();
}

/// A 30-frame bin of the bins' gear (`seed`) on the stepped camera's config with `extra`
/// appended (trigger mode and more): the gear's parameters and mesh, the simulation's maker
/// and the config.
fn bin_in_trigger_mode(
    root: &Path,
    seed: u64,
    extra: &str,
) -> (
    superpose::mesh::Mesh,
    impl Fn() -> Simulation + Send + use<>,
    superpose::config::Config,
) {
    let (p, gear, mesh) = bin_gear(root);
    let make = {
        let gear = gear.clone();
        move || {
            Simulation::new(
                gear.clone(),
                Scenario::Bin,
                30,
                seed,
                CameraPreset::D435,
                Some(p),
            )
        }
    };
    handed_camera_config(root, &mesh, &mut make(), 0);
    let cfg = root.join("sim.toml");
    let text = std::fs::read_to_string(&cfg).unwrap() + "\n[trigger]\nmode = \"trigger\"\n" + extra;
    std::fs::write(&cfg, text).unwrap();
    (gear, make, superpose::config::load(&cfg).unwrap())
}

/// `v` as big-endian f32 register pairs.
fn f32_regs(v: &[f64]) -> Vec<u16> {
    v.iter()
        .flat_map(|x| {
            let b = (*x as f32).to_bits();
            [(b >> 16) as u16, b as u16]
        })
        .collect()
}

/// The big-endian f32 at `r[i..i + 2]`.
fn f32_at(r: &[u16], i: usize) -> f32 {
    f32::from_bits(((r[i] as u32) << 16) | r[i + 1] as u32)
}

/// Registers 180–186, the trigger block.
async fn trigger(ctx: &mut tokio_modbus::client::Context) -> Vec<u16> {
    ctx.read_input_registers(180, 7).await.unwrap().unwrap()
}

/// Trigger mode on hw_sim's bin (a stepped camera): the PLC triggers with an id (command 9,
/// 204), the daemon answers busy, then done with the id echoed, the parts' count and the most
/// pickable in the pose registers; "next" (10) pages through the others — each a new result,
/// each the true pose of a distinct part — and past the last says "empty" with the valid bit
/// cleared. Continuous-mode commands are unchanged; a trigger in continuous mode is rejected.
#[test]
fn a_plc_triggers_a_bin_and_pages_through_its_parts() {
    let root = tempfile::tempdir().unwrap();
    let (gear, make, config) = bin_in_trigger_mode(root.path(), 3, "");
    let truth = make().frame(0).instances;
    let points = surface_points(&gear);
    let d = gear.diameter();
    let (addr, stop, daemon, gate) = start_stepped(config, make);
    rt().block_on(async {
        let mut ctx = connect(addr).await;
        // The first frame enrolls at the config's click; then the daemon waits for a trigger.
        step(&mut ctx, &gate).await;
        let t = trigger(&mut ctx).await;
        assert_eq!(t[0] & (1 << 4), 1 << 4, "trigger mode: {t:?}");
        let r = step(&mut ctx, &gate).await;
        assert_eq!(r.state, 8, "state 8: trigger mode");
        let t = trigger(&mut ctx).await;
        assert_eq!(t[0] & 1, 1, "ready: {t:?}");
        // Command 9 with its id in 204.
        ctx.write_multiple_registers(200, &[9, 0, 0, 1, 4711])
            .await
            .unwrap()
            .unwrap();
        // The frame taken with the command was captured before it: the trigger waits for
        // the next one.
        step(&mut ctx, &gate).await;
        let t = trigger(&mut ctx).await;
        assert_eq!(t[0] & 0b110, 0b010, "busy, not done: {t:?}");
        let before = r.result_seq;
        let r = step(&mut ctx, &gate).await;
        let t = trigger(&mut ctx).await;
        assert_eq!(t[0] & 0b1111, 0b0101, "ready and done: {t:?}");
        assert_eq!((t[1], t[2]), (4711, 1), "the id echoed, a part shown");
        let found = t[3] as usize;
        assert!(
            found >= 3,
            "{found} parts found in a bin of {}",
            truth.len()
        );
        assert_eq!(t[4], 1, "the first shown");
        let cmd = ctx.read_holding_registers(210, 2).await.unwrap().unwrap();
        assert_eq!(cmd, vec![1, 0], "command done");
        // Each part shown is a new result, the true pose of a part not shown before.
        let mut seen = Vec::new();
        let mut r = r;
        let mut last_pick = u16::MAX;
        for k in 0..found {
            assert_eq!(r.result_seq, before + 1 + k as u32, "a new result per part");
            assert!(r.status_bits & POSE_BIT != 0, "part {k}: valid");
            let t = trigger(&mut ctx).await;
            assert_eq!(t[4] as usize, k + 1);
            assert!(
                t[5] <= last_pick,
                "ranked: pickability {} after {last_pick}",
                t[5]
            );
            last_pick = t[5];
            let pose = pose_of(&r);
            let (i, e) = truth
                .iter()
                .enumerate()
                .map(|(i, g)| (i, superpose::eval::metrics::adds(&points, &pose, &g.pose)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap();
            assert!(e < 0.1 * d, "part {k}: ADD-S {:.2} mm", e * 1e3);
            assert!(!seen.contains(&i), "part {k}: shown twice");
            seen.push(i);
            assert_eq!(
                command_stepped(&mut ctx, &gate, 200, &[10, 0, 0], 2 + k as u16).await,
                0
            );
            r = read(&mut ctx).await;
        }
        let t = trigger(&mut ctx).await;
        assert_eq!((t[2], t[4]), (2, 0), "past the last: empty");
        assert_eq!(r.status_bits & POSE_BIT, 0, "and not valid");
        // A snapshot (14) now: the trigger's frame and all its parts, for a failed pick.
        let mut seq = 2 + found as u16;
        assert_eq!(
            command_stepped(&mut ctx, &gate, 200, &[14, 0, 0], seq).await,
            0
        );
        seq += 1;
        let snaps: Vec<_> = std::fs::read_dir(root.path().join("state/snapshots"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        assert_eq!(snaps.len(), 1, "{snaps:?}");
        let record: serde_json::Value =
            serde_json::from_slice(&std::fs::read(snaps[0].join("snapshot.json")).unwrap())
                .unwrap();
        assert_eq!(
            (&record["mode"], &record["trigger_id"]),
            (&"trigger".into(), &4711.into())
        );
        let rows = superpose::bop::read_results(&snaps[0].join("results.csv")).unwrap();
        assert_eq!(rows.len(), found, "every part of the trigger");
        for row in &rows {
            let e = truth
                .iter()
                .map(|g| superpose::eval::metrics::adds(&points, &row.pose, &g.pose))
                .fold(f64::INFINITY, f64::min);
            assert!(e < 0.1 * d, "snapshot part: ADD-S {:.2} mm", e * 1e3);
        }
        // Back to continuous mode (12): a trigger there is rejected.
        assert_eq!(
            command_stepped(&mut ctx, &gate, 200, &[12, 0, 0], seq).await,
            0
        );
        seq += 1;
        assert_eq!(
            command_stepped(&mut ctx, &gate, 200, &[9, 0, 0], seq).await,
            2
        );
        let t = trigger(&mut ctx).await;
        assert_eq!(t[0] & (1 << 4), 0, "continuous mode");
    });
    stop.cancel();
    daemon.join().unwrap().unwrap();
}

/// `hw-sim plc`'s pick cycles (the simulated PLC's code) against the daemon on a replayed bin
/// in trigger mode, with `[robot]` and `[[pick]]`: every cycle's trigger answered with its
/// id, every part valid with the robot block and the pick of the same result, "next" past
/// the last clears the valid bit.
#[test]
fn hw_sim_plc_runs_pick_cycles_against_the_daemon() {
    let root = tempfile::tempdir().unwrap();
    let (p, gear, mesh) = bin_gear(root.path());
    // One image, looped: every trigger sees the same bin, whichever frame it gets.
    let mut sim = Simulation::new(gear, Scenario::Bin, 1, 2, CameraPreset::D435, Some(p));
    let ds = root.path().join("ds");
    let (scene_dir, _) = hw_sim::writer::write_dataset(&mut sim, &ds, 2, &p.symmetries()).unwrap();
    let cfg = config(root.path(), &ds, &mesh, click_of(&scene_dir));
    let text = std::fs::read_to_string(&cfg).unwrap() + "\n[trigger]\nmode = \"trigger\"\n";
    std::fs::write(&cfg, text).unwrap();
    let config = superpose::config::load(&cfg).unwrap();
    let (addr, stop, daemon) = start_in_process(config, None, None);
    let opts = hw_sim::plc::PlcOptions {
        addr,
        hz: 10.0,
        seconds: 0.0,
        word_order: WordOrder::Big,
        command: None,
    };
    let mut log = Vec::new();
    let report = rt()
        .block_on(hw_sim::plc::pick_cycles(&opts, 3, &mut log))
        .unwrap();
    let log = String::from_utf8_lossy(&log);
    assert_eq!((report.cycles, report.errors), (3, 0), "{log}");
    assert!(
        report.parts >= 9,
        "{} parts in 3 triggers: {log}",
        report.parts
    );
    stop.cancel();
    daemon.join().unwrap().unwrap();
}

/// A camera on the arm (`[robot] mount = "eye_in_hand"`, the camera's pose in the flange in
/// the config, ABB quaternions): the PLC writes the flange pose the robot has while the camera
/// looks at the bin into 220–233 and triggers; the robot block gives each part in the base as
/// flange · camera-in-flange · pose, which is the part's true pose in the base (the table's
/// frame placed in the base) within 0.1 d. A trigger with a flange pose that is no pose (a zero
/// quaternion) is rejected; in continuous mode (no flange pose per frame) the robot block
/// gives no pose in the base.
#[test]
fn a_camera_on_the_arm_gives_the_trigger_parts_in_the_base() {
    use nalgebra::{Isometry3, Translation3};
    let root = tempfile::tempdir().unwrap();
    // The table in the base, and the camera in the flange.
    let table_in_base = Isometry3::from_parts(
        Translation3::new(0.6, 0.1, -0.05),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 0.4),
    );
    let x = Isometry3::from_parts(
        Translation3::new(0.03, -0.05, 0.11),
        UnitQuaternion::from_euler_angles(0.1, -0.05, 0.2),
    );
    let (q, t) = (x.rotation, x.translation.vector * 1e3);
    let robot = format!(
        "\n[robot]\nconvention = \"quaternion\"\nmount = \"eye_in_hand\"\ncamera_position_mm = [{}, {}, {}]\ncamera_rotation = [{}, {}, {}, {}]\n",
        t.x, t.y, t.z, q.w, q.i, q.j, q.k
    );
    let (gear, make, config) = bin_in_trigger_mode(root.path(), 4, &robot);
    let mut sim = make();
    let camera_in_table = sim.pose_cw().isometry().inverse();
    let truth = sim.frame(0).instances;
    let flange = table_in_base * camera_in_table * x.inverse();
    let points = surface_points(&gear);
    let d = gear.diameter();
    let (addr, stop, daemon, gate) = start_stepped(config, make);
    rt().block_on(async {
        let mut ctx = connect(addr).await;
        step(&mut ctx, &gate).await;
        step(&mut ctx, &gate).await;
        // Not a pose: the trigger is rejected.
        ctx.write_multiple_registers(220, &[0; 14])
            .await
            .unwrap()
            .unwrap();
        assert_eq!(
            command_stepped(&mut ctx, &gate, 200, &[9, 0, 0], 1).await,
            2,
            "a zero quaternion is rejected"
        );
        let (ft, fq) = (flange.translation.vector * 1e3, flange.rotation);
        let regs = f32_regs(&[ft.x, ft.y, ft.z, fq.w, fq.i, fq.j, fq.k]);
        ctx.write_multiple_registers(220, &regs)
            .await
            .unwrap()
            .unwrap();
        let found = trigger_stepped(&mut ctx, &gate, 2, 77).await as usize;
        assert!(found >= 3, "{found} parts");
        for k in 0..found {
            let r = read(&mut ctx).await;
            assert!(r.status_bits & POSE_BIT != 0, "part {k}: valid");
            let b = ctx.read_input_registers(120, 20).await.unwrap().unwrap();
            assert_eq!(b[16], 1, "quaternion");
            let got = superpose::geometry::PoseBo::from_parts(
                UnitQuaternion::from_quaternion(Quaternion::new(
                    f32_at(&b, 8) as f64,
                    f32_at(&b, 10) as f64,
                    f32_at(&b, 12) as f64,
                    f32_at(&b, 14) as f64,
                )),
                Vector3::new(
                    f32_at(&b, 2) as f64,
                    f32_at(&b, 4) as f64,
                    f32_at(&b, 6) as f64,
                ) * 1e-3,
            );
            // The chain itself, to float precision.
            let want = flange * x * pose_of(&r).isometry();
            let e = want.inverse() * got.isometry();
            assert!(
                e.translation.vector.norm() < 2e-5 && e.rotation.angle() < 1e-4,
                "part {k}: {got:?}"
            );
            // And the part's true pose in the base.
            let e = truth
                .iter()
                .map(|g| {
                    let true_in_base = superpose::geometry::PoseCo::from_isometry(
                        table_in_base * camera_in_table * g.pose.isometry(),
                    );
                    let got = superpose::geometry::PoseCo::from_isometry(*got.isometry());
                    superpose::eval::metrics::adds(&points, &got, &true_in_base)
                })
                .fold(f64::INFINITY, f64::min);
            assert!(e < 0.1 * d, "part {k}: ADD-S in the base {:.2} mm", e * 1e3);
            assert_eq!(
                command_stepped(&mut ctx, &gate, 200, &[10, 0, 0], 3 + k as u16).await,
                0
            );
        }
        // Continuous mode: tracked poses have no flange pose, so none in the base.
        let seq = 3 + found as u16;
        assert_eq!(
            command_stepped(&mut ctx, &gate, 200, &[12, 0, 0], seq).await,
            0
        );
        let mut tracked = false;
        for _ in 0..10 {
            let r = step(&mut ctx, &gate).await;
            if r.state != 8 && r.status_bits & POSE_BIT != 0 {
                tracked = true;
                break;
            }
        }
        assert!(tracked, "tracking resumes in 10 frames");
        let b = ctx.read_input_registers(120, 20).await.unwrap().unwrap();
        assert_eq!(b[2..16], [0; 14], "no pose in the base while tracking");
    });
    stop.cancel();
    daemon.join().unwrap().unwrap();
}

/// A trigger (command sequence `seq`, id `id`) on the stepped camera: the command, the frame
/// taken with it, the frame it runs on; the parts found.
async fn trigger_stepped(
    ctx: &mut tokio_modbus::client::Context,
    gate: &Gate,
    seq: u16,
    id: u16,
) -> u16 {
    ctx.write_multiple_registers(200, &[9, 0, 0, seq, id])
        .await
        .unwrap()
        .unwrap();
    step(ctx, gate).await;
    step(ctx, gate).await;
    let t = trigger(ctx).await;
    assert_eq!((t[0] & 4, t[1]), (4, id), "trigger {id} done: {t:?}");
    t[3]
}

/// Recipes: two `[[part]]`s (the bin's 20-tooth gear and a 30-tooth one of module 1.5, 9 %
/// larger), trigger mode on a bin of the first. Recipe 1 finds its parts; command 13 switches
/// to recipe 2 (register 39 says 2), whose trigger finds none — a larger gear is not posed on
/// the smaller ones; back to recipe 1, the parts again. Each recipe's reference is stored in
/// its own folder.
#[test]
fn recipes_switch_parts_through_the_plc() {
    let root = tempfile::tempdir().unwrap();
    let (p, gear, mesh) = bin_gear(root.path());
    let q = GearParams::new(30, 0.0015, 0.008, 0.008);
    let other = root.path().join("gear30.obj");
    hw_sim::gear::write_obj(&spur_gear(&q).unwrap(), &q, &other, [0.75, 0.55, 0.2]).unwrap();
    let make = {
        let gear = gear.clone();
        move || {
            Simulation::new(
                gear.clone(),
                Scenario::Bin,
                30,
                2,
                CameraPreset::D435,
                Some(p),
            )
        }
    };
    let f = make().frame(0);
    let (cx, cy) = f.instances[0].mask_visib.most_interior_point().unwrap();
    let cfg = root.path().join("recipes.toml");
    std::fs::write(
        &cfg,
        format!(
            "[camera]\nsource = \"v4l2\"\ndevice = \"unused\"\ndepth_device = \"unused\"\nintrinsics = [600.0, 600.0, 320.0, 240.0]\nstale_ms = 500\n\n[trigger]\nmode = \"trigger\"\n\n[modbus]\nwrite_allow = [\"127.0.0.1\"]\n\n[state]\ndir = \"{}\"\n\n[[part]]\nname = \"gear20\"\n[part.object]\nmesh = \"{}\"\nunits = \"mm\"\n[part.enroll]\npoint = [{cx}, {cy}]\n\n[[part]]\nname = \"gear30\"\n[part.object]\nmesh = \"{}\"\nunits = \"mm\"\n",
            root.path().join("state").display(),
            mesh.display(),
            other.display()
        ),
    )
    .unwrap();
    let config = superpose::config::load(&cfg).unwrap();
    assert_eq!(config.parts.len(), 2);
    let (addr, stop, daemon, gate) = start_stepped(config, make);
    rt().block_on(async {
        let mut ctx = connect(addr).await;
        // Enrolled at recipe 1's click on the first frame.
        step(&mut ctx, &gate).await;
        let found = trigger_stepped(&mut ctx, &gate, 1, 1).await;
        assert!(found >= 3, "recipe 1: {found} parts");
        let r = ctx.read_holding_registers(39, 1).await.unwrap().unwrap();
        assert_eq!(r[0], 1, "recipe 1 in use");
        assert_eq!(
            command_stepped(&mut ctx, &gate, 200, &[13, 2, 0], 2).await,
            0
        );
        let r = read(&mut ctx).await;
        assert_eq!(r.status_bits & POSE_BIT, 0, "no pose of the other part");
        let r = ctx.read_holding_registers(39, 1).await.unwrap().unwrap();
        assert_eq!(r[0], 2, "recipe 2 in use");
        let t = trigger(&mut ctx).await;
        assert_eq!(
            (t[2], t[3]),
            (0, 0),
            "recipe 1's trigger result is gone: {t:?}"
        );
        let found2 = trigger_stepped(&mut ctx, &gate, 3, 2).await;
        assert_eq!(found2, 0, "the 30-tooth gear is not in the bin");
        let t = trigger(&mut ctx).await;
        assert_eq!(t[2], 2, "empty");
        assert_eq!(
            command_stepped(&mut ctx, &gate, 200, &[13, 3, 0], 4).await,
            2,
            "no recipe 3"
        );
        assert_eq!(
            command_stepped(&mut ctx, &gate, 200, &[13, 1, 0], 5).await,
            0
        );
        let again = trigger_stepped(&mut ctx, &gate, 6, 3).await;
        assert_eq!(again, found, "recipe 1 again, the same bin");
    });
    stop.cancel();
    daemon.join().unwrap().unwrap();
    assert!(
        root.path().join("state/gear20").is_dir(),
        "recipe 1's reference folder"
    );
}

/// `superpose enroll --part NAME` enrolls that recipe into its own state folder; an unknown
/// name is one line naming the config's parts (exit 2).
#[test]
fn enroll_takes_the_recipe_by_name() {
    let root = tempfile::tempdir().unwrap();
    let (ds, scene_dir, mesh) = scene(root.path(), Scenario::Static, 3, 12);
    let (x, y) = click_of(&scene_dir);
    let cfg = root.path().join("recipes.toml");
    std::fs::write(
        &cfg,
        format!(
            "[camera]\nsource = \"sim\"\ndataset = \"{}\"\nscene = 1\nrealtime = false\n\n[state]\ndir = \"{}\"\n\n[[part]]\nname = \"big\"\n[part.object]\nmesh = \"{m}\"\nunits = \"mm\"\n\n[[part]]\nname = \"small\"\n[part.object]\nmesh = \"{m}\"\nunits = \"mm\"\n[part.enroll]\npoint = [{x}, {y}]\n",
            ds.display(),
            root.path().join("state").display(),
            m = mesh.display()
        ),
    )
    .unwrap();
    let enroll = |part: &str| {
        Process::new(env!("CARGO_BIN_EXE_superpose"))
            .args(["enroll", "--config"])
            .arg(&cfg)
            .args(["--part", part])
            .env("RUST_LOG", "warn")
            .output()
            .unwrap()
    };
    let out = enroll("small");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let small = superpose::state::ReferenceStore::new(root.path().join("state/small"));
    assert!(small.load().is_ok(), "stored in the recipe's folder");
    let big = superpose::state::ReferenceStore::new(root.path().join("state/big"));
    assert!(big.load().is_err(), "the other recipe untouched");
    let out = enroll("medium");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("medium") && err.contains("small") && err.trim().lines().count() == 1,
        "{err}"
    );
}

/// Command 14 saves the frame whose result the registers show with that result: a one-frame
/// BOP scene (the replayed frame's own pixels), `results.csv` with the published pose (right
/// against that frame's ground truth), `snapshot.json`; the newest `[state] snapshots` are
/// kept. A full state folder fails the command (211 = 3, error 23), leaves nothing half
/// written and loses none of the earlier snapshots, and tracking goes on.
#[test]
fn a_snapshot_keeps_the_frame_and_the_pose_the_plc_saw() {
    let root = tempfile::tempdir().unwrap();
    let (ds, scene_dir, mesh) = scene(root.path(), Scenario::Static, 10, 21);
    let click = click_of(&scene_dir);
    let path = config(root.path(), &ds, &mesh, click);
    // [state] is the config's last section.
    let text = std::fs::read_to_string(&path).unwrap() + "snapshots = 2\n";
    std::fs::write(&path, text).unwrap();
    let config = superpose::config::load(&path).unwrap();
    // A manual clock that never moves: the failed snapshot's error (held `FAULT_HOLD`) is
    // still in its register however late the read comes.
    let clock = Arc::new(ManualClock::new());
    let (addr, stop, daemon) = start_in_process(config, None, Some(clock));
    let folder = root.path().join("state/snapshots");
    let listed = || {
        let mut names: Vec<String> = std::fs::read_dir(&folder)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        names.sort();
        names
    };
    rt().block_on(async {
        let mut ctx = connect(addr).await;
        wait_for(&mut ctx, "first pose", |r| r.status_bits & POSE_BIT != 0).await;
        for _ in 0..3 {
            assert_eq!(command(&mut ctx, 14, 0, 0).await, 0);
        }
        let names = listed();
        assert_eq!(names.len(), 2, "{names:?}");
        assert!(
            names.iter().all(|n| n.starts_with("snapshot-")),
            "{names:?}"
        );
        // The newest: a scene whose frame is one of the replayed ones, with its pose.
        let snap = folder.join(names.last().unwrap());
        let taken = Scene::open(&snap.join("test/000001")).unwrap();
        let frame = taken.read_frame(0).unwrap();
        let original = Scene::open(&scene_dir).unwrap();
        let im = original
            .image_ids()
            .into_iter()
            .find(|&i| original.read_frame(i).unwrap().color == frame.color)
            .expect("the snapshot's image is a frame of the scene");
        let record: serde_json::Value =
            serde_json::from_slice(&std::fs::read(snap.join("snapshot.json")).unwrap()).unwrap();
        assert_eq!(record["pose_valid"], true, "{record}");
        assert_eq!(record["mode"], "continuous");
        assert_eq!(record["parts"].as_array().unwrap().len(), 1, "{record}");
        assert!(record["parts"][0]["base"].is_object(), "{record}");
        let confidence = record["parts"][0]["confidence"].as_f64().unwrap();
        assert!(confidence > 0.0 && confidence <= 1.0, "{record}");
        let rows = superpose::bop::read_results(&snap.join("results.csv")).unwrap();
        assert_eq!(rows.len(), 1);
        let (_, gt) = original.gt_of(im, 1).unwrap();
        let part = superpose::mesh::load(&mesh, superpose::mesh::Units::Millimetres).unwrap();
        let adds = superpose::eval::metrics::adds(&surface_points(&part), &rows[0].pose, &gt);
        assert!(adds < 0.1 * part.diameter(), "ADD-S {adds} m of frame {im}");
        // A full state folder: failed, nothing half written, the earlier snapshots kept.
        {
            let _full = Tmpfs::mount(&folder, "200k");
            assert_eq!(command(&mut ctx, 14, 0, 0).await, 3);
            // The error register is set with the result.
            let r = read(&mut ctx).await;
            assert_eq!(r.error_code, 23, "{r:?}");
            assert_eq!(listed(), Vec::<String>::new());
        }
        assert_eq!(listed(), names);
        wait_for(&mut ctx, "still tracking", |r| {
            r.status_bits & POSE_BIT != 0
        })
        .await;
    });
    stop.cancel();
    daemon.join().unwrap().unwrap();
}
