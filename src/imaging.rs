//! Image types shared by every stage: metric depth images and binary masks, with PNG I/O.
//!
//! Colour images are `image::RgbImage` (8-bit sRGB). Depth is `f32` metres along the optical
//! axis with `0.0` meaning "no measurement"; it arrives as `u16` with a scale (Z16, BOP) and is
//! converted once, at the edge, by [`DepthImage::from_u16`].

use std::path::Path;

use image::{ImageBuffer, Luma};
use thiserror::Error;

/// Errors reading or writing images.
#[derive(Debug, Error)]
pub enum ImageError {
    /// The file could not be read or decoded.
    #[error("image {path}: {reason}")]
    Read {
        /// The file.
        path: String,
        /// What went wrong.
        reason: String,
    },
    /// The file could not be encoded or written.
    #[error("image {path}: cannot write: {reason}")]
    Write {
        /// The file.
        path: String,
        /// What went wrong.
        reason: String,
    },
}

/// A depth image in metres; `0.0` (or any non-finite value) means invalid.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Row-major depths, metres.
    pub data: Vec<f32>,
}

impl DepthImage {
    /// An all-invalid depth image.
    pub fn new(width: u32, height: u32) -> Self {
        DepthImage {
            width,
            height,
            data: vec![0.0; width as usize * height as usize],
        }
    }

    /// From raw `u16` samples and the metres per unit (0.001 for millimetre Z16).
    pub fn from_u16(width: u32, height: u32, raw: &[u16], metres_per_unit: f64) -> Self {
        DepthImage {
            width,
            height,
            data: raw
                .iter()
                .map(|&d| (d as f64 * metres_per_unit) as f32)
                .collect(),
        }
    }

    /// To `u16` samples with the given metres per unit; invalid and out-of-range depths become 0.
    pub fn to_u16(&self, metres_per_unit: f64) -> Vec<u16> {
        self.data
            .iter()
            .map(|&z| {
                let units = (z as f64 / metres_per_unit).round();
                if z.is_finite() && z > 0.0 && units >= 1.0 && units <= u16::MAX as f64 {
                    units as u16
                } else {
                    0
                }
            })
            .collect()
    }

    /// Depth at pixel `(x, y)`, `None` where invalid or outside.
    pub fn get(&self, x: u32, y: u32) -> Option<f32> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let z = self.data[(y * self.width + x) as usize];
        (z.is_finite() && z > 0.0).then_some(z)
    }

    /// Median valid depth in the (2r + 1)² pixels around `(x, y)`, metres; `None` if none
    /// is valid.
    pub fn median_around(&self, x: f64, y: f64, r: i64) -> Option<f64> {
        let (cx, cy) = (x.round() as i64, y.round() as i64);
        let zs: Vec<f32> = (-r..=r)
            .flat_map(|dy| (-r..=r).map(move |dx| (cx + dx, cy + dy)))
            .filter(|&(px, py)| px >= 0 && py >= 0)
            .filter_map(|(px, py)| self.get(px as u32, py as u32))
            .collect();
        (!zs.is_empty()).then(|| median(zs))
    }

    /// The depth's pixel-to-pixel noise in the square of half-side `radius` about `center`,
    /// metres: 1.4826 × the median |difference| of horizontally adjacent valid pixels, over
    /// √2 (σ of independent noise per pixel). Surfaces change little from one pixel to the
    /// next and edges are few, so neither the parts standing on a table nor their outlines
    /// count, as they do in a plane's residuals. Noise correlated between neighbours (a
    /// stereo matcher's) reads smaller than it is; a quantised depth's flat steps read 0.
    /// `None` with fewer than 16 pairs.
    pub fn pixel_noise(&self, center: (f64, f64), radius: f64) -> Option<f64> {
        let (w, h) = (self.width as i64, self.height as i64);
        let (x0, x1) = ((center.0 - radius) as i64, (center.0 + radius) as i64);
        let (y0, y1) = ((center.1 - radius) as i64, (center.1 + radius) as i64);
        let mut diffs = Vec::new();
        for y in y0.max(0)..=y1.min(h - 1) {
            for x in x0.max(0)..x1.min(w - 1) {
                let (a, b) = (
                    self.get(x as u32, y as u32),
                    self.get(x as u32 + 1, y as u32),
                );
                if let (Some(a), Some(b)) = (a, b) {
                    diffs.push((a - b).abs());
                }
            }
        }
        (diffs.len() >= 16).then(|| 1.4826 * median(diffs) / std::f64::consts::SQRT_2)
    }

    /// Reads a 16-bit (or 8-bit) grey PNG with the given metres per unit.
    pub fn read_png(path: &Path, metres_per_unit: f64) -> Result<Self, ImageError> {
        let img = open(path)?;
        let raw = img.to_luma16();
        Ok(DepthImage::from_u16(
            raw.width(),
            raw.height(),
            raw.as_raw(),
            metres_per_unit,
        ))
    }

    /// Writes a 16-bit grey PNG with the given metres per unit.
    pub fn write_png(&self, path: &Path, metres_per_unit: f64) -> Result<(), ImageError> {
        let buf: ImageBuffer<Luma<u16>, Vec<u16>> =
            ImageBuffer::from_raw(self.width, self.height, self.to_u16(metres_per_unit))
                .expect("buffer size matches the image size");
        save(path, |p| buf.save(p))
    }
}

