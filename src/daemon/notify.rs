//! systemd notification (sd_notify): READY once the first frame has been processed, a STATUS
//! line a person can read, and WATCHDOG pings only from the pipeline worker after it has
//! processed a frame — so the watchdog fires when frames stop flowing or the pipeline hangs,
//! never from an independent timer. Silent outside systemd (no `NOTIFY_SOCKET`).
//!
//! The messages go out from a thread of their own through a short queue: a notification
//! socket that is not drained (its queue holds ten datagrams) must never block the pipeline;
//! when the queue is full, a message is dropped (and the next one carries the news).

use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::time::{Duration, Instant};

use sd_notify::NotifyState;

/// What the sender thread sends.
#[derive(Debug)]
enum Message {
    Ready(String),
    Status(String),
    Watchdog,
    Stopping,
}

fn sender(rx: Receiver<Message>) {
    for m in rx {
        let result = match &m {
            Message::Ready(s) => sd_notify::notify(&[NotifyState::Ready, NotifyState::Status(s)]),
            Message::Status(s) => sd_notify::notify(&[NotifyState::Status(s)]),
            Message::Watchdog => sd_notify::notify(&[NotifyState::Watchdog]),
            Message::Stopping => {
                sd_notify::notify(&[NotifyState::Stopping, NotifyState::Status("stopping")])
            }
        };
        if let Err(e) = result {
            tracing::debug!("sd_notify: {e}");
        }
    }
}

/// The daemon's side of the notification protocol.
#[derive(Debug)]
pub struct Notifier {
    tx: Option<SyncSender<Message>>,
    ready: bool,
    watchdog: Option<Duration>,
    last_ping: Option<Instant>,
    last_status: Option<(Instant, String)>,
}

impl Notifier {
    /// Reads the watchdog interval systemd set (`WATCHDOG_USEC`).
    pub fn from_env() -> Self {
        let watchdog = sd_notify::watchdog_enabled();
        if let Some(w) = watchdog {
            tracing::info!("systemd watchdog every {:?}", w);
        }
        let tx = std::env::var_os("NOTIFY_SOCKET").and_then(|_| {
            let (tx, rx) = sync_channel(8);
            std::thread::Builder::new()
                .name("sd-notify".into())
                .spawn(move || sender(rx))
                .map_err(|e| tracing::warn!("sd_notify thread: {e}; no notifications"))
                .ok()
                .map(|_| tx)
        });
        Notifier {
            tx,
            ready: false,
            watchdog,
            last_ping: None,
            last_status: None,
        }
    }

    fn send(&self, m: Message) {
        if let Some(tx) = &self.tx
            && let Err(TrySendError::Full(m)) = tx.try_send(m)
        {
            tracing::debug!("sd_notify: queue full, {m:?} dropped");
        }
    }

    /// A frame went through the pipeline: READY the first time, then watchdog pings (at a
    /// third of the interval) and the status line (when it changes, at most once a second).
    pub fn frame_processed(&mut self, status: &str) {
        let now = Instant::now();
        if !self.ready {
            self.ready = true;
            self.send(Message::Ready(status.to_string()));
            self.last_status = Some((now, status.to_string()));
            tracing::info!("ready: {status}");
        }
        if let Some(w) = self.watchdog
            && self.last_ping.is_none_or(|t| now - t >= w / 3)
        {
            self.last_ping = Some(now);
            self.send(Message::Watchdog);
        }
        self.status(status);
    }

    /// Updates the status line (also while no frames arrive).
    pub fn status(&mut self, status: &str) {
        let now = Instant::now();
        let due = match &self.last_status {
            Some((t, s)) => s != status && now - *t >= Duration::from_secs(1),
            None => true,
        };
        if due {
            self.send(Message::Status(status.to_string()));
            self.last_status = Some((now, status.to_string()));
        }
    }

    /// Shutting down.
    pub fn stopping(&self) {
        self.send(Message::Stopping);
    }
}
