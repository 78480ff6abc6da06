//! A real RGB-D camera's V4L2 byte streams: two sensors apart (colour where the simulation's
//! camera is, depth from its own pose, intrinsics and lens), each image through its lens and
//! encoded the way the device's driver delivers it — a RealSense D435 (YUYV colour, Z16 depth
//! in mm) or a Kinect v1 on gspca_kinect (Bayer GRBG colour, 10-bit packed disparity, Y10B).
//! superpose's [`BufferStream`](superpose::camera::v4l2::BufferStream) hands the buffers to
//! its V4L2 source as a driver would.

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use superpose::camera::register::{Registration, Sensor};
use superpose::camera::v4l2::{DepthEncoding, StreamFormat, decode_color, decode_depth};
use superpose::frame::RgbdFrame;
use superpose::geometry::{Distortion, Intrinsics};
use superpose::imaging::DepthImage;

use crate::scene::{SimFrame, Simulation};

/// Which device's streams.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Device {
    /// Intel RealSense D435 over uvcvideo.
    RealSense,
    /// Microsoft Kinect v1 over gspca_kinect.
    Kinect,
}

/// The camera's sensors as its calibration describes them.
#[derive(Clone, Copy, Debug)]
pub struct Rig {
    /// The device.
    pub device: Device,
    /// The colour sensor (the simulation's camera; its intrinsics are the simulation's).
    pub color: Sensor,
    /// The depth sensor.
    pub depth: Sensor,
    /// The depth sensor's pose in the colour sensor's frame.
    pub color_from_depth: Isometry3<f64>,
    /// How the depth stream encodes depth.
    pub encoding: DepthEncoding,
}

impl Rig {
    /// A D435 at 640×480 around colour intrinsics `color` (the simulation's): the depth
    /// imager 14.7 mm to the colour sensor's left, fx 385, no lens terms (both streams are
    /// rectified by the camera), depth in mm.
    pub fn realsense(color: Intrinsics) -> Rig {
        Rig {
            device: Device::RealSense,
            color: Sensor {
                intrinsics: color,
                distortion: Distortion::default(),
            },
            depth: Sensor {
                intrinsics: Intrinsics::new(385.4, 385.4, 320.2, 238.9, 640, 480),
                distortion: Distortion::default(),
            },
            color_from_depth: Isometry3::from_parts(
                Translation3::new(-0.0147, -0.0001, -0.0003),
                UnitQuaternion::from_euler_angles(0.0012, -0.0021, 0.0004),
            ),
            encoding: DepthEncoding::Depth { scale_m: 0.001 },
        }
    }

    /// A Kinect v1 at 640×480 (Burrus's calibration of one device): the IR camera 25 mm to the
    /// colour camera's left, both lenses distorting, 10-bit disparity.
    pub fn kinect(color: Intrinsics) -> Rig {
        Rig {
            device: Device::Kinect,
            color: Sensor {
                intrinsics: color,
                distortion: Distortion::from_slice(&[0.2624, -0.9531, -0.0054, 0.0026, 1.1633])
                    .expect("five coefficients"),
            },
            depth: Sensor {
                intrinsics: Intrinsics::new(594.2, 591.0, 339.3, 242.7, 640, 480),
                distortion: Distortion::from_slice(&[-0.2639, 0.9992, -0.00076, 0.00504, -1.3046])
                    .expect("five coefficients"),
            },
            color_from_depth: Isometry3::from_parts(
                Translation3::new(-0.0199, 0.0007, 0.0109),
                UnitQuaternion::from_euler_angles(0.0020, -0.0015, 0.0010),
            ),
            encoding: DepthEncoding::KINECT_10BIT,
        }
    }

    /// The colour and depth stream formats.
    pub fn formats(&self) -> (StreamFormat, StreamFormat) {
        let (c, d) = (self.color.intrinsics, self.depth.intrinsics);
        let f = |fourcc: &[u8; 4], k: Intrinsics| StreamFormat {
            fourcc: *fourcc,
            width: k.width,
            height: k.height,
            stride: 0,
        };
        match self.device {
            Device::RealSense => (f(b"YUYV", c), f(b"Z16 ", d)),
            Device::Kinect => (f(b"GRBG", c), f(b"Y10B", d)),
        }
    }

    /// Frame `index` of `sim` as this camera's two buffers (colour, depth).
    pub fn buffers(&self, sim: &mut Simulation, index: u32) -> (Vec<u8>, Vec<u8>) {
        let frame = sim.frame(index);
        self.buffers_of(sim, &frame)
    }

    /// `frame` (rendered by `sim`) as this camera's two buffers: its colour through the
    /// colour lens, the depth sensor's own view of the same moment through its lens.
    pub fn buffers_of(&self, sim: &mut Simulation, frame: &SimFrame) -> (Vec<u8>, Vec<u8>) {
        let ideal_depth =
            sim.depth_sensor_view(frame.index, self.depth.intrinsics, self.color_from_depth);
        let color = through_lens_rgb(&frame.color, &self.color);
        let depth = through_lens_depth(&ideal_depth, &self.depth);
        match self.device {
            Device::RealSense => (yuyv(&color), z16(&depth)),
            Device::Kinect => (bayer_grbg(&color), y10b_disparity(&depth, &self.encoding)),
        }
    }

