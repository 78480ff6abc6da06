//! The learned matcher through ONNX Runtime (DESIGN.md section 10): a keypoint extractor —
//! SuperPoint (`image` [1,1,H,W] grey 0..1 → `keypoints` i64, `scores`, `descriptors` [1,N,256])
//! or ALIKED (`image` [1,3,H,W] RGB 0..1 → `keypoints` f32, `descriptors` [1,K,128]) — and
//! LightGlue (`kpts0/1` normalised as (k − [w/2, h/2]) / (max(w, h)/2), `desc0/1` → `matches0`
//! and `mscores0`, or `matches` and `scores` in the ALIKED export). The reference's keypoints
//! are extracted once. Matches with a score of at least 0.2 go to the same RANSAC similarity
//! as the ORB path, and the same prompts come out; the depth blobs follow, as with ORB.
//!
//! Where the match runs depends on the part's size in the reference. A part at least
//! [`WHOLE_FRAME_PX`] across is matched against the whole frame, as in the seed paper. A
//! smaller one (a 22 mm gear at 0.45 m is 30 px) has too few keypoints among a textured
//! table's at native resolution, so both sides are matched as [`VIEW_PX`]-pixel square views:
//! the reference around its mask, and the frame around each part-sized depth blob, the window
//! scaled by the blob's depth so the part has the reference's size in both views. The best
//! candidate by RANSAC inliers is the match; a similarity whose scale is far from 1 (the views
//! are depth-normalised) is refused.

use std::path::Path;

use nalgebra::Point2;
use ort::session::Session;
use ort::value::Tensor;

mod interface;
mod views;

use interface::{ALIKED, FUSED, SUPERPOINT, glue_inputs, glue_outputs};

use super::orb::{ANY_SCALE, Similarity, ransac_points};
use super::{BlobMatcher, Matcher, prompts_from, then_blobs};
use crate::frame::RgbdFrame;
use crate::imaging::{Mask, SquareView};
use crate::onnx::{self, OnnxError, RuntimeOptions};
use crate::reference::Reference;
use crate::segment::Prompt;

/// Parts at least this many pixels across in the reference are matched in the whole frame.
pub const WHOLE_FRAME_PX: u32 = 96;
/// Side of the square views smaller parts are matched in, pixels.
pub const VIEW_PX: u32 = 256;
/// The reference's view is this many times the part's extent ...
const VIEW_MARGIN: f64 = 1.5;
/// ... a candidate's this many (more context: a blob of touching parts is centred between
/// them), at the same pixels per metre.
const CANDIDATE_MARGIN: f64 = 2.0;
/// Scales a match between depth-normalised views may have (depth noise, a different tilt).
const DEPTH_SCALES: std::ops::RangeInclusive<f64> = 0.88..=1.15;
/// RANSAC inlier distance in the views, as a share of the part's extent there (a similarity
/// does not model a different tilt exactly).
const VIEW_INLIER: f64 = 0.06;

/// Keypoints (pixels) and descriptors of one image.
struct Keypoints {
    points: Vec<Point2<f64>>,
    descriptors: Vec<f32>,
    size: (u32, u32),
}

/// The reference as matched: keypoints on the part (in the whole image or in its view).
struct Prepared {
    key: u64,
    keys: Keypoints,
    /// The reference's interior point, in the keypoints' coordinates.
    centre: (f64, f64),
    /// The view the keypoints are in; `None`: the whole image.
    view: Option<SquareView>,
    /// Focal length over depth at enrollment (pixels per metre), when the pose is known.
    f_over_z: Option<f64>,
    /// The view's margin around the part (candidates are cut with [`CANDIDATE_MARGIN`]).
    margin: f64,
    /// For the fused model: the reference image (or view) it is paired with, and the part's
    /// pixels in it (matches off the part are dropped).
    fused: Option<(image::RgbImage, Mask)>,
}

/// Keypoints of the reference and of an image, and the matches between them (indices).
type PointMatches = (Vec<Point2<f64>>, Vec<Point2<f64>>, Vec<(usize, usize)>);

