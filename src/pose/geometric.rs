//! The classical, weight-free pose estimator: FoundationPose's hypotheses, refined by ICP and
//! chosen by render-and-compare.
//!
//! Registration: the masked depth is cleaned ([`observe`](super::observe)); every rotation
//! hypothesis (42 views × 6 in-plane turns, merged under the part's symmetry) starts at the
//! mask's box centre back-projected at the median depth; a few ICP iterations on a small
//! subsample rank them; the best few get a full ICP and a render-and-compare
//! [`score`](super::score), which picks the winner and is its confidence.
//! Tracking: ICP from the predicted pose on the points near it (or under the mask), and the same
//! score as the quality signal.

use std::sync::Arc;

use nalgebra::{Point3, UnitQuaternion};

use super::icp::{self, IcpParams};
use super::observe::{self, Observation};
use super::score::Silhouette;
use super::{Candidate, NoPose, PoseEstimator, PoseModel, Tracked, appearance, hypotheses, score};
use crate::frame::RgbdFrame;
use crate::geometry::PoseCo;
use crate::imaging::Mask;
use crate::render::Renderer;

/// Settings of the classical estimator.
#[derive(Clone, Debug)]
pub struct GeometricParams {
    /// Icosphere subdivision of the viewpoints (1 = 42 views).
    pub icosphere_level: u32,
    /// In-plane rotations per view.
    pub in_plane: u32,
    /// Observed points used to rank hypotheses.
    pub coarse_points: usize,
    /// ICP iterations when ranking.
    pub coarse_iterations: u32,
    /// Hypotheses refined fully and scored by rendering; the best of them is the registration.
    pub refine_top: usize,
    /// The next hypotheses in the ranking, refined and scored too but only as the pipeline's
    /// rivals of the registration (`pipeline/verify.rs`: a registration is refused where
    /// another pose passes the verification too), after the candidates above and never in
    /// their place: they can refuse a pose, never publish one. Without them a mostly hidden
    /// banana's right pose went unrefined and its end-on pose was published (0.18 d off); as
    /// registrations they published a pose 0.21 d off on noisy depth (a banana, `noise`
    /// seed 1603, click) that the first 6 did not reach.
    pub rival_top: usize,
    /// Observed points in full ICP.
    pub fine_points: usize,
    /// ICP iterations to register.
    pub register_iterations: u32,
    /// ICP iterations per tracked frame.
    pub track_iterations: u32,
    /// Registration fails below this score.
    pub accept_score: f64,
    /// Without a mask, tracking looks at points within this many diameters of the predicted
    /// centre (prediction error of fast motion included).
    pub track_radius: f64,
    /// First ICP gate when tracking, in diameters.
    pub track_gate: f64,
    /// How firmly a tracked pose that the prediction hardly moves is held (`IcpParams::hold`,
    /// halfway between the last pose and the prediction), fading as the prediction moves the
    /// part more ([`HOLD_FADE`]). Chosen on the corpora of seed-bases 1500 (fast, occlusion)
    /// and 1600 (noise, slow), 20 parts, gt-mask and click, against 4b63b83 (no hold, the
    /// damped prediction): symmetry jumps on occlusion 25 / 30 → 6 / 3 (click / gt-mask),
    /// noise 127 / 151 → 55 / 54, slow 30 / 30 → 8 / 6; ADD-S on occlusion 93.6 / 96.2 → 94.9
    /// / 97.1 %, noise 94.2 / 99.4 → 97.0 / 99.1 % (the click's gain is the segmenter's
    /// smoothing), fast 98.9 / 98.6 → 98.9 / 98.1 %; no wrong pose. Held at the prediction
    /// itself, a banana 70 % hidden slid on along its length (0.23 d, `tests/corpus.rs`); on
    /// the damped prediction before, which repeated half of the last step, a slowly turning
    /// gear was held behind its turn; without the fade fast parts were lost twice as often.
    pub track_hold: f64,
    /// Threads that rank the hypotheses and refine the best of them (the results are the
    /// same on any number; default every core: a registration is the frame that holds the
    /// pipeline up).
    pub threads: usize,
}

