//! The Modbus register map, the PLC contract (DESIGN.md section 5; `docs/registers.md`).
//!
//! A [`Snapshot`] (one published result) encodes into the result block (0–49), the integer
//! mirror (100–115), the robot block (120–179: the pose in the robot's base, the pick, the
//! hand-eye status) and the trigger block (180–189) in one go, so a read of any range is one
//! consistent snapshot. Every address is named in [`addr`]. The codes are in
//! [`super::codes`], the command block (200–239) in [`super::commands`], the decoder in
//! [`super::decode`]; they are re-exported here, so `plc::registers` is the whole contract in
//! one import. Addresses and quantities are checked before anything multiplies them;
//! violations are Modbus exceptions.

pub use super::codes::{ErrorCode, MapException, State, Status};
pub use super::commands::{Command, CommandBlock, CommandResult, HandEyeCommand};
pub use super::decode::Decoded;
use crate::geometry::PoseCo;
use crate::geometry::so3;
use nalgebra::Vector3;

/// First and last address of the result block.
pub const RESULT_BLOCK: (u16, u16) = (0, 49);
/// First and last address of the integer mirror.
pub const MIRROR_BLOCK: (u16, u16) = (100, 115);
/// First and last address of the robot block: the pose in the robot's base frame, and the
/// pick (140–169).
pub const ROBOT_BLOCK: (u16, u16) = (120, 179);
/// First and last address of the trigger block: the handshake of a picking cell's trigger
/// (readable together with the robot block: 120–189 is one span).
pub const TRIGGER_BLOCK: (u16, u16) = (180, 189);
/// First and last address of the command block.
pub const COMMAND_BLOCK: (u16, u16) = (200, 239);
/// The addresses of the map, by name: the encoder, the decoder and the command block use
/// these, never a bare number (`docs/registers.md` is the same table for people).
pub mod addr {
    /// u16: +1 each second while the pipeline is alive.
    pub const HEARTBEAT: u16 = 0;
    /// u16: status bits.
    pub const STATUS: u16 = 1;
    /// u16: pipeline state.
    pub const STATE: u16 = 2;
    /// u16: error code.
    pub const ERROR: u16 = 3;
    /// u32: result sequence.
    pub const RESULT_SEQ: u16 = 4;
    /// u32: frame sequence of the pose.
    pub const FRAME_SEQ: u16 = 6;
    /// u32: capture time of that frame, ms.
    pub const CAPTURE_MS: u16 = 8;
    /// 3 × f32: x, y, z, mm.
    pub const XYZ_MM: u16 = 10;
    /// 4 × f32: quaternion w, x, y, z.
    pub const QUATERNION: u16 = 16;
    /// 3 × f32: rx, ry, rz, degrees.
    pub const EULER_DEG: u16 = 24;
    /// f32: confidence.
    pub const CONFIDENCE: u16 = 30;
    /// u16: latency, 0.1 ms.
    pub const LATENCY: u16 = 32;
    /// u16: pipeline rate, 0.1 fps.
    pub const RATE: u16 = 33;
    /// u16: frames since the part was last seen.
    pub const FRAMES_SINCE_SEEN: u16 = 34;
    /// u32: frames processed.
    pub const FRAMES_PROCESSED: u16 = 35;
    /// u32: frames dropped.
    pub const FRAMES_DROPPED: u16 = 37;
    /// Registers of the result block a PLC reads for the fields above.
    pub const RESULT_FIELDS: u16 = 39;
    /// u16: the recipe in use, 1-based (its place among the config's `[[part]]`s; 1 for the
    /// one part).
    pub const RECIPE: u16 = 39;
    /// 3 × i32: x, y, z, µm (integer mirror).
    pub const MIRROR_XYZ_UM: u16 = 100;
    /// 3 × i32: rx, ry, rz, millidegrees.
    pub const MIRROR_EULER_MDEG: u16 = 106;
    /// u16: confidence, per mille.
    pub const MIRROR_CONFIDENCE: u16 = 112;
    /// u16: result sequence, low word.
    pub const MIRROR_RESULT_SEQ: u16 = 113;
    /// u32: result sequence of the robot block's pose (the same as `RESULT_SEQ`).
    pub const ROBOT_RESULT_SEQ: u16 = 120;
    /// 3 × f32: x, y, z in the robot's base frame, mm.
    pub const ROBOT_XYZ_MM: u16 = 122;
    /// 4 × f32: the rotation in the robot's convention.
    pub const ROBOT_ROTATION: u16 = 128;
    /// u16: the convention's code (0: no `[robot]` section).
    pub const ROBOT_CONVENTION: u16 = 136;
    /// u32: result sequence of the pick below.
    pub const PICK_RESULT_SEQ: u16 = 140;
    /// 3 × f32: the tool's position for the pick, base frame, mm.
    pub const PICK_XYZ_MM: u16 = 142;
    /// 4 × f32: the tool's rotation for the pick, in the robot's convention.
    pub const PICK_ROTATION: u16 = 148;
    /// 3 × f32: the approach position, base frame, mm (same rotation).
    pub const PICK_APPROACH_MM: u16 = 156;
    /// u16: which `[[pick]]`, 1-based (0: no pick).
    pub const PICK_POINT: u16 = 162;
    /// u16: 1 when the tool axis is within `max_tilt_deg` of the tool direction.
    pub const PICK_REACHABLE: u16 = 163;
    /// f32: the tool axis's tilt from the tool direction, degrees.
    pub const PICK_TILT_DEG: u16 = 164;
    /// u16: trigger bits: 0 ready · 1 busy · 2 done · 3 error · 4 trigger mode.
    pub const TRIGGER_BITS: u16 = 180;
    /// u16: the trigger id of the result shown (holding 204 at the trigger).
    pub const TRIGGER_ID: u16 = 181;
    /// u16: outcome: 0 none yet · 1 a part in the pose registers · 2 empty · 3 failed.
    pub const TRIGGER_OUTCOME: u16 = 182;
    /// u16: parts the trigger found.
    pub const TRIGGER_FOUND: u16 = 183;
    /// u16: which of them the pose registers hold, 1-based (0: none).
    pub const TRIGGER_INDEX: u16 = 184;
    /// u16: its pickability, per mille.
    pub const TRIGGER_PICKABILITY: u16 = 185;
    /// u16: how long the trigger took, ms (saturates).
    pub const TRIGGER_TIME_MS: u16 = 186;
    /// Command code (holding).
    pub const COMMAND_CODE: u16 = 200;
    /// Enroll point x, y (holding).
    pub const ENROLL_POINT: u16 = 201;
    /// Command sequence: a new value executes the command (holding).
    pub const COMMAND_SEQ: u16 = 203;
    /// The trigger's id, echoed in 181 with its result (holding; write it before, or with,
    /// the sequence).
    pub const TRIGGER_ID_IN: u16 = 204;
    /// Last executed command sequence (read-only).
    pub const LAST_COMMAND_SEQ: u16 = 210;
    /// Last command result (read-only).
    pub const LAST_COMMAND_RESULT: u16 = 211;
    /// 3 × f32 + 4 × f32: the robot's flange pose for a hand-eye station (holding, 220–233):
    /// x, y, z mm in the base, the rotation in `[robot] convention`.
    pub const FLANGE_POSE: u16 = 220;
    /// Registers of the flange pose.
    pub const FLANGE_POSE_LEN: u16 = 14;
    /// u16: hand-eye stations collected.
    pub const HANDEYE_STATIONS: u16 = 170;
    /// u16: hand-eye state: 0 none · 1 computed · 2 saved and in use.
    pub const HANDEYE_STATE: u16 = 171;
    /// f32: the stations' translation spread (RMS), mm.
    pub const HANDEYE_TRANSLATION_RMS: u16 = 172;
    /// f32: the stations' rotation spread (RMS), degrees.
    pub const HANDEYE_ROTATION_RMS: u16 = 174;
    /// u16: hand-eye stations the computed calibration left out (they disagree).
    pub const HANDEYE_REJECTED: u16 = 176;
}

