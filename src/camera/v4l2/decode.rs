//! Decoding V4L2 buffers into images: YUYV (BT.601, limited range), MJPG (with `image`, after
//! checking the JPEG header's size against the stream), RGB3, 8-bit Bayer (GRBG, RGGB, GBRG,
//! BGGR: a Kinect v1's colour node; bilinear demosaic); depth as Z16 or Y16 (little-endian
//! u16) or Y10B (10-bit, bit-packed big-endian: a Kinect v1's depth node), each either depth
//! times a scale (0 = no depth) or a Kinect's disparity (see [`DepthEncoding`]). Every
//! buffer's length is checked against its format before a pixel is read.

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
        self.check_rows(buf, self.width as usize * bpp as usize)
    }

    /// The same for rows of `packed` bytes of pixels (a bit-packed format's `width · bits / 8`
    /// rounded up), padded to the stride.
    fn check_rows(&self, buf: &[u8], packed: usize) -> Result<usize, String> {
        self.check_size()?;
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
        b"GRBG" | b"RGGB" | b"GBRG" | b"BA81" => bayer_to_rgb(fmt, buf),
        _ => Err(format!(
            "colour format {} is not {}",
            fmt.name(),
            COLOR_FORMATS.join(", ")
        )),
    }
}

/// The colour FourCCs [`decode_color`] reads (`BA81` is BGGR).
pub const COLOR_FORMATS: [&str; 7] = ["YUYV", "MJPG", "RGB3", "GRBG", "RGGB", "GBRG", "BA81"];

/// The depth FourCCs [`decode_depth`] reads.
pub const DEPTH_FORMATS: [&str; 3] = ["Z16", "Y16", "Y10B"];

/// The 2×2 tile of the Bayer mosaic of `fourcc`, row-major: the pattern's name read left to
/// right, top to bottom.
fn bayer_tile(fourcc: &[u8; 4]) -> [usize; 4] {
    match fourcc {
        b"GRBG" => [1, 0, 2, 1],
        b"RGGB" => [0, 1, 1, 2],
        b"GBRG" => [1, 2, 0, 1],
        _ => [2, 1, 1, 0], // BA81: BGGR
    }
}

/// 8-bit Bayer → RGB by Malvar, He and Cutler's gradient-corrected interpolation (ICASSP
/// 2004): each missing colour is the bilinear mean of its neighbours of that colour, corrected
/// by the Laplacian of the colour the pixel has (5 × 5 linear filters, the image mirrored at
/// its border). Bilinear alone puts false colour on every edge a pixel or two wide — a far
/// part's label: on the corpus' LM-O can 2.3 m away through a Kinect, its chromaticity
/// correlated 0.28–0.44 with the scene's true colours, 0.38–0.54 with these filters.
fn bayer_to_rgb(fmt: &StreamFormat, buf: &[u8]) -> Result<image::RgbImage, String> {
    let row = fmt.check_len(buf, 1)?;
    let (w, h) = (fmt.width as usize, fmt.height as usize);
    // The mosaic with 2 pixels mirrored around it (about the edge pixel, which keeps each
    // mirrored pixel's colour that of the pixel it copies).
    const PAD: usize = 2;
    let mirror = |i: isize, n: usize| -> usize {
        let last = n as isize - 1;
        let m = if i < 0 {
            -i
        } else if i > last {
            2 * last - i
        } else {
            i
        };
        m.clamp(0, last) as usize
    };
    let pw = w + 2 * PAD;
    let mut padded = vec![0i32; pw * (h + 2 * PAD)];
    for (py, line) in padded.chunks_exact_mut(pw).enumerate() {
        let y = mirror(py as isize - PAD as isize, h);
        for (px, v) in line.iter_mut().enumerate() {
            *v = buf[y * row + mirror(px as isize - PAD as isize, w)] as i32;
        }
    }
    // The filters, in sixteenths, from the sums of the pixel's neighbours of each kind: at a
    // green pixel the colour of its left and right neighbours (`along_row`) and that of the
    // pixels above and below it (`along_column`); at a red or blue one, green and the other
    // of the two (`diagonal`).
    let sixteenths = |sum: i32| ((sum + 8) >> 4).clamp(0, 255) as u8;
    let tile = bayer_tile(&fmt.fourcc);
    let mut rgb = vec![0u8; w * h * 3];
    for (y, out_row) in rgb.chunks_exact_mut(w * 3).enumerate() {
        let rows: [&[i32]; 5] = std::array::from_fn(|k| &padded[(y + k) * pw..(y + k + 1) * pw]);
        let [up2, up1, mid, down1, down2] = rows;
        for (x, px) in out_row.chunks_exact_mut(3).enumerate() {
            let c = x + PAD;
            let centre = mid[c];
            let h1 = mid[c - 1] + mid[c + 1];
            let v1 = up1[c] + down1[c];
            let h2 = mid[c - 2] + mid[c + 2];
            let v2 = up2[c] + down2[c];
            let d4 = up1[c - 1] + up1[c + 1] + down1[c - 1] + down1[c + 1];
            let own = tile[(y % 2) * 2 + x % 2];
            px[own] = centre as u8;
            if own == 1 {
                let along_row = 10 * centre + 8 * h1 - 2 * d4 - 2 * h2 + v2;
                let along_column = 10 * centre + 8 * v1 - 2 * d4 - 2 * v2 + h2;
                px[tile[(y % 2) * 2 + (x + 1) % 2]] = sixteenths(along_row);
                px[tile[((y + 1) % 2) * 2 + x % 2]] = sixteenths(along_column);
            } else {
                let green = 8 * centre + 4 * (h1 + v1) - 2 * (h2 + v2);
                let diagonal = 12 * centre + 4 * d4 - 3 * (h2 + v2);
                px[1] = sixteenths(green);
                px[2 - own] = sixteenths(diagonal);
            }
        }
    }
    Ok(image::RgbImage::from_raw(fmt.width, fmt.height, rgb)
        .expect("a buffer of width × height × 3"))
}

