//! Point-to-plane ICP of observed points onto the model's surface samples.
//!
//! Each observed point is taken into the model frame and matched to its nearest surface sample
//! (the model's static k-d tree); a match counts only if the sample faces the camera under the
//! current pose (only model points visible from the hypothesis take part) and lies within a
//! distance gate that shrinks over the iterations. The step minimises Huber-weighted
//! point-to-plane residuals along the model normals (Gauss–Newton, 6×6).

use nalgebra::{Matrix6, Point3, Vector3, Vector6};

use super::PoseModel;
use crate::geometry::PoseCo;
use crate::geometry::so3;

/// The most one Gauss–Newton step may move the part, in correspondence gates.
const MAX_STEP_GATES: f64 = 2.0;

/// ICP settings.
#[derive(Clone, Copy, Debug)]
pub struct IcpParams {
    /// Iterations at most.
    pub iterations: u32,
    /// Correspondence gate at the first iteration, metres.
    pub start_gate_m: f64,
    /// Gate at the last iteration, metres (about 3σ of the depth noise).
    pub final_gate_m: f64,
    /// Huber threshold on point-to-plane residuals, metres.
    pub huber_m: f64,
    /// Stop when the update moves the part by less than this, metres.
    pub converged_m: f64,
    /// How firmly the start pose ([`align`]) or the held one ([`align_held`]) holds the
    /// part, as a share of the data's translational information (0: not at all). Tracking
    /// starts at a prediction; what the depth does not constrain (a tube's roll about its
    /// axis, on noisy depth) then stays at the held pose instead of following the noise, while
    /// what it constrains moves by all but this share.
    pub hold: f64,
}

impl IcpParams {
    /// Defaults for a part of `diameter_m`: gate from 25 % of the diameter down to
    /// max(1.5 mm, 5 % of it).
    pub fn for_diameter(diameter_m: f64, iterations: u32) -> Self {
        IcpParams {
            iterations,
            start_gate_m: 0.25 * diameter_m,
            final_gate_m: (0.05 * diameter_m).max(0.0015),
            huber_m: 0.001,
            converged_m: 1e-5,
            hold: 0.0,
        }
    }
}

/// The outcome of ICP.
#[derive(Clone, Copy, Debug)]
pub struct IcpResult {
    /// Refined pose.
    pub pose: PoseCo,
    /// Matched observed points at the last iteration (within its gate).
    pub inliers: usize,
    /// Fraction of observed points within the final gate.
    pub inlier_fraction: f64,
    /// RMS point-to-plane residual of the inliers, metres.
    pub rmse_m: f64,
}

/// Aligns `model` to `observed` (camera frame) starting from `init`.
pub fn align(
    model: &PoseModel,
    observed: &[Point3<f32>],
    init: &PoseCo,
    p: &IcpParams,
) -> IcpResult {
    align_held(model, observed, init, init, p)
}

/// [`align`] from `init`, its hold (`IcpParams::hold`) at `held` instead of at the start.
pub fn align_held(
    model: &PoseModel,
    observed: &[Point3<f32>],
    init: &PoseCo,
    held: &PoseCo,
    p: &IcpParams,
) -> IcpResult {
    let mut pose = *init;
    let n = p.iterations.max(1);
    let shrink = (p.final_gate_m / p.start_gate_m).powf(1.0 / (n.max(2) - 1) as f64);
    let mut gate = p.start_gate_m;
    for _ in 0..n {
        let (mut h, mut g, _, _) = accumulate(model, observed, &pose, gate, p.huber_m);
        if p.hold > 0.0 {
            hold_at(&mut h, &mut g, model, &pose, held, p.hold);
        }
        let Some(x) = h.cholesky().map(|c| c.solve(&g)) else {
            break;
        };
        // x moves the observed points (model frame): q' = exp(ω) q + τ. The pose absorbs the
        // inverse of that motion.
        let (mut omega, mut tau) = (
            Vector3::new(x[0], x[1], x[2]),
            Vector3::new(x[3], x[4], x[5]),
        );
        // No step moves the part further than twice the gate its matches came from: beyond
        // it the linearisation says nothing, and where few matches leave a direction
        // unconstrained (a cylinder seen end-on) an unbounded step throws the pose metres
        // away (the round peg's registrations in the corpus's fast scenes: 78 → 93 % ADD-S).
        // One gate is tighter than the fine alignment needs on real depth (a YCB-V can's
        // registration stops short and is refused).
        let reach =
            (omega.cross(&model.center.coords) + tau).norm() + omega.norm() * model.radius_m;
        if reach > MAX_STEP_GATES * gate {
            omega *= MAX_STEP_GATES * gate / reach;
            tau *= MAX_STEP_GATES * gate / reach;
        }
        let delta = PoseCo::from_parts(so3::exp(&omega), tau);
        pose = PoseCo::from_isometry(pose.isometry() * delta.isometry().inverse());
        let moved = tau.norm() + omega.norm() * model.diameter_m * 0.5;
        gate = (gate * shrink).max(p.final_gate_m);
        if moved < p.converged_m {
            break;
        }
    }
    let (_, _, inliers, sq) = accumulate(model, observed, &pose, p.final_gate_m, p.huber_m);
    IcpResult {
        pose,
        inliers,
        inlier_fraction: inliers as f64 / observed.len().max(1) as f64,
        rmse_m: (sq / inliers.max(1) as f64).sqrt(),
    }
}

