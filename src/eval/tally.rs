//! The running tally of an evaluation: each frame's step scored against the ground truth
//! (never fed back to the pipeline), and the report at the end.

use std::collections::BTreeMap;

use nalgebra::Point3;

use super::calibration::{self, Truth};
use super::{CandidateRecord, FrameMs, FrameRecord, InitMode, Percentiles, Report, metrics};
use crate::bop::ResultRow;
use crate::geometry::PoseCo;
use crate::imaging::Mask;
use crate::mesh::symmetry::SymmetryGroup;
use crate::pipeline::{Event, Step};

/// The ground truth of one frame.
pub(super) struct Truths<'a> {
    /// The part's pose, when it is in the frame at all.
    pub pose: Option<PoseCo>,
    /// Its visible fraction (0 when absent).
    pub visib: f64,
    /// Its visible mask.
    pub mask: Option<&'a Mask>,
}

impl Truths<'_> {
    /// The part counts as visible (the accuracy's frames) from 10 % visible on.
    pub fn visible(&self) -> bool {
        self.pose.is_some() && self.visib >= 0.1
    }
}

pub(super) struct Tally {
    init: InitMode,
    points: Vec<Point3<f32>>,
    d: f64,
    symmetry: SymmetryGroup,
    /// The pipeline's acceptance threshold, for the calibration's "at default".
    accept: f64,
    t_match: Vec<f64>,
    t_segment: Vec<f64>,
    t_register: Vec<f64>,
    t_track: Vec<f64>,
    t_e2e: Vec<f64>,
    err_add: Vec<f64>,
    err_adds: Vec<f64>,
    err_sym: Vec<f64>,
    ious: Vec<f64>,
    seg_ious: Vec<f64>,
    false_pose: usize,
    wrong_pose: usize,
    sym_wrong_pose: usize,
    refused_right: usize,
    refused_wrong: usize,
    losses: usize,
    recoveries: usize,
    jumps: usize,
    frames_with_pose: usize,
    waiting_since: Option<usize>,
    max_recover: Option<usize>,
    prev: Option<(Option<PoseCo>, Option<PoseCo>)>,
    ever_published: bool,
    confidences: Vec<(f64, Truth)>,
    pub per_frame: Vec<FrameRecord>,
    pub rows: Vec<ResultRow>,
}

impl Tally {
    pub fn new(
        init: InitMode,
        points: Vec<Point3<f32>>,
        d: f64,
        symmetry: SymmetryGroup,
        accept: f64,
    ) -> Self {
        Tally {
            init,
            points,
            d,
            symmetry,
            accept,
            t_match: Vec::new(),
            t_segment: Vec::new(),
            t_register: Vec::new(),
            t_track: Vec::new(),
            t_e2e: Vec::new(),
            err_add: Vec::new(),
            err_adds: Vec::new(),
            err_sym: Vec::new(),
            ious: Vec::new(),
            seg_ious: Vec::new(),
            false_pose: 0,
            wrong_pose: 0,
            sym_wrong_pose: 0,
            refused_right: 0,
            refused_wrong: 0,
            losses: 0,
            recoveries: 0,
            jumps: 0,
            frames_with_pose: 0,
            waiting_since: None,
            max_recover: None,
            prev: None,
            ever_published: false,
            confidences: Vec::new(),
            per_frame: Vec::new(),
            rows: Vec::new(),
        }
    }

    /// Frame `n` (image `im`), its step (`e2e_ms` end to end) and its truth.
    pub fn frame(&mut self, n: usize, row: ResultRow, step: &Step, e2e_ms: f64, truth: &Truths) {
        self.t_e2e.push(e2e_ms);
        let t = step.timings;
        for (v, x) in [
            (&mut self.t_match, t.matching),
            (&mut self.t_segment, t.segment),
            (&mut self.t_register, t.register),
            (&mut self.t_track, t.track),
        ] {
            v.extend(x);
        }
        if step.lost {
            self.losses += 1;
            self.waiting_since.get_or_insert(n);
        }
        self.masks(step, truth);
        let published = step.pose;
        if published.is_some() && matches!(step.event, Event::Registered) && self.ever_published {
            self.recoveries += usize::from(self.waiting_since.is_some() || step.lost);
        }
        self.ever_published |= published.is_some();

        let visible = truth.visible();
        if visible && self.waiting_since.is_none() && published.is_none() {
            self.waiting_since = Some(n);
        }
        if !visible {
            self.waiting_since = None;
        }
        let pose_now = published.map(|p| p.0);
        // Right, off or wrong, the part visible or not.
        let truth_of = |p: &PoseCo| {
            let adds = truth.pose.map(|g| metrics::adds(&self.points, p, &g));
            Truth::of(adds, self.d)
        };
        let published_truth = published.map(|(p, _)| truth_of(&p));
        let refused_truth = step.refused.map(|(p, _)| truth_of(&p));
        if let (Some((p, s)), Some(verdict)) = (published, published_truth) {
            self.frames_with_pose += 1;
            self.rows.push(ResultRow {
                score: s,
                pose: p,
                time_s: e2e_ms / 1e3,
                ..row
            });
            self.wrong_pose += usize::from(verdict == Truth::Wrong);
            self.confidences.push((s, verdict));
        }
        let mut record = FrameRecord {
            im_id: row.im_id,
            event: step.event.name(),
            score: published.map(|p| p.1),
            adds_mm: None,
            sym_add_mm: None,
            rotation_step_deg: None,
            gt_rotation_step_deg: None,
            visib_fract: truth.visib,
            truth: published_truth,
            refused_truth,
            evidence: step.evidence,
            loss_reason: step.loss_reason.as_ref().map(|r| r.to_string()),
            search_candidates: step
                .candidates
                .iter()
                .map(|c| CandidateRecord {
                    truth: truth_of(&c.pose),
                    refusal: c.verdict.err().map(|r| r.to_string()),
                    confidence: crate::pose::verify::confidence(c.score, &c.evidence),
                    evidence: c.evidence,
                })
                .collect(),
            decimation: step.decimation,
            ms: FrameMs {
                e2e: e2e_ms,
                stages: step.timings,
            },
        };
        self.refused_right += usize::from(refused_truth == Some(Truth::Right));
        self.refused_wrong += usize::from(refused_truth == Some(Truth::Wrong));
        if visible {
            self.visible_frame(n, pose_now, truth, &mut record);
        } else if pose_now.is_some() && truth.pose.is_none() {
            self.false_pose += 1;
        }
        if let (Some((Some(p0), Some(g0))), Some(p1), Some(g1)) = (self.prev, pose_now, truth.pose)
        {
            // The turn about the symmetry axis, where a wrong equivalent shows up.
            let (step, gt_step) = (
                self.symmetry.twist_between(&p0, &p1).to_degrees(),
                self.symmetry.twist_between(&g0, &g1).to_degrees(),
            );
            record.rotation_step_deg = Some(step);
            record.gt_rotation_step_deg = Some(gt_step);
            if step > gt_step + 2.0 {
                self.jumps += 1;
            }
        }
        self.prev = Some((pose_now, truth.pose));
        self.per_frame.push(record);
    }