/// How a depth stream's samples become metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DepthEncoding {
    /// Depth in units of `scale_m` (RealSense Z16 in mm: 0.001; Orbbec Y16); 0 = no depth.
    Depth {
        /// Metres per unit.
        scale_m: f64,
    },
    /// A Kinect v1's disparity `d`: `z = 1 / (a · d + b)` metres (Burrus's model; for the
    /// 11-bit disparity a = −0.0030711016, b = 3.3309495161), `d ≥ invalid` or a depth outside
    /// 0.3–10 m = no depth.
    KinectDisparity {
        /// Metres⁻¹ per disparity unit.
        a: f64,
        /// Metres⁻¹.
        b: f64,
        /// The first value that means "no reading" (2047 for 11 bits, 1023 for 10).
        invalid: u16,
    },
}

impl DepthEncoding {
    /// The Kinect v1 model for the 11-bit disparity (Y16 of libfreenect's 11-bit mode).
    pub const KINECT_11BIT: DepthEncoding = DepthEncoding::KinectDisparity {
        a: -0.0030711016,
        b: 3.3309495161,
        invalid: 2047,
    };

    /// The Kinect v1 model for the kernel driver's 10-bit packed mode (Y10B), taken as the
    /// 11-bit disparity halved: unverified on a device, so `kinect_disparity` sets a and b.
    pub const KINECT_10BIT: DepthEncoding = DepthEncoding::KinectDisparity {
        a: -0.0061422032,
        b: 3.3309495161,
        invalid: 1023,
    };

    /// The depth noise the encoding's steps alone bring, growing with z², as σ in metres at
    /// 1 m ([`crate::frame::RgbdFrame::depth_sigma_per_m2`]): a Kinect's disparity steps are
    /// |a| · z² apart, σ = |a| z² / √12 (10-bit: 1.8 mm at 1 m); 0 for depth in fixed units.
    pub fn sigma_per_m2(&self) -> f32 {
        match *self {
            DepthEncoding::Depth { .. } => 0.0,
            DepthEncoding::KinectDisparity { a, .. } => (a.abs() / 12f64.sqrt()) as f32,
        }
    }

    fn metres(&self, raw: u16) -> f32 {
        match *self {
            DepthEncoding::Depth { scale_m } => (raw as f64 * scale_m) as f32,
            DepthEncoding::KinectDisparity { a, b, invalid } => {
                if raw >= invalid {
                    return 0.0;
                }
                let z = 1.0 / (a * raw as f64 + b);
                if (0.3..=10.0).contains(&z) {
                    z as f32
                } else {
                    0.0
                }
            }
        }
    }
}

