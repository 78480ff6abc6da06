//! `[opcua]`: the OPC UA server for a line's MES or SCADA (off unless `listen` is given).

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use super::ConfigError;
use super::check::Checker;
use super::raw::RawOpcua;

/// `[opcua]`, checked. Anonymous clients read; the methods (enroll, re-register, forget,
/// trigger, recipe) are for the users of `users_file`. Only signed and encrypted endpoints
/// (Basic256Sha256, Aes128-Sha256-RsaOaep) exist unless `allow_none`.
#[derive(Clone, Debug, PartialEq)]
pub struct OpcuaConfig {
    /// Where the server listens.
    pub listen: SocketAddr,
    /// The host name in the endpoint URLs (`opc.tcp://HOST:PORT/`); the listen address's
    /// IP when not given.
    pub host: String,
    /// The application name clients show (and, as `urn:superpose:<name>`, its URI).
    pub application_name: String,
    /// Users who may call methods: name and password (from `users_file`).
    pub users: Vec<(String, String)>,
    /// Also an endpoint with the `None` security policy (no signature, no encryption).
    pub allow_none: bool,
    /// Accept any client's certificate (else only those in `<pki_dir>/trusted`).
    pub trust_client_certs: bool,
    /// The server's certificate store: `own/cert.der`, `private/private.pem` (made on first
    /// start when absent), `trusted/`, `rejected/` (where an unknown client's certificate
    /// lands, for the integrator to move to `trusted/`).
    pub pki_dir: PathBuf,
    /// Most sessions at once.
    pub max_sessions: usize,
}

/// Default of `max_sessions`: an MES, a SCADA, an engineering tool and spares.
pub const MAX_SESSIONS: usize = 10;

const S: &str = "opcua";

pub(super) fn check(
    ck: &Checker,
    o: &Option<RawOpcua>,
    state_dir: &Path,
) -> Result<Option<OpcuaConfig>, ConfigError> {
    let Some(o) = o else { return Ok(None) };
    let listen = o
        .listen
        .parse::<SocketAddr>()
        .map_err(|_| ck.err(S, "listen", format!("{:?} is not ADDR:PORT", o.listen)))?;
    let host = match &o.host {
        Some(h) if !h.is_empty() && !h.contains(['/', ':', ' ']) => h.clone(),
        Some(h) => return Err(ck.err(S, "host", format!("{h:?} is not a host name"))),
        None if listen.ip().is_unspecified() => "localhost".into(),
        None => listen.ip().to_string(),
    };
    let application_name = o
        .application_name
        .clone()
        .unwrap_or_else(|| "superpose".into());
    if application_name.is_empty()
        || application_name.len() > 64
        || !application_name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        return Err(ck.err(
            S,
            "application_name",
            format!("{application_name:?}: 1-64 of [A-Za-z0-9_-]"),
        ));
    }
    let users = match &o.users_file {
        Some(f) => {
            let text = ck.secret(S, "users_file", f)?;
            parse_users(&ck.resolve(f), &text).map_err(|reason| ck.err(S, "users_file", reason))?
        }
        None => Vec::new(),
    };
    let max_sessions = ck.in_range(
        S,
        "max_sessions",
        o.max_sessions.unwrap_or(MAX_SESSIONS) as f64,
        1.0,
        100.0,
    )? as usize;
    Ok(Some(OpcuaConfig {
        listen,
        host,
        application_name,
        users,
        allow_none: o.allow_none.unwrap_or(false),
        trust_client_certs: o.trust_client_certs.unwrap_or(false),
        pki_dir: o
            .pki_dir
            .as_ref()
            .map_or_else(|| state_dir.join("opcua-pki"), |d| ck.resolve(d)),
        max_sessions,
    }))
}

/// `NAME:PASSWORD` per line (`#` comments, blank lines) of the file `path`.
fn parse_users(path: &Path, text: &str) -> Result<Vec<(String, String)>, String> {
    let shown = path.display();
    let mut users: Vec<(String, String)> = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim_end_matches('\r');
        if line.trim().is_empty() || line.trim_start().starts_with('#') {
            continue;
        }
        let at = || format!("{shown}:{}", n + 1);
        let Some((name, password)) = line.split_once(':') else {
            return Err(format!("{}: expected NAME:PASSWORD", at()));
        };
        let name = name.trim();
        if name.is_empty()
            || !name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_.@".contains(c))
        {
            return Err(format!(
                "{}: user name {name:?} is not [A-Za-z0-9-_.@]",
                at()
            ));
        }
        if password.len() < 8 {
            return Err(format!(
                "{}: the password of {name:?} is shorter than 8 characters",
                at()
            ));
        }
        if users.iter().any(|(u, _)| u == name) {
            return Err(format!("{}: user {name:?} is listed twice", at()));
        }
        users.push((name.to_string(), password.to_string()));
    }
    Ok(users)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn users(text: &str) -> Result<Vec<(String, String)>, String> {
        parse_users(Path::new("/etc/superpose/users"), text)
    }

    #[test]
    fn users_are_read_and_bad_lines_are_named() {
        assert_eq!(
            users("# the MES\nmes:correct horse\n\nscada:battery-staple\n").expect("good file"),
            vec![
                ("mes".to_string(), "correct horse".to_string()),
                ("scada".to_string(), "battery-staple".to_string())
            ]
        );
        let e = users("mes correct horse\n").expect_err("no colon");
        assert_eq!(e, "/etc/superpose/users:1: expected NAME:PASSWORD");
        assert!(
            users("mes:short\n")
                .expect_err("short")
                .contains("shorter than 8")
        );
        let e = users("mes:long enough\nmes:long enough\n").expect_err("twice");
        assert!(e.contains("users:2"), "{e}");
    }
}
