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
//! first visible frame (enrollment, stored under `--state` when given), then no oracle. A click
//! that enrolls nothing (the part too hidden to register) is repeated a second of recorded
//! time later, on the part where it is then, until one enrolls — as the daemon retries its
//! `[enroll] point` every second and an operator clicks again.
//! `--init reference`: no click; the reference enrolled before (`--state DIR`) starts the search.

pub mod calibration;
pub mod instances;
pub mod matching;
pub mod metrics;
pub mod plot;
pub mod realtime;
mod tally;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;
use thiserror::Error;

use crate::bop::{self, BopError, ResultRow, Scene};
use crate::camera::RgbdSource;
use crate::camera::replay::ReplaySource;
use crate::geometry::PoseCo;
use crate::mesh::symmetry::SymmetrySpec;
use crate::mesh::{self, MeshError, Units};
use crate::pipeline::{Pipeline, Request, Settings};
use crate::pose::PoseModel;
use crate::state::ReferenceStore;
use calibration::{Calibration, Truth};
use tally::{Tally, Truths};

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
    /// Play the frames at their recorded rate against the pipeline's cost (`--realtime`):
    /// frames that arrive while it is busy are dropped, and the PLC's reads are scored.
    pub realtime: Option<realtime::CostModel>,
    /// Writes each frame with the poses drawn as `DIR/<im_id>.png` (`--overlay`): the
    /// estimate in green, the ground truth in magenta.
    pub overlay: Option<PathBuf>,
    /// Shows progress on stderr (a terminal).
    pub progress: bool,
}

impl EvalOptions {
    /// Object 1 of scene 1 of the `test` split of `dataset`, started by `init`, at 30 fps,
    /// with the dataset's model and the default thresholds (what `superpose eval --dataset D
    /// --init I` runs).
    pub fn new(dataset: PathBuf, init: InitMode) -> EvalOptions {
        EvalOptions {
            dataset,
            split: "test".into(),
            scene_id: 1,
            obj_id: 1,
            init,
            mesh: None,
            settings: Settings::default(),
            state: None,
            fps: 30.0,
            config: None,
            realtime: None,
            overlay: None,
            progress: false,
        }
    }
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
    /// An output (`--overlay`, `--plot`) cannot be written.
    #[error("{0}")]
    Output(String),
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
    /// Published poses with ADD-S > 0.2 d, the part visible or not (a pose of an absent part
    /// counts): the poses a robot would crash on.
    pub wrong_pose_frames: usize,
    /// Published poses of the visible part with ADD against the declared symmetries above
    /// 0.2 d: the poses a robot that takes the part's orientation (and a flat part's centre)
    /// from them would miss. ADD-S forgives a flat part's pose shifted in its plane — the
    /// face's points find near points on the shifted face: an 80-tooth gear's tracked pose
    /// 9 mm off (0.22 d) read 2 mm — and a turn about a near-symmetric part's axis; this
    /// does not.
    pub sym_wrong_pose_frames: usize,
    /// Poses found but refused by the verification (not published) that were right: what
    /// the verification costs.
    pub refused_right_frames: usize,
    /// Poses refused that were wrong: what it saved.
    pub refused_wrong_frames: usize,
    /// Times tracking was lost.
    pub loss_events: usize,
    /// Times a pose was found again after a loss or an absence.
    pub recoveries: usize,
    /// Most frames from the part's (re)appearance or a loss to the next correct pose.
    pub max_frames_to_recover: Option<usize>,
    /// Frames where the published turn about the symmetry axis exceeded the true one + 2°.
    pub symmetry_jumps: usize,
    /// Every published pose's confidence against whether it was right.
    pub confidence: Calibration,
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
    /// With `--realtime`: frames processed and dropped, and the PLC's reads scored (the
    /// rest of the report then covers the processed frames).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub realtime: Option<realtime::RealtimeReport>,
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
    /// Whether the published pose was right, off or wrong.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truth: Option<Truth>,
    /// Whether the pose found but refused (not published) was right, off or wrong.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refused_truth: Option<Truth>,
    /// The evidence the published (or refused) pose had.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub evidence: Option<crate::pose::verify::Evidence>,
    /// Why tracking was lost in this frame.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub loss_reason: Option<String>,
    /// The candidates the search registered in this frame (a look-alike, the part itself
    /// refused, …), in the order tried: whether each was right, why it was refused, its
    /// evidence.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub search_candidates: Vec<CandidateRecord>,
    /// Camera pixels per pixel the pose was tracked and verified at, where more than one (a
    /// large part tracked in a coarser view, `pipeline/view.rs`).
    #[serde(skip_serializing_if = "is_one")]
    pub decimation: u32,
    /// The frame end to end, ms, and its stages' shares (matcher, segmenter, registration,
    /// tracking step; a stage that did not run is absent). Measured: for finding where a
    /// frame's time went, never for a comparison across machines.
    pub ms: FrameMs,
}