/// Most registers one read may ask for (Modbus limit).
pub const MAX_READ: u16 = 125;
/// Most registers one write may carry (Modbus limit).
pub const MAX_WRITE: u16 = 123;

/// Word order of 32-bit values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum WordOrder {
    /// High word first ("ABCD", the default).
    #[default]
    Big,
    /// Low word first ("CDAB", `word_order = "little"`).
    Little,
}

/// One published result, as the registers show it.
#[derive(Clone, Copy, Debug, Default)]
pub struct Snapshot {
    /// Register 0.
    pub heartbeat: u16,
    /// Register 1.
    pub status: Status,
    /// Register 2.
    pub state: State,
    /// Register 3.
    pub error_code: ErrorCode,
    /// Registers 4–5: +1 for every new pose published.
    pub result_seq: u32,
    /// Registers 6–7: frame the pose belongs to.
    pub frame_seq: u32,
    /// Registers 8–9: capture time of that frame, ms since start.
    pub capture_ms: u32,
    /// The last good pose (registers 10–31 and the mirror); `None` before the first one.
    /// When the part is not tracked the registers keep the last good pose with
    /// `status.pose_valid` cleared — never a wrong one.
    pub pose: Option<PoseCo>,
    /// The flange's pose when `pose`'s frame was captured, as the PLC wrote it with the
    /// trigger (a camera on the arm; `None` in continuous mode).
    pub flange: Option<crate::geometry::PoseBf>,
    /// Confidence 0..1 of that pose.
    pub confidence: f32,
    /// Register 32: capture → publish latency, ms.
    pub latency_ms: f64,
    /// Register 33: pipeline rate, frames per second.
    pub rate_fps: f64,
    /// Register 34: frames since the part was last seen.
    pub frames_since_seen: u16,
    /// Registers 35–36: frames the pipeline processed since start (wraps).
    pub frames_processed: u32,
    /// Registers 37–38: camera frames the pipeline never saw since start (wraps): replaced in
    /// the latest-frame slot while the pipeline was busy, or lost by the camera (sequence gaps).
    pub frames_dropped: u32,
    /// The robot's frame (registers 120–139 give the pose in it), from `[robot]`.
    pub robot: Option<crate::robot::RobotFrame>,
    /// The pick for `pose` (registers 140–169), from `[[pick]]`.
    pub pick: Option<crate::robot::pick::Pick>,
    /// The hand-eye calibration the PLC runs (registers 170–175).
    pub handeye: HandEyeStatus,
    /// The trigger handshake (registers 180–186).
    pub trigger: TriggerStatus,
    /// Register 39: the recipe in use, 0-based (published 1-based).
    pub recipe: u16,
}

