//! Rotational symmetries of parts: the group, detection from the mesh (`auto`), and the
//! canonical, temporally consistent choice among equivalent poses (DESIGN.md section 9).
//!
//! A symmetry `S` is a model-frame transform that maps the mesh onto itself, so poses `T` and
//! `T·S` look identical. A gear with N teeth has the N rotations about its axis (and, when both
//! faces are alike, N half-turns that flip it).

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use super::Mesh;
use crate::geometry::{KdTree, PoseCo};

/// A turned sample counts as the same surface when its mean nearest-neighbour distance to an
/// independent sample is within this factor of the two samples' own distance.
const SAME_SURFACE: f64 = 1.2;

/// Steps used to sample a continuous symmetry.
pub const CONTINUOUS_STEPS: u32 = 360;

/// What the configuration says about a part's symmetry.
#[derive(Clone, Debug, PartialEq)]
pub enum SymmetrySpec {
    /// Not symmetric: every pose is distinct.
    None,
    /// Detect from the mesh and log what was found.
    Auto,
    /// `order` rotations about `axis` (model frame) through the mesh's centre.
    Discrete {
        /// Number of equivalent rotations (teeth of a gear).
        order: u32,
        /// Axis in the model frame.
        axis: Vector3<f64>,
    },
    /// Any rotation about `axis` through the mesh's centre.
    Continuous {
        /// Axis in the model frame.
        axis: Vector3<f64>,
    },
}

/// The symmetry transforms of a part (model frame, identity first).
#[derive(Clone, Debug)]
pub struct SymmetryGroup {
    /// All transforms, identity included, continuous symmetries sampled every 1°.
    pub transforms: Vec<Isometry3<f64>>,
    /// Human-readable summary, e.g. "20-fold about (0, 0, 1)".
    pub description: String,
    /// Axis (model frame, unit) when the group is rotations about one axis.
    pub axis: Option<Vector3<f64>>,
}

impl SymmetryGroup {
    /// No symmetry.
    pub fn none() -> Self {
        SymmetryGroup {
            transforms: vec![Isometry3::identity()],
            description: "none".into(),
            axis: None,
        }
    }

    /// `order` rotations about `axis` through `point`.
    pub fn discrete(order: u32, axis: Vector3<f64>, point: Point3<f64>) -> Self {
        let axis = axis.normalize();
        let transforms = (0..order.max(1))
            .map(|k| {
                about(
                    axis,
                    point,
                    std::f64::consts::TAU * k as f64 / order.max(1) as f64,
                )
            })
            .collect();
        SymmetryGroup {
            transforms,
            description: format!(
                "{order}-fold about ({:.3}, {:.3}, {:.3})",
                axis.x, axis.y, axis.z
            ),
            axis: Some(axis),
        }
    }

    /// Any rotation about `axis` through `point` (sampled every 1°).
    pub fn continuous(axis: Vector3<f64>, point: Point3<f64>) -> Self {
        let mut g = Self::discrete(CONTINUOUS_STEPS, axis, point);
        g.description = format!(
            "continuous about ({:.3}, {:.3}, {:.3})",
            g.axis.unwrap().x,
            g.axis.unwrap().y,
            g.axis.unwrap().z
        );
        g
    }

    /// The group of `transforms` (identity first), its axis that of the rotation that turns
    /// least (for gears: 360°/N about the gear axis).
    pub fn from_transforms(transforms: Vec<Isometry3<f64>>, description: String) -> Self {
        let axis = transforms
            .iter()
            .skip(1)
            .filter_map(|t| {
                t.rotation
                    .axis()
                    .map(|a| (t.rotation.angle(), a.into_inner()))
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, a)| if a.z < 0.0 { -a } else { a });
        SymmetryGroup {
            description,
            transforms,
            axis,
        }
    }

    /// Whether the group has more than the identity.
    pub fn is_symmetric(&self) -> bool {
        self.transforms.len() > 1
    }

    /// Among the poses equivalent to `pose`, the one whose rotation is closest to `reference`
    /// (the last published pose; at first registration, the camera's own axes). This is what
    /// keeps a gear from spinning by multiples of 360°/N between frames.
    pub fn canonicalize(&self, pose: &PoseCo, reference: &UnitQuaternion<f64>) -> PoseCo {
        let iso = pose.isometry();
        let best = self
            .transforms
            .iter()
            .map(|s| iso * s)
            .min_by(|a, b| {
                a.rotation
                    .angle_to(reference)
                    .total_cmp(&b.rotation.angle_to(reference))
            })
            .expect("the group holds the identity");
        PoseCo::from_isometry(best)
    }
}

