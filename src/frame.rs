//! The frame every stage works on: registered colour and depth with their intrinsics, its
//! sequence number and capture time. It sits on the ground floor, beside geometry and
//! imaging, so the stages, BOP I/O and the cameras all depend on it and not on each other.

use std::time::Duration;

use crate::geometry::Intrinsics;
use crate::imaging::{Decimation, DepthImage};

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

impl RgbdFrame {
    /// The declared depth noise σ at depth `z`, metres (it grows with z²: σ =
    /// `depth_sigma_per_m2` · z²); 0 where the frame declares none.
    pub fn depth_sigma_at(&self, z: f32) -> f32 {
        self.depth_sigma_per_m2.max(0.0) * z * z
    }

    /// The frame seen through `view` (a level of a crop pyramid, [`Decimation`]): colour and
    /// depth sampled at the same pixels, intrinsics to match, the outline slack in the view's
    /// pixels. Nothing is mixed: each view pixel is one measured pixel of this frame.
    pub fn decimated(&self, view: &Decimation) -> RgbdFrame {
        let s = view.step as f64;
        // View pixel i is source pixel x0 + i·s + ⌊s/2⌋: the crop's top-left edge lies half
        // a view pixel before that centre.
        let edge = |origin: u32| origin as f64 + (view.step / 2) as f64 - 0.5 * s;
        let intrinsics = self.intrinsics.cropped(
            edge(view.x0),
            edge(view.y0),
            view.width as f64 * s,
            view.height as f64 * s,
            view.width,
            view.height,
        );
        let rgb = view.sample(self.color.as_raw(), self.color.width(), 3);
        let color = image::RgbImage::from_raw(view.width, view.height, rgb)
            .expect("the view's colour matches its size");
        RgbdFrame {
            seq: self.seq,
            stamp: self.stamp,
            color,
            depth: DepthImage {
                width: view.width,
                height: view.height,
                data: view.sample(&self.depth.data, self.depth.width, 1),
            },
            intrinsics,
            depth_edge_px: self.depth_edge_px / view.step as f32,
            depth_sigma_per_m2: self.depth_sigma_per_m2,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn a_decimated_frame_sees_each_point_at_the_pixel_it_sampled() {
        let k = Intrinsics::new(1375.6, 1375.1, 953.2, 544.8, 1920, 1080);
        let mut color = image::RgbImage::new(1920, 1080);
        let mut depth = DepthImage::new(1920, 1080);
        for (x, y, p) in color.enumerate_pixels_mut() {
            *p = image::Rgb([(x % 251) as u8, (y % 241) as u8, 7]);
            depth.data[(y * 1920 + x) as usize] = 0.5 + 1e-4 * x as f32 + 1e-5 * y as f32;
        }
        let frame = RgbdFrame {
            seq: 3,
            stamp: Duration::from_millis(100),
            color,
            depth,
            intrinsics: k,
            depth_edge_px: 0.8,
            depth_sigma_per_m2: 0.001,
        };
        for step in [2, 3, 4] {
            let view = Decimation::new(801, 402, 1133, 701, step);
            let v = frame.decimated(&view);
            assert_eq!(
                (v.intrinsics.width, v.intrinsics.height),
                (view.width, view.height)
            );
            assert_eq!(v.depth_edge_px, 0.8 / step as f32);
            for (i, j) in [(0, 0), (17, 5), (view.width - 1, view.height - 1)] {
                let (x, y) = view.source(i, j);
                // The pixel's own measurement, in both images.
                assert_eq!(v.depth.get(i, j), frame.depth.get(x, y));
                assert_eq!(v.color.get_pixel(i, j), frame.color.get_pixel(x, y));
                // A point seen at the source pixel's centre projects to the view pixel's.
                let p: Point3<f64> = k.back_project(x as f64, y as f64, 0.6);
                let uv = v.intrinsics.project(&p).unwrap();
                assert!((uv.x - i as f64).abs() < 1e-9 && (uv.y - j as f64).abs() < 1e-9);
            }
        }
    }
}
