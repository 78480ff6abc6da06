//! Evaluation (DESIGN.md sections 3 and 7): `superpose eval` runs the pipeline over a BOP
//! sequence as if it were live (frame by frame, only past frames visible) and writes BOP19
//! results and a JSON report.
//!
//! All three modes run the same [`Pipeline`] as the daemon, frame by frame, with the frame's
//! capture time on the recorded clock (`fps`):
//! `--init gt-mask`: registration with the ground-truth visible mask whenever the pipeline
//! searches (first visible frame, after a loss), tracking without masks; the report says
//! `"segmenter": "oracle"`.
//! `--init click`: one click at the most interior point of the ground-truth visible mask at the
//! first visible frame (enrollment, stored under `--state` when given), then no oracle.
//! `--init reference`: no click; the reference enrolled before (`--state DIR`) starts the search.

pub mod matching;
pub mod metrics;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use nalgebra::Point3;
use serde::Serialize;
use thiserror::Error;

use crate::bop::{self, BopError, ResultRow, Scene};
use crate::camera::RgbdSource;
use crate::camera::replay::ReplaySource;
use crate::geometry::PoseCo;
use crate::mesh::symmetry::SymmetrySpec;
use crate::mesh::{self, MeshError, Units};
use crate::pipeline::{Event, Pipeline, Request, Settings};
use crate::pose::PoseModel;
use crate::state::ReferenceStore;

/// How the run starts (DESIGN.md section 3).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InitMode {
    /// One automatic click inside the ground-truth mask, then the mask-free pipeline.
    Click,
    /// A stored reference, no click.
    Reference,
    /// Register with the ground-truth visible mask (pose estimation alone).
    GtMask,
}

impl std::str::FromStr for InitMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "click" => Ok(InitMode::Click),
            "reference" => Ok(InitMode::Reference),
            "gt-mask" => Ok(InitMode::GtMask),
            _ => Err(format!(
                "unknown --init {s:?} (expected click, reference or gt-mask)"
            )),
        }
    }
}

/// What to evaluate.
#[derive(Clone, Debug)]
pub struct EvalOptions {
    /// Dataset folder (with `models/` and `<split>/`).
    pub dataset: PathBuf,
    /// Split folder name.
    pub split: String,
    /// Scene id.
    pub scene_id: u32,
    /// Object id.
    pub obj_id: u32,
    /// How to start.
    pub init: InitMode,
    /// The part from a config (mesh, units, symmetry) instead of the dataset's model.
    pub mesh: Option<(PathBuf, Units, SymmetrySpec)>,
    /// Supervisor thresholds.
    pub settings: Settings,
    /// State directory: a `click` run stores its reference there, a `reference` run reads it.
    pub state: Option<PathBuf>,
    /// Recorded frame rate (the replay's clock).
    pub fps: f64,
    /// The config, when given: the stages' backends (ONNX models).
    pub config: Option<crate::config::Config>,
}