    /// The masks' IoU with the visible ground truth.
    fn masks(&mut self, step: &Step, truth: &Truths) {
        if self.init == InitMode::GtMask {
            if matches!(step.event, Event::Registered) {
                self.ious.push(1.0);
            }
        } else if let Some(g) = truth.mask {
            if let Some(m) = &step.mask {
                self.ious.push(m.iou(g));
            }
            if let Some(m) = &step.segmenter_mask {
                self.seg_ious.push(m.iou(g));
            }
        }
    }

    /// The accuracy of a frame with the part visible.
    fn visible_frame(
        &mut self,
        n: usize,
        pose_now: Option<PoseCo>,
        truth: &Truths,
        record: &mut FrameRecord,
    ) {
        let gtp = truth.pose.expect("visible has a pose");
        let (a, s, y) = match pose_now {
            Some(p) => (
                metrics::add(&self.points, &p, &gtp),
                metrics::adds(&self.points, &p, &gtp),
                metrics::sym_add(&self.points, &p, &gtp, &self.symmetry),
            ),
            None => (f64::INFINITY, f64::INFINITY, f64::INFINITY),
        };
        self.err_add.push(a);
        self.err_adds.push(s);
        self.err_sym.push(y);
        if pose_now.is_some() {
            record.adds_mm = Some(s * 1e3);
            record.sym_add_mm = Some(y * 1e3);
            self.sym_wrong_pose += usize::from(y > 0.2 * self.d);
        }
        if s < 0.1 * self.d {
            if let Some(w) = self.waiting_since.take() {
                self.max_recover = Some(self.max_recover.unwrap_or(0).max(n - w));
            }
        } else if pose_now.is_some() {
            self.false_pose += 1;
        }
    }

    /// The report (`frames` processed; the stages' names).
    pub fn report(self, frames: usize, backends: (&str, &str, &str)) -> (Report, Vec<ResultRow>) {
        let d = self.d;
        let mut latency = BTreeMap::new();
        for (name, v) in [
            ("match", &self.t_match),
            ("segment", &self.t_segment),
            ("register", &self.t_register),
            ("track", &self.t_track),
            ("end_to_end", &self.t_e2e),
        ] {
            latency.insert(name.to_string(), Percentiles::of(v));
        }
        let (segmenter, matcher, pose) = backends;
        let backends: BTreeMap<String, String> = [
            ("segmenter", segmenter),
            ("matcher", matcher),
            ("pose", pose),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
        let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
        let report = Report {
            frames,
            frames_with_gt: self.err_adds.len(),
            frames_with_pose: self.frames_with_pose,
            add_accuracy: metrics::accuracy(&self.err_add, 0.1 * d),
            adds_accuracy: metrics::accuracy(&self.err_adds, 0.1 * d),
            sym_add_accuracy: metrics::accuracy(&self.err_sym, 0.1 * d),
            auc_add: metrics::auc(&self.err_add, 0.1),
            auc_adds: metrics::auc(&self.err_adds, 0.1),
            mean_iou: mean(&self.ious),
            segmenter_iou: mean(&self.seg_ious),
            false_pose_frames: self.false_pose,
            wrong_pose_frames: self.wrong_pose,
            sym_wrong_pose_frames: self.sym_wrong_pose,
            refused_right_frames: self.refused_right,
            refused_wrong_frames: self.refused_wrong,
            loss_events: self.losses,
            recoveries: self.recoveries,
            max_frames_to_recover: self.max_recover,
            symmetry_jumps: self.jumps,
            confidence: calibration::calibrate(&self.confidences, self.accept),
            latency_ms: latency,
            segmenter: segmenter.into(),
            backends,
            symmetry: self.symmetry.description.clone(),
            diameter_mm: d * 1000.0,
            realtime: None,
            per_frame: self.per_frame,
        };
        (report, self.rows)
    }
}
