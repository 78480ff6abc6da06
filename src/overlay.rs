//! Pictures for people: a pose drawn over its frame (the model's silhouette outlined, its CAD
//! axes, the mask tinted) and depth in false colour. Shared by the web page (`crate::web`)
//! and `superpose eval --overlay`.
//!
//! Colours: the estimate in green, ground truth in magenta, the CAD axes x red, y green,
//! z blue (the estimate's solid, the ground truth's thin).

use image::{Rgb, RgbImage};
use nalgebra::{Point2, Point3, Vector3};

use crate::geometry::{Intrinsics, PoseCo};
use crate::imaging::{DepthImage, Mask};
use crate::mesh::Mesh;
use crate::render::{RenderOptions, Renderer, SceneObject};

/// The estimate's outline.
pub const ESTIMATE: [u8; 3] = [40, 230, 60];
/// The ground truth's outline.
pub const GROUND_TRUTH: [u8; 3] = [255, 60, 255];
/// A mask without a pose (the segmenter's), tinted.
pub const MASK: [u8; 3] = [255, 200, 0];
/// The CAD axes x, y, z.
pub const AXES: [[u8; 3]; 3] = [[255, 40, 40], [40, 255, 40], [60, 120, 255]];

/// Blends `colour` over the pixels of `mask` with weight `alpha` (0..1).
pub fn tint(img: &mut RgbImage, mask: &Mask, colour: [u8; 3], alpha: f32) {
    if (mask.width, mask.height) != img.dimensions() {
        return;
    }
    for (px, &inside) in img.pixels_mut().zip(&mask.data) {
        if inside {
            for (c, &t) in px.0.iter_mut().zip(&colour) {
                *c = (f32::from(*c) * (1.0 - alpha) + f32::from(t) * alpha).round() as u8;
            }
        }
    }
}

/// Draws the boundary of `mask` (its pixels with a 4-neighbour outside it), `width` pixels
/// thick towards the inside.
pub fn outline(img: &mut RgbImage, mask: &Mask, colour: [u8; 3], width: u32) {
    if (mask.width, mask.height) != img.dimensions() {
        return;
    }
    let mut inner = mask.clone();
    for _ in 0..width.max(1) {
        let eroded = inner.eroded();
        for (i, (&a, &b)) in inner.data.iter().zip(&eroded.data).enumerate() {
            if a && !b {
                let (x, y) = (i as u32 % mask.width, i as u32 / mask.width);
                img.put_pixel(x, y, Rgb(colour));
            }
        }
        inner = eroded;
    }
}

/// A line from `a` to `b` (pixels), clipped to the image; `width` 1 or more.
pub fn line(img: &mut RgbImage, a: Point2<f64>, b: Point2<f64>, colour: [u8; 3], width: u32) {
    let steps = (b - a).abs().max().ceil().clamp(1.0, 8192.0) as usize;
    // A square brush `width` pixels across: offsets -(w-1)/2 ..= w/2.
    let (lo, hi) = (
        -(width.saturating_sub(1) as i64 / 2),
        width.max(1) as i64 / 2,
    );
    let (w, h) = (img.width() as i64, img.height() as i64);
    for i in 0..=steps {
        let p = a + (b - a) * (i as f64 / steps as f64);
        let (x, y) = (p.x.round() as i64, p.y.round() as i64);
        for dy in lo..=hi {
            for dx in lo..=hi {
                let (px, py) = (x + dx, y + dy);
                if (0..w).contains(&px) && (0..h).contains(&py) {
                    img.put_pixel(px as u32, py as u32, Rgb(colour));
                }
            }
        }
    }
}

/// The CAD frame's axes at its origin, `length_m` long, projected with `k`; axes behind the
/// camera are left out.
pub fn axes(img: &mut RgbImage, k: &Intrinsics, pose: &PoseCo, length_m: f64, width: u32) {
    let origin = pose.transform_point(&Point3::origin());
    let Some(o) = k.project(&origin) else { return };
    for (axis, colour) in [Vector3::x(), Vector3::y(), Vector3::z()].iter().zip(AXES) {
        let tip = pose.transform_point(&Point3::from(axis * length_m));
        if let Some(t) = k.project(&tip) {
            line(img, o, t, colour, width);
        }
    }
}

