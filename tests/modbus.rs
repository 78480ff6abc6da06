//! The Modbus TCP server with a real client (tokio-modbus) and with raw malformed traffic.

mod common;

mod inputs;

use std::io::{Read, Write};
use std::net::TcpStream;
use std::process::Command as Process;
use std::time::{Duration, Instant};

use inputs::modbus::{healthy, mbap, raw, snapshot, start};
use superpose::plc::registers::{Command, InputImage, WordOrder};
use superpose::plc::server::ServerSettings;
use tokio_modbus::prelude::*;

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
}

#[test]
fn reads_writes_and_exceptions_with_tokio_modbus() {
    let (addr, state) = start(ServerSettings::default());
    rt().block_on(async {
        let mut ctx = tcp::connect(addr).await.unwrap();
        let r = ctx.read_input_registers(0, 35).await.unwrap().unwrap();
        assert_eq!((r[1], r[2], r[5]), (0b1_1001, 4, 1));
        assert_eq!(f32::from_bits(((r[10] as u32) << 16) | r[11] as u32), 12.5);
        assert_eq!(
            ctx.read_holding_registers(0, 35).await.unwrap().unwrap(),
            r,
            "FC03 = FC04"
        );
        let m = ctx.read_input_registers(100, 16).await.unwrap().unwrap();
        assert_eq!(((m[0] as i32) << 16) | m[1] as i32, 12_500);
        // A new result: the next read sees it whole.
        state.publish(InputImage::encode(&snapshot(2), WordOrder::Big));
        assert_eq!(
            ctx.read_input_registers(4, 2).await.unwrap().unwrap(),
            vec![0, 2]
        );
        // Command handshake from an allowed address (127.0.0.1).
        ctx.write_multiple_registers(200, &[2, 320, 240])
            .await
            .unwrap()
            .unwrap();
        ctx.write_single_register(203, 7).await.unwrap().unwrap();
        assert_eq!(
            state.with_commands(|c| c.take_pending()),
            Some(Command::Enroll { x: 320, y: 240 })
        );
        assert_eq!(
            ctx.read_holding_registers(210, 1).await.unwrap().unwrap(),
            vec![7]
        );
        // Exceptions: 02 for addresses, 03 for quantities, 02 for writes outside 200–203.
        assert_eq!(
            ctx.read_input_registers(40, 20).await.unwrap(),
            Err(ExceptionCode::IllegalDataAddress)
        );
        assert_eq!(
            ctx.read_input_registers(0, 126).await.unwrap(),
            Err(ExceptionCode::IllegalDataValue)
        );
        assert_eq!(
            ctx.read_input_registers(200, 2).await.unwrap(),
            Err(ExceptionCode::IllegalDataAddress),
            "FC04 has no command block"
        );
        assert_eq!(
            ctx.write_single_register(10, 1).await.unwrap(),
            Err(ExceptionCode::IllegalDataAddress)
        );
        assert_eq!(
            ctx.write_single_register(210, 1).await.unwrap(),
            Err(ExceptionCode::IllegalDataAddress)
        );
        assert_eq!(
            ctx.read_coils(0, 1).await.unwrap(),
            Err(ExceptionCode::IllegalFunction)
        );
    });
}

#[test]
fn writes_from_outside_the_allow_list_are_refused() {
    let (addr, state) = start(ServerSettings {
        write_allow: vec![],
        ..ServerSettings::default()
    });
    rt().block_on(async {
        let mut ctx = tcp::connect(addr).await.unwrap();
        assert_eq!(
            ctx.write_single_register(203, 1).await.unwrap(),
            Err(ExceptionCode::IllegalFunction)
        );
        assert!(
            ctx.read_input_registers(0, 3).await.unwrap().is_ok(),
            "reads still work"
        );
    });
    assert_eq!(state.with_commands(|c| c.take_pending()), None);
}

