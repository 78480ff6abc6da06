//! The one renderer: a software rasteriser on the CPU, shared by hw_sim (scene images), by
//! render-and-compare scoring and by the FoundationPose crops.
//!
//! [`Renderer::render`] draws several [`SceneObject`]s with any [`Intrinsics`] into a
//! [`RenderOutput`]: metric depth, per-object ids (so masks and occlusion come for free),
//! and on request normals, shaded colour and camera-frame XYZ. [`crop`] turns a pose into a
//! square window and the intrinsics that render it straight at 160×160.
//!
//! [`Intrinsics`]: crate::geometry::Intrinsics

pub mod crop;
mod raster;
mod triangle;

pub use crop::{CropWindow, render_crops};
pub use raster::{Attributes, RenderOptions, RenderOutput, Renderer, SceneObject};