/// The trigger handshake (registers 180–186).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TriggerStatus {
    /// Trigger mode (bit 4).
    pub mode: bool,
    /// A trigger would be taken now: trigger mode, the camera delivering, none under way (bit 0).
    pub ready: bool,
    /// A trigger is under way (bit 1).
    pub busy: bool,
    /// The result of trigger `id` is in (bit 2).
    pub done: bool,
    /// That trigger failed (bit 3; outcome 3).
    pub error: bool,
    /// The trigger's id (holding 204 when it was commanded).
    pub id: u16,
    /// 0 none yet · 1 a part in the pose registers · 2 empty · 3 failed.
    pub outcome: u16,
    /// Parts found.
    pub found: u16,
    /// Which one the pose registers hold, 1-based (0: none).
    pub index: u16,
    /// Its pickability 0..1.
    pub pickability: f64,
    /// How long the trigger took, ms.
    pub time_ms: f64,
}

impl TriggerStatus {
    /// Register 180.
    pub fn bits(&self) -> u16 {
        u16::from(self.ready)
            | (u16::from(self.busy) << 1)
            | (u16::from(self.done) << 2)
            | (u16::from(self.error) << 3)
            | (u16::from(self.mode) << 4)
    }
}

/// Where the PLC's hand-eye calibration stands (registers 170–175).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct HandEyeStatus {
    /// Stations collected.
    pub stations: u16,
    /// 0 none · 1 computed · 2 saved and in use.
    pub state: u16,
    /// The stations' translation spread, mm.
    pub translation_rms_mm: f32,
    /// The stations' rotation spread, degrees.
    pub rotation_rms_deg: f32,
    /// Stations the computed calibration left out.
    pub rejected: u16,
}

