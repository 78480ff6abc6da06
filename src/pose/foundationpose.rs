//! The FoundationPose estimator through ONNX Runtime (DESIGN.md section 10): the refiner and
//! the scorer of the Isaac ROS export (`input1` rendered, `input2` observed, NHWC
//! [N,160,160,6]) or the `render_input` / `transf_input` naming variant.
//!
//! Inputs. For each hypothesis a square window around the projected model centre, of half-side
//! diameter × ratio / 2 (1.2 refiner, 1.1 scorer), is rendered at 160×160 with the shared
//! renderer (colour lit at the vertices, as FoundationPose's own renderer lights it, and
//! camera-frame XYZ) and cut from the frame the same way (colour and back-projected depth,
//! nearest pixel); channels are RGB/255 then XYZ as (xyz − c) / (d/2)
//! with c the hypothesis' model centre in the camera, zeroed where z < 0.001 or a coordinate
//! reaches ±2. Update: `output1` × d/2 moves the centre, `output2` turns the part about its
//! centre: R ← exp(tanh(out) · 0.3491)ᵀ · R. Registration: the classical path's hypotheses
//! (icosphere × in-plane turns under the part's symmetry, centred on the mask's box at the
//! median depth), 5 refinement iterations, all refined hypotheses scored in one batch (the
//! scorer's logits are relative within a batch), the best kept; tracking: 2 iterations from
//! the prediction. The confidence handed to the supervisor is the render-and-compare score of
//! [`super::score`] (0..1, the same scale as the classical path), not the logit.

use std::path::Path;

use nalgebra::{Point3, UnitQuaternion, Vector3};
use ort::session::Session;
use ort::value::{TensorElementType as T, TensorRef};

use super::score::Silhouette;
use super::{Candidate, NoPose, PoseEstimator, PoseModel, Tracked, hypotheses, observe, score};
use crate::frame::RgbdFrame;
use crate::geometry::PoseCo;
use crate::imaging::Mask;
use crate::onnx::{self, OnnxError, RuntimeOptions, TensorSpec};
use crate::render::{CropWindow, RenderOptions, RenderOutput, Renderer, SceneObject};

/// Crop side, pixels.
pub const CROP: u32 = 160;
const CROP_DIMS: &[i64] = &[-1, 160, 160, 6];

/// The refiner and the scorer.
pub struct FoundationPoseEstimator {
    refiner: Session,
    scorer: Session,
    refiner_file: String,
    scorer_file: String,
    names: (&'static str, &'static str),
    scorer_names: (&'static str, &'static str),
    renderer: Renderer,
    /// The networks' inputs of the last batch (buffers kept between batches).
    crops: CropInputs,
    /// Refinement iterations at registration.
    pub register_iterations: u32,
    /// Refinement iterations per tracked frame.
    pub track_iterations: u32,
    /// Most hypotheses per refiner batch (memory bound; the scorer sees all at once).
    pub max_batch: usize,
    /// Least confidence for a registration.
    pub accept_score: f64,
    /// Threads that render the crops (default: the machine's cores).
    pub threads: usize,
}

/// The networks' inputs for a batch of poses: the rendered and the observed crops, NHWC
/// `[poses.len(), 160, 160, 6]` each (see the module's doc). The estimator keeps one and
/// rebuilds it for every batch: 252 hypotheses are 2 × 155 MB, which a fresh allocation pays
/// for again in page faults (about as long as rendering them), so the buffers are kept and
/// every value is overwritten.
#[derive(Debug, Default)]
pub struct CropInputs {
    /// The rendered crops (RGB + XYZ of the part under each pose).
    pub rendered: Vec<f32>,
    /// The frame's crops cut around each pose's window.
    pub observed: Vec<f32>,
}

