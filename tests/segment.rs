//! The classical RGB-D segmenter on hw_sim scenes: a click in the most interior point of the
//! ground truth, then tracking frame to frame from the previous mask; bad clicks.

use hw_sim::gear::{GearParams, spur_gear};
use hw_sim::scenario::Scenario;
use hw_sim::scene::{CameraPreset, Simulation};
use superpose::frame::RgbdFrame;
use superpose::segment::{DepthSegmenter, NoMask, PartSize, Prompt, Segmenter};

fn frame(f: &hw_sim::SimFrame) -> RgbdFrame {
    f.rgbd()
}

/// Mean IoU over `frames` frames of a scenario: click on frame 0, then track.
fn mean_iou(scenario: Scenario, teeth: u32, seed: u64, frames: u32) -> f64 {
    let p = GearParams::new(teeth, 0.001, 0.008, 0.005);
    let mesh = spur_gear(&p).unwrap();
    let d = PartSize::of(&mesh);
    let mut sim = Simulation::new(mesh, scenario, frames, seed, CameraPreset::D435, Some(p));
    let mut seg = DepthSegmenter::default();
    let mut prev = None;
    let mut ious = Vec::new();
    for i in 0..frames {
        let f = sim.frame(i);
        let gt = f.instances.iter().find(|s| s.obj_id == 1).unwrap();
        let fr = frame(&f);
        let out = match &prev {
            None => {
                let (x, y) = gt.mask_visib.most_interior_point().unwrap();
                seg.segment(&fr, &Prompt::click(x as f64, y as f64), d)
            }
            Some(m) => seg.track(&fr, m, None, d),
        };
        let mask = out
            .map(|s| s.mask)
            .unwrap_or_else(|_| superpose::imaging::Mask::new(640, 480));
        ious.push(mask.iou(&gt.mask_visib));
        if std::env::var_os("SEG_DEBUG").is_some() {
            eprintln!(
                "{scenario} {i}: iou {:.3} pixels {} gt {}",
                ious[ious.len() - 1],
                mask.count(),
                gt.mask_visib.count()
            );
        }
        prev = Some(mask);
    }
    ious.iter().sum::<f64>() / ious.len() as f64
}

#[test]
fn masks_follow_the_part() {
    for (scenario, seed) in [
        (Scenario::Static, 31),
        (Scenario::Slow, 32),
        (Scenario::Noise, 33),
        (Scenario::Clutter, 34),
    ] {
        let iou = mean_iou(scenario, 24, seed, 12);
        eprintln!("{scenario}: mean IoU {iou:.3}");
        // Measured: static 0.935, slow 0.932, noise 0.927, clutter 0.832 (the touching gear of
        // the same family and colour leaks in).
        assert!(iou > 0.8, "{scenario}: mean IoU {iou:.3}");
    }
}

#[test]
fn clicks_off_the_part_are_refused() {
    let p = GearParams::new(20, 0.001, 0.008, 0.005);
    let mesh = spur_gear(&p).unwrap();
    let d = PartSize::of(&mesh);
    let mut sim = Simulation::new(mesh, Scenario::Static, 2, 1, CameraPreset::D435, Some(p));
    let fr = frame(&sim.frame(0));
    let mut seg = DepthSegmenter::default();
    assert!(matches!(
        seg.segment(&fr, &Prompt::click(700.0, 10.0), d),
        Err(NoMask::OutsideImage { .. })
    ));
    // The bare table far from the part.
    assert!(
        matches!(
            seg.segment(&fr, &Prompt::click(30.0, 450.0), d),
            Err(NoMask::Background { .. })
        ),
        "{:?}",
        seg.segment(&fr, &Prompt::click(30.0, 450.0), d)
            .map(|s| s.mask.count())
    );
}

/// A click on a printed label: the colour model taken around the click is the label's, and
/// the region it grows is the label alone (the real YCB-Video master chef can's click on a
/// stripe of its label covered 11 % of the can). The segmenter's other mask, grown by depth
/// alone, is the part.
#[test]
fn a_click_on_a_label_has_the_part_grown_by_depth_as_its_alternative() {
    let p = GearParams::new(24, 0.001, 0.008, 0.005);
    let mesh = spur_gear(&p).unwrap();
    let d = PartSize::of(&mesh);
    let mut sim = Simulation::new(mesh, Scenario::Static, 1, 3, CameraPreset::D435, Some(p));
    let f = sim.frame(0);
    let gt = &f
        .instances
        .iter()
        .find(|s| s.obj_id == 1)
        .unwrap()
        .mask_visib;
    let mut fr = frame(&f);
    let (x, y) = gt.most_interior_point().unwrap();
    // A label of 9 × 9 px around the click, each channel at the end of the range away from
    // the part's colour there.
    let label = fr
        .color
        .get_pixel(x, y)
        .0
        .map(|v| if v < 128 { 255 } else { 0 });
    for (lx, ly) in (x - 4..=x + 4).flat_map(|lx| (y - 4..=y + 4).map(move |ly| (lx, ly))) {
        fr.color.get_pixel_mut(lx, ly).0 = label;
    }
    let click = Prompt::click(x as f64, y as f64);
    let mut seg = DepthSegmenter::default();
    let by_colour = seg.segment(&fr, &click, d).map(|s| s.mask.iou(gt));
    let others = seg.alternatives(&fr, &click, d);
    println!(
        "by colour {by_colour:?}, by depth {:?}",
        others.iter().map(|s| s.mask.iou(gt)).collect::<Vec<_>>()
    );
    assert!(
        !by_colour.as_ref().is_ok_and(|&iou| iou >= 0.1),
        "{by_colour:?}"
    );
    assert_eq!(others.len(), 1);
    assert!(others[0].mask.iou(gt) > 0.85, "{}", others[0].mask.iou(gt));
}
