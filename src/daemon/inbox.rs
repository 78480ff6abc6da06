//! Commands from the operator's page and from OPC UA clients: one pending command each,
//! taken by the worker between frames after the PLC's own (the command block of the
//! register map), executed on the same path and answered to whoever sent it.

use std::sync::Mutex;

use crate::plc::registers::{Command, CommandResult};

/// One command source besides the PLC: at most one command pending, and how the last one
/// ended.
#[derive(Debug, Default)]
pub struct Inbox {
    state: Mutex<State>,
}

#[derive(Debug, Default)]
struct State {
    pending: Option<(u64, Command)>,
    next_id: u64,
    /// The command being executed (taken, not answered yet).
    running: Option<u64>,
    done: Option<(u64, CommandResult)>,
}

/// Where a source's last command stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Last {
    /// Queued or being executed.
    Pending(u64),
    /// Finished with this result.
    Done(u64, CommandResult),
}

impl Last {
    /// The command's id.
    pub fn id(self) -> u64 {
        match self {
            Last::Pending(id) | Last::Done(id, _) => id,
        }
    }

    /// `pending`, `ok`, `rejected` or `failed`.
    pub fn label(self) -> &'static str {
        match self {
            Last::Pending(_) | Last::Done(_, CommandResult::Busy) => "pending",
            Last::Done(_, CommandResult::Ok) => "ok",
            Last::Done(_, CommandResult::Rejected) => "rejected",
            Last::Done(_, CommandResult::Failed) => "failed",
        }
    }
}

impl Inbox {
    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Queues `cmd`: its id, or `None` while another command of this source is queued or
    /// being executed.
    pub fn submit(&self, cmd: Command) -> Option<u64> {
        let mut s = self.lock();
        if s.pending.is_some() || s.running.is_some() {
            return None;
        }
        s.next_id += 1;
        let id = s.next_id;
        s.pending = Some((id, cmd));
        Some(id)
    }

    /// The worker takes the pending command.
    pub fn take(&self) -> Option<(u64, Command)> {
        let mut s = self.lock();
        let taken = s.pending.take();
        if let Some((id, _)) = taken {
            s.running = Some(id);
        }
        taken
    }

    /// The worker's answer to command `id`.
    pub fn finish(&self, id: u64, result: CommandResult) {
        let mut s = self.lock();
        if s.running == Some(id) {
            s.running = None;
        }
        s.done = Some((id, result));
    }

    /// The last command submitted and where it stands.
    pub fn last(&self) -> Option<Last> {
        let s = self.lock();
        match (s.pending, s.running, s.done) {
            (Some((id, _)), _, _) | (None, Some(id), _) => Some(Last::Pending(id)),
            (None, None, Some((id, r))) => Some(Last::Done(id, r)),
            (None, None, None) => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_command_at_a_time_and_its_answer() {
        let inbox = Inbox::default();
        assert_eq!(inbox.last(), None);
        let id = inbox.submit(Command::Reregister).expect("nothing pending");
        assert_eq!(inbox.submit(Command::Forget), None, "one pending at a time");
        assert_eq!(inbox.last(), Some(Last::Pending(id)));
        assert_eq!(inbox.take(), Some((id, Command::Reregister)));
        assert_eq!(inbox.submit(Command::Forget), None, "one running at a time");
        assert_eq!(inbox.last().map(Last::label), Some("pending"));
        inbox.finish(id, CommandResult::Rejected);
        assert_eq!(inbox.last(), Some(Last::Done(id, CommandResult::Rejected)));
        assert_eq!(inbox.last().map(Last::label), Some("rejected"));
        let next = inbox.submit(Command::Forget).expect("the last one ended");
        assert_eq!(next, id + 1);
        assert_eq!(inbox.take(), Some((next, Command::Forget)));
        assert_eq!(inbox.take(), None);
    }
}
