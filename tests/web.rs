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

use tokio_modbus::prelude::*;

const HANG: Duration = Duration::from_secs(300);

/// The daemon's config over `still_gear`'s files, with `[web]` on and the click if given.
fn config(
    root: &Path,
    ds: &Path,
    mesh: &Path,
    click: Option<(u32, u32)>,
) -> superpose::config::Config {
    common::still_gear_config(root, ds, mesh, click, "[web]\nlisten = \"127.0.0.1:0\"\n")
}

/// Runs the daemon in this process: its Modbus and web addresses, the stop token, the thread.
fn start(
    config: superpose::config::Config,
) -> (
    SocketAddr,
    SocketAddr,
    tokio_util::sync::CancellationToken,
    std::thread::JoinHandle<Result<(), superpose::daemon::DaemonError>>,
) {
    let d = common::start_daemon(config, HANG);
    (
        d.modbus,
        d.web.expect("[web] listen is set"),
        d.stop,
        d.thread,
    )
}

#[test]
fn an_operator_enrolls_the_part_from_the_page_in_a_real_browser() {
    let root = tempfile::tempdir().unwrap();
    let (ds, mesh, click) = common::still_gear(root.path(), 4);
    let (modbus, web, stop, daemon) = start(config(root.path(), &ds, &mesh, None));

    let screenshot = std::env::var_os("SUPERPOSE_SCREENSHOT")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.path().join("page.png"));
    let out = std::process::Command::new(common::python())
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
        let d = common::read_registers(&mut ctx).await;
        assert_eq!(d.state, 4, "tracking: {d:?}");
        assert!(d.status_bits & (1 << 2) != 0, "enrolled: {d:?}");
    });
    assert!(root.path().join("state/reference.json").is_file());
    stop.cancel();
    daemon.join().unwrap().unwrap();
}

/// Clients that connect and say nothing, and one that asks for pictures and never reads
/// them, hold every web connection: the pipeline goes on processing frames and the PLC's
/// reads are answered; once they go, the page answers again.
#[test]
fn hostile_web_clients_slow_neither_the_pipeline_nor_the_plc() {
    use std::io::Write;
    let root = tempfile::tempdir().unwrap();
    let (ds, mesh, click) = common::still_gear(root.path(), 4);
    let config = config(root.path(), &ds, &mesh, Some(click));
    let max_clients = config.web.max_clients;
    let (modbus, web, stop, daemon) = start(config);
    let mut silent: Vec<std::net::TcpStream> = (0..max_clients + 4)
        .map(|_| std::net::TcpStream::connect(web).unwrap())
        .collect();
    let mut greedy = std::net::TcpStream::connect(web).unwrap();
    for _ in 0..200 {
        // Requests it never reads the answers to; the server's writes block on it.
        if greedy
            .write_all(b"GET /frame.jpg HTTP/1.1\r\nHost: x\r\n\r\n")
            .is_err()
        {
            break;
        }
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let mut ctx = tcp::connect(modbus).await.unwrap();
        let before = common::read_registers(&mut ctx).await.frames_processed;
        let t0 = std::time::Instant::now();
        while common::read_registers(&mut ctx).await.frames_processed < before + 30 {
            assert!(
                t0.elapsed() < HANG,
                "the pipeline stopped behind the web clients"
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    });
    silent.clear();
    drop(greedy);
    let t0 = std::time::Instant::now();
    loop {
        let answered = std::net::TcpStream::connect(web).and_then(|mut s| {
            use std::io::Read;
            s.set_read_timeout(Some(Duration::from_secs(5)))?;
            s.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")?;
            let mut text = String::new();
            s.read_to_string(&mut text)?;
            Ok(text)
        });
        if let Ok(text) = answered
            && text.starts_with("HTTP/1.1 200")
        {
            break;
        }
        assert!(t0.elapsed() < HANG, "the page never answered again");
        std::thread::sleep(Duration::from_millis(100));
    }
    stop.cancel();
    daemon.join().unwrap().unwrap();
}