/// A cross of `size` pixels at `(x, y)` (a click, a prompt).
pub fn cross(img: &mut RgbImage, x: f64, y: f64, size: f64, colour: [u8; 3]) {
    line(
        img,
        Point2::new(x - size, y),
        Point2::new(x + size, y),
        colour,
        2,
    );
    line(
        img,
        Point2::new(x, y - size),
        Point2::new(x, y + size),
        colour,
        2,
    );
}

/// The silhouette of `mesh` at `pose` (every pixel it covers, occlusion by nothing else).
pub fn silhouette(mesh: &Mesh, k: &Intrinsics, pose: &PoseCo) -> Mask {
    let out = Renderer::new().render(
        k,
        &[SceneObject {
            mesh,
            pose: *pose,
            id: 1,
        }],
        &RenderOptions::depth_only(),
    );
    out.mask(1)
}

/// Draws a pose over `img`: its silhouette outlined (and lightly tinted) in `colour`, the CAD
/// axes `axis_m` long.
pub fn pose(
    img: &mut RgbImage,
    k: &Intrinsics,
    silhouette: &Mask,
    pose: &PoseCo,
    colour: [u8; 3],
    axis_m: f64,
) {
    tint(img, silhouette, colour, 0.25);
    outline(img, silhouette, colour, 2);
    axes(img, k, pose, axis_m, 2);
}

/// A magnified copy of the region around `bbox` (`x, y, w, h`; grown by half its size, at
/// least 48 px square) in the image's top-right corner, framed in white, so that a small part
/// can be judged; at most 6× and half the image's height.
pub fn inset(img: &mut RgbImage, bbox: [u32; 4]) {
    let (iw, ih) = img.dimensions();
    let side = (bbox[2].max(bbox[3]) * 3 / 2).max(48).min(iw.min(ih));
    let cx = bbox[0] + bbox[2] / 2;
    let cy = bbox[1] + bbox[3] / 2;
    let x0 = cx.saturating_sub(side / 2).min(iw - side);
    let y0 = cy.saturating_sub(side / 2).min(ih - side);
    let zoom = ((ih / 2) / side).min(6);
    if zoom < 2 || side * zoom + 6 > iw {
        return;
    }
    let region = image::imageops::crop_imm(img, x0, y0, side, side).to_image();
    let out = side * zoom;
    let (ox, oy) = (iw - out - 4, 4);
    for y in 0..out + 4 {
        for x in 0..out + 4 {
            let (px, py) = (ox + x - 2, oy + y - 2);
            let inside = (2..out + 2).contains(&x) && (2..out + 2).contains(&y);
            let c = if inside {
                *region.get_pixel((x - 2) / zoom, (y - 2) / zoom)
            } else {
                Rgb([255, 255, 255])
            };
            img.put_pixel(px, py, c);
        }
    }
}

/// The box of the pixels of `masks` together (`x, y, w, h`), if any.
pub fn union_box<'a>(masks: impl IntoIterator<Item = &'a Mask>) -> Option<[u32; 4]> {
    let boxes: Vec<[u32; 4]> = masks.into_iter().filter_map(Mask::bbox).collect();
    let x0 = boxes.iter().map(|b| b[0]).min()?;
    let y0 = boxes.iter().map(|b| b[1]).min()?;
    let x1 = boxes.iter().map(|b| b[0] + b[2]).max()?;
    let y1 = boxes.iter().map(|b| b[1] + b[3]).max()?;
    Some([x0, y0, x1 - x0, y1 - y0])
}

/// Depth in false colour: near red through yellow, green, cyan to far blue over the 2nd to
/// 98th percentile of the valid depths; no measurement black.
pub fn depth_colour(depth: &DepthImage) -> RgbImage {
    let mut img = RgbImage::new(depth.width, depth.height);
    let mut valid: Vec<f32> = depth
        .data
        .iter()
        .copied()
        .filter(|z| *z > 0.0 && z.is_finite())
        .collect();
    if valid.is_empty() {
        return img;
    }
    let n = valid.len();
    let (lo_i, hi_i) = (n * 2 / 100, (n * 98 / 100).min(n - 1));
    let lo = *valid.select_nth_unstable_by(lo_i, f32::total_cmp).1;
    let hi = *valid.select_nth_unstable_by(hi_i, f32::total_cmp).1;
    let span = (hi - lo).max(1e-3);
    for (px, &z) in img.pixels_mut().zip(&depth.data) {
        if z > 0.0 && z.is_finite() {
            *px = Rgb(ramp(((z - lo) / span).clamp(0.0, 1.0)));
        }
    }
    img
}

