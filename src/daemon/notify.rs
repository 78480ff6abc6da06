//! systemd notification (sd_notify): READY once the first frame has been processed, a STATUS
//! line a person can read, and WATCHDOG pings only from the pipeline worker after it has
//! processed a frame — so the watchdog fires when frames stop flowing or the pipeline hangs,
//! never from an independent timer. Silent outside systemd (no `NOTIFY_SOCKET`).

use std::time::{Duration, Instant};

use sd_notify::NotifyState;

/// The daemon's side of the notification protocol.
#[derive(Debug)]
pub struct Notifier {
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
        Notifier {
            ready: false,
            watchdog,
            last_ping: None,
            last_status: None,
        }
    }

    fn send(states: &[NotifyState]) {
        if let Err(e) = sd_notify::notify(states) {
            tracing::debug!("sd_notify: {e}");
        }
    }

    /// A frame went through the pipeline: READY the first time, then watchdog pings (at a
    /// third of the interval) and the status line (when it changes, at most once a second).
    pub fn frame_processed(&mut self, status: &str) {
        let now = Instant::now();
        if !self.ready {
            self.ready = true;
            Self::send(&[NotifyState::Ready, NotifyState::Status(status)]);
            self.last_status = Some((now, status.to_string()));
            tracing::info!("ready: {status}");
        }
        if let Some(w) = self.watchdog
            && self.last_ping.is_none_or(|t| now - t >= w / 3)
        {
            self.last_ping = Some(now);
            Self::send(&[NotifyState::Watchdog]);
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
            Self::send(&[NotifyState::Status(status)]);
            self.last_status = Some((now, status.to_string()));
        }
    }

    /// Shutting down.
    pub fn stopping() {
        Self::send(&[NotifyState::Stopping, NotifyState::Status("stopping")]);
    }
}
