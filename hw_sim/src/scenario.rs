//! The scenarios of DESIGN.md section 3: how the part (and an occluder) move over a run.
//!
//! Every scenario fits the number of frames it is given: `out_of_view` is gone for the middle
//! third, `long_absence` for the middle 60 %, `occlusion` sweeps its occluder over the part and
//! back across the whole run. Motion is a pure function of time, the run length and the seed.

use std::f64::consts::{PI, TAU};
use std::fmt;
use std::str::FromStr;

use nalgebra::{UnitQuaternion, Vector3};
use superpose::rng::Rng;

/// Frame rate of every simulated sequence.
pub const FPS: f64 = 30.0;

/// A named test case.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scenario {
    /// The part lies still.
    Static,
    /// The part slides and turns slowly on the table (≈ 3 cm/s, 10°/s).
    Slow,
    /// The part is carried through the air: ≥ 1 m/s and ≥ 180°/s, with tilts.
    Fast,
    /// A plate passes between camera and part, covering up to 70 % of it.
    Occlusion,
    /// The part leaves the view for the middle third and comes back elsewhere.
    OutOfView,
    /// As `OutOfView`, gone for the middle 60 % (750 frames = 15 s gone).
    LongAbsence,
    /// Distractor parts around the part, some gears of the same family, one touching it.
    Clutter,
    /// Slow motion under a harsh sensor model.
    Noise,
    /// A bin of 5–12 identical parts lying still, touching and stacked: what a picking
    /// cell's trigger sees (every copy is BOP obj_id 1).
    Bin,
}

impl Scenario {
    /// All scenarios.
    pub const ALL: [Scenario; 9] = [
        Scenario::Static,
        Scenario::Slow,
        Scenario::Fast,
        Scenario::Occlusion,
        Scenario::OutOfView,
        Scenario::LongAbsence,
        Scenario::Clutter,
        Scenario::Noise,
        Scenario::Bin,
    ];

    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Scenario::Static => "static",
            Scenario::Slow => "slow",
            Scenario::Fast => "fast",
            Scenario::Occlusion => "occlusion",
            Scenario::OutOfView => "out_of_view",
            Scenario::LongAbsence => "long_absence",
            Scenario::Clutter => "clutter",
            Scenario::Noise => "noise",
            Scenario::Bin => "bin",
        }
    }
}

impl FromStr for Scenario {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Scenario::ALL
            .iter()
            .copied()
            .find(|sc| sc.name() == s)
            .ok_or_else(|| {
                let names: Vec<_> = Scenario::ALL.iter().map(|s| s.name()).collect();
                format!(
                    "unknown scenario {s:?} (expected one of {})",
                    names.join(", ")
                )
            })
    }
}

impl fmt::Display for Scenario {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Where the part's centre is and how it is turned, in the world (table) frame; `None` while
/// the part is away.
#[derive(Clone, Copy, Debug)]
pub struct PartState {
    /// Centre of the part's bounding box, metres (z up from the table).
    pub center: Vector3<f64>,
    /// Orientation of the model in the world.
    pub rotation: UnitQuaternion<f64>,
}

/// The motion of one run.
#[derive(Clone, Debug)]
pub struct Motion {
    scenario: Scenario,
    duration_s: f64,
    /// Half the part's height, metres (so it rests on the table).
    rest_height_m: f64,
    yaw0: f64,
    start_xy: (f64, f64),
    return_xy: (f64, f64),
    return_yaw: f64,
}

impl Motion {
    /// The motion of `scenario` over `frames` frames for a part of the given height, seeded.
    pub fn new(scenario: Scenario, frames: u32, part_height_m: f64, seed: u64) -> Self {
        let mut rng = Rng::new(seed).fork(0x4d4f54);
        Motion {
            scenario,
            duration_s: frames.max(1) as f64 / FPS,
            rest_height_m: part_height_m / 2.0,
            yaw0: rng.range(0.0, TAU),
            start_xy: (rng.range(-0.03, 0.03), rng.range(-0.02, 0.02)),
            return_xy: (rng.range(-0.06, 0.06), rng.range(-0.04, 0.04)),
            return_yaw: rng.range(0.0, TAU),
        }
    }

    pub(crate) fn duration(&self) -> f64 {
        self.duration_s
    }

    /// Fractions of the run `(leave, come back)` during which the part is away, if it leaves.
    pub fn absence(&self) -> Option<(f64, f64)> {
        match self.scenario {
            Scenario::OutOfView => Some((1.0 / 3.0, 2.0 / 3.0)),
            Scenario::LongAbsence => Some((0.2, 0.8)),
            _ => None,
        }
    }

