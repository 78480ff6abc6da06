//! Render-and-compare scoring, the confidence every pose carries.
//!
//! The model is rendered at the pose in a window around it (native resolution) and compared
//! with the frame. Over the rendered pixels that have a measured depth, a pixel *supports*
//! the pose when the measured and rendered depths agree within a tolerance, *violates* it when
//! the measurement lies clearly behind the rendered surface (the model sits where the camera
//! sees through to something farther: free space), and is ignored when the measurement lies
//! in front (an occluder). A patch of violations the rendered surface encloses is a hollow
//! the CAD fills in, not a violation ([`SeeThrough`]).
//! `depth_agreement = support / (support + violations)`.
//! With a mask, the silhouette IoU of the rendered part and the mask also counts:
//! `score = IoU × depth_agreement`; without one, `score = depth_agreement`. The IoU leaves out
//! the rendered pixels hidden behind an occluder ([`Silhouette`]): for a registration those
//! with a measurement in front outside the segment (an occluder the segmenter left out), for
//! tracking all with a measurement in front. A score is 0 when fewer than 20 pixels give
//! evidence.
//! Correct poses score about 0.8–1 on clean data; a pose off by a tenth of the diameter drops
//! below 0.5.

use crate::frame::RgbdFrame;
use crate::geometry::PoseCo;
use crate::imaging::Mask;
use crate::render::{CropWindow, RenderOptions, Renderer, SceneObject};

use super::PoseModel;

/// The parts of a score.
#[derive(Clone, Copy, Debug, Default)]
pub struct Score {
    /// Combined confidence 0..1.
    pub score: f64,
    /// Silhouette IoU with the mask (1 when there is no mask).
    pub iou: f64,
    /// Depth support fraction.
    pub depth_agreement: f64,
    /// Rendered pixels of the part inside the image.
    pub rendered_pixels: usize,
}

/// Depth tolerance for a part: 4 mm plus 5 % of its diameter.
pub fn depth_tolerance(diameter_m: f64) -> f64 {
    0.004 + 0.05 * diameter_m
}

/// How far a measurement may lie from the rendered surface and still confirm it, in a frame:
/// the part's [`depth_tolerance`], and at least 3 σ of the frame's declared depth noise at
/// that depth ([`RgbdFrame::depth_sigma_per_m2`]: a Kinect's 10-bit disparity steps lie 30 mm
/// apart at 2.2 m, where a 19 cm bottle's tolerance is 14 mm). Without declared noise, the
/// part's alone.
#[derive(Clone, Copy, Debug)]
pub struct DepthTolerance {
    part_m: f32,
    three_sigma_per_m2: f32,
}

impl DepthTolerance {
    /// For a part of `diameter_m` in `frame`.
    pub fn new(diameter_m: f64, frame: &RgbdFrame) -> DepthTolerance {
        DepthTolerance::widening(depth_tolerance(diameter_m), frame)
    }

    /// `part_m`, widened where `frame`'s declared noise needs more.
    pub fn widening(part_m: f64, frame: &RgbdFrame) -> DepthTolerance {
        DepthTolerance {
            part_m: part_m as f32,
            three_sigma_per_m2: 3.0 * frame.depth_sigma_per_m2.max(0.0),
        }
    }

    /// The part's own tolerance, metres.
    pub fn part(&self) -> f32 {
        self.part_m
    }

    /// The tolerance at depth `z`, metres.
    #[inline]
    pub fn at(&self, z: f32) -> f32 {
        self.part_m.max(self.three_sigma_per_m2 * z * z)
    }
}

/// The model rendered at `pose` in a square window around it, at native resolution: window
/// pixel (i, j) is frame pixel (x0 + i, y0 + j); depth 0 where the part is not.
pub struct Window {
    /// Left column in the frame.
    pub x0: i64,
    /// Top row in the frame.
    pub y0: i64,
    /// Side, pixels.
    pub side: i64,
    /// Rendered depth, metres, row-major `side × side`.
    pub depth: Vec<f32>,
}

impl Window {
    /// The rendered depth at frame pixel `(x, y)`, 0 off the part or outside the window.
    pub fn depth_at(&self, x: i64, y: i64) -> f32 {
        let (i, j) = (x - self.x0, y - self.y0);
        if i < 0 || j < 0 || i >= self.side || j >= self.side {
            0.0
        } else {
            self.depth[(j * self.side + i) as usize]
        }
    }

