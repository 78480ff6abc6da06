//! The soak with faults (`scripts/soak.sh`): the daemon, in this process, on a rendered hw_sim
//! scene replayed in real time and looped, for MINUTES (default 30), with a camera fault every
//! minute in turn — a 2 s stall, 6 corrupt frames, a change to half resolution, an unplug for
//! 2 s (it comes back at full resolution: a second resolution change), a 3 s stop — while 16
//! Modbus clients poll at 20 Hz and a monitor polls at 50 Hz. Prints, at the end: resident
//! memory after the first minute and at the end, the longest time the heartbeat stood still,
//! for each fault the error code it showed and whether it cleared (error 0 and a valid pose
//! again before the next fault), Modbus errors, and panics (a hook counts them).
//!
//! `cargo run --release --example soak -- SCENE_DIR MESH [MINUTES]` (the click is the most
//! interior pixel of the part in the scene's first frame, as an operator would click).
//!
//! Exit status 0 when every figure meets the reliability goals (memory growth ≤ 5 MB,
//! heartbeat never still > 1.5 s, every fault shown and cleared, no error, no panic), 1
//! otherwise.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use hw_sim::faults::{Fault, FaultySource};
use superpose::camera::replay::ReplaySource;
use superpose::camera::{Clock, RgbdSource, SystemClock};
use tokio_modbus::prelude::*;

const FPS: f64 = 30.0;
const CLIENTS: usize = 16;

/// The faults in turn, one a minute, and the error code each must show.
fn fault_kind(k: usize) -> (&'static str, u16) {
    match k % 5 {
        0 => ("stall 2 s", 2),
        1 => ("6 corrupt frames", 3),
        2 => ("half resolution", 4),
        3 => ("unplugged 2 s, back at full resolution", 1),
        _ => ("stopped 3 s", 2),
    }
}

/// Fault `k` as `FaultySource` schedules it, `at` frames after the source opened.
fn fault_at(k: usize, at: u64) -> Fault {
    match k % 5 {
        0 => Fault::Stall {
            at,
            duration: Duration::from_secs(2),
        },
        1 => Fault::Corrupt { at, count: 6 },
        2 => Fault::HalfResolution { at },
        3 => Fault::Disconnect { at },
        _ => Fault::Stop {
            at,
            duration: Duration::from_secs(3),
        },
    }
}

fn rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse::<f64>().ok())
        })
        .map(|kb| kb / 1024.0)
        .unwrap_or(f64::NAN)
}

#[derive(Default)]
struct Window {
    codes: std::collections::BTreeSet<u16>,
    shown_at: Option<Duration>,
    cleared: bool,
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    anyhow::ensure!(args.len() >= 2, "usage: soak SCENE_DIR MESH [MINUTES]");
    let scene = std::fs::canonicalize(&args[0])?;
    let mesh = std::fs::canonicalize(&args[1])?;
    let minutes: f64 = args.get(2).map(|m| m.parse()).transpose()?.unwrap_or(30.0);
    let (cx, cy) = {
        let s = superpose::bop::Scene::open(&scene)?;
        let im = s.image_ids()[0];
        let (gi, _) = s
            .gt_of(im, 1)
            .ok_or_else(|| anyhow::anyhow!("the part is not in the first frame"))?;
        s.read_mask_visib(im, gi)?
            .most_interior_point()
            .ok_or_else(|| anyhow::anyhow!("empty mask"))?
    };
    let run = Duration::from_secs_f64(minutes * 60.0);
    let every = Duration::from_secs(60);