    /// The part at time `t` seconds from the start.
    pub fn part(&self, t: f64) -> Option<PartState> {
        let on_table = |x: f64, y: f64, yaw: f64| PartState {
            center: Vector3::new(x, y, self.rest_height_m),
            rotation: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        };
        let (x0, y0) = self.start_xy;
        let slow_yaw = self.yaw0 + 10f64.to_radians() * t;
        match self.scenario {
            Scenario::Bin => Some(on_table(x0, y0, self.yaw0)),
            Scenario::Static | Scenario::Occlusion => {
                Some(on_table(x0, y0, self.yaw0 + 2f64.to_radians() * t))
            }
            Scenario::Clutter => Some(on_table(0.0, 0.0, self.yaw0 + 5f64.to_radians() * t)),
            Scenario::Slow | Scenario::Noise => {
                let phase = TAU * t / 12.0;
                Some(on_table(
                    x0 + 0.04 * phase.sin(),
                    y0 + 0.02 * (1.0 - phase.cos()),
                    slow_yaw,
                ))
            }
            Scenario::Fast => {
                // A figure of eight in the air, 5 cm above the table, turning at 240°/s and
                // rocking ±25°: peak speed ≈ 1.3 m/s.
                let w = TAU * 1.5;
                let center = Vector3::new(
                    0.09 * (w * t).sin(),
                    0.05 * (2.0 * w * t + 0.5).sin(),
                    self.rest_height_m + 0.05,
                );
                let spin = UnitQuaternion::from_axis_angle(
                    &Vector3::z_axis(),
                    self.yaw0 + 240f64.to_radians() * t,
                );
                let rock = UnitQuaternion::from_axis_angle(
                    &Vector3::x_axis(),
                    25f64.to_radians() * (TAU * 1.0 * t).sin(),
                ) * UnitQuaternion::from_axis_angle(
                    &Vector3::y_axis(),
                    15f64.to_radians() * (TAU * 0.7 * t).cos(),
                );
                Some(PartState {
                    center,
                    rotation: rock * spin,
                })
            }
            Scenario::OutOfView | Scenario::LongAbsence => {
                let (leave, back) = self.absence().expect("leaving scenarios have an absence");
                let f = t / self.duration_s;
                // Slides out along +x over the last 15 % of the first part, back in from −y
                // over the first 15 % of the last part, to a new place and orientation.
                let slide = 0.15;
                if f < leave {
                    let s = ((f / leave - (1.0 - slide)) / slide).clamp(0.0, 1.0);
                    Some(on_table(x0 + 0.5 * s * s, y0, slow_yaw))
                } else if f < back {
                    None
                } else {
                    let s = (((f - back) / (1.0 - back)) / slide).clamp(0.0, 1.0);
                    let (x1, y1) = self.return_xy;
                    Some(on_table(
                        x1,
                        y1 - 0.4 * (1.0 - s).powi(2),
                        self.return_yaw + 10f64.to_radians() * t,
                    ))
                }
            }
        }
    }

    /// Occluder sweep: 0 (clear) → 1 (peak cover) → 0 over the run.
    pub fn occluder_phase(&self, t: f64) -> Option<f64> {
        (self.scenario == Scenario::Occlusion).then(|| (PI * t / self.duration_s).sin().max(0.0))
    }

    /// Peak speed (m/s) and peak angular speed (deg/s) over the run, measured frame to frame.
    pub fn peak_speeds(&self) -> (f64, f64) {
        let n = (self.duration_s * FPS).round() as u32;
        let (mut v, mut w) = (0.0f64, 0.0f64);
        for i in 1..n {
            let (t0, t1) = ((i - 1) as f64 / FPS, i as f64 / FPS);
            if let (Some(a), Some(b)) = (self.part(t0), self.part(t1)) {
                v = v.max((b.center - a.center).norm() * FPS);
                w = w.max(a.rotation.angle_to(&b.rotation).to_degrees() * FPS);
            }
        }
        (v, w)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_is_fast_and_absences_fit_the_run() {
        let (v, w) = Motion::new(Scenario::Fast, 90, 0.01, 7).peak_speeds();
        assert!(v >= 1.0 && w >= 180.0, "{v} m/s {w} deg/s");
        let m = Motion::new(Scenario::LongAbsence, 750, 0.01, 1);
        let gone = (0..750)
            .filter(|&i| m.part(i as f64 / FPS).is_none())
            .count();
        assert!((449..=451).contains(&gone), "{gone} frames gone");
        assert!("nope".parse::<Scenario>().is_err());
        assert_eq!("out_of_view".parse::<Scenario>(), Ok(Scenario::OutOfView));
    }
}
