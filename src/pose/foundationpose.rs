//! The FoundationPose estimator through ONNX Runtime (DESIGN.md section 10): the refiner and
//! the scorer of the Isaac ROS export (`input1` rendered, `input2` observed, NHWC
//! [N,160,160,6]) or the `render_input` / `transf_input` naming variant.
//!
//! Inputs. For each hypothesis a square window around the projected model centre, of half-side
//! diameter × ratio / 2 (1.2 refiner, 1.1 scorer), is rendered at 160×160 with the shared
//! renderer (colour + camera-frame XYZ) and cut from the frame the same way (colour and
//! back-projected depth, nearest pixel); channels are RGB/255 then XYZ as (xyz − c) / (d/2)
//! with c the hypothesis' model centre in the camera, zeroed where z < 0.001 or a coordinate
//! reaches ±2. Update: `output1` × d/2 moves the centre, `output2` turns the part about its
//! centre: R ← exp(tanh(out) · 0.3491)ᵀ · R. Registration: the classical path's hypotheses
//! (icosphere × in-plane turns under the part's symmetry, centred on the mask's box at the
//! median depth), 5 refinement iterations, all refined hypotheses scored in one batch (the
//! scorer's logits are relative within a batch), the best kept; tracking: 2 iterations from
//! the prediction. The confidence handed to the supervisor is the render-and-compare score of
//! [`super::score`] (0..1, the same scale as the classical path), not the logit.

use std::path::Path;

use nalgebra::{UnitQuaternion, Vector3};
use ort::session::Session;
use ort::value::{Tensor, TensorElementType as T};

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

/// The networks' inputs for `poses`: the rendered and the observed crops, NHWC
/// `[poses.len(), 160, 160, 6]` each (see the module's doc), built on `threads` threads (each
/// renders its share of the poses with its own [`Renderer`] into one reused output). A pose
/// whose centre is behind the camera gets zero crops.
pub fn crop_inputs(
    frame: &RgbdFrame,
    model: &PoseModel,
    poses: &[PoseCo],
    ratio: f64,
    threads: usize,
) -> (Vec<f32>, Vec<f32>) {
    let len = (CROP * CROP) as usize * 6;
    let (mut rendered, mut observed) =
        (vec![0f32; poses.len() * len], vec![0f32; poses.len() * len]);
    let per_thread = poses
        .len()
        .div_ceil(threads.clamp(1, poses.len().max(1)))
        .max(1);
    let share = |poses: &[PoseCo], rendered: &mut [f32], observed: &mut [f32]| {
        let mut renderer = Renderer::new();
        let mut out = None;
        let pairs = rendered.chunks_mut(len).zip(observed.chunks_mut(len));
        for (pose, (r, o)) in poses.iter().zip(pairs) {
            crop_pair(&mut renderer, &mut out, frame, model, pose, ratio, r, o);
        }
    };
    std::thread::scope(|scope| {
        let shares = poses
            .chunks(per_thread)
            .zip(rendered.chunks_mut(per_thread * len))
            .zip(observed.chunks_mut(per_thread * len));
        let mut shares = shares.peekable();
        while let Some(((p, r), o)) = shares.next() {
            if shares.peek().is_none() {
                // The last share on this thread.
                share(p, r, o);
            } else {
                scope.spawn(move || share(p, r, o));
            }
        }
    });
    (rendered, observed)
}