/// Encoded registers 0–189 (50–99 and 116–119 unused) and the encoder.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct InputImage {
    regs: [u16; 190],
}

fn put_u32(regs: &mut [u16], at: usize, v: u32, order: WordOrder) {
    let (hi, lo) = ((v >> 16) as u16, v as u16);
    let (a, b) = match order {
        WordOrder::Big => (hi, lo),
        WordOrder::Little => (lo, hi),
    };
    regs[at] = a;
    regs[at + 1] = b;
}

fn put_f32(regs: &mut [u16], at: usize, v: f32, order: WordOrder) {
    put_u32(regs, at, v.to_bits(), order);
}

/// A translation in metres as three f32 in millimetres.
fn put_mm(regs: &mut [u16], at: usize, t: Vector3<f64>, order: WordOrder) {
    for i in 0..3 {
        put_f32(regs, at + 2 * i, (t[i] * 1000.0) as f32, order);
    }
}

/// Saturating conversion to u16 units.
fn units_u16(v: f64, per_unit: f64) -> u16 {
    let x = (v / per_unit).round();
    if x.is_nan() || x <= 0.0 {
        0
    } else if x >= u16::MAX as f64 {
        u16::MAX
    } else {
        x as u16
    }
}

/// Saturating conversion to i32 units.
fn units_i32(v: f64, per_unit: f64) -> i32 {
    let x = (v / per_unit).round();
    if x.is_nan() {
        0
    } else {
        x.clamp(i32::MIN as f64, i32::MAX as f64) as i32
    }
}

/// The pose in register units: x, y, z (mm), quaternion w, x, y, z, and rx, ry, rz (degrees,
/// Z-Y-X intrinsic: `R = Rz(rz) · Ry(ry) · Rx(rx)`).
pub fn pose_fields(pose: &PoseCo) -> ([f64; 3], [f64; 4], [f64; 3]) {
    let (roll, pitch, yaw) = so3::euler_zyx(&pose.rotation());
    (
        pose.position_mm(),
        pose.quaternion_wxyz(),
        [roll.to_degrees(), pitch.to_degrees(), yaw.to_degrees()],
    )
}

