//! The Modbus server on a loopback port and raw frames on the wire: the harness of the server
//! tests (`tests/modbus.rs`), of the randomised frame pass (`tests/fuzz.rs`) and of the
//! cargo-fuzz target (`fuzz/`).

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::Arc;
use std::time::Duration;

use nalgebra::{UnitQuaternion, Vector3};
use superpose::geometry::PoseCo;
use superpose::plc::registers::{InputImage, Snapshot, State, Status, WordOrder};
use superpose::plc::server::{PlcState, ServerSettings, serve};

/// A tracking result with sequence `seq` (a pose at 12.5, 0, 450 mm).
pub fn snapshot(seq: u32) -> Snapshot {
    Snapshot {
        heartbeat: 3,
        status: Status {
            camera_ok: true,
            pose_valid: true,
            tracking: true,
            ..Status::default()
        },
        state: State::Tracking,
        result_seq: seq,
        pose: Some(PoseCo::from_parts(
            UnitQuaternion::identity(),
            Vector3::new(0.0125, 0.0, 0.45),
        )),
        confidence: 0.9,
        ..Snapshot::default()
    }
}

/// Starts a server on 127.0.0.1:0 in its own runtime thread; returns its address and state.
pub fn start(settings: ServerSettings) -> (SocketAddr, Arc<PlcState>) {
    let state = Arc::new(PlcState::new(InputImage::encode(
        &snapshot(1),
        WordOrder::Big,
    )));
    let (tx, rx) = std::sync::mpsc::channel();
    let st = state.clone();
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async move {
            let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
            tx.send(listener.local_addr().unwrap()).unwrap();
            serve(listener, st, settings, std::future::pending())
                .await
                .unwrap();
        });
    });
    (rx.recv().unwrap(), state)
}

/// Sends raw bytes and returns what came back within `wait` (empty if closed or silent).
pub fn raw(addr: SocketAddr, bytes: &[u8], wait: Duration) -> Vec<u8> {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(wait)).unwrap();
    let _ = s.write_all(bytes);
    let mut buf = vec![0u8; 512];
    match s.read(&mut buf) {
        Ok(n) => buf[..n].to_vec(),
        Err(_) => Vec::new(),
    }
}

/// A Modbus TCP frame: MBAP header (transaction, protocol, length, unit) and the PDU.
pub fn mbap(tid: u16, proto: u16, len: u16, unit: u8, pdu: &[u8]) -> Vec<u8> {
    let mut v = Vec::new();
    v.extend_from_slice(&tid.to_be_bytes());
    v.extend_from_slice(&proto.to_be_bytes());
    v.extend_from_slice(&len.to_be_bytes());
    v.push(unit);
    v.extend_from_slice(pdu);
    v
}

/// Panics unless the server still answers a well-formed read.
pub fn healthy(addr: SocketAddr) {
    // A well-formed FC04 read of register 0 still gets its answer.
    let reply = raw(
        addr,
        &mbap(9, 0, 6, 1, &[0x04, 0, 0, 0, 1]),
        Duration::from_secs(2),
    );
    assert_eq!(
        &reply[..2],
        &[0, 9],
        "server answers after malformed traffic: {reply:?}"
    );
    assert_eq!(reply[7], 0x04);
}