    /// The part's pixels inside a `width × height` frame, as (x, y, frame pixel index,
    /// rendered depth).
    fn pixels(&self, width: u32, height: u32) -> impl Iterator<Item = (i64, i64, usize, f32)> {
        let (x_lo, y_lo) = (self.x0.max(0), self.y0.max(0));
        let x_hi = (self.x0 + self.side).min(width as i64);
        let y_hi = (self.y0 + self.side).min(height as i64);
        (y_lo..y_hi)
            .flat_map(move |y| (x_lo..x_hi).map(move |x| (x, y)))
            .filter_map(move |(x, y)| {
                let z = self.depth_at(x, y);
                (z > 0.0).then(|| (x, y, (y * width as i64 + x) as usize, z))
            })
    }

    /// Whether window pixel `(i, j)` shows the part (inside the window, rendered depth > 0).
    pub fn covers(&self, i: i64, j: i64) -> bool {
        i >= 0
            && j >= 0
            && i < self.side
            && j < self.side
            && self.depth[(j * self.side + i) as usize] > 0.0
    }

    /// Whether window pixel `(i, j)` is on the part with a 4-neighbour that is not: its rim.
    pub fn on_rim(&self, i: i64, j: i64) -> bool {
        self.covers(i, j)
            && !(self.covers(i - 1, j)
                && self.covers(i + 1, j)
                && self.covers(i, j - 1)
                && self.covers(i, j + 1))
    }

    /// The part's silhouette as a frame-sized mask (`width × height`), without the pixels
    /// where `keep` says no (given the frame pixel index and the rendered depth).
    pub fn silhouette(&self, width: u32, height: u32, keep: impl Fn(usize, f32) -> bool) -> Mask {
        let mut m = Mask::new(width, height);
        for (_, _, i, z) in self.pixels(width, height) {
            if keep(i, z) {
                m.data[i] = true;
            }
        }
        m
    }

    /// The centroid (frame pixels) of the silhouette [`Window::silhouette`] gives, without
    /// making it; `None` when it is empty.
    pub fn centroid(
        &self,
        width: u32,
        height: u32,
        keep: impl Fn(usize, f32) -> bool,
    ) -> Option<(f64, f64)> {
        let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
        for (x, y, _, _) in self
            .pixels(width, height)
            .filter(|&(_, _, i, z)| keep(i, z))
        {
            sx += x as f64;
            sy += y as f64;
            n += 1;
        }
        (n > 0).then(|| (sx / n as f64, sy / n as f64))
    }
}

/// The pixels of a window the camera sees through (the measurement clearly behind the
/// rendered surface), for the hollows among them: 4-connected patches with no pixel on the
/// rim (nor on the image's border, which may cut the outline), wholly enclosed by the part's
/// rendered surface. A CAD that fills in what the part has open (a convex hull's cup, the gap
/// behind a handle) is seen into there; a pose off the part is seen through at its outline.
pub struct SeeThrough {
    side: i64,
    /// The window's top left frame pixel.
    origin: (i64, i64),
    /// The frame's size, pixels.
    frame: (i64, i64),
    /// Per window pixel: 0, [`SeeThrough::INSIDE`] or [`SeeThrough::OUTLINE`].
    marks: Vec<u8>,
}

impl SeeThrough {
    const INSIDE: u8 = 1;
    const OUTLINE: u8 = 2;

    /// None yet, over window `w` of a `width` × `height` frame.
    pub fn new(w: &Window, width: u32, height: u32) -> SeeThrough {
        SeeThrough {
            side: w.side,
            origin: (w.x0, w.y0),
            frame: (width as i64, height as i64),
            marks: vec![0; (w.side * w.side) as usize],
        }
    }

    /// Window pixel `(i, j)` is seen through; `rim`: it is on the silhouette's rim (a pixel
    /// on the frame's border is on the outline too).
    pub fn mark(&mut self, i: i64, j: i64, rim: bool) {
        let (x, y) = (self.origin.0 + i, self.origin.1 + j);
        let border = x == 0 || y == 0 || x + 1 == self.frame.0 || y + 1 == self.frame.1;
        self.marks[(j * self.side + i) as usize] = if rim || border {
            Self::OUTLINE
        } else {
            Self::INSIDE
        };
    }

