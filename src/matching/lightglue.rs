//! The learned matcher through ONNX Runtime (DESIGN.md section 10): a keypoint extractor —
//! SuperPoint (`image` [1,1,H,W] grey 0..1 → `keypoints` i64, `scores`, `descriptors` [1,N,256])
//! or ALIKED (`image` [1,3,H,W] RGB 0..1 → `keypoints` f32, `descriptors` [1,K,128]) — and
//! LightGlue (`kpts0/1` normalised as (k − [w/2, h/2]) / (max(w, h)/2), `desc0/1` → `matches0`
//! and `mscores0`, or `matches` and `scores` in the ALIKED export). The reference's keypoints
//! are extracted once. Matches with a score of at least 0.2 go to the same RANSAC similarity
//! as the ORB path, and the same prompts come out; the depth blobs follow, as with ORB.

use std::path::Path;

use nalgebra::Point2;
use ort::session::Session;
use ort::value::{Tensor, TensorElementType as T};

use super::orb::ransac_points;
use super::{BlobMatcher, Matcher, prompts_from, then_blobs};
use crate::camera::RgbdFrame;
use crate::onnx::{self, OnnxError, RuntimeOptions, TensorSpec};
use crate::segment::Prompt;
use crate::state::Reference;

const SUPERPOINT: ([TensorSpec; 1], [TensorSpec; 3]) = (
    [TensorSpec {
        name: "image",
        ty: T::Float32,
        dims: &[1, 1, -1, -1],
    }],
    [
        TensorSpec {
            name: "keypoints",
            ty: T::Int64,
            dims: &[1, -1, 2],
        },
        TensorSpec {
            name: "scores",
            ty: T::Float32,
            dims: &[1, -1],
        },
        TensorSpec {
            name: "descriptors",
            ty: T::Float32,
            dims: &[1, -1, 256],
        },
    ],
);
const ALIKED: ([TensorSpec; 1], [TensorSpec; 3]) = (
    [TensorSpec {
        name: "image",
        ty: T::Float32,
        dims: &[1, 3, -1, -1],
    }],
    [
        TensorSpec {
            name: "keypoints",
            ty: T::Float32,
            dims: &[1, -1, 2],
        },
        TensorSpec {
            name: "scores",
            ty: T::Float32,
            dims: &[1, -1],
        },
        TensorSpec {
            name: "descriptors",
            ty: T::Float32,
            dims: &[1, -1, 128],
        },
    ],
);

fn glue_inputs(dim: i64) -> [TensorSpec; 4] {
    let d: &'static [i64] = if dim == 256 {
        &[1, -1, 256]
    } else {
        &[1, -1, 128]
    };
    [
        TensorSpec {
            name: "kpts0",
            ty: T::Float32,
            dims: &[1, -1, 2],
        },
        TensorSpec {
            name: "kpts1",
            ty: T::Float32,
            dims: &[1, -1, 2],
        },
        TensorSpec {
            name: "desc0",
            ty: T::Float32,
            dims: d,
        },
        TensorSpec {
            name: "desc1",
            ty: T::Float32,
            dims: d,
        },
    ]
}

fn glue_outputs(names: (&'static str, &'static str)) -> [TensorSpec; 2] {
    [
        TensorSpec {
            name: names.0,
            ty: T::Int64,
            dims: &[-1, 2],
        },
        TensorSpec {
            name: names.1,
            ty: T::Float32,
            dims: &[-1],
        },
    ]
}

/// Keypoints (pixels) and descriptors of one image.
struct Keypoints {
    points: Vec<Point2<f64>>,
    descriptors: Vec<f32>,
    size: (u32, u32),
}

/// SuperPoint or ALIKED + LightGlue, then the depth blobs.
pub struct LightGlueMatcher {
    extractor: Session,
    glue: Session,
    extractor_file: String,
    glue_file: String,
    rgb: bool,
    dim: usize,
    outputs: (&'static str, &'static str),
    reference: Option<(u64, Keypoints, (f64, f64))>,
    blob: BlobMatcher,
    rng: crate::rng::Rng,
    /// Least LightGlue score of a match that is used.
    pub min_score: f32,
    /// Fewest inliers for "found".
    pub min_inliers: usize,
}