impl Default for GeometricParams {
    fn default() -> Self {
        GeometricParams {
            icosphere_level: 1,
            in_plane: 6,
            coarse_points: 120,
            coarse_iterations: 5,
            refine_top: 6,
            rival_top: 6,
            fine_points: 700,
            register_iterations: 25,
            track_iterations: 12,
            accept_score: 0.3,
            track_radius: 0.75,
            track_gate: 0.2,
            track_hold: 0.05,
            threads: crate::parallel::cores(),
        }
    }
}

/// How far (in diameters) the prediction may move the part's surface before it holds the
/// tracked pose at `1/e` of `GeometricParams::track_hold`.
const HOLD_FADE: f64 = 0.05;

/// The pose halfway from `a` to `b`: the part's centre at the midpoint, turned halfway.
fn halfway(model: &PoseModel, a: &PoseCo, b: &PoseCo) -> PoseCo {
    let c =
        (a.transform_point(&model.center).coords + b.transform_point(&model.center).coords) / 2.0;
    let rot = a.rotation().slerp(&b.rotation(), 0.5);
    PoseCo::from_parts(rot, c - rot * model.center.coords)
}

/// The classical estimator.
pub struct GeometricEstimator {
    /// Settings.
    pub params: GeometricParams,
    renderer: Renderer,
    rotations: Option<(usize, Vec<UnitQuaternion<f64>>)>,
    last_tracked: Option<PoseCo>,
}

/// Centroid (camera frame) of the model samples that face the camera under `pose`.
fn visible_centroid(model: &PoseModel, pose: &PoseCo) -> nalgebra::Vector3<f64> {
    let iso = pose.isometry();
    let (mut sum, mut n) = (nalgebra::Vector3::zeros(), 0usize);
    for (p, nrm) in model.points.iter().zip(&model.normals) {
        let pc = iso * p.cast::<f64>();
        if (pose.rotation() * nrm.cast::<f64>()).dot(&pc.coords) < 0.0 {
            sum += pc.coords;
            n += 1;
        }
    }
    if n == 0 {
        iso.translation.vector
    } else {
        sum / n as f64
    }
}

impl GeometricEstimator {
    /// An estimator with the given settings.
    pub fn new(params: GeometricParams) -> Self {
        GeometricEstimator {
            params,
            renderer: Renderer::new(),
            rotations: None,
            last_tracked: None,
        }
    }

    fn rotations(&mut self, model: &PoseModel) -> Vec<UnitQuaternion<f64>> {
        let key = Arc::as_ptr(&model.mesh) as usize;
        if let Some((k, r)) = &self.rotations
            && *k == key
        {
            return r.clone();
        }
        let r = hypotheses::rotations(
            self.params.icosphere_level,
            self.params.in_plane,
            &model.symmetry,
        );
        self.rotations = Some((key, r.clone()));
        r
    }

