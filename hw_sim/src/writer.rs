//! Writes a simulation run as a BOP dataset: `models/` with `models_info.json`, and
//! `test/000001/` with images, masks, `scene_camera.json`, `scene_gt.json` and
//! `scene_gt_info.json`, plus `scenario.json` describing the run.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::Matrix4;
use serde::Serialize;
use superpose::bop::scene::{ContinuousSymmetry, GtInstance};
use superpose::bop::{self, BopError, GtEntry, ModelInfo, SceneWriter};

use crate::scene::Simulation;

/// What `scenario.json` records about a run.
#[derive(Debug, Serialize)]
pub struct RunSummary {
    /// Scenario name.
    pub scenario: String,
    /// Frames written.
    pub frames: u32,
    /// Seed.
    pub seed: u64,
    /// Frames in which the part is visible.
    pub frames_visible: u32,
    /// Peak part speed, m/s.
    pub peak_speed_m_s: f64,
    /// Peak angular speed, deg/s.
    pub peak_angular_speed_deg_s: f64,
    /// Largest hidden fraction of the part while in view (1 − visib_fract).
    pub max_occlusion: f64,
    /// Depth noise σ at the part's distance, mm.
    pub depth_sigma_mm: f64,
}

/// Writes `sim`'s run under `out`. `symmetries` are the part's discrete symmetries (4×4,
/// metres) for `models_info.json`.
pub fn write_dataset(
    sim: &mut Simulation,
    out: &Path,
    seed: u64,
    symmetries: &[Matrix4<f64>],
) -> Result<(PathBuf, RunSummary), BopError> {
    write_dataset_through(sim, out, seed, symmetries, None, None)
}

/// [`write_dataset`], each frame's images as `camera` delivers them and superpose registers
/// them (`None`: the aligned render); the ground truth is the colour sensor's. `continuous`:
/// the part's continuous symmetry, declared instead of the discrete ones (a round peg).
pub fn write_dataset_through(
    sim: &mut Simulation,
    out: &Path,
    seed: u64,
    symmetries: &[Matrix4<f64>],
    continuous: Option<ContinuousSymmetry>,
    camera: Option<&crate::streams::Rig>,
) -> Result<(PathBuf, RunSummary), BopError> {
    let camera = camera.map(|c| (c, c.registration()));
    let models = out.join("models");
    std::fs::create_dir_all(&models).map_err(|e| BopError::io(&models, e))?;
    let mut infos = BTreeMap::new();
    for (id, mesh) in sim.models() {
        let p = models.join(format!("obj_{id:06}.ply"));
        superpose::mesh::ply::write(mesh, &p, 1000.0).map_err(|e| BopError::io(&p, e))?;
        let mut info = ModelInfo::from_mesh(mesh);
        if id == 1 {
            info.symmetries_discrete = symmetries
                .iter()
                .map(|m| {
                    let mut v = [0.0; 16];
                    for r in 0..4 {
                        for c in 0..4 {
                            v[r * 4 + c] = m[(r, c)] * if c == 3 && r < 3 { 1000.0 } else { 1.0 };
                        }
                    }
                    v
                })
                .collect();
            info.symmetries_continuous.extend(continuous.clone());
        }
        infos.insert(id, info);
    }
    bop::write_models_info(&models.join("models_info.json"), &infos)?;

    let mut writer = SceneWriter::create(out, "test", 1, 0.1)?;
    let mut visible = 0;
    let mut max_occlusion: f64 = 0.0;
    for i in 0..sim.frames {
        let frame = sim.frame(i);
        let instances: Vec<GtInstance<'_>> = frame
            .instances
            .iter()
            .map(|s| GtInstance {
                gt: GtEntry::from_pose(s.obj_id, &s.pose),
                info: s.info.clone(),
                mask: &s.mask,
                mask_visib: &s.mask_visib,
            })
            .collect();
        if let Some(part) = frame.instances.iter().find(|s| s.obj_id == 1) {
            visible += 1;
            // Occlusion by the plate, not by leaving the image.
            let in_image = part.mask.count().max(1) as f64;
            max_occlusion = max_occlusion.max(1.0 - part.mask_visib.count() as f64 / in_image);
        }
        let delivered = match &camera {
            Some((rig, reg)) => rig
                .through(sim, &frame, reg)
                .map_err(|e| BopError::io(out, std::io::Error::other(e)))?,
            None => frame.rgbd(),
        };
        writer.write_frame(i, &delivered, &instances)?;
    }
    let dir = writer.finish()?;
    let (v, w) = sim.motion().peak_speeds();
    let z = sim.pose_cw().translation().norm();
    let summary = RunSummary {
        scenario: sim.scenario.to_string(),
        frames: sim.frames,
        seed,
        frames_visible: visible,
        peak_speed_m_s: v,
        peak_angular_speed_deg_s: w,
        max_occlusion,
        depth_sigma_mm: sim.sensor.sigma_at(z) * 1000.0,
    };
    let p = out.join("scenario.json");
    let bytes = serde_json::to_vec_pretty(&summary).expect("summary serialises");
    superpose::atomic::write_atomic(&p, &bytes).map_err(|e| BopError::io(&p, e))?;
    Ok((dir, summary))
}
