//! The OPC UA server (`[opcua]`) for a line's MES or SCADA: the appliance's state, latest
//! result, faults and counters as variables, its commands as methods, in a namespace of its
//! own laid out after the VDMA 40100 machine-vision companion model where it fits
//! ([`model`]; `docs/opcua.md` maps every node and says where it departs).
//!
//! Security: only signed-and-encrypted and signed endpoints (Basic256Sha256,
//! Aes128-Sha256-RsaOaep) unless `allow_none`; a client's certificate must be in the
//! store's `trusted/` folder (an unknown one is copied to `rejected/` for the integrator to
//! move) unless `trust_client_certs`. Anonymous sessions read; methods are for the users of
//! `users_file`, and only over a secured channel (the `None` endpoint offers anonymous
//! reading only, so no password or command travels in clear).
//!
//! The pipeline never waits for a client: every read takes the latest result (one copy
//! under a short lock), commands go into an [`Inbox`] the worker takes between frames, and
//! the server runs on its own thread and runtime below the pipeline's priority.

mod model;

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};

use opcua::crypto::SecurityPolicy;
use opcua::server::authenticator::{AuthManager, DefaultAuthenticator, Password, UserToken};
use opcua::server::diagnostics::NamespaceMetadata;
use opcua::server::node_manager::memory::{SimpleNodeManager, simple_node_manager};
use opcua::server::{ANONYMOUS_USER_TOKEN_ID, ServerBuilder, ServerEndpoint, ServerUserToken};
use opcua::types::{BuildInfo, DateTime, Error, MessageSecurityMode, NodeId, UserTokenPolicy};
use tokio_util::sync::CancellationToken;

use crate::config::OpcuaConfig;
use crate::daemon::capture::CameraHealth;
use crate::daemon::inbox::Inbox;
use crate::daemon::metrics::Metrics;
use crate::plc::registers::Snapshot;

/// The namespace of the appliance's nodes.
pub const NAMESPACE: &str = "urn:superpose:vision";

/// What the server reads, and where its commands go.
#[derive(Clone)]
pub struct Sources {
    /// The latest result (what the registers show).
    pub snapshot: Arc<Mutex<Snapshot>>,
    /// The camera's health and fault counts.
    pub health: Arc<Mutex<CameraHealth>>,
    /// The daemon's counters.
    pub metrics: Arc<Metrics>,
    /// The clients' commands (taken by the worker).
    pub commands: Arc<Inbox>,
    /// The appliance's name (`[opcua] application_name`; the result JSON's `cell`).
    pub cell: String,
    /// The recipes' names, in command-13 order (`[[part]] name`; one empty name without
    /// recipes).
    pub recipes: Arc<Vec<String>>,
}

/// Methods for users, reading for everyone; writes to no variable (they are all the
/// daemon's).
struct Auth {
    users: DefaultAuthenticator,
}

#[async_trait::async_trait]
impl AuthManager for Auth {
    async fn authenticate_anonymous_token(&self, endpoint: &ServerEndpoint) -> Result<(), Error> {
        self.users.authenticate_anonymous_token(endpoint).await
    }

    async fn authenticate_username_identity_token(
        &self,
        endpoint: &ServerEndpoint,
        username: &str,
        password: &Password,
    ) -> Result<UserToken, Error> {
        let result = self
            .users
            .authenticate_username_identity_token(endpoint, username, password)
            .await;
        match &result {
            Ok(_) => tracing::info!("opcua: user {username:?} signed in"),
            Err(_) => {
                tracing::warn!("opcua: user {username:?} refused (unknown or wrong password)")
            }
        }
        result
    }

    fn is_user_executable(&self, token: &UserToken, _method_id: &NodeId) -> bool {
        !token.is_anonymous()
    }

    fn user_token_policies(&self, endpoint: &ServerEndpoint) -> Vec<UserTokenPolicy> {
        self.users.user_token_policies(endpoint)
    }
}

/// The endpoints: id, security policy, mode; the `None` one only with `allow_none`.
fn endpoints(allow_none: bool) -> Vec<(&'static str, SecurityPolicy, MessageSecurityMode)> {
    let mut e = vec![
        (
            "basic256sha256_sign_encrypt",
            SecurityPolicy::Basic256Sha256,
            MessageSecurityMode::SignAndEncrypt,
        ),
        (
            "basic256sha256_sign",
            SecurityPolicy::Basic256Sha256,
            MessageSecurityMode::Sign,
        ),
        (
            "aes128_sha256_rsaoaep_sign_encrypt",
            SecurityPolicy::Aes128Sha256RsaOaep,
            MessageSecurityMode::SignAndEncrypt,
        ),
    ];
    if allow_none {
        e.push(("none", SecurityPolicy::None, MessageSecurityMode::None));
    }
    e
}

