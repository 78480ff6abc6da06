//! The operator's web page end to end: the daemon (in process, on an hw_sim scene replayed
//! at the pipeline's pace) with `[web]` on; a real headless Chromium driven by Selenium
//! (`tests/browser/web_page.py`) loads the page, sees the live image update, clicks the part
//! and waits for the daemon to enroll and track it, finds the overlay in the image; a client
//! outside the write allow-list is refused; `/metrics` is parsed by `prometheus_client`. The
//! Modbus registers then show what the page did (the web's command took the PLC's path), and
//! the reference is stored.
//!
//! No outcome depends on the machine's speed: every wait is for a condition, with a hang
//! guard far above any step's time. `SUPERPOSE_SCREENSHOT=FILE` keeps the page's screenshot.

mod common;

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use hw_sim::gear::{GearParams, spur_gear};
use hw_sim::{CameraPreset, Scenario, Simulation};
use superpose::bop::Scene;
use superpose::plc::registers::{Decoded, WordOrder};
use tokio_modbus::prelude::*;

const HANG: Duration = Duration::from_secs(300);

fn python() -> PathBuf {
    std::env::var_os("SUPERPOSE_PYTHON")
        .map(Into::into)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python"))
}

/// A 20-tooth gear standing still, its dataset and the operator's click (the most interior
/// pixel of its visible mask).
fn still_gear(root: &Path) -> (PathBuf, PathBuf, (u32, u32)) {
    let p = GearParams::new(20, 0.001, 0.008, 0.005);
    let gear = spur_gear(&p).unwrap();
    let mesh = root.join("gear.obj");
    hw_sim::gear::write_obj(&gear, &p, &mesh, [0.75, 0.55, 0.2]).unwrap();
    let mut sim = Simulation::new(gear, Scenario::Static, 10, 4, CameraPreset::D435, Some(p));
    let ds = root.join("ds");
    let (dir, _) = hw_sim::writer::write_dataset(&mut sim, &ds, 4, &p.symmetries()).unwrap();
    let s = Scene::open(&dir).unwrap();
    let im = s.image_ids()[0];
    let (gi, _) = s.gt_of(im, 1).unwrap();
    let click = s
        .read_mask_visib(im, gi)
        .unwrap()
        .most_interior_point()
        .unwrap();
    (ds, mesh, click)
}

#[test]
fn an_operator_enrolls_the_part_from_the_page_in_a_real_browser() {
    let root = tempfile::tempdir().unwrap();
    let (ds, mesh, click) = still_gear(root.path());
    let cfg = root.path().join("superpose.toml");
    std::fs::write(
        &cfg,
        format!(
            r#"
[camera]
source = "sim"
dataset = "{ds}"
scene = 1
realtime = false
loop = true

[object]
mesh = "{mesh}"
units = "mm"
symmetry = "auto"

[modbus]
listen = "127.0.0.1:0"
write_allow = ["127.0.0.1"]

[web]
listen = "127.0.0.1:0"

[state]
dir = "{state}"
"#,
            ds = ds.display(),
            mesh = mesh.display(),
            state = root.path().join("state").display()
        ),
    )
    .unwrap();
    let config = superpose::config::load(&cfg).unwrap();
    let stop = tokio_util::sync::CancellationToken::new();
    let (modbus_tx, modbus_rx) = std::sync::mpsc::channel();
    let (web_tx, web_rx) = std::sync::mpsc::channel();
    let opts = superpose::daemon::RunOptions {
        stop: Some(stop.clone()),
        bound: Some(modbus_tx),
        web_bound: Some(web_tx),
        ..Default::default()
    };
    let daemon = std::thread::spawn(move || superpose::daemon::run(&config, opts));
    let modbus: SocketAddr = modbus_rx.recv_timeout(HANG).unwrap();
    let web: SocketAddr = web_rx.recv_timeout(HANG).unwrap();

    let screenshot = std::env::var_os("SUPERPOSE_SCREENSHOT")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.path().join("page.png"));
    let out = std::process::Command::new(python())
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/browser/web_page.py"))
        .args(["--url", &format!("http://{web}")])
        .args(["--click", &format!("{},{}", click.0, click.1)])
        .arg("--screenshot")
        .arg(&screenshot)
        .args(["--timeout", &HANG.as_secs().to_string()])
        .output()
        .expect("the venv's Python (scripts/setup.sh installs selenium and prometheus-client)");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    println!("browser: {stdout}");
    assert!(out.status.success(), "{stderr}\n{stdout}");
    let png = std::fs::read(&screenshot).unwrap();
    assert!(png.starts_with(b"\x89PNG"), "the screenshot is a PNG");

    // The page's click went the PLC's way: the registers say enrolled and tracking, and the
    // reference is on disk.
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let mut ctx = tcp::connect(modbus).await.unwrap();
        let r = ctx.read_holding_registers(0, 39).await.unwrap().unwrap();
        let m = ctx.read_input_registers(100, 16).await.unwrap().unwrap();
        let d = Decoded::from_registers(&r, &m, WordOrder::Big).unwrap();
        assert_eq!(d.state, 4, "tracking: {d:?}");
        assert!(d.status_bits & (1 << 2) != 0, "enrolled: {d:?}");
    });
    assert!(root.path().join("state/reference.json").is_file());
    stop.cancel();
    daemon.join().unwrap().unwrap();
}