/// Adds to the normal equations a prior that holds the part at `start`: in rotation about the
/// part's centre and in the centre's position, each direction worth `share` of the data's
/// mean translational information (rotations scaled by the part's radius, the lever of its
/// surface).
fn hold_at(
    h: &mut Matrix6<f64>,
    g: &mut Vector6<f64>,
    model: &PoseModel,
    pose: &PoseCo,
    start: &PoseCo,
    share: f64,
) {
    let weight = share * (h[(3, 3)] + h[(4, 4)] + h[(5, 5)]) / 3.0;
    // The observed points' motion in the model frame since the start (a step composes onto
    // it), as a rotation and the shift of the centre.
    let moved = pose.isometry().inverse() * start.isometry();
    let c = model.center.coords;
    let turn = so3::log(&moved.rotation);
    let shift = moved.rotation * c + moved.translation.vector - c;
    let e = Vector6::new(turn.x, turn.y, turn.z, shift.x, shift.y, shift.z);
    // A step (ω, τ) turns by ω and shifts the centre by ω × c + τ.
    let mut p = Matrix6::identity();
    p.fixed_view_mut::<3, 3>(3, 0)
        .copy_from(&(-c.cross_matrix()));
    let wr = weight * model.radius_m * model.radius_m;
    let d = Matrix6::from_diagonal(&Vector6::new(wr, wr, wr, weight, weight, weight));
    let pd = p.transpose() * d;
    *h += pd * p;
    *g -= pd * e;
}

