//! Depth registered to colour on the host, for cameras whose depth and colour sensors are
//! apart (a RealSense D4xx's 15 mm, a Kinect's 25 mm) and that do not align them themselves
//! over plain V4L2.
//!
//! Every depth pixel with a depth is back-projected through the depth sensor's intrinsics
//! (its lens undistorted, once, into a table of rays), moved into the colour sensor's frame by
//! the depth → colour extrinsic, and projected into the colour sensor's ideal pinhole view.
//! It covers the colour pixels its own footprint covers there (the depth pixel's square at its
//! depth, as seen from the colour sensor), and where several land on one colour pixel the
//! nearest surface wins (a z-buffer). Colour pixels no depth pixel reaches stay holes: the
//! background a foreground edge hides from the depth sensor is not filled from either side.
//!
//! The frame the pipeline gets is that ideal pinhole view: when the colour lens distorts, the
//! colour image is undistorted too (a precomputed map, bilinear), so one set of pinhole
//! intrinsics holds for both images.

use nalgebra::{Isometry3, Matrix3, Vector3};

use crate::geometry::{Distortion, Intrinsics};
use crate::imaging::DepthImage;

/// One sensor of the camera: its intrinsics (at the size it streams) and lens.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sensor {
    /// Pinhole intrinsics and image size.
    pub intrinsics: Intrinsics,
    /// Lens distortion (0 for an undistorted stream).
    pub distortion: Distortion,
}

impl Sensor {
    /// The ideal (undistorted) normalised ray `(x, y)` of the sensor's pixel `(u, v)`.
    pub fn ray_of(&self, u: f64, v: f64) -> (f64, f64) {
        let r = self.intrinsics.ray(u, v);
        self.distortion.undistort(r.x, r.y)
    }

    /// Where the ideal pinhole view's pixel `(u, v)` is in the image the lens makes.
    pub fn distorted_pixel(&self, u: f64, v: f64) -> (f64, f64) {
        let r = self.intrinsics.ray(u, v);
        self.pixel(self.distortion.distort(r.x, r.y))
    }

    /// Where the sensor's pixel `(u, v)` is in the ideal pinhole view.
    pub fn ideal_pixel(&self, u: f64, v: f64) -> (f64, f64) {
        self.pixel(self.ray_of(u, v))
    }

    fn pixel(&self, (x, y): (f64, f64)) -> (f64, f64) {
        let k = &self.intrinsics;
        (x * k.fx + k.cx, y * k.fy + k.cy)
    }
}

/// Depth → colour registration, prepared for one pair of stream sizes.
#[derive(Clone, Debug)]
pub struct Registration {
    color: Intrinsics,
    translation: Vector3<f32>,
    /// The depth sensor's undistorted ray `(x, y, 1)` of every depth pixel, row-major, turned
    /// into the colour sensor's axes (so a point is `z · ray + translation` there): the x, y
    /// and z components apart.
    rays: [Vec<f32>; 3],
    depth_size: (u32, u32),
    /// Colour pixels per depth pixel at equal depth (the footprint's scale), x and y.
    scale: (f32, f32),
    /// For each pixel of the ideal colour view, where the distorted colour image has it, as
    /// a bilinear tap (`None` for an ideal colour lens).
    color_map: Option<Vec<Tap>>,
}

impl Registration {
    /// Prepares the registration of `depth` into `color` given the depth sensor's pose in the
    /// colour sensor's frame (`color_from_depth`: a point in depth coordinates to colour
    /// coordinates, metres).
    pub fn new(depth: Sensor, color: Sensor, color_from_depth: Isometry3<f64>) -> Registration {
        let k = depth.intrinsics;
        let rotation: Matrix3<f64> = color_from_depth.rotation.to_rotation_matrix().into_inner();
        let mut rays: [Vec<f32>; 3] = std::array::from_fn(|_| Vec::with_capacity(k.pixel_count()));
        for v in 0..k.height {
            for u in 0..k.width {
                let (x, y) = depth.ray_of(u as f64, v as f64);
                let r = rotation * Vector3::new(x, y, 1.0);
                for (axis, value) in rays.iter_mut().zip([r.x, r.y, r.z]) {
                    axis.push(value as f32);
                }
            }
        }
        let c = color.intrinsics;
        let color_map = (!color.distortion.is_none()).then(|| {
            let mut map = Vec::with_capacity(c.pixel_count());
            for v in 0..c.height {
                for u in 0..c.width {
                    let (ud, vd) = color.distorted_pixel(u as f64, v as f64);
                    map.push(Tap::at(ud, vd, c.width, c.height));
                }
            }
            map
        });
        Registration {
            color: c,
            translation: color_from_depth.translation.vector.cast(),
            rays,
            depth_size: (k.width, k.height),
            scale: ((c.fx / k.fx) as f32, (c.fy / k.fy) as f32),
            color_map,
        }
    }

