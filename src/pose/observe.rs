//! The observation: camera-frame points of the part taken from the depth image, cleaned the
//! way FoundationPose cleans its input (erosion of the mask, a bilateral filter on depth) plus
//! a robust depth gate that drops background seen through the mask's edge.

use nalgebra::Point3;

use super::NoPose;
use crate::frame::RgbdFrame;
use crate::imaging::{Mask, median};

/// Fewest valid depth pixels a mask needs before a pose is attempted.
pub const MIN_DEPTH_PIXELS: usize = 30;

/// Points of the part and facts about where they are.
#[derive(Clone, Debug)]
pub struct Observation {
    /// Camera-frame points, metres.
    pub points: Vec<Point3<f32>>,
    /// Median depth of the points, metres.
    pub median_z: f64,
    /// Mask bounding box `[x, y, w, h]` in pixels.
    pub bbox: [u32; 4],
}

impl Observation {
    /// Where every registration hypothesis starts (DESIGN.md 9): the mask's box centre
    /// back-projected at the median depth, plus 0.15 d because the part's centre lies behind
    /// its visible surface.
    pub fn hypothesis_centre(
        &self,
        k: &crate::geometry::Intrinsics,
        diameter_m: f64,
    ) -> Point3<f64> {
        let (bx, by) = (
            self.bbox[0] as f64 + self.bbox[2] as f64 / 2.0 - 0.5,
            self.bbox[1] as f64 + self.bbox[3] as f64 / 2.0 - 0.5,
        );
        k.back_project(bx, by, self.median_z + 0.15 * diameter_m)
    }
}

/// Points under `mask`, cleaned: the mask is eroded by one pixel (edge pixels mix part and
/// background), depth is bilateral-filtered inside the mask, and points further than
/// `max_depth_spread` from the median depth are dropped.
pub fn from_mask(
    frame: &RgbdFrame,
    mask: &Mask,
    max_depth_spread: f64,
) -> Result<Observation, NoPose> {
    let (w, h) = (frame.depth.width, frame.depth.height);
    if (mask.width, mask.height) != (w, h) {
        return Err(NoPose::SizeMismatch {
            mask_w: mask.width,
            mask_h: mask.height,
            frame_w: w,
            frame_h: h,
        });
    }
    let bbox = mask.bbox().ok_or(NoPose::EmptyMask)?;
    let eroded = mask.eroded();
    // Small masks keep their edge pixels: eroding them would leave too little.
    let use_mask = if eroded.count() >= MIN_DEPTH_PIXELS * 2 {
        &eroded
    } else {
        mask
    };
    let mut pix = Vec::new();
    for y in bbox[1]..bbox[1] + bbox[3] {
        for x in bbox[0]..bbox[0] + bbox[2] {
            if use_mask.get(x, y)
                && let Some(z) = bilateral(frame, use_mask, x, y)
            {
                pix.push((x, y, z));
            }
        }
    }
    if pix.len() < MIN_DEPTH_PIXELS {
        return Err(NoPose::TooFewDepthPixels {
            found: pix.len(),
            needed: MIN_DEPTH_PIXELS,
        });
    }
    let median_z = median(pix.iter().map(|p| p.2).collect());
    let k = &frame.intrinsics;
    let points: Vec<Point3<f32>> = pix
        .iter()
        .filter(|p| (p.2 as f64 - median_z).abs() <= max_depth_spread)
        .map(|&(x, y, z)| k.back_project(x as f64, y as f64, z as f64).cast())
        .collect();
    if points.len() < MIN_DEPTH_PIXELS {
        return Err(NoPose::TooFewDepthPixels {
            found: points.len(),
            needed: MIN_DEPTH_PIXELS,
        });
    }
    Ok(Observation {
        points,
        median_z,
        bbox,
    })
}