/// Normal equations of one Gauss–Newton step, the inlier count and the squared residual sum.
fn accumulate(
    model: &PoseModel,
    observed: &[Point3<f32>],
    pose: &PoseCo,
    gate: f64,
    huber: f64,
) -> (Matrix6<f64>, Vector6<f64>, usize, f64) {
    let inv = pose.inverse().isometry().cast::<f32>();
    let rot = pose.rotation().cast::<f32>();
    let gate2 = (gate * gate) as f32;
    let mut h = Matrix6::zeros();
    let mut g = Vector6::zeros();
    let (mut inliers, mut sq) = (0usize, 0.0f64);
    for q in observed {
        let qm = inv * q;
        let Some((j, _)) = model.nearest.nearest_within(&qm, gate2) else {
            continue;
        };
        let n = model.normals[j];
        // Visible from the camera: the normal, in the camera frame, points back along the ray.
        if (rot * n).dot(&q.coords) >= 0.0 {
            continue;
        }
        let pm = model.points[j];
        let r = ((qm - pm).dot(&n)) as f64;
        let w = if r.abs() <= huber {
            1.0
        } else {
            huber / r.abs()
        };
        let qn = qm.coords.cast::<f64>().cross(&n.cast::<f64>());
        let nn = n.cast::<f64>();
        let jrow = Vector6::new(qn.x, qn.y, qn.z, nn.x, nn.y, nn.z);
        h += w * jrow * jrow.transpose();
        g -= w * r * jrow;
        inliers += 1;
        sq += r * r;
    }
    // A little damping keeps directions the data do not constrain (a flat face) still.
    for i in 0..6 {
        h[(i, i)] += 1e-9 + h[(i, i)] * 1e-6;
    }
    (h, g, inliers, sq)
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::mesh::primitives;
    use crate::mesh::symmetry::SymmetrySpec;
    use nalgebra::UnitQuaternion;
    use std::sync::Arc;

    #[test]
    fn recovers_a_small_offset_on_a_box() {
        let mesh = Arc::new(primitives::cuboid([0.04, 0.03, 0.02]));
        let model = PoseModel::new(mesh, &SymmetrySpec::None);
        let truth = PoseCo::from_parts(
            UnitQuaternion::from_euler_angles(0.5, 0.4, 0.3),
            Vector3::new(0.01, 0.0, 0.4),
        );
        // Observed: the front-facing samples under the true pose.
        let rot = truth.rotation().cast::<f32>();
        let iso = truth.isometry().cast::<f32>();
        let observed: Vec<Point3<f32>> = model
            .points
            .iter()
            .zip(&model.normals)
            .filter(|(p, n)| (rot * *n).dot(&(iso * *p).coords) < 0.0)
            .map(|(p, _)| iso * p)
            .collect();
        let init = PoseCo::from_parts(
            truth.rotation() * UnitQuaternion::from_euler_angles(0.08, -0.06, 0.05),
            truth.translation() + Vector3::new(0.004, -0.003, 0.005),
        );
        let out = align(
            &model,
            &observed,
            &init,
            &IcpParams::for_diameter(model.diameter_m, 30),
        );
        assert!(out.pose.rotation_angle_to(&truth) < 0.01, "{:?}", out.pose);
        assert!(out.pose.translation_distance_to(&truth) < 0.0005);
        assert!(out.inlier_fraction > 0.95);
    }

    /// The front-facing samples of `model` under `pose`, each moved along its ray by noise of
    /// σ `sigma_m` (seeded).
    fn noisy_view(model: &PoseModel, pose: &PoseCo, sigma_m: f64, seed: u64) -> Vec<Point3<f32>> {
        let mut rng = crate::rng::Rng::new(seed);
        let (rot, iso) = (pose.rotation().cast::<f32>(), pose.isometry().cast::<f32>());
        model
            .points
            .iter()
            .zip(&model.normals)
            .filter(|(p, n)| (rot * *n).dot(&(iso * *p).coords) < 0.0)
            .map(|(p, _)| {
                let q = iso * p;
                q + q.coords.normalize() * (rng.normal() * sigma_m) as f32
            })
            .collect()
    }

    /// A bar 12 cm long at 0.6 m, turned off the camera's axes: seen along its length's
    /// normal, rolls about its length are weakly constrained by its narrow faces, and noise
    /// turns them. (`score.rs`'s tests use it too.)
    pub(in crate::pose) fn bar() -> (PoseModel, PoseCo) {
        let mesh = Arc::new(primitives::cuboid([0.12, 0.022, 0.018]));
        let model = PoseModel::new(mesh, &SymmetrySpec::None);
        let truth = PoseCo::from_parts(
            UnitQuaternion::from_euler_angles(0.3, 0.2, 0.1),
            Vector3::new(0.0, 0.0, 0.6),
        );
        (model, truth)
    }

    #[test]
    fn a_hold_keeps_a_pose_the_noise_would_turn() {
        let (model, truth) = bar();
        let params = IcpParams::for_diameter(model.diameter_m, 12);
        let held = IcpParams {
            hold: 0.05,
            ..params
        };
        let (mut free_turn, mut held_turn) = (0.0, 0.0);
        for seed in 0..8 {
            let observed = noisy_view(&model, &truth, 0.006, seed);
            free_turn += align(&model, &observed, &truth, &params)
                .pose
                .rotation_angle_to(&truth);
            held_turn += align(&model, &observed, &truth, &held)
                .pose
                .rotation_angle_to(&truth);
        }
        assert!(
            held_turn < 0.7 * free_turn,
            "held {held_turn:.4} rad, free {free_turn:.4} rad over 8 frames"
        );
    }

    #[test]
    fn a_hold_still_lets_the_depth_move_the_pose() {
        let (model, truth) = bar();
        let observed = noisy_view(&model, &truth, 0.0, 0);
        let start = PoseCo::from_parts(
            truth.rotation() * UnitQuaternion::from_euler_angles(0.03, -0.02, 0.02),
            truth.translation() + Vector3::new(0.003, -0.002, 0.004),
        );
        let params = IcpParams {
            hold: 0.05,
            ..IcpParams::for_diameter(model.diameter_m, 30)
        };
        let out = align(&model, &observed, &start, &params);
        let (from, to) = (
            start.translation_distance_to(&truth),
            out.pose.translation_distance_to(&truth),
        );
        assert!(
            to < 0.15 * from,
            "{:.2} mm from {:.2} mm",
            to * 1e3,
            from * 1e3
        );
    }
}
