//! Pick points: grasps defined on the part's CAD (`[[pick]]`), turned into the gripper's pose
//! in the robot's base frame for the part's published pose. A symmetric part has as many
//! equivalent grasps as symmetries; the one published is the one the robot reaches best: its
//! tool axis nearest the configured tool direction (a gripper pointing down), then the least
//! wrist turn (its x axis nearest the base's x, seen along that direction). The approach pose
//! lies `approach` back along the tool axis.

use nalgebra::{Isometry3, Translation3, Vector3};

use crate::geometry::{PoseBo, PoseBt, PoseOt};

/// One grasp on the part.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PickPoint {
    /// The tool's pose in the CAD frame at the grasp.
    pub grasp: PoseOt,
    /// How far back along the tool's z the approach pose lies, metres.
    pub approach_m: f64,
}

/// The grasps and how to choose among them.
#[derive(Clone, Debug, PartialEq)]
pub struct PickSettings {
    /// The grasps, in the order of `[[pick]]`.
    pub points: Vec<PickPoint>,
    /// The tool axis the robot prefers, base frame (unit).
    pub tool_direction: Vector3<f64>,
    /// A grasp whose tool axis is further than this from `tool_direction` is published but
    /// marked not reachable.
    pub max_tilt_deg: f64,
}

/// The grasp chosen for one pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pick {
    /// Where the tool must be.
    pub tool: PoseBt,
    /// Where it comes from: `approach` back along its axis.
    pub approach: PoseBt,
    /// Which `[[pick]]` (0-based).
    pub point: usize,
    /// The angle between the tool axis and the preferred direction, degrees.
    pub tilt_deg: f64,
    /// Whether that angle is within `max_tilt_deg`.
    pub reachable: bool,
}

/// The best grasp for the part at `pose` (its symmetries `symmetry`, identity included);
/// `None` without grasps.
pub fn choose(settings: &PickSettings, symmetry: &[Isometry3<f64>], pose: &PoseBo) -> Option<Pick> {
    let dir = settings.tool_direction.normalize();
    // The wrist's reference: the base's x seen along the tool direction.
    let x_ref = {
        let x = Vector3::x() - dir * dir.x;
        if x.norm() > 1e-6 {
            x.normalize()
        } else {
            Vector3::y()
        }
    };
    // The best so far, with its wrist turn.
    let mut best: Option<(f64, Pick)> = None;
    for (i, p) in settings.points.iter().enumerate() {
        for s in symmetry {
            let tool = *pose * PoseOt::from_isometry(s * p.grasp.isometry());
            let r = tool.rotation_matrix();
            let (z, x) = (r.column(2).into_owned(), r.column(0).into_owned());
            let tilt = z.dot(&dir).clamp(-1.0, 1.0).acos().to_degrees();
            let x_flat = x - dir * x.dot(&dir);
            let turn = if x_flat.norm() > 1e-9 {
                x_flat
                    .normalize()
                    .dot(&x_ref)
                    .clamp(-1.0, 1.0)
                    .acos()
                    .to_degrees()
            } else {
                0.0
            };
            // Tilt first (half a degree apart is the same), then the wrist's turn.
            let better = best.as_ref().is_none_or(|(bw, b)| {
                tilt < b.tilt_deg - 0.5 || (tilt <= b.tilt_deg + 0.5 && turn < *bw)
            });
            if better {
                let back = Isometry3::from_parts(
                    Translation3::new(0.0, 0.0, -p.approach_m),
                    nalgebra::UnitQuaternion::identity(),
                );
                let approach = PoseBt::from_isometry(tool.isometry() * back);
                best = Some((
                    turn,
                    Pick {
                        tool,
                        approach,
                        point: i,
                        tilt_deg: tilt,
                        reachable: tilt <= settings.max_tilt_deg,
                    },
                ));
            }
        }
    }
    best.map(|(_, p)| p)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;
    use std::f64::consts::PI;

    /// A gear lying on the table (its axis up, +z of the base), grasped at its bore from
    /// above: the grasp's tool z is the gear's −z. The gear is 4-fold for the test.
    fn gear_case() -> (PickSettings, Vec<Isometry3<f64>>) {
        let grasp = PoseOt::from_parts(
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI),
            Vector3::new(0.0, 0.0, 0.004),
        );
        let settings = PickSettings {
            points: vec![PickPoint {
                grasp,
                approach_m: 0.05,
            }],
            tool_direction: -Vector3::z(),
            max_tilt_deg: 30.0,
        };
        let sym = (0..4)
            .map(|k| Isometry3::rotation(Vector3::z() * (k as f64 * PI / 2.0)))
            .collect();
        (settings, sym)
    }

    #[test]
    fn a_grasp_from_above_keeps_the_wrist_still_whatever_tooth_faces_it() {
        let (settings, sym) = gear_case();
        // The gear lies turned 100° about its axis at (0.6, 0.1, 0.02) in the base.
        let pose = PoseBo::from_parts(
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 100f64.to_radians()),
            Vector3::new(0.6, 0.1, 0.02),
        );
        let pick = choose(&settings, &sym, &pose).unwrap();
        assert!(pick.reachable && pick.tilt_deg < 1e-6, "{pick:?}");
        // Of the turns 100°, 190°, 280°, 10° the wrist takes the one nearest 0: 10°.
        let x = pick.tool.rotation_matrix().column(0).into_owned();
        assert!((x.y.atan2(x.x).to_degrees() - 10.0).abs() < 1e-6, "{x}");
        // The grasp 4 mm above the gear's origin; the approach 50 mm above it.
        let t = pick.tool.translation();
        assert!((t - Vector3::new(0.6, 0.1, 0.024)).norm() < 1e-9, "{t}");
        let a = pick.approach.translation();
        assert!((a - Vector3::new(0.6, 0.1, 0.074)).norm() < 1e-9, "{a}");
    }

    #[test]
    fn a_part_on_its_side_is_marked_out_of_reach() {
        let (settings, sym) = gear_case();
        // Tipped 60° about x: every equivalent grasp tilts 60° from straight down.
        let pose = PoseBo::from_parts(
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 60f64.to_radians()),
            Vector3::new(0.6, 0.1, 0.02),
        );
        let pick = choose(&settings, &sym, &pose).unwrap();
        assert!(
            !pick.reachable && (pick.tilt_deg - 60.0).abs() < 1e-6,
            "{pick:?}"
        );
        // A second grasp on the other face: now it is reachable from above.
        let mut two = settings.clone();
        two.points.push(PickPoint {
            grasp: PoseOt::from_parts(UnitQuaternion::identity(), Vector3::new(0.0, 0.0, -0.004)),
            approach_m: 0.05,
        });
        let flipped = PoseBo::from_parts(
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI),
            Vector3::new(0.6, 0.1, 0.02),
        );
        let pick = choose(&two, &sym, &flipped).unwrap();
        assert_eq!(pick.point, 1);
        assert!(pick.reachable && pick.tilt_deg < 1e-6, "{pick:?}");
    }
}
