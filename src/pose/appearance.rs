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
use super::score::DepthTolerance;
use super::verify::square;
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
/// away (30 pixels across) under the harsh sensor model, both turns scored −0.2…0.3 (compared
/// pixel by pixel, before [`agreement`] averaged 3 × 3), which is noise, not evidence.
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
/// part is rendered, `mask` holds and the measured depth lies near the rendered surface (2 %
/// of the part's diameter, at least 3 mm, and at least 3 σ of the frame's declared depth
/// noise: an occluder's or the table's colours are not the part's), each pixel's colours
/// averaged over its 3 × 3 neighbours of those. Each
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
    let tolerance = DepthTolerance::widening((0.02 * model.diameter_m).max(0.003), frame);
    let (w, h) = (frame.depth.width as i64, frame.depth.height as i64);
    // The pixels compared: the part rendered there, in the mask, its depth measured.
    let compared = |i: i64, j: i64| {
        let (x, y) = (x0 + i, y0 + j);
        if x < 0 || y < 0 || x >= w || y >= h {
            return false;
        }
        let zr = out.depth.data[(j * side + i) as usize];
        zr > 0.0
            && mask.is_none_or(|m| m.get(x as u32, y as u32))
            && frame
                .depth
                .get(x as u32, y as u32)
                .is_some_and(|z| (z - zr).abs() <= tolerance.at(zr))
    };
    let selected: Vec<bool> = (0..side)
        .flat_map(|j| (0..side).map(move |i| (i, j)))
        .map(|(i, j)| compared(i, j))
        .collect();
    let is_selected = |i: i64, j: i64| {
        i >= 0 && j >= 0 && i < side && j < side && selected[(j * side + i) as usize]
    };
    let mut pairs: Vec<([f32; 2], [f32; 2])> = Vec::new();
    for j in 0..side {
        for i in 0..side {
            if !is_selected(i, j) {
                continue;
            }
            // Both colours averaged over the compared pixels of the 3 × 3 around: a camera
            // resolves colour more coarsely than brightness (a Bayer mosaic's red and blue
            // are sampled every other pixel, YUYV's chroma every other column), and a far
            // part's label compared pixel by pixel is compared on the demosaicing's false
            // colour (the corpus' LM-O can at 2.3 m through a Kinect, bilinear demosaicing:
            // pixel by pixel its true pose agreed 0.23–0.32, its half-turn twin 0.06–0.19;
            // averaged, 0.42–0.55 and 0.12–0.31).
            let (mut rendered, mut seen, mut n) = ([0f32; 3], [0f32; 3], 0f32);
            for (a, b) in square(i, j, 1) {
                if !is_selected(a, b) {
                    continue;
                }
                let r = out.color[(b * side + a) as usize];
                let o = frame.color.get_pixel((x0 + a) as u32, (y0 + b) as u32).0;
                for c in 0..3 {
                    rendered[c] += r[c];
                    seen[c] += o[c] as f32;
                }
                n += 1.0;
            }
            match (
                chromaticity(rendered.map(|v| v / n), 1.0),
                chromaticity(seen.map(|v| v / n), 255.0),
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

    /// The box 1.5 m away (20 px across) with a demosaicing's false colour on every pixel: a
    /// checkerboard of ±110 levels in red and blue (what a Bayer mosaic's interpolation leaves
    /// on a far part's fine label). Compared pixel by pixel the true turn agreed 0.20 (below
    /// [`MIN_AGREEMENT`]: no twin could be told); over 3 × 3 neighbourhoods the pattern
    /// averages out: 0.94, its twin −0.94.
    #[test]
    fn colours_are_compared_at_the_scale_a_camera_resolves_them() {
        use crate::geometry::Intrinsics;
        use nalgebra::{Isometry3, Translation3, UnitQuaternion};
        let mesh = two_coloured_box();
        let model = PoseModel::new(
            std::sync::Arc::new(mesh.clone()),
            &crate::mesh::symmetry::SymmetrySpec::None,
        );
        let k = Intrinsics::new(600.0, 600.0, 320.0, 240.0, 640, 480);
        let pose = PoseCo::from_isometry(Isometry3::from_parts(
            Translation3::new(0.01, -0.02, 1.5),
            UnitQuaternion::from_euler_angles(0.5, 0.4, 0.3),
        ));
        let mut renderer = Renderer::new();
        let out = renderer.render(
            &k,
            &[SceneObject {
                mesh: &mesh,
                pose,
                id: 1,
            }],
            &RenderOptions {
                color: true,
                ..RenderOptions::default()
            },
        );
        let color = image::RgbImage::from_fn(640, 480, |x, y| {
            let c = out.color[(y * 640 + x) as usize];
            let false_colour = if (x + y) % 2 == 0 { 110.0 } else { -110.0 };
            image::Rgb([
                (c[0] * 255.0 + false_colour).clamp(0.0, 255.0) as u8,
                (c[1] * 255.0).clamp(0.0, 255.0) as u8,
                (c[2] * 255.0 - false_colour).clamp(0.0, 255.0) as u8,
            ])
        });
        let mask = Mask {
            width: 640,
            height: 480,
            data: out.depth.data.iter().map(|&z| z > 0.0).collect(),
        };
        let frame = RgbdFrame {
            seq: 0,
            stamp: std::time::Duration::ZERO,
            color,
            depth: out.depth.clone(),
            intrinsics: k,
            depth_edge_px: 0.0,
            depth_sigma_per_m2: 0.0,
        };
        let half_turn_z = Isometry3::rotation(Vector3::z() * std::f64::consts::PI);
        let twin = PoseCo::from_isometry(pose.isometry() * half_turn_z);
        let right = agreement(&mut renderer, &model, &frame, Some(&mask), &pose).unwrap();
        let wrong = agreement(&mut renderer, &model, &frame, Some(&mask), &twin).unwrap();
        assert!(
            right >= MIN_AGREEMENT && right > wrong + MARGIN,
            "right turn {right:.2}, twin {wrong:.2}"
        );
    }
}