impl SymmetryGroup {
    /// The rotation from `a` to `b` in the model frame (`b = a · rel`) split into a swing
    /// and a twist about the symmetry axis, `rel = swing · twist`; `None` when the group has
    /// no axis.
    pub fn swing_twist(
        &self,
        rel: &UnitQuaternion<f64>,
    ) -> Option<(UnitQuaternion<f64>, UnitQuaternion<f64>)> {
        let axis = self.axis?;
        let q = rel.quaternion();
        let along = q.imag().dot(&axis);
        let twist = if along.abs() < 1e-12 && q.w.abs() < 1e-12 {
            // A half turn about an axis across the symmetry axis: no twist in it.
            UnitQuaternion::identity()
        } else {
            UnitQuaternion::from_axis_angle(
                &nalgebra::Unit::new_normalize(axis),
                2.0 * along.atan2(q.w),
            )
        };
        Some((rel * twist.inverse(), twist))
    }

    /// The part of the rotation from `a` to `b` that turns about the symmetry axis (swing–twist
    /// decomposition in the model frame), radians in [0, π]; the whole rotation angle when the
    /// group has no axis.
    pub fn twist_between(&self, a: &PoseCo, b: &PoseCo) -> f64 {
        let rel = a.rotation().inverse() * b.rotation();
        match self.swing_twist(&rel) {
            Some((_, twist)) => twist.angle(),
            None => rel.angle(),
        }
    }
}

fn about(axis: Vector3<f64>, point: Point3<f64>, angle: f64) -> Isometry3<f64> {
    let r = UnitQuaternion::from_scaled_axis(axis * angle);
    Isometry3::from_parts(Translation3::from(point.coords - r * point.coords), r)
}