/// Red (0) → yellow → green → cyan → blue (1).
fn ramp(t: f32) -> [u8; 3] {
    const STOPS: [[f32; 3]; 5] = [
        [230.0, 40.0, 30.0],
        [240.0, 220.0, 40.0],
        [50.0, 200.0, 60.0],
        [40.0, 200.0, 220.0],
        [40.0, 60.0, 230.0],
    ];
    let x = t * (STOPS.len() - 1) as f32;
    let i = (x.floor() as usize).min(STOPS.len() - 2);
    let f = x - i as f32;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    [0, 1, 2].map(|c| (a[c] + (b[c] - a[c]) * f).round() as u8)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(w: u32, h: u32, x0: u32, x1: u32) -> Mask {
        let mut m = Mask::new(w, h);
        for y in x0..x1 {
            for x in x0..x1 {
                m.data[(y * w + x) as usize] = true;
            }
        }
        m
    }

    #[test]
    fn an_outline_is_drawn_on_the_masks_border_only() {
        let mut img = RgbImage::new(20, 20);
        let m = square(20, 20, 5, 15);
        outline(&mut img, &m, ESTIMATE, 1);
        let lit = |x, y| img.get_pixel(x, y).0 == ESTIMATE;
        assert!(lit(5, 5) && lit(14, 10) && lit(10, 5));
        assert!(!lit(10, 10), "inside stays");
        assert!(!lit(4, 10) && !lit(15, 10), "outside stays");
        let drawn = img.pixels().filter(|p| p.0 == ESTIMATE).count();
        assert_eq!(drawn, 4 * 10 - 4);
    }

    #[test]
    fn axes_point_where_the_pose_turns_the_cad_axes() {
        let k = Intrinsics::new(500.0, 500.0, 50.0, 50.0, 100, 100);
        let mut img = RgbImage::new(100, 100);
        let pose = PoseCo::from_parts(Default::default(), Vector3::new(0.0, 0.0, 1.0));
        axes(&mut img, &k, &pose, 0.05, 1);
        // x runs right from the centre (25 px at 500 px/m and 1 m), y down; z points away
        // from the camera and projects onto the centre.
        assert_eq!(img.get_pixel(70, 50).0, AXES[0]);
        assert_eq!(img.get_pixel(50, 70).0, AXES[1]);
        assert_eq!(img.get_pixel(80, 50).0, [0, 0, 0]);
    }

    #[test]
    fn an_inset_magnifies_the_region_in_the_top_right_corner() {
        let mut img = RgbImage::new(640, 480);
        img.put_pixel(100, 100, Rgb([9, 9, 9]));
        inset(&mut img, [90, 90, 20, 20]);
        // 48 px around (100, 100) from (76, 76), 5× (240 / 48), at x 640 - 240 - 4 = 396.
        assert_eq!(img.get_pixel(394, 2).0, [255, 255, 255], "frame");
        let (x, y) = (396 + (100 - 76) * 5, 4 + (100 - 76) * 5);
        assert_eq!(img.get_pixel(x + 2, y + 2).0, [9, 9, 9]);
        assert_eq!(img.get_pixel(x - 2, y - 2).0, [0, 0, 0]);
    }

    #[test]
    fn depth_colours_run_from_near_red_to_far_blue_and_holes_stay_black() {
        let mut d = DepthImage::new(100, 1);
        for (i, z) in d.data.iter_mut().enumerate() {
            *z = 0.5 + i as f32 * 0.01;
        }
        d.data[50] = 0.0;
        let img = depth_colour(&d);
        let near = img.get_pixel(0, 0).0;
        let far = img.get_pixel(99, 0).0;
        assert!(near[0] > 200 && near[2] < 60, "{near:?}");
        assert!(far[2] > 200 && far[0] < 60, "{far:?}");
        assert_eq!(img.get_pixel(50, 0).0, [0, 0, 0]);
    }
}
