//! Rotational symmetries of parts: the group, detection from the mesh (`auto`), and the
//! canonical, temporally consistent choice among equivalent poses (DESIGN.md section 9).
//!
//! A symmetry `S` is a model-frame transform that maps the mesh onto itself, so poses `T` and
//! `T·S` look identical. A gear with N teeth has the N rotations about its axis and, when both
//! faces are alike, N half-turns about axes across it that flip it over (a dihedral group); a
//! box (a rectangular peg) has the half-turns about its three axes.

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
        /// An axis across `axis` (through the centre) a half-turn about which maps the part
        /// onto itself: both faces alike, so it may lie either way up.
        flip: Option<Vector3<f64>>,
    },
    /// Any rotation about `axis` through the mesh's centre.
    Continuous {
        /// Axis in the model frame.
        axis: Vector3<f64>,
        /// As for `Discrete`: a round peg with both ends alike.
        flip: Option<Vector3<f64>>,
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
            // Ties (a box's three half-turns) go to the first listed: rounding must not pick.
            .reduce(|best, t| if t.0 < best.0 - 1e-9 { t } else { best })
            .map(|(_, a)| if a.z < 0.0 { -a } else { a });
        SymmetryGroup {
            description,
            transforms,
            axis,
        }
    }

    /// The group with the half-turn about `flip` (through `point`, across the axis) added:
    /// every transform, and every transform followed by the half-turn; the group as it is
    /// for `None`. `flip` is made perpendicular to the group's axis (a half-turn about any
    /// other axis does not close the group).
    pub fn with_flip(self, flip: Option<Vector3<f64>>, point: Point3<f64>) -> Self {
        let Some(flip) = flip else {
            return self;
        };
        let flip = match self.axis {
            Some(a) => flip - a * flip.dot(&a),
            None => flip,
        };
        let Some(flip) = flip.try_normalize(1e-9) else {
            return self;
        };
        let half = about(flip, point, std::f64::consts::PI);
        let mut transforms = self.transforms.clone();
        transforms.extend(self.transforms.iter().map(|s| s * half));
        SymmetryGroup {
            transforms,
            description: format!(
                "{}, flipped about ({:.3}, {:.3}, {:.3})",
                self.description, flip.x, flip.y, flip.z
            ),
            axis: self.axis.or(Some(flip)),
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

/// Two independent dense surface samples of a mesh, for testing whether a transform lands the
/// surface on itself: the candidate axes (the model's x, y and z and the surface's principal
/// axes, through its exact centroid) and the first sample's mean distance to the second.
struct Samples {
    a: Vec<Point3<f32>>,
    tree: KdTree,
    baseline: f64,
    centroid: Point3<f64>,
    axes: Vec<Vector3<f64>>,
}

impl Samples {
    fn new(mesh: &Mesh) -> Samples {
        let sample = |seed| -> Vec<Point3<f32>> {
            mesh.sample_surface(6000, seed)
                .iter()
                .map(|s| s.position)
                .collect()
        };
        let (a, b) = (sample(17), sample(18));
        let tree = KdTree::new(&b);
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
        let mut s = Samples {
            a,
            tree,
            baseline: 1.0,
            centroid,
            axes,
        };
        s.baseline = s.mean_nn(&mut s.a.iter().copied());
        s
    }

    fn mean_nn(&self, pts: &mut dyn Iterator<Item = Point3<f32>>) -> f64 {
        let (mut sum, mut n) = (0.0f64, 0usize);
        for p in pts {
            sum += self.tree.nearest(&p).map_or(f32::INFINITY, |r| r.1.sqrt()) as f64;
            n += 1;
        }
        sum / n.max(1) as f64
    }

    /// The first sample turned by `angle` about `axis` through the centroid: its mean distance
    /// to the second sample over the samples' own (1: the same surface).
    fn error(&self, axis: &Vector3<f64>, angle: f64) -> f64 {
        let t = about(axis.normalize(), self.centroid, angle).cast::<f32>();
        self.mean_nn(&mut self.a.iter().step_by(3).map(|p| t * p)) / self.baseline
    }
}

/// A surface turned by a near-symmetry lies within this factor of the samples' own distance
/// (the 1.2 of an exact one, [`SAME_SURFACE`], up to it): the LM-O can's half-turn about its
/// axis (handle and spout swapped, 2.6), a banana's end over end (2.4); other turns of the
/// corpus' meshes about their axes lie at 5 and beyond.
pub const NEAR_SURFACE: f64 = 3.0;

/// The shape of `mesh`: its symmetry group ([`detect`]) and its near-symmetric half-turns
/// ([`near_half_turns`]), from one pair of surface samples.
pub fn shape_turns(mesh: &Mesh) -> (SymmetryGroup, Vec<Isometry3<f64>>) {
    let samples = Samples::new(mesh);
    (group_of(&samples, &mesh.name), near_half_turns(&samples))
}

/// The half-turns about the candidate axes of [`detect`] that land the sampled surface within
/// [`NEAR_SURFACE`] of itself but not within [`SAME_SURFACE`]: the shape's near-symmetries,
/// which depth tells from the part's true turn only by a small feature.
fn near_half_turns(samples: &Samples) -> Vec<Isometry3<f64>> {
    let turns: Vec<(f64, Isometry3<f64>)> = samples
        .axes
        .iter()
        .map(|axis| {
            let half = std::f64::consts::PI;
            (
                samples.error(axis, half),
                about(axis.normalize(), samples.centroid, half),
            )
        })
        .collect();
    // A principal axis a few degrees off a model axis gives the same turn (within 0.1 rad):
    // one of each, and none that is an exact symmetry's.
    let same = |a: &Isometry3<f64>, b: &Isometry3<f64>| a.rotation.angle_to(&b.rotation) < 0.1;
    let mut out: Vec<Isometry3<f64>> = Vec::new();
    for (e, t) in &turns {
        let exact = turns.iter().any(|(f, u)| *f < SAME_SURFACE && same(t, u));
        if *e < NEAR_SURFACE && !exact && !out.iter().any(|o| same(o, t)) {
            out.push(*t);
        }
    }
    out
}

/// Detects rotational symmetry of `mesh`: candidate axes are the model's x, y and z axes and
/// the principal axes of its surface, through the surface centroid; an axis has order N when
/// turning a dense surface sample by 1, 2, 3 and N/2 steps of 360°/N lands it on the surface
/// as closely as a second, independent sample does (within 1.2×, with 20 000 samples each). Orders up to 64 are tried, largest first; an axis
/// that passes for 1 rad and for 7-, 11- and 13-fold turns is continuous.
pub fn detect(mesh: &Mesh) -> SymmetryGroup {
    group_of(&Samples::new(mesh), &mesh.name)
}

/// [`detect`] on `samples` of the mesh named `name`.
fn group_of(samples: &Samples, name: &str) -> SymmetryGroup {
    let (centroid, axes) = (samples.centroid, &samples.axes);
    let error = |axis: &Vector3<f64>, angle: f64| samples.error(axis, angle);
    let passes = |axis: &Vector3<f64>, angle: f64| error(axis, angle) < SAME_SURFACE;
    for axis in axes {
        if passes(axis, 1.0)
            && [7u32, 11, 13]
                .iter()
                .all(|&n| passes(axis, std::f64::consts::TAU / n as f64))
        {
            let g = SymmetryGroup::continuous(*axis, centroid)
                .with_flip(flip_across(samples, axis, 1), centroid);
            tracing::info!(mesh = %name, "symmetry auto: {}", g.description);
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
    for axis in axes {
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
    for axis in axes {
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
        Some((n, axis)) => SymmetryGroup::discrete(n, axis, centroid)
            .with_flip(flip_across(samples, &axis, n), centroid),
        None => SymmetryGroup::none(),
    };
    tracing::info!(mesh = %name, "symmetry auto: {}", g.description);
    g
}

/// Steps over the span of in-plane angles where a flip axis of an N-fold part lies, and the
/// halvings of the step that refine the best of them.
const FLIP_STEPS: u32 = 48;
const FLIP_REFINE: u32 = 10;

/// An axis across `axis` a half-turn about which lands the sampled surface on itself
/// ([`Samples::error`] below `SAME_SURFACE`): both faces of a gear alike, both ends of a peg.
/// The samples' candidate axes (projected across `axis`) are tried first; else, the half-turns of an `order`-fold part
/// repeating every 180°/N of in-plane angle, that span is scanned from the first of them in
/// `FLIP_STEPS` steps and the best step refined by bisection (the error grows with the angle
/// off the true axis on either side). A continuous part (`order` 1 here) needs no scan: every
/// axis across it is alike.
fn flip_across(samples: &Samples, axis: &Vector3<f64>, order: u32) -> Option<Vector3<f64>> {
    let error = |axis: &Vector3<f64>, angle: f64| samples.error(axis, angle);
    let axis = axis.normalize();
    let across: Vec<Vector3<f64>> = samples
        .axes
        .iter()
        .filter_map(|c| (c - axis * c.dot(&axis)).try_normalize(0.3))
        .collect();
    // A candidate axis itself first (a CAD's parts are drawn along its axes): exact where it
    // holds, where the scan's best step and its refinement wander within the sampling's noise.
    if let Some(f) = across
        .iter()
        .find(|f| error(f, std::f64::consts::PI) < SAME_SURFACE)
    {
        return Some(*f);
    }
    let u = *across.first()?;
    if order <= 1 {
        return None;
    }
    let v = axis.cross(&u);
    let at = |phi: f64| u * phi.cos() + v * phi.sin();
    let flip_error = |phi: f64| error(&at(phi), std::f64::consts::PI);
    let step = std::f64::consts::PI / order as f64 / FLIP_STEPS as f64;
    let (mut phi, mut best) = (0..FLIP_STEPS)
        .map(|k| (step * k as f64, flip_error(step * k as f64)))
        .min_by(|a, b| a.1.total_cmp(&b.1))?;
    let mut half = step / 2.0;
    for _ in 0..FLIP_REFINE {
        for candidate in [phi - half, phi + half] {
            let e = flip_error(candidate);
            if e < best {
                (phi, best) = (candidate, e);
            }
        }
        half /= 2.0;
    }
    (best < SAME_SURFACE).then(|| at(phi))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::primitives;

    /// Whether every transform of `g` moves every vertex of `m` onto one of its vertices.
    fn maps_vertices_onto_vertices(m: &Mesh, g: &SymmetryGroup) -> bool {
        g.transforms.iter().all(|t| {
            m.positions.iter().all(|p| {
                let q = t * p.cast::<f64>();
                m.positions
                    .iter()
                    .any(|v| (v.cast::<f64>() - q).norm() < 1e-6)
            })
        })
    }

    #[test]
    fn detects_cylinder_as_continuous_and_box_as_its_three_half_turns() {
        // A cylinder turns freely, and its two ends are alike: it may lie either way up.
        let cyl = primitives::cylinder(0.02, 0.03, 128);
        let g = detect(&cyl);
        assert!(g.description.starts_with("continuous"), "{}", g.description);
        assert!(g.axis.unwrap().z.abs() > 0.99);
        assert_eq!(g.transforms.len(), 2 * CONTINUOUS_STEPS as usize);
        let flip = &g.transforms[CONTINUOUS_STEPS as usize];
        assert!((flip.rotation.angle() - std::f64::consts::PI).abs() < 1e-9);
        let across = flip.rotation.axis().unwrap();
        assert!(across.z.abs() < 1e-9, "{}", g.description);
        // A box: the half-turns about its three axes (a rectangular peg lies on either end).
        let cube = primitives::cuboid([0.02, 0.03, 0.05]);
        let g = detect(&cube);
        assert_eq!(g.transforms.len(), 4, "{}", g.description);
        assert!(maps_vertices_onto_vertices(&cube, &g), "{}", g.description);
    }

    #[test]
    fn a_part_with_one_end_unlike_the_other_keeps_its_turns_only() {
        // A box with a stub on one end: still 2-fold about the long axis, never flipped.
        let mut part = primitives::cuboid([0.02, 0.03, 0.05]);
        let stub = primitives::cuboid([0.008, 0.008, 0.01]);
        let base = part.positions.len() as u32;
        part.positions.extend(
            stub.positions
                .iter()
                .map(|p| p + Vector3::new(0.0, 0.0, 0.03)),
        );
        part.triangles.extend(
            stub.triangles
                .iter()
                .map(|t| [t[0] + base, t[1] + base, t[2] + base]),
        );
        part.normals = None;
        let g = detect(&part);
        assert_eq!(g.transforms.len(), 2, "{}", g.description);
        assert!(g.axis.unwrap().z.abs() > 0.999, "{}", g.description);
        // Its flips are near-symmetries: only the stub tells the ends apart.
        let (_, near) = shape_turns(&part);
        assert!(!near.is_empty());
        for t in &near {
            let a = t.rotation.axis().unwrap();
            assert!(a.z.abs() < 1e-6, "a flip across the long axis: {a:?}");
        }
        assert!(
            shape_turns(&primitives::cuboid([0.02, 0.03, 0.05]))
                .1
                .is_empty(),
            "exact ones are not near"
        );
    }

    #[test]
    fn a_flip_is_made_across_the_axis_and_closes_the_group() {
        let c = Point3::new(0.0, 0.0, 0.01);
        let g = SymmetryGroup::discrete(4, Vector3::z(), c)
            .with_flip(Some(Vector3::new(1.0, 0.0, 0.3)), c);
        assert_eq!(g.transforms.len(), 8);
        assert_eq!(
            g.axis,
            Some(Vector3::z()),
            "the turns' axis stays the group's"
        );
        // Closed: every product of two elements is an element; each keeps the centre.
        for a in &g.transforms {
            assert!((a * c - c).norm() < 1e-12);
            for b in &g.transforms {
                let ab = a * b;
                assert!(
                    g.transforms
                        .iter()
                        .any(|t| t.rotation.angle_to(&ab.rotation) < 1e-9
                            && (t.translation.vector - ab.translation.vector).norm() < 1e-12)
                );
            }
        }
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