/// The rendered and observed crop of one pose into `rendered` and `observed` (160 × 160 × 6
/// each, zeroed), rendering into `out` (allocated on first use, then reused).
#[allow(clippy::too_many_arguments)]
fn crop_pair(
    renderer: &mut Renderer,
    out: &mut Option<RenderOutput>,
    frame: &RgbdFrame,
    model: &PoseModel,
    pose: &PoseCo,
    ratio: f64,
    rendered: &mut [f32],
    observed: &mut [f32],
) {
    let k = &frame.intrinsics;
    let half_d = (model.diameter_m / 2.0) as f32;
    let Some(win) = CropWindow::around(k, pose, &model.center, model.diameter_m, ratio) else {
        return;
    };
    let c = pose.transform_point(&model.center).cast::<f32>();
    let kc = win.intrinsics(k, CROP);
    // A crop pixel at the part's nearest depth, for the level of detail.
    let zc = c.z as f64;
    let pixel_m = model.diameter_m * ratio / CROP as f64 * (zc - half_d as f64) / zc;
    let mesh = model.mesh_for_pixel(pixel_m);
    let objects = [SceneObject {
        mesh,
        pose: *pose,
        id: 1,
    }];
    let options = RenderOptions {
        color: true,
        xyz: true,
        cull_back_faces: mesh.is_closed(),
        ..RenderOptions::default()
    };
    let out = match out {
        Some(out) => {
            renderer.render_into(&kc, &objects, &options, out);
            out
        }
        None => out.insert(renderer.render(&kc, &objects, &options)),
    };
    let put = |dst: &mut [f32], rgb: [f32; 3], xyz: [f32; 3]| {
        dst[..3].copy_from_slice(&rgb);
        let v = [
            (xyz[0] - c.x) / half_d,
            (xyz[1] - c.y) / half_d,
            (xyz[2] - c.z) / half_d,
        ];
        if xyz[2] >= 0.001 && v.iter().all(|a| a.abs() < 2.0) {
            dst[3..].copy_from_slice(&v);
        }
    };
    for i in 0..(CROP * CROP) as usize {
        if out.object_id[i] == 1 {
            put(&mut rendered[6 * i..6 * i + 6], out.color[i], out.xyz[i]);
        }
        let (u, v) = ((i as u32 % CROP) as f64, (i as u32 / CROP) as f64);
        let sx = win.x0 + (u + 0.5) * win.size / CROP as f64;
        let sy = win.y0 + (v + 0.5) * win.size / CROP as f64;
        if sx < 0.0 || sy < 0.0 || sx >= k.width as f64 || sy >= k.height as f64 {
            continue;
        }
        let (px, py) = (sx as u32, sy as u32);
        let rgb = frame.color.get_pixel(px, py).0.map(|v| v as f32 / 255.0);
        let xyz = match frame.depth.get(px, py) {
            Some(z) => k
                .back_project(sx - 0.5, sy - 0.5, z as f64)
                .cast::<f32>()
                .coords
                .into(),
            None => [0.0; 3],
        };
        put(&mut observed[6 * i..6 * i + 6], rgb, xyz);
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
            register_iterations: 5,
            track_iterations: 2,
            max_batch: 64,
            accept_score: 0.3,
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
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
                let (r, o) = crop_inputs(frame, model, batch, 1.2, self.threads);
                let b = batch.len();
                let file = self.refiner_file.clone();
                let shape = vec![b, CROP as usize, CROP as usize, 6];
                let t1 =
                    Tensor::from_array((shape.clone(), r)).map_err(|e| OnnxError::run(&file, e))?;
                let t2 = Tensor::from_array((shape, o)).map_err(|e| OnnxError::run(&file, e))?;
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
        let (r, o) = crop_inputs(frame, model, poses, 1.1, self.threads);
        let file = self.scorer_file.clone();
        let shape = vec![poses.len(), CROP as usize, CROP as usize, 6];
        let t1 = Tensor::from_array((shape.clone(), r)).map_err(|e| OnnxError::run(&file, e))?;
        let t2 = Tensor::from_array((shape, o)).map_err(|e| OnnxError::run(&file, e))?;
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
                score: score::score(&mut self.renderer, model, frame, Some(mask), &refined[i])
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
        let s = score::score(&mut self.renderer, model, frame, mask, &pose);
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
        let one = crop_inputs(&frame, &model, &poses, 1.2, 1);
        for threads in [2, 3, 16] {
            assert!(
                crop_inputs(&frame, &model, &poses, 1.2, threads) == one,
                "{threads} threads"
            );
        }
        let len = (CROP * CROP) as usize * 6;
        let shown = |crop: &[f32]| crop.chunks(6).filter(|p| p[3..] != [0.0; 3]).count();
        for crop in one.0.chunks(len).take(7) {
            assert!(shown(crop) > 1000, "{}", shown(crop));
        }
        assert_eq!(shown(&one.0[7 * len..]), 0);
        assert!(one.1[7 * len..].iter().all(|&v| v == 0.0));
    }
}