#[test]
fn requests_for_another_unit_id_are_answered_as_a_gateway_would() {
    let (addr, _) = start(ServerSettings {
        unit_id: 3,
        ..ServerSettings::default()
    });
    rt().block_on(async {
        // Its own unit id, and 0 and 255 ("the device at this address"): served.
        for unit in [3, 0, 255] {
            let mut ctx = tcp::connect_slave(addr, Slave(unit)).await.unwrap();
            assert!(
                ctx.read_input_registers(0, 3).await.unwrap().is_ok(),
                "unit {unit}"
            );
        }
        // Another unit: exception 0B (gateway target device failed to respond), reads and
        // writes alike.
        let mut ctx = tcp::connect_slave(addr, Slave(1)).await.unwrap();
        assert_eq!(
            ctx.read_holding_registers(0, 3).await.unwrap(),
            Err(ExceptionCode::GatewayTargetDevice)
        );
        assert_eq!(
            ctx.write_single_register(203, 1).await.unwrap(),
            Err(ExceptionCode::GatewayTargetDevice)
        );
    });
}

#[test]
fn malformed_traffic_keeps_the_server_up() {
    let (addr, _) = start(ServerSettings {
        idle_timeout: Duration::from_millis(500),
        ..ServerSettings::default()
    });
    let short = Duration::from_millis(300);
    for len in [0u16, 1, 255, 65535] {
        raw(addr, &mbap(1, 0, len, 1, &[0x04, 0, 0, 0, 1]), short);
        healthy(addr);
    }
    raw(addr, &mbap(1, 7, 6, 1, &[0x04, 0, 0, 0, 1]), short); // wrong protocol id
    healthy(addr);
    for qty in [0u16, 126, 0x8000] {
        let q = qty.to_be_bytes();
        let reply = raw(addr, &mbap(2, 0, 6, 1, &[0x03, 0, 0, q[0], q[1]]), short);
        assert_eq!(
            reply.get(7..9),
            Some(&[0x83, 0x03][..]),
            "quantity {qty}: exception 03, got {reply:?}"
        );
        healthy(addr);
    }
    // FC16 announcing 0x8000 registers (tokio-modbus multiplies it by 2 as u16): exception 03,
    // as for any byte count that disagrees with the quantity.
    let reply = raw(
        addr,
        &mbap(3, 0, 8, 1, &[0x10, 0, 200, 0x80, 0x00, 0x00, 0x00]),
        short,
    );
    assert_eq!(reply.get(7..9), Some(&[0x90, 0x03][..]), "{reply:?}");
    healthy(addr);
    // FC15 announcing 200 coils with one byte of them (tokio-modbus indexed past the bytes
    // and panicked: found by fuzz/'s modbus target): exception 01, coils are not served.
    let reply = raw(
        addr,
        &mbap(3, 0, 7, 1, &[0x0F, 0, 5, 0, 200, 1, 0xFF]),
        short,
    );
    assert_eq!(reply.get(7..9), Some(&[0x8F, 0x01][..]), "{reply:?}");
    healthy(addr);
    // An unknown function code: exception 01.
    let reply = raw(addr, &mbap(4, 0, 2, 1, &[0x41]), short);
    assert_eq!(reply.get(7..9), Some(&[0xC1, 0x01][..]), "{reply:?}");
    // A truncated request the codec cannot decode (FC 0x2B without its MEI type): that
    // connection is dropped, the server carries on.
    raw(addr, &mbap(4, 0, 2, 1, &[0x2B]), short);
    healthy(addr);
    // Garbage.
    raw(addr, &[0xFF; 300], short);
    healthy(addr);
}

