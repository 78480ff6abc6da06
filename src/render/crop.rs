//! Crop windows: a square image region around a pose hypothesis, and the intrinsics that render
//! it directly at the network's input size (FoundationPose: 160×160, crop ratio 1.2 for the
//! refiner and 1.1 for the scorer).

use nalgebra::Point3;

use super::{RenderOptions, RenderOutput, Renderer, SceneObject};
use crate::geometry::{Intrinsics, PoseCo};
use crate::mesh::Mesh;

/// A square window of the source image; `(x0, y0)` is its top-left pixel edge.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CropWindow {
    /// Left edge, image coordinates.
    pub x0: f64,
    /// Top edge, image coordinates.
    pub y0: f64,
    /// Side length, source pixels.
    pub size: f64,
}

impl CropWindow {
    /// The window centred on the projection of `center_m` (a model-frame point, usually the
    /// mesh's bounding-box centre) under `pose`, with half-side `diameter_m · ratio / 2`
    /// projected at the centre's depth. `None` when the centre is behind the camera.
    pub fn around(
        k: &Intrinsics,
        pose: &PoseCo,
        center_m: &Point3<f64>,
        diameter_m: f64,
        ratio: f64,
    ) -> Option<CropWindow> {
        let c = pose.transform_point(center_m);
        let uv = k.project(&c)?;
        let half = k.fx.max(k.fy) * diameter_m * ratio * 0.5 / c.z;
        Some(CropWindow {
            x0: uv.x - half,
            y0: uv.y - half,
            size: 2.0 * half,
        })
    }

    /// Intrinsics that render this window at `out × out` pixels.
    pub fn intrinsics(&self, k: &Intrinsics, out: u32) -> Intrinsics {
        k.cropped(self.x0, self.y0, self.size, self.size, out, out)
    }
}

/// Renders one crop per pose (the hypotheses of registration), each `out × out` pixels around
/// its own [`CropWindow`], spread over `threads` threads (each with its own [`Renderer`]).
/// Returns the crops in the order of `poses`, with the window each was cut from; `None` for a
/// pose whose centre is behind the camera.
#[allow(clippy::too_many_arguments)]
pub fn render_crops(
    mesh: &Mesh,
    k: &Intrinsics,
    poses: &[PoseCo],
    diameter_m: f64,
    ratio: f64,
    out: u32,
    options: &RenderOptions,
    threads: usize,
) -> Vec<Option<(CropWindow, RenderOutput)>> {
    let center = mesh.bbox_center();
    let render_one = |renderer: &mut Renderer, pose: &PoseCo| {
        let window = CropWindow::around(k, pose, &center, diameter_m, ratio)?;
        let kc = window.intrinsics(k, out);
        let object = SceneObject {
            mesh,
            pose: *pose,
            id: 1,
        };
        Some((window, renderer.render(&kc, &[object], options)))
    };
    crate::parallel::map(poses, threads, Renderer::new, render_one)
}