    let panics = Arc::new(AtomicU64::new(0));
    let counter = panics.clone();
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        counter.fetch_add(1, Ordering::SeqCst);
        default_hook(info);
    }));

    let state = tempfile::tempdir()?;
    let cfg = state.path().join("soak.toml");
    std::fs::write(
        &cfg,
        format!(
            "[camera]\nsource = \"v4l2\"\ndevice = \"handed\"\ndepth_device = \"handed\"\nintrinsics = [600.0, 600.0, 320.0, 240.0]\nstale_ms = 500\n\n[object]\nmesh = \"{}\"\nsymmetry = \"auto\"\n\n[enroll]\npoint = [{cx}, {cy}]\n\n[modbus]\nmax_clients = {}\n\n[state]\ndir = \"{}\"\n",
            mesh.display(),
            CLIENTS + 8,
            state.path().join("state").display()
        ),
    )?;
    let config = superpose::config::load(&cfg)?;

    // Faults by wall time: a source opened at time `t` gets the faults still ahead, in frames
    // from its start; an unplugged device stays away for 2 s from when it was lost.
    let start = Instant::now();
    let clock: Arc<dyn Clock> = Arc::new(SystemClock::new());
    let dir = scene.clone();
    let mut opened = false;
    let mut away_until: Option<Instant> = None;
    let factory: superpose::daemon::capture::SourceFactory = Box::new(move || {
        let now = Instant::now();
        if opened {
            let until = *away_until.get_or_insert(now + Duration::from_secs(2));
            if now < until {
                return Err(superpose::camera::CameraError::Closed {
                    source_name: "soak camera".into(),
                    reason: "unplugged (simulated)".into(),
                });
            }
            away_until = None;
        }
        opened = true;
        let elapsed = now - start;
        let mut faults = Vec::new();
        let mut k = (elapsed.as_secs_f64() / every.as_secs_f64()).floor() as usize;
        loop {
            let t = every * (k as u32 + 1);
            if t >= run {
                break;
            }
            faults.push(fault_at(k, ((t - elapsed).as_secs_f64() * FPS) as u64));
            if k % 5 == 3 {
                // An unplugged camera ends this source; the next one schedules the rest.
                break;
            }
            k += 1;
        }
        let replay = ReplaySource::open(&dir, FPS, true, true, clock.clone())?;
        Ok(Box::new(FaultySource::new(replay, faults, clock.clone())) as Box<dyn RgbdSource>)
    });
    let stop = tokio_util::sync::CancellationToken::new();
    let (tx, rx) = std::sync::mpsc::channel();
    let opts = superpose::daemon::RunOptions {
        listen: Some("127.0.0.1:0".parse()?),
        source: Some(factory),
        stop: Some(stop.clone()),
        bound: Some(tx),
        clock: None,
        ..Default::default()
    };
    let daemon = std::thread::spawn(move || superpose::daemon::run(&config, opts));
    let addr = rx.recv_timeout(Duration::from_secs(60))?;

    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    let errors = Arc::new(AtomicU64::new(0));
    let reads = Arc::new(AtomicU64::new(0));
    let (windows, still, rss_1min, rss_end) = rt.block_on(async {
        let mut clients = Vec::new();
        for _ in 0..CLIENTS {
            let (errors, reads) = (errors.clone(), reads.clone());
            clients.push(tokio::spawn(async move {
                let mut ctx = tcp::connect(addr).await?;
                let mut tick = tokio::time::interval(Duration::from_millis(50));
                while start.elapsed() < run {
                    tick.tick().await;
                    match ctx.read_holding_registers(0, 39).await {
                        Ok(Ok(_)) => reads.fetch_add(1, Ordering::Relaxed),
                        _ => errors.fetch_add(1, Ordering::Relaxed),
                    };
                }
                Ok::<_, anyhow::Error>(())
            }));
        }
        let mut ctx = tcp::connect(addr).await?;
        let mut windows: Vec<Window> = (0..(run.as_secs() / 60) as usize)
            .map(|_| Window::default())
            .collect();
        let (mut last_hb, mut hb_at, mut still) = (None, Instant::now(), Duration::ZERO);
        let mut rss_1min = None;
        let mut trend = Vec::new();
        let mut tick = tokio::time::interval(Duration::from_millis(20));
        while start.elapsed() < run {
            tick.tick().await;
            let Ok(Ok(r)) = ctx.read_holding_registers(0, 39).await else {
                errors.fetch_add(1, Ordering::Relaxed);
                continue;
            };
            let now = Instant::now();
            if last_hb != Some(r[0]) {
                last_hb = Some(r[0]);
                hb_at = now;
            } else if start.elapsed() > Duration::from_secs(10) {
                // After start-up (the first registration).
                still = still.max(now - hb_at);
            }
            if rss_1min.is_none() && start.elapsed() >= every {
                rss_1min = Some(rss_mb());
            }
            if start.elapsed() >= every * trend.len() as u32 {
                trend.push(rss_mb());
            }
            // Fault k is injected at (k + 1) minutes; its window runs to the next one.
            let e = start.elapsed();
            let k = (e.as_secs_f64() / every.as_secs_f64()).floor() as usize;
            if k >= 1 && k <= windows.len() {
                let w = &mut windows[k - 1];
                let (code, valid) = (r[3], r[1] & 8 != 0);
                if code != 0 {
                    w.codes.insert(code);
                    w.shown_at.get_or_insert(e - every * k as u32);
                } else if valid && w.shown_at.is_some() {
                    w.cleared = true;
                }
            }
        }
        for c in clients {
            c.await??;
        }
        let trend: Vec<String> = trend.iter().map(|m| format!("{m:.1}")).collect();
        println!("resident memory each minute, MB: {}", trend.join(" "));
        Ok::<_, anyhow::Error>((windows, still, rss_1min.unwrap_or(f64::NAN), rss_mb()))
    })?;
    stop.cancel();
    let joined = daemon.join();

    let mut ok = true;
    let growth = rss_end - rss_1min;
    println!(
        "soak: {minutes} min, {} reads by {CLIENTS} clients + monitor, {} Modbus errors",
        reads.load(Ordering::Relaxed),
        errors.load(Ordering::Relaxed)
    );
    println!(
        "resident memory: {rss_1min:.1} MB after the first minute, {rss_end:.1} MB at the end: growth {growth:+.1} MB (goal ≤ 5)"
    );
    println!(
        "heartbeat: longest still {:.2} s (goal ≤ 1.5)",
        still.as_secs_f64()
    );
    ok &= growth <= 5.0 && still <= Duration::from_millis(1500);
    ok &= errors.load(Ordering::Relaxed) == 0;
    for (k, w) in windows.iter().enumerate() {
        if every * (k as u32 + 1) >= run {
            continue;
        }
        let (what, want) = fault_kind(k);
        let shown = w.codes.contains(&want);
        println!(
            "fault {:2} at {:2} min, {what}: codes {:?} (want {want}){}, {}",
            k + 1,
            k + 1,
            w.codes,
            w.shown_at
                .map(|t| format!(" from +{:.1} s", t.as_secs_f64()))
                .unwrap_or_default(),
            if w.cleared {
                "cleared (error 0, pose valid)"
            } else {
                "NOT cleared"
            }
        );
        ok &= shown && w.cleared;
    }
    let n = panics.load(Ordering::SeqCst);
    let daemon_ok = matches!(joined, Ok(Ok(())));
    println!(
        "panics: {n}; daemon stopped {}",
        if daemon_ok {
            "cleanly"
        } else {
            "with an error"
        }
    );
    ok &= n == 0 && daemon_ok;
    println!("{}", if ok { "soak: PASS" } else { "soak: FAIL" });
    std::process::exit(if ok { 0 } else { 1 });
}