    /// The pinhole view both registered images are in (the colour sensor's intrinsics).
    pub fn intrinsics(&self) -> Intrinsics {
        self.color
    }

    /// How far the registered depth's outlines may lie from the colour's, colour pixels: half
    /// a depth pixel's footprint (a colour pixel takes the depth of the depth pixel whose
    /// square covers its centre, so an outline moves by up to half a square), at least half a
    /// colour pixel (the footprint's edges rounded to colour pixels).
    pub fn edge_px(&self) -> f32 {
        0.5 * self.scale.0.max(self.scale.1).max(1.0)
    }

    /// The depth sensor's image size this registration was prepared for.
    pub fn depth_size(&self) -> (u32, u32) {
        self.depth_size
    }

    /// `raw` (the depth sensor's image, metres) in the colour sensor's pinhole view.
    pub fn depth(&self, raw: &DepthImage) -> DepthImage {
        assert_eq!(
            (raw.width, raw.height),
            self.depth_size,
            "the depth image is the size the registration was prepared for"
        );
        let c = &self.color;
        let (w, h) = (c.width as i32, c.height as i32);
        // The z-buffer, +∞ where empty, 0 (a hole) at the end.
        let mut out = DepthImage::new(c.width, c.height);
        out.data.fill(f32::INFINITY);
        let zbuf = &mut out.data;
        let row_len = self.depth_size.0 as usize;
        let mut feet = Footprints::with_len(row_len);
        for (r, zs) in raw.data.chunks_exact(row_len).enumerate() {
            self.footprints(zs, r * row_len..(r + 1) * row_len, &mut feet);
            feet.splat(zbuf, w, h);
        }
        for d in &mut out.data {
            *d = if d.is_finite() { *d } else { 0.0 };
        }
        out
    }

    /// The footprints of one row of depth pixels `zs` (their rays `rays`) in the colour view:
    /// a first pass without a branch (the edges rounded to a 1/1024-pixel grid by float
    /// arithmetic, not by `as`), so that it runs several pixels at a time.
    fn footprints(&self, zs: &[f32], rays: std::ops::Range<usize>, out: &mut Footprints) {
        let c = &self.color;
        let (fx, fy, cx, cy) = (c.fx as f32, c.fy as f32, c.cx as f32, c.cy as f32);
        let t = self.translation;
        let (sx, sy) = (0.5 * self.scale.0, 0.5 * self.scale.1);
        let n = zs.len();
        let rx = &self.rays[0][rays.clone()][..n];
        let ry = &self.rays[1][rays.clone()][..n];
        let rz = &self.rays[2][rays][..n];
        let (x0s, y0s) = (&mut out.x0[..n], &mut out.y0[..n]);
        let (nxs, nys, qzs) = (&mut out.nx[..n], &mut out.ny[..n], &mut out.z[..n]);
        for i in 0..n {
            let z = zs[i];
            let qz = z * rz[i] + t.z;
            let valid = z > 0.0 && z < f32::INFINITY && qz > 1e-4;
            let inv = 1.0 / qz;
            let (u, v) = (
                fx * (z * rx[i] + t.x) * inv + cx,
                fy * (z * ry[i] + t.y) * inv + cy,
            );
            // The depth pixel's square, half a pixel each way at depth z, seen at qz: the
            // colour pixels whose centres it covers (neighbours' squares tile, so a surface
            // has no gaps, and an edge does not grow into the background).
            let (hx, hy) = (sx * z * inv, sy * z * inv);
            let (x0, y0) = (ceil(u - hx), ceil(v - hy));
            x0s[i] = x0;
            y0s[i] = y0;
            nxs[i] = if valid { ceil(u + hx) - x0 } else { 0 };
            nys[i] = ceil(v + hy) - y0;
            qzs[i] = qz;
        }
    }