    /// The twin of `best` ([`PoseModel::twins`]: a turn of the shape that the part's colours
    /// break) that the frame shows, refined and scored as `best` was: taken when its depth
    /// fits clearly better (by [`appearance::DEPTH_SLACK`]: a near-symmetric shape's twin that
    /// no hypothesis reached), or as well (within it) with colours that agree with the frame's
    /// (at least [`appearance::MIN_AGREEMENT`]) better by [`appearance::MARGIN`]. `None`
    /// keeps `best`: no twins, too few pixels to compare, or no twin clearly better.
    fn colour_twin(
        &mut self,
        frame: &RgbdFrame,
        mask: &Mask,
        model: &PoseModel,
        fine: &[Point3<f32>],
        icp_params: &IcpParams,
        best: &Candidate,
    ) -> Option<Candidate> {
        let twins = model.twins();
        if twins.is_empty() {
            return None;
        }
        let renderer = &mut self.renderer;
        let base = appearance::agreement(renderer, model, frame, Some(mask), &best.pose);
        // The best so far: its depth fit and colour agreement.
        let mut kept = (best.score, base);
        let mut chosen: Option<Candidate> = None;
        for s in twins {
            let start = PoseCo::from_isometry(best.pose.isometry() * s);
            let twin = refined(renderer, model, frame, mask, fine, icp_params, &start);
            let fit = twin.score;
            let colour = appearance::agreement(renderer, model, frame, Some(mask), &twin.pose);
            let by_depth = fit > kept.0 + appearance::DEPTH_SLACK;
            let by_colour = fit >= kept.0 - appearance::DEPTH_SLACK
                && colour.is_some_and(|a| {
                    a >= appearance::MIN_AGREEMENT
                        && kept.1.is_none_or(|k| a > k + appearance::MARGIN)
                });
            if by_depth || by_colour {
                tracing::debug!(
                    "registration: the shape's twin fits {fit:.2} (was {:.2}), colours {colour:?} (were {:?})",
                    kept.0,
                    kept.1
                );
                kept = (fit, colour);
                chosen = Some(twin);
            }
        }
        chosen
    }
}

impl Default for GeometricEstimator {
    fn default() -> Self {
        Self::new(GeometricParams::default())
    }
}

/// A registration candidate from `start`: the full ICP on `fine`, scored by
/// render-and-compare against the mask.
fn refined(
    renderer: &mut Renderer,
    model: &PoseModel,
    frame: &RgbdFrame,
    mask: &Mask,
    fine: &[Point3<f32>],
    params: &IcpParams,
    start: &PoseCo,
) -> Candidate {
    let out = icp::align(model, fine, start, params);
    let (pose, s) = score::settled(
        renderer,
        model,
        frame,
        Some(mask),
        &out.pose,
        Silhouette::Occluded,
    );
    Candidate {
        pose,
        score: s.score,
    }
}

fn subsample(points: &[Point3<f32>], n: usize) -> Vec<Point3<f32>> {
    if points.len() <= n {
        return points.to_vec();
    }
    let step = points.len() as f64 / n as f64;
    (0..n).map(|i| points[(i as f64 * step) as usize]).collect()
}

