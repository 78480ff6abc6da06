//! Decoding V4L2 buffers into images: YUYV (BT.601, limited range), MJPG (with `image`, after
//! checking the JPEG header's size against the stream), RGB3, and Z16 depth (little-endian
//! u16 times the depth scale; 0 = no depth). Every buffer's length is checked against its
//! format before a pixel is read.

use crate::imaging::DepthImage;

/// Largest image side a stream may have, pixels.
pub const MAX_SIDE: u32 = 8192;

/// A stream's negotiated format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StreamFormat {
    /// FourCC, e.g. `*b"YUYV"`, `*b"Z16 "`.
    pub fourcc: [u8; 4],
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Bytes per row (0: packed).
    pub stride: u32,
}

impl StreamFormat {
    pub(super) fn name(&self) -> String {
        String::from_utf8_lossy(&self.fourcc).trim_end().to_string()
    }

    /// Whether the size is one a camera can have: 1 to [`MAX_SIDE`] pixels a side.
    pub(super) fn check_size(&self) -> Result<(), String> {
        if self.width == 0 || self.height == 0 || self.width > MAX_SIDE || self.height > MAX_SIDE {
            return Err(format!(
                "{} stream of {}×{} pixels: each side must be 1 to {MAX_SIDE}",
                self.name(),
                self.width,
                self.height
            ));
        }
        Ok(())
    }

    /// The row pitch in bytes for `bpp` bytes per pixel, after checking the size is one a
    /// camera can have (a driver's or a corrupt buffer's nonsense is an error, not an
    /// overflow). Buffers are at most [`MAX_SIDE`] pixels a side.
    pub(super) fn check_len(&self, buf: &[u8], bpp: u32) -> Result<usize, String> {
        self.check_size()?;
        let packed = self.width as usize * bpp as usize;
        let row = (self.stride as usize).max(packed);
        let need = row * (self.height as usize - 1) + packed;
        if buf.len() < need {
            return Err(format!(
                "{} buffer of {} bytes, {}×{} needs {need}",
                self.name(),
                buf.len(),
                self.width,
                self.height
            ));
        }
        Ok(row)
    }
}

fn clamp_u8(v: i32) -> u8 {
    v.clamp(0, 255) as u8
}

/// YUYV 4:2:2 → RGB (BT.601, limited range).
fn yuyv_to_rgb(fmt: &StreamFormat, buf: &[u8]) -> Result<image::RgbImage, String> {
    if !fmt.width.is_multiple_of(2) {
        return Err(format!("YUYV width {} is odd", fmt.width));
    }
    let row = fmt.check_len(buf, 2)?;
    let mut out = image::RgbImage::new(fmt.width, fmt.height);
    for y in 0..fmt.height as usize {
        let line = &buf[y * row..y * row + 2 * fmt.width as usize];
        for (pair, px) in line.chunks_exact(4).enumerate() {
            let (y0, u, y1, v) = (
                px[0] as i32,
                px[1] as i32 - 128,
                px[2] as i32,
                px[3] as i32 - 128,
            );
            for (k, luma) in [y0, y1].into_iter().enumerate() {
                let c = 298 * (luma - 16);
                let rgb = [
                    clamp_u8((c + 409 * v + 128) >> 8),
                    clamp_u8((c - 100 * u - 208 * v + 128) >> 8),
                    clamp_u8((c + 516 * u + 128) >> 8),
                ];
                out.put_pixel((2 * pair + k) as u32, y as u32, image::Rgb(rgb));
            }
        }
    }
    Ok(out)
}

/// Decodes a colour buffer in the stream's format.
pub fn decode_color(fmt: &StreamFormat, buf: &[u8]) -> Result<image::RgbImage, String> {
    match &fmt.fourcc {
        b"YUYV" => yuyv_to_rgb(fmt, buf),
        b"RGB3" => {
            let row = fmt.check_len(buf, 3)?;
            let mut data = Vec::with_capacity(fmt.width as usize * fmt.height as usize * 3);
            for y in 0..fmt.height as usize {
                data.extend_from_slice(&buf[y * row..y * row + 3 * fmt.width as usize]);
            }
            Ok(image::RgbImage::from_raw(fmt.width, fmt.height, data).expect("size matches"))
        }
        b"MJPG" => {
            // The header's size is checked before anything is decoded: a corrupt frame that
            // declares a huge image would otherwise keep the capture thread decoding it for
            // seconds (found by fuzz/'s v4l2 target: 12 s on an 841-byte frame).
            fmt.check_size()?;
            let jpeg = || {
                image::ImageReader::with_format(std::io::Cursor::new(buf), image::ImageFormat::Jpeg)
            };
            let (w, h) = jpeg()
                .into_dimensions()
                .map_err(|e| format!("MJPG frame: {e}"))?;
            if (w, h) != (fmt.width, fmt.height) {
                return Err(format!(
                    "MJPG frame is {w}×{h}, the stream {}×{}",
                    fmt.width, fmt.height
                ));
            }
            Ok(jpeg()
                .decode()
                .map_err(|e| format!("MJPG frame: {e}"))?
                .to_rgb8())
        }
        _ => Err(format!(
            "colour format {} is not YUYV, MJPG or RGB3",
            fmt.name()
        )),
    }
}

