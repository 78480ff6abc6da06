//! `[web]`: the operator's page, `/metrics` and `/healthz` (off unless `listen` is given).

use std::net::SocketAddr;

use super::ConfigError;
use super::check::Checker;
use super::raw::RawWeb;

/// `[web]`, checked. Writes (enroll, re-register, forget) are allowed from the addresses of
/// `[modbus] write_allow`, the same rule as the command block.
#[derive(Clone, Debug, PartialEq)]
pub struct WebConfig {
    /// Where the page is served; `None`: no web server (`superpose run --web` overrides).
    pub listen: Option<SocketAddr>,
    /// Most HTTP connections at once; more wait in the kernel's backlog.
    pub max_clients: usize,
}

/// Default of `max_clients`: a few operators' browsers (each keeps two to six connections)
/// and a Prometheus scraper.
pub const MAX_CLIENTS: usize = 16;

const S: &str = "web";

pub(super) fn check(ck: &Checker, w: &RawWeb) -> Result<WebConfig, ConfigError> {
    let listen = w
        .listen
        .as_ref()
        .map(|text| {
            text.parse::<SocketAddr>()
                .map_err(|_| ck.err(S, "listen", format!("{text:?} is not ADDR:PORT")))
        })
        .transpose()?;
    let max_clients = ck.in_range(
        S,
        "max_clients",
        w.max_clients.unwrap_or(MAX_CLIENTS) as f64,
        1.0,
        64.0,
    )? as usize;
    Ok(WebConfig {
        listen,
        max_clients,
    })
}
