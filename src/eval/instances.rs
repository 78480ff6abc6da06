//! `superpose eval --instances N`: every frame of the scene is a trigger — the pipeline finds
//! up to N instances of the part ([`Pipeline::find_instances`]) — scored against every
//! ground-truth instance of the object (a bin's identical parts share its obj_id).
//!
//! A found pose is **right** when its ADD-S to the nearest ground-truth instance is below
//! 0.1 d, **wrong** when it is more than 0.2 d from every one (between the two: loose). Present
//! parts are the ground-truth instances at least half visible. The rank order is Kendall's τ
//! between the published order and the true pickability of the parts the right poses found
//! (the same formula, from the ground-truth pose's visibility and height, confidence 1).

use std::time::Instant;

use serde::Serialize;

use super::{EvalError, EvalOptions, Percentiles, metrics, scene_and_pipeline};
use crate::geometry::PoseCo;
use crate::pipeline::{height_above, pickability};
use crate::state::ReferenceStore;

/// A found pose is right below this ADD-S (diameters).
const RIGHT: f64 = 0.1;
/// A found pose is wrong beyond this ADD-S to every instance (diameters).
const WRONG: f64 = 0.2;
/// A ground-truth instance is present (pickable) from this visible fraction.
const PRESENT: f64 = 0.5;

/// One trigger.
#[derive(Clone, Debug, Serialize)]
pub struct TriggerRow {
    /// Image id.
    pub im_id: u32,
    /// Ground-truth instances with any visible pixel.
    pub in_view: usize,
    /// Ground-truth instances at least half visible.
    pub present: usize,
    /// Poses published.
    pub found: usize,
    /// Of them right (ADD-S < 0.1 d to a distinct instance).
    pub right: usize,
    /// Of them wrong (ADD-S > 0.2 d to every instance).
    pub wrong: usize,
    /// Present instances a right pose found.
    pub present_found: usize,
    /// Kendall's τ of the published order against the true pickability (≥ 2 right poses).
    pub rank_tau: Option<f64>,
    /// The first published pose is right and of a part at least 90 % visible.
    pub first_free: bool,
    /// Regions, registrations, refusals.
    pub regions: usize,
    /// Registrations tried.
    pub registered: usize,
    /// Registrations the verification refused.
    pub refused: usize,
    /// Wall time of the trigger, ms.
    pub time_ms: f64,
    /// Confidence of each published pose, in order, and its ADD-S in diameters.
    pub poses: Vec<(f64, f64)>,
}

/// The report of `eval --instances`.
#[derive(Clone, Debug, Serialize)]
pub struct InstancesReport {
    /// The scene.
    pub scene_id: u32,
    /// The object.
    pub obj_id: u32,
    /// Most instances asked per trigger.
    pub max_instances: usize,
    /// Triggers (frames).
    pub triggers: usize,
    /// Sums over the triggers.
    pub present: usize,
    /// Present instances found (right poses).
    pub present_found: usize,
    /// Poses published.
    pub found: usize,
    /// Right poses.
    pub right: usize,
    /// Wrong poses: must be 0.
    pub wrong_pose_frames: usize,
    /// Median Kendall τ of the rank order.
    pub rank_tau_median: Option<f64>,
    /// Fraction of triggers whose first pose is a free part, rightly posed.
    pub first_free: f64,
    /// Time per trigger, ms.
    pub time_ms: Percentiles,
    /// Per trigger.
    pub rows: Vec<TriggerRow>,
}