    /// How many of the marked pixels lie in hollows.
    pub fn hollow(mut self) -> usize {
        let side = self.side;
        let (mut total, mut stack) = (0, Vec::new());
        for start in 0..self.marks.len() {
            if self.marks[start] == 0 {
                continue;
            }
            let mut outline = self.marks[start] == Self::OUTLINE;
            self.marks[start] = 0;
            stack.push(start as i64);
            let mut n = 0;
            while let Some(p) = stack.pop() {
                n += 1;
                let (i, j) = (p % side, p / side);
                for (x, y) in [(i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1)] {
                    if x < 0 || y < 0 || x >= side || y >= side {
                        continue;
                    }
                    let q = (y * side + x) as usize;
                    if self.marks[q] != 0 {
                        outline |= self.marks[q] == Self::OUTLINE;
                        self.marks[q] = 0;
                        stack.push(q as i64);
                    }
                }
            }
            if !outline {
                total += n;
            }
        }
        total
    }
}

/// The window the score and the verification render (and the pipeline's silhouettes): 1.3
/// diameters around the part.
pub const WINDOW_RATIO: f64 = 1.3;

/// The window of half-side `ratio · diameter / 2` around the part at `pose`, snapped to whole
/// pixels at native scale so that its pixel `(i, j)` is frame pixel `(x0 + i, y0 + j)`: its
/// left column, top row, side and the intrinsics that render it. `None` when the part is
/// behind the camera.
pub fn snapped_window(
    model: &PoseModel,
    k: &crate::geometry::Intrinsics,
    pose: &PoseCo,
    ratio: f64,
) -> Option<(i64, i64, i64, crate::geometry::Intrinsics)> {
    let win = CropWindow::around(k, pose, &model.center, model.diameter_m, ratio)?;
    let x0 = win.x0.floor() as i64;
    let y0 = win.y0.floor() as i64;
    let side = (win.size.ceil() as i64 + 2).clamp(4, 2048);
    let kc = k.cropped(
        x0 as f64 - 0.5,
        y0 as f64 - 0.5,
        side as f64,
        side as f64,
        side as u32,
        side as u32,
    );
    Some((x0, y0, side, kc))
}

/// Renders the window of half-side `ratio · diameter / 2` (projected at the centre's depth)
/// around the part at `pose`; `None` when the part is behind the camera.
pub fn render_window(
    renderer: &mut Renderer,
    model: &PoseModel,
    k: &crate::geometry::Intrinsics,
    pose: &PoseCo,
    ratio: f64,
) -> Option<Window> {
    let (x0, y0, side, kc) = snapped_window(model, k, pose, ratio)?;
    let out = renderer.render(
        &kc,
        &[SceneObject {
            mesh: model.mesh_at(k, pose),
            pose: *pose,
            id: 1,
        }],
        &RenderOptions::depth_only(),
    );
    Some(Window {
        x0,
        y0,
        side,
        depth: out.depth.data,
    })
}

/// What a score's silhouette IoU is taken over.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Silhouette {
    /// The rendered pixels without an occluder seen in front of them — a measurement clearly
    /// in front, outside the segment: a registration of a part partly hidden behind something
    /// the segmenter left out is judged on what is seen of it, while a pose sunk behind the
    /// part's own surface (the segment's pixels in front of it) still counts them against it.
    /// Without a mask, the same as [`Silhouette::Visible`].
    Occluded,
    /// The rendered pixels without a measurement clearly in front of them: a tracked part
    /// passing behind an occluder keeps the quality of what is seen of it (the mask, which
    /// follows the visible part, is compared with the visible silhouette).
    Visible,
}

/// Scores `pose` against `frame` (and `mask`, when there is one), the IoU over `silhouette`.
pub fn score(
    renderer: &mut Renderer,
    model: &PoseModel,
    frame: &RgbdFrame,
    mask: Option<&Mask>,
    pose: &PoseCo,
    silhouette: Silhouette,
) -> Score {
    match render_window(renderer, model, &frame.intrinsics, pose, WINDOW_RATIO) {
        Some(w) => score_in(&w, model, frame, mask, silhouette),
        None => Score::default(),
    }
}