/// A binary mask.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Mask {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Row-major, `true` inside.
    pub data: Vec<bool>,
}

impl Mask {
    /// An empty mask.
    pub fn new(width: u32, height: u32) -> Self {
        Mask {
            width,
            height,
            data: vec![false; width as usize * height as usize],
        }
    }

    /// Number of pixels inside.
    pub fn count(&self) -> usize {
        self.data.iter().filter(|&&b| b).count()
    }

    /// Intersection over union with `other`, a mask of the same size (1 when both are
    /// empty).
    pub fn iou(&self, other: &Mask) -> f64 {
        let (mut inter, mut union) = (0usize, 0usize);
        for (x, y) in self.data.iter().zip(&other.data) {
            inter += (*x && *y) as usize;
            union += (*x || *y) as usize;
        }
        if union == 0 {
            1.0
        } else {
            inter as f64 / union as f64
        }
    }

    /// Whether pixel `(x, y)` is inside (false outside the image).
    pub fn get(&self, x: u32, y: u32) -> bool {
        x < self.width && y < self.height && self.data[(y * self.width + x) as usize]
    }

    /// 3×3 erosion (the image border erodes too), only over the mask's box.
    pub fn eroded(&self) -> Mask {
        let mut out = Mask::new(self.width, self.height);
        let Some(b) = self.bbox() else { return out };
        let w = self.width as i64;
        let (x0, y0) = ((b[0] as i64).max(1), (b[1] as i64).max(1));
        let x1 = (b[0] as i64 + b[2] as i64 - 1).min(self.width as i64 - 2);
        let y1 = (b[1] as i64 + b[3] as i64 - 1).min(self.height as i64 - 2);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let all = (-1..=1)
                    .all(|dy| (-1..=1).all(|dx| self.data[((y + dy) * w + x + dx) as usize]));
                out.data[(y * w + x) as usize] = all;
            }
        }
        out
    }

    /// Tight bounding box `(x_min, y_min, width, height)` as BOP's `bbox_*`; `None` if empty.
    pub fn bbox(&self) -> Option<[u32; 4]> {
        let w = self.width as usize;
        if w == 0 {
            return None;
        }
        let (mut x0, mut x1) = (usize::MAX, 0);
        let mut rows = None;
        for (y, row) in self.data.chunks_exact(w).enumerate() {
            // Whole 64-pixel runs first (this fold vectorises): most rows are empty.
            if !row.chunks(64).any(|c| c.iter().fold(false, |a, &b| a | b)) {
                continue;
            }
            let first = row.iter().position(|&b| b).unwrap_or(0);
            let last = row.iter().rposition(|&b| b).unwrap_or(0);
            x0 = x0.min(first);
            x1 = x1.max(last);
            rows = Some((rows.map_or(y, |(y0, _)| y0), y));
        }
        let (y0, y1) = rows?;
        Some([
            x0 as u32,
            y0 as u32,
            (x1 - x0 + 1) as u32,
            (y1 - y0 + 1) as u32,
        ])
    }

    /// Chamfer 3-4 distance of every pixel to the nearest pixel outside the mask (the image
    /// border counts as outside): 3 per step along an axis, 4 per diagonal step, 0 outside.
    pub fn chamfer_distance(&self) -> Vec<u32> {
        let (w, h) = (self.width as usize, self.height as usize);
        let big = u32::MAX / 2;
        let mut d: Vec<u32> = self.data.iter().map(|&b| if b { big } else { 0 }).collect();
        let get = |d: &Vec<u32>, x: isize, y: isize| {
            if x < 0 || y < 0 || x >= w as isize || y >= h as isize {
                0
            } else {
                d[y as usize * w + x as usize]
            }
        };
        for y in 0..h as isize {
            for x in 0..w as isize {
                let i = y as usize * w + x as usize;
                if d[i] == 0 {
                    continue;
                }
                let v = (get(&d, x - 1, y) + 3)
                    .min(get(&d, x, y - 1) + 3)
                    .min(get(&d, x - 1, y - 1) + 4)
                    .min(get(&d, x + 1, y - 1) + 4);
                d[i] = d[i].min(v);
            }
        }
        for y in (0..h as isize).rev() {
            for x in (0..w as isize).rev() {
                let i = y as usize * w + x as usize;
                if d[i] == 0 {
                    continue;
                }
                let v = (get(&d, x + 1, y) + 3)
                    .min(get(&d, x, y + 1) + 3)
                    .min(get(&d, x + 1, y + 1) + 4)
                    .min(get(&d, x - 1, y + 1) + 4);
                d[i] = d[i].min(v);
            }
        }
        d
    }

    /// The pixel farthest from the mask's border ([`Mask::chamfer_distance`]), the "most
    /// interior point" where an operator would click; `None` for an empty mask.
    pub fn most_interior_point(&self) -> Option<(u32, u32)> {
        let w = self.width as usize;
        let d = self.chamfer_distance();
        let best = *d.iter().max()?;
        if best == 0 {
            return None;
        }
        // Ties (a ridge of equally deep pixels): the one nearest their mean.
        let ties: Vec<(f64, f64)> = (0..d.len())
            .filter(|&i| d[i] == best)
            .map(|i| ((i % w) as f64, (i / w) as f64))
            .collect();
        let (mx, my) = ties.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
        let (mx, my) = (mx / ties.len() as f64, my / ties.len() as f64);
        let dist = |p: &(f64, f64)| (p.0 - mx).powi(2) + (p.1 - my).powi(2);
        let p = ties.iter().min_by(|a, b| dist(a).total_cmp(&dist(b)))?;
        Some((p.0 as u32, p.1 as u32))
    }

    /// Reads an 8-bit PNG; any non-zero value is inside.
    pub fn read_png(path: &Path) -> Result<Self, ImageError> {
        let img = open(path)?.to_luma8();
        Ok(Mask {
            width: img.width(),
            height: img.height(),
            data: img.as_raw().iter().map(|&v| v > 0).collect(),
        })
    }

    /// Writes an 8-bit PNG with 255 inside and 0 outside (BOP's mask convention).
    pub fn write_png(&self, path: &Path) -> Result<(), ImageError> {
        let raw = self.data.iter().map(|&b| if b { 255 } else { 0 }).collect();
        let buf: ImageBuffer<Luma<u8>, Vec<u8>> =
            ImageBuffer::from_raw(self.width, self.height, raw).expect("size matches");
        save(path, |p| buf.save(p))
    }
}