/// Runs every frame of the scene as a trigger for up to `max` instances.
pub fn run(opts: &EvalOptions, max: usize) -> Result<InstancesReport, EvalError> {
    let (scene, mut pipeline) = scene_and_pipeline(opts)?;
    if let Some(dir) = &opts.state {
        // The stored reference, when there is one, skips regions of another colour.
        if let Ok(r) = ReferenceStore::new(dir).load() {
            pipeline = pipeline.with_reference(r);
        }
    }
    let points = pipeline.model().points.clone();
    let d = pipeline.model().diameter_m;
    let mut rows = Vec::new();
    for im in scene.image_ids() {
        let frame = scene.read_frame(im)?;
        let start = Instant::now();
        let result = pipeline.find_instances(&frame, max, None);
        let time_ms = start.elapsed().as_secs_f64() * 1e3;
        let truths: Vec<(PoseCo, f64)> = scene
            .gt
            .get(&im)
            .map(|list| {
                list.iter()
                    .enumerate()
                    .filter(|(_, g)| g.obj_id == opts.obj_id)
                    .map(|(i, g)| (g.pose(), scene.visib_fract(im, i).unwrap_or(1.0)))
                    .filter(|(_, v)| *v > 0.0)
                    .collect()
            })
            .unwrap_or_default();
        let true_pick = |(p, v): &(PoseCo, f64)| {
            let h = result
                .plane
                .map_or(0.0, |plane| height_above(&plane, &points, p));
            pickability(*v, h / d, 1.0, None)
        };
        let mut taken = vec![false; truths.len()];
        let (mut right, mut wrong) = (0, 0);
        let mut order = Vec::new();
        let mut poses = Vec::new();
        let mut first_free = false;
        for (n, f) in result.found.iter().enumerate() {
            let (best, err) = truths
                .iter()
                .enumerate()
                .map(|(i, (g, _))| (i, metrics::adds(&points, &f.pose, g) / d))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap_or((usize::MAX, f64::INFINITY));
            poses.push((f.confidence, err));
            if err < RIGHT && !taken[best] {
                taken[best] = true;
                right += 1;
                order.push(true_pick(&truths[best]));
                if n == 0 {
                    first_free = truths[best].1 >= 0.9;
                }
            } else if err > WRONG {
                wrong += 1;
            }
        }
        let present = truths.iter().filter(|(_, v)| *v >= PRESENT).count();
        let present_found = truths
            .iter()
            .zip(&taken)
            .filter(|((_, v), t)| *v >= PRESENT && **t)
            .count();
        rows.push(TriggerRow {
            im_id: im,
            in_view: truths.len(),
            present,
            found: result.found.len(),
            right,
            wrong,
            present_found,
            rank_tau: kendall_tau(&order),
            first_free,
            regions: result.regions,
            registered: result.registered,
            refused: result.refused,
            time_ms,
            poses,
        });
    }
    let sum = |f: fn(&TriggerRow) -> usize| rows.iter().map(f).sum::<usize>();
    let mut taus: Vec<f64> = rows.iter().filter_map(|r| r.rank_tau).collect();
    taus.sort_by(f64::total_cmp);
    let times: Vec<f64> = rows.iter().map(|r| r.time_ms).collect();
    Ok(InstancesReport {
        scene_id: opts.scene_id,
        obj_id: opts.obj_id,
        max_instances: max,
        triggers: rows.len(),
        present: sum(|r| r.present),
        present_found: sum(|r| r.present_found),
        found: sum(|r| r.found),
        right: sum(|r| r.right),
        wrong_pose_frames: sum(|r| r.wrong),
        rank_tau_median: taus.get(taus.len() / 2).copied(),
        first_free: rows.iter().filter(|r| r.first_free).count() as f64 / rows.len().max(1) as f64,
        time_ms: Percentiles::of(&times),
        rows,
    })
}

/// Two parts whose true pickabilities differ by less than this are equally pickable (two
/// free parts on the floor): their order is not scored.
const RANK_TIE: f64 = 0.05;

/// Kendall's τ of `published` (true pickabilities in the published order) against the order
/// that sorts them from most to least pickable, over the pairs that differ by more than
/// [`RANK_TIE`]: 1 when the same, −1 reversed; `None` without such a pair.
fn kendall_tau(published: &[f64]) -> Option<f64> {
    let n = published.len();
    let (mut agree, mut disagree) = (0i64, 0i64);
    for i in 0..n {
        for j in i + 1..n {
            // Published i before j: right when i is the more pickable.
            let diff = published[i] - published[j];
            if diff > RANK_TIE {
                agree += 1;
            } else if diff < -RANK_TIE {
                disagree += 1;
            }
        }
    }
    let pairs = agree + disagree;
    (pairs > 0).then(|| (agree - disagree) as f64 / pairs as f64)
}

#[cfg(test)]
mod tests {
    use super::kendall_tau;

    #[test]
    fn kendall_tau_of_orders() {
        assert_eq!(kendall_tau(&[3.0, 2.0, 1.0]), Some(1.0));
        assert_eq!(kendall_tau(&[1.0, 2.0, 3.0]), Some(-1.0));
        assert_eq!(kendall_tau(&[1.0]), None);
        // One swapped pair of three: (2 − 1) / 3.
        let t = kendall_tau(&[3.0, 1.0, 2.0]).unwrap();
        assert!((t - 1.0 / 3.0).abs() < 1e-12, "{t}");
        // Near-ties are not scored: only the pair (0.9, 0.5) counts.
        assert_eq!(kendall_tau(&[0.9, 0.89, 0.5]), Some(1.0));
        assert_eq!(kendall_tau(&[0.9, 0.89]), None);
    }
}
