//! V4L2 RGB-D capture: a colour node (YUYV, MJPG, RGB3 or 8-bit Bayer) and a depth node (Z16,
//! Y16 or Y10B; depth or a Kinect's disparity), as a RealSense D4xx, an Orbbec or a Kinect v1
//! exposes them over UVC or the kernel's gspca_kinect.
//!
//! [`V4l2Source`] is generic over v4l's `CaptureStream`, so the pairing and decoding are tested
//! with mock streams (there is no /dev/video on the build machines); [`open`] opens the real
//! nodes, sets the format, and logs what the driver negotiated. Colour and depth are paired by
//! the drivers' buffer time stamps: a pair is accepted when the two are less than half a frame
//! period apart; otherwise the older frame is dropped and the next one read. v4l does no pixel
//! conversion: it is done here ([`decode`]).
//!
//! Depth is registered to colour on the host ([`crate::camera::register`]) when the config
//! gives the depth sensor (`[camera.depth_sensor]`: its intrinsics, lens and pose); without
//! it the two streams must be the same size and already registered. V4L2 reports no
//! calibration: the config (or a calibration file) gives the intrinsics.

use std::io;
use std::sync::Arc;
use std::time::Duration;

use v4l::buffer::Metadata;
use v4l::io::traits::CaptureStream;

mod decode;
pub mod list;

pub use decode::{
    COLOR_FORMATS, DEPTH_FORMATS, DepthEncoding, MAX_SIDE, StreamFormat, decode_color, decode_depth,
};

use super::register::{Registration, Sensor};
use super::{CameraError, Clock, RgbdSource};
use crate::frame::RgbdFrame;
use crate::geometry::Intrinsics;
use crate::imaging::DepthImage;

fn stamp_of(m: &Metadata) -> Duration {
    Duration::from_secs(m.timestamp.sec.max(0) as u64)
        + Duration::from_micros(m.timestamp.usec.max(0) as u64)
}

/// A colour + depth pair of V4L2 streams as one RGB-D camera.
pub struct V4l2Source<C, D> {
    color: C,
    depth: D,
    color_format: StreamFormat,
    depth_format: StreamFormat,
    depth_encoding: DepthEncoding,
    registration: Option<Registration>,
    declared: Declared,
    intrinsics: Intrinsics,
    max_skew: Duration,
    clock: Arc<dyn Clock>,
    name: String,
    seq: u64,
    /// The last decoded buffers waiting for a partner (as the sensors give them: registered
    /// once paired).
    pending_color: Option<(Duration, image::RgbImage)>,
    pending_depth: Option<(Duration, DepthImage)>,
}

impl<C, D> V4l2Source<C, D>
where
    C: for<'a> CaptureStream<'a, Item = [u8]> + Send,
    D: for<'a> CaptureStream<'a, Item = [u8]> + Send,
{
    /// Wraps two started (or startable) streams. The colour format is one of
    /// [`COLOR_FORMATS`], the depth one of [`DEPTH_FORMATS`]; with a `registration` the
    /// streams are the sizes it was prepared for (depth is registered into the colour view
    /// and the frame has its intrinsics), without one they are the same size and already
    /// registered (the frame has `intrinsics` at that size).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        name: String,
        color: C,
        color_format: StreamFormat,
        depth: D,
        depth_format: StreamFormat,
        depth_encoding: DepthEncoding,
        registration: Option<Registration>,
        intrinsics: Intrinsics,
        fps: f64,
        clock: Arc<dyn Clock>,
    ) -> Result<Self, CameraError> {
        let closed = |reason: String| CameraError::Closed {
            source_name: name.clone(),
            reason,
        };
        let (cs, ds) = (
            (color_format.width, color_format.height),
            (depth_format.width, depth_format.height),
        );
        let intrinsics = match &registration {
            None if cs != ds => {
                return Err(closed(format!(
                    "colour is {}×{} but depth {}×{}: depth must be registered to colour at the same size, or [camera.depth_sensor] given to register it here",
                    cs.0, cs.1, ds.0, ds.1
                )));
            }
            None => Intrinsics {
                width: cs.0,
                height: cs.1,
                ..intrinsics
            },
            Some(r) => {
                let k = r.intrinsics();
                if (k.width, k.height) != cs || r.depth_size() != ds {
                    return Err(closed(format!(
                        "the driver gives colour {}×{} and depth {}×{}, the calibration is for colour {}×{} and depth {}×{}",
                        cs.0,
                        cs.1,
                        ds.0,
                        ds.1,
                        k.width,
                        k.height,
                        r.depth_size().0,
                        r.depth_size().1
                    )));
                }
                k
            }
        };
        if !COLOR_FORMATS.contains(&color_format.name().as_str()) {
            return Err(closed(format!(
                "colour format {} is not {}",
                color_format.name(),
                COLOR_FORMATS.join(", ")
            )));
        }
        if !DEPTH_FORMATS.contains(&depth_format.name().as_str()) {
            return Err(closed(format!(
                "depth format {} is not {}",
                depth_format.name(),
                DEPTH_FORMATS.join(", ")
            )));
        }
        Ok(V4l2Source {
            color,
            depth,
            color_format,
            depth_format,
            depth_encoding,
            registration,
            declared: Declared::default(),
            intrinsics,
            max_skew: Duration::from_secs_f64(0.5 / fps.max(1.0)),
            clock,
            name,
            seq: 0,
            pending_color: None,
            pending_depth: None,
        })
    }

    /// The frames declare `declared` of their depth where it is given, instead of the
    /// defaults.
    pub fn declaring(self, declared: Declared) -> Self {
        V4l2Source { declared, ..self }
    }

    fn io_error(&self, what: &str, e: io::Error) -> CameraError {
        match e.kind() {
            io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted => {
                CameraError::Timeout {
                    source_name: format!("{} ({what})", self.name),
                    waited_ms: 0,
                }
            }
            _ => CameraError::Closed {
                source_name: format!("{} ({what})", self.name),
                reason: e.to_string(),
            },
        }
    }

    fn bad(&self, reason: String) -> CameraError {
        CameraError::BadFrame {
            source_name: self.name.clone(),
            seq: self.seq,
            reason,
        }
    }
}