/// Errors of an evaluation run.
#[derive(Debug, Error)]
pub enum EvalError {
    /// Dataset files.
    #[error(transparent)]
    Bop(#[from] BopError),
    /// The model.
    #[error(transparent)]
    Mesh(#[from] MeshError),
    /// An ONNX stage's model or runtime.
    #[error(transparent)]
    Onnx(#[from] crate::onnx::OnnxError),
    /// The stored reference (`--state`).
    #[error(transparent)]
    State(#[from] crate::state::StateError),
    /// The scene, replayed as a camera.
    #[error(transparent)]
    Camera(#[from] crate::camera::CameraError),
    /// The dataset lacks what the run needs.
    #[error("{0}")]
    Dataset(String),
    /// Not available yet.
    #[error("{0}")]
    Unsupported(String),
}

/// Percentiles of a latency, milliseconds.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Percentiles {
    /// Median.
    pub p50: Option<f64>,
    /// 95th percentile.
    pub p95: Option<f64>,
    /// 99th percentile.
    pub p99: Option<f64>,
    /// Number of samples.
    pub count: usize,
}

impl Percentiles {
    pub(crate) fn of(v: &[f64]) -> Self {
        if v.is_empty() {
            return Percentiles::default();
        }
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        let at = |q: f64| Some(s[((s.len() - 1) as f64 * q).round() as usize]);
        Percentiles {
            p50: at(0.5),
            p95: at(0.95),
            p99: at(0.99),
            count: s.len(),
        }
    }
}

/// The report of DESIGN.md section 7 (plus `symmetry_jumps` and provenance).
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// Frames processed.
    pub frames: usize,
    /// Frames with the part visible in the ground truth (visib_fract ≥ 0.1).
    pub frames_with_gt: usize,
    /// Frames where a valid pose was published.
    pub frames_with_pose: usize,
    /// ADD < 0.1 d.
    #[serde(rename = "add_accuracy_0.1d")]
    pub add_accuracy: f64,
    /// ADD-S < 0.1 d.
    #[serde(rename = "adds_accuracy_0.1d")]
    pub adds_accuracy: f64,
    /// ADD minimised over the declared symmetries < 0.1 d.
    #[serde(rename = "sym_add_accuracy_0.1d")]
    pub sym_add_accuracy: f64,
    /// Area under the ADD accuracy curve, 0–10 cm.
    pub auc_add: f64,
    /// Area under the ADD-S accuracy curve, 0–10 cm.
    pub auc_adds: f64,
    /// Mean IoU of the pipeline's masks with the visible ground truth: the pose's visible
    /// silhouette where a pose was published, the segmenter's mask elsewhere (the oracle's
    /// are exact).
    pub mean_iou: Option<f64>,
    /// Mean IoU of the segmenter's own masks (before the pose refines them).
    pub segmenter_iou: Option<f64>,
    /// Valid poses published while the part was absent, or with ADD-S > 0.1 d.
    pub false_pose_frames: usize,
    /// Times tracking was lost.
    pub loss_events: usize,
    /// Times a pose was found again after a loss or an absence.
    pub recoveries: usize,
    /// Most frames from the part's (re)appearance or a loss to the next correct pose.
    pub max_frames_to_recover: Option<usize>,
    /// Frames where the published turn about the symmetry axis exceeded the true one + 2°.
    pub symmetry_jumps: usize,
    /// Latency per stage, ms.
    pub latency_ms: BTreeMap<String, Percentiles>,
    /// Which segmenter produced masks.
    pub segmenter: String,
    /// Backend of each stage.
    pub backends: BTreeMap<String, String>,
    /// The part's symmetry as used.
    pub symmetry: String,
    /// Diameter, mm.
    pub diameter_mm: f64,
    /// One line per frame, for plots and debugging.
    pub per_frame: Vec<FrameRecord>,
}

/// What happened in one frame.
#[derive(Clone, Debug, Serialize)]
pub struct FrameRecord {
    /// Image id.
    pub im_id: u32,
    /// `registered`, `tracked`, `lost` or `none`.
    pub event: &'static str,
    /// Confidence of the published pose.
    pub score: Option<f64>,
    /// ADD-S, mm (when the part is visible and a pose was published).
    pub adds_mm: Option<f64>,
    /// ADD over symmetries, mm.
    pub sym_add_mm: Option<f64>,
    /// Turn about the symmetry axis (whole rotation for parts without one) between this and
    /// the previous published pose, degrees.
    pub rotation_step_deg: Option<f64>,
    /// The same between this and the previous ground-truth pose, degrees.
    pub gt_rotation_step_deg: Option<f64>,
    /// Ground-truth visible fraction.
    pub visib_fract: f64,
    /// Why tracking was lost in this frame.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub loss_reason: Option<String>,
}

/// The part: the config's mesh, else the dataset's model with its symmetry.
fn load_model(opts: &EvalOptions) -> Result<PoseModel, EvalError> {
    let models_dir = opts.dataset.join("models");
    let infos = bop::read_models_info(&models_dir.join("models_info.json"))?;
    let info = infos.get(&opts.obj_id).ok_or_else(|| {
        EvalError::Dataset(format!(
            "{}: no entry for obj_id {}",
            models_dir.join("models_info.json").display(),
            opts.obj_id
        ))
    })?;
    let model = match &opts.mesh {
        Some((path, units, spec)) => PoseModel::new(Arc::new(mesh::load(path, *units)?), spec),
        None => {
            let mesh = Arc::new(mesh::load(
                &models_dir.join(format!("obj_{:06}.ply", opts.obj_id)),
                Units::Millimetres,
            )?);
            PoseModel::with_group(mesh, info.symmetry_group())
        }
    };
    Ok(model)
}

/// Runs an evaluation; returns the report and the BOP19 result rows.
pub fn run(opts: &EvalOptions) -> Result<(Report, Vec<ResultRow>), EvalError> {
    let model = load_model(opts)?;
    let scene = Scene::open(&Scene::path(&opts.dataset, &opts.split, opts.scene_id))?;
    let (estimator, segmenter, matcher) = crate::assemble::stages(opts.config.as_ref())?;
    let mut pipeline = Pipeline::new(model, estimator, segmenter, matcher, opts.settings.clone());
    if let Some(dir) = &opts.state {
        pipeline = pipeline.with_store(ReferenceStore::new(dir));
    }
    match opts.init {
        InitMode::GtMask => pipeline = pipeline.with_oracle(),
        InitMode::Reference => {
            let dir = opts.state.as_ref().ok_or_else(|| {
                EvalError::Dataset(
                    "--init reference needs --state DIR with an enrolled reference".into(),
                )
            })?;
            let reference = ReferenceStore::new(dir).load()?;
            pipeline = pipeline.with_reference(reference);
        }
        InitMode::Click => {}
    }
    let model = pipeline.model();
    // All 4000 surface samples: ADD-S is biased upwards by the sample spacing of sparser sets.
    let eval_points: Vec<Point3<f32>> = model.points.clone();
    let d = model.diameter_m;
    let symmetry = model.symmetry.clone();
    let mut clicked = false;
    let mut rows = Vec::new();
    let (mut t_match, mut t_segment, mut t_register, mut t_track, mut t_e2e) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut err_add, mut err_adds, mut err_sym) = (Vec::new(), Vec::new(), Vec::new());
    let mut ious = Vec::new();
    let mut seg_ious = Vec::new();
    let (mut false_pose, mut losses, mut recoveries, mut jumps) = (0, 0, 0, 0);
    let mut frames_with_pose = 0;
    let mut waiting_since: Option<usize> = None;
    let mut max_recover: Option<usize> = None;
    let mut prev: Option<(Option<PoseCo>, Option<PoseCo>)> = None;
    let mut ever_published = false;
    // The frames come as the daemon gets a recording: from the replay camera, paced by this
    // loop, stamped on the recorded timeline.
    let clock: Arc<dyn crate::camera::Clock> = Arc::new(crate::camera::ManualClock::new());
    let mut replay = ReplaySource::open(&scene.dir, opts.fps, false, false, clock)?;
    let mut per_frame = Vec::with_capacity(replay.len());

    for n in 0..replay.len() {
        let frame = replay.next_frame()?;
        let im = replay.image_of(frame.seq);
        let gt = scene.gt_of(im, opts.obj_id);
        let visib = gt
            .map(|(i, _)| scene.visib_fract(im, i).unwrap_or(1.0))
            .unwrap_or(0.0);
        let visible = gt.is_some() && visib >= 0.1;
        let gt_mask = match gt {
            Some((gi, _)) => Some(scene.read_mask_visib(im, gi)?),
            None => None,
        };
        // The operator's one click, at the most interior point of the first visible mask.
        let request = match (&gt_mask, opts.init) {
            (Some(m), InitMode::Click) if visible && !clicked => {
                clicked = true;
                m.most_interior_point().map(|(x, y)| Request::Enroll {
                    x: x as f64,
                    y: y as f64,
                })
            }
            _ => None,
        };
        let start = Instant::now();
        let step = pipeline.process(&frame, request, gt_mask.as_ref());
        t_e2e.push(start.elapsed().as_secs_f64() * 1e3);
        if let Some(Err(e)) = &step.request {
            tracing::warn!("eval: frame {im}: {e}");
        }
        let t = step.timings;
        for (v, x) in [
            (&mut t_match, t.matching),
            (&mut t_segment, t.segment),
            (&mut t_register, t.register),
            (&mut t_track, t.track),
        ] {
            v.extend(x);
        }
        if step.lost {
            losses += 1;
            waiting_since.get_or_insert(n);
        }
        if opts.init == InitMode::GtMask {
            if matches!(step.event, Event::Registered) {
                ious.push(1.0);
            }
        } else if let Some(g) = &gt_mask {
            if let Some(m) = &step.mask {
                ious.push(metrics::iou(m, g));
            }
            if let Some(m) = &step.segmenter_mask {
                seg_ious.push(metrics::iou(m, g));
            }
        }
        let published = step.pose;
        if published.is_some() && matches!(step.event, Event::Registered) && ever_published {
            recoveries += usize::from(waiting_since.is_some() || step.lost);
        }
        ever_published |= published.is_some();
        let event = step.event.name();

        // Scoring against the ground truth (never fed back).
        if visible && waiting_since.is_none() && published.is_none() {
            waiting_since = Some(n);
        }
        if !visible {
            waiting_since = None;
        }
        let pose_now = published.map(|p| p.0);
        if let Some((p, s)) = published {
            frames_with_pose += 1;
            rows.push(ResultRow {
                scene_id: opts.scene_id,
                im_id: im,
                obj_id: opts.obj_id,
                score: s,
                pose: p,
                time_s: t_e2e[n] / 1e3,
            });
        }
        let gt_pose = gt.map(|g| g.1);
        let mut record = FrameRecord {
            im_id: im,
            event,
            score: published.map(|p| p.1),
            adds_mm: None,
            sym_add_mm: None,
            rotation_step_deg: None,
            gt_rotation_step_deg: None,
            visib_fract: visib,
            loss_reason: step.loss_reason.as_ref().map(|r| r.to_string()),
        };
        if visible {
            let gtp = gt_pose.expect("visible has a pose");
            let (a, s, y) = match pose_now {
                Some(p) => (
                    metrics::add(&eval_points, &p, &gtp),
                    metrics::adds(&eval_points, &p, &gtp),
                    metrics::sym_add(&eval_points, &p, &gtp, &symmetry),
                ),
                None => (f64::INFINITY, f64::INFINITY, f64::INFINITY),
            };
            err_add.push(a);
            err_adds.push(s);
            err_sym.push(y);
            if pose_now.is_some() {
                record.adds_mm = Some(s * 1e3);
                record.sym_add_mm = Some(y * 1e3);
            }
            if s < 0.1 * d {
                if let Some(w) = waiting_since.take() {
                    max_recover = Some(max_recover.unwrap_or(0).max(n - w));
                }
            } else if pose_now.is_some() {
                false_pose += 1;
            }
        } else if pose_now.is_some() && gt.is_none() {
            false_pose += 1;
        }
        if let (Some((Some(p0), Some(g0))), Some(p1), Some(g1)) = (prev, pose_now, gt_pose) {
            // The turn about the symmetry axis, where a wrong equivalent shows up.
            let (step, gt_step) = (
                symmetry.twist_between(&p0, &p1).to_degrees(),
                symmetry.twist_between(&g0, &g1).to_degrees(),
            );
            record.rotation_step_deg = Some(step);
            record.gt_rotation_step_deg = Some(gt_step);
            if step > gt_step + 2.0 {
                jumps += 1;
            }
        }
        prev = Some((pose_now, gt_pose));
        per_frame.push(record);
    }
    let mut latency = BTreeMap::new();
    latency.insert("match".to_string(), Percentiles::of(&t_match));
    latency.insert("segment".to_string(), Percentiles::of(&t_segment));
    latency.insert("register".to_string(), Percentiles::of(&t_register));
    latency.insert("track".to_string(), Percentiles::of(&t_track));
    latency.insert("end_to_end".to_string(), Percentiles::of(&t_e2e));
    let mut backends = BTreeMap::new();
    let (segmenter_name, matcher_name, pose_name) = pipeline.backends();
    backends.insert("segmenter".to_string(), segmenter_name.to_string());
    backends.insert("matcher".to_string(), matcher_name.to_string());
    backends.insert("pose".to_string(), pose_name.to_string());
    let report = Report {
        frames: replay.len(),
        frames_with_gt: err_adds.len(),
        frames_with_pose,
        add_accuracy: metrics::accuracy(&err_add, 0.1 * d),
        adds_accuracy: metrics::accuracy(&err_adds, 0.1 * d),
        sym_add_accuracy: metrics::accuracy(&err_sym, 0.1 * d),
        auc_add: metrics::auc(&err_add, 0.1),
        auc_adds: metrics::auc(&err_adds, 0.1),
        mean_iou: (!ious.is_empty()).then(|| ious.iter().sum::<f64>() / ious.len() as f64),
        segmenter_iou: (!seg_ious.is_empty())
            .then(|| seg_ious.iter().sum::<f64>() / seg_ious.len() as f64),
        false_pose_frames: false_pose,
        loss_events: losses,
        recoveries,
        max_frames_to_recover: max_recover,
        symmetry_jumps: jumps,
        latency_ms: latency,
        segmenter: segmenter_name.into(),
        backends,
        symmetry: symmetry.description.clone(),
        diameter_mm: d * 1000.0,
        per_frame,
    };
    Ok((report, rows))
}