impl PoseEstimator for GeometricEstimator {
    fn name(&self) -> &'static str {
        "geometric"
    }

    fn register(
        &mut self,
        frame: &RgbdFrame,
        mask: &Mask,
        model: &PoseModel,
    ) -> Result<Vec<Candidate>, NoPose> {
        let d = model.diameter_m;
        let obs: Observation = observe::from_mask(frame, mask, 0.75 * d)?;
        let center = obs.hypothesis_centre(&frame.intrinsics, d);
        let coarse = subsample(&obs.points, self.params.coarse_points);
        let fine = subsample(&obs.points, self.params.fine_points);
        let coarse_icp = IcpParams::for_diameter(d, self.params.coarse_iterations);
        let rotations = self.rotations(model);
        let mut ranked: Vec<(f64, PoseCo)> = crate::parallel::map(
            &rotations,
            self.params.threads,
            || (),
            |_, r| {
                let init = PoseCo::from_parts(*r, center.coords - r * model.center.coords);
                let out = icp::align(model, &coarse, &init, &coarse_icp);
                (out.inlier_fraction - out.rmse_m / d, out.pose)
            },
        );
        ranked.sort_by(|a, b| b.0.total_cmp(&a.0));
        let fine_icp = IcpParams {
            start_gate_m: 0.1 * d,
            ..IcpParams::for_diameter(d, self.params.register_iterations)
        };
        // The best few refined and scored, on every core too (each thread with a renderer of
        // its own: a score renders only the pose's window).
        let top = ranked.len().min(self.params.refine_top);
        let weighed = ranked.len().min(top + self.params.rival_top);
        let mut candidates: Vec<Candidate> = crate::parallel::map(
            &ranked[..weighed],
            self.params.threads,
            Renderer::new,
            |renderer, (_, pose)| refined(renderer, model, frame, mask, &fine, &fine_icp, pose),
        );
        candidates[..top].sort_by(|a, b| b.score.total_cmp(&a.score));
        candidates[top..].sort_by(|a, b| b.score.total_cmp(&a.score));
        if let Some(twin) = candidates
            .first()
            .and_then(|best| self.colour_twin(frame, mask, model, &fine, &fine_icp, best))
        {
            candidates.insert(0, twin);
        }
        self.last_tracked = candidates.first().map(|c| c.pose);
        match candidates.first() {
            Some(best) if best.score >= self.params.accept_score => Ok(candidates),
            Some(best) => Err(NoPose::LowScore {
                score: best.score,
                threshold: self.params.accept_score,
            }),
            None => Err(NoPose::EmptyMask),
        }
    }

    fn track(
        &mut self,
        frame: &RgbdFrame,
        predicted: &PoseCo,
        mask: Option<&Mask>,
        model: &PoseModel,
    ) -> Result<Tracked, NoPose> {
        let d = model.diameter_m;
        let center = predicted.transform_point(&model.center);
        // How far the prediction moved the part from the last tracked pose: fast motion widens
        // the search by that much, since the prediction can be off by about as much.
        let step = self
            .last_tracked
            .map_or(0.0, |p| (p.transform_point(&model.center) - center).norm());
        // And how far it moved the part's surface, turns included: the prediction holds the
        // pose only where the part is nearly still (where it moves, the prediction is off by
        // about as much, and held to it the track falls behind).
        let travel = self.last_tracked.map_or(0.0, |p| {
            step + p.rotation_angle_to(predicted) * model.radius_m
        });
        let hold = self.params.track_hold * (-(travel / (HOLD_FADE * d)).powi(2)).exp();
        let mut init = *predicted;
        let obs = match mask {
            Some(m) => observe::from_mask(frame, m, 0.75 * d)?,
            None => {
                let obs = observe::around(frame, &center, self.params.track_radius * d + step)?;
                if step > 0.25 * d {
                    // Move the prediction so that its visible surface is centred on what was
                    // found; ICP then starts within reach.
                    let expected = visible_centroid(model, predicted);
                    let found = obs.points.iter().fold(nalgebra::Vector3::zeros(), |a, p| {
                        a + p.coords.cast::<f64>()
                    }) / obs.points.len() as f64;
                    init = PoseCo::from_parts(
                        predicted.rotation(),
                        predicted.translation() + (found - expected),
                    );
                }
                obs
            }
        };
        let fine = subsample(&obs.points, self.params.fine_points);
        let params = IcpParams {
            start_gate_m: self.params.track_gate * d,
            hold,
            ..IcpParams::for_diameter(d, self.params.track_iterations)
        };
        // Held halfway between the last pose and the prediction: where the depth hardly
        // constrains a direction, a hold at the prediction itself would repeat the last step
        // for ever (the averaged velocity then never decays: a banana 70 % behind an
        // occluder slid on along its length, 0.23 d in four frames); halfway, the velocity
        // there decays by a quarter a frame, and where the depth constrains it, it follows.
        let held = self
            .last_tracked
            .map_or(init, |last| halfway(model, &last, &init));
        let out = icp::align_held(model, &fine, &init, &held, &params);
        let (pose, s) = score::settled(
            &mut self.renderer,
            model,
            frame,
            mask,
            &out.pose,
            Silhouette::Visible,
        );
        self.last_tracked = Some(pose);
        Ok(Tracked {
            pose,
            quality: s.score,
            inlier_fraction: out.inlier_fraction,
        })
    }
}