impl<C, D> RgbdSource for V4l2Source<C, D>
where
    C: for<'a> CaptureStream<'a, Item = [u8]> + Send,
    D: for<'a> CaptureStream<'a, Item = [u8]> + Send,
{
    fn describe(&self) -> String {
        format!(
            "{}: colour {} {}×{}, depth {} {}×{} ({:?}), {}",
            self.name,
            self.color_format.name(),
            self.color_format.width,
            self.color_format.height,
            self.depth_format.name(),
            self.depth_format.width,
            self.depth_format.height,
            self.depth_encoding,
            if self.registration.is_some() {
                "registered on the host"
            } else {
                "registered by the camera"
            }
        )
    }

    fn next_frame(&mut self) -> Result<RgbdFrame, CameraError> {
        // A few tries to find a pair; a stream that runs ahead loses its older frames.
        for _ in 0..8 {
            if self.pending_color.is_none() {
                let fmt = self.color_format;
                let (buf, meta) = match self.color.next() {
                    Ok((b, m)) => (b, *m),
                    Err(e) => return Err(self.io_error("colour", e)),
                };
                let used = (meta.bytesused as usize).min(buf.len());
                let used = if used == 0 { buf.len() } else { used };
                let img = decode_color(&fmt, &buf[..used]);
                let img = img.map_err(|r| self.bad(r))?;
                self.pending_color = Some((stamp_of(&meta), img));
            }
            if self.pending_depth.is_none() {
                let fmt = self.depth_format;
                let encoding = self.depth_encoding;
                let (buf, meta) = match self.depth.next() {
                    Ok((b, m)) => (b, *m),
                    Err(e) => return Err(self.io_error("depth", e)),
                };
                let used = (meta.bytesused as usize).min(buf.len());
                let used = if used == 0 { buf.len() } else { used };
                let depth = decode_depth(&fmt, &buf[..used], &encoding).map_err(|r| self.bad(r))?;
                self.pending_depth = Some((stamp_of(&meta), depth));
            }
            let (tc, td) = (
                self.pending_color.as_ref().expect("read above").0,
                self.pending_depth.as_ref().expect("read above").0,
            );
            let skew = tc.abs_diff(td);
            if skew <= self.max_skew {
                let (_, color) = self.pending_color.take().expect("read above");
                let (_, depth) = self.pending_depth.take().expect("read above");
                // Registered only once paired: a frame dropped for its time stamp costs no
                // registration.
                let (color, depth, depth_edge_px) = match &self.registration {
                    Some(r) => (r.color(color), r.depth(&depth), r.edge_px()),
                    None => (color, depth, 0.0),
                };
                let seq = self.seq;
                self.seq += 1;
                return Ok(RgbdFrame {
                    seq,
                    stamp: self.clock.now(),
                    color,
                    depth,
                    intrinsics: self.intrinsics,
                    depth_edge_px: self.declared.depth_edge_px.unwrap_or(depth_edge_px),
                    depth_sigma_per_m2: self
                        .declared
                        .depth_sigma_per_m2
                        .unwrap_or(self.depth_encoding.sigma_per_m2()),
                });
            }
            // Drop the older one.
            if tc < td {
                self.pending_color = None;
            } else {
                self.pending_depth = None;
            }
        }
        Err(CameraError::Timeout {
            source_name: format!("{}: colour and depth time stamps never agree", self.name),
            waited_ms: 0,
        })
    }
}

