//! Segmentation (DESIGN.md sections 1 and 9): the [`Segmenter`] trait — point prompts → mask,
//! and per-frame tracking from the previous mask and the projected pose — with the classical
//! RGB-D segmenter ([`depth`]) as the default. SAM2 (ONNX) implements the same trait.

pub mod depth;
pub mod instances;
pub mod sam2;

use thiserror::Error;

use crate::frame::RgbdFrame;
use crate::imaging::Mask;

pub use depth::DepthSegmenter;

/// Point prompts in image coordinates (pixels).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Prompt {
    /// Points on the part.
    pub positive: Vec<(f64, f64)>,
    /// Points not on the part.
    pub negative: Vec<(f64, f64)>,
}

impl Prompt {
    /// One positive click.
    pub fn click(x: f64, y: f64) -> Self {
        Prompt {
            positive: vec![(x, y)],
            negative: Vec::new(),
        }
    }
}

/// What a segmenter knows of the part's size, from its CAD model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PartSize {
    /// The diameter, metres: how far the part's region may reach.
    pub diameter_m: f64,
    /// The thinnest extent, metres ([`Mesh::thickness`](crate::mesh::Mesh::thickness)): the
    /// least height the part's top stands off the surface it lies on.
    pub thickness_m: f64,
}

impl PartSize {
    /// The size of `mesh` (metres).
    pub fn of(mesh: &crate::mesh::Mesh) -> PartSize {
        PartSize {
            diameter_m: mesh.diameter(),
            thickness_m: mesh.thickness(),
        }
    }
}

/// A mask with the segmenter's confidence in it.
#[derive(Clone, Debug)]
pub struct Segmentation {
    /// The part's pixels.
    pub mask: Mask,
    /// Confidence 0..1.
    pub score: f64,
}

/// Why no mask came out.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum NoMask {
    /// The prompt is outside the image.
    #[error("prompt ({x:.0}, {y:.0}) is outside the {width}×{height} image")]
    OutsideImage {
        /// Prompt x.
        x: f64,
        /// Prompt y.
        y: f64,
        /// Image width.
        width: u32,
        /// Image height.
        height: u32,
    },
    /// The prompt is on the support plane (table, bin floor) or has no depth around it.
    #[error("prompt ({x:.0}, {y:.0}) is not on a part (background or no depth)")]
    Background {
        /// Prompt x.
        x: f64,
        /// Prompt y.
        y: f64,
    },
    /// The region found does not have the size of the part.
    #[error("region of {pixels} pixels does not fit a part of {expected} pixels")]
    WrongSize {
        /// Pixels found.
        pixels: usize,
        /// Pixels expected at this depth.
        expected: usize,
    },
    /// Nothing to track from.
    #[error("no previous mask to track")]
    NothingToTrack,
}

/// A segmenter: prompts → mask, and tracking from the previous frame.
pub trait Segmenter: Send {
    /// Short name for reports ("depth", "sam2").
    fn name(&self) -> &'static str;

    /// The mask of the part under the prompts. `part` is the part's size (from the CAD model),
    /// which bounds the region.
    fn segment(
        &mut self,
        frame: &RgbdFrame,
        prompt: &Prompt,
        part: PartSize,
    ) -> Result<Segmentation, NoMask>;

    /// Other masks the prompts may mean, for when the verification refuses the pose on
    /// [`Segmenter::segment`]'s: a segmenter that cuts the part by a cue that can mislead (a
    /// colour model from a click on a printed label) offers the mask without that cue. None by
    /// default.
    fn alternatives(
        &mut self,
        _frame: &RgbdFrame,
        _prompt: &Prompt,
        _part: PartSize,
    ) -> Vec<Segmentation> {
        Vec::new()
    }

    /// The mask in a new frame from the previous one and, when tracking, the silhouette of the
    /// predicted pose.
    fn track(
        &mut self,
        frame: &RgbdFrame,
        previous: &Mask,
        projected: Option<&Mask>,
        part: PartSize,
    ) -> Result<Segmentation, NoMask>;
}