/// Detects rotational symmetry of `mesh`: candidate axes are the model's x, y and z axes and
/// the principal axes of its surface, through the surface centroid; an axis has order N when
/// turning a dense surface sample by 1, 2, 3 and N/2 steps of 360°/N lands it on the surface
/// as closely as a second, independent sample does (within 1.2×, with 20 000 samples each). Orders up to 64 are tried, largest first; an axis
/// that passes for 1 rad and for 7-, 11- and 13-fold turns is continuous.
pub fn detect(mesh: &Mesh) -> SymmetryGroup {
    let a: Vec<Point3<f32>> = mesh
        .sample_surface(6000, 17)
        .iter()
        .map(|s| s.position)
        .collect();
    let b: Vec<Point3<f32>> = mesh
        .sample_surface(6000, 18)
        .iter()
        .map(|s| s.position)
        .collect();
    let tree = KdTree::new(&b);
    let mean_nn = |pts: &mut dyn Iterator<Item = Point3<f32>>| {
        let (mut sum, mut n) = (0.0f64, 0usize);
        for p in pts {
            sum += tree.nearest(&p).map_or(f32::INFINITY, |r| r.1.sqrt()) as f64;
            n += 1;
        }
        sum / n.max(1) as f64
    };
    let baseline = mean_nn(&mut a.iter().copied());
    // The exact centroid: the samples' mean is off the axis by ~R/√n, which a half turn
    // doubles into an error the test below cannot tell from a missing symmetry.
    let centroid = mesh.surface_centroid();
    let mut cov = nalgebra::Matrix3::zeros();
    for p in &a {
        let d = p.coords.cast::<f64>() - centroid.coords;
        cov += d * d.transpose();
    }
    let eig = cov.symmetric_eigen();
    let mut axes: Vec<Vector3<f64>> = vec![Vector3::z(), Vector3::x(), Vector3::y()];
    for i in 0..3 {
        axes.push(eig.eigenvectors.column(i).into_owned());
    }
    let error = |axis: &Vector3<f64>, angle: f64| {
        let t = about(axis.normalize(), centroid, angle).cast::<f32>();
        mean_nn(&mut a.iter().step_by(3).map(|p| t * p)) / baseline
    };
    let passes = |axis: &Vector3<f64>, angle: f64| error(axis, angle) < SAME_SURFACE;
    for axis in &axes {
        if passes(axis, 1.0)
            && [7u32, 11, 13]
                .iter()
                .all(|&n| passes(axis, std::f64::consts::TAU / n as f64))
        {
            let g = SymmetryGroup::continuous(*axis, centroid);
            tracing::info!(mesh = %mesh.name, "symmetry auto: {}", g.description);
            return g;
        }
    }
    // Every order that passes at 1, 2, 3, 5, 7, N/4, N/3 and N/2 steps of 360°/N (a true N-fold
    // symmetry holds at every multiple), with its worst error. An order whose step is only
    // close to the true one passes at small multiples, and at N/2 too when both are even (a
    // half turn is a symmetry of both: 42-fold passed for a 40-tooth gear), but its error
    // grows with the multiple until it is half a tooth off; divisors of the true order fit
    // as well as it.
    // Per axis the best fit wins (the largest order among fits within 10 % of it: the errors of
    // a true order's many multiples scatter by a few per cent); across axes
    // the highest order (a plain gear is also 2-fold about an in-plane axis).
    let mut passing: Vec<(u32, Vector3<f64>, f64)> = Vec::new();
    for axis in &axes {
        for n in 2..=64u32 {
            let step = std::f64::consts::TAU / n as f64;
            let first = error(axis, step);
            if first >= SAME_SURFACE {
                continue;
            }
            let mut worst = first;
            for k in [2, 3, 5, 7, n / 4, n / 3, n / 2] {
                if k > 1 && k < n {
                    worst = worst.max(error(axis, step * k as f64));
                }
            }
            if worst < SAME_SURFACE {
                passing.push((n, *axis, worst));
            }
        }
    }
    let mut best: Option<(u32, Vector3<f64>)> = None;
    for axis in &axes {
        let on_axis: Vec<_> = passing.iter().filter(|p| p.1 == *axis).collect();
        let best_fit = on_axis.iter().map(|p| p.2).fold(f64::INFINITY, f64::min);
        if let Some(p) = on_axis
            .iter()
            .filter(|p| p.2 <= best_fit * 1.10)
            .max_by_key(|p| p.0)
            && best.is_none_or(|b| p.0 > b.0)
        {
            best = Some((p.0, p.1));
        }
    }
    let g = match best {
        Some((n, axis)) => SymmetryGroup::discrete(n, axis, centroid),
        None => SymmetryGroup::none(),
    };
    tracing::info!(mesh = %mesh.name, "symmetry auto: {}", g.description);
    g
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::primitives;

    #[test]
    fn detects_cylinder_as_continuous_and_box_as_two_fold() {
        let cyl = primitives::cylinder(0.02, 0.03, 128);
        let g = detect(&cyl);
        assert!(g.description.starts_with("continuous"), "{}", g.description);
        assert!(g.axis.unwrap().z.abs() > 0.99);
        let cube = primitives::cuboid([0.02, 0.03, 0.05]);
        let g = detect(&cube);
        assert_eq!(g.transforms.len(), 2, "{}", g.description);
    }

    #[test]
    fn twist_is_the_turn_about_the_axis_only() {
        let g = SymmetryGroup::discrete(6, Vector3::z(), Point3::origin());
        let a = PoseCo::from_parts(
            UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0),
            Vector3::zeros(),
        );
        let turn = UnitQuaternion::from_scaled_axis(Vector3::z() * 0.2);
        let tilt = UnitQuaternion::from_scaled_axis(Vector3::x() * 0.1);
        let b = PoseCo::from_parts(a.rotation() * turn * tilt, Vector3::zeros());
        assert!((g.twist_between(&a, &b) - 0.2).abs() < 0.01);
        let (swing, twist) = g.swing_twist(&(turn * tilt)).unwrap();
        assert!((twist.angle() - 0.2).abs() < 0.01 && (swing.angle() - 0.1).abs() < 0.01);
        assert!((swing * twist).angle_to(&(turn * tilt)) < 1e-12);
        assert!(g.swing_twist(&tilt).unwrap().1.angle() < 1e-12);
    }

    #[test]
    fn canonical_choice_is_the_closest_equivalent() {
        let g = SymmetryGroup::discrete(6, Vector3::z(), Point3::origin());
        let truth = UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3);
        // The same physical pose, reported 3 teeth away.
        let turned = PoseCo::from_parts(
            truth * UnitQuaternion::from_scaled_axis(Vector3::z() * std::f64::consts::PI),
            Vector3::zeros(),
        );
        let c = g.canonicalize(&turned, &truth);
        assert!(c.rotation().angle_to(&truth) < 1e-9);
    }
}
