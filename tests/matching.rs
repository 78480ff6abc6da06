//! The ORB matcher on the real LM-O frame: the reference is a region of the real image on
//! white; the frame is the same image turned by any angle and scaled 0.5–2×. The first prompt
//! must land inside the turned region, and a frame without the part gives no prompt.

mod common;

use superpose::camera::RgbdFrame;
use superpose::geometry::{Intrinsics, PoseCo};
use superpose::imaging::{DepthImage, Mask};
use superpose::matching::ReferenceMatcher;
use superpose::state::Reference;

fn frame_of(color: image::RgbImage) -> RgbdFrame {
    let (w, h) = color.dimensions();
    RgbdFrame {
        seq: 0,
        stamp: Default::default(),
        color,
        depth: DepthImage::new(w, h),
        intrinsics: Intrinsics::new(500.0, 500.0, w as f64 / 2.0, h as f64 / 2.0, w, h),
    }
}

/// `img` turned by `angle` about its centre and scaled by `scale`, on a canvas of the same size;
/// and the map from old to new pixel positions.
fn turned(
    img: &image::RgbImage,
    angle: f64,
    scale: f64,
) -> (image::RgbImage, impl Fn(f64, f64) -> (f64, f64)) {
    let (w, h) = img.dimensions();
    let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
    let (c, s) = (angle.cos(), angle.sin());
    let mut out = image::RgbImage::from_pixel(w, h, image::Rgb([128, 128, 128]));
    for y in 0..h {
        for x in 0..w {
            // Inverse map: output pixel → source pixel.
            let (dx, dy) = ((x as f64 - cx) / scale, (y as f64 - cy) / scale);
            let (sx, sy) = (c * dx + s * dy + cx, -s * dx + c * dy + cy);
            if sx >= 0.0 && sy >= 0.0 && sx < w as f64 - 1.0 && sy < h as f64 - 1.0 {
                out.put_pixel(x, y, *img.get_pixel(sx as u32, sy as u32));
            }
        }
    }
    let map = move |x: f64, y: f64| {
        let (dx, dy) = (x - cx, y - cy);
        (
            scale * (c * dx - s * dy) + cx,
            scale * (s * dx + c * dy) + cy,
        )
    };
    (out, map)
}

#[test]
fn orb_finds_the_reference_turned_and_scaled_and_not_where_it_is_absent() {
    let rgb = image::open(common::shared_data().join("lmo_can_example_sam6d/rgb.png"))
        .unwrap()
        .to_rgb8();
    let (w, h) = rgb.dimensions();
    // The reference: a textured region (a box off the image centre, so turning moves it) on white.
    let (x0, y0, x1, y1) = (w / 2 - 170, h / 2 - 110, w / 2 - 30, h / 2 - 10);
    let mut mask = Mask::new(w, h);
    for y in y0..y1 {
        for x in x0..x1 {
            mask.data[(y * w + x) as usize] = true;
        }
    }
    let k = Intrinsics::new(500.0, 500.0, w as f64 / 2.0, h as f64 / 2.0, w, h);
    let reference = Reference::from_frame(&rgb, &mask, PoseCo::identity(), k);
    let mut m = ReferenceMatcher::new(0);
    let mut found = 0;
    let cases = [
        (0.0, 1.0),
        (90f64.to_radians(), 1.0),
        (200f64.to_radians(), 1.0),
        (45f64.to_radians(), 0.5),
        (-30f64.to_radians(), 0.6),
        (130f64.to_radians(), 1.6),
        (10f64.to_radians(), 2.0),
    ];
    for (angle, scale) in cases {
        let (img, map) = turned(&rgb, angle, scale);
        let prompts = m.feature_prompts(&reference, &frame_of(img));
        let Some(p) = prompts.first() else {
            eprintln!("{:.0}° × {scale}: not found", angle.to_degrees());
            continue;
        };
        let (px, py) = p.positive[0];
        // Inside the turned box: map the box corners and test the point against the box in
        // the reference frame instead (invert by turning back).
        let corners =
            [(x0, y0), (x1, y0), (x1, y1), (x0, y1)].map(|(x, y)| map(x as f64, y as f64));
        let inside = (0..4).all(|i| {
            let (a, b) = (corners[i], corners[(i + 1) % 4]);
            (b.0 - a.0) * (py - a.1) - (b.1 - a.1) * (px - a.0) >= 0.0
        });
        eprintln!(
            "{:.0}° × {scale}: prompt ({px:.0}, {py:.0}) inside {inside}",
            angle.to_degrees()
        );
        assert!(
            inside,
            "{:.0}° × {scale}: prompt ({px:.0}, {py:.0}) outside",
            angle.to_degrees()
        );
        found += 1;
    }
    assert!(
        found >= cases.len() - 1,
        "found in {found} of {}",
        cases.len()
    );
    // A frame that does not hold the part: a flat grey image and a mirrored, shuffled one.
    let grey = image::RgbImage::from_pixel(w, h, image::Rgb([120, 120, 120]));
    assert!(m.feature_prompts(&reference, &frame_of(grey)).is_empty());
    let mut other = rgb.clone();
    // Keep only the left quarter of the real image, tiled: texture, but not the reference's.
    for y in 0..h {
        for x in 0..w {
            let p = *rgb.get_pixel(x % (w / 4), (y * 7) % h);
            other.put_pixel(x, y, p);
        }
    }
    let e = m.feature_prompts(&reference, &frame_of(other));
    assert!(e.is_empty(), "prompted on a frame without the part: {e:?}");
}
