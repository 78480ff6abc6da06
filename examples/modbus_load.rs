//! Load on the Modbus server: N clients poll the result block at F Hz for S seconds; prints
//! read latency percentiles and errors. Without `--addr` a server runs in this process with a
//! stand-in pipeline publishing 30 results a second; with `--addr HOST:PORT` the clients poll a
//! running daemon, and the capture → publish latency the daemon reports (register 32) is
//! collected once per new result and printed too, with the pipeline's rate and dropped frames
//! over the run from the frame counters (registers 35–38) — measured in the same run as the
//! read latency (`scripts/daemon_load.sh`).
//!
//! `cargo run --release --example modbus_load -- [CLIENTS] [HZ] [SECONDS] [--addr HOST:PORT]`
//! (default 64 100 60).

use std::sync::Arc;
use std::time::{Duration, Instant};

use superpose::plc::registers::{InputImage, Snapshot, WordOrder};
use superpose::plc::server::{PlcState, ServerSettings, serve};
use tokio_modbus::prelude::*;

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> anyhow::Result<()> {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let external: Option<std::net::SocketAddr> = argv
        .iter()
        .position(|a| a == "--addr")
        .and_then(|i| argv.get(i + 1))
        .map(|a| a.parse())
        .transpose()?;
    let args: Vec<f64> = argv.iter().filter_map(|a| a.parse().ok()).collect();
    let clients = args.first().copied().unwrap_or(64.0) as usize;
    let hz = args.get(1).copied().unwrap_or(100.0);
    let seconds = args.get(2).copied().unwrap_or(60.0);
    let state = Arc::new(PlcState::new(InputImage::encode(
        &Snapshot::default(),
        WordOrder::Big,
    )));
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
    let addr = external.unwrap_or(listener.local_addr()?);
    let settings = ServerSettings {
        max_clients: clients + 4,
        ..ServerSettings::default()
    };
    if external.is_none() {
        tokio::spawn(serve(
            listener,
            state.clone(),
            settings,
            std::future::pending(),
        ));
    }
    // The stand-in pipeline: 30 results per second.
    let st = state.clone();
    let stand_in = external.is_none();
    tokio::spawn(async move {
        if !stand_in {
            return;
        }
        let mut seq = 0u32;
        loop {
            seq += 1;
            st.publish(InputImage::encode(
                &Snapshot {
                    result_seq: seq,
                    heartbeat: (seq / 30) as u16,
                    ..Snapshot::default()
                },
                WordOrder::Big,
            ));
            tokio::time::sleep(Duration::from_millis(33)).await;
        }
    });
    let counters = |r: &[u16]| {
        (
            ((r[35] as u32) << 16) | r[36] as u32,
            ((r[37] as u32) << 16) | r[38] as u32,
        )
    };
    let start_counters = if external.is_some() {
        let mut ctx = tcp::connect(addr).await?;
        let r = ctx.read_holding_registers(0, 50).await??;
        Some((Instant::now(), counters(&r)))
    } else {
        None
    };
    let end = Instant::now() + Duration::from_secs_f64(seconds);
    let mut tasks = Vec::new();
    let period = Duration::from_secs_f64(1.0 / hz);
    let phase_locked = argv.iter().any(|a| a == "--phase-locked");
    let first_tick = tokio::time::Instant::now() + Duration::from_millis(100);
    for i in 0..clients {
        // Independent PLCs poll at the same rate but not in the same microsecond: client i
        // starts i/clients of a period after the first. `--phase-locked` sends all 64 in one
        // burst each period (the worst case, and how this tool measured before).
        let offset = if phase_locked {
            Duration::ZERO
        } else {
            period.mul_f64(i as f64 / clients as f64)
        };
        tasks.push(tokio::spawn(async move {
            let mut ctx = tcp::connect(addr).await?;
            let mut lat = Vec::new();
            let mut pipeline = Vec::new();
            let mut last_seq = None;
            let mut errors = 0usize;
            let mut tick = tokio::time::interval_at(first_tick + offset, period);
            while Instant::now() < end {
                tick.tick().await;
                let t0 = Instant::now();
                match ctx.read_holding_registers(0, 50).await {
                    Ok(Ok(r)) if r.len() == 50 => {
                        lat.push(t0.elapsed().as_secs_f64() * 1e3);
                        let seq = ((r[4] as u32) << 16) | r[5] as u32;
                        if last_seq.is_some_and(|s| s != seq) && r[1] & 8 != 0 {
                            // A new valid result: its capture → publish latency (0.1 ms).
                            pipeline.push(r[32] as f64 / 10.0);
                        }
                        last_seq = Some(seq);
                    }
                    _ => errors += 1,
                }
            }
            Ok::<_, anyhow::Error>((lat, pipeline, errors))
        }));
    }
    let (mut all, mut errors) = (Vec::new(), 0);
    let mut pipeline = Vec::new();
    for (i, t) in tasks.into_iter().enumerate() {
        let (lat, p, e) = t.await??;
        all.extend(lat);
        if i == 0 {
            // One client's view of the results (the others see the same ones).
            pipeline = p;
        }
        errors += e;
    }
    all.sort_by(f64::total_cmp);
    let p = |q: f64| all[((all.len() - 1) as f64 * q) as usize];
    println!(
        "{clients} clients × {hz} Hz × {seconds} s: {} reads, {errors} errors; read latency p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms",
        all.len(),
        p(0.5),
        p(0.99),
        all[all.len() - 1]
    );
    if let Some((t0, (processed0, dropped0))) = start_counters {
        let mut ctx = tcp::connect(addr).await?;
        let r = ctx.read_holding_registers(0, 50).await??;
        let (processed, dropped) = counters(&r);
        let dt = t0.elapsed().as_secs_f64();
        let frames = processed.wrapping_sub(processed0);
        println!(
            "pipeline over the same {dt:.0} s: {frames} frames processed ({:.1} fps), {} camera frames dropped",
            frames as f64 / dt,
            dropped.wrapping_sub(dropped0)
        );
    }
    if external.is_some() && !pipeline.is_empty() {
        pipeline.sort_by(f64::total_cmp);
        let q = |x: f64| pipeline[((pipeline.len() - 1) as f64 * x) as usize];
        println!(
            "daemon capture → publish latency (register 32) over {} results: p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms",
            pipeline.len(),
            q(0.5),
            q(0.99),
            pipeline[pipeline.len() - 1]
        );
    }
    Ok(())
}
