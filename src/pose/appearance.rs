//! The part's colours against the frame: which of a shape's look-alike turns the camera sees.
//!
//! A part's shape can be symmetric where the part is not: a mustard bottle is 2-fold in depth
//! and its label is on one side only; a can's handle is a small part of its surface. Depth alone then registers either turn with the same
//! score, and the wrong one is a wrong pose for a robot (ADD-S, which measures shape, does not
//! see it; ADD over the declared symmetries does). Such a turn is a *twin*: a transform of the
//! shape's symmetry group ([`symmetry::detect`]) that is not one of the part's declared
//! symmetries, on a mesh with colours (vertex colours or a texture). A registered pose is
//! compared with its twins by rendering each in colour and correlating it with the frame where
//! the measured depth confirms the rendered surface; a twin is taken only when its colours
//! agree clearly better and its depth fit is as good, or when its depth fits clearly better
//! (a near-symmetric shape's twin that none of the hypotheses reached).
//!
//! Continuous shape symmetries (a labelled can) are not resolved here: their turn would need a
//! search of its own.

use nalgebra::Isometry3;

use super::PoseModel;
use crate::frame::RgbdFrame;
use crate::geometry::PoseCo;
use crate::imaging::Mask;
use crate::mesh::Mesh;
use crate::mesh::symmetry::{self, SymmetryGroup};
use crate::render::{RenderOptions, Renderer, SceneObject};

/// Most twins resolved: a shape group larger than this is a sampled continuous one.
const MAX_TWINS: usize = 64;

/// A declared symmetry and a shape symmetry are the same transform within this turn (radians)
/// and shift (metres).
const SAME_TURN_RAD: f64 = 0.02;
const SAME_SHIFT_M: f64 = 0.001;

/// Least pixels where the rendered surface, the mask and the measured depth agree for the
/// colours to be compared.
pub const MIN_PIXELS: usize = 40;

/// How much better (in correlation, −1..1) a twin's colours must agree than the registered
/// pose's for the twin to be taken.
pub const MARGIN: f64 = 0.1;

/// How much lower (in the registration's score) a twin's depth fit may be than the registered
/// pose's for its colours to decide: a near-symmetric shape fits its twin a little worse, a
/// wrong one much worse. A twin that fits better by as much is taken on its depth alone.
pub const DEPTH_SLACK: f64 = 0.05;

/// Least colour agreement for a twin to be taken on its colours: at the corpus' LM-O can 2.3 m
/// away (30 pixels across) under the harsh sensor model, both turns scored −0.2…0.3, which is
/// noise, not evidence.
pub const MIN_AGREEMENT: f64 = 0.3;

/// The shape's symmetries that the part's colours may break: `mesh`'s detected group (unless
/// continuous) and its near-symmetric half-turns ([`symmetry::shape_turns`]: the LM-O
/// can's handle on the other side) less the `declared` group; empty for a mesh without
/// colours.
pub fn twins(mesh: &Mesh, declared: &SymmetryGroup) -> Vec<Isometry3<f64>> {
    if !has_colours(mesh) {
        return Vec::new();
    }
    let (shape, near) = symmetry::shape_turns(mesh);
    let mut turns: Vec<Isometry3<f64>> = if shape.transforms.len() > MAX_TWINS {
        Vec::new()
    } else {
        shape.transforms.into_iter().skip(1).collect()
    };
    turns.extend(near);
    turns
        .into_iter()
        .filter(|s| {
            !declared.transforms.iter().any(|d| {
                d.rotation.angle_to(&s.rotation) < SAME_TURN_RAD
                    && (d.translation.vector - s.translation.vector).norm() < SAME_SHIFT_M
            })
        })
        .collect()
}

/// Whether the renderer draws `mesh` in colours of its own (not one material's flat colour).
fn has_colours(mesh: &Mesh) -> bool {
    mesh.colors.is_some()
        || (mesh.uvs.is_some() && mesh.materials.iter().any(|m| m.texture.is_some()))
}