/// A level of a crop pyramid: the box of a source image from `(x0, y0)` taken every `step`
/// pixels. View pixel `(i, j)` is source pixel `(x0 + i·step + step/2, y0 + j·step + step/2)`
/// (a sample, never a mix: depth stays a measurement) and stands for the source's
/// `step × step` block from `(x0 + i·step, y0 + j·step)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Decimation {
    /// Left edge of the box, source pixels.
    pub x0: u32,
    /// Top edge of the box, source pixels.
    pub y0: u32,
    /// Source pixels per view pixel, along each axis.
    pub step: u32,
    /// View width, pixels.
    pub width: u32,
    /// View height, pixels.
    pub height: u32,
}

impl Decimation {
    /// The box `[x0, x1) × [y0, y1)` every `step` pixels (whole blocks only; `step` ≥ 1).
    pub fn new(x0: u32, y0: u32, x1: u32, y1: u32, step: u32) -> Decimation {
        let step = step.max(1);
        Decimation {
            x0,
            y0,
            step,
            width: x1.saturating_sub(x0) / step,
            height: y1.saturating_sub(y0) / step,
        }
    }

    /// The source pixel that view pixel `(i, j)` samples.
    pub fn source(&self, i: u32, j: u32) -> (u32, u32) {
        let o = self.step / 2;
        (self.x0 + i * self.step + o, self.y0 + j * self.step + o)
    }

