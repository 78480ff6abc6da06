//! The frame every stage works on: registered colour and depth with their intrinsics, its
//! sequence number and capture time. It sits on the ground floor, beside geometry and
//! imaging, so the stages, BOP I/O and the cameras all depend on it and not on each other.

use std::time::Duration;

use crate::geometry::Intrinsics;
use crate::imaging::DepthImage;

/// One registered colour + depth frame.
#[derive(Clone, Debug)]
pub struct RgbdFrame {
    /// Frame sequence number from the source (monotonic; gaps mean dropped frames).
    pub seq: u64,
    /// Capture time on the source's clock.
    pub stamp: Duration,
    /// Colour, 8-bit sRGB, registered to the depth image.
    pub color: image::RgbImage,
    /// Depth in metres along the optical axis; 0 = no measurement.
    pub depth: DepthImage,
    /// Intrinsics of both images.
    pub intrinsics: Intrinsics,
    /// How far the depth image's outlines may lie from the colour image's, in colour pixels:
    /// 0 for depth measured or rendered in the colour view itself, half a depth pixel's
    /// footprint for depth registered to colour on the host (a D435's 640×480 depth in its
    /// 640×480 colour view: 0.8). The verification reads a pose's outline with this tolerance.
    pub depth_edge_px: f32,
    /// The depth's noise as σ in metres at 1 m, growing with the square of the depth (a
    /// triangulating sensor's disparity noise and steps): a Kinect's 10-bit disparity about
    /// 0.0018, `hw-sim render`'s sensor what its model adds. 0 where not declared. A
    /// measurement confirms a rendered surface within 3 σ at its depth, at least
    /// ([`crate::pose::score::DepthTolerance`]).
    pub depth_sigma_per_m2: f32,
}