impl LightGlueMatcher {
    /// Loads and checks the extractor (SuperPoint or ALIKED, told apart by their interfaces)
    /// and LightGlue.
    pub fn open(
        options: &RuntimeOptions,
        extractor: &Path,
        lightglue: &Path,
        max_blobs: usize,
    ) -> Result<Self, OnnxError> {
        let (ex, rgb, dim) =
            match onnx::open(options, extractor, &SUPERPOINT.0, &[], &SUPERPOINT.1) {
                Ok((s, _)) => (s, false, 256),
                Err(OnnxError::Interface { .. }) => {
                    let (s, _) = onnx::open(options, extractor, &ALIKED.0, &[], &ALIKED.1)
                        .map_err(|e| match e {
                            OnnxError::Interface {
                                file,
                                kind,
                                tensor,
                                expected,
                                found,
                            } => OnnxError::Interface {
                                file,
                                kind,
                                tensor,
                                expected: format!(
                                    "{expected} (neither the SuperPoint nor the ALIKED interface)"
                                ),
                                found,
                            },
                            other => other,
                        })?;
                    (s, true, 128)
                }
                Err(e) => return Err(e),
            };
        let inputs = glue_inputs(dim as i64);
        let (glue, outputs) = match onnx::open(
            options,
            lightglue,
            &inputs,
            &[],
            &glue_outputs(("matches0", "mscores0")),
        ) {
            Ok((s, _)) => (s, ("matches0", "mscores0")),
            Err(OnnxError::Interface { .. }) => {
                let (s, _) = onnx::open(
                    options,
                    lightglue,
                    &inputs,
                    &[],
                    &glue_outputs(("matches", "scores")),
                )?;
                (s, ("matches", "scores"))
            }
            Err(e) => return Err(e),
        };
        Ok(LightGlueMatcher {
            extractor: ex,
            glue,
            extractor_file: extractor.display().to_string(),
            glue_file: lightglue.display().to_string(),
            rgb,
            dim,
            outputs,
            reference: None,
            blob: BlobMatcher::new(max_blobs),
            rng: crate::rng::Rng::new(0x11_6e),
            min_score: 0.2,
            min_inliers: 6,
        })
    }

    fn extract(&mut self, img: &image::RgbImage) -> Result<Keypoints, OnnxError> {
        let (w, h) = img.dimensions();
        let n = (w * h) as usize;
        let (channels, data) = if self.rgb {
            let mut d = vec![0f32; 3 * n];
            for (i, p) in img.pixels().enumerate() {
                for c in 0..3 {
                    d[c * n + i] = p[c] as f32 / 255.0;
                }
            }
            (3, d)
        } else {
            let d = img
                .pixels()
                .map(|p| (0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32) / 255.0)
                .collect();
            (1, d)
        };
        let file = self.extractor_file.clone();
        let image = Tensor::from_array((vec![1usize, channels, h as usize, w as usize], data))
            .map_err(|e| OnnxError::run(&file, e))?;
        let out = self
            .extractor
            .run(ort::inputs!["image" => image])
            .map_err(|e| OnnxError::run(&file, e))?;
        let points: Vec<Point2<f64>> = if self.rgb {
            let (_, k) = out["keypoints"]
                .try_extract_tensor::<f32>()
                .map_err(|e| OnnxError::run(&file, e))?;
            k.chunks_exact(2)
                .map(|p| Point2::new(p[0] as f64, p[1] as f64))
                .collect()
        } else {
            let (_, k) = out["keypoints"]
                .try_extract_tensor::<i64>()
                .map_err(|e| OnnxError::run(&file, e))?;
            k.chunks_exact(2)
                .map(|p| Point2::new(p[0] as f64, p[1] as f64))
                .collect()
        };
        let (_, d) = out["descriptors"]
            .try_extract_tensor::<f32>()
            .map_err(|e| OnnxError::run(&file, e))?;
        Ok(Keypoints {
            points,
            descriptors: d.to_vec(),
            size: (w, h),
        })
    }

    fn normalised(k: &Keypoints) -> Vec<f32> {
        let (w, h) = (k.size.0 as f64, k.size.1 as f64);
        let s = w.max(h) / 2.0;
        k.points
            .iter()
            .flat_map(|p| [((p.x - w / 2.0) / s) as f32, ((p.y - h / 2.0) / s) as f32])
            .collect()
    }