impl InputImage {
    /// Encodes a snapshot.
    pub fn encode(s: &Snapshot, order: WordOrder) -> Self {
        use addr::*;
        let at = |a: u16| a as usize;
        let mut r = [0u16; 190];
        r[at(HEARTBEAT)] = s.heartbeat;
        r[at(STATUS)] = s.status.bits();
        r[at(STATE)] = s.state as u16;
        r[at(ERROR)] = s.error_code as u16;
        put_u32(&mut r, at(RESULT_SEQ), s.result_seq, order);
        put_u32(&mut r, at(FRAME_SEQ), s.frame_seq, order);
        put_u32(&mut r, at(CAPTURE_MS), s.capture_ms, order);
        if let Some(pose) = &s.pose {
            let (t, q, e) = pose_fields(pose);
            for i in 0..3 {
                put_f32(&mut r, at(XYZ_MM) + 2 * i, t[i] as f32, order);
                put_f32(&mut r, at(EULER_DEG) + 2 * i, e[i] as f32, order);
                // Mirror: µm and millidegrees as i32.
                let (um, mdeg) = (units_i32(t[i], 0.001), units_i32(e[i], 0.001));
                put_u32(&mut r, at(MIRROR_XYZ_UM) + 2 * i, um as u32, order);
                put_u32(&mut r, at(MIRROR_EULER_MDEG) + 2 * i, mdeg as u32, order);
            }
            for (i, v) in q.iter().enumerate() {
                put_f32(&mut r, at(QUATERNION) + 2 * i, *v as f32, order);
            }
        }
        let confidence = if s.confidence.is_finite() {
            s.confidence.clamp(0.0, 1.0)
        } else {
            0.0
        };
        put_f32(&mut r, at(CONFIDENCE), confidence, order);
        r[at(LATENCY)] = units_u16(s.latency_ms, 0.1);
        r[at(RATE)] = units_u16(s.rate_fps, 0.1);
        r[at(FRAMES_SINCE_SEEN)] = s.frames_since_seen;
        put_u32(&mut r, at(FRAMES_PROCESSED), s.frames_processed, order);
        put_u32(&mut r, at(FRAMES_DROPPED), s.frames_dropped, order);
        r[at(RECIPE)] = s.recipe.saturating_add(1);
        r[at(MIRROR_CONFIDENCE)] = units_u16(confidence as f64, 0.001);
        r[at(MIRROR_RESULT_SEQ)] = s.result_seq as u16;
        if let Some(robot) = &s.robot {
            r[at(ROBOT_CONVENTION)] = robot.convention.code();
            put_u32(&mut r, at(ROBOT_RESULT_SEQ), s.result_seq, order);
            // A pose in the base: x, y, z in mm, then the rotation in the robot's convention.
            let put_in_base = |r: &mut [u16], xyz: u16, rot: u16, t: Vector3<f64>, q| {
                put_mm(r, at(xyz), t, order);
                let fields = robot.convention.fields(&q);
                for (i, v) in fields.iter().enumerate() {
                    put_f32(r, at(rot) + 2 * i, *v as f32, order);
                }
            };
            if let Some(pose_bo) = s
                .pose
                .as_ref()
                .and_then(|p| robot.pose_of(p, s.flange.as_ref()))
            {
                let (t, q) = (pose_bo.translation(), pose_bo.rotation());
                put_in_base(&mut r, ROBOT_XYZ_MM, ROBOT_ROTATION, t, q);
            }
            r[at(HANDEYE_STATIONS)] = s.handeye.stations;
            r[at(HANDEYE_STATE)] = s.handeye.state;
            r[at(HANDEYE_REJECTED)] = s.handeye.rejected;
            put_f32(
                &mut r,
                at(HANDEYE_TRANSLATION_RMS),
                s.handeye.translation_rms_mm,
                order,
            );
            put_f32(
                &mut r,
                at(HANDEYE_ROTATION_RMS),
                s.handeye.rotation_rms_deg,
                order,
            );
            if let Some(pick) = &s.pick {
                put_u32(&mut r, at(PICK_RESULT_SEQ), s.result_seq, order);
                let (t, q) = (pick.tool.translation(), pick.tool.rotation());
                put_in_base(&mut r, PICK_XYZ_MM, PICK_ROTATION, t, q);
                put_mm(
                    &mut r,
                    at(PICK_APPROACH_MM),
                    pick.approach.translation(),
                    order,
                );
                r[at(PICK_POINT)] = (pick.point + 1).min(u16::MAX as usize) as u16;
                r[at(PICK_REACHABLE)] = u16::from(pick.reachable);
                put_f32(&mut r, at(PICK_TILT_DEG), pick.tilt_deg as f32, order);
            }
        }
        let t = &s.trigger;
        r[at(TRIGGER_BITS)] = t.bits();
        r[at(TRIGGER_ID)] = t.id;
        r[at(TRIGGER_OUTCOME)] = t.outcome;
        r[at(TRIGGER_FOUND)] = t.found;
        r[at(TRIGGER_INDEX)] = t.index;
        r[at(TRIGGER_PICKABILITY)] = units_u16(t.pickability, 0.001);
        r[at(TRIGGER_TIME_MS)] = units_u16(t.time_ms, 1.0);
        InputImage { regs: r }
    }

    /// Registers `[addr, addr + qty)` for FC03/FC04: the whole range must lie inside the result
    /// block, the mirror or (for the command block) [`CommandBlock::read`].
    pub fn read(&self, addr: u16, qty: u16) -> Result<Vec<u16>, MapException> {
        check_read_quantity(qty)?;
        let end = addr as u32 + qty as u32 - 1;
        for (lo, hi) in [RESULT_BLOCK, MIRROR_BLOCK, (ROBOT_BLOCK.0, TRIGGER_BLOCK.1)] {
            if addr >= lo && end <= hi as u32 {
                return Ok(self.regs[addr as usize..=end as usize].to_vec());
            }
        }
        Err(MapException::IllegalDataAddress)
    }
}

