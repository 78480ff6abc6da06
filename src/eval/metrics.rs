//! Pose and mask metrics, as the seed paper and BOP define them (DESIGN.md section 7). The one
//! home of ADD, ADD-S, ADD over symmetries and AUC; a mask's IoU is
//! [`Mask::iou`](crate::imaging::Mask::iou), which the pipeline uses too.

use nalgebra::Point3;

use crate::geometry::{KdTree, PoseCo};
use crate::mesh::symmetry::SymmetryGroup;

/// ADD: mean distance between model points under the two poses, metres.
pub fn add(points: &[Point3<f32>], est: &PoseCo, gt: &PoseCo) -> f64 {
    let (e, g) = (est.isometry(), gt.isometry());
    points
        .iter()
        .map(|p| {
            let p = p.cast::<f64>();
            (e * p - g * p).norm()
        })
        .sum::<f64>()
        / points.len().max(1) as f64
}

/// ADD-S: mean over the estimated points of the distance to the nearest ground-truth point,
/// metres (symmetry-agnostic).
pub fn adds(points: &[Point3<f32>], est: &PoseCo, gt: &PoseCo) -> f64 {
    let g = gt.isometry().cast::<f32>();
    let gt_pts: Vec<Point3<f32>> = points.iter().map(|p| g * p).collect();
    let tree = KdTree::new(&gt_pts);
    let e = est.isometry().cast::<f32>();
    points
        .iter()
        .map(|p| {
            tree.nearest(&(e * p))
                .map_or(f64::INFINITY, |r| (r.1 as f64).sqrt())
        })
        .sum::<f64>()
        / points.len().max(1) as f64
}

/// ADD minimised over the part's declared symmetries, metres.
pub fn sym_add(points: &[Point3<f32>], est: &PoseCo, gt: &PoseCo, group: &SymmetryGroup) -> f64 {
    group
        .transforms
        .iter()
        .map(|s| add(points, est, &PoseCo::from_isometry(gt.isometry() * s)))
        .fold(f64::INFINITY, f64::min)
}

/// Fraction of `errors` below `threshold` (missing poses count as errors of +∞).
pub fn accuracy(errors: &[f64], threshold: f64) -> f64 {
    if errors.is_empty() {
        return 0.0;
    }
    errors.iter().filter(|&&e| e < threshold).count() as f64 / errors.len() as f64
}

/// Area under the accuracy–threshold curve for thresholds 0..`max` (YCB-Video uses 0.1 m),
/// normalised to 0..1, integrated over 1000 steps.
pub fn auc(errors: &[f64], max: f64) -> f64 {
    let steps = 1000;
    (0..steps)
        .map(|i| accuracy(errors, max * (i as f64 + 0.5) / steps as f64))
        .sum::<f64>()
        / steps as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imaging::Mask;
    use nalgebra::{UnitQuaternion, Vector3};

    fn square() -> Vec<Point3<f32>> {
        vec![
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
            Point3::new(-1.0, 0.0, 0.0),
            Point3::new(0.0, -1.0, 0.0),
        ]
    }

    #[test]
    fn hand_computed_add_adds_and_symmetric_add() {
        let pts = square();
        let gt = PoseCo::identity();
        // Shift by 3 along x: every point moves 3.
        let shifted = PoseCo::from_parts(UnitQuaternion::identity(), Vector3::new(3.0, 0.0, 0.0));
        assert!((add(&pts, &shifted, &gt) - 3.0).abs() < 1e-12);
        // A quarter turn about z maps the square onto itself: ADD = |p − Rp| = √2 for each
        // point, ADD-S = 0, and ADD over the 4-fold symmetry = 0.
        let turned = PoseCo::from_parts(
            UnitQuaternion::from_scaled_axis(Vector3::z() * std::f64::consts::FRAC_PI_2),
            Vector3::zeros(),
        );
        assert!((add(&pts, &turned, &gt) - 2f64.sqrt()).abs() < 1e-9);
        assert!(adds(&pts, &turned, &gt) < 1e-6);
        let g4 = SymmetryGroup::discrete(4, Vector3::z(), Point3::origin());
        assert!(sym_add(&pts, &turned, &gt, &g4) < 1e-9);
        let g2 = SymmetryGroup::discrete(2, Vector3::z(), Point3::origin());
        assert!((sym_add(&pts, &turned, &gt, &g2) - 2f64.sqrt()).abs() < 1e-9);
        // ADD-S of a shift by 1 along x: points (1,0)→(2,0) nearest (1,0): 1; (0,1)→(1,1)
        // nearest (1,0) or (0,1): 1; (−1,0)→(0,0): 1; (0,−1)→(1,−1): 1. Mean 1.
        let one = PoseCo::from_parts(UnitQuaternion::identity(), Vector3::new(1.0, 0.0, 0.0));
        assert!((adds(&pts, &one, &gt) - 1.0).abs() < 1e-6);
    }

    #[test]
    fn accuracy_auc_and_iou() {
        let errors = [0.01, 0.05, f64::INFINITY, 0.2];
        assert_eq!(accuracy(&errors, 0.06), 0.5);
        // AUC over 0..0.1: the 0.01 error counts for 90 % of thresholds, 0.05 for 50 %.
        assert!((auc(&errors, 0.1) - (0.9 + 0.5) / 4.0).abs() < 1e-3);
        let mut a = Mask::new(4, 1);
        let mut b = Mask::new(4, 1);
        a.data = vec![true, true, false, false];
        b.data = vec![false, true, true, false];
        assert!((a.iou(&b) - 1.0 / 3.0).abs() < 1e-12);
    }
}
