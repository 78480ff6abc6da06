//! Several parts in one frame (a bin, a conveyor of identical parts): the pixels in front of
//! the support plane split into one region per part, what a picking cell's trigger registers.
//!
//! 1. The support plane of the whole frame ([`plane::support`]): pixels with depth in front of
//!    its band belong to the parts.
//! 2. Depth steps: a part pixel whose depth differs from a part pixel two pixels away by more
//!    than the step — half the part's thinnest extent, at least 2.5 mm + 0.4 % of the depth (the
//!    sensor's noise) — is on an edge: where a part lies on another.
//! 3. Cores: part pixels off every edge and farther than `core` from the parts' border (chamfer
//!    distance; `core` is 10 % of the part's projected radius, at least 2.5 px). The erosion cuts
//!    the thin necks where touching parts meet (gear teeth against gear teeth); a 4-connected
//!    component of what remains is one part, kept when its area is at least a tenth of the
//!    part's at that depth.
//! 4. Regions: all cores grow at once, breadth first, over the part pixels without crossing a
//!    depth step (an edge pixel is entered, never left), at most `core` + 30 % of the
//!    projected radius from the core; a pixel belongs to the core that reached it first.
//!
//! Parts touching along a face wider than 2 × `core` (boxes side by side) stay one region; its
//! registration's verification refuses it (the segment overflows the pose), so nothing is
//! published for them rather than a wrong pose.

use std::collections::VecDeque;

use nalgebra::Point3;

use super::depth::components;
use crate::frame::RgbdFrame;
use crate::geometry::plane::{self, Plane};
use crate::imaging::Mask;

/// The support plane's band, at least (metres).
const PLANE_TOLERANCE_M: f32 = 0.002;

/// One part's pixels.
#[derive(Clone, Debug)]
pub struct Region {
    /// The pixels.
    pub mask: Mask,
    /// Pixels of its core (what the erosion left).
    pub core_px: usize,
    /// Mean depth of the core, metres.
    pub depth_m: f64,
}

/// The split of one frame.
#[derive(Clone, Debug, Default)]
pub struct Split {
    /// The support plane and its band's half-width (`None`: no plane holds the frame).
    pub plane: Option<(Plane, f32)>,
    /// One region per part, largest core first.
    pub regions: Vec<Region>,
}

/// Splits the pixels in front of the support plane into one region per part of diameter
/// `diameter_m` and thinnest extent `thickness_m` (see the module documentation).
pub fn split(frame: &RgbdFrame, diameter_m: f64, thickness_m: f64) -> Split {
    let k = &frame.intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    let center = (w as f64 / 2.0, h as f64 / 2.0);
    let Some((support, tol)) = plane::support(
        k,
        &frame.depth,
        center,
        w.max(h) as f64 / 5.0,
        PLANE_TOLERANCE_M,
        plane::SEGMENTER_WIDEST_PER_M2,
    ) else {
        return Split::default();
    };
    let z = &frame.depth.data;
    let part: Vec<bool> = (0..w * h)
        .map(|i| {
            let zi = z[i];
            zi.is_finite() && zi > 0.0 && {
                let q: Point3<f32> = k
                    .back_project((i % w) as f64, (i / w) as f64, zi as f64)
                    .cast();
                support.distance(&q) > tol
            }
        })
        .collect();
    let step = |zi: f32| (0.5 * thickness_m as f32).max(0.0025 + 0.004 * zi);
    let edge: Vec<bool> = (0..w * h)
        .map(|i| {
            if !part[i] {
                return false;
            }
            let (x, y) = (i % w, i / w);
            let far = |j: usize| part[j] && (z[j] - z[i]).abs() > step(z[i]);
            (x >= 2 && far(i - 2))
                || (x + 2 < w && far(i + 2))
                || (y >= 2 && far(i - 2 * w))
                || (y + 2 < h && far(i + 2 * w))
        })
        .collect();
    let mut inner = Mask::new(k.width, k.height);
    for i in 0..w * h {
        inner.data[i] = part[i] && !edge[i];
    }
    let dist = inner.chamfer_distance();
    // The projected radius at a depth, pixels.
    let radius_px = |depth: f64| k.fx * diameter_m / depth / 2.0;
    let core_units = |depth: f64| 3.0 * (0.1 * radius_px(depth)).max(2.5);
    let is_core = |i: usize| dist[i] as f64 >= core_units(z[i] as f64);
    // Cores: 4-connected components of the core pixels, the ones too small for the part
    // dropped (walls, noise).
    let expected = |depth: f64| std::f64::consts::PI * radius_px(depth).powi(2);
    let cores: Vec<(Vec<usize>, f64)> = components(
        k.width,
        k.height,
        [0, 0, k.width, k.height],
        is_core,
        |_, _| true,
    )
    .into_iter()
    .map(|pixels| {
        let depth = pixels.iter().map(|&i| z[i] as f64).sum::<f64>() / pixels.len() as f64;
        (pixels, depth)
    })
    .filter(|(pixels, depth)| pixels.len() as f64 >= 0.1 * expected(*depth))
    .collect();
    let mut label = vec![0u32; w * h];
    for (n, (pixels, _)) in cores.iter().enumerate() {
        for &i in pixels {
            label[i] = n as u32 + 1;
        }
    }
    // All kept cores grow at once.
    let mut reach = vec![u16::MAX; w * h];
    let mut queue = VecDeque::new();
    for (pixels, _) in &cores {
        for &i in pixels {
            reach[i] = 0;
            queue.push_back(i);
        }
    }
    while let Some(i) = queue.pop_front() {
        if edge[i] && reach[i] > 0 {
            continue;
        }
        let zi = z[i] as f64;
        let limit = (core_units(zi) + 0.9 * radius_px(zi)) as u16 / 3;
        if reach[i] >= limit {
            continue;
        }
        for j in neighbours(i, w, h) {
            if part[j] && label[j] == 0 && (z[j] - z[i]).abs() <= step(z[i]) {
                label[j] = label[i];
                reach[j] = reach[i] + 1;
                queue.push_back(j);
            }
        }
    }
    let mut regions: Vec<Region> = cores
        .iter()
        .enumerate()
        .map(|(n, (pixels, depth))| {
            let mut mask = Mask::new(k.width, k.height);
            let id = n as u32 + 1;
            for (m, l) in mask.data.iter_mut().zip(&label) {
                *m = *l == id;
            }
            Region {
                mask,
                core_px: pixels.len(),
                depth_m: *depth,
            }
        })
        .collect();
    regions.sort_by_key(|r| std::cmp::Reverse(r.core_px));
    Split {
        plane: Some((support, tol)),
        regions,
    }
}

/// The 4-neighbours of pixel `i` in a `w`×`h` image.
fn neighbours(i: usize, w: usize, h: usize) -> impl Iterator<Item = usize> {
    let (x, y) = (i % w, i / w);
    [
        (x > 0).then(|| i - 1),
        (x + 1 < w).then(|| i + 1),
        (y > 0).then(|| i - w),
        (y + 1 < h).then(|| i + w),
    ]
    .into_iter()
    .flatten()
}
