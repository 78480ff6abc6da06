//! `hw-sim plc`: a simulated PLC. It polls the register map over Modbus TCP the way a PLC
//! program would and checks the contract: the heartbeat advances, the result sequence never
//! goes back, the float block and the integer mirror agree, and a command round trip (write
//! 200–202, bump 203, wait for 210 to follow, read 211) completes.

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use superpose::plc::registers::{Decoded, WordOrder};
use tokio_modbus::prelude::*;

/// What to do.
#[derive(Clone, Debug)]
pub struct PlcOptions {
    /// The appliance.
    pub addr: SocketAddr,
    /// Polls per second.
    pub hz: f64,
    /// How long to poll.
    pub seconds: f64,
    /// 32-bit word order the appliance is configured with.
    pub word_order: WordOrder,
    /// Command to send at the end: `Some((code, x, y))` (1 re-register, 2 enroll at x, y).
    pub command: Option<(u16, u16, u16)>,
}

/// What it saw.
#[derive(Clone, Debug, Default)]
pub struct PlcReport {
    /// Successful polls.
    pub reads: usize,
    /// Failed polls (exceptions, timeouts).
    pub errors: usize,
    /// The heartbeat changed during the run.
    pub heartbeat_advanced: bool,
    /// The result sequence never went back.
    pub sequence_monotonic: bool,
    /// Every poll's float block agreed with its integer mirror (pairs of the same result).
    pub blocks_agree: bool,
    /// Polls where both blocks belonged to the same result and were compared.
    pub compared: usize,
    /// The command round trip: (sequence written, result register), if one was sent and
    /// acknowledged.
    pub command: Option<(u16, u16)>,
    /// The last decoded registers.
    pub last: Option<Decoded>,
}

impl PlcReport {
    /// Whether every check passed.
    pub fn ok(&self, expect_command: bool) -> bool {
        self.reads > 0
            && self.errors == 0
            && self.heartbeat_advanced
            && self.sequence_monotonic
            && self.blocks_agree
            && (!expect_command || self.command.is_some())
    }
}

