//! The ORB matcher on the real LM-O frame: the reference is a region of the real image on
//! white; the frame is the same image turned by any angle and scaled 0.5–2×. The first prompt
//! must land inside the turned region, and a frame without the part gives no prompt. And a
//! user-made reference image (`[enroll] reference`) that is not the part: no pose, ever.

mod common;

use superpose::frame::RgbdFrame;
use superpose::geometry::{Intrinsics, PoseCo};
use superpose::imaging::{DepthImage, Mask};
use superpose::matching::{Matcher, ReferenceMatcher};
use superpose::state::Reference;

fn frame_of(color: image::RgbImage) -> RgbdFrame {
    let (w, h) = color.dimensions();
    RgbdFrame {
        seq: 0,
        stamp: Default::default(),
        color,
        depth: DepthImage::new(w, h),
        intrinsics: Intrinsics::new(500.0, 500.0, w as f64 / 2.0, h as f64 / 2.0, w, h),
        depth_edge_px: 0.0,
        depth_sigma_per_m2: 0.0,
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

/// The region `(x0, y0, x1, y1)` (exclusive ends) of `rgb` on white as the reference.
fn box_reference(rgb: &image::RgbImage, (x0, y0, x1, y1): (u32, u32, u32, u32)) -> Reference {
    let (w, h) = rgb.dimensions();
    let mut mask = Mask::new(w, h);
    for y in y0..y1 {
        for x in x0..x1 {
            mask.data[(y * w + x) as usize] = true;
        }
    }
    let k = Intrinsics::new(500.0, 500.0, w as f64 / 2.0, h as f64 / 2.0, w, h);
    Reference::from_frame(rgb, &mask, PoseCo::identity(), k)
}

/// The real LM-O frame's colour image (a textured scene).
fn lmo_rgb() -> image::RgbImage {
    image::open(common::shared_data().join("lmo_can_example_sam6d/rgb.png"))
        .unwrap()
        .to_rgb8()
}

#[test]
fn orb_finds_the_reference_turned_and_scaled_and_not_where_it_is_absent() {
    let rgb = lmo_rgb();
    let (w, h) = rgb.dimensions();
    // The reference: a textured region (a box off the image centre, so turning moves it) on white.
    let (x0, y0, x1, y1) = (w / 2 - 170, h / 2 - 110, w / 2 - 30, h / 2 - 10);
    let reference = box_reference(&rgb, (x0, y0, x1, y1));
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

/// Frames of a static hw_sim gear scene, with the part's pose and visible mask.
fn gear_scene(frames: u32) -> (superpose::pose::PoseModel, Vec<hw_sim::SimFrame>) {
    use hw_sim::gear::{GearParams, spur_gear};
    use hw_sim::{CameraPreset, Scenario, Simulation};
    let p = GearParams::new(20, 0.001, 0.008, 0.005);
    let mesh = spur_gear(&p).unwrap();
    let model = superpose::pose::PoseModel::new(
        std::sync::Arc::new(mesh.clone()),
        &superpose::mesh::symmetry::SymmetrySpec::Auto,
    );
    let mut sim = Simulation::new(mesh, Scenario::Static, frames, 29, CameraPreset::D435, None);
    (model, (0..frames).map(|i| sim.frame(i)).collect())
}

/// Runs the classical pipeline from a user-made reference image; per frame, the published
/// pose's ADD-S in metres (`None`: no valid pose).
fn run_from_image(path: &std::path::Path, frames: u32) -> (f64, Vec<Option<f64>>) {
    use superpose::pipeline::{Pipeline, Settings};
    let (model, scene) = gear_scene(frames);
    let d = model.diameter_m;
    let points = model.points.clone();
    let reference = Reference::from_segmented_image(path).unwrap();
    let mut pipeline = Pipeline::new(
        model,
        Box::new(superpose::pose::GeometricEstimator::default()),
        Box::new(superpose::segment::DepthSegmenter::default()),
        Box::new(ReferenceMatcher::new(3)),
        Settings::default(),
    )
    .with_reference(reference);
    let errors = scene
        .iter()
        .map(|f| {
            let gt = f.instances.iter().find(|i| i.obj_id == 1).unwrap().pose;
            let step = pipeline.process(&f.rgbd(), None, None);
            step.pose
                .map(|(p, _)| superpose::eval::metrics::adds(&points, &p, &gt))
        })
        .collect();
    (d, errors)
}

#[test]
fn a_reference_image_that_is_not_the_part_never_gives_a_pose() {
    let dir = tempfile::tempdir().unwrap();
    // The part itself cut out on white (what an operator would make): found, and right.
    let (_, scene) = gear_scene(1);
    let f = &scene[0];
    let part = f.instances.iter().find(|i| i.obj_id == 1).unwrap();
    let mut cut =
        image::RgbImage::from_pixel(f.color.width(), f.color.height(), image::Rgb([255; 3]));
    for (x, y, p) in f.color.enumerate_pixels() {
        if part.mask_visib.get(x, y) {
            cut.put_pixel(x, y, *p);
        }
    }
    let good = dir.path().join("part.png");
    cut.save(&good).unwrap();
    let (d, errors) = run_from_image(&good, 12);
    let first = errors
        .iter()
        .position(|e| e.is_some())
        .expect("the part is found");
    assert!(first <= 10, "first pose at frame {first}");
    assert!(errors.iter().flatten().all(|e| *e < 0.1 * d), "{errors:?}");
    // Something else on white: a red disc the part's size. Every part-sized blob in view is
    // refused by the colour check; nothing is published.
    let mut other = image::RgbImage::from_pixel(640, 480, image::Rgb([255; 3]));
    for (x, y, p) in other.enumerate_pixels_mut() {
        if (x as f64 - 320.0).hypot(y as f64 - 240.0) < 15.0 {
            *p = image::Rgb([200, 30, 20]);
        }
    }
    let bad = dir.path().join("not_the_part.png");
    other.save(&bad).unwrap();
    let (_, errors) = run_from_image(&bad, 12);
    assert!(errors.iter().all(Option::is_none), "{errors:?}");
}

#[test]
fn a_reference_prepared_in_the_background_matches_as_one_prepared_by_the_search() {
    let rgb = lmo_rgb();
    let (w, h) = rgb.dimensions();
    let (a, b) = (
        box_reference(&rgb, (w / 2 - 170, h / 2 - 110, w / 2 - 30, h / 2 - 10)),
        box_reference(&rgb, (w / 2 + 20, h / 2 - 60, w / 2 + 160, h / 2 + 60)),
    );
    let (turned_img, _) = turned(&rgb, 30f64.to_radians(), 0.8);
    let frame = frame_of(turned_img);
    let (mut early, mut late) = (ReferenceMatcher::new(0), ReferenceMatcher::new(0));
    // The first reference, then a second one set while the first's features may still be
    // in the making: each search uses its own reference's.
    for reference in [&a, &b] {
        early.prepare_reference(&std::sync::Arc::new(reference.clone()));
        let (e, l) = (
            early.feature_prompts(reference, &frame),
            late.feature_prompts(reference, &frame),
        );
        assert!(!l.is_empty(), "the reference is found in the turned frame");
        let at =
            |p: &[superpose::segment::Prompt]| p.iter().map(|q| q.positive[0]).collect::<Vec<_>>();
        assert_eq!(at(&e), at(&l));
    }
}

/// The 12 mm IndustReal peg, 51 mm long, tumbling at 1.3 m/s (the corpus's `fast`, seed 702),
/// frame 37: seen nearly end-on it covers 12 % of its diameter's disc, under the 15 % a depth
/// blob needed, and the lost part was not searched for in six frames running. Its least
/// silhouette over 42 views is 5–6 % of the disc (a thick gear's 40 %): fitted to the part,
/// the blob matcher prompts on it.
#[test]
fn the_depth_blobs_take_a_part_as_small_as_its_least_silhouette() {
    use hw_sim::scenario::Scenario;
    use hw_sim::scene::{CameraPreset, Simulation};
    use superpose::matching::BlobMatcher;
    use superpose::mesh::symmetry::SymmetrySpec;
    use superpose::pose::PoseModel;
    let data = common::shared_data();
    let load =
        |f: &str| superpose::mesh::load(&data.join(f), superpose::mesh::Units::Auto).unwrap();
    let peg = load("pegs_industreal_isaacgymenvs/industreal_round_peg_12mm.obj");
    let gear = load("gear_industreal_isaacgymenvs/industreal_gear_small.obj");
    let least = |m: &superpose::mesh::Mesh| {
        PoseModel::new(std::sync::Arc::new(m.clone()), &SymmetrySpec::None).least_area_fraction
    };
    let (peg_least, gear_least) = (least(&peg), least(&gear));
    println!("least silhouette: peg {peg_least:.3}, gear {gear_least:.3}");
    assert!((0.04..0.08).contains(&peg_least), "{peg_least}");
    assert!(gear_least > 0.3, "{gear_least}");
    let mut sim = Simulation::new(
        peg.clone(),
        Scenario::Fast,
        120,
        702,
        CameraPreset::D435,
        None,
    );
    let f = sim.frame(37);
    let mask = &f
        .instances
        .iter()
        .find(|i| i.obj_id == 1)
        .unwrap()
        .mask_visib;
    let frame = f.rgbd();
    let d = peg.diameter();
    let on_part = |prompts: &[superpose::segment::Prompt]| {
        prompts
            .iter()
            .any(|p| mask.get(p.positive[0].0 as u32, p.positive[0].1 as u32))
    };
    let mut blobs = BlobMatcher::new(3);
    assert!(
        !on_part(&blobs.locate(None, &frame, d, None)),
        "a blob at 15 %"
    );
    blobs.fit_part(peg_least);
    assert!(
        on_part(&blobs.locate(None, &frame, d, None)),
        "no blob on the peg"
    );
}