    /// `raw` (the colour sensor's image) in its ideal pinhole view: undistorted when the lens
    /// distorts, unchanged otherwise.
    pub fn color(&self, raw: image::RgbImage) -> image::RgbImage {
        let Some(map) = &self.color_map else {
            return raw;
        };
        let row = 3 * self.color.width as usize;
        let src = raw.as_raw();
        let mut out = vec![0u8; map.len() * 3];
        for (px, tap) in out.chunks_exact_mut(3).zip(map) {
            let (wx, wy) = (tap.wx as u32, tap.wy as u32);
            // The 2 × 2 neighbourhood as two rows of two RGB pixels.
            let i = 3 * tap.index as usize;
            let (top, bottom) = (&src[i..i + 6], &src[i + row..i + row + 6]);
            for ch in 0..3 {
                let t = top[ch] as u32 * (256 - wx) + top[ch + 3] as u32 * wx;
                let b = bottom[ch] as u32 * (256 - wx) + bottom[ch + 3] as u32 * wx;
                px[ch] = ((t * (256 - wy) + b * wy + (1 << 15)) >> 16) as u8;
            }
        }
        image::RgbImage::from_raw(self.color.width, self.color.height, out)
            .expect("the map has a tap per pixel of the colour view")
    }
}

/// Where one pixel of the ideal colour view samples the distorted colour image: the top left
/// of its 2 × 2 neighbourhood (row-major index) and the weights of the right column and the
/// bottom row in 1/256 (fixed point: a per-pixel float bilinear took 42 ms at 640 × 480).
#[derive(Clone, Copy, Debug)]
struct Tap {
    index: u32,
    wx: u16,
    wy: u16,
}

impl Tap {
    /// The tap of pixel-index coordinates `(x, y)` (integers at pixel centres) in a `w` × `h`
    /// image, outside it clamped to its edge.
    fn at(x: f64, y: f64, w: u32, h: u32) -> Tap {
        let axis = |x: f64, n: u32| -> (u32, u16) {
            let x0 = x.floor();
            if x0 < 0.0 {
                (0, 0)
            } else if x0 >= (n - 1) as f64 {
                (n - 2, 256)
            } else {
                (x0 as u32, ((x - x0) * 256.0).round() as u16)
            }
        };
        let ((x0, wx), (y0, wy)) = (axis(x, w), axis(y, h));
        Tap {
            index: y0 * w + x0,
            wx,
            wy,
        }
    }
}

/// One row's footprints in the colour view: each depth pixel covers the `nx` × `ny` colour
/// pixels from `(x0, y0)` at depth `z` (none when `nx` is 0: no depth).
struct Footprints {
    x0: Vec<i32>,
    y0: Vec<i32>,
    nx: Vec<i32>,
    ny: Vec<i32>,
    z: Vec<f32>,
}

impl Footprints {
    fn with_len(n: usize) -> Footprints {
        Footprints {
            x0: vec![0; n],
            y0: vec![0; n],
            nx: vec![0; n],
            ny: vec![0; n],
            z: vec![0.0; n],
        }
    }

    /// Writes the footprints into `zbuf` (`w` × `h`), the nearest surface winning.
    #[inline(never)]
    fn splat(&self, zbuf: &mut [f32], w: i32, h: i32) {
        let stride = w as usize;
        let all = self
            .x0
            .iter()
            .zip(&self.y0)
            .zip(&self.nx)
            .zip(&self.ny)
            .zip(&self.z);
        for ((((&x0, &y0), &nx), &ny), &qz) in all {
            if nx <= 0 || ny <= 0 {
                continue;
            }
            // The usual footprint (at most 2 × 2 colour pixels: a colour sensor up to twice
            // as fine as the depth sensor) inside the image: four writes without a branch, a
            // pixel written twice where the footprint is one pixel wide or high (the nearest
            // depth wins all the same). (Writing the pairs as pairs stalls the next
            // footprint's read of the same pixel: three times slower.)
            if nx <= 2 && ny <= 2 && x0 >= 0 && x0 < w - 1 && y0 >= 0 && y0 < h - 1 {
                let i = y0 as usize * stride + x0 as usize;
                // One pixel (most of a Kinect's, colour and depth alike in size): one write,
                // not four read-after-writes of the same pixel in a chain.
                if nx == 1 && ny == 1 {
                    let d = &mut zbuf[i];
                    *d = if qz < *d { qz } else { *d };
                    continue;
                }
                let (right, down) = ((nx - 1) as usize, (ny - 1) as usize * stride);
                for k in [i, i + right, i + down, i + down + right] {
                    let d = &mut zbuf[k];
                    *d = if qz < *d { qz } else { *d };
                }
            } else {
                for y in y0.max(0)..(y0 + ny).min(h) {
                    for x in x0.max(0)..(x0 + nx).min(w) {
                        let d = &mut zbuf[y as usize * stride + x as usize];
                        *d = d.min(qz);
                    }
                }
            }
        }
    }
}