    /// The view of `data`: row-major, `source_width` pixels of `channels` values each.
    pub fn sample<T: Copy>(&self, data: &[T], source_width: u32, channels: usize) -> Vec<T> {
        let mut out = Vec::with_capacity(self.width as usize * self.height as usize * channels);
        for j in 0..self.height {
            let (x, y) = self.source(0, j);
            let first = y as usize * source_width as usize + x as usize;
            let row = data[first * channels..].chunks_exact(channels);
            for px in row.step_by(self.step as usize).take(self.width as usize) {
                out.extend_from_slice(px);
            }
        }
        out
    }
}

impl Mask {
    /// The mask seen through `view` (its sampled pixels).
    pub fn decimated(&self, view: &Decimation) -> Mask {
        Mask {
            width: view.width,
            height: view.height,
            data: view.sample(&self.data, self.width, 1),
        }
    }

    /// This mask of `view`'s pixels back in its `width × height` source: a pixel inside makes
    /// its whole block inside.
    pub fn undecimated(&self, view: &Decimation, width: u32, height: u32) -> Mask {
        let mut out = Mask::new(width, height);
        let s = view.step as usize;
        for (j, row) in self
            .data
            .chunks_exact(self.width.max(1) as usize)
            .enumerate()
        {
            let y = view.y0 as usize + j * s;
            for (i, _) in row.iter().enumerate().filter(|(_, b)| **b) {
                let x = view.x0 as usize + i * s;
                for yy in y..y + s {
                    out.data[yy * width as usize + x..][..s].fill(true);
                }
            }
        }
        out
    }
}

