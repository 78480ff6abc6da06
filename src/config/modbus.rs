//! `[modbus]`: where the server listens, its word order, and the server's settings.

use std::net::{IpAddr, SocketAddr};
use std::time::Duration;

use super::ConfigError;
use super::check::Checker;
use super::raw::RawModbus;
use crate::plc::registers::WordOrder;
use crate::plc::server::ServerSettings;

/// `[modbus]`, checked.
#[derive(Clone, Debug, PartialEq)]
pub struct ModbusConfig {
    /// Listen address.
    pub listen: SocketAddr,
    /// 32-bit word order.
    pub word_order: WordOrder,
    /// Clients, idle timeout, write permission, unit id.
    pub server: ServerSettings,
    /// Real-time (FIFO) priority of the server's thread, 1–99; 0 leaves it in the normal
    /// class. Refused (no `CAP_SYS_NICE`, no `LimitRTPRIO`): a warning, and the server runs
    /// at normal priority.
    pub realtime_priority: u8,
}

/// Default of `realtime_priority`: above every normal thread, below the kernel's own
/// real-time threads (50 for threaded interrupts).
pub const REALTIME_PRIORITY: u8 = 10;

const S: &str = "modbus";

pub(super) fn check(ck: &Checker, m: &RawModbus) -> Result<ModbusConfig, ConfigError> {
    let d = ServerSettings::default();
    let listen_text = m.listen.clone().unwrap_or_else(|| "0.0.0.0:502".into());
    let listen: SocketAddr = listen_text
        .parse()
        .map_err(|_| ck.err(S, "listen", format!("{listen_text:?} is not ADDR:PORT")))?;
    let word_order =
        match ck.choice(S, "word_order", m.word_order.as_deref(), &["big", "little"])? {
            "little" => WordOrder::Little,
            _ => WordOrder::Big,
        };
    let max_clients = ck.in_range(
        S,
        "max_clients",
        m.max_clients.unwrap_or(d.max_clients) as f64,
        1.0,
        256.0,
    )? as usize;
    let idle = ck.in_range(
        S,
        "idle_timeout_s",
        m.idle_timeout_s.unwrap_or(d.idle_timeout.as_secs_f64()),
        0.5,
        86_400.0,
    )?;
    let write_allow = match &m.write_allow {
        None => d.write_allow,
        Some(list) => list
            .iter()
            .map(|a| {
                a.parse::<IpAddr>()
                    .map_err(|_| ck.err(S, "write_allow", format!("{a:?} is not an IP address")))
            })
            .collect::<Result<Vec<_>, _>>()?,
    };
    let realtime_priority = ck.in_range(
        S,
        "realtime_priority",
        f64::from(m.realtime_priority.unwrap_or(REALTIME_PRIORITY)),
        0.0,
        99.0,
    )? as u8;
    Ok(ModbusConfig {
        listen,
        word_order,
        realtime_priority,
        server: ServerSettings {
            write_allow,
            max_clients,
            idle_timeout: Duration::from_secs_f64(idle),
            unit_id: m.unit_id.unwrap_or(d.unit_id),
        },
    })
}