/// Decodes a Z16 buffer (little-endian u16 × `scale_m`; 0 = no depth).
pub fn decode_z16(fmt: &StreamFormat, buf: &[u8], scale_m: f64) -> Result<DepthImage, String> {
    if &fmt.fourcc != b"Z16 " {
        return Err(format!("depth format {} is not Z16", fmt.name()));
    }
    let row = fmt.check_len(buf, 2)?;
    let mut raw = Vec::with_capacity(fmt.width as usize * fmt.height as usize);
    for y in 0..fmt.height as usize {
        let line = &buf[y * row..y * row + 2 * fmt.width as usize];
        raw.extend(
            line.chunks_exact(2)
                .map(|b| u16::from_le_bytes([b[0], b[1]])),
        );
    }
    Ok(DepthImage::from_u16(fmt.width, fmt.height, &raw, scale_m))
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    pub(in crate::camera::v4l2) fn fmt(fourcc: &[u8; 4], w: u32, h: u32) -> StreamFormat {
        StreamFormat {
            fourcc: *fourcc,
            width: w,
            height: h,
            stride: 0,
        }
    }

    pub(in crate::camera::v4l2) fn yuyv(w: u32, h: u32, y: u8, u: u8, v: u8) -> Vec<u8> {
        (0..w * h / 2).flat_map(|_| [y, u, y, v]).collect()
    }

    pub(in crate::camera::v4l2) fn z16(w: u32, h: u32, mm: u16) -> Vec<u8> {
        (0..w * h).flat_map(|_| mm.to_le_bytes()).collect()
    }

    #[test]
    fn yuyv_and_rgb3_and_z16_decode() {
        // Limited-range white, black and a pure red from BT.601.
        let f = fmt(b"YUYV", 4, 2);
        let white = decode_color(&f, &yuyv(4, 2, 235, 128, 128)).unwrap();
        assert_eq!(white.get_pixel(3, 1).0, [255, 255, 255]);
        let black = decode_color(&f, &yuyv(4, 2, 16, 128, 128)).unwrap();
        assert_eq!(black.get_pixel(0, 0).0, [0, 0, 0]);
        let red = decode_color(&f, &yuyv(4, 2, 81, 90, 240)).unwrap();
        let [r, g, b] = red.get_pixel(1, 0).0;
        assert!(r > 250 && g < 5 && b < 5, "{r} {g} {b}");
        // A padded stride is honoured.
        let padded = StreamFormat {
            stride: 12,
            ..fmt(b"RGB3", 2, 2)
        };
        let buf = [1, 2, 3, 4, 5, 6, 0, 0, 0, 0, 0, 0, 7, 8, 9, 10, 11, 12];
        let img = decode_color(&padded, &buf).unwrap();
        assert_eq!(img.get_pixel(1, 1).0, [10, 11, 12]);
        let d = decode_z16(&fmt(b"Z16 ", 3, 2), &z16(3, 2, 450), 0.001).unwrap();
        assert!((d.get(2, 1).unwrap() - 0.45).abs() < 1e-6);
        assert_eq!(d.get(0, 0).map(|_| ()), Some(()));
        let holes = decode_z16(&fmt(b"Z16 ", 3, 2), &z16(3, 2, 0), 0.001).unwrap();
        assert_eq!(holes.get(1, 1), None);
        // Truncated buffers and wrong formats are errors that say so.
        let e = decode_color(&f, &[0; 7]).unwrap_err();
        assert!(e.contains("7 bytes"), "{e}");
        assert!(decode_z16(&fmt(b"Y16 ", 3, 2), &z16(3, 2, 1), 0.001).is_err());
        assert!(decode_color(&fmt(b"MJPG", 4, 2), b"not a jpeg").is_err());
    }
}