/// The least integer not below `x`, for |x| < 16 000 (clamped there, twice the largest image;
/// NaN gives some value): `x` rounded to 1/256 by adding 1.5 · 2²³ (the float's mantissa then
/// holds it), the ceiling taken in integers. Branch-free, unlike `as i32`, which saturates and
/// so keeps the footprints' loop from running several pixels at a time.
#[inline]
fn ceil(x: f32) -> i32 {
    const MAGIC: f32 = 12_582_912.0;
    let fixed = (x.clamp(-16_000.0, 16_000.0) * 256.0 + MAGIC)
        .to_bits()
        .wrapping_sub(MAGIC.to_bits()) as i32;
    fixed.wrapping_add(255) >> 8
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn sensor(fx: f64, w: u32, h: u32) -> Sensor {
        Sensor {
            intrinsics: Intrinsics::new(
                fx,
                fx,
                (w as f64 - 1.0) / 2.0,
                (h as f64 - 1.0) / 2.0,
                w,
                h,
            ),
            distortion: Distortion::default(),
        }
    }

    /// A plane 0.8 m away with a box 0.6 m away in front of its middle, seen by a depth sensor
    /// 25 mm to the colour sensor's left: the registered depth is the depth the colour sensor
    /// would see — the box's and the plane's depths where they are, the plane's strip the box
    /// hides from the depth sensor a hole, nothing smeared across the box's edge.
    #[test]
    fn a_box_before_a_wall_registers_with_its_shadow_as_a_hole() {
        let (w, h) = (160, 120);
        let depth = sensor(150.0, w, h);
        let color = sensor(160.0, w, h);
        let baseline = 0.025;
        // The depth sensor at x = −25 mm in the colour frame.
        let color_from_depth = Isometry3::from_parts(
            Translation3::new(-baseline, 0.0, 0.0),
            UnitQuaternion::identity(),
        );
        // Ray-cast the scene from the depth sensor.
        let scene = |p0: Vector3<f64>, dir: Vector3<f64>| -> f64 {
            // The box: |x| < 0.05, |y| < 0.05 at z = 0.6 (colour frame); the wall at 0.8.
            let t_box = (0.6 - p0.z) / dir.z;
            let hit = p0 + dir * t_box;
            if hit.x.abs() < 0.05 && hit.y.abs() < 0.05 {
                return hit.z;
            }
            p0.z + dir.z * (0.8 - p0.z) / dir.z
        };
        let k = depth.intrinsics;
        let mut raw = DepthImage::new(w, h);
        let origin = Vector3::new(-baseline, 0.0, 0.0);
        for v in 0..h {
            for u in 0..w {
                let ray = k.ray(u as f64, v as f64);
                let z = scene(origin, ray);
                raw.data[(v * w + u) as usize] = (z - origin.z) as f32;
            }
        }
        let reg = Registration::new(depth, color, color_from_depth);
        let out = reg.depth(&raw);
        let c = color.intrinsics;
        let truth = |u: u32, v: u32| scene(Vector3::zeros(), c.ray(u as f64, v as f64));
        let (mut right, mut wrong, mut holes, mut edge, mut edge_wrong) = (0, 0, 0, 0, 0);
        for v in 2..h - 2 {
            for u in 2..w - 2 {
                let z = truth(u, v);
                // An edge pixel: the box's outline passes within a pixel of its centre (where
                // the depth sensor's own sampling decides which side it is on).
                let at_edge = (-1..=1)
                    .flat_map(|du| (-1..=1).map(move |dv| (du, dv)))
                    .any(|(du, dv)| truth((u as i32 + du) as u32, (v as i32 + dv) as u32) != z);
                let ok = match out.get(u, v) {
                    None => {
                        holes += 1;
                        true
                    }
                    Some(d) => (d as f64 - z).abs() < 0.005,
                };
                match (at_edge, ok) {
                    (true, ok) => {
                        edge += 1;
                        edge_wrong += usize::from(!ok);
                    }
                    (false, true) => right += 1,
                    (false, false) => wrong += 1,
                }
            }
        }
        // Off the edges nothing is wrong; on them, about a quarter (half a depth pixel's
        // uncertainty of where the outline is, one side of it).
        assert_eq!(wrong, 0, "{right} right, {holes} holes");
        assert!(
            edge_wrong * 2 < edge,
            "{edge_wrong} of {edge} edge pixels wrong"
        );
        // The shadow: the wall just right of the box, hidden from the depth sensor on its
        // left, about baseline · f · (1/0.6 − 1/0.8) ≈ 1.7 pixels wide per row of the box.
        assert!(holes > 20 && holes < 3 * 27, "{holes} holes");
    }

    /// A D435's depth (fx 385) in its colour view (fx 616): a depth pixel covers 1.6 colour
    /// pixels, so an outline may be 0.8 off; depth as fine as the colour, half a pixel.
    #[test]
    fn the_outline_slack_is_half_a_depth_pixels_footprint() {
        let reg = Registration::new(
            sensor(385.0, 64, 48),
            sensor(616.0, 64, 48),
            Isometry3::identity(),
        );
        assert!((reg.edge_px() - 0.8).abs() < 1e-6, "{}", reg.edge_px());
        let fine = Registration::new(
            sensor(800.0, 64, 48),
            sensor(616.0, 64, 48),
            Isometry3::identity(),
        );
        assert_eq!(fine.edge_px(), 0.5);
    }

    #[test]
    fn ceil_rounds_up_to_the_next_integer() {
        for (x, c) in [
            (-2.5, -2),
            (-1.0, -1),
            (-0.001, 0),
            (0.0, 0),
            (0.3, 1),
            (1.0, 1),
            (639.2, 640),
            (8191.9, 8192),
            (1e9, 16_000),
        ] {
            assert_eq!(ceil(x), c, "ceil({x})");
        }
    }

    /// A distorting colour lens: the colour image is undistorted with the same map the depth
    /// is registered through, so a point lands on the same pixel in both.
    #[test]
    fn a_distorted_colour_image_is_undistorted_into_the_pinhole_view() {
        let (w, h) = (64, 48);
        let mut color = sensor(60.0, w, h);
        color.distortion = Distortion::from_slice(&[-0.2, 0.05, 0.0, 0.0]).unwrap();
        let reg = Registration::new(sensor(60.0, w, h), color, Isometry3::identity());
        // A bright dot at the ideal pixel (50, 10), drawn where the lens puts it.
        let (ud, vd) = color.distorted_pixel(50.0, 10.0);
        let mut raw = image::RgbImage::new(w, h);
        raw.put_pixel(
            ud.round() as u32,
            vd.round() as u32,
            image::Rgb([255, 255, 255]),
        );
        let out = reg.color(raw);
        let brightest = out
            .enumerate_pixels()
            .max_by_key(|(_, _, p)| p.0[0])
            .map(|(x, y, _)| (x, y))
            .unwrap();
        let (dx, dy) = (brightest.0 as f64 - 50.0, brightest.1 as f64 - 10.0);
        assert!(dx.abs() <= 1.0 && dy.abs() <= 1.0, "{brightest:?}");
        // An ideal lens leaves the image as it is.
        let plain = Registration::new(
            sensor(60.0, w, h),
            sensor(60.0, w, h),
            Isometry3::identity(),
        );
        let img = image::RgbImage::from_pixel(w, h, image::Rgb([1, 2, 3]));
        assert_eq!(plain.color(img.clone()), img);
    }
}
