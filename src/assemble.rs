//! The composition root: everything the daemon, `enroll`, `eval` and `check-config` build from
//! a checked config, in one place — the stages, the supervisor's settings, the pipeline over
//! the part, and the camera. The modules it assembles do not read the config themselves.

use std::path::PathBuf;
use std::sync::Arc;

use thiserror::Error;

use crate::camera::replay::ReplaySource;
use crate::camera::{CameraError, Clock, RgbdSource, SourceFactory};
use crate::config::{CameraSource, Config, MatcherModels};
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
    /// A V4L2 camera without `camera.intrinsics`.
    #[error("{}: camera.intrinsics is required for v4l2", .0.display())]
    NoIntrinsics(PathBuf),
}

/// The stages the config asks for: the pose estimator, the segmenter (the classical RGB-D
/// one, or SAM2 through ONNX Runtime with `segmenter = "onnx"`) and the matcher (ORB + depth
/// blobs, or SuperPoint/ALIKED + LightGlue with `matcher = "onnx"`); the pose estimator is the
/// geometric one or FoundationPose with `pose = "onnx"`. Without a config, the classical ones.
pub fn stages(config: Option<&Config>) -> Result<Stages, crate::onnx::OnnxError> {
    let segmenter: Box<dyn Segmenter> = match config.and_then(|c| c.sam2.as_ref().map(|s| (c, s))) {
        Some((c, (encoder, decoder))) => Box::new(crate::segment::sam2::Sam2Segmenter::open(
            &c.onnx, encoder, decoder,
        )?),
        None => Box::new(crate::segment::DepthSegmenter::default()),
    };
    let matcher: Box<dyn Matcher> = match config.and_then(|c| c.lightglue.as_ref().map(|m| (c, m)))
    {
        Some((
            c,
            MatcherModels::Separate {
                extractor,
                lightglue,
            },
        )) => Box::new(crate::matching::lightglue::LightGlueMatcher::open(
            &c.onnx, extractor, lightglue, 3,
        )?),
        Some((c, MatcherModels::Fused(model))) => Box::new(
            crate::matching::lightglue::LightGlueMatcher::open_fused(&c.onnx, model, 3)?,
        ),
        None => Box::new(crate::matching::ReferenceMatcher::new(3)),
    };
    let estimator: Box<dyn PoseEstimator> =
        match config.and_then(|c| c.foundationpose.as_ref().map(|m| (c, m))) {
            Some((c, (refiner, scorer, batch))) => {
                let mut fp = crate::pose::foundationpose::FoundationPoseEstimator::open(
                    &c.onnx, refiner, scorer,
                )?;
                fp.max_batch = *batch;
                Box::new(fp)
            }
            None => Box::new(crate::pose::GeometricEstimator::default()),
        };
    Ok((estimator, segmenter, matcher))
}

/// The supervisor's thresholds of a checked config (the rest keep their defaults).
pub fn settings(c: &Config) -> Settings {
    Settings {
        tau: c.tau,
        sigma_m: c.sigma_m,
        alpha: c.alpha,
        memory: c.memory,
        search_duty: c.search_duty,
        loss_quality: c.loss_quality,
        ..Settings::default()
    }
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
        CameraSource::V4l2 {
            device,
            depth_device,
            format,
            depth_scale_m,
        } => {
            let k = config
                .camera
                .intrinsics
                .ok_or_else(|| AssembleError::NoIntrinsics(config.file.clone()))?;
            let (w, h) = config.camera.size.unwrap_or((640, 480));
            let intrinsics = crate::geometry::Intrinsics::new(k[0], k[1], k[2], k[3], w, h);
            let (device, depth_device, format) =
                (device.clone(), depth_device.clone(), format.clone());
            let (size, fps, scale) = (config.camera.size, config.camera.fps, *depth_scale_m);
            // A camera that is not plugged in yet is retried with backoff (error code 1).
            Ok(Box::new(move || {
                crate::camera::v4l2::open(
                    &device,
                    &depth_device,
                    &format,
                    size,
                    fps,
                    scale,
                    intrinsics,
                    clock.clone(),
                )
            }))
        }
    }
}

/// The part and the configured stages as one pipeline that stores its enrollments in the
/// state directory (the daemon's and `enroll`'s).
pub fn pipeline(config: &Config) -> Result<Pipeline, AssembleError> {
    let mesh = mesh::load(&config.mesh, config.units)?;
    let model = PoseModel::new(Arc::new(mesh), &config.symmetry);
    tracing::info!(
        "part {}: diameter {:.1} mm, symmetry {}",
        config.mesh.display(),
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
    Ok(
        Pipeline::new(model, estimator, segmenter, matcher, settings(config))
            .with_store(ReferenceStore::new(&config.state_dir)),
    )
}
