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
    /// into the colour sensor's axes (so a point is `z · ray + translation` there).
    rays: Vec<[f32; 3]>,
    depth_size: (u32, u32),
    /// Colour pixels per depth pixel at equal depth (the footprint's scale), x and y.
    scale: (f32, f32),
    /// For each pixel of the ideal colour view, where the distorted colour image has it
    /// (`None` for an ideal colour lens).
    color_map: Option<Vec<[f32; 2]>>,
}

impl Registration {
    /// Prepares the registration of `depth` into `color` given the depth sensor's pose in the
    /// colour sensor's frame (`color_from_depth`: a point in depth coordinates to colour
    /// coordinates, metres).
    pub fn new(depth: Sensor, color: Sensor, color_from_depth: Isometry3<f64>) -> Registration {
        let k = depth.intrinsics;
        let rotation: Matrix3<f64> = color_from_depth.rotation.to_rotation_matrix().into_inner();
        let mut rays = Vec::with_capacity(k.pixel_count());
        for v in 0..k.height {
            for u in 0..k.width {
                let (x, y) = depth.ray_of(u as f64, v as f64);
                let r = rotation * Vector3::new(x, y, 1.0);
                rays.push([r.x as f32, r.y as f32, r.z as f32]);
            }
        }
        let c = color.intrinsics;
        let color_map = (!color.distortion.is_none()).then(|| {
            let mut map = Vec::with_capacity(c.pixel_count());
            for v in 0..c.height {
                for u in 0..c.width {
                    let (ud, vd) = color.distorted_pixel(u as f64, v as f64);
                    map.push([ud as f32, vd as f32]);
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
        let (fx, fy, cx, cy) = (c.fx as f32, c.fy as f32, c.cx as f32, c.cy as f32);
        let mut out = DepthImage::new(c.width, c.height);
        let t = &self.translation;
        let (sx, sy) = (0.5 * self.scale.0, 0.5 * self.scale.1);
        let stride = c.width as usize;
        for (z, ray) in raw.data.iter().zip(&self.rays) {
            let z = *z;
            if !(z > 0.0 && z.is_finite()) {
                continue;
            }
            let qz = z * ray[2] + t.z;
            if qz <= 1e-4 {
                continue;
            }
            let inv = 1.0 / qz;
            let (qx, qy) = (z * ray[0] + t.x, z * ray[1] + t.y);
            let (u, v) = (fx * qx * inv + cx, fy * qy * inv + cy);
            // The depth pixel's square, half a pixel each way at depth z, seen at qz: the
            // colour pixels whose centres it covers (neighbours' squares tile, so a surface
            // has no gaps, and an edge does not grow into the background).
            let (hx, hy) = (sx * z * inv, sy * z * inv);
            let x0 = ceil(u - hx).max(0);
            let x1 = (ceil(u + hx) - 1).min(w - 1);
            let y0 = ceil(v - hy).max(0);
            let y1 = (ceil(v + hy) - 1).min(h - 1);
            for y in y0..y1 + 1 {
                let row = &mut out.data[y as usize * stride..][..stride];
                for x in x0..x1 + 1 {
                    let d = &mut row[x as usize];
                    if *d == 0.0 || qz < *d {
                        *d = qz;
                    }
                }
            }
        }
        out
    }

    /// `raw` (the colour sensor's image) in its ideal pinhole view: undistorted when the lens
    /// distorts, unchanged otherwise.
    pub fn color(&self, raw: image::RgbImage) -> image::RgbImage {
        let Some(map) = &self.color_map else {
            return raw;
        };
        let c = &self.color;
        let mut out = image::RgbImage::new(c.width, c.height);
        for (px, src) in out.pixels_mut().zip(map) {
            // `bilinear` takes continuous coordinates (pixel centres at +½).
            let s = crate::imaging::bilinear(
                &raw,
                src[0] as f64 + 0.5,
                src[1] as f64 + 0.5,
                crate::imaging::Edge::Clamp,
            );
            *px = image::Rgb(s.map(|v| v.round().clamp(0.0, 255.0) as u8));
        }
        out
    }
}

/// `x.ceil() as i32` without the libm call the baseline x86-64 target makes of `ceil`
/// (a quarter of the registration's time); saturating like `as` for huge values.
#[inline]
fn ceil(x: f32) -> i32 {
    let t = x as i32;
    t + i32::from((t as f32) < x)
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