/// Fewest confirmed pixels [`settled`] moves a pose on.
const SETTLE_MIN_PIXELS: usize = 20;

/// `pose` settled in depth, and its score (one render): moved along the ray through the
/// part's centre by the median difference of the measured from the rendered depth, over the
/// rendered pixels inside `mask` (where there is one) that the measurement confirms within the
/// depth tolerance. The move changes every rendered depth by that median, so the window is
/// shifted instead of rendered again. On noise comparable to the part's thickness ICP fits the
/// part in front of its measurement: a point the noise puts behind the visible surface, near
/// the outline, is nearest to a sample that faces away and is dropped, one put in front is
/// kept (a can at 2.3 m with σ 22 mm: 18 % of its points, the fit 7 mm in front, the camera
/// seeing through 15 % of a right pose).
pub fn settled(
    renderer: &mut Renderer,
    model: &PoseModel,
    frame: &RgbdFrame,
    mask: Option<&Mask>,
    pose: &PoseCo,
    silhouette: Silhouette,
) -> (PoseCo, Score) {
    let Some(mut w) = render_window(renderer, model, &frame.intrinsics, pose, WINDOW_RATIO) else {
        return (*pose, Score::default());
    };
    let centre = pose.transform_point(&model.center).coords;
    let pose = match depth_offset(&w, model, frame, mask) {
        Some(dz) if centre.z > 0.0 => {
            w.depth
                .iter_mut()
                .filter(|z| **z > 0.0)
                .for_each(|z| *z += dz);
            PoseCo::from_parts(
                pose.rotation(),
                pose.translation() + centre * (dz as f64 / centre.z),
            )
        }
        _ => *pose,
    };
    (pose, score_in(&w, model, frame, mask, silhouette))
}

/// The median of measured minus rendered depth over the window's rendered pixels inside
/// `mask` that the measurement confirms; `None` below [`SETTLE_MIN_PIXELS`] of them.
fn depth_offset(
    w: &Window,
    model: &PoseModel,
    frame: &RgbdFrame,
    mask: Option<&Mask>,
) -> Option<f32> {
    let k = &frame.intrinsics;
    let tol = DepthTolerance::new(model.diameter_m, frame);
    let mut off: Vec<f32> = w
        .pixels(k.width, k.height)
        .filter(|&(x, y, _, _)| mask.is_none_or(|m| m.get(x as u32, y as u32)))
        .filter_map(|(x, y, _, zr)| {
            let zo = frame.depth.get(x as u32, y as u32)?;
            ((zo - zr).abs() <= tol.at(zr)).then_some(zo - zr)
        })
        .collect();
    if off.len() < SETTLE_MIN_PIXELS {
        return None;
    }
    let mid = off.len() / 2;
    Some(*off.select_nth_unstable_by(mid, f32::total_cmp).1)
}

