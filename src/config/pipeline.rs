//! `[pipeline]`: which implementation each stage uses (and its model files), the ONNX
//! Runtime settings, and the supervisor's thresholds.

use std::path::PathBuf;
use std::time::Duration;

use super::ConfigError;
use super::check::Checker;
use super::raw::RawPipeline;
use crate::onnx::{Provider, RuntimeOptions};
use crate::pipeline::Settings;

/// The segmenter.
#[derive(Clone, Debug, PartialEq)]
pub enum SegmenterChoice {
    /// RGB-D region growing (no weights).
    Classical,
    /// SAM2 through ONNX Runtime (`segmenter = "onnx"`).
    Sam2 {
        /// `sam2_encoder`.
        encoder: PathBuf,
        /// `sam2_decoder`.
        decoder: PathBuf,
    },
}

/// The matcher.
#[derive(Clone, Debug, PartialEq)]
pub enum MatcherChoice {
    /// ORB + depth blobs (no weights).
    Classical,
    /// A keypoint extractor (SuperPoint or ALIKED) and LightGlue (`matcher = "onnx"`).
    LightGlue {
        /// `matcher_extractor`.
        extractor: PathBuf,
        /// `matcher_lightglue`.
        lightglue: PathBuf,
    },
    /// The fused SuperPoint + LightGlue pipeline export (`matcher_fused`).
    Fused(PathBuf),
}

/// The pose estimator.
#[derive(Clone, Debug, PartialEq)]
pub enum PoseChoice {
    /// Hypotheses + ICP + render-and-compare (no weights).
    Classical,
    /// FoundationPose's refiner and scorer through ONNX Runtime (`pose = "onnx"`).
    FoundationPose {
        /// `fp_refiner`.
        refiner: PathBuf,
        /// `fp_scorer`.
        scorer: PathBuf,
        /// `fp_max_batch`: most hypotheses per refiner run.
        max_batch: usize,
    },
}

/// `[pipeline]`, checked.
#[derive(Clone, Debug, PartialEq)]
pub struct PipelineConfig {
    /// The segmenter.
    pub segmenter: SegmenterChoice,
    /// The matcher.
    pub matcher: MatcherChoice,
    /// The pose estimator.
    pub pose: PoseChoice,
    /// ONNX Runtime settings for the onnx stages.
    pub onnx: RuntimeOptions,
    /// The supervisor's thresholds.
    pub supervisor: Settings,
}

impl PipelineConfig {
    /// Whether any stage runs through ONNX Runtime.
    pub fn uses_onnx(&self) -> bool {
        self.segmenter != SegmenterChoice::Classical
            || self.matcher != MatcherChoice::Classical
            || self.pose != PoseChoice::Classical
    }
}

const S: &str = "pipeline";

