//! The result block and the mirror decoded as a PLC reads them (the simulated PLC, the tests
//! and any Rust client use this one decoder).

use super::registers::{WordOrder, addr};

/// The result block and the mirror as a PLC reads them back: registers 0–34 and 100–113.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decoded {
    /// Register 0.
    pub heartbeat: u16,
    /// Register 1.
    pub status_bits: u16,
    /// Register 2.
    pub state: u16,
    /// Register 3.
    pub error_code: u16,
    /// Registers 4–5.
    pub result_seq: u32,
    /// Registers 6–7.
    pub frame_seq: u32,
    /// Registers 10–15, mm.
    pub xyz_mm: [f32; 3],
    /// Registers 16–23.
    pub quaternion_wxyz: [f32; 4],
    /// Registers 24–29, degrees.
    pub euler_deg: [f32; 3],
    /// Registers 30–31.
    pub confidence: f32,
    /// Registers 100–105, µm.
    pub xyz_um: [i32; 3],
    /// Registers 106–111, millidegrees.
    pub euler_mdeg: [i32; 3],
    /// Register 112, per mille.
    pub confidence_permille: u16,
    /// Register 113.
    pub result_seq_low: u16,
    /// Registers 35–36 (0 when `result` stopped before them).
    pub frames_processed: u32,
    /// Registers 37–38 (0 when `result` stopped before them).
    pub frames_dropped: u32,
}

/// The u32 at `at` of `r` in `order`.
pub fn get_u32(r: &[u16], at: usize, order: WordOrder) -> u32 {
    let (a, b) = (r[at] as u32, r[at + 1] as u32);
    match order {
        WordOrder::Big => (a << 16) | b,
        WordOrder::Little => (b << 16) | a,
    }
}

impl Decoded {
    /// Decodes `result` (registers 0..35, or 0..39 with the frame counters) and `mirror`
    /// (100..114 or more).
    pub fn from_registers(result: &[u16], mirror: &[u16], order: WordOrder) -> Option<Decoded> {
        use addr::*;
        let m0 = MIRROR_XYZ_UM;
        if result.len() < FRAMES_PROCESSED as usize
            || mirror.len() <= (MIRROR_RESULT_SEQ - m0) as usize
        {
            return None;
        }
        let u = |a: u16| get_u32(result, a as usize, order);
        let f = |a: u16| f32::from_bits(u(a));
        let f3 = |a: u16| [f(a), f(a + 2), f(a + 4)];
        let m = |a: u16| get_u32(mirror, (a - m0) as usize, order) as i32;
        let m3 = |a: u16| [m(a), m(a + 2), m(a + 4)];
        let counter = |a: u16| {
            if result.len() > a as usize + 1 {
                u(a)
            } else {
                0
            }
        };
        Some(Decoded {
            heartbeat: result[HEARTBEAT as usize],
            status_bits: result[STATUS as usize],
            state: result[STATE as usize],
            error_code: result[ERROR as usize],
            result_seq: u(RESULT_SEQ),
            frame_seq: u(FRAME_SEQ),
            xyz_mm: f3(XYZ_MM),
            quaternion_wxyz: [
                f(QUATERNION),
                f(QUATERNION + 2),
                f(QUATERNION + 4),
                f(QUATERNION + 6),
            ],
            euler_deg: f3(EULER_DEG),
            confidence: f(CONFIDENCE),
            xyz_um: m3(MIRROR_XYZ_UM),
            euler_mdeg: m3(MIRROR_EULER_MDEG),
            confidence_permille: mirror[(MIRROR_CONFIDENCE - m0) as usize],
            result_seq_low: mirror[(MIRROR_RESULT_SEQ - m0) as usize],
            frames_processed: counter(FRAMES_PROCESSED),
            frames_dropped: counter(FRAMES_DROPPED),
        })
    }

    /// Whether the float block and the integer mirror describe the same result (1 µm, 1
    /// millidegree, 1 per mille, same sequence).
    pub fn blocks_agree(&self) -> bool {
        (0..3).all(|i| {
            (self.xyz_mm[i] as f64 * 1000.0 - self.xyz_um[i] as f64).abs() <= 1.0
                && (self.euler_deg[i] as f64 * 1000.0 - self.euler_mdeg[i] as f64).abs() <= 1.0
        }) && (self.confidence as f64 * 1000.0 - self.confidence_permille as f64).abs() <= 1.0
            && self.result_seq as u16 == self.result_seq_low
    }
}

/// The trigger block (registers 180–186) as a PLC reads it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TriggerDecoded {
    /// Register 180: 0 ready · 1 busy · 2 done · 3 error · 4 trigger mode.
    pub bits: u16,
    /// Register 181: the id of the trigger whose result is shown.
    pub id: u16,
    /// Register 182: 0 none yet · 1 a part in the pose registers · 2 empty · 3 failed.
    pub outcome: u16,
    /// Register 183: parts found.
    pub found: u16,
    /// Register 184: which one the pose registers hold, 1-based.
    pub index: u16,
    /// Register 185: its pickability, per mille.
    pub pickability_permille: u16,
    /// Register 186: the trigger's time, ms.
    pub time_ms: u16,
}

impl TriggerDecoded {
    /// Decodes registers 180.. (at least 7 of them).
    pub fn from_registers(r: &[u16]) -> Option<TriggerDecoded> {
        use addr::*;
        let at = |a: u16| r.get((a - TRIGGER_BITS) as usize).copied();
        Some(TriggerDecoded {
            bits: at(TRIGGER_BITS)?,
            id: at(TRIGGER_ID)?,
            outcome: at(TRIGGER_OUTCOME)?,
            found: at(TRIGGER_FOUND)?,
            index: at(TRIGGER_INDEX)?,
            pickability_permille: at(TRIGGER_PICKABILITY)?,
            time_ms: at(TRIGGER_TIME_MS)?,
        })
    }

    /// Bit 2: the result of trigger `id` is in.
    pub fn done(&self) -> bool {
        self.bits & 4 != 0
    }
}

/// The flange pose the PLC wrote into 220–233 (x, y, z in mm, then the rotation in the
/// robot's `convention`, f32 each), for a hand-eye station or a trigger of a camera on the arm.
pub fn flange_pose(
    regs: &[u16; 14],
    order: WordOrder,
    convention: crate::robot::Convention,
) -> Result<crate::geometry::PoseBf, String> {
    let f = |i: usize| f32::from_bits(get_u32(regs, 2 * i, order)) as f64;
    let position = nalgebra::Vector3::new(f(0), f(1), f(2));
    if !position.iter().all(|v| v.is_finite()) {
        return Err("flange position in 220–225 is not finite".into());
    }
    let fields: Vec<f64> = (3..3 + convention.arity()).map(f).collect();
    let rotation = convention
        .rotation(&fields)
        .map_err(|e| format!("flange rotation in 226–233: {e}"))?;
    Ok(crate::geometry::PoseBf::from_parts(
        rotation,
        position * 1e-3,
    ))
}