    fn glue(&mut self, a: &Keypoints, b: &Keypoints) -> Result<Vec<(usize, usize)>, OnnxError> {
        let file = self.glue_file.clone();
        let t = |shape: Vec<usize>, v: Vec<f32>| {
            Tensor::from_array((shape, v)).map_err(|e| OnnxError::run(&file, e))
        };
        let (na, nb, d) = (a.points.len(), b.points.len(), self.dim);
        let out = self
            .glue
            .run(ort::inputs![
                "kpts0" => t(vec![1, na, 2], Self::normalised(a))?,
                "kpts1" => t(vec![1, nb, 2], Self::normalised(b))?,
                "desc0" => t(vec![1, na, d], a.descriptors.clone())?,
                "desc1" => t(vec![1, nb, d], b.descriptors.clone())?,
            ])
            .map_err(|e| OnnxError::run(&file, e))?;
        let (_, m) = out[self.outputs.0]
            .try_extract_tensor::<i64>()
            .map_err(|e| OnnxError::run(&file, e))?;
        let (_, s) = out[self.outputs.1]
            .try_extract_tensor::<f32>()
            .map_err(|e| OnnxError::run(&file, e))?;
        Ok(m.chunks_exact(2)
            .zip(s)
            .filter(|(p, sc)| {
                **sc >= self.min_score
                    && p[0] >= 0
                    && p[1] >= 0
                    && (p[0] as usize) < na
                    && (p[1] as usize) < nb
            })
            .map(|(p, _)| (p[0] as usize, p[1] as usize))
            .collect())
    }

    /// Prompts from the learned match alone; empty when the part is not found.
    pub fn feature_prompts(
        &mut self,
        reference: &Reference,
        frame: &RgbdFrame,
    ) -> Result<Vec<Prompt>, OnnxError> {
        let key = reference.fingerprint();
        if self.reference.as_ref().is_none_or(|r| r.0 != key) {
            let mut k = self.extract(&reference.image)?;
            // Only the part's keypoints (the reference is the part on white).
            let keep: Vec<bool> = k
                .points
                .iter()
                .map(|p| {
                    let (x, y) = (p.x.round() as u32, p.y.round() as u32);
                    x < reference.mask.width
                        && y < reference.mask.height
                        && reference.mask.get(x, y)
                })
                .collect();
            let d = self.dim;
            k.descriptors = k
                .descriptors
                .chunks_exact(d)
                .zip(&keep)
                .filter(|(_, k)| **k)
                .flat_map(|(c, _)| c.to_vec())
                .collect();
            k.points = k
                .points
                .iter()
                .zip(&keep)
                .filter(|(_, k)| **k)
                .map(|(p, _)| *p)
                .collect();
            let centre = reference
                .mask
                .most_interior_point()
                .map_or((0.0, 0.0), |(x, y)| (x as f64, y as f64));
            self.reference = Some((key, k, centre));
        }
        let frame_keys = self.extract(&frame.color)?;
        let (_, reference_keys, centre) = self.reference.take().expect("prepared above");
        let matches = self.glue(&reference_keys, &frame_keys);
        let centre_copy = centre;
        self.reference = Some((key, reference_keys, centre));
        let matches = matches?;
        let reference_points = &self.reference.as_ref().expect("kept").1.points;
        let tol = vec![4.0; frame_keys.points.len()];
        let Some((sim, inliers)) = ransac_points(
            reference_points,
            &frame_keys.points,
            &tol,
            &matches,
            &mut self.rng,
        ) else {
            return Ok(Vec::new());
        };
        if inliers.len() < self.min_inliers || inliers.len() * 4 < matches.len() {
            return Ok(Vec::new());
        }
        let points: Vec<Point2<f64>> = inliers.iter().map(|m| frame_keys.points[m.1]).collect();
        Ok(prompts_from(&sim, centre_copy, &points, frame))
    }
}

impl Matcher for LightGlueMatcher {
    fn name(&self) -> &'static str {
        if self.rgb {
            "aliked+lightglue"
        } else {
            "superpoint+lightglue"
        }
    }

    fn locate(
        &mut self,
        reference: Option<&Reference>,
        frame: &RgbdFrame,
        diameter_m: f64,
        hint: Option<(f64, f64)>,
    ) -> Vec<Prompt> {
        let first = match reference.map(|r| self.feature_prompts(r, frame)) {
            Some(Ok(p)) => p,
            Some(Err(e)) => {
                tracing::warn!("lightglue: {e}");
                Vec::new()
            }
            None => Vec::new(),
        };
        then_blobs(first, &mut self.blob, reference, frame, diameter_m, hint)
    }
}
