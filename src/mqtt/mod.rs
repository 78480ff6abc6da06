//! MQTT publishing for a line of many cells (`[mqtt]`): every published result and every
//! change of the state or fault goes to a broker as JSON (schema in `docs/mqtt.md`), under
//! `<topic_prefix>/<cell_id>/`:
//!
//! - `result` — each new pose result (register 4–5's sequence, so a subscriber sees gaps);
//! - `state` — retained: the state, error code, status bits and counters, on every change;
//! - `status` — retained `online` once connected (again after each reconnect), `offline` at
//!   a clean stop and, as the broker's last will, when the appliance vanishes.
//!
//! The pipeline never waits on the network: the worker puts each message into a bounded
//! queue (`[mqtt] queue`) and goes on; while the broker is away the queue fills and the oldest
//! messages are dropped and counted (`superpose_mqtt_dropped_total`). A connection thread
//! drives the client, moves the queue to it while connected (after `online` and the latest
//! state, which go first on every connection) and reconnects with backoff (0.1 s doubling to
//! 5 s).

pub mod schema;

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use rumqttc::{Client, ConnectionError, Event, LastWill, MqttOptions, Packet, QoS};

use crate::config::MqttConfig;
use crate::plc::registers::Snapshot;

/// What the MQTT side counts (for `/metrics`).
#[derive(Debug, Default)]
pub struct MqttCounters {
    /// Messages handed to the client.
    pub queued: AtomicU64,
    /// Messages dropped because the queue was full (the broker away).
    pub dropped: AtomicU64,
    /// Whether the client is connected now.
    pub connected: AtomicBool,
    /// Connections made (the first and each reconnect).
    pub connects: AtomicU64,
}

/// A message waiting for the broker.
struct Outgoing {
    topic: String,
    retain: bool,
    body: Vec<u8>,
}

/// The bounded queue between the worker and the connection thread, and the latest state
/// (sent again on every connection).
struct Outbox {
    queue: std::collections::VecDeque<Outgoing>,
    cap: usize,
    latest_state: Option<Vec<u8>>,
}

fn lock(m: &Mutex<Outbox>) -> std::sync::MutexGuard<'_, Outbox> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// The worker's side: publishes without ever blocking.
pub struct Publisher {
    outbox: Arc<Mutex<Outbox>>,
    topics: Topics,
    cell: String,
    /// The counters (shared with the connection thread and `/metrics`).
    pub counters: Arc<MqttCounters>,
    /// The last state sent (only changes are sent).
    last_state: Option<schema::StateKey>,
    last_result_seq: Option<u32>,
}

#[derive(Clone, Debug)]
struct Topics {
    result: String,
    state: String,
    status: String,
}

fn qos_of(q: u8) -> QoS {
    if q == 0 {
        QoS::AtMostOnce
    } else {
        QoS::AtLeastOnce
    }
}

impl Publisher {
    /// Publishes what changed in `s`: a new result (its sequence moved) and a new state.
    pub fn publish(&mut self, s: &Snapshot) {
        if s.status.pose_valid && self.last_result_seq != Some(s.result_seq) {
            self.last_result_seq = Some(s.result_seq);
            let body = schema::result(&self.cell, s);
            self.send(&self.topics.result.clone(), false, body);
        }
        let key = schema::StateKey::of(s);
        if self.last_state.as_ref() != Some(&key) {
            self.last_state = Some(key);
            let body = schema::state(&self.cell, s);
            lock(&self.outbox).latest_state = Some(body.clone());
            self.send(&self.topics.state.clone(), true, body);
        }
    }

    /// Queues a message; a full queue loses its oldest.
    fn send(&self, topic: &str, retain: bool, body: Vec<u8>) {
        let mut out = lock(&self.outbox);
        if out.queue.len() >= out.cap {
            out.queue.pop_front();
            self.counters.dropped.fetch_add(1, Ordering::Relaxed);
        }
        out.queue.push_back(Outgoing {
            topic: topic.into(),
            retain,
            body,
        });
        self.counters.queued.fetch_add(1, Ordering::Relaxed);
    }
}

/// Messages the client's own channel holds at most (the outbox is the real queue).
const CHANNEL: usize = 16;

