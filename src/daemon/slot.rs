//! The latest-frame slot between the capture thread and the pipeline worker: it holds one
//! frame; a new frame replaces an unread one (the old one is dropped and counted), so the
//! worker always gets the newest frame and nothing queues up behind a slow step.

use std::sync::{Condvar, Mutex};
use std::time::Duration;

/// A one-frame mailbox.
#[derive(Debug)]
pub struct LatestSlot<T> {
    inner: Mutex<Inner<T>>,
    ready: Condvar,
}

#[derive(Debug)]
struct Inner<T> {
    value: Option<T>,
    dropped: u64,
    closed: bool,
}

impl<T> Default for LatestSlot<T> {
    fn default() -> Self {
        LatestSlot {
            inner: Mutex::new(Inner {
                value: None,
                dropped: 0,
                closed: false,
            }),
            ready: Condvar::new(),
        }
    }
}

impl<T> LatestSlot<T> {
    /// An empty slot.
    pub fn new() -> Self {
        Self::default()
    }

    /// Puts `value` in, dropping an unread one.
    pub fn put(&self, value: T) {
        let mut g = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        if g.value.replace(value).is_some() {
            g.dropped += 1;
        }
        self.ready.notify_all();
    }

    /// Takes the value, waiting up to `timeout`; `None` on timeout or when closed and empty.
    pub fn take(&self, timeout: Duration) -> Option<T> {
        let g = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        let (mut g, _) = self
            .ready
            .wait_timeout_while(g, timeout, |i| i.value.is_none() && !i.closed)
            .unwrap_or_else(|p| p.into_inner());
        let value = g.value.take();
        if value.is_some() {
            // A producer may be waiting for the slot to empty.
            self.ready.notify_all();
        }
        value
    }

    /// Waits up to `timeout` until the slot is empty (the worker took the last value) or
    /// closed; whether it is empty. Consumer-paced sources wait here before reading on.
    pub fn wait_empty(&self, timeout: Duration) -> bool {
        let g = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        let (g, _) = self
            .ready
            .wait_timeout_while(g, timeout, |i| i.value.is_some() && !i.closed)
            .unwrap_or_else(|p| p.into_inner());
        g.value.is_none()
    }

    /// Frames replaced before the worker read them.
    pub fn dropped(&self) -> u64 {
        self.inner.lock().unwrap_or_else(|p| p.into_inner()).dropped
    }

    /// Wakes a waiting `take` for good (shutdown).
    pub fn close(&self) {
        self.inner.lock().unwrap_or_else(|p| p.into_inner()).closed = true;
        self.ready.notify_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn keeps_only_the_newest_and_counts_the_rest() {
        let s = LatestSlot::new();
        for i in 0..5 {
            s.put(i);
        }
        assert_eq!(s.take(Duration::ZERO), Some(4));
        assert_eq!(s.dropped(), 4);
        assert_eq!(s.take(Duration::from_millis(10)), None);
    }

    #[test]
    fn a_waiting_take_wakes_on_put_and_on_close() {
        let s = Arc::new(LatestSlot::new());
        let s2 = s.clone();
        let t = std::thread::spawn(move || s2.take(Duration::from_secs(10)));
        std::thread::sleep(Duration::from_millis(20));
        s.put(7);
        assert_eq!(t.join().unwrap(), Some(7));
        let s2 = s.clone();
        let t = std::thread::spawn(move || s2.take(Duration::from_secs(10)));
        s.close();
        assert_eq!(t.join().unwrap(), None);
    }

    #[test]
    fn a_producer_waiting_for_room_wakes_when_the_value_is_taken() {
        let s = Arc::new(LatestSlot::new());
        assert!(s.wait_empty(Duration::ZERO));
        s.put(1);
        assert!(!s.wait_empty(Duration::from_millis(5)));
        let s2 = s.clone();
        let t = std::thread::spawn(move || s2.wait_empty(Duration::from_secs(10)));
        assert_eq!(s.take(Duration::ZERO), Some(1));
        assert!(t.join().unwrap());
        assert_eq!(s.dropped(), 0);
    }
}