/// The correlation of `pose`'s rendered colours with the frame's, over the pixels where the
/// part is rendered, `mask` holds and the measured depth lies within `tolerance_m` of the
/// rendered surface (an occluder's or the table's colours are not the part's). Each
/// channel's mean is taken out of both before correlating, so the lighting's
/// level and tint (the renderer's is not the scene's) do not count; `None` below
/// [`MIN_PIXELS`] or where either side is flat.
pub fn agreement(
    renderer: &mut Renderer,
    model: &PoseModel,
    frame: &RgbdFrame,
    mask: Option<&Mask>,
    pose: &PoseCo,
) -> Option<f64> {
    let (x0, y0, side, kc) = super::score::snapped_window(model, &frame.intrinsics, pose, 1.1)?;
    let out = renderer.render(
        &kc,
        &[SceneObject {
            mesh: &model.mesh,
            pose: *pose,
            id: 1,
        }],
        // The albedo alone: the renderer's light is not the scene's.
        &RenderOptions {
            color: true,
            ambient: 1.0,
            diffuse: 0.0,
            ..RenderOptions::default()
        },
    );
    let tolerance_m = (0.02 * model.diameter_m).max(0.003) as f32;
    let (w, h) = (frame.depth.width as i64, frame.depth.height as i64);
    let mut pairs: Vec<([f32; 2], [f32; 2])> = Vec::new();
    for j in 0..side {
        for i in 0..side {
            let (x, y) = (x0 + i, y0 + j);
            let at = (j * side + i) as usize;
            let zr = out.depth.data[at];
            if zr <= 0.0 || x < 0 || y < 0 || x >= w || y >= h {
                continue;
            }
            if mask.is_some_and(|m| !m.get(x as u32, y as u32)) {
                continue;
            }
            match frame.depth.get(x as u32, y as u32) {
                Some(z) if (z - zr).abs() <= tolerance_m => {}
                _ => continue,
            }
            let seen = frame.color.get_pixel(x as u32, y as u32).0;
            match (
                chromaticity(out.color[at], 1.0),
                chromaticity(seen.map(f32::from), 255.0),
            ) {
                (Some(r), Some(s)) => pairs.push((r, s)),
                _ => continue,
            }
        }
    }
    if pairs.len() < MIN_PIXELS {
        return None;
    }
    let n = pairs.len() as f64;
    let mut mean = ([0.0f64; 2], [0.0f64; 2]);
    for (r, s) in &pairs {
        for c in 0..2 {
            mean.0[c] += r[c] as f64 / n;
            mean.1[c] += s[c] as f64 / n;
        }
    }
    let (mut rs, mut rr, mut ss) = (0.0, 0.0, 0.0);
    for (r, s) in &pairs {
        for c in 0..2 {
            let (a, b) = (r[c] as f64 - mean.0[c], s[c] as f64 - mean.1[c]);
            rs += a * b;
            rr += a * a;
            ss += b * b;
        }
    }
    let flat = 1e-9 * n;
    (rr > flat && ss > flat).then(|| rs / (rr * ss).sqrt())
}

/// Red and green over the sum of the three: the colour without its brightness, so a surface's
/// shading (turned towards the light or away) does not count. `None` for a pixel too dark to
/// have a colour.
fn chromaticity(c: [f32; 3], full_scale: f32) -> Option<[f32; 2]> {
    let sum = c[0] + c[1] + c[2];
    (sum > 0.06 * full_scale).then(|| [c[0] / sum, c[1] / sum])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::primitives;
    use nalgebra::{Point3, Vector3};

    /// A box coloured red on its +x half and blue on its −x half: 4 shape symmetries, 2 of
    /// which (the half-turns about x) keep its colours.
    fn two_coloured_box() -> Mesh {
        let mut m = primitives::cuboid([0.04, 0.02, 0.03]);
        m.colors = Some(
            m.positions
                .iter()
                .map(|p| {
                    if p.x > 0.0 {
                        [0.9, 0.1, 0.1]
                    } else {
                        [0.1, 0.1, 0.9]
                    }
                })
                .collect(),
        );
        m
    }

    #[test]
    fn twins_are_the_shape_turns_not_declared_and_only_with_colours() {
        let m = two_coloured_box();
        let flip_x = SymmetryGroup::discrete(2, Vector3::x(), Point3::origin());
        let t = twins(&m, &flip_x);
        assert_eq!(t.len(), 2, "the half-turns about y and z");
        for s in &t {
            let a = s.rotation.axis().unwrap();
            assert!(a.x.abs() < 1e-6, "{a:?}");
        }
        assert_eq!(twins(&m, &symmetry::detect(&m)).len(), 0, "all declared");
        let mut grey = m.clone();
        grey.colors = None;
        assert!(
            twins(&grey, &SymmetryGroup::none()).is_empty(),
            "no colours, nothing to tell"
        );
    }
}