/// A frame's measured time, ms ([`FrameRecord::ms`]).
#[derive(Clone, Debug, Serialize)]
pub struct FrameMs {
    /// End to end.
    pub e2e: f64,
    /// The stages' (the pipeline's own record of them).
    #[serde(flatten)]
    pub stages: crate::pipeline::Timings,
}

fn is_one(n: &u32) -> bool {
    *n == 1
}

/// One candidate of the search in a frame's record.
#[derive(Clone, Debug, Serialize)]
pub struct CandidateRecord {
    /// Right, off or wrong against the ground truth.
    pub truth: Truth,
    /// Why the verification refused it; absent for the one published.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refusal: Option<String>,
    /// The confidence it would be published with ([`crate::pose::verify::confidence`]),
    /// whatever the verdict: the acceptance threshold is chosen on these.
    pub confidence: f64,
    /// Its evidence.
    pub evidence: crate::pose::verify::Evidence,
}

/// Frame `im` with the published pose (green outline, tint and axes) or, without one, the
/// segmenter's mask (yellow), the ground truth over it (magenta outline, thin axes), the click
/// (a white cross) and a magnified inset of the part, as `dir/<im>.png`.
fn write_overlay(
    dir: &std::path::Path,
    im: u32,
    frame: &crate::frame::RgbdFrame,
    step: &crate::pipeline::Step,
    gt: Option<&PoseCo>,
    model: &PoseModel,
    click: Option<(f64, f64)>,
) -> Result<(), EvalError> {
    use crate::overlay;
    let k = &frame.intrinsics;
    let mut img = frame.color.clone();
    let axis_m = model.diameter_m / 2.0;
    let gt_silhouette = gt.map(|gt| overlay::silhouette(model.mesh_at(k, gt), k, gt));
    match (&step.pose, &step.mask, &step.segmenter_mask) {
        (Some((pose, _)), Some(mask), _) => {
            overlay::pose(&mut img, k, mask, pose, overlay::ESTIMATE, axis_m)
        }
        (Some((pose, _)), None, _) => overlay::axes(&mut img, k, pose, axis_m, 2),
        (None, _, Some(mask)) | (None, Some(mask), None) => {
            overlay::tint(&mut img, mask, overlay::MASK, 0.35);
        }
        (None, None, None) => {}
    }
    // The ground truth over the estimate, thin: both stay visible where they agree.
    if let (Some(gt), Some(silhouette)) = (gt, &gt_silhouette) {
        overlay::outline(&mut img, silhouette, overlay::GROUND_TRUTH, 1);
        overlay::axes(&mut img, k, gt, axis_m, 1);
    }
    if let Some((x, y)) = click {
        overlay::cross(&mut img, x, y, 8.0, [255, 255, 255]);
    }
    let drawn = [gt_silhouette.as_ref(), step.mask.as_ref()];
    if let Some(b) = overlay::union_box(drawn.into_iter().flatten()) {
        overlay::inset(&mut img, b);
    }
    std::fs::create_dir_all(dir)
        .map_err(|e| EvalError::Output(format!("--overlay {}: {e}", dir.display())))?;
    crate::imaging::write_rgb(&img, &dir.join(format!("{im:06}.png")))
        .map_err(|e| EvalError::Output(format!("--overlay: {e}")))?;
    Ok(())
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

/// The run's scene and a pipeline over its part with the configured stages and settings.
fn scene_and_pipeline(opts: &EvalOptions) -> Result<(Scene, Pipeline), EvalError> {
    let model = load_model(opts)?;
    // Prepared as the daemon prepares it before its first frame: the latencies measured are
    // those of a part that is loaded, not of its first queries.
    model.warm();
    let scene = Scene::open(&Scene::path(&opts.dataset, &opts.split, opts.scene_id))?;
    let (estimator, segmenter, matcher) = crate::assemble::stages(opts.config.as_ref())?;
    let pipeline = Pipeline::new(model, estimator, segmenter, matcher, opts.settings.clone());
    Ok((scene, pipeline))
}

/// Runs an evaluation; returns the report and the BOP19 result rows.
pub fn run(opts: &EvalOptions) -> Result<(Report, Vec<ResultRow>), EvalError> {
    let (scene, mut pipeline) = scene_and_pipeline(opts)?;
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
            // As the daemon starts with a stored reference (the index is already filled).
            pipeline.prepare_in_background();
        }
        InitMode::Click => {}
    }
    let model = pipeline.model();
    // All 4000 surface samples: ADD-S is biased upwards by the sample spacing of sparser sets.
    let mut tally = Tally::new(
        opts.init,
        model.points.clone(),
        model.diameter_m,
        model.symmetry.clone(),
        opts.settings.verify_register.min_confidence,
    );
    // The frame of the last click, and how many frames a second of recorded time holds.
    let mut clicked: Option<usize> = None;
    let retry_frames = opts.fps.round().max(1.0) as usize;
    // The frames come as the daemon gets a recording: from the replay camera, paced by this
    // loop, stamped on the recorded timeline.
    let clock: Arc<dyn crate::camera::Clock> = Arc::new(crate::camera::ManualClock::new());
    let mut replay = ReplaySource::open(&scene.dir, opts.fps, false, false, clock)?;
    let mut realtime = opts.realtime.map(|cost| {
        realtime::Realtime::new(cost, opts.fps, model.points.clone(), model.diameter_m)
    });
    for n in 0..replay.len() {
        let frame = replay.next_frame()?;
        let im = replay.image_of(frame.seq);
        let gt = scene.gt_of(im, opts.obj_id);
        let visib = gt
            .map(|(i, _)| scene.visib_fract(im, i).unwrap_or(1.0))
            .unwrap_or(0.0);
        let gt_mask = match gt {
            Some((gi, _)) => Some(scene.read_mask_visib(im, gi)?),
            None => None,
        };
        let truth = Truths {
            pose: gt.map(|g| g.1),
            visib,
            mask: gt_mask.as_ref(),
        };
        if let Some(rt) = &mut realtime
            && !rt.takes(n)
        {
            rt.read(n, truth.visible());
            continue;
        }
        // The operator's click, at the most interior point of the first visible mask; again
        // a second later while nothing is enrolled.
        let click_due = !pipeline.enrolled() && clicked.is_none_or(|c| n >= c + retry_frames);
        let request = match (&gt_mask, opts.init) {
            (Some(m), InitMode::Click) if truth.visible() && click_due => {
                clicked = Some(n);
                m.most_interior_point().map(|(x, y)| Request::Enroll {
                    x: x as f64,
                    y: y as f64,
                })
            }
            _ => None,
        };
        let start = Instant::now();
        let step = pipeline.process(&frame, request, gt_mask.as_ref());
        let e2e_ms = start.elapsed().as_secs_f64() * 1e3;
        if let Some(Err(e)) = &step.request {
            tracing::warn!("eval: frame {im}: {e}");
        }
        let row = ResultRow {
            scene_id: opts.scene_id,
            im_id: im,
            obj_id: opts.obj_id,
            score: 0.0,
            pose: PoseCo::identity(),
            time_s: 0.0,
        };
        if let Some(rt) = &mut realtime {
            rt.processed(n, &step, e2e_ms, truth.pose);
            rt.read(n, truth.visible());
        }
        if let Some(dir) = &opts.overlay {
            let click = match request {
                Some(Request::Enroll { x, y }) => Some((x, y)),
                _ => None,
            };
            write_overlay(
                dir,
                im,
                &frame,
                &step,
                truth.pose.as_ref(),
                pipeline.model(),
                click,
            )?;
        }
        tally.frame(n, row, &step, e2e_ms, &truth);
        if opts.progress && (n % 10 == 9 || n + 1 == replay.len()) {
            eprint!("\reval: frame {}/{}", n + 1, replay.len());
            if n + 1 == replay.len() {
                eprintln!();
            }
        }
    }
    let (mut report, rows) = tally.report(replay.len(), pipeline.backends());
    report.realtime = realtime.map(|rt| rt.report(replay.len()));
    Ok((report, rows))
}