/// Polls and checks, printing one line per second to `log`.
pub async fn run(
    opts: &PlcOptions,
    log: &mut (dyn std::io::Write + Send),
) -> anyhow::Result<PlcReport> {
    let mut ctx = tcp::connect(opts.addr).await?;
    let mut report = PlcReport {
        sequence_monotonic: true,
        blocks_agree: true,
        ..PlcReport::default()
    };
    let period = Duration::from_secs_f64(1.0 / opts.hz.clamp(0.1, 1000.0));
    let end = Instant::now() + Duration::from_secs_f64(opts.seconds.max(0.0));
    let (mut first_hb, mut last_seq, mut last_print) =
        (None, None::<u32>, Instant::now() - Duration::from_secs(2));
    while Instant::now() < end {
        let result = tokio::time::timeout(Duration::from_secs(2), async {
            let r = ctx.read_holding_registers(0, 35).await??;
            let m = ctx.read_holding_registers(100, 16).await??;
            Ok::<_, anyhow::Error>((r, m))
        })
        .await;
        match result {
            Ok(Ok((r, m))) => {
                let Some(d) = Decoded::from_registers(&r, &m, opts.word_order) else {
                    report.errors += 1;
                    continue;
                };
                report.reads += 1;
                let hb = *first_hb.get_or_insert(d.heartbeat);
                report.heartbeat_advanced |= d.heartbeat != hb;
                if let Some(prev) = last_seq
                    && d.result_seq < prev
                {
                    report.sequence_monotonic = false;
                }
                last_seq = Some(d.result_seq);
                // The two blocks come from two requests, so a new result may land between
                // them; compare only pairs of the same result (as a PLC program should).
                if d.result_seq as u16 == d.result_seq_low {
                    report.blocks_agree &= d.blocks_agree();
                    report.compared += 1;
                }
                if last_print.elapsed() >= Duration::from_secs(1) {
                    last_print = Instant::now();
                    writeln!(
                        log,
                        "hb {:5} status {:#011b} state {} err {} seq {:8} frame {:8} xyz [{:8.2} {:8.2} {:8.2}] mm  rpy [{:7.2} {:7.2} {:7.2}] deg  conf {:.3}",
                        d.heartbeat,
                        d.status_bits,
                        d.state,
                        d.error_code,
                        d.result_seq,
                        d.frame_seq,
                        d.xyz_mm[0],
                        d.xyz_mm[1],
                        d.xyz_mm[2],
                        d.euler_deg[0],
                        d.euler_deg[1],
                        d.euler_deg[2],
                        d.confidence
                    )?;
                }
                report.last = Some(d);
            }
            _ => report.errors += 1,
        }
        tokio::time::sleep(period).await;
    }
    if let Some((code, x, y)) = opts.command {
        let seq = ctx.read_holding_registers(203, 1).await??[0].wrapping_add(1);
        ctx.write_multiple_registers(200, &[code, x, y]).await??;
        ctx.write_single_register(203, seq).await??;
        let deadline = Instant::now() + Duration::from_secs(10);
        while Instant::now() < deadline {
            let r = ctx.read_holding_registers(210, 2).await??;
            // 211 = 1 means still busy.
            if r[0] == seq && r[1] != 1 {
                report.command = Some((seq, r[1]));
                writeln!(log, "command {code} (sequence {seq}): result {}", r[1])?;
                break;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        if report.command.is_none() {
            writeln!(
                log,
                "command {code} (sequence {seq}): no acknowledgement within 10 s"
            )?;
        }
    }
    writeln!(
        log,
        "plc: {} reads, {} errors, heartbeat {}, sequence {}, float/int blocks {}",
        report.reads,
        report.errors,
        if report.heartbeat_advanced {
            "advancing"
        } else {
            "STUCK"
        },
        if report.sequence_monotonic {
            "monotonic"
        } else {
            "WENT BACK"
        },
        if report.blocks_agree {
            "agree"
        } else {
            "DISAGREE"
        }
    )?;
    Ok(report)
}

/// What `hw-sim plc --pick-cycles N` saw.
#[derive(Clone, Debug, Default)]
pub struct PickReport {
    /// Cycles completed (trigger, every part read, "next" past the last).
    pub cycles: usize,
    /// Contract violations: a timeout, a wrong id, a part without the valid bit, a robot
    /// block or pick of another result, an index or count that does not add up, an exception.
    pub errors: usize,
    /// Parts read over all cycles.
    pub parts: usize,
    /// Cycles that found no part (outcome 2 at once).
    pub empty: usize,
    /// Trigger times the appliance reported (register 186), ms.
    pub trigger_ms: Vec<u16>,
}

/// How long a pick cycle's command may take (a trigger included).
const COMMAND_WAIT: Duration = Duration::from_secs(30);

/// One command of a pick cycle: `values` written at 200 with the next sequence in 203
/// (`values[..3]` before it, the rest after it: the trigger id in 204), then 210 polled until it
/// follows; register 211, or `None` when it did not within [`COMMAND_WAIT`].
async fn command(
    ctx: &mut tokio_modbus::client::Context,
    seq: &mut u16,
    values: &[u16],
) -> anyhow::Result<Option<u16>> {
    *seq = seq.wrapping_add(1);
    let mut v = values.to_vec();
    v.insert(3, *seq);
    ctx.write_multiple_registers(200, &v).await??;
    let t0 = Instant::now();
    loop {
        let r = ctx.read_holding_registers(210, 2).await??;
        if r[0] == *seq && r[1] != 1 {
            return Ok(Some(r[1]));
        }
        if t0.elapsed() > COMMAND_WAIT {
            return Ok(None);
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// Runs `cycles` pick cycles against the appliance: trigger mode (command 11); per cycle a
/// trigger with a fresh id (9, id in 204), wait for done with that id, then for every part:
/// the pose valid, the robot block's and the pick's sequence equal to the result's, the index
/// counting up, the pickability not rising; command 10; past the last part outcome 2 and the
/// valid bit cleared. At the end, continuous mode again (12) if it was on before.
pub async fn pick_cycles(
    opts: &PlcOptions,
    cycles: usize,
    log: &mut (dyn std::io::Write + Send),
) -> anyhow::Result<PickReport> {
    use superpose::plc::decode::{TriggerDecoded, get_u32};
    let mut ctx = tcp::connect(opts.addr).await?;
    let order = opts.word_order;
    let mut report = PickReport::default();
    let mut seq = ctx.read_holding_registers(203, 1).await??[0];
    let was_continuous = ctx.read_holding_registers(180, 1).await??[0] & (1 << 4) == 0;
    if command(&mut ctx, &mut seq, &[11, 0, 0]).await? != Some(0) {
        writeln!(log, "pick: trigger mode (command 11) refused")?;
        report.errors += 1;
        return Ok(report);
    }
    for cycle in 0..cycles {
        let id = (cycle as u16).wrapping_mul(7).wrapping_add(101);
        let result = command(&mut ctx, &mut seq, &[9, 0, 0, id]).await?;
        let t = ctx.read_holding_registers(180, 7).await??;
        let Some(t) = TriggerDecoded::from_registers(&t) else {
            report.errors += 1;
            continue;
        };
        if result != Some(0) || !t.done() || t.id != id {
            writeln!(
                log,
                "pick: cycle {cycle}: trigger {id}: result {result:?}, block {t:?}"
            )?;
            report.errors += 1;
            continue;
        }
        report.trigger_ms.push(t.time_ms);
        if t.outcome == 2 {
            report.empty += 1;
        }
        let mut ok = true;
        let mut last_pick = u16::MAX;
        for k in 0..t.found {
            let r = ctx.read_holding_registers(0, 35).await??;
            let robot = ctx.read_holding_registers(120, 70).await??;
            let b = TriggerDecoded::from_registers(&robot[60..]).unwrap_or(t);
            let result_seq = get_u32(&r, 4, order);
            let valid = r[1] & (1 << 3) != 0;
            // The robot block and the pick name the result they belong to (0 without them).
            let same = |at: usize| {
                let s = get_u32(&robot, at - 120, order);
                s == 0 || s == result_seq
            };
            if !valid
                || b.index != k + 1
                || b.pickability_permille > last_pick
                || !same(120)
                || !same(140)
            {
                writeln!(
                    log,
                    "pick: cycle {cycle}: part {}: valid {valid}, block {b:?}, result {result_seq}",
                    k + 1
                )?;
                ok = false;
            }
            last_pick = b.pickability_permille;
            report.parts += 1;
            if command(&mut ctx, &mut seq, &[10, 0, 0, id]).await? != Some(0) {
                ok = false;
            }
        }
        let r = ctx.read_holding_registers(0, 2).await??;
        let b = TriggerDecoded::from_registers(&ctx.read_holding_registers(180, 7).await??);
        if r[1] & (1 << 3) != 0 || b.is_none_or(|b| b.outcome != 2 || b.index != 0) {
            writeln!(
                log,
                "pick: cycle {cycle}: past the last part: status {:#b}, block {b:?}",
                r[1]
            )?;
            ok = false;
        }
        if ok {
            report.cycles += 1;
        } else {
            report.errors += 1;
        }
    }
    if was_continuous && command(&mut ctx, &mut seq, &[12, 0, 0]).await? != Some(0) {
        report.errors += 1;
    }
    let mut ms = report.trigger_ms.clone();
    ms.sort_unstable();
    writeln!(
        log,
        "pick: {} of {cycles} cycles, {} errors, {} parts ({} empty triggers), trigger p50 {} ms",
        report.cycles,
        report.errors,
        report.parts,
        report.empty,
        ms.get(ms.len() / 2).copied().unwrap_or(0)
    )?;
    Ok(report)
}