#[test]
fn silent_and_trickling_clients_are_closed_and_the_cap_evicts_the_idlest() {
    let (addr, _) = start(ServerSettings {
        idle_timeout: Duration::from_millis(400),
        max_clients: 2,
        ..ServerSettings::default()
    });
    // Connects and sends nothing: closed after the idle timeout.
    let mut silent = TcpStream::connect(addr).unwrap();
    silent
        .set_read_timeout(Some(Duration::from_secs(3)))
        .unwrap();
    let t0 = Instant::now();
    let mut buf = [0u8; 16];
    let n = silent.read(&mut buf).unwrap_or(0);
    assert_eq!(n, 0, "closed");
    assert!(
        t0.elapsed() < Duration::from_secs(2),
        "closed by the idle timeout"
    );
    // One byte every 100 ms never completes a request: closed too.
    let mut slow = TcpStream::connect(addr).unwrap();
    let frame = mbap(5, 0, 6, 1, &[0x04, 0, 0, 0, 1]);
    let t0 = Instant::now();
    let mut closed = false;
    for b in frame.iter().cycle().take(40) {
        if slow.write_all(&[*b]).is_err() {
            closed = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
        if t0.elapsed() > Duration::from_secs(3) {
            break;
        }
    }
    slow.set_read_timeout(Some(Duration::from_millis(500)))
        .unwrap();
    closed |= matches!(slow.read(&mut buf), Ok(0) | Err(_));
    assert!(closed, "a trickling client is closed");
    // The cap: two idle clients, a third arrives, the one idle longest is closed.
    let mut a = TcpStream::connect(addr).unwrap();
    std::thread::sleep(Duration::from_millis(50));
    let _b = TcpStream::connect(addr).unwrap();
    std::thread::sleep(Duration::from_millis(50));
    healthy(addr);
    a.set_read_timeout(Some(Duration::from_millis(300)))
        .unwrap();
    assert!(
        matches!(a.read(&mut buf), Ok(0)),
        "the oldest idle client was closed"
    );
}

#[test]
fn simulated_plc_checks_the_contract() {
    let (addr, state) = start(ServerSettings::default());
    // A stand-in for the pipeline: a new result every 50 ms, commands executed at once.
    let st = state.clone();
    std::thread::spawn(move || {
        for k in 2..200u32 {
            let mut s = snapshot(k);
            s.heartbeat = (k / 4) as u16;
            st.publish(InputImage::encode(&s, WordOrder::Big));
            st.with_commands(|c| {
                if c.take_pending().is_some() {
                    c.finish(superpose::plc::registers::CommandResult::Ok);
                }
            });
            std::thread::sleep(Duration::from_millis(50));
        }
    });
    let opts = hw_sim::plc::PlcOptions {
        addr,
        hz: 20.0,
        seconds: 1.5,
        word_order: WordOrder::Big,
        command: Some((2, 320, 240)),
    };
    let mut log = Vec::new();
    let report = rt().block_on(hw_sim::plc::run(&opts, &mut log)).unwrap();
    let log = String::from_utf8(log).unwrap();
    assert!(report.ok(true), "{report:?}\n{log}");
    assert_eq!(report.command.map(|c| c.1), Some(0), "command result ok");
    assert!(log.contains("heartbeat advancing"), "{log}");
}

#[test]
fn pymodbus_reads_and_writes_like_a_plc() {
    let (addr, state) = start(ServerSettings::default());
    let script = r#"
import json, struct, sys
from pymodbus.client import ModbusTcpClient
c = ModbusTcpClient("127.0.0.1", port=int(sys.argv[1]))
assert c.connect()
r = c.read_holding_registers(0, count=35, slave=1).registers
m = c.read_input_registers(100, count=16, slave=1).registers
x_mm = struct.unpack(">f", struct.pack(">HH", r[10], r[11]))[0]
x_um = struct.unpack(">i", struct.pack(">HH", m[0], m[1]))[0]
bad = c.read_input_registers(40, count=20, slave=1)
w = c.write_registers(200, [2, 320, 240], slave=1)
s = c.write_register(203, 5, slave=1)
print(json.dumps({"status": r[1], "state": r[2], "seq": (r[4] << 16) | r[5], "x_mm": x_mm, "x_um": x_um,
                  "bad_exception": bad.exception_code if bad.isError() else None, "write_ok": not w.isError() and not s.isError()}))
"#;
    let py = common::python();
    let out = Process::new(&py)
        .args(["-c", script, &addr.port().to_string()])
        .output()
        .unwrap_or_else(|e| {
            panic!(
                "{}: {e} (run scripts/setup.sh, or set SUPERPOSE_PYTHON)",
                py.display()
            )
        });
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["status"], 0b1_1001);
    assert_eq!(v["state"], 4);
    assert_eq!(v["seq"], 1);
    assert_eq!(v["x_mm"], 12.5);
    assert_eq!(v["x_um"], 12_500);
    assert_eq!(v["bad_exception"], 2, "exception 02 for the gap");
    assert_eq!(v["write_ok"], true);
    assert_eq!(
        state.with_commands(|c| c.take_pending()),
        Some(Command::Enroll { x: 320, y: 240 })
    );
}