impl CropInputs {
    /// Builds the inputs for `poses` on `threads` threads (each takes the next pose as it
    /// finishes one, with its own [`CropScratch`]). A pose behind the camera gets zeros.
    pub fn build(
        &mut self,
        frame: &RgbdFrame,
        model: &PoseModel,
        poses: &[PoseCo],
        ratio: f64,
        threads: usize,
    ) {
        let len = (CROP * CROP) as usize * 6;
        // Kept values are overwritten: `resize` writes only the ones it adds.
        self.rendered.resize(poses.len() * len, 0.0);
        self.observed.resize(poses.len() * len, 0.0);
        let outputs = self
            .rendered
            .chunks_mut(len)
            .zip(self.observed.chunks_mut(len));
        let one = |scratch: &mut CropScratch, pose: &PoseCo, (r, o): (&mut [f32], &mut [f32])| {
            let k = &frame.intrinsics;
            let Some(win) = CropWindow::around(k, pose, &model.center, model.diameter_m, ratio)
            else {
                r.fill(0.0);
                o.fill(0.0);
                return;
            };
            let c = pose.transform_point(&model.center).cast::<f32>();
            render_crop(scratch, frame, model, pose, &win, &c, ratio, r);
            if scratch.observed_at != Some((win, c)) {
                observe_crop(frame, &win, &c, model.diameter_m, &mut scratch.observed);
                scratch.observed_at = Some((win, c));
            }
            o.copy_from_slice(&scratch.observed);
        };
        let scratch = || CropScratch {
            renderer: Renderer::new(),
            out: None,
            observed_at: None,
            observed: vec![0.0; len],
        };
        crate::parallel::for_each_out(poses, outputs, threads, scratch, one);
    }

    /// Both as tensors of `n` poses, views of the buffers.
    fn tensors(&self, n: usize) -> Result<(TensorRef<'_, f32>, TensorRef<'_, f32>), ort::Error> {
        let shape = [n, CROP as usize, CROP as usize, 6];
        Ok((
            TensorRef::from_array_view((shape, &self.rendered[..]))?,
            TensorRef::from_array_view((shape, &self.observed[..]))?,
        ))
    }
}

/// What one thread of [`CropInputs::build`] keeps between its crops.
struct CropScratch {
    renderer: Renderer,
    /// The render's output (allocated on first use, then reused).
    out: Option<RenderOutput>,
    /// The window and model centre of the last observed crop cut, which is `observed`: the
    /// hypotheses of a registration share one translation, so their observed crops are one.
    observed_at: Option<(CropWindow, Point3<f32>)>,
    observed: Vec<f32>,
}

/// `(xyz − c) / (d/2)`, zeroed where z < 0.001 or a coordinate reaches ±2, after the colour:
/// one pixel of a crop (see the module's doc).
fn put(dst: &mut [f32], rgb: [f32; 3], xyz: [f32; 3], c: &Point3<f32>, inv_half_d: f32) {
    dst[..3].copy_from_slice(&rgb);
    let v = [
        (xyz[0] - c.x) * inv_half_d,
        (xyz[1] - c.y) * inv_half_d,
        (xyz[2] - c.z) * inv_half_d,
    ];
    let kept = xyz[2] >= 0.001 && v.iter().all(|a| a.abs() < 2.0);
    dst[3..].copy_from_slice(if kept { &v } else { &[0.0; 3] });
}