/// Opens any image the `image` crate decodes (PNG, JPEG), naming the file on failure.
pub fn open(path: &Path) -> Result<image::DynamicImage, ImageError> {
    image::ImageReader::open(path)
        .map_err(|e| ImageError::Read {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?
        .with_guessed_format()
        .map_err(|e| ImageError::Read {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?
        .decode()
        .map_err(|e| ImageError::Read {
            path: path.display().to_string(),
            reason: e.to_string(),
        })
}

/// Reads an RGB image (PNG or JPEG).
pub fn read_rgb(path: &Path) -> Result<image::RgbImage, ImageError> {
    Ok(open(path)?.to_rgb8())
}

/// Writes an RGB PNG.
pub fn write_rgb(img: &image::RgbImage, path: &Path) -> Result<(), ImageError> {
    save(path, |p| img.save(p))
}

/// Median of non-empty depths (the upper one of an even count).
pub fn median(mut zs: Vec<f32>) -> f64 {
    let mid = zs.len() / 2;
    *zs.select_nth_unstable_by(mid, f32::total_cmp).1 as f64
}

/// How [`bilinear`] reads outside the image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Edge {
    /// The nearest edge pixel.
    Clamp,
    /// The image tiles (textures).
    Wrap,
}

/// Bilinear sample of `img` at continuous pixel coordinates (pixel centres at +½), 0..255 per
/// channel.
pub fn bilinear(img: &image::RgbImage, x: f64, y: f64, edge: Edge) -> [f32; 3] {
    let (w, h) = (img.width() as i64, img.height() as i64);
    let (x, y) = (x - 0.5, y - 0.5);
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
    let (x0, y0) = (x0 as i64, y0 as i64);
    let px = |xi: i64, yi: i64| {
        let (xi, yi) = match edge {
            Edge::Clamp => (xi.clamp(0, w - 1), yi.clamp(0, h - 1)),
            Edge::Wrap => (xi.rem_euclid(w), yi.rem_euclid(h)),
        };
        img.get_pixel(xi as u32, yi as u32).0.map(f32::from)
    };
    let (a, b, c, d) = (
        px(x0, y0),
        px(x0 + 1, y0),
        px(x0, y0 + 1),
        px(x0 + 1, y0 + 1),
    );
    std::array::from_fn(|ch| {
        let top = a[ch] + (b[ch] - a[ch]) * fx;
        let bottom = c[ch] + (d[ch] - c[ch]) * fx;
        top + (bottom - top) * fy
    })
}

/// A square window of an image — centre `(cx, cy)` in continuous pixel coordinates, `side`
/// pixels — shown at `size` × `size`. [`SquareView::cut`] resamples it; the maps convert
/// pixel-index coordinates (integers at pixel centres) both ways.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SquareView {
    /// Centre, continuous source coordinates.
    pub cx: f64,
    /// Centre, continuous source coordinates.
    pub cy: f64,
    /// Side in source pixels.
    pub side: f64,
    /// Side in view pixels.
    pub size: u32,
}

impl SquareView {
    /// Source pixels per view pixel.
    pub fn scale(&self) -> f64 {
        self.side / self.size as f64
    }

    /// A view pixel (pixel-index coordinates) in the source's.
    pub fn to_source(&self, (u, v): (f64, f64)) -> (f64, f64) {
        let k = self.scale();
        (
            self.cx - self.side / 2.0 + (u + 0.5) * k - 0.5,
            self.cy - self.side / 2.0 + (v + 0.5) * k - 0.5,
        )
    }

    /// A source pixel (pixel-index coordinates) in the view's.
    pub fn to_view(&self, (x, y): (f64, f64)) -> (f64, f64) {
        let k = self.scale();
        (
            (x + 0.5 - (self.cx - self.side / 2.0)) / k - 0.5,
            (y + 0.5 - (self.cy - self.side / 2.0)) / k - 0.5,
        )
    }

    /// The window of `img`, resampled bilinearly, edges clamped.
    pub fn cut(&self, img: &image::RgbImage) -> image::RgbImage {
        image::RgbImage::from_fn(self.size, self.size, |u, v| {
            let (x, y) = self.to_source((u as f64, v as f64));
            image::Rgb(bilinear(img, x + 0.5, y + 0.5, Edge::Clamp).map(|c| c.round() as u8))
        })
    }
}

fn save(
    path: &Path,
    f: impl FnOnce(&Path) -> Result<(), image::ImageError>,
) -> Result<(), ImageError> {
    f(path).map_err(|e| ImageError::Write {
        path: path.display().to_string(),
        reason: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn square_view_magnifies_about_its_centre_and_maps_back() {
        let mut img = image::RgbImage::from_pixel(64, 48, image::Rgb([200, 200, 200]));
        img.put_pixel(30, 20, image::Rgb([0, 0, 0]));
        // A 16-pixel window around (31.5, 21.5) shown at 64 × 64: 4× magnification.
        let view = SquareView {
            cx: 31.5,
            cy: 21.5,
            side: 16.0,
            size: 64,
        };
        let v = view.cut(&img);
        let darkest = v
            .enumerate_pixels()
            .min_by_key(|p| p.2.0[0])
            .map(|p| (p.0, p.1))
            .unwrap();
        // Pixel (30, 20) is 1 px left and up of the window's centre, 4 view pixels.
        let (x, y) = view.to_source((darkest.0 as f64, darkest.1 as f64));
        assert!(
            (x - 30.0).abs() <= 0.5 && (y - 20.0).abs() <= 0.5,
            "({x}, {y})"
        );
        let back = view.to_view((x, y));
        assert!(
            (back.0 - darkest.0 as f64).abs() < 1e-9 && (back.1 - darkest.1 as f64).abs() < 1e-9
        );
        // The same size and centre: the image itself.
        let same = SquareView {
            cx: 32.0,
            cy: 24.0,
            side: 64.0,
            size: 64,
        }
        .cut(&img);
        assert_eq!(same.get_pixel(30, 20 + 8).0, [0, 0, 0]);
        assert_eq!(same.get_pixel(5, 5 + 8).0, [200, 200, 200]);
        // Outside the image: the edge pixels, clamped.
        let off = SquareView {
            cx: -100.0,
            cy: -100.0,
            side: 10.0,
            size: 4,
        }
        .cut(&img);
        assert_eq!(off.get_pixel(0, 0).0, [200, 200, 200]);
    }

    #[test]
    fn depth_u16_round_trip_and_invalids() {
        let d = DepthImage {
            width: 4,
            height: 1,
            data: vec![0.5, 0.0, f32::NAN, 100.0],
        };
        let raw = d.to_u16(0.0001);
        assert_eq!(raw, vec![5000, 0, 0, 0]);
        let back = DepthImage::from_u16(4, 1, &raw, 0.0001);
        assert!((back.data[0] - 0.5).abs() < 1e-6);
        assert_eq!(back.get(1, 0), None);
    }

    #[test]
    fn most_interior_point_of_a_rectangle_is_its_centre() {
        let mut m = Mask::new(20, 12);
        for y in 2..9 {
            for x in 3..16 {
                m.data[y * 20 + x] = true;
            }
        }
        let (x, y) = m.most_interior_point().unwrap();
        assert!((8..=10).contains(&x) && y == 5, "{x},{y}");
        assert_eq!(Mask::new(4, 4).most_interior_point(), None);
    }

    #[test]
    fn erosion_peels_one_pixel() {
        let mut m = Mask::new(6, 5);
        for y in 0..4 {
            for x in 1..6 {
                m.data[y * 6 + x] = true;
            }
        }
        let e = m.eroded();
        // Rows 1..=2 and columns 2..=4 keep all 8 neighbours inside; the border erodes.
        assert_eq!(e.count(), 6);
        assert!(e.get(2, 1) && e.get(4, 2) && !e.get(5, 1) && !e.get(2, 0));
    }

    #[test]
    fn mask_bbox() {
        let mut m = Mask::new(10, 8);
        m.data[3 * 10 + 2] = true;
        m.data[5 * 10 + 6] = true;
        assert_eq!(m.bbox(), Some([2, 3, 5, 3]));
        assert_eq!(Mask::new(3, 3).bbox(), None);
    }

    #[test]
    fn a_decimated_mask_samples_block_centres_and_lifts_back_to_whole_blocks() {
        // A 3-step view of the box [2, 14) × [1, 10) of a 16 × 12 mask: 4 × 3 pixels.
        let view = Decimation::new(2, 1, 14, 10, 3);
        assert_eq!((view.width, view.height), (4, 3));
        assert_eq!(view.source(0, 0), (3, 2));
        assert_eq!(view.source(3, 2), (12, 8));
        let mut m = Mask::new(16, 12);
        m.data[2 * 16 + 3] = true; // view (0, 0)
        m.data[5 * 16 + 9] = true; // view (2, 1)
        m.data[5 * 16 + 10] = true; // not a sampled pixel
        let v = m.decimated(&view);
        assert_eq!(v.count(), 2);
        assert!(v.get(0, 0) && v.get(2, 1));
        let up = v.undecimated(&view, 16, 12);
        assert_eq!(up.count(), 18);
        assert_eq!(up.bbox(), Some([2, 1, 9, 6]));
        assert!(up.get(2, 1) && up.get(4, 3) && up.get(8, 4) && up.get(10, 6));
        assert!(!up.get(5, 1) && !up.get(11, 6));
        // What the view sees of the lifted mask is the view's mask again.
        assert_eq!(up.decimated(&view), v);
    }
}
