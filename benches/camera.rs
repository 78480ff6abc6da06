//! The V4L2 path's per-frame work at 640×480 (one thread): depth registered to colour (a
//! D435's geometry; a Kinect v1's with both lenses, the colour image undistorted too), and the
//! decoders of the formats that cost most (Y10B disparity, Bayer demosaic, YUYV).

use criterion::{Criterion, criterion_group, criterion_main};
use hw_sim::streams::Rig;
use superpose::camera::register::Registration;
use superpose::camera::v4l2::{StreamFormat, decode_color, decode_depth};
use superpose::geometry::Intrinsics;
use superpose::imaging::DepthImage;

fn bench(c: &mut Criterion) {
    let colour = Intrinsics::new(615.9, 616.2, 319.6, 241.3, 640, 480);
    // A tilted table 0.5-0.7 m away, as the depth sensor sees it.
    let mut depth = DepthImage::new(640, 480);
    for (i, z) in depth.data.iter_mut().enumerate() {
        *z = 0.5 + 0.2 * (i / 640) as f32 / 480.0;
    }
    for (name, rig) in [
        ("realsense", Rig::realsense(colour)),
        ("kinect", Rig::kinect(colour)),
    ] {
        let reg = Registration::new(rig.depth, rig.color, rig.color_from_depth);
        c.bench_function(&format!("register_depth_640x480_{name}"), |b| {
            b.iter(|| reg.depth(std::hint::black_box(&depth)))
        });
        let img = image::RgbImage::from_pixel(640, 480, image::Rgb([90, 120, 150]));
        c.bench_function(&format!("undistort_colour_640x480_{name}"), |b| {
            b.iter(|| reg.color(std::hint::black_box(img.clone())))
        });
    }
    let f = |fourcc: &[u8; 4]| StreamFormat {
        fourcc: *fourcc,
        width: 640,
        height: 480,
        stride: 0,
    };
    let kinect = Rig::kinect(colour);
    let y10b = hw_sim::streams::y10b_disparity(&depth, &kinect.encoding);
    c.bench_function("decode_y10b_disparity_640x480", |b| {
        b.iter(|| decode_depth(&f(b"Y10B"), std::hint::black_box(&y10b), &kinect.encoding))
    });
    let img = image::RgbImage::from_fn(640, 480, |x, y| image::Rgb([x as u8, y as u8, 77]));
    let bayer = hw_sim::streams::bayer_grbg(&img);
    c.bench_function("decode_bayer_grbg_640x480", |b| {
        b.iter(|| decode_color(&f(b"GRBG"), std::hint::black_box(&bayer)))
    });
    let yuyv = hw_sim::streams::yuyv(&img);
    c.bench_function("decode_yuyv_640x480", |b| {
        b.iter(|| decode_color(&f(b"YUYV"), std::hint::black_box(&yuyv)))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