/// The score of the rendered window `w`.
pub(super) fn score_in(
    w: &Window,
    model: &PoseModel,
    frame: &RgbdFrame,
    mask: Option<&Mask>,
    silhouette: Silhouette,
) -> Score {
    let k = &frame.intrinsics;
    let (x0, y0, side) = (w.x0, w.y0, w.side);
    let out = &w.depth;
    let tol = DepthTolerance::new(model.diameter_m, frame);
    let (mut support, mut violate, mut rendered, mut inter) = (0usize, 0usize, 0usize, 0usize);
    // Rendered pixels left out of the IoU (hidden behind what the silhouette leaves out).
    let mut hidden = 0usize;
    // A hollow the camera sees into is no violation (the CAD fills in what the part has open).
    let mut through = SeeThrough::new(w, k.width, k.height);
    for j in 0..side {
        for i in 0..side {
            let zr = out[(j * side + i) as usize];
            let (x, y) = (x0 + i, y0 + j);
            if zr <= 0.0 || x < 0 || y < 0 || x >= k.width as i64 || y >= k.height as i64 {
                continue;
            }
            rendered += 1;
            let measured = frame.depth.get(x as u32, y as u32);
            let in_front = measured.is_some_and(|zo| zo < zr - tol.at(zr));
            let left_out = match silhouette {
                Silhouette::Visible => in_front,
                Silhouette::Occluded => {
                    in_front && !mask.is_some_and(|m| m.get(x as u32, y as u32))
                }
            };
            if left_out {
                hidden += 1;
                continue;
            }
            if mask.is_some_and(|m| m.get(x as u32, y as u32)) {
                inter += 1;
            }
            if let Some(zo) = measured {
                if (zo - zr).abs() <= tol.at(zr) {
                    support += 1;
                } else if zo > zr {
                    violate += 1;
                    through.mark(i, j, w.on_rim(i, j));
                }
            }
        }
    }
    violate -= through.hollow();
    if support + violate < 20 {
        return Score {
            rendered_pixels: rendered,
            ..Score::default()
        };
    }
    let depth_agreement = support as f64 / (support + violate) as f64;
    let iou = match mask {
        Some(m) => {
            let union = rendered - hidden + m.count() - inter;
            inter as f64 / union.max(1) as f64
        }
        None => 1.0,
    };
    Score {
        score: iou * depth_agreement,
        iou,
        depth_agreement,
        rendered_pixels: rendered,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Intrinsics;

    #[test]
    fn declared_noise_widens_the_tolerance_only_where_it_exceeds_the_parts() {
        let k = Intrinsics::new(600.0, 600.0, 80.0, 60.0, 160, 120);
        let frame = |sigma: f32| RgbdFrame {
            seq: 0,
            stamp: std::time::Duration::ZERO,
            color: image::RgbImage::new(160, 120),
            depth: crate::imaging::DepthImage::new(160, 120),
            intrinsics: k,
            depth_edge_px: 0.0,
            depth_sigma_per_m2: sigma,
        };
        let part = depth_tolerance(0.19) as f32;
        let (quiet, kinect) = (
            DepthTolerance::new(0.19, &frame(0.0)),
            DepthTolerance::new(0.19, &frame(0.0022)),
        );
        for z in [0.3, 0.45, 1.0, 2.2, 4.0] {
            assert_eq!(quiet.at(z), part);
        }
        // 3 σ = 6.6 mm · z²: under the bottle's 13.5 mm up to 1.4 m, 32 mm at 2.2 m.
        assert_eq!(kinect.at(0.45), part);
        assert_eq!(kinect.at(1.0), part);
        assert!((kinect.at(2.2) - 3.0 * 0.0022 * 2.2 * 2.2).abs() < 1e-6);
    }

    #[test]
    fn a_fit_in_front_of_its_measurement_settles_onto_it() {
        use crate::render::{RenderOptions, SceneObject};
        let (model, truth) = crate::pose::icp::tests::bar();
        let k = Intrinsics::new(600.0, 600.0, 160.0, 120.0, 320, 240);
        let mut renderer = Renderer::new();
        let mut depth = renderer
            .render(
                &k,
                &[SceneObject {
                    mesh: &model.mesh,
                    pose: truth,
                    id: 1,
                }],
                &RenderOptions::depth_only(),
            )
            .depth;
        let mut rng = crate::rng::Rng::new(7);
        for z in depth.data.iter_mut().filter(|z| **z > 0.0) {
            *z += (rng.normal() * 0.004) as f32;
        }
        let frame = RgbdFrame {
            seq: 0,
            stamp: std::time::Duration::ZERO,
            color: image::RgbImage::new(320, 240),
            depth,
            intrinsics: k,
            depth_edge_px: 0.0,
            depth_sigma_per_m2: (0.004 / 0.36) as f32,
        };
        let centre = truth.transform_point(&model.center).coords;
        let ahead = PoseCo::from_parts(
            truth.rotation(),
            truth.translation() - centre * (0.006 / centre.z),
        );
        let before = score(
            &mut renderer,
            &model,
            &frame,
            None,
            &ahead,
            Silhouette::Visible,
        );
        let (moved, after) = settled(
            &mut renderer,
            &model,
            &frame,
            None,
            &ahead,
            Silhouette::Visible,
        );
        let off = moved.transform_point(&model.center).z - centre.z;
        assert!(off.abs() < 0.001, "{:.2} mm off after settling", off * 1e3);
        // The shifted window scores as the settled pose rendered anew.
        let again = score(
            &mut renderer,
            &model,
            &frame,
            None,
            &moved,
            Silhouette::Visible,
        );
        assert!(
            (after.score - again.score).abs() < 0.01,
            "{after:?} {again:?}"
        );
        assert!(after.score > before.score, "{before:?} -> {after:?}");
    }
}
