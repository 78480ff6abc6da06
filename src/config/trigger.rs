//! `[trigger]`: continuous tracking (the default) or a picking cell's trigger handshake, and
//! how many parts one trigger looks for.

use super::ConfigError;
use super::check::Checker;
use super::raw::RawTrigger;

/// How the daemon works.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Mode {
    /// Every frame tracked, the pose published as it moves.
    #[default]
    Continuous,
    /// Nothing done until the PLC's trigger (command 9); then every part in that frame is
    /// found, and one is published at a time (command 10 for the next).
    Trigger,
}

/// `[trigger]`, checked.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TriggerConfig {
    /// `mode`.
    pub mode: Mode,
    /// Most parts one trigger finds (`max_instances`, 1–64).
    pub max_instances: usize,
    /// Parts near this point first (`near_mm`, `near_radius_mm`).
    pub prefer: Option<crate::pipeline::Preference>,
}

/// Default of `near_radius_mm`.
pub const NEAR_RADIUS_MM: f64 = 300.0;

/// Default of `max_instances`.
pub const MAX_INSTANCES: usize = 8;

impl Default for TriggerConfig {
    fn default() -> Self {
        TriggerConfig {
            mode: Mode::Continuous,
            max_instances: MAX_INSTANCES,
            prefer: None,
        }
    }
}

const S: &str = "trigger";

pub(super) fn check(ck: &Checker, t: &RawTrigger) -> Result<TriggerConfig, ConfigError> {
    let mode = match ck.choice(S, "mode", t.mode.as_deref(), &["continuous", "trigger"])? {
        "trigger" => Mode::Trigger,
        _ => Mode::Continuous,
    };
    let max_instances = ck.in_range(
        S,
        "max_instances",
        t.max_instances.unwrap_or(MAX_INSTANCES as u32) as f64,
        1.0,
        64.0,
    )? as usize;
    let radius = ck.in_range(
        S,
        "near_radius_mm",
        t.near_radius_mm.unwrap_or(NEAR_RADIUS_MM),
        1.0,
        10_000.0,
    )?;
    let prefer = match t.near_mm {
        None if t.near_radius_mm.is_some() => {
            return Err(ck.err(S, "near_radius_mm", "needs near_mm"));
        }
        None => None,
        Some(p) => Some(crate::pipeline::Preference {
            point: nalgebra::Point3::from(ck.finite(S, "near_mm", p)? * 1e-3),
            radius_m: radius * 1e-3,
        }),
    };
    Ok(TriggerConfig {
        mode,
        max_instances,
        prefer,
    })
}
