//! The composition root: everything the daemon, `enroll`, `eval` and `check-config` build from
//! a checked config, in one place — the stages, the pipeline over the part (with the
//! supervisor's settings from `[pipeline]`), and the camera. The modules it assembles do not read the config themselves.

use std::path::PathBuf;
use std::sync::Arc;

use thiserror::Error;

use crate::camera::replay::ReplaySource;
use crate::camera::{CameraError, Clock, RgbdSource, SourceFactory};
use crate::config::{CameraSource, Config, MatcherChoice, PartConfig, PoseChoice, SegmenterChoice};
use crate::matching::Matcher;
use crate::mesh::{self, MeshError};
use crate::onnx::OnnxError;
use crate::pipeline::{Pipeline, Settings, Stages};
use crate::pose::{PoseEstimator, PoseModel};
use crate::segment::Segmenter;
use crate::state::ReferenceStore;

/// Why the parts cannot be built (a bad input: the daemon exits with 2).
#[derive(Debug, Error)]
pub enum AssembleError {
    /// The part's mesh.
    #[error(transparent)]
    Mesh(#[from] MeshError),
    /// An ONNX model or the runtime library.
    #[error(transparent)]
    Onnx(#[from] OnnxError),
    /// The configured camera cannot be opened at all (a replay folder that is no scene).
    #[error("{}: {error}", file.display())]
    Camera {
        /// The config file.
        file: PathBuf,
        /// What the camera said.
        error: CameraError,
    },
}

/// Prompts the matcher returns per frame: a part among same-coloured look-alikes may rank
/// below them, and prompts of another colour are skipped before they cost a registration
/// (the search registers at most `Settings::max_candidates`).
const PROMPTS: usize = 6;

/// The stages the config asks for: the segmenter (the classical RGB-D one, or SAM2 through
/// ONNX Runtime), the matcher (ORB + depth blobs, or SuperPoint/ALIKED + LightGlue) and the
/// pose estimator (the geometric one or FoundationPose). Without a config, the classical ones.
pub fn stages(config: Option<&Config>) -> Result<Stages, crate::onnx::OnnxError> {
    let classical = crate::config::PipelineConfig {
        segmenter: SegmenterChoice::Classical,
        matcher: MatcherChoice::Classical,
        pose: PoseChoice::Classical,
        onnx: Default::default(),
        supervisor: Settings::default(),
    };
    let p = config.map_or(&classical, |c| &c.pipeline);
    let segmenter: Box<dyn Segmenter> = match &p.segmenter {
        SegmenterChoice::Sam2 { encoder, decoder } => Box::new(
            crate::segment::sam2::Sam2Segmenter::open(&p.onnx, encoder, decoder)?,
        ),
        SegmenterChoice::Classical => Box::new(crate::segment::DepthSegmenter::default()),
    };
    let matcher: Box<dyn Matcher> = match &p.matcher {
        MatcherChoice::LightGlue {
            extractor,
            lightglue,
        } => Box::new(crate::matching::lightglue::LightGlueMatcher::open(
            &p.onnx, extractor, lightglue, PROMPTS,
        )?),
        MatcherChoice::Fused(model) => Box::new(
            crate::matching::lightglue::LightGlueMatcher::open_fused(&p.onnx, model, PROMPTS)?,
        ),
        MatcherChoice::Classical => Box::new(crate::matching::ReferenceMatcher::new(PROMPTS)),
    };
    let estimator: Box<dyn PoseEstimator> = match &p.pose {
        PoseChoice::FoundationPose {
            refiner,
            scorer,
            max_batch,
        } => {
            let mut fp = crate::pose::foundationpose::FoundationPoseEstimator::open(
                &p.onnx, refiner, scorer,
            )?;
            fp.max_batch = *max_batch;
            Box::new(fp)
        }
        PoseChoice::Classical => Box::new(crate::pose::GeometricEstimator::default()),
    };
    Ok((estimator, segmenter, matcher))
}

/// The camera the config names, as a factory the capture thread opens (and reopens) it with.
/// A replayed scene is opened once here, so a wrong folder is an input error, not a retry
/// loop; a V4L2 camera that is not plugged in yet is the capture thread's to retry.
pub fn source(config: &Config, clock: Arc<dyn Clock>) -> Result<SourceFactory, AssembleError> {
    match &config.camera.source {
        CameraSource::Replay {
            scene_dir,
            realtime,
            looping,
            ..
        } => {
            let (dir, fps, realtime, looping) =
                (scene_dir.clone(), config.camera.fps, *realtime, *looping);
            ReplaySource::open(&dir, fps, realtime, looping, clock.clone()).map_err(|error| {
                AssembleError::Camera {
                    file: config.file.clone(),
                    error,
                }
            })?;
            Ok(Box::new(move || {
                ReplaySource::open(&dir, fps, realtime, looping, clock.clone())
                    .map(|s| Box::new(s) as Box<dyn RgbdSource>)
            }))
        }
        CameraSource::V4l2(settings) => {
            let (settings, fps) = (settings.as_ref().clone(), config.camera.fps);
            // A camera that is not plugged in yet is retried with backoff (error code 1).
            Ok(Box::new(move || {
                crate::camera::v4l2::open(&settings, fps, clock.clone())
            }))
        }
    }
}

/// Part (recipe) `part` and the configured stages as one pipeline over it that stores its
/// enrollments in its state folder (the daemon's, one per recipe, and `enroll`'s).
pub fn pipeline_of(config: &Config, part: &PartConfig) -> Result<Pipeline, AssembleError> {
    let state_dir = &part.state_dir;
    let part = &part.object;
    let mesh = mesh::load(&part.mesh, part.units)?;
    let model = PoseModel::new(Arc::new(mesh), &part.symmetry);
    tracing::info!(
        "part {}: diameter {:.1} mm, symmetry {}",
        part.mesh.display(),
        model.diameter_m * 1e3,
        model.symmetry.description
    );
    let (estimator, segmenter, matcher) = stages(Some(config))?;
    tracing::info!(
        "stages: segmenter {}, matcher {}, pose {}",
        segmenter.name(),
        matcher.name(),
        estimator.name()
    );
    Ok(Pipeline::new(
        model,
        estimator,
        segmenter,
        matcher,
        config.pipeline.supervisor.clone(),
    )
    .with_store(ReferenceStore::new(state_dir)))
}