/// Without a mask: the valid depth points within `radius_m` of `center` (camera frame), found
/// by scanning the image box the sphere projects to.
pub fn around(
    frame: &RgbdFrame,
    center: &Point3<f64>,
    radius_m: f64,
) -> Result<Observation, NoPose> {
    let k = &frame.intrinsics;
    if center.z <= radius_m * 0.5 {
        return Err(NoPose::NotInView);
    }
    let uv = k.project(center).ok_or(NoPose::NotInView)?;
    let r_px = k.fx.max(k.fy) * radius_m / (center.z - radius_m * 0.5).max(1e-3);
    let x0 = (uv.x - r_px).floor().max(0.0) as i64;
    let y0 = (uv.y - r_px).floor().max(0.0) as i64;
    let x1 = ((uv.x + r_px).ceil() as i64).min(k.width as i64 - 1);
    let y1 = ((uv.y + r_px).ceil() as i64).min(k.height as i64 - 1);
    if x0 > x1 || y0 > y1 {
        return Err(NoPose::NotInView);
    }
    let r2 = (radius_m * radius_m) as f32;
    let c = center.cast::<f32>();
    let mut points = Vec::new();
    for y in y0..=y1 {
        for x in x0..=x1 {
            if let Some(z) = frame.depth.get(x as u32, y as u32) {
                let p = k.back_project(x as f64, y as f64, z as f64).cast::<f32>();
                if (p - c).norm_squared() <= r2 {
                    points.push(p);
                }
            }
        }
    }
    let points = remove_support_plane(points, k, &uv, r_px * 0.6);
    if points.len() < MIN_DEPTH_PIXELS {
        return Err(NoPose::TooFewDepthPixels {
            found: points.len(),
            needed: MIN_DEPTH_PIXELS,
        });
    }
    let median_z = median(points.iter().map(|p| p.z).collect());
    Ok(Observation {
        points,
        median_z,
        bbox: [
            x0 as u32,
            y0 as u32,
            (x1 - x0 + 1) as u32,
            (y1 - y0 + 1) as u32,
        ],
    })
}

/// Drops the support plane (table, bin floor) from the points around a predicted part. The
/// plane is fitted by RANSAC to the points that project outside the part's expected disc
/// (`inner_px` around `center_uv`), which are mostly background; it is removed only if it
/// carries most of them.
fn remove_support_plane(
    points: Vec<Point3<f32>>,
    k: &crate::geometry::Intrinsics,
    center_uv: &nalgebra::Point2<f64>,
    inner_px: f64,
) -> Vec<Point3<f32>> {
    let outside: Vec<Point3<f32>> = points
        .iter()
        .filter(|p| {
            k.project(&p.cast::<f64>())
                .is_some_and(|uv| (uv - center_uv).norm() > inner_px)
        })
        .copied()
        .collect();
    if outside.len() < MIN_DEPTH_PIXELS {
        return points;
    }
    let tol = 0.0015f32;
    let mut rng = crate::rng::Rng::new(outside.len() as u64);
    match crate::geometry::plane::ransac(&outside, tol, 60, &mut rng) {
        Some((plane, inliers)) if inliers * 2 > outside.len() => points
            .into_iter()
            .filter(|p| plane.distance(p).abs() > tol * 1.5)
            .collect(),
        _ => points,
    }
}

/// Bilateral filter of the depth at `(x, y)` over a 5×5 window restricted to the mask:
/// spatial σ 1.5 px, range σ 2 mm. `None` where the depth is invalid.
fn bilateral(frame: &RgbdFrame, mask: &Mask, x: u32, y: u32) -> Option<f32> {
    let z0 = frame.depth.get(x, y)?;
    let (mut sum, mut wsum) = (0.0f32, 0.0f32);
    for dy in -2i64..=2 {
        for dx in -2i64..=2 {
            let (nx, ny) = (x as i64 + dx, y as i64 + dy);
            if nx < 0 || ny < 0 || !mask.get(nx as u32, ny as u32) {
                continue;
            }
            let Some(z) = frame.depth.get(nx as u32, ny as u32) else {
                continue;
            };
            let dz = (z - z0) / 0.002;
            let wgt = (-((dx * dx + dy * dy) as f32) / (2.0 * 1.5 * 1.5) - 0.5 * dz * dz).exp();
            sum += wgt * z;
            wsum += wgt;
        }
    }
    Some(sum / wsum)
}
