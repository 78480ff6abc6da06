//! Rotation hypotheses for registration, as FoundationPose makes them: viewpoints on an
//! icosphere (42) × in-plane rotations (6) = 252, with duplicates under the part's symmetry
//! removed.

use nalgebra::{UnitQuaternion, Vector3};

use crate::mesh::primitives::icosphere_points;
use crate::mesh::symmetry::SymmetryGroup;

/// The object-to-camera rotation under which the camera sees the part from the model-frame
/// direction `v` (`v` turned to −z, towards the camera).
pub fn looking_from(v: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(v, &-Vector3::z()).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    })
}

/// Object-to-camera rotations: for each viewpoint `v` (a unit direction in the model frame
/// from which the camera looks at the part) the rotation that turns `v` towards the camera,
/// followed by `in_plane` turns about the optical axis. Two hypotheses closer than half the
/// in-plane step under some symmetry are merged.
pub fn rotations(
    icosphere_level: u32,
    in_plane: u32,
    symmetry: &SymmetryGroup,
) -> Vec<UnitQuaternion<f64>> {
    let (views, _) = icosphere_points(icosphere_level);
    let step = std::f64::consts::TAU / in_plane.max(1) as f64;
    let mut out: Vec<UnitQuaternion<f64>> = Vec::new();
    for v in &views {
        let look = looking_from(v);
        for k in 0..in_plane.max(1) {
            let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), step * k as f64) * look;
            let duplicate = out.iter().any(|q| {
                symmetry
                    .transforms
                    .iter()
                    .any(|s| (r * s.rotation).angle_to(q) < step * 0.5)
            });
            if !duplicate {
                out.push(r);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn counts_with_and_without_symmetry() {
        assert_eq!(rotations(1, 6, &SymmetryGroup::none()).len(), 252);
        let gear = SymmetryGroup::discrete(20, Vector3::z(), Point3::origin());
        // 20 equivalent turns about the axis: most of the 252 merge (38 remain here).
        let n = rotations(1, 6, &gear).len();
        assert!((20..126).contains(&n), "{n}");
    }
}
