//! Whether the published confidence can be trusted: every published pose's confidence
//! against whether it was right, over one run or pooled over a corpus of runs.
//!
//! A published pose is *right* when its ADD-S is under 0.1 d, *wrong* when it is over 0.2 d
//! or the part is not there at all (a pose of nothing), and *off* in between (not right, not
//! a crash either). The calibration reports:
//!
//! - a reliability table: confidence bins of 0.1 → poses, the fraction right, wrong ones;
//! - the AUROC of the confidence as a right-vs-not-right classifier (the probability that a
//!   right pose scores higher than a pose that is not right; ties count half);
//! - the lowest threshold at which wrong poses are at most 1 in 10 000 of those kept, and the
//!   fraction of right poses kept there; the same at a given threshold (the pipeline's).
//!
//! With fewer than 10 000 poses kept, "at most 1 in 10 000" means none: the threshold is
//! then the lowest one above every wrong pose's confidence.

use serde::{Deserialize, Serialize};

/// How a published pose compares with the ground truth.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Truth {
    /// ADD-S < 0.1 d.
    Right,
    /// 0.1 d ≤ ADD-S ≤ 0.2 d.
    Off,
    /// ADD-S > 0.2 d, or no part there.
    Wrong,
}

impl Truth {
    /// The truth of a pose `adds_m` off (ADD-S, metres; `None`: the part is not there) on a
    /// part of diameter `d`.
    pub fn of(adds_m: Option<f64>, d: f64) -> Truth {
        match adds_m {
            Some(e) if e < 0.1 * d => Truth::Right,
            Some(e) if e <= 0.2 * d => Truth::Off,
            _ => Truth::Wrong,
        }
    }
}

/// One bin of the reliability table.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Bin {
    /// Lower edge (inclusive).
    pub from: f64,
    /// Upper edge (exclusive; 1.0 is in the last bin).
    pub to: f64,
    /// Published poses in the bin.
    pub poses: usize,
    /// The fraction of them that were right (`None` for an empty bin).
    pub right_fraction: Option<f64>,
    /// Wrong poses in the bin.
    pub wrong: usize,
}

/// What a threshold keeps.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AtThreshold {
    /// The threshold: poses with at least this confidence are kept.
    pub threshold: f64,
    /// Poses kept.
    pub kept: usize,
    /// Wrong poses kept.
    pub wrong_kept: usize,
    /// Fraction of the right poses kept (`None` without right poses).
    pub right_kept_fraction: Option<f64>,
}

/// The calibration of a set of published poses.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Calibration {
    /// Published poses.
    pub poses: usize,
    /// Of which right, off and wrong.
    pub right: usize,
    /// 0.1–0.2 d.
    pub off: usize,
    /// Over 0.2 d or of nothing.
    pub wrong: usize,
    /// The reliability table.
    pub bins: Vec<Bin>,
    /// AUROC of confidence for right vs not right (`None` unless both occur).
    pub auroc: Option<f64>,
    /// The lowest threshold with at most 1 wrong pose in 10 000 kept.
    pub safe_threshold: AtThreshold,
    /// What the pipeline's own threshold keeps.
    pub at_default: AtThreshold,
}

/// The calibration of `poses` (confidence, truth); `default_threshold` is the pipeline's.
pub fn calibrate(poses: &[(f64, Truth)], default_threshold: f64) -> Calibration {
    let count = |t: Truth| poses.iter().filter(|p| p.1 == t).count();
    let bins = (0..10)
        .map(|b| {
            let (from, to) = (b as f64 / 10.0, (b + 1) as f64 / 10.0);
            let inside: Vec<_> = poses
                .iter()
                .filter(|(c, _)| *c >= from && (*c < to || (b == 9 && *c <= to)))
                .collect();
            let right = inside.iter().filter(|p| p.1 == Truth::Right).count();
            Bin {
                from,
                to,
                poses: inside.len(),
                right_fraction: (!inside.is_empty()).then(|| right as f64 / inside.len() as f64),
                wrong: inside.iter().filter(|p| p.1 == Truth::Wrong).count(),
            }
        })
        .collect();
    Calibration {
        poses: poses.len(),
        right: count(Truth::Right),
        off: count(Truth::Off),
        wrong: count(Truth::Wrong),
        bins,
        auroc: auroc(poses),
        safe_threshold: safe_threshold(poses),
        at_default: at(poses, default_threshold),
    }
}

/// What `threshold` keeps of `poses`.
pub fn at(poses: &[(f64, Truth)], threshold: f64) -> AtThreshold {
    let kept: Vec<_> = poses.iter().filter(|p| p.0 >= threshold).collect();
    let right = poses.iter().filter(|p| p.1 == Truth::Right).count();
    let right_kept = kept.iter().filter(|p| p.1 == Truth::Right).count();
    AtThreshold {
        threshold,
        kept: kept.len(),
        wrong_kept: kept.iter().filter(|p| p.1 == Truth::Wrong).count(),
        right_kept_fraction: (right > 0).then(|| right_kept as f64 / right as f64),
    }
}

