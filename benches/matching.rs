//! The learned matcher (ALIKED + LightGlue, ONNX) against the classical one (ORB + blobs) on
//! the same frames: the small real gear of ../shared/data on a hw_sim table, `out_of_view`
//! (the part leaves for the middle third), 640×480, the reference enrolled from frame 0's
//! ground-truth mask. First one pass over all frames with both matchers — accuracy (first
//! appearance prompt inside the visible mask; "not found" while the part is away) and median
//! time, with the learned/classical time ratio from that same run — then criterion on one frame
//! each.
//!
//! The learned matcher needs the exported models (`scripts/export_aliked_lightglue.sh`, into
//! `out/models`, or `SUPERPOSE_ALIKED_DIR`) and the ONNX Runtime library (`ORT_DYLIB_PATH`, set by
//! `source scripts/setup.sh`); without them only the classical matcher is benched and the bench
//! says so.

mod common;

use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use hw_sim::scenario::Scenario;
use hw_sim::scene::{CameraPreset, Simulation};
use superpose::eval::matching::{Labelled, MatchReport, score};
use superpose::matching::lightglue::LightGlueMatcher;
use superpose::matching::{Matcher, ReferenceMatcher};

use superpose::onnx::RuntimeOptions;
use superpose::state::Reference;

const FRAMES: u32 = 30;

fn line(r: &MatchReport) -> String {
    format!(
        "{:<18} prompt inside {:5.1} % of {} visible frames, not found on {:5.1} % of {} absent, p50 {:7.1} ms",
        r.matcher,
        r.appearance.prompt_inside_rate * 100.0,
        r.frames_visible,
        r.appearance.not_found_absent_rate * 100.0,
        r.frames_absent,
        r.latency_ms.p50.unwrap_or(f64::NAN)
    )
}

fn bench(c: &mut Criterion) {
    let gear = common::small_gear();
    let diameter = gear.diameter();
    let mut sim = Simulation::new(
        gear,
        Scenario::OutOfView,
        FRAMES,
        9,
        CameraPreset::D435,
        None,
    );
    let frames: Vec<Labelled> = (0..FRAMES).map(|i| sim.frame(i).labelled(1)).collect();
    let first = &frames[0];
    let part0 = sim.frame(0);
    let pose0 = part0
        .instances
        .iter()
        .find(|p| p.obj_id == 1)
        .expect("part visible in frame 0")
        .pose;
    let reference = Reference::from_frame(
        &first.frame.color,
        first.mask.as_ref().expect("part visible in frame 0"),
        pose0,
        first.frame.intrinsics,
    );

    let mut classical = ReferenceMatcher::new(3);
    let models = std::env::var_os("SUPERPOSE_ALIKED_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("out/models"));
    let options = RuntimeOptions {
        threads: 1,
        ..Default::default()
    };
    let learned = LightGlueMatcher::open(
        &options,
        &models.join("aliked-n16.onnx"),
        &models.join("aliked_lightglue.onnx"),
        3,
    );
    let base = score(&mut classical, &reference, &frames, diameter);
    eprintln!("matching, {FRAMES} frames of out_of_view, one pass each:");
    eprintln!("  {}", line(&base));
    let mut learned = match learned {
        Ok(mut m) => {
            let r = score(&mut m, &reference, &frames, diameter);
            eprintln!("  {}", line(&r));
            if let (Some(a), Some(b)) = (r.latency_ms.p50, base.latency_ms.p50) {
                eprintln!(
                    "  time ratio learned / classical (medians, same run): {:.1}",
                    a / b
                );
            }
            Some(m)
        }
        Err(e) => {
            eprintln!("  learned matcher skipped: {e} (scripts/export_aliked_lightglue.sh)");
            None
        }
    };
    let f = &frames[1].frame;
    let mut group = c.benchmark_group("match_small_gear_640x480");
    group.sample_size(10);
    group.bench_function("orb_blob", |b| {
        b.iter(|| classical.appearance(&reference, f, diameter))
    });
    if let Some(m) = learned.as_mut() {
        group.measurement_time(std::time::Duration::from_secs(20));
        group.bench_function("aliked_lightglue", |b| {
            b.iter(|| m.appearance(&reference, f, diameter))
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