/// The rendered crop of one pose in window `win` into `rendered` (160 × 160 × 6, every value
/// written); `c` is the model centre in the camera.
#[allow(clippy::too_many_arguments)]
fn render_crop(
    scratch: &mut CropScratch,
    frame: &RgbdFrame,
    model: &PoseModel,
    pose: &PoseCo,
    win: &CropWindow,
    c: &Point3<f32>,
    ratio: f64,
    rendered: &mut [f32],
) {
    let k = &frame.intrinsics;
    let kc = win.intrinsics(k, CROP);
    // The level of detail for what the crops resolve at the part's nearest depth: a crop
    // pixel, or the frame's where the window is smaller than 160 source pixels (the observed
    // crop, cut nearest, then shows no finer detail than the frame's pixels).
    let half_d = (model.diameter_m / 2.0) as f32;
    let zc = c.z as f64;
    let near = zc - half_d as f64;
    let crop_pixel_m = model.diameter_m * ratio / CROP as f64 * near / zc;
    let frame_pixel_m = near / k.fx.max(k.fy);
    let mesh = model.mesh_for_pixel(crop_pixel_m.max(frame_pixel_m));
    let objects = [SceneObject {
        mesh,
        pose: *pose,
        id: 1,
    }];
    let options = RenderOptions {
        color: true,
        xyz: true,
        cull_back_faces: mesh.is_closed(),
        vertex_light: true,
        ..RenderOptions::default()
    };
    let CropScratch { renderer, out, .. } = scratch;
    let out = out.get_or_insert_with(|| renderer.render(&kc, &[], &options));
    let inv_half_d = 1.0 / half_d;
    // Pixels come in order: the background before each is zeroed as it is passed, so every
    // value of the crop (614 kB) is written once.
    let mut next = 0;
    renderer.render_visiting(&kc, &objects, &options, out, |i, _, a| {
        rendered[6 * next..6 * i].fill(0.0);
        put(
            &mut rendered[6 * i..6 * i + 6],
            a.color,
            a.xyz,
            c,
            inv_half_d,
        );
        next = i + 1;
    });
    rendered[6 * next..].fill(0.0);
}

/// The frame's crop in window `win` into `observed` (160 × 160 × 6, every value written):
/// colour and back-projected depth, nearest pixel; `c` is the model centre in the camera.
fn observe_crop(
    frame: &RgbdFrame,
    win: &CropWindow,
    c: &Point3<f32>,
    diameter_m: f64,
    observed: &mut [f32],
) {
    let k = &frame.intrinsics;
    let inv_half_d = 1.0 / (diameter_m / 2.0) as f32;
    // The frame's pixel under a crop column or row (nearest), and its image coordinate.
    let sample = |i: u32, origin: f64, size: u32| {
        let s = origin + (i as f64 + 0.5) * win.size / CROP as f64;
        (s >= 0.0 && s < size as f64).then_some((s as usize, s - 0.5))
    };
    // Per column, that pixel and its ray's slope.
    let cols: [Option<(usize, f64)>; CROP as usize] = std::array::from_fn(|u| {
        sample(u as u32, win.x0, k.width).map(|(px, x)| (px, k.ray(x, 0.0).x))
    });
    let w = k.width as usize;
    let (color, depth) = (frame.color.as_raw(), &frame.depth.data);
    for (v, row) in observed.chunks_exact_mut(6 * CROP as usize).enumerate() {
        let Some((py, slope_y)) =
            sample(v as u32, win.y0, k.height).map(|(py, y)| (py, k.ray(0.0, y).y))
        else {
            row.fill(0.0);
            continue;
        };
        for (dst, col) in row.chunks_exact_mut(6).zip(&cols) {
            let Some((px, slope_x)) = *col else {
                dst.fill(0.0);
                continue;
            };
            let i = py * w + px;
            let rgb = [0, 1, 2].map(|ch| color[3 * i + ch] as f32 / 255.0);
            let z = depth[i];
            let xyz = if z.is_finite() && z > 0.0 {
                let z = z as f64;
                [(slope_x * z) as f32, (slope_y * z) as f32, z as f32]
            } else {
                [0.0; 3]
            };
            put(dst, rgb, xyz, c, inv_half_d);
        }
    }
}

fn specs(names: (&'static str, &'static str)) -> [TensorSpec; 2] {
    [
        TensorSpec {
            name: names.0,
            ty: T::Float32,
            dims: CROP_DIMS,
        },
        TensorSpec {
            name: names.1,
            ty: T::Float32,
            dims: CROP_DIMS,
        },
    ]
}

