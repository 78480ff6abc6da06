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
    let mut pose = *init;
    let n = p.iterations.max(1);
    let shrink = (p.final_gate_m / p.start_gate_m).powf(1.0 / (n.max(2) - 1) as f64);
    let mut gate = p.start_gate_m;
    for _ in 0..n {
        let (h, g, _, _) = accumulate(model, observed, &pose, gate, p.huber_m);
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
mod tests {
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
}