/// One V4L2 node, opened with the requested format (the driver may adjust it: what it
/// negotiated is returned and logged).
pub fn open_node(
    path: &str,
    fourcc: [u8; 4],
    size: Option<(u32, u32)>,
    fps: f64,
) -> io::Result<(v4l::io::mmap::Stream<'static>, StreamFormat)> {
    use v4l::video::Capture;
    let dev = v4l::Device::with_path(path)?;
    let mut fmt = dev.format()?;
    fmt.fourcc = v4l::FourCC::new(&fourcc);
    if let Some((w, h)) = size {
        fmt.width = w;
        fmt.height = h;
    }
    let got = dev.set_format(&fmt)?;
    if got.fourcc.repr != fourcc {
        return Err(io::Error::new(
            io::ErrorKind::Unsupported,
            format!(
                "{path}: asked for {}, the driver gives {}",
                String::from_utf8_lossy(&fourcc),
                String::from_utf8_lossy(&got.fourcc.repr)
            ),
        ));
    }
    let mut params = dev.params()?;
    params.interval = v4l::Fraction::new(1000, (fps * 1000.0).round() as u32);
    let params = dev.set_params(&params)?;
    tracing::info!(
        "{path}: {} {}×{} stride {} at {}/{} s",
        String::from_utf8_lossy(&got.fourcc.repr),
        got.width,
        got.height,
        got.stride,
        params.interval.numerator,
        params.interval.denominator
    );
    let mut stream = v4l::io::mmap::Stream::with_buffers(&dev, v4l::buffer::Type::VideoCapture, 4)?;
    stream.set_timeout(Duration::from_millis(1000));
    Ok((
        stream,
        StreamFormat {
            fourcc: got.fourcc.repr,
            width: got.width,
            height: got.height,
            stride: got.stride,
        },
    ))
}

/// A V4L2 RGB-D camera as the config describes it (`[camera]`, `[camera.depth_sensor]`).
#[derive(Clone, Debug, PartialEq)]
pub struct Settings {
    /// Colour node, e.g. `/dev/video4`.
    pub device: String,
    /// Depth node.
    pub depth_device: String,
    /// Colour FourCC, one of [`COLOR_FORMATS`].
    pub format: String,
    /// Depth FourCC, one of [`DEPTH_FORMATS`].
    pub depth_format: String,
    /// How depth samples become metres.
    pub depth_encoding: DepthEncoding,
    /// The colour sensor: intrinsics at the size asked for, and lens.
    pub color: Sensor,
    /// The size asked of the colour node (`None`: the driver's).
    pub size: Option<(u32, u32)>,
    /// The depth sensor and its pose in the colour sensor's frame, when depth is registered
    /// on the host (`None`: the camera registers it, at the colour size).
    pub depth_sensor: Option<(Sensor, nalgebra::Isometry3<f64>)>,
    /// What the frames declare of their depth, where the integrator knows better than the
    /// defaults (the registration's outline slack, the encoding's steps).
    pub declared: Declared,
}

/// What a V4L2 camera's frames declare of their depth ([`RgbdFrame::depth_edge_px`],
/// [`RgbdFrame::depth_sigma_per_m2`]); `None`: the default.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Declared {
    /// Outline slack, colour pixels (default: the registration's, 0 without one).
    pub depth_edge_px: Option<f32>,
    /// Depth noise, σ in metres at 1 m growing with z² (default: the encoding's steps).
    pub depth_sigma_per_m2: Option<f32>,
}

fn fourcc_of(name: &str) -> [u8; 4] {
    let mut fourcc = [b' '; 4];
    for (d, s) in fourcc.iter_mut().zip(name.bytes()) {
        *d = s;
    }
    fourcc
}

/// Opens the configured colour and depth nodes as one source.
pub fn open(
    settings: &Settings,
    fps: f64,
    clock: Arc<dyn Clock>,
) -> Result<Box<dyn RgbdSource>, CameraError> {
    let (device, depth_device) = (&settings.device, &settings.depth_device);
    let name = format!("v4l2 {device} + {depth_device}");
    let closed = |what: &str, e: io::Error| CameraError::Closed {
        source_name: format!("v4l2 {what}"),
        reason: e.to_string(),
    };
    let depth_size = match &settings.depth_sensor {
        Some((d, _)) => Some((d.intrinsics.width, d.intrinsics.height)),
        None => settings.size,
    };
    let (color, cf) = open_node(device, fourcc_of(&settings.format), settings.size, fps)
        .map_err(|e| closed(device, e))?;
    let (depth, df) = open_node(
        depth_device,
        fourcc_of(&settings.depth_format),
        depth_size,
        fps,
    )
    .map_err(|e| closed(depth_device, e))?;
    let registration = settings
        .depth_sensor
        .map(|(d, pose)| Registration::new(d, settings.color, pose));
    Ok(Box::new(
        V4l2Source::new(
            name,
            color,
            cf,
            depth,
            df,
            settings.depth_encoding,
            registration,
            settings.color.intrinsics,
            fps,
            clock,
        )?
        .declaring(settings.declared),
    ))
}

