//! A trigger's search for every instance of the part in one frame (a bin, a conveyor): the
//! frame split into part-sized regions ([`crate::segment::instances`]), each registered and
//! verified as a registration is (a region whose colours disagree with the stored reference is
//! skipped first), duplicates dropped, the rest ranked by pickability.
//!
//! Pickability, 0..1, highest first (constants below): `0.4 · visible + 0.4 · height + 0.2 ·
//! confidence`, where `visible` is the fraction of the pose's silhouette not covered by
//! something in front (a part under another is not picked first), `height` the part's top
//! above the support plane over its diameter (capped at 1: the top of a pile first), and
//! `confidence` the published confidence. With a preferred point (`[trigger] near_mm`, e.g.
//! the middle of the bin, away from its walls, or where the robot reaches best) it is scaled
//! by `1 − 0.5 · min(1, distance / radius)`: a part at the radius or beyond counts half.

use std::time::Instant;

use super::{Pipeline, Timings, add};
use crate::frame::RgbdFrame;
use nalgebra::Point3;

use crate::geometry::PoseCo;
use crate::geometry::plane::Plane;
use crate::pose::verify::{self, Evidence};
use crate::segment::instances;

/// Weight of the visible fraction in the pickability.
const PICK_VISIBLE: f64 = 0.4;
/// Weight of the height above the support plane (over the diameter, capped at 1).
const PICK_HEIGHT: f64 = 0.4;
/// Weight of the confidence.
const PICK_CONFIDENCE: f64 = 0.2;
/// What a part at the preferred point's radius or beyond loses of its pickability.
const PICK_FAR: f64 = 0.5;
/// Two poses whose centres are closer than this (diameters) are one part.
const SAME_PART: f64 = 0.5;
/// Most regions registered per trigger, in multiples of the instances asked for.
const REGIONS_PER_INSTANCE: usize = 3;

/// One part a trigger found, verified.
#[derive(Clone, Debug)]
pub struct Found {
    /// The pose, canonical among the part's symmetric equivalents (nearest the camera's axes).
    pub pose: PoseCo,
    /// Confidence 0..1 (as a tracked pose's).
    pub confidence: f64,
    /// The evidence it passed.
    pub evidence: Evidence,
    /// Fraction of its silhouette not covered by something in front.
    pub visible: f64,
    /// Its highest point above the support plane, metres (`None` without a plane).
    pub height_m: Option<f64>,
    /// Pickability 0..1 (module documentation).
    pub pickability: f64,
}

/// What one trigger found.
#[derive(Clone, Debug, Default)]
pub struct Instances {
    /// Verified parts, most pickable first; empty: none found (or none passed).
    pub found: Vec<Found>,
    /// The support plane the heights are measured from.
    pub plane: Option<Plane>,
    /// Part-sized regions in the frame.
    pub regions: usize,
    /// Regions registered (the rest were skipped: colour, budget).
    pub registered: usize,
    /// Registrations the verification refused.
    pub refused: usize,
    /// Stage latencies.
    pub timings: Timings,
}

/// Where the parts a trigger should give first are (`[trigger] near_mm`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Preference {
    /// The point, camera frame, metres.
    pub point: Point3<f64>,
    /// Beyond this distance from it a part counts half, metres.
    pub radius_m: f64,
}

/// Pickability 0..1 (module documentation) of a part `visible` 0..1, its top `height` part
/// diameters above the support, posed with `confidence`, `distance` metres from the
/// preferred point when there is one.
pub fn pickability(
    visible: f64,
    height: f64,
    confidence: f64,
    near: Option<(f64, &Preference)>,
) -> f64 {
    let base = PICK_VISIBLE * visible
        + PICK_HEIGHT * height.clamp(0.0, 1.0)
        + PICK_CONFIDENCE * confidence;
    match near {
        Some((distance, pref)) => {
            base * (1.0 - PICK_FAR * (distance / pref.radius_m.max(1e-6)).min(1.0))
        }
        None => base,
    }
}

/// The highest of the model's `points` at `pose` above `plane`, metres.
pub fn height_above(plane: &Plane, points: &[Point3<f32>], pose: &PoseCo) -> f64 {
    points
        .iter()
        .map(|p| plane.distance(&pose.transform_point(&p.cast()).cast()) as f64)
        .fold(f64::NEG_INFINITY, f64::max)
}

impl Pipeline {
    /// Every instance of the part in `frame`, at most `max`, verified and ranked (module
    /// documentation), nearest `prefer` first when given. Independent of tracking: the
    /// pipeline's phase and track are untouched.
    pub fn find_instances(
        &mut self,
        frame: &RgbdFrame,
        max: usize,
        prefer: Option<&Preference>,
    ) -> Instances {
        self.window = None;
        let mut out = Instances::default();
        let d = self.model.diameter_m;
        let t0 = Instant::now();
        let split = instances::split(frame, d, self.model.thickness_m);
        add(&mut out.timings.segment, t0);
        out.regions = split.regions.len();
        out.plane = split.plane.map(|(p, _)| p);
        for region in split.regions.iter() {
            if out.found.len() >= max || out.registered >= REGIONS_PER_INSTANCE * max.max(1) {
                break;
            }
            if self.other_colour(frame, &region.mask) {
                continue;
            }
            out.registered += 1;
            let t0 = Instant::now();
            let result = self.estimator.register(frame, &region.mask, &self.model);
            add(&mut out.timings.register, t0);
            let Ok(cands) = result else { continue };
            let (pose, score) = (cands[0].pose, cands[0].score);
            let (e, verdict) =
                self.judge_pose(frame, Some(&region.mask), &pose, score, false, None);
            let verdict = verdict
                .and_then(|()| self.unrivalled(frame, Some(&region.mask), &pose, &cands[1..]));
            if let Err(r) = verdict {
                tracing::debug!("frame {}: instance refused: {r}", frame.seq);
                out.refused += 1;
                continue;
            }
            let centre = pose.transform_point(&self.model.center);
            let twin = out.found.iter().position(|f| {
                (f.pose.transform_point(&self.model.center) - centre).norm() < SAME_PART * d
            });
            let confidence = verify::confidence(score, &e);
            if let Some(t) = twin {
                if out.found[t].confidence >= confidence {
                    continue;
                }
                out.found.remove(t);
            }
            let height_m = split
                .plane
                .map(|(plane, _)| height_above(&plane, &self.model.points, &pose));
            let visible = 1.0 - e.front_fraction();
            let pose = self
                .model
                .symmetry
                .canonicalize(&pose, &nalgebra::UnitQuaternion::identity());
            out.found.push(Found {
                pose,
                confidence,
                evidence: e,
                visible,
                height_m,
                pickability: pickability(
                    visible,
                    height_m.unwrap_or(0.0) / d,
                    confidence,
                    prefer.map(|p| ((centre - p.point).norm(), p)),
                ),
            });
        }
        out.found
            .sort_by(|a, b| b.pickability.total_cmp(&a.pickability));
        out
    }
}
