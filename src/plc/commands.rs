//! The command block (holding registers 200–239): the PLC writes a code, a point (or a flange
//! pose, 220–233, or a trigger id, 204) and a new command sequence; the daemon takes the
//! command once per change of the sequence (Gocator-style handshake) and reports how it ended.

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
    /// 5–8: the hand-eye calibration.
    HandEye(HandEyeCommand),
    /// 9: trigger: find the parts in the next frame (trigger mode).
    Trigger {
        /// Holding 204, echoed in 181 with the result.
        id: u16,
        /// Registers 220–233 as written: the flange's pose for a camera on the arm.
        flange: [u16; 14],
    },
    /// 10: the next part of the last trigger into the pose registers.
    Next,
    /// 11: trigger mode; 12: continuous mode.
    Mode(crate::config::Mode),
    /// 13: switch to recipe `n` (1-based, in 201).
    Recipe {
        /// The recipe's number: its place among the config's `[[part]]`s.
        n: u16,
    },
    /// 14: save a snapshot (the frame of the result shown and the result) in the state
    /// folder.
    Snapshot,
}

/// The hand-eye calibration's commands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HandEyeCommand {
    /// 5: add a station: the flange pose in 220–233 with the pose published now.
    AddStation {
        /// Registers 220–233 as written (decoded with the server's word order).
        flange: [u16; 14],
    },
    /// 6: compute the calibration from the stations.
    Compute,
    /// 7: save it (state folder) and use it as the camera's pose in the base.
    Save,
    /// 8: forget the stations and the unsaved result.
    Clear,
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

/// The command block, holding registers 200–239.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct CommandBlock {
    code: u16,
    point: [u16; 2],
    flange: [u16; 14],
    seq: u16,
    trigger_id: u16,
    last_seq: u16,
    last_result: CommandResult,
    pending: Option<u16>,
}

impl CommandBlock {
    /// Registers `[addr, addr + qty)` inside 200–239 (FC03).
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
            TRIGGER_ID_IN => self.trigger_id,
            LAST_COMMAND_SEQ => self.last_seq,
            LAST_COMMAND_RESULT => self.last_result as u16,
            a if (FLANGE_POSE..FLANGE_POSE + FLANGE_POSE_LEN).contains(&a) => {
                self.flange[(a - FLANGE_POSE) as usize]
            }
            _ => 0,
        }
    }

    /// FC06/FC16 write of `values` at `addr`: only 200–204 and the flange pose 220–233 are
    /// writable (all or nothing). A changed command sequence (203) makes the command pending.
    pub fn write(&mut self, addr: u16, values: &[u16]) -> Result<(), MapException> {
        if values.is_empty() || values.len() > MAX_WRITE as usize {
            return Err(MapException::IllegalDataValue);
        }
        let end = addr as u32 + values.len() as u32 - 1;
        let flange = addr::FLANGE_POSE as u32..(addr::FLANGE_POSE + addr::FLANGE_POSE_LEN) as u32;
        let in_commands = addr >= COMMAND_BLOCK.0 && end <= addr::TRIGGER_ID_IN as u32;
        let in_flange = flange.contains(&(addr as u32)) && flange.contains(&end);
        if !(in_commands || in_flange) {
            return Err(MapException::IllegalDataAddress);
        }
        for (a, &v) in (addr..).zip(values) {
            match a {
                a if in_flange => self.flange[(a - addr::FLANGE_POSE) as usize] = v,
                addr::COMMAND_CODE => self.code = v,
                addr::ENROLL_POINT => self.point[0] = v,
                a if a == addr::ENROLL_POINT + 1 => self.point[1] = v,
                addr::COMMAND_SEQ => {
                    if v != self.seq {
                        self.pending = Some(v);
                    }
                    self.seq = v;
                }
                addr::TRIGGER_ID_IN => self.trigger_id = v,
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
            5 => Some(Command::HandEye(HandEyeCommand::AddStation {
                flange: self.flange,
            })),
            6 => Some(Command::HandEye(HandEyeCommand::Compute)),
            7 => Some(Command::HandEye(HandEyeCommand::Save)),
            8 => Some(Command::HandEye(HandEyeCommand::Clear)),
            9 => Some(Command::Trigger {
                id: self.trigger_id,
                flange: self.flange,
            }),
            10 => Some(Command::Next),
            11 => Some(Command::Mode(crate::config::Mode::Trigger)),
            12 => Some(Command::Mode(crate::config::Mode::Continuous)),
            13 => Some(Command::Recipe { n: self.point[0] }),
            14 => Some(Command::Snapshot),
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