fn builder(config: &OpcuaConfig, bound: SocketAddr) -> ServerBuilder {
    let users: BTreeMap<String, ServerUserToken> = config
        .users
        .iter()
        .map(|(name, password)| {
            (
                format!("user:{name}"),
                ServerUserToken::user_pass(name.as_str(), password.as_str()),
            )
        })
        .collect();
    let user_ids: Vec<String> = users.keys().cloned().collect();
    let mut b = ServerBuilder::new()
        .application_name(config.application_name.as_str())
        .application_uri(format!("urn:superpose:{}", config.application_name))
        .product_uri("urn:superpose")
        .build_info(BuildInfo {
            product_uri: "urn:superpose".into(),
            manufacturer_name: "superpose".into(),
            product_name: "superpose 6D pose sensor".into(),
            software_version: env!("CARGO_PKG_VERSION").into(),
            build_number: "0".into(),
            build_date: DateTime::now(),
        })
        .host(config.host.as_str())
        .port(bound.port())
        .discovery_urls(vec![format!("opc.tcp://{}:{}/", config.host, bound.port())])
        .pki_dir(&config.pki_dir)
        .create_sample_keypair(true)
        .trust_client_certs(config.trust_client_certs)
        .max_sessions(config.max_sessions)
        .with_node_manager(simple_node_manager(
            NamespaceMetadata {
                namespace_uri: NAMESPACE.to_owned(),
                ..Default::default()
            },
            "superpose",
        ))
        .with_authenticator(Arc::new(Auth {
            users: DefaultAuthenticator::new(users.clone()),
        }));
    for (id, token) in users {
        b = b.add_user_token(id, token);
    }
    for (id, policy, mode) in endpoints(config.allow_none) {
        let mut tokens: Vec<&str> = vec![ANONYMOUS_USER_TOKEN_ID];
        if policy != SecurityPolicy::None {
            tokens.extend(user_ids.iter().map(String::as_str));
        }
        b = b.add_endpoint(id, ("/", policy, mode, tokens.as_slice()));
    }
    b
}

/// Runs the server on `listener` until `stop`, on the calling thread (its own
/// current-thread runtime). `started` is told the endpoint URL once the address space is
/// built, or why the server cannot run.
pub fn run(
    config: &OpcuaConfig,
    listener: std::net::TcpListener,
    sources: Sources,
    stop: CancellationToken,
    started: std::sync::mpsc::Sender<Result<String, String>>,
) {
    let fail = |started: &std::sync::mpsc::Sender<Result<String, String>>, e: String| {
        let _ = started.send(Err(e));
    };
    let bound = match listener.local_addr() {
        Ok(a) => a,
        Err(e) => return fail(&started, e.to_string()),
    };
    let runtime = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => return fail(&started, format!("no runtime: {e}")),
    };
    runtime.block_on(async move {
        let listener = match tokio::net::TcpListener::from_std(listener) {
            Ok(l) => l,
            Err(e) => return fail(&started, e.to_string()),
        };
        let (server, handle) = match builder(config, bound).build() {
            Ok(s) => s,
            Err(e) => {
                return fail(
                    &started,
                    format!("{e} (pki_dir {})", config.pki_dir.display()),
                );
            }
        };
        let Some(manager) = handle.node_managers().get_of_type::<SimpleNodeManager>() else {
            return fail(&started, "the node manager is missing".into());
        };
        let Some(ns) = handle.get_namespace_index(NAMESPACE) else {
            return fail(&started, "the namespace is missing".into());
        };
        model::build(&manager, ns, &sources);
        let _ = started.send(Ok(format!("opc.tcp://{}:{}/", config.host, bound.port())));
        let cancel = handle.clone();
        tokio::spawn(async move {
            stop.cancelled().await;
            cancel.cancel();
        });
        if let Err(e) = server.run_with(listener).await {
            tracing::error!("opcua: the server stopped: {e}");
        }
    });
    runtime.shutdown_timeout(std::time::Duration::from_millis(200));
}