pub(super) fn check_read_quantity(qty: u16) -> Result<(), MapException> {
    if qty == 0 || qty > MAX_READ {
        return Err(MapException::IllegalDataValue);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    fn f32_at(regs: &[u16], i: usize, order: WordOrder) -> f32 {
        let (a, b) = (regs[i] as u32, regs[i + 1] as u32);
        f32::from_bits(match order {
            WordOrder::Big => (a << 16) | b,
            WordOrder::Little => (b << 16) | a,
        })
    }

    fn sample() -> Snapshot {
        let rot = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3);
        Snapshot {
            heartbeat: 7,
            status: Status {
                camera_ok: true,
                pose_valid: true,
                tracking: true,
                ..Status::default()
            },
            state: State::Tracking,
            result_seq: 0x0001_0002,
            frame_seq: 99,
            capture_ms: 123_456,
            pose: Some(PoseCo::from_parts(
                rot,
                Vector3::new(0.0125, -0.0031, 0.4567),
            )),
            confidence: 0.87,
            latency_ms: 12.34,
            rate_fps: 29.97,
            frames_since_seen: 0,
            frames_processed: 0x0003_0004,
            frames_dropped: 5,
            ..Snapshot::default()
        }
    }

    /// The robot block on a worked example: the camera 1 m along the base's x and 0.5 m up,
    /// looking straight down (a half turn about x); the part 12.5 mm right, 3.1 mm up in the
    /// image and 456.7 mm in front, axes as the camera's. In the base frame: x = 1000 + 12.5,
    /// y = −(−3.1) = 3.1, z = 500 − 456.7 = 43.3 mm, rotated by the same half turn: KUKA
    /// A, B, C = 0, 0, 180.
    #[test]
    fn robot_block_gives_the_pose_in_the_base_frame() {
        use crate::geometry::{PoseBc, PoseBf, PoseFc};
        use crate::robot::{CameraMount, Convention, Mount, RobotFrame};
        let down = UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0);
        let mut s = sample();
        s.pose = Some(PoseCo::from_parts(
            UnitQuaternion::identity(),
            Vector3::new(0.0125, -0.0031, 0.4567),
        ));
        let image = InputImage::encode(&s, WordOrder::Big);
        assert_eq!(
            image.read(120, 20).unwrap(),
            vec![0; 20],
            "no [robot]: zeros, convention 0"
        );
        s.robot = Some(RobotFrame {
            mount: Mount::EyeToHand,
            camera: Some(CameraMount::InBase(PoseBc::from_parts(
                down,
                Vector3::new(1.0, 0.0, 0.5),
            ))),
            convention: Convention::KukaAbc,
        });
        let r = InputImage::encode(&s, WordOrder::Big)
            .read(120, 50)
            .unwrap();
        assert_eq!((r[0], r[1]), (0x0001, 0x0002), "the result sequence");
        let f = |i: usize| f32_at(&r, i, WordOrder::Big);
        let (x, y, z) = (f(2), f(4), f(6));
        assert!((x - 1012.5).abs() < 1e-3 && (y - 3.1).abs() < 1e-3 && (z - 43.3).abs() < 1e-3);
        let (a, b, c) = (f(8), f(10), f(12));
        assert!(
            a.abs() < 1e-4 && b.abs() < 1e-4 && (c.abs() - 180.0).abs() < 1e-4,
            "{a} {b} {c}"
        );
        assert_eq!(f(14), 0.0);
        assert_eq!(r[16], 2, "convention code: kuka_abc");
        assert_eq!(r[20..50], [0; 30], "no pick without [[pick]]");
        assert_eq!(
            InputImage::encode(&s, WordOrder::Big).read(116, 4),
            Err(MapException::IllegalDataAddress),
            "116–119 are not mapped"
        );
        // A camera on the arm, 100 mm along the flange's z, looking along it: without the
        // flange's pose of the frame (tracking) no pose in the base; with the flange 500 mm
        // above the base's origin turned a half turn about x (the trigger's), the part is at
        // x = 12.5, y = 3.1, z = 500 − 100 − 456.7 = −56.7 mm, A, B, C = 0, 0, 180.
        s.robot = Some(RobotFrame {
            mount: Mount::EyeInHand,
            camera: Some(CameraMount::InFlange(PoseFc::from_parts(
                UnitQuaternion::identity(),
                Vector3::new(0.0, 0.0, 0.1),
            ))),
            convention: Convention::KukaAbc,
        });
        let r = InputImage::encode(&s, WordOrder::Big)
            .read(120, 20)
            .unwrap();
        assert_eq!(r[2..16], [0; 14], "no flange pose: no pose in the base");
        s.flange = Some(PoseBf::from_parts(down, Vector3::new(0.0, 0.0, 0.5)));
        let r = InputImage::encode(&s, WordOrder::Big)
            .read(120, 20)
            .unwrap();
        let f = |i: usize| f32_at(&r, i, WordOrder::Big);
        let (x, y, z) = (f(2), f(4), f(6));
        assert!(
            (x - 12.5).abs() < 1e-3 && (y - 3.1).abs() < 1e-3 && (z + 56.7).abs() < 1e-3,
            "{x} {y} {z}"
        );
        assert!((f(12).abs() - 180.0).abs() < 1e-4);
    }

    #[test]
    fn worked_example_abcd() {
        let img = InputImage::encode(&sample(), WordOrder::Big);
        let r = img.read(0, 35).unwrap();
        assert_eq!(r[0], 7);
        assert_eq!(r[1], 0b1_1001); // camera ok, pose valid, tracking
        assert_eq!(r[2], 4);
        assert_eq!((r[4], r[5]), (0x0001, 0x0002)); // high word first
        assert!((f32_at(&r, 10, WordOrder::Big) - 12.5).abs() < 1e-4);
        assert!((f32_at(&r, 14, WordOrder::Big) - 456.7).abs() < 1e-3);
        // Euler Z-Y-X: rx, ry, rz = roll, pitch, yaw.
        assert!((f32_at(&r, 24, WordOrder::Big) - 0.1f32.to_degrees()).abs() < 1e-3);
        assert!((f32_at(&r, 26, WordOrder::Big) + 0.2f32.to_degrees()).abs() < 1e-3);
        assert!((f32_at(&r, 28, WordOrder::Big) - 0.3f32.to_degrees()).abs() < 1e-3);
        assert!((f32_at(&r, 30, WordOrder::Big) - 0.87).abs() < 1e-6);
        assert_eq!(r[32], 123); // 12.3 ms in 0.1 ms units
        assert_eq!(r[33], 300);
        let r = img.read(0, 39).unwrap();
        assert_eq!(r[35..39], [0x0003, 0x0004, 0, 5]);
        // The mirror agrees with the floats.
        let m = img.read(100, 16).unwrap();
        let i32_at = |i: usize| (((m[i] as u32) << 16) | m[i + 1] as u32) as i32;
        assert_eq!(i32_at(0), 12_500);
        assert_eq!(i32_at(2), -3_100);
        assert_eq!(i32_at(4), 456_700);
        assert_eq!(i32_at(6), (0.1f64.to_degrees() * 1000.0).round() as i32);
        assert_eq!(m[12], 870);
        assert_eq!(m[13], 0x0002);
        let d = Decoded::from_registers(&r, &m, WordOrder::Big).unwrap();
        assert!(d.blocks_agree());
        assert_eq!(d.result_seq, 0x0001_0002);
        assert_eq!((d.frames_processed, d.frames_dropped), (0x0003_0004, 5));
        assert!((d.xyz_mm[0] - 12.5).abs() < 1e-4);
        let little = InputImage::encode(&sample(), WordOrder::Little);
        let d2 = Decoded::from_registers(
            &little.read(0, 39).unwrap(),
            &little.read(100, 16).unwrap(),
            WordOrder::Little,
        )
        .unwrap();
        assert_eq!(d, d2);
    }

    #[test]
    fn little_word_order_swaps_words_only() {
        let big = InputImage::encode(&sample(), WordOrder::Big)
            .read(0, 50)
            .unwrap();
        let little = InputImage::encode(&sample(), WordOrder::Little)
            .read(0, 50)
            .unwrap();
        assert_eq!(big[..4], little[..4]);
        for i in (4..32).step_by(2) {
            assert_eq!(
                (big[i], big[i + 1]),
                (little[i + 1], little[i]),
                "register {i}"
            );
        }
    }

    #[test]
    fn addresses_and_quantities_are_checked() {
        let img = InputImage::encode(&sample(), WordOrder::Big);
        assert_eq!(img.read(0, 0), Err(MapException::IllegalDataValue));
        assert_eq!(img.read(0, 126), Err(MapException::IllegalDataValue));
        assert_eq!(img.read(0, 0x8000), Err(MapException::IllegalDataValue));
        assert_eq!(
            img.read(40, 20),
            Err(MapException::IllegalDataAddress),
            "spans the gap"
        );
        assert_eq!(img.read(65535, 1), Err(MapException::IllegalDataAddress));
        assert_eq!(
            img.read(65535, 125),
            Err(MapException::IllegalDataAddress),
            "no overflow"
        );
        assert_eq!(img.read(39, 1).unwrap(), vec![1], "recipe 1 in use");
        assert_eq!(
            img.read(40, 10).unwrap(),
            vec![0; 10],
            "reserved reads as 0"
        );
        // Saturation: a huge latency does not wrap.
        let s = Snapshot {
            latency_ms: 1e9,
            ..sample()
        };
        assert_eq!(
            InputImage::encode(&s, WordOrder::Big).read(32, 1).unwrap(),
            vec![u16::MAX]
        );
    }

    #[test]
    fn command_handshake() {
        let mut c = CommandBlock::default();
        assert_eq!(c.write(200, &[2, 320, 240]), Ok(()));
        assert_eq!(c.take_pending(), None, "no sequence change yet");
        assert_eq!(c.write(203, &[1]), Ok(()));
        assert_eq!(c.take_pending(), Some(Command::Enroll { x: 320, y: 240 }));
        assert_eq!(c.read(210, 2).unwrap(), vec![1, CommandResult::Busy as u16]);
        c.finish(CommandResult::Ok);
        assert_eq!(c.read(211, 1).unwrap(), vec![0]);
        // Writing the same sequence again does nothing; a new one runs again.
        c.write(203, &[1]).unwrap();
        assert_eq!(c.take_pending(), None);
        c.write(200, &[99]).unwrap();
        c.write(203, &[2]).unwrap();
        assert_eq!(c.take_pending(), None, "unknown code");
        assert_eq!(
            c.read(210, 2).unwrap(),
            vec![2, CommandResult::Rejected as u16]
        );
        // Read-only and outside registers refuse writes, all or nothing.
        assert_eq!(c.write(210, &[5]), Err(MapException::IllegalDataAddress));
        assert_eq!(
            c.write(203, &[1, 2, 3]),
            Err(MapException::IllegalDataAddress)
        );
        assert_eq!(c.write(10, &[1]), Err(MapException::IllegalDataAddress));
        assert_eq!(c.write(200, &[]), Err(MapException::IllegalDataValue));
        assert_eq!(c.read(199, 2), Err(MapException::IllegalDataAddress));
        // The flange pose for a hand-eye station: 220–233 only, whole or not at all.
        let flange: Vec<u16> = (1..=14).collect();
        assert_eq!(c.write(220, &flange), Ok(()));
        assert_eq!(c.read(220, 14).unwrap(), flange);
        assert_eq!(c.write(219, &[1, 2]), Err(MapException::IllegalDataAddress));
        assert_eq!(c.write(233, &[1, 2]), Err(MapException::IllegalDataAddress));
        assert_eq!(c.write(205, &[1]), Err(MapException::IllegalDataAddress));
        // The trigger carries the id in 204, written with the code and the sequence, and the
        // flange pose written before (a camera on the arm).
        let want: [u16; 14] = std::array::from_fn(|i| i as u16 + 1);
        c.write(200, &[9, 0, 0, 4, 777]).unwrap();
        assert_eq!(
            c.take_pending(),
            Some(Command::Trigger {
                id: 777,
                flange: want
            })
        );
        assert_eq!(c.read(204, 1).unwrap(), vec![777]);
        c.write(200, &[5]).unwrap();
        c.write(203, &[5]).unwrap();
        assert_eq!(
            c.take_pending(),
            Some(Command::HandEye(HandEyeCommand::AddStation {
                flange: want
            }))
        );
        assert_eq!(c.read(234, 6).unwrap(), vec![0; 6]);
        assert_eq!(c.read(239, 2), Err(MapException::IllegalDataAddress));
    }
}