const REFINER_OUT: [TensorSpec; 2] = [
    TensorSpec {
        name: "output1",
        ty: T::Float32,
        dims: &[-1, 3],
    },
    TensorSpec {
        name: "output2",
        ty: T::Float32,
        dims: &[-1, 3],
    },
];
const SCORER_OUT: [TensorSpec; 1] = [TensorSpec {
    name: "output1",
    ty: T::Float32,
    dims: &[-1],
}];

impl FoundationPoseEstimator {
    /// Loads and checks both models (either input naming).
    pub fn open(
        options: &RuntimeOptions,
        refiner: &Path,
        scorer: &Path,
    ) -> Result<Self, OnnxError> {
        let isaac = ("input1", "input2");
        let named = ("render_input", "transf_input");
        // Either naming; when neither fits, the Isaac ROS layout's mismatch is reported.
        let either = |path: &Path, outputs: &[TensorSpec]| match onnx::open(
            options,
            path,
            &specs(isaac),
            &[],
            outputs,
        ) {
            Ok((s, _)) => Ok((s, isaac)),
            Err(first @ OnnxError::Interface { .. }) => {
                onnx::open(options, path, &specs(named), &[], outputs)
                    .map(|(s, _)| (s, named))
                    .map_err(|_| first)
            }
            Err(e) => Err(e),
        };
        let (refiner_session, names) = either(refiner, &REFINER_OUT)?;
        let (scorer_session, scorer_names) = either(scorer, &SCORER_OUT)?;
        Ok(FoundationPoseEstimator {
            refiner: refiner_session,
            scorer: scorer_session,
            refiner_file: refiner.display().to_string(),
            scorer_file: scorer.display().to_string(),
            names,
            scorer_names,
            renderer: Renderer::new(),
            crops: CropInputs::default(),
            register_iterations: 5,
            track_iterations: 2,
            max_batch: 64,
            accept_score: 0.3,
            threads: crate::parallel::cores(),
        })
    }

    /// The update of one refiner output: Δt (× d/2) on the centre, R ← exp(tanh(ω)·0.3491)ᵀ R
    /// about the centre.
    pub fn apply_update(model: &PoseModel, pose: &PoseCo, dt: [f32; 3], drot: [f32; 3]) -> PoseCo {
        let half_d = model.diameter_m / 2.0;
        let c = pose.transform_point(&model.center) + Vector3::from(dt.map(|v| v as f64)) * half_d;
        let w = Vector3::from(drot.map(|v| (v as f64).tanh() * 0.3491));
        let delta = UnitQuaternion::from_scaled_axis(w).inverse();
        let r = delta * pose.rotation();
        PoseCo::from_parts(r, c.coords - r * model.center.coords)
    }

    /// `iterations` refinement steps of every pose, in batches.
    pub fn refine(
        &mut self,
        frame: &RgbdFrame,
        model: &PoseModel,
        mut poses: Vec<PoseCo>,
        iterations: u32,
    ) -> Result<Vec<PoseCo>, OnnxError> {
        for _ in 0..iterations {
            let mut next = Vec::with_capacity(poses.len());
            for batch in poses.chunks(self.max_batch.max(1)) {
                self.crops.build(frame, model, batch, 1.2, self.threads);
                let b = batch.len();
                let file = self.refiner_file.clone();
                let (t1, t2) = self
                    .crops
                    .tensors(b)
                    .map_err(|e| OnnxError::run(&file, e))?;
                let out = self
                    .refiner
                    .run(ort::inputs![self.names.0 => t1, self.names.1 => t2])
                    .map_err(|e| OnnxError::run(&file, e))?;
                let (_, dt) = out["output1"]
                    .try_extract_tensor::<f32>()
                    .map_err(|e| OnnxError::run(&file, e))?;
                let (_, dr) = out["output2"]
                    .try_extract_tensor::<f32>()
                    .map_err(|e| OnnxError::run(&file, e))?;
                if dt.len() != 3 * b || dr.len() != 3 * b {
                    return Err(OnnxError::run(
                        &file,
                        format!("output for {} hypotheses, sent {b}", dt.len() / 3),
                    ));
                }
                for (i, p) in batch.iter().enumerate() {
                    let d1 = [dt[3 * i], dt[3 * i + 1], dt[3 * i + 2]];
                    let d2 = [dr[3 * i], dr[3 * i + 1], dr[3 * i + 2]];
                    next.push(Self::apply_update(model, p, d1, d2));
                }
            }
            poses = next;
        }
        Ok(poses)
    }