/// A match: the similarity from the reference's keypoint coordinates and the inliers' points.
type Found = (Similarity, Vec<Point2<f64>>);

/// SuperPoint or ALIKED + LightGlue, then the depth blobs.
pub struct LightGlueMatcher {
    /// The extractor, or the fused pipeline model.
    extractor: Session,
    /// LightGlue; `None` with the fused export (it matches inside `extractor`).
    glue: Option<Session>,
    extractor_file: String,
    glue_file: String,
    rgb: bool,
    dim: usize,
    outputs: (&'static str, &'static str),
    reference: Option<Prepared>,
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
        Ok(Self::with(
            (ex, extractor),
            Some((glue, lightglue)),
            rgb,
            dim,
            outputs,
            max_blobs,
        ))
    }

    /// The matcher around loaded sessions (and the files they came from), with the defaults.
    fn with(
        extractor: (Session, &Path),
        glue: Option<(Session, &Path)>,
        rgb: bool,
        dim: usize,
        outputs: (&'static str, &'static str),
        max_blobs: usize,
    ) -> Self {
        let extractor_file = extractor.1.display().to_string();
        let glue_file = glue
            .as_ref()
            .map_or(extractor_file.clone(), |g| g.1.display().to_string());
        LightGlueMatcher {
            extractor: extractor.0,
            glue: glue.map(|g| g.0),
            extractor_file,
            glue_file,
            rgb,
            dim,
            outputs,
            reference: None,
            blob: BlobMatcher::new(max_blobs),
            rng: crate::rng::Rng::new(0x11_6e),
            min_score: 0.2,
            min_inliers: 6,
        }
    }

    /// Loads and checks the fused SuperPoint + LightGlue pipeline export (`images` [2B,1,H,W]
    /// → `keypoints` i64 [2B,K,2], `matches` i64 [M,3] as (pair, index 0, index 1), `mscores`).
    pub fn open_fused(
        options: &RuntimeOptions,
        model: &Path,
        max_blobs: usize,
    ) -> Result<Self, OnnxError> {
        let (session, _) = onnx::open(options, model, &FUSED.0, &[], &FUSED.1)?;
        Ok(Self::with(
            (session, model),
            None,
            false,
            256,
            ("matches", "mscores"),
            max_blobs,
        ))
    }

    /// The image as the extractor's input: RGB or grey, 0..1, CHW.
    fn pixels(img: &image::RgbImage, rgb: bool) -> (usize, Vec<f32>) {
        let n = (img.width() * img.height()) as usize;
        if rgb {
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
        }
    }

    /// The fused model on the reference image and `img` (same size): both images' keypoints
    /// and the matches whose reference keypoint is on the part.
    fn fused_matches(
        &mut self,
        reference: &image::RgbImage,
        part: &Mask,
        img: &image::RgbImage,
    ) -> Result<PointMatches, OnnxError> {
        let file = self.extractor_file.clone();
        if reference.dimensions() != img.dimensions() {
            return Err(OnnxError::Model {
                file,
                reason: format!(
                    "the fused model pairs images of one size: reference {:?}, frame {:?}",
                    reference.dimensions(),
                    img.dimensions()
                ),
            });
        }
        let (w, h) = img.dimensions();
        let (_, mut data) = Self::pixels(reference, false);
        data.extend(Self::pixels(img, false).1);
        let images = Tensor::from_array((vec![2usize, 1, h as usize, w as usize], data))
            .map_err(|e| OnnxError::run(&file, e))?;
        let out = self
            .extractor
            .run(ort::inputs!["images" => images])
            .map_err(|e| OnnxError::run(&file, e))?;
        let (shape, k) = out["keypoints"]
            .try_extract_tensor::<i64>()
            .map_err(|e| OnnxError::run(&file, e))?;
        let per = shape.get(1).copied().unwrap_or(0).max(0) as usize;
        let points = |i: usize| -> Vec<Point2<f64>> {
            k[i * per * 2..(i + 1) * per * 2]
                .chunks_exact(2)
                .map(|p| Point2::new(p[0] as f64, p[1] as f64))
                .collect()
        };
        let (a, b) = (points(0), points(1));
        let (_, m) = out["matches"]
            .try_extract_tensor::<i64>()
            .map_err(|e| OnnxError::run(&file, e))?;
        let (_, sc) = out["mscores"]
            .try_extract_tensor::<f32>()
            .map_err(|e| OnnxError::run(&file, e))?;
        let on_part =
            |p: &Point2<f64>| p.x >= 0.0 && p.y >= 0.0 && part.get(p.x as u32, p.y as u32);
        let matches = m
            .chunks_exact(3)
            .zip(sc)
            .filter(|(r, s)| **s >= self.min_score && r[0] == 0 && r[1] >= 0 && r[2] >= 0)
            .map(|(r, _)| (r[1] as usize, r[2] as usize))
            .filter(|&(i, j)| i < a.len() && j < b.len() && on_part(&a[i]))
            .collect();
        Ok((a, b, matches))
    }

    fn extract(&mut self, img: &image::RgbImage) -> Result<Keypoints, OnnxError> {
        let (w, h) = img.dimensions();
        let (channels, data) = Self::pixels(img, self.rgb);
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
        let glue = self
            .glue
            .as_mut()
            .expect("LightGlue of the two-model export");
        let out = glue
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

    /// Extracts the reference's keypoints on the part (once per reference).
    fn prepare(&mut self, reference: &Reference) -> Result<(), OnnxError> {
        let key = reference.fingerprint();
        if self.reference.as_ref().is_some_and(|r| r.key == key) {
            return Ok(());
        }
        let mask = reference.mask();
        let Some([x0, y0, bw, bh]) = mask.bbox() else {
            self.reference = None;
            return Ok(());
        };
        let extent = bw.max(bh);
        let interior = mask
            .most_interior_point()
            .map_or((0.0, 0.0), |(x, y)| (x as f64, y as f64));
        let f_over_z = match (&reference.pose(), &reference.intrinsics()) {
            (Some(p), Some(k)) if p.translation().z > 0.0 => Some(k.fx / p.translation().z),
            _ => None,
        };
        // The fused model pairs the reference with each candidate window at one size, so
        // its view has the candidates' margin.
        let fused = self.glue.is_none();
        let margin = if fused { CANDIDATE_MARGIN } else { VIEW_MARGIN };
        let (img, view, centre) = if extent >= WHOLE_FRAME_PX {
            (reference.image().clone(), None, interior)
        } else {
            let side = (extent as f64 * margin).max(8.0);
            let size = (VIEW_PX as f64 * margin / VIEW_MARGIN).round() as u32;
            let view = SquareView {
                cx: x0 as f64 + bw as f64 / 2.0,
                cy: y0 as f64 + bh as f64 / 2.0,
                side,
                size,
            };
            (
                view.cut(reference.image()),
                Some(view),
                view.to_view(interior),
            )
        };
        // Only the part's keypoints (the reference is the part on white).
        let on_part = |x: f64, y: f64| {
            let (x, y) = match view {
                Some(v) => v.to_source((x, y)),
                None => (x, y),
            };
            let (x, y) = (x.round(), y.round());
            x >= 0.0 && y >= 0.0 && mask.get(x as u32, y as u32)
        };
        let (keys, fused) = if fused {
            let mut part = Mask::new(img.width(), img.height());
            for y in 0..img.height() {
                for x in 0..img.width() {
                    part.data[(y * img.width() + x) as usize] = on_part(x as f64, y as f64);
                }
            }
            let empty = Keypoints {
                points: Vec::new(),
                descriptors: Vec::new(),
                size: img.dimensions(),
            };
            (empty, Some((img, part)))
        } else {
            let mut keys = self.extract(&img)?;
            let keep: Vec<bool> = keys.points.iter().map(|p| on_part(p.x, p.y)).collect();
            let d = self.dim;
            keys.descriptors = keys
                .descriptors
                .chunks_exact(d)
                .zip(&keep)
                .filter(|(_, k)| **k)
                .flat_map(|(c, _)| c.to_vec())
                .collect();
            keys.points = keys
                .points
                .iter()
                .zip(&keep)
                .filter(|(_, k)| **k)
                .map(|(p, _)| *p)
                .collect();
            (keys, None)
        };
        self.reference = Some(Prepared {
            key,
            keys,
            centre,
            view,
            f_over_z,
            margin,
            fused,
        });
        Ok(())
    }

    /// Matches the prepared reference against `img`; the similarity (reference → `img`
    /// coordinates) and its inliers' points, when found. `scales` bounds the similarity's
    /// scale, `tol_px` is the RANSAC inlier distance in `img` pixels.
    fn match_image(
        &mut self,
        img: &image::RgbImage,
        scales: std::ops::RangeInclusive<f64>,
        tol_px: f64,
    ) -> Result<Option<Found>, OnnxError> {
        let prepared = self.reference.take().expect("prepared");
        let result = match &prepared.fused {
            Some((reference, part)) => self.fused_matches(reference, part, img),
            None => self.extract(img).and_then(|keys| {
                let m = self.glue(&prepared.keys, &keys)?;
                Ok((prepared.keys.points.clone(), keys.points, m))
            }),
        };
        self.reference = Some(prepared);
        let (reference_points, points, matches) = result?;
        let tol = vec![tol_px; points.len()];
        let Some((sim, inliers)) = ransac_points(
            &reference_points,
            &points,
            &tol,
            &matches,
            scales,
            &mut self.rng,
        ) else {
            return Ok(None);
        };
        tracing::debug!(
            "lightglue: {} matches, {} inliers, scale {:.2}",
            matches.len(),
            inliers.len(),
            sim.scale
        );
        if inliers.len() < self.min_inliers || inliers.len() * 4 < matches.len() {
            return Ok(None);
        }
        Ok(Some((sim, inliers.iter().map(|m| points[m.1]).collect())))
    }

    /// [`Self::feature_prompts`], an ONNX failure logged as "not found".
    fn learned(
        &mut self,
        reference: &Reference,
        frame: &RgbdFrame,
        blobs: &[Prompt],
        diameter_m: f64,
    ) -> Vec<Prompt> {
        self.feature_prompts(reference, frame, blobs, diameter_m)
            .unwrap_or_else(|e| {
                tracing::warn!("lightglue: {e}");
                Vec::new()
            })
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
        let blobs = self.blob.locate(reference, frame, diameter_m, hint);
        let first = match reference {
            Some(r) => self.learned(r, frame, &blobs, diameter_m),
            None => Vec::new(),
        };
        then_blobs(first, blobs)
    }

    fn fit_part(&mut self, least_area_fraction: f64) {
        self.blob.fit_part(least_area_fraction);
    }

    fn appearance(
        &mut self,
        reference: &Reference,
        frame: &RgbdFrame,
        diameter_m: f64,
    ) -> Option<Vec<Prompt>> {
        let blobs = self.blob.locate(Some(reference), frame, diameter_m, None);
        Some(self.learned(reference, frame, &blobs, diameter_m))
    }
}

#[cfg(test)]
mod tests {
    use super::views::view_similarity;
    use super::*;

    #[test]
    fn view_coordinates_round_trip_and_the_view_similarity_agrees() {
        let view = SquareView {
            cx: 293.0,
            cy: 218.0,
            side: 45.0,
            size: VIEW_PX,
        };
        let sim = view_similarity(view);
        for p in [(0.0, 0.0), (127.5, 127.5), (12.0, 250.0)] {
            let (x, y) = view.to_source(p);
            let back = view.to_view((x, y));
            assert!((back.0 - p.0).abs() < 1e-9 && (back.1 - p.1).abs() < 1e-9);
            let q = sim.apply(&Point2::new(p.0, p.1));
            assert!((q.x - x).abs() < 1e-9 && (q.y - y).abs() < 1e-9);
        }
        // The view's centre is the window's centre: pixel-index 127.5 is continuous 128.
        let c = view.to_source((127.5, 127.5));
        assert!(
            (c.0 - 292.5).abs() < 1e-9 && (c.1 - 217.5).abs() < 1e-9,
            "{c:?}"
        );
    }
}