pub(super) fn check(ck: &Checker, p: &RawPipeline) -> Result<PipelineConfig, ConfigError> {
    let onnx_stage = |key: &str, v: &Option<String>| -> Result<bool, ConfigError> {
        Ok(ck.choice(S, key, v.as_deref(), &["classical", "onnx"])? == "onnx")
    };
    // The model files an onnx stage needs: the key present, the file there.
    let need = |stage: &str, what: &str, key: &str, v: &Option<PathBuf>| {
        let v = v
            .as_ref()
            .ok_or_else(|| ck.err(S, key, format!("{stage} = \"onnx\" needs the {what} files")))?;
        ck.existing(S, key, v)
    };

    let segmenter = if onnx_stage("segmenter", &p.segmenter)? {
        let what = "SAM2 encoder and decoder";
        SegmenterChoice::Sam2 {
            encoder: need("segmenter", what, "sam2_encoder", &p.sam2_encoder)?,
            decoder: need("segmenter", what, "sam2_decoder", &p.sam2_decoder)?,
        }
    } else {
        SegmenterChoice::Classical
    };
    // The learned matcher: the fused pipeline export alone, or extractor + LightGlue.
    let matcher = match (onnx_stage("matcher", &p.matcher)?, &p.matcher_fused) {
        (false, _) => MatcherChoice::Classical,
        (true, Some(f)) => {
            if p.matcher_extractor.is_some() || p.matcher_lightglue.is_some() {
                return Err(ck.err(
                    S,
                    "matcher_fused",
                    "give matcher_fused or matcher_extractor + matcher_lightglue, not both",
                ));
            }
            MatcherChoice::Fused(ck.existing(S, "matcher_fused", f)?)
        }
        (true, None) => {
            let what = "keypoint extractor and LightGlue (or matcher_fused)";
            MatcherChoice::LightGlue {
                extractor: need("matcher", what, "matcher_extractor", &p.matcher_extractor)?,
                lightglue: need("matcher", what, "matcher_lightglue", &p.matcher_lightglue)?,
            }
        }
    };
    let max_batch = ck.in_range(
        S,
        "fp_max_batch",
        p.fp_max_batch.unwrap_or(64) as f64,
        1.0,
        4096.0,
    )? as usize;
    let pose = if onnx_stage("pose", &p.pose)? {
        let what = "FoundationPose refiner and scorer";
        PoseChoice::FoundationPose {
            refiner: need("pose", what, "fp_refiner", &p.fp_refiner)?,
            scorer: need("pose", what, "fp_scorer", &p.fp_scorer)?,
            max_batch,
        }
    } else {
        PoseChoice::Classical
    };

    let provider: Provider = p
        .execution_provider
        .as_deref()
        .unwrap_or("cpu")
        .parse()
        .map_err(|e| ck.err(S, "execution_provider", e))?;
    let fallback = ck.choice(
        S,
        "provider_fallback",
        p.provider_fallback.as_deref(),
        &["warn", "fail"],
    )?;
    let onnx = RuntimeOptions {
        library: p
            .onnxruntime
            .as_ref()
            .map(|l| ck.existing(S, "onnxruntime", l))
            .transpose()?,
        provider,
        fallback_to_cpu: fallback == "warn",
        threads: p.onnx_threads.unwrap_or(0),
    };

    Ok(PipelineConfig {
        segmenter,
        matcher,
        pose,
        onnx,
        supervisor: supervisor(ck, p)?,
    })
}

/// The supervisor's thresholds the file may set; the rest, and every default, are
/// [`Settings::default`]'s.
fn supervisor(ck: &Checker, p: &RawPipeline) -> Result<Settings, ConfigError> {
    let d = Settings::default();
    let memory_s = ck.in_range(
        S,
        "memory_s",
        p.memory_s.unwrap_or(d.memory.as_secs_f64()),
        0.0,
        3600.0,
    )?;
    Ok(Settings {
        tau: ck.in_range(S, "tau", p.tau.unwrap_or(d.tau), 0.01, 2.0)?,
        sigma_m: ck.in_range(S, "sigma_m", p.sigma_m.unwrap_or(d.sigma_m), 1e-4, 1.0)?,
        alpha: ck.in_range(S, "alpha", p.alpha.unwrap_or(d.alpha), 0.05, 1.0)?,
        memory: Duration::from_secs_f64(memory_s),
        search_duty: ck.in_range(
            S,
            "search_duty",
            p.search_duty.unwrap_or(d.search_duty),
            0.01,
            1.0,
        )?,
        search_burst: Duration::from_secs_f64(ck.in_range(
            S,
            "search_burst_s",
            p.search_burst_s.unwrap_or(d.search_burst.as_secs_f64()),
            0.0,
            3600.0,
        )?),
        loss_quality: ck.in_range(
            S,
            "loss_quality",
            p.loss_quality.unwrap_or(d.loss_quality),
            0.0,
            1.0,
        )?,
        verify_register: crate::pose::verify::Thresholds {
            min_confidence: ck.in_range(
                S,
                "accept_confidence",
                p.accept_confidence
                    .unwrap_or(d.verify_register.min_confidence),
                0.0,
                1.0,
            )?,
            ..d.verify_register
        },
        ..d
    })
}
