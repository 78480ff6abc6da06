//! The inputs of `scripts/baselines.py` (issue 13: the track step against Open3D's
//! point-to-plane ICP, the matcher against OpenCV's ORB pipeline, on the same data in the same
//! run), and this crate's medians on them.
//!
//! The part: the complexity bench's 42 mm keyway gear (~52 k triangles, no symmetry) on a
//! hw_sim D435 `slow` scene. Written to DIR: `model.xyzn` (the 4000 surface samples with
//! normals, model frame, metres), `observed.xyz` (the tracking step's points of frame 1,
//! camera frame), `init.txt` (the 4×4 object-to-camera pose ICP starts from: frame 0's
//! registration), `reference.png` (the part on white, from frame 0), `frame.png` (frame 1).
//! Prints one JSON line: the medians in ms of `icp::align` with the tracking step's settings
//! and of the matcher's ORB stage (`Matcher::appearance`), one thread.
//!
//! Usage: cargo run --release --example baseline_inputs -- DIR [RUNS]

use std::io::Write;
use std::sync::Arc;
use std::time::Instant;

use hw_sim::gear::{GearParams, spur_gear};
use hw_sim::scenario::Scenario;
use hw_sim::scene::{CameraPreset, Simulation};
use superpose::matching::{Matcher, ReferenceMatcher};
use superpose::mesh::symmetry::SymmetrySpec;
use superpose::pose::icp::{self, IcpParams};
use superpose::pose::{GeometricEstimator, PoseEstimator, PoseModel, observe};
use superpose::reference::Reference;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let dir = std::path::PathBuf::from(
        args.next()
            .ok_or_else(|| anyhow::anyhow!("usage: baseline_inputs DIR [RUNS]"))?,
    );
    let runs: usize = args.next().map_or(Ok(200), |r| r.parse())?;
    std::fs::create_dir_all(&dir)?;
    let mut p = GearParams::new(40, 0.001, 0.006, 0.008);
    p.keyway = Some((0.002, 0.001));
    p.chamfer_m = 0.0004;
    p.detail = 3;
    let mesh = spur_gear(&p).map_err(anyhow::Error::msg)?;
    let mut sim = Simulation::new(
        mesh.clone(),
        Scenario::Slow,
        30,
        9,
        CameraPreset::D435,
        None,
    );
    let f0 = sim.frame(0);
    let mask0 = f0
        .instances
        .iter()
        .find(|i| i.obj_id == 1)
        .expect("part visible")
        .mask_visib
        .clone();
    let (f0, f1) = (f0.rgbd(), sim.frame(1).rgbd());
    let model = PoseModel::new(Arc::new(mesh), &SymmetrySpec::None);
    let d = model.diameter_m;
    let start = GeometricEstimator::default()
        .register(&f0, &mask0, &model)
        .map_err(|e| anyhow::anyhow!("registration: {e}"))?[0]
        .pose;

    // The tracking step's observation and settings (GeometricEstimator::track, no mask).
    let params = superpose::pose::geometric::GeometricParams::default();
    let centre = start.transform_point(&model.center);
    let obs = observe::around(&f1, &centre, params.track_radius * d)
        .map_err(|e| anyhow::anyhow!("observation: {e}"))?;
    let step = (obs.points.len() as f64 / params.fine_points as f64).max(1.0);
    let observed: Vec<_> = (0..obs.points.len().min(params.fine_points))
        .map(|i| obs.points[(i as f64 * step) as usize])
        .collect();
    let icp_params = IcpParams {
        start_gate_m: params.track_gate * d,
        ..IcpParams::for_diameter(d, params.track_iterations)
    };
    let mut icp_ms = Vec::new();
    let mut out = None;
    for _ in 0..runs {
        let t = Instant::now();
        out = Some(icp::align(&model, &observed, &start, &icp_params));
        icp_ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let out = out.expect("at least one run");

    let reference = Reference::from_frame(&f0.color, &mask0, start, f0.intrinsics);
    let mut matcher = ReferenceMatcher::new(3);
    let mut match_ms = Vec::new();
    let mut found = 0;
    for _ in 0..runs.min(50) {
        let t = Instant::now();
        let prompts = matcher.appearance(&reference, &f1, d).unwrap_or_default();
        match_ms.push(t.elapsed().as_secs_f64() * 1e3);
        found = prompts.len();
    }

    let mut w = std::io::BufWriter::new(std::fs::File::create(dir.join("model.xyzn"))?);
    for (q, n) in model.points.iter().zip(&model.normals) {
        writeln!(w, "{} {} {} {} {} {}", q.x, q.y, q.z, n.x, n.y, n.z)?;
    }
    let mut w = std::io::BufWriter::new(std::fs::File::create(dir.join("observed.xyz"))?);
    for q in &observed {
        writeln!(w, "{} {} {}", q.x, q.y, q.z)?;
    }
    let m = start.isometry().to_homogeneous();
    let rows: Vec<String> = (0..4)
        .map(|r| {
            (0..4)
                .map(|c| m[(r, c)].to_string())
                .collect::<Vec<_>>()
                .join(" ")
        })
        .collect();
    std::fs::write(dir.join("init.txt"), rows.join("\n") + "\n")?;
    reference.image().save(dir.join("reference.png"))?;
    f1.color.save(dir.join("frame.png"))?;
    println!(
        "{{\"observed_points\": {}, \"model_points\": {}, \"icp_iterations\": {}, \"icp_ms\": {:.4}, \"icp_inlier_fraction\": {:.3}, \"icp_moved_mm\": {:.3}, \"orb_match_ms\": {:.3}, \"orb_prompts\": {}}}",
        observed.len(),
        model.points.len(),
        params.track_iterations,
        median(icp_ms),
        out.inlier_fraction,
        out.pose.translation_distance_to(&start) * 1e3,
        median(match_ms),
        found
    );
    Ok(())
}