/// The lowest threshold (among 0 and the confidences just above each pose's) with at most one
/// wrong pose in 10 000 kept.
fn safe_threshold(poses: &[(f64, Truth)]) -> AtThreshold {
    let mut candidates: Vec<f64> = std::iter::once(0.0)
        .chain(poses.iter().map(|p| next_up(p.0)))
        .collect();
    candidates.sort_by(f64::total_cmp);
    candidates.dedup();
    candidates
        .into_iter()
        .map(|t| at(poses, t))
        .find(|a| a.wrong_kept as f64 <= 1e-4 * a.kept as f64)
        .unwrap_or_else(|| at(poses, f64::INFINITY))
}

/// The next number above `c` (a threshold that keeps poses scoring more than `c`).
fn next_up(c: f64) -> f64 {
    if c.is_finite() {
        f64::from_bits(if c >= 0.0 {
            c.to_bits() + 1
        } else {
            c.to_bits() - 1
        })
    } else {
        c
    }
}

/// AUROC of the confidence for right vs not right, by ranks (ties count half).
fn auroc(poses: &[(f64, Truth)]) -> Option<f64> {
    let pos: Vec<f64> = poses
        .iter()
        .filter(|p| p.1 == Truth::Right)
        .map(|p| p.0)
        .collect();
    let mut neg: Vec<f64> = poses
        .iter()
        .filter(|p| p.1 != Truth::Right)
        .map(|p| p.0)
        .collect();
    if pos.is_empty() || neg.is_empty() {
        return None;
    }
    neg.sort_by(f64::total_cmp);
    let mut wins = 0.0;
    for &p in &pos {
        let below = neg.partition_point(|&n| n < p);
        let not_above = neg.partition_point(|&n| n <= p);
        wins += below as f64 + 0.5 * (not_above - below) as f64;
    }
    Some(wins / (pos.len() as f64 * neg.len() as f64))
}

/// The published poses of an eval report (`per_frame` records with a score and a truth).
pub fn read_report(path: &std::path::Path) -> Result<Vec<(f64, Truth)>, super::EvalError> {
    let bad = |why: String| super::EvalError::Dataset(format!("{}: {why}", path.display()));
    let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
    #[derive(Deserialize)]
    struct Record {
        score: Option<f64>,
        truth: Option<Truth>,
    }
    #[derive(Deserialize)]
    struct Report {
        per_frame: Vec<Record>,
    }
    let r: Report =
        serde_json::from_str(&text).map_err(|e| bad(format!("not an eval report: {e}")))?;
    Ok(r.per_frame
        .into_iter()
        .filter_map(|f| Some((f.score?, f.truth?)))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use Truth::*;

    #[test]
    fn truth_follows_the_diameter_fractions() {
        assert_eq!(Truth::of(Some(0.0009), 0.01), Right);
        assert_eq!(Truth::of(Some(0.0015), 0.01), Off);
        assert_eq!(Truth::of(Some(0.0021), 0.01), Wrong);
        assert_eq!(Truth::of(None, 0.01), Wrong, "a pose of nothing");
    }

    #[test]
    fn auroc_by_hand() {
        assert_eq!(auroc(&[(0.9, Right), (0.1, Wrong)]), Some(1.0));
        assert_eq!(auroc(&[(0.1, Right), (0.9, Wrong)]), Some(0.0));
        assert_eq!(auroc(&[(0.5, Right), (0.5, Off)]), Some(0.5));
        // Right at 0.9 and 0.4 against not-right at 0.5: one of two pairs ordered.
        assert_eq!(
            auroc(&[(0.9, Right), (0.4, Right), (0.5, Wrong)]),
            Some(0.5)
        );
        assert_eq!(auroc(&[(0.9, Right)]), None);
    }

    #[test]
    fn the_safe_threshold_sits_just_above_the_best_wrong_pose() {
        let poses = [
            (0.95, Right),
            (0.9, Right),
            (0.6, Wrong),
            (0.55, Right),
            (0.4, Off),
        ];
        let c = calibrate(&poses, 0.3);
        assert!(c.safe_threshold.threshold > 0.6 && c.safe_threshold.threshold < 0.6001);
        assert_eq!(c.safe_threshold.kept, 2);
        assert_eq!(c.safe_threshold.wrong_kept, 0);
        assert!((c.safe_threshold.right_kept_fraction.unwrap() - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(c.at_default.kept, 5);
        assert_eq!(c.at_default.wrong_kept, 1);
        assert_eq!((c.right, c.off, c.wrong), (3, 1, 1));
        assert_eq!(c.bins[9].poses, 2);
        assert_eq!(c.bins[6].wrong, 1);
        // Without wrong poses every pose is kept.
        let c = calibrate(&[(0.2, Right), (0.1, Off)], 0.3);
        assert_eq!(c.safe_threshold.threshold, 0.0);
    }
}
