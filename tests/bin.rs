//! Several parts per trigger: hw_sim's bin of identical gears (touching, stacked, some upside
//! down, two same-coloured look-alikes 8 % and 12 % smaller among them) written as a BOP
//! scene, every frame a trigger of `superpose eval --instances`.

mod common;

use std::path::Path;

use hw_sim::gear::{GearParams, spur_gear};
use hw_sim::scenario::Scenario;
use hw_sim::scene::{CameraPreset, Simulation};
use superpose::eval::{EvalOptions, InitMode, instances};

/// A one-frame bin of gear `p`.
fn sim(p: GearParams, seed: u64) -> Simulation {
    Simulation::new(
        spur_gear(&p).unwrap(),
        Scenario::Bin,
        1,
        seed,
        CameraPreset::D435,
        Some(p),
    )
}

/// The bin written as a BOP dataset in `root`.
fn bin(root: &Path, p: GearParams, seed: u64) {
    hw_sim::writer::write_dataset(&mut sim(p, seed), root, seed, &p.symmetries()).unwrap();
}

#[test]
fn the_bin_has_touching_and_stacked_copies_of_the_part_and_look_alikes() {
    let p = GearParams::new(20, 0.002, 0.008, 0.008);
    for seed in 1..=4 {
        let mut sim = sim(p, seed);
        let f = sim.frame(0);
        let n = f.instances.len();
        let ids: Vec<u32> = f.instances.iter().map(|i| i.obj_id).collect();
        let copies = ids.iter().filter(|&&i| i == 1).count();
        assert!(
            (5..=12).contains(&copies),
            "seed {seed}: {copies} copies of the part in view: {ids:?}"
        );
        assert!(
            ids.contains(&2) && ids.contains(&3),
            "seed {seed}: the look-alikes: {ids:?}"
        );
        // One BOP model for all copies, one per look-alike.
        assert_eq!(sim.models().len(), 3);
        let centres: Vec<_> = f
            .instances
            .iter()
            .map(|i| i.pose.isometry().translation.vector)
            .collect();
        let touching = (0..n)
            .flat_map(|a| (a + 1..n).map(move |b| (a, b)))
            .filter(|&(a, b)| {
                let d = (centres[a] - centres[b]).norm();
                (d - 0.044).abs() < 0.002
            })
            .count();
        assert!(touching >= 1, "seed {seed}: no two parts touch");
    }
    // Stacking: over four seeds some part is mostly hidden by another one lying on it.
    let hidden = (1..=4)
        .map(|seed| {
            sim(p, seed)
                .frame(0)
                .instances
                .iter()
                .filter(|i| i.obj_id == 1 && i.info.visib_fract < 0.9)
                .count()
        })
        .sum::<usize>();
    assert!(hidden >= 2, "{hidden} parts partly under another");
}

#[test]
fn a_trigger_finds_the_free_parts_of_a_bin_and_no_wrong_pose() {
    // Measured when written (seeds 1-3 of this gear): 12 of 12 present parts found, 0 wrong
    // (no look-alike published), the first pose a free part in each, the rank order τ 1.0
    // where scored. Before the look-alikes took two floor spots: 16 of 18 (the two missed
    // two-thirds visible under a stacked part).
    let tmp = tempfile::tempdir().unwrap();
    let p = GearParams::new(20, 0.002, 0.008, 0.008);
    let mut present = 0;
    let mut found = 0;
    for seed in 1..=3 {
        let dir = tmp.path().join(format!("bin{seed}"));
        bin(&dir, p, seed);
        let opts = EvalOptions::new(dir, InitMode::Click);
        let rep = instances::run(&opts, 12).unwrap();
        assert_eq!(rep.triggers, 1);
        assert_eq!(rep.wrong_pose_frames, 0, "seed {seed}: {:?}", rep.rows);
        assert_eq!(
            rep.found, rep.right,
            "seed {seed}: loose poses {:?}",
            rep.rows
        );
        assert!(
            rep.first_free >= 1.0,
            "seed {seed}: first pose {:?}",
            rep.rows
        );
        if let Some(tau) = rep.rank_tau_median {
            assert!(tau > 0.0, "seed {seed}: rank order τ {tau}");
        }
        present += rep.present;
        found += rep.present_found;
    }
    assert!(
        found as f64 >= 0.8 * present as f64,
        "{found} of {present} present parts found"
    );
}

/// `[trigger] near_mm`: a preferred point (here the centre of the part a trigger ranked last)
/// puts the part there first, the others after it by their own pickability.
#[test]
fn a_preferred_point_puts_the_part_there_first() {
    use superpose::pipeline::Preference;
    let p = GearParams::new(20, 0.002, 0.008, 0.008);
    let gear = spur_gear(&p).unwrap();
    let frame = sim(p, 2).frame(0).rgbd();
    let mut pipeline = common::classical_pipeline(&gear);
    let centre =
        |f: &superpose::pipeline::Found| f.pose.transform_point(&nalgebra::Point3::origin());
    let plain = pipeline.find_instances(&frame, 12, None);
    assert!(plain.found.len() >= 3, "{} parts", plain.found.len());
    let last = centre(plain.found.last().unwrap());
    let prefer = Preference {
        point: last,
        radius_m: 0.1,
    };
    let near = pipeline.find_instances(&frame, 12, Some(&prefer));
    assert_eq!(near.found.len(), plain.found.len());
    assert!(
        (centre(&near.found[0]) - last).norm() < 0.01,
        "the part at the point first: {:?}",
        near.found.iter().map(centre).collect::<Vec<_>>()
    );
    assert!(
        near.found
            .windows(2)
            .all(|w| w[0].pickability >= w[1].pickability)
    );
}
