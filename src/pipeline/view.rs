//! The tracked frame at the resolution the part needs (issue 13's crop pyramid): a part many
//! times larger in the image than tracking needs — a 1920×1080 camera, a part near the lens —
//! is tracked in a crop around its predicted pose taken every `step` pixels
//! ([`Decimation`]), so the tracked frame costs what the part's pixels at that level cost,
//! not the sensor's. Every stage of the tracked frame (the segmenter, the estimator's step,
//! the supervisor's tests, the verification, the pose's mask) works on the view as if it
//! were the camera's frame: its intrinsics say where its pixels look. The masks are lifted
//! back into the camera's pixels before anything leaves the frame. A search (after a loss, a
//! re-register command, at start from a stored reference) looks at the whole frame, at the
//! level the part needed when it was enrolled; the click enrollment at full resolution.

use super::{Phase, Pipeline, Step};
use crate::frame::RgbdFrame;
use crate::imaging::{Decimation, Mask};

/// The fewest pixels across a part keeps in the view. The corpus' parts are about 51 pixels
/// across (`hw-sim render` puts them at 12 diameters from a D435), which is where the
/// segmenter and the verification were tuned; a part is decimated only by whole steps that
/// keep it at least this wide, so nothing changes for parts under twice this size.
const VIEW_PART_PX: f64 = 48.0;

/// Half-side of the view around the predicted centre, in the part's diameters: the
/// segmenter grows at most 0.65 diameters from its seeds, ICP reaches a quarter diameter
/// beyond the prediction, and the verification reads a window of 1.3 diameters.
const VIEW_REACH: f64 = 1.5;

/// The part's neighbourhood in this frame at a coarser level.
pub(super) struct View {
    /// The view, as a frame of its own.
    pub frame: RgbdFrame,
    /// Where its pixels lie in the camera's frame.
    pub grid: Decimation,
}

impl View {
    /// Whether `mask` is one of the view's.
    fn holds(&self, mask: &Mask) -> bool {
        (mask.width, mask.height) == (self.grid.width, self.grid.height)
    }

    /// `mask` back in the camera's `frame` when it is one of the view's.
    fn lift(&self, mask: &mut Option<Mask>, frame: &RgbdFrame) {
        if let Some(m) = mask.as_mut()
            && self.holds(m)
        {
            *m = m.undecimated(&self.grid, frame.intrinsics.width, frame.intrinsics.height);
        }
    }
}

impl Pipeline {
    /// The view this tracked frame works on, or `None` to track on the whole frame: the part
    /// is not twice [`VIEW_PART_PX`] across at its predicted pose, or the track has no
    /// velocity yet (the first step after a registration may have to search the whole frame
    /// when it jumps).
    pub(super) fn tracking_view(&mut self, frame: &RgbdFrame) -> Option<View> {
        if self.oracle || self.phase != Phase::Tracking || !self.motion.has_velocity() {
            return None;
        }
        let k = &frame.intrinsics;
        let centre = self.motion.predict()?.transform_point(&self.model.center);
        let uv = k.project(&centre)?;
        let part_px = k.fx.max(k.fy) * self.model.diameter_m / centre.z;
        let step = (part_px / VIEW_PART_PX).floor();
        if step < 2.0 {
            return None;
        }
        let half = VIEW_REACH * part_px;
        let clip = |v: f64, size: u32| v.clamp(0.0, size as f64) as u32;
        let grid = Decimation::new(
            clip((uv.x - half).floor(), k.width),
            clip((uv.y - half).floor(), k.height),
            clip((uv.x + half).ceil(), k.width),
            clip((uv.y + half).ceil(), k.height),
            step as u32,
        );
        if grid.width < 8 || grid.height < 8 {
            return None;
        }
        // The last frame's mask, which seeds the segmenter, in the view's pixels.
        if let Some(m) = self.prev_mask.as_mut()
            && (m.width, m.height) == (k.width, k.height)
        {
            *m = m.decimated(&grid);
        }
        Some(View {
            frame: frame.decimated(&grid),
            grid,
        })
    }

    /// The view a search works on: the whole frame every `step` pixels, where the part was
    /// at least twice [`VIEW_PART_PX`] across when its reference was enrolled (a part searched
    /// for is expected about where it was seen; the matcher's features and the blobs are
    /// sized from the view's own intrinsics). `None` without an enrolled pose (a user-made
    /// reference image), with the oracle, or for a part under twice that size.
    pub(super) fn search_view(&self, frame: &RgbdFrame) -> Option<View> {
        let reference = self.reference.as_deref()?;
        let z = self.reference_depth?;
        if self.oracle || z <= 0.0 || reference.intrinsics().is_none() {
            return None;
        }
        let k = &frame.intrinsics;
        let part_px = k.fx.max(k.fy) * self.model.diameter_m / z;
        let step = (part_px / VIEW_PART_PX).floor();
        if step < 2.0 {
            return None;
        }
        let grid = Decimation::new(0, 0, k.width, k.height, step as u32);
        Some(View {
            frame: frame.decimated(&grid),
            grid,
        })
    }

    /// The step's masks and the next frame's seed back in the camera's pixels.
    pub(super) fn lift_masks(&mut self, view: &View, frame: &RgbdFrame, step: &mut Step) {
        view.lift(&mut step.mask, frame);
        view.lift(&mut step.segmenter_mask, frame);
        view.lift(&mut self.prev_mask, frame);
    }
}