    /// `frame` as the appliance gets it from this camera: encoded, then decoded and registered
    /// by superpose's V4L2 code (colour and depth in the colour sensor's pinhole view).
    pub fn through(
        &self,
        sim: &mut Simulation,
        frame: &SimFrame,
        registration: &Registration,
    ) -> Result<RgbdFrame, String> {
        let (c, d) = self.buffers_of(sim, frame);
        let (cf, df) = self.formats();
        Ok(RgbdFrame {
            color: registration.color(decode_color(&cf, &c)?),
            depth: registration.depth(&decode_depth(&df, &d, &self.encoding)?),
            depth_edge_px: registration.edge_px(),
            // The depth sensor's own noise, then the stream's steps.
            depth_sigma_per_m2: frame.depth_sigma_per_m2.hypot(self.encoding.sigma_per_m2()),
            ..frame.rgbd()
        })
    }

    /// The registration superpose prepares for this camera's calibration.
    pub fn registration(&self) -> Registration {
        Registration::new(self.depth, self.color, self.color_from_depth)
    }
}

/// What a sensor with `s`'s lens records of the ideal image `ideal`: each recorded pixel is
/// the ideal image where its ray points (bilinear here, nearest for depth below).
fn through_lens_rgb(ideal: &image::RgbImage, s: &Sensor) -> image::RgbImage {
    if s.distortion.is_none() {
        return ideal.clone();
    }
    image::RgbImage::from_fn(ideal.width(), ideal.height(), |u, v| {
        let (x, y) = s.ideal_pixel(u as f64, v as f64);
        let c =
            superpose::imaging::bilinear(ideal, x + 0.5, y + 0.5, superpose::imaging::Edge::Clamp);
        image::Rgb(c.map(|c| c.round().clamp(0.0, 255.0) as u8))
    })
}

fn through_lens_depth(ideal: &DepthImage, s: &Sensor) -> DepthImage {
    if s.distortion.is_none() {
        return ideal.clone();
    }
    let mut out = DepthImage::new(ideal.width, ideal.height);
    for v in 0..ideal.height {
        for u in 0..ideal.width {
            let (x, y) = s.ideal_pixel(u as f64, v as f64);
            let (xi, yi) = (x.round(), y.round());
            if xi >= 0.0 && yi >= 0.0 && (xi as u32) < ideal.width && (yi as u32) < ideal.height {
                out.data[(v * ideal.width + u) as usize] =
                    ideal.data[(yi as u32 * ideal.width + xi as u32) as usize];
            }
        }
    }
    out
}

/// YUYV 4:2:2, BT.601 limited range (the inverse of superpose's decoder).
pub fn yuyv(img: &image::RgbImage) -> Vec<u8> {
    let luma = |p: &[u8; 3]| {
        let [r, g, b] = p.map(|c| c as f64);
        16.0 + (65.481 * r + 128.553 * g + 24.966 * b) / 255.0
    };
    let mut out = Vec::with_capacity(img.len() / 3 * 2);
    for row in img.rows() {
        let px: Vec<[u8; 3]> = row.map(|p| p.0).collect();
        for pair in px.chunks(2) {
            let (a, b) = (pair[0], *pair.get(1).unwrap_or(&pair[0]));
            let [r, g, bl] = [0, 1, 2].map(|c| (a[c] as f64 + b[c] as f64) / 2.0);
            let u = 128.0 + (-37.797 * r - 74.203 * g + 112.0 * bl) / 255.0;
            let v = 128.0 + (112.0 * r - 93.786 * g - 18.214 * bl) / 255.0;
            let q = |x: f64| x.round().clamp(0.0, 255.0) as u8;
            out.extend_from_slice(&[q(luma(&a)), q(u), q(luma(&b)), q(v)]);
        }
    }
    out
}

/// Z16: little-endian u16 millimetres, 0 for no depth.
pub fn z16(depth: &DepthImage) -> Vec<u8> {
    depth
        .to_u16(0.001)
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect()
}

/// 8-bit Bayer GRBG: each pixel keeps the one colour its filter passes.
pub fn bayer_grbg(img: &image::RgbImage) -> Vec<u8> {
    img.enumerate_pixels()
        .map(|(x, y, p)| match (x % 2, y % 2) {
            (0, 0) | (1, 1) => p.0[1],
            (1, 0) => p.0[0],
            _ => p.0[2],
        })
        .collect()
}

/// Y10B: the Kinect's disparity for each depth (`encoding`'s model inverted, rounded), or
/// its "no reading" value, as 10-bit values packed big-endian, most significant bit first.
pub fn y10b_disparity(depth: &DepthImage, encoding: &DepthEncoding) -> Vec<u8> {
    let DepthEncoding::KinectDisparity { a, b, invalid } = *encoding else {
        panic!("Y10B carries a Kinect's disparity");
    };
    let values: Vec<u32> = depth
        .data
        .iter()
        .map(|&z| {
            if z > 0.0 {
                let d = ((1.0 / z as f64 - b) / a).round();
                if (0.0..invalid as f64).contains(&d) {
                    return d as u32;
                }
            }
            invalid as u32
        })
        .collect();
    let mut out = vec![0u8; (values.len() * 10).div_ceil(8)];
    for (i, v) in values.iter().enumerate() {
        for bit in 0..10 {
            if v >> (9 - bit) & 1 == 1 {
                let at = i * 10 + bit;
                out[at / 8] |= 0x80 >> (at % 8);
            }
        }
    }
    out
}