/// Decodes a depth buffer: Z16 or Y16 (little-endian u16) or Y10B (10-bit big-endian bit
/// stream, rows padded to the stride), each sample through `encoding`.
pub fn decode_depth(
    fmt: &StreamFormat,
    buf: &[u8],
    encoding: &DepthEncoding,
) -> Result<DepthImage, String> {
    let (w, h) = (fmt.width as usize, fmt.height as usize);
    let mut out = DepthImage::new(fmt.width, fmt.height);
    match &fmt.fourcc {
        b"Z16 " | b"Y16 " => {
            let row = fmt.check_len(buf, 2)?;
            for y in 0..h {
                let line = &buf[y * row..y * row + 2 * w];
                for (x, b) in line.chunks_exact(2).enumerate() {
                    out.data[y * w + x] = encoding.metres(u16::from_le_bytes([b[0], b[1]]));
                }
            }
        }
        b"Y10B" => {
            let packed = (w * 10).div_ceil(8);
            let row = fmt.check_rows(buf, packed)?;
            for y in 0..h {
                let line = &buf[y * row..y * row + packed];
                for x in 0..w {
                    // Bits 10x .. 10x + 9 of the row, most significant first.
                    let bit = 10 * x;
                    let (byte, shift) = (bit / 8, bit % 8);
                    let two = (line[byte] as u32) << 8 | *line.get(byte + 1).unwrap_or(&0) as u32;
                    let v = (two << shift >> 6) & 0x3ff;
                    out.data[y * w + x] = encoding.metres(v as u16);
                }
            }
        }
        _ => {
            return Err(format!(
                "depth format {} is not {}",
                fmt.name(),
                DEPTH_FORMATS.join(", ")
            ));
        }
    }
    Ok(out)
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    /// Which colour the Bayer mosaic of `fourcc` has at `(x, y)`: 0 red, 1 green, 2 blue.
    fn bayer_channel(fourcc: &[u8; 4], x: usize, y: usize) -> usize {
        bayer_tile(fourcc)[(y % 2) * 2 + x % 2]
    }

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
        let mm = DepthEncoding::Depth { scale_m: 0.001 };
        let d = decode_depth(&fmt(b"Z16 ", 3, 2), &z16(3, 2, 450), &mm).unwrap();
        assert!((d.get(2, 1).unwrap() - 0.45).abs() < 1e-6);
        assert_eq!(d.get(0, 0).map(|_| ()), Some(()));
        let holes = decode_depth(&fmt(b"Z16 ", 3, 2), &z16(3, 2, 0), &mm).unwrap();
        assert_eq!(holes.get(1, 1), None);
        // Truncated buffers and wrong formats are errors that say so.
        let e = decode_color(&f, &[0; 7]).unwrap_err();
        assert!(e.contains("7 bytes"), "{e}");
        assert!(decode_depth(&fmt(b"GREY", 3, 2), &z16(3, 2, 1), &mm).is_err());
        assert!(decode_color(&fmt(b"MJPG", 4, 2), b"not a jpeg").is_err());
    }

    /// Y16 with a scale (an Orbbec's 0.1 mm units), and a Kinect's 11-bit disparity in Y16:
    /// by hand, d = 700 is 1 / (−0.0030711016 · 700 + 3.3309495161) = 1 / 1.18118 = 0.8466 m; 2047 is no
    /// reading. A wrong size is refused in one line.
    #[test]
    fn y16_depth_and_kinect_disparity() {
        let f = fmt(b"Y16 ", 2, 1);
        let orbbec = DepthEncoding::Depth { scale_m: 0.0001 };
        let d = decode_depth(&f, &[0x10, 0x27, 0, 0], &orbbec).unwrap();
        assert!((d.get(0, 0).unwrap() - 1.0).abs() < 1e-6, "10000 × 0.1 mm");
        assert_eq!(d.get(1, 0), None);
        let buf: Vec<u8> = [700u16, 2047]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let d = decode_depth(&f, &buf, &DepthEncoding::KINECT_11BIT).unwrap();
        assert!(
            (d.get(0, 0).unwrap() - 0.8466).abs() < 1e-4,
            "{:?}",
            d.get(0, 0)
        );
        assert_eq!(d.get(1, 0), None, "2047: no reading");
        let e = decode_depth(&fmt(b"Y16 ", 4, 4), &buf, &orbbec).unwrap_err();
        assert!(e.contains("4 bytes") && !e.contains('\n'), "{e}");
    }

    /// Y10B, the kernel Kinect driver's depth: four 10-bit values in five bytes, most
    /// significant bit first. Values 1, 2, 1023, 512 pack (by hand) to
    /// 0000000001 0000000010 1111111111 1000000000 = 00 40 2F FE 00.
    #[test]
    fn y10b_unpacks_big_endian_bits() {
        let f = fmt(b"Y10B", 4, 1);
        let raw = DepthEncoding::Depth { scale_m: 1.0 };
        let d = decode_depth(&f, &[0x00, 0x40, 0x2f, 0xfe, 0x00], &raw).unwrap();
        assert_eq!(d.data, vec![1.0, 2.0, 1023.0, 512.0]);
        // 1023 is the 10-bit mode's "no reading".
        let d = decode_depth(
            &f,
            &[0x00, 0x40, 0x2f, 0xfe, 0x00],
            &DepthEncoding::KINECT_10BIT,
        )
        .unwrap();
        assert_eq!(d.get(2, 0), None);
        let e = decode_depth(&f, &[0; 4], &raw).unwrap_err();
        assert!(e.contains("needs 5"), "{e}");
        // A stride (the driver's bytes per line) is honoured.
        let padded = StreamFormat {
            stride: 8,
            ..fmt(b"Y10B", 4, 2)
        };
        let mut buf = vec![0x00, 0x40, 0x2f, 0xfe, 0x00, 9, 9, 9];
        buf.extend_from_slice(&[0xff, 0xc0, 0, 0, 0]);
        let d = decode_depth(&padded, &buf, &raw).unwrap();
        assert_eq!(d.data[4..], [1023.0, 0.0, 0.0, 0.0]);
    }

    /// Bayer GRBG (a Kinect v1's colour node): a uniform colour comes back as itself, and
    /// each pixel keeps its own sample; RGGB reads the same scene from its own tile.
    #[test]
    fn bayer_mosaics_demosaic_to_their_colours() {
        let (w, h) = (6, 4);
        let colour = [200u8, 120, 40];
        let mosaic = |fourcc: &[u8; 4]| -> Vec<u8> {
            (0..h)
                .flat_map(|y| (0..w).map(move |x| (x, y)))
                .map(|(x, y)| colour[bayer_channel(fourcc, x, y)])
                .collect()
        };
        for fourcc in [b"GRBG", b"RGGB", b"GBRG", b"BA81"] {
            let img = decode_color(&fmt(fourcc, w as u32, h as u32), &mosaic(fourcc)).unwrap();
            assert!(img.pixels().all(|p| p.0 == colour), "{fourcc:?}");
        }
        // GRBG: (0, 0) is green, (1, 0) red, (0, 1) blue.
        assert_eq!(
            (
                bayer_channel(b"GRBG", 0, 0),
                bayer_channel(b"GRBG", 1, 0),
                bayer_channel(b"GRBG", 0, 1)
            ),
            (1, 0, 2)
        );
        assert!(decode_color(&fmt(b"GRBG", 6, 4), &[0; 23]).is_err());
    }

    /// A grey step (40 | 200) seen through a GRBG mosaic: the filters' Laplacian correction
    /// keeps the false colour next to the edge under half of what bilinear means give (the
    /// green pixel just left of it, 40, would get red (40 + 200) / 2 = 120: 80 levels).
    #[test]
    fn a_grey_edge_comes_back_nearly_grey() {
        let (w, h) = (10, 6);
        let grey = |x: usize| if x < 5 { 40u8 } else { 200 };
        let mosaic: Vec<u8> = (0..h).flat_map(|_| (0..w).map(grey)).collect();
        let img = decode_color(&fmt(b"GRBG", w as u32, h as u32), &mosaic).unwrap();
        let false_colour = |p: &image::Rgb<u8>| {
            let [r, g, b] = p.0.map(i32::from);
            (r - g).abs().max((b - g).abs())
        };
        let worst = img.pixels().map(false_colour).max().unwrap();
        assert!(worst < 40, "false colour {worst} levels");
        // Away from the edge the grey is exact.
        for y in 0..h as u32 {
            for x in [0, 1, 8, 9] {
                assert_eq!(false_colour(img.get_pixel(x, y)), 0, "({x}, {y})");
            }
        }
    }
}
