//! `[mqtt]`: results and state changes published to a broker (off unless `broker` is given).

use std::time::Duration;

use super::ConfigError;
use super::check::Checker;
use super::raw::RawMqtt;

/// `[mqtt]`, checked.
#[derive(Clone, Debug, PartialEq)]
pub struct MqttConfig {
    /// The broker's host.
    pub host: String,
    /// Its port.
    pub port: u16,
    /// Topics are `<topic_prefix>/<cell_id>/{result,state,status}`.
    pub topic_prefix: String,
    /// This appliance's name on the line (its topics, its client id).
    pub cell_id: String,
    /// 0 (at most once) or 1 (at least once).
    pub qos: u8,
    /// Messages kept while the broker is away (more are dropped, and counted).
    pub queue: usize,
    /// MQTT keep-alive.
    pub keep_alive: Duration,
    /// The broker account: user name and password (from `password_file`, its first line).
    pub credentials: Option<(String, String)>,
}

/// Default of `queue`: 10 s of results at 30 fps.
pub const QUEUE: usize = 300;

const S: &str = "mqtt";

/// A topic level: 1–64 of `[A-Za-z0-9_-]` (no `/`, `+`, `#`).
fn level_ok(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 64
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

pub(super) fn check(ck: &Checker, m: &Option<RawMqtt>) -> Result<Option<MqttConfig>, ConfigError> {
    let Some(m) = m else { return Ok(None) };
    let (host, port) = match m.broker.rsplit_once(':') {
        Some((h, p)) if !h.is_empty() => (
            h.to_string(),
            p.parse::<u16>().map_err(|_| {
                ck.err(
                    S,
                    "broker",
                    format!("{:?}: the port is not 1-65535", m.broker),
                )
            })?,
        ),
        _ => (m.broker.clone(), 1883),
    };
    if host.is_empty() || port == 0 {
        return Err(ck.err(S, "broker", format!("{:?} is not HOST[:PORT]", m.broker)));
    }
    let topic_prefix = m.topic_prefix.clone().unwrap_or_else(|| "superpose".into());
    if !topic_prefix.split('/').all(level_ok) {
        return Err(ck.err(
            S,
            "topic_prefix",
            format!("{topic_prefix:?}: levels of [A-Za-z0-9_-], separated by /"),
        ));
    }
    let cell_id = m.cell_id.clone().unwrap_or_else(|| "cell-1".into());
    if !level_ok(&cell_id) {
        return Err(ck.err(S, "cell_id", format!("{cell_id:?}: 1-64 of [A-Za-z0-9_-]")));
    }
    let qos = ck.in_range(S, "qos", f64::from(m.qos.unwrap_or(1)), 0.0, 1.0)? as u8;
    let queue = ck.in_range(S, "queue", m.queue.unwrap_or(QUEUE) as f64, 1.0, 100_000.0)? as usize;
    let keep_alive = ck.in_range(
        S,
        "keep_alive_s",
        m.keep_alive_s.unwrap_or(5.0),
        1.0,
        3600.0,
    )?;
    let credentials = match (&m.username, &m.password_file) {
        (None, None) => None,
        (None, Some(_)) => {
            return Err(ck.err(S, "password_file", "needs username (the broker account)"));
        }
        (Some(u), _) if u.is_empty() || u.contains(char::is_whitespace) => {
            return Err(ck.err(S, "username", format!("{u:?} is not a user name")));
        }
        (Some(u), None) => Some((u.clone(), String::new())),
        (Some(u), Some(f)) => {
            let text = ck.secret(S, "password_file", f)?;
            let password = text
                .lines()
                .next()
                .unwrap_or_default()
                .trim_end_matches('\r');
            if password.is_empty() {
                return Err(ck.err(
                    S,
                    "password_file",
                    format!(
                        "{}: the first line (the password) is empty",
                        ck.resolve(f).display()
                    ),
                ));
            }
            Some((u.clone(), password.to_string()))
        }
    };
    Ok(Some(MqttConfig {
        host,
        port,
        topic_prefix,
        cell_id,
        qos,
        queue,
        keep_alive: Duration::from_secs_f64(keep_alive),
        credentials,
    }))
}