/// A capture stream that hands out prepared buffers with their time stamps, as a V4L2 driver
/// would; `TimedOut` when they are used up. For tests and tools that feed recorded or
/// simulated buffers (hw_sim's camera streams) through [`V4l2Source`].
pub struct BufferStream {
    frames: Vec<(Vec<u8>, Metadata)>,
    next: usize,
}

impl BufferStream {
    /// The buffers, each with its capture time, seconds.
    pub fn new(frames: Vec<(Vec<u8>, f64)>) -> Self {
        let frames = frames
            .into_iter()
            .enumerate()
            .map(|(i, (buf, t))| {
                let meta = Metadata {
                    bytesused: buf.len() as u32,
                    timestamp: v4l::timestamp::Timestamp::new(
                        t.floor() as _,
                        ((t - t.floor()) * 1e6).round() as _,
                    ),
                    sequence: i as u32,
                    ..Metadata::default()
                };
                (buf, meta)
            })
            .collect();
        BufferStream { frames, next: 0 }
    }
}

impl v4l::io::traits::Stream for BufferStream {
    type Item = [u8];
    fn start(&mut self) -> io::Result<()> {
        Ok(())
    }
    fn stop(&mut self) -> io::Result<()> {
        Ok(())
    }
}

impl<'a> CaptureStream<'a> for BufferStream {
    fn queue(&mut self, _index: usize) -> io::Result<()> {
        Ok(())
    }
    fn dequeue(&mut self) -> io::Result<usize> {
        if self.next >= self.frames.len() {
            return Err(io::Error::new(io::ErrorKind::TimedOut, "no buffer"));
        }
        self.next += 1;
        Ok(self.next - 1)
    }
    fn next(&'a mut self) -> io::Result<(&'a [u8], &'a Metadata)> {
        let i = self.dequeue()?;
        let (b, m) = &self.frames[i];
        Ok((b.as_slice(), m))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::ManualClock;

    use super::decode::tests::{fmt, yuyv, z16};

    #[test]
    fn colour_and_depth_pair_by_time_stamp_and_drop_the_older() {
        let (w, h) = (4, 2);
        // Depth starts one frame late: colour frame 0 has no partner and is dropped.
        let color = BufferStream::new(vec![
            (yuyv(w, h, 100, 128, 128), 1.000),
            (yuyv(w, h, 110, 128, 128), 1.033),
            (yuyv(w, h, 120, 128, 128), 1.067),
        ]);
        let depth = BufferStream::new(vec![(z16(w, h, 500), 1.034), (z16(w, h, 510), 1.066)]);
        let k = Intrinsics::new(600.0, 600.0, 2.0, 1.0, w, h);
        let clock: Arc<dyn Clock> = Arc::new(ManualClock::new());
        let mut s = V4l2Source::new(
            "mock".into(),
            color,
            fmt(b"YUYV", w, h),
            depth,
            fmt(b"Z16 ", w, h),
            DepthEncoding::Depth { scale_m: 0.001 },
            None,
            k,
            30.0,
            clock,
        )
        .unwrap();
        let f0 = s.next_frame().unwrap();
        let f1 = s.next_frame().unwrap();
        assert_eq!((f0.seq, f1.seq), (0, 1));
        // The pairs: colour 110 with depth 500, colour 120 with depth 510.
        let luma = |f: &RgbdFrame| f.color.get_pixel(0, 0).0[0];
        assert_eq!((luma(&f0), luma(&f1)), (109, 121));
        assert!((f0.depth.get(0, 0).unwrap() - 0.5).abs() < 1e-6);
        assert!((f1.depth.get(0, 0).unwrap() - 0.51).abs() < 1e-6);
        // No more buffers: a timeout (the capture thread waits), not a closed camera.
        assert!(matches!(s.next_frame(), Err(CameraError::Timeout { .. })));
    }

    #[test]
    fn mismatched_streams_are_refused_at_open() {
        let k = Intrinsics::new(600.0, 600.0, 2.0, 1.0, 4, 2);
        let clock: Arc<dyn Clock> = Arc::new(ManualClock::new());
        let e = V4l2Source::new(
            "mock".into(),
            BufferStream::new(vec![]),
            fmt(b"YUYV", 4, 2),
            BufferStream::new(vec![]),
            fmt(b"Z16 ", 8, 4),
            DepthEncoding::Depth { scale_m: 0.001 },
            None,
            k,
            30.0,
            clock,
        )
        .err()
        .unwrap()
        .to_string();
        assert!(e.contains("registered to colour"), "{e}");
    }
}