    /// Scorer logits of all poses in one batch.
    pub fn logits(
        &mut self,
        frame: &RgbdFrame,
        model: &PoseModel,
        poses: &[PoseCo],
    ) -> Result<Vec<f32>, OnnxError> {
        self.crops.build(frame, model, poses, 1.1, self.threads);
        let file = self.scorer_file.clone();
        let (t1, t2) = self
            .crops
            .tensors(poses.len())
            .map_err(|e| OnnxError::run(&file, e))?;
        let out = self
            .scorer
            .run(ort::inputs![self.scorer_names.0 => t1, self.scorer_names.1 => t2])
            .map_err(|e| OnnxError::run(&file, e))?;
        let (_, l) = out["output1"]
            .try_extract_tensor::<f32>()
            .map_err(|e| OnnxError::run(&file, e))?;
        Ok(l.to_vec())
    }
}

impl PoseEstimator for FoundationPoseEstimator {
    fn name(&self) -> &'static str {
        "foundationpose"
    }

    fn register(
        &mut self,
        frame: &RgbdFrame,
        mask: &Mask,
        model: &PoseModel,
    ) -> Result<Vec<Candidate>, NoPose> {
        let d = model.diameter_m;
        let obs = observe::from_mask(frame, mask, 0.75 * d)?;
        let center = obs.hypothesis_centre(&frame.intrinsics, d);
        // The classical path's hypotheses: the same views and in-plane turns.
        let g = super::geometric::GeometricParams::default();
        let hyps: Vec<PoseCo> =
            hypotheses::rotations(g.icosphere_level, g.in_plane, &model.symmetry)
                .into_iter()
                .map(|r| PoseCo::from_parts(r, center.coords - r * model.center.coords))
                .collect();
        let failed = |e: OnnxError| {
            tracing::warn!("foundationpose: {e}");
            NoPose::ModelFailed(e.to_string())
        };
        let iterations = self.register_iterations;
        let refined = self
            .refine(frame, model, hyps, iterations)
            .map_err(failed)?;
        let logits = self.logits(frame, model, &refined).map_err(failed)?;
        let mut order: Vec<usize> = (0..refined.len()).collect();
        order.sort_by(|&a, &b| logits[b].total_cmp(&logits[a]));
        let mut candidates: Vec<Candidate> = order
            .iter()
            .take(3)
            .map(|&i| Candidate {
                pose: refined[i],
                score: score::score(
                    &mut self.renderer,
                    model,
                    frame,
                    Some(mask),
                    &refined[i],
                    Silhouette::Occluded,
                )
                .score,
            })
            .collect();
        // The scorer's order decides; the confidence is the render-and-compare score.
        let best = candidates.remove(0);
        if best.score < self.accept_score {
            return Err(NoPose::LowScore {
                score: best.score,
                threshold: self.accept_score,
            });
        }
        let mut out = vec![best];
        out.extend(candidates);
        Ok(out)
    }

    fn track(
        &mut self,
        frame: &RgbdFrame,
        predicted: &PoseCo,
        mask: Option<&Mask>,
        model: &PoseModel,
    ) -> Result<Tracked, NoPose> {
        let iterations = self.track_iterations;
        let pose = self
            .refine(frame, model, vec![*predicted], iterations)
            .map_err(|e| {
                tracing::warn!("foundationpose: {e}");
                NoPose::ModelFailed(e.to_string())
            })?[0];
        let s = score::score(
            &mut self.renderer,
            model,
            frame,
            mask,
            &pose,
            Silhouette::Visible,
        );
        Ok(Tracked {
            pose,
            quality: s.score,
            inlier_fraction: s.score,
        })
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;
    use std::time::Duration;

    use nalgebra::{UnitQuaternion, Vector3};

    use super::*;
    use crate::geometry::Intrinsics;
    use crate::imaging::DepthImage;
    use crate::mesh::{primitives, symmetry::SymmetrySpec};

    /// The inputs are the same on any number of threads, in the order of the poses; the
    /// rendered crop shows the part where it is (a pose behind the camera gets none).
    #[test]
    fn the_network_inputs_do_not_depend_on_the_threads() {
        let model = PoseModel::new(
            Arc::new(primitives::cuboid([0.03, 0.02, 0.01])),
            &SymmetrySpec::None,
        );
        let k = Intrinsics::new(600.0, 600.0, 160.0, 120.0, 320, 240);
        let mut depth = DepthImage::new(k.width, k.height);
        depth.data.fill(0.4);
        let frame = RgbdFrame {
            seq: 0,
            stamp: Duration::ZERO,
            color: image::RgbImage::from_fn(k.width, k.height, |x, y| {
                image::Rgb([x as u8, y as u8, 7])
            }),
            depth,
            intrinsics: k,
            depth_edge_px: 0.0,
            depth_sigma_per_m2: 0.0,
        };
        let mut poses: Vec<PoseCo> = (0..7)
            .map(|n| {
                let r = UnitQuaternion::from_euler_angles(0.3 * n as f64, 0.2, 0.1 * n as f64);
                PoseCo::from_parts(r, Vector3::new(0.01 * n as f64 - 0.03, 0.0, 0.35))
            })
            .collect();
        poses.push(PoseCo::from_parts(
            UnitQuaternion::identity(),
            Vector3::new(0.0, 0.0, -0.3),
        ));
        // Two turns at one translation, as a registration's hypotheses are: one observed crop.
        for turn in [0.4, 1.1] {
            let r = UnitQuaternion::from_euler_angles(turn, 0.5, 0.0);
            poses.push(PoseCo::from_parts(r, Vector3::new(0.01, -0.01, 0.38)));
        }
        let mut one = CropInputs::default();
        one.build(&frame, &model, &poses, 1.2, 1);
        // Rebuilt in buffers that held more poses, and other values, first.
        let mut again = CropInputs::default();
        for threads in [2, 3, 16] {
            again.build(
                &frame,
                &model,
                &[poses.clone(), poses.clone()].concat(),
                1.1,
                1,
            );
            again.build(&frame, &model, &poses, 1.2, threads);
            assert!(
                again.rendered == one.rendered && again.observed == one.observed,
                "{threads} threads"
            );
        }
        let len = (CROP * CROP) as usize * 6;
        // Each pose's crops are what it gets alone.
        for (n, pose) in poses.iter().enumerate() {
            let mut alone = CropInputs::default();
            alone.build(&frame, &model, std::slice::from_ref(pose), 1.2, 1);
            assert!(
                alone.rendered == one.rendered[n * len..(n + 1) * len],
                "pose {n}"
            );
            assert!(
                alone.observed == one.observed[n * len..(n + 1) * len],
                "pose {n}"
            );
        }
        let shown = |crop: &[f32]| crop.chunks(6).filter(|p| p[3..] != [0.0; 3]).count();
        for crop in one.rendered.chunks(len).take(7) {
            assert!(shown(crop) > 1000, "{}", shown(crop));
        }
        assert_eq!(shown(&one.rendered[7 * len..8 * len]), 0);
        assert!(one.observed[7 * len..8 * len].iter().all(|&v| v == 0.0));
        assert!(one.observed[8 * len..9 * len] == one.observed[9 * len..]);
        assert!(one.rendered[8 * len..9 * len] != one.rendered[9 * len..]);
    }
}