/// Starts the client: the worker's [`Publisher`] and the connection thread, which runs until
/// `stop`, then says `offline` and disconnects.
pub fn start(
    config: &MqttConfig,
    stop: Arc<AtomicBool>,
) -> std::io::Result<(Publisher, std::thread::JoinHandle<()>)> {
    let base = format!("{}/{}", config.topic_prefix, config.cell_id);
    let topics = Topics {
        result: format!("{base}/result"),
        state: format!("{base}/state"),
        status: format!("{base}/status"),
    };
    let qos = qos_of(config.qos);
    let mut options = MqttOptions::new(
        format!("superpose-{}", config.cell_id),
        config.host.clone(),
        config.port,
    );
    options
        .set_keep_alive(config.keep_alive)
        .set_clean_session(true)
        .set_request_channel_capacity(CHANNEL)
        .set_last_will(LastWill::new(
            &topics.status,
            "offline",
            QoS::AtLeastOnce,
            true,
        ));
    if let Some((user, password)) = &config.credentials {
        options.set_credentials(user.as_str(), password.as_str());
    }
    let (client, connection) = Client::new(options, CHANNEL);
    let counters = Arc::new(MqttCounters::default());
    let outbox = Arc::new(Mutex::new(Outbox {
        queue: Default::default(),
        cap: config.queue,
        latest_state: None,
    }));
    let publisher = Publisher {
        outbox: outbox.clone(),
        topics: topics.clone(),
        cell: config.cell_id.clone(),
        counters: counters.clone(),
        last_state: None,
        last_result_seq: None,
    };
    let broker = format!("{}:{}", config.host, config.port);
    let thread = std::thread::Builder::new()
        .name("mqtt".into())
        .spawn(move || {
            crate::daemon::priority::lower_this_thread(crate::daemon::priority::MQTT_NICE);
            drive(
                connection, client, qos, &topics, &broker, &counters, &outbox, &stop,
            )
        })?;
    Ok((publisher, thread))
}

/// The connection thread: polls the client (which reconnects on the next poll after an
/// error), says `online` and the latest state after each connection, moves the outbox to the
/// client while connected, backs off after errors.
#[allow(clippy::too_many_arguments)]
fn drive(
    mut connection: rumqttc::Connection,
    client: Client,
    qos: QoS,
    topics: &Topics,
    broker: &str,
    counters: &MqttCounters,
    outbox: &Mutex<Outbox>,
    stop: &AtomicBool,
) {
    const MIN_BACKOFF: Duration = Duration::from_millis(100);
    const MAX_BACKOFF: Duration = Duration::from_secs(5);
    let mut backoff = MIN_BACKOFF;
    let mut last_error = String::new();
    let mut connected = false;
    while !stop.load(Ordering::Relaxed) {
        if connected {
            // Into the client's channel while it has room; the rest waits in the outbox.
            let mut out = lock(outbox);
            while let Some(m) = out.queue.pop_front() {
                if let Err(e) = client.try_publish(m.topic.clone(), qos, m.retain, m.body.clone()) {
                    let _ = e;
                    out.queue.push_front(m);
                    break;
                }
            }
        }
        match connection.recv_timeout(Duration::from_millis(20)) {
            Ok(Ok(Event::Incoming(Packet::ConnAck(_)))) => {
                connected = true;
                counters.connected.store(true, Ordering::Relaxed);
                counters.connects.fetch_add(1, Ordering::Relaxed);
                tracing::info!(
                    "mqtt: connected to {broker}; publishing on {}",
                    topics.status.trim_end_matches("/status")
                );
                last_error.clear();
                backoff = MIN_BACKOFF;
                let _ = client.try_publish(&topics.status, QoS::AtLeastOnce, true, "online");
                if let Some(body) = lock(outbox).latest_state.clone() {
                    let _ = client.try_publish(&topics.state, QoS::AtLeastOnce, true, body);
                }
            }
            Ok(Ok(_)) => {}
            Ok(Err(e)) => {
                connected = false;
                counters.connected.store(false, Ordering::Relaxed);
                let text = describe(&e);
                if text != last_error {
                    tracing::warn!(
                        "mqtt: {broker}: {text}; retrying (up to every {MAX_BACKOFF:?}), results queue meanwhile"
                    );
                    last_error = text;
                }
                sleep_unless(stop, backoff);
                backoff = (backoff * 2).min(MAX_BACKOFF);
            }
            Err(rumqttc::RecvTimeoutError::Timeout) => {}
            Err(rumqttc::RecvTimeoutError::Disconnected) => break,
        }
    }
    // A clean stop: `offline` (retained) then disconnect, given a moment to reach the broker.
    if counters.connected.load(Ordering::Relaxed) {
        let _ = client.try_publish(&topics.status, QoS::AtLeastOnce, true, "offline");
        let _ = client.try_disconnect();
        let deadline = std::time::Instant::now() + Duration::from_millis(500);
        while std::time::Instant::now() < deadline {
            match connection.recv_timeout(Duration::from_millis(50)) {
                Ok(Ok(Event::Outgoing(rumqttc::Outgoing::Disconnect))) | Ok(Err(_)) => break,
                Err(rumqttc::RecvTimeoutError::Disconnected) => break,
                _ => {}
            }
        }
    }
    counters.connected.store(false, Ordering::Relaxed);
}

fn describe(e: &ConnectionError) -> String {
    match e {
        ConnectionError::Io(io) => format!("cannot connect: {io}"),
        ConnectionError::ConnectionRefused(
            code @ (rumqttc::ConnectReturnCode::BadUserNamePassword
            | rumqttc::ConnectReturnCode::NotAuthorized),
        ) => format!(
            "the broker refused the account ({code:?}): check [mqtt] username and password_file"
        ),
        other => other.to_string(),
    }
}

fn sleep_unless(stop: &AtomicBool, d: Duration) {
    let step = Duration::from_millis(50);
    let mut left = d;
    while !left.is_zero() && !stop.load(Ordering::Relaxed) {
        let s = left.min(step);
        std::thread::sleep(s);
        left -= s;
    }
}
