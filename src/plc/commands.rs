//! The command block (holding registers 200–219): the PLC writes a code, a point and a new
//! command sequence; the daemon takes the command once per change of the sequence
//! (Gocator-style handshake) and reports how it ended.

use super::codes::MapException;
use super::registers::{COMMAND_BLOCK, MAX_WRITE, addr, check_read_quantity};

/// A command from the PLC.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Command {
    /// 1: re-register now.
    Reregister,
    /// 2: enroll at pixel (x, y).
    Enroll {
        /// Pixel column.
        x: u16,
        /// Pixel row.
        y: u16,
    },
    /// 3: forget the stored reference.
    Forget,
    /// 4: acknowledge the result.
    Acknowledge,
}

/// Result of the last executed command (register 211).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[repr(u16)]
pub enum CommandResult {
    /// Done.
    #[default]
    Ok = 0,
    /// Still executing.
    Busy = 1,
    /// Not accepted (unknown code, point outside the image).
    Rejected = 2,
    /// Accepted but failed.
    Failed = 3,
}

/// The command block, holding registers 200–219.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct CommandBlock {
    code: u16,
    point: [u16; 2],
    seq: u16,
    last_seq: u16,
    last_result: CommandResult,
    pending: Option<u16>,
}

impl CommandBlock {
    /// Registers `[addr, addr + qty)` inside 200–219 (FC03).
    pub fn read(&self, addr: u16, qty: u16) -> Result<Vec<u16>, MapException> {
        check_read_quantity(qty)?;
        let end = addr as u32 + qty as u32 - 1;
        if addr < COMMAND_BLOCK.0 || end > COMMAND_BLOCK.1 as u32 {
            return Err(MapException::IllegalDataAddress);
        }
        Ok((addr as u32..=end).map(|a| self.value(a as u16)).collect())
    }

    fn value(&self, a: u16) -> u16 {
        use addr::*;
        match a {
            COMMAND_CODE => self.code,
            ENROLL_POINT => self.point[0],
            a if a == ENROLL_POINT + 1 => self.point[1],
            COMMAND_SEQ => self.seq,
            LAST_COMMAND_SEQ => self.last_seq,
            LAST_COMMAND_RESULT => self.last_result as u16,
            _ => 0,
        }
    }

    /// FC06/FC16 write of `values` at `addr`: only 200–203 are writable (all or nothing).
    /// A changed command sequence (203) makes the command pending.
    pub fn write(&mut self, addr: u16, values: &[u16]) -> Result<(), MapException> {
        if values.is_empty() || values.len() > MAX_WRITE as usize {
            return Err(MapException::IllegalDataValue);
        }
        let end = addr as u32 + values.len() as u32 - 1;
        if addr < COMMAND_BLOCK.0 || end > addr::COMMAND_SEQ as u32 {
            return Err(MapException::IllegalDataAddress);
        }
        for (a, &v) in (addr..).zip(values) {
            match a {
                addr::COMMAND_CODE => self.code = v,
                addr::ENROLL_POINT => self.point[0] = v,
                a if a == addr::ENROLL_POINT + 1 => self.point[1] = v,
                addr::COMMAND_SEQ => {
                    if v != self.seq {
                        self.pending = Some(v);
                    }
                    self.seq = v;
                }
                _ => unreachable!("checked above"),
            }
        }
        Ok(())
    }

    /// The command to execute, once per change of the sequence register. An unknown code is
    /// answered at once with `Rejected`.
    pub fn take_pending(&mut self) -> Option<Command> {
        let seq = self.pending.take()?;
        let cmd = match self.code {
            1 => Some(Command::Reregister),
            2 => Some(Command::Enroll {
                x: self.point[0],
                y: self.point[1],
            }),
            3 => Some(Command::Forget),
            4 => Some(Command::Acknowledge),
            _ => None,
        };
        self.last_seq = seq;
        self.last_result = if cmd.is_some() {
            CommandResult::Busy
        } else {
            CommandResult::Rejected
        };
        cmd
    }

    /// Records how the pending command ended.
    pub fn finish(&mut self, result: CommandResult) {
        self.last_result = result;
    }

    /// Whether a command is executing.
    pub fn busy(&self) -> bool {
        self.last_result == CommandResult::Busy
    }
}
