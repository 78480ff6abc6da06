//! The supervisor (DESIGN.md section 9): its thresholds ([`Settings`], one home for their
//! defaults), its judgement of every tracked pose ([`Supervisor`] → [`Verdict`], with a typed
//! [`LossReason`]), and its tests — the robust Lorentzian centroid distance that detects
//! tracking loss, and the area memory that detects a long-term loss. The tracking step
//! (`track.rs`) gathers the evidence and acts on the verdict.
//!
//! Units. The paper compares D = log(1 + ‖c̄ − π(Hc)‖² / 2σ²), a distance in pixels, with
//! τ · diameter, a length in metres. Here the pixel offset between the mask's centroid and the
//! projected pose centre is converted to metres at the part's depth (offset_px · z / f), σ is
//! in metres (`sigma_m`), and the threshold goes through the same Lorentzian:
//! lost ⇔ D(offset_m) > D(τ · diameter). Because D is monotonic this is the same as
//! offset_m > τ · diameter — a centroid more than a fifth of the part's diameter away from
//! where the pose says the part is — and it does not depend on σ; σ shapes the reported
//! distance (logged, and comparable across parts of different sizes at different depths).

use std::time::Duration;

use crate::geometry::{Intrinsics, PoseCo};
use crate::imaging::Mask;
use crate::pose::verify::{Refusal, Thresholds};
use crate::pose::{NoPose, Tracked};

/// Thresholds of the supervisor (DESIGN.md section 9; `[pipeline]` in the config).
#[derive(Clone, Debug, PartialEq)]
pub struct Settings {
    /// τ: loss when the centroid offset exceeds τ · diameter.
    pub tau: f64,
    /// σ of the Lorentzian, metres.
    pub sigma_m: f64,
    /// α of the area memory.
    pub alpha: f64,
    /// t of the area memory, and the time lost after which the state becomes "memory".
    pub memory: Duration,
    /// Registration attempts per frame while lost (0..1].
    pub search_duty: f64,
    /// How long after a loss every frame is searched before the duty cycle rations it.
    pub search_burst: Duration,
    /// Tracking quality below which the part counts as lost.
    pub loss_quality: f64,
    /// Least colour agreement with the reference for a searched mask to be registered.
    pub min_colour_agreement: f64,
    /// Most candidates of the part's colour registered per search.
    pub max_candidates: usize,
    /// A tracked quality below this fraction of the track's running mean triggers a
    /// re-registration from the current mask (the better pose is kept).
    pub quality_drop: f64,
    /// Tracking quality below which the step is retried from the last pose (no velocity).
    pub confident_quality: f64,
    /// Weight of the measured rotation against the predicted one while tracking (1: no
    /// filtering).
    pub rotation_gain: f64,
    /// The least evidence a registered pose needs to be published.
    pub verify_register: Thresholds,
    /// The least evidence a tracked pose needs to be published.
    pub verify_track: Thresholds,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            tau: 0.2,
            sigma_m: 0.01,
            alpha: 0.6,
            memory: Duration::from_secs(10),
            search_duty: 0.25,
            search_burst: Duration::from_millis(200),
            loss_quality: 0.35,
            min_colour_agreement: 0.5,
            max_candidates: 3,
            rotation_gain: 0.5,
            confident_quality: 0.6,
            quality_drop: 0.85,
            verify_register: Thresholds::REGISTER,
            verify_track: Thresholds::TRACK,
        }
    }
}

/// The supervisor's decision on a tracked pose.
#[derive(Clone, Debug, PartialEq)]
pub enum Verdict {
    /// The pose explains the frame: publish it and go on tracking.
    Keep,
    /// The pose has drifted off the part's mask (the Lorentzian centroid test): register
    /// again from the mask at once.
    Reregister {
        /// The centroid's offset from the pose's centre, metres at the part's depth.
        offset_m: f64,
    },
    /// The part is lost.
    Lost(LossReason),
}

/// The supervisor: its thresholds and the area memory it keeps across frames.
#[derive(Clone, Debug)]
pub struct Supervisor {
    /// The thresholds.
    pub settings: Settings,
    /// The paper's memory mechanism.
    pub memory: AreaMemory,
}

impl Supervisor {
    /// A supervisor with `settings` and an empty memory.
    pub fn new(settings: Settings) -> Self {
        let memory = AreaMemory::new(settings.alpha, settings.memory);
        Supervisor { settings, memory }
    }

    /// The refined step itself: no fit, or a fit below `loss_quality`, is a loss.
    pub fn judge_fit(&self, result: &Result<Tracked, NoPose>) -> Verdict {
        match result {
            Ok(t) if t.quality >= self.settings.loss_quality => Verdict::Keep,
            Ok(t) => Verdict::Lost(LossReason::LowQuality {
                quality: t.quality,
                threshold: self.settings.loss_quality,
            }),
            Err(e) => Verdict::Lost(LossReason::TrackingFailed(e.to_string())),
        }
    }

    /// The tracked pose against this frame's mask: first the area memory (`area`: the mask's
    /// pixels normalised to the enrollment depth, at `now`), then the Lorentzian centroid
    /// test (`centroid`: `None` when it cannot be computed, which keeps the pose).
    pub fn judge_mask(
        &mut self,
        area: f64,
        now: Duration,
        centroid: Option<CentroidCheck>,
    ) -> Verdict {
        if self.memory.update(area, now) {
            return Verdict::Lost(LossReason::AreaMemory {
                alpha: self.settings.alpha,
                memory: self.settings.memory,
            });
        }
        match centroid {
            Some(c) if c.lost() => Verdict::Reregister {
                offset_m: c.offset_m,
            },
            _ => Verdict::Keep,
        }
    }
}

/// Why tracking was lost in a frame (the supervisor's verdicts; the text is what the log
/// and the eval report say).
#[derive(Clone, Debug, PartialEq)]
pub enum LossReason {
    /// The tracked pose explains the observation too poorly.
    LowQuality {
        /// Its render-and-compare quality.
        quality: f64,
        /// `loss_quality`.
        threshold: f64,
    },
    /// The tracking step itself failed (no observation to fit, …).
    TrackingFailed(String),
    /// The area memory: the part mostly hidden or gone for longer than `memory`.
    AreaMemory {
        /// α.
        alpha: f64,
        /// t.
        memory: Duration,
    },
    /// The pose found does not have the evidence to be published (`pose::verify`).
    Unverified(Refusal),
    /// The Lorentzian centroid test fired and the re-registration from the mask failed.
    CentroidOff {
        /// The centroid's offset from the pose's centre, metres at the part's depth.
        offset_m: f64,
        /// Why the registration failed.
        registration: String,
    },
}

impl std::fmt::Display for LossReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LossReason::LowQuality { quality, threshold } => {
                write!(f, "quality {quality:.2} below {threshold:.2}")
            }
            LossReason::TrackingFailed(e) => write!(f, "{e}"),
            LossReason::Unverified(r) => write!(f, "pose not verified: {r}"),
            LossReason::AreaMemory { alpha, memory } => write!(
                f,
                "mask smaller than {:.0} % of the enrolled area for more than {memory:?}",
                alpha * 100.0
            ),
            LossReason::CentroidOff {
                offset_m,
                registration,
            } => write!(
                f,
                "centroid {:.1} mm off the pose and re-registration failed: {registration}",
                offset_m * 1e3
            ),
        }
    }
}

/// The Lorentzian of a distance: log(1 + d² / 2σ²).
pub fn lorentzian(distance: f64, sigma: f64) -> f64 {
    (1.0 + distance * distance / (2.0 * sigma * sigma)).ln()
}

/// Centroid of a mask's pixels, or `None` for an empty mask.
pub fn centroid(mask: &Mask) -> Option<(f64, f64)> {
    let [x0, y0, bw, bh] = mask.bbox()?;
    let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
    for y in y0..y0 + bh {
        let row = (y * mask.width) as usize;
        for x in x0..x0 + bw {
            if mask.data[row + x as usize] {
                sx += x as f64;
                sy += y as f64;
                n += 1;
            }
        }
    }
    (n > 0).then(|| (sx / n as f64, sy / n as f64))
}

/// Result of the centroid test for one frame.
#[derive(Clone, Copy, Debug)]
pub struct CentroidCheck {
    /// Offset between the mask centroid and the projected centre, metres at the part's depth.
    pub offset_m: f64,
    /// The Lorentzian of that offset.
    pub distance: f64,
    /// The Lorentzian of τ · diameter.
    pub threshold: f64,
}

impl CentroidCheck {
    /// Whether the pose has drifted off the part.
    pub fn lost(&self) -> bool {
        self.distance > self.threshold
    }
}

/// The centroid test for `pose` (whose part centre, model frame, is `center`) against `mask`,
/// with `settings`' τ and σ. The mask's centroid is expected `shift_px` off the projected
/// centre: where something in front hides part of the silhouette, what it hides moves the
/// centroid of what is seen ([`Pipeline`](super::Pipeline) passes that shift while tracking;
/// (0, 0) is the paper's test). `None` when the mask is empty or the centre is behind the
/// camera.
pub fn centroid_check(
    mask: &Mask,
    pose: &PoseCo,
    center: &nalgebra::Point3<f64>,
    k: &Intrinsics,
    diameter_m: f64,
    settings: &Settings,
    shift_px: (f64, f64),
) -> Option<CentroidCheck> {
    let (mx, my) = centroid(mask)?;
    let c = pose.transform_point(center);
    let uv = k.project(&c)?;
    let (ex, ey) = (uv.x + shift_px.0, uv.y + shift_px.1);
    let px = ((ex - mx).powi(2) + (ey - my).powi(2)).sqrt();
    let offset_m = px * c.z / (0.5 * (k.fx + k.fy));
    let sigma_m = settings.sigma_m;
    Some(CentroidCheck {
        offset_m,
        distance: lorentzian(offset_m, sigma_m),
        threshold: lorentzian(settings.tau * diameter_m, sigma_m),
    })
}

/// The paper's memory mechanism: the part counts as lost for good when its mask has been
/// smaller than α · the area at enrollment for longer than t.
#[derive(Clone, Debug)]
pub struct AreaMemory {
    /// α.
    pub alpha: f64,
    /// t.
    pub duration: Duration,
    /// Mask area at enrollment, pixels (rescaled by the depth ratio when the part moves).
    pub initial_area: Option<f64>,
    small_since: Option<Duration>,
}

impl AreaMemory {
    /// The mechanism with the paper's α and t.
    pub fn new(alpha: f64, duration: Duration) -> Self {
        AreaMemory {
            alpha,
            duration,
            initial_area: None,
            small_since: None,
        }
    }

    /// Records this frame's mask area (pixels, normalised to the enrollment depth) at time
    /// `now`; true when the area has been below α · initial for longer than t.
    pub fn update(&mut self, area: f64, now: Duration) -> bool {
        let Some(initial) = self.initial_area else {
            return false;
        };
        if area >= self.alpha * initial {
            self.small_since = None;
            return false;
        }
        let since = *self.small_since.get_or_insert(now);
        now.saturating_sub(since) > self.duration
    }

    /// Starts over (after a re-registration).
    pub fn reset(&mut self) {
        self.small_since = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, UnitQuaternion, Vector3};

    #[test]
    fn lorentzian_by_hand() {
        assert_eq!(lorentzian(0.0, 1.0), 0.0);
        assert!((lorentzian(2.0, 1.0) - 3f64.ln()).abs() < 1e-12);
    }

    #[test]
    fn centroid_offset_is_metres_at_the_part_depth() {
        let k = Intrinsics::new(500.0, 500.0, 50.0, 50.0, 100, 100);
        let mut mask = Mask::new(100, 100);
        // A square centred on (60, 50): 10 px right of the principal point.
        for y in 45..56 {
            for x in 55..66 {
                mask.data[y * 100 + x] = true;
            }
        }
        let pose = PoseCo::from_parts(UnitQuaternion::identity(), Vector3::new(0.0, 0.0, 0.5));
        // τ 0.2, σ 10 mm.
        let s = Settings::default();
        let check = |d: f64, shift: (f64, f64)| {
            centroid_check(&mask, &pose, &Point3::origin(), &k, d, &s, shift).unwrap()
        };
        let c = check(0.05, (0.0, 0.0));
        // 10 px at 0.5 m with f = 500 px: 10 mm; τ·d = 10 mm: right at the threshold.
        assert!((c.offset_m - 0.01).abs() < 1e-9, "{}", c.offset_m);
        assert!(check(0.04, (0.0, 0.0)).lost());
        assert!(!check(0.06, (0.0, 0.0)).lost());
        // An occluder that hides the left of the silhouette moves the expected centroid
        // right: 8 px of it, and the mask lies 2 px (2 mm) off.
        let c = check(0.04, (8.0, 0.0));
        assert!((c.offset_m - 0.002).abs() < 1e-9, "{}", c.offset_m);
        assert!(!c.lost());
    }

    fn tracked(quality: f64) -> Result<Tracked, NoPose> {
        Ok(Tracked {
            pose: PoseCo::identity(),
            quality,
            inlier_fraction: 1.0,
        })
    }

    #[test]
    fn a_poor_or_failed_fit_is_a_loss_with_its_reason() {
        let s = Supervisor::new(Settings::default());
        assert_eq!(s.judge_fit(&tracked(0.9)), Verdict::Keep);
        assert_eq!(
            s.judge_fit(&tracked(0.2)),
            Verdict::Lost(LossReason::LowQuality {
                quality: 0.2,
                threshold: 0.35
            })
        );
        assert!(matches!(
            s.judge_fit(&Err(NoPose::NotInView)),
            Verdict::Lost(LossReason::TrackingFailed(_))
        ));
    }

    #[test]
    fn a_centroid_off_the_pose_asks_for_a_registration_and_memory_outranks_it() {
        let mut s = Supervisor::new(Settings::default());
        let off = CentroidCheck {
            offset_m: 0.02,
            distance: 2.0,
            threshold: 1.0,
        };
        let on = CentroidCheck {
            distance: 0.5,
            ..off
        };
        let t = Duration::from_secs;
        assert_eq!(s.judge_mask(100.0, t(0), Some(on)), Verdict::Keep);
        assert_eq!(s.judge_mask(100.0, t(0), None), Verdict::Keep);
        assert_eq!(
            s.judge_mask(100.0, t(0), Some(off)),
            Verdict::Reregister { offset_m: 0.02 }
        );
        s.memory.initial_area = Some(1000.0);
        assert_eq!(
            s.judge_mask(100.0, t(1), Some(off)),
            Verdict::Reregister { offset_m: 0.02 }
        );
        assert!(matches!(
            s.judge_mask(100.0, t(12), Some(on)),
            Verdict::Lost(LossReason::AreaMemory { .. })
        ));
    }

    #[test]
    fn memory_fires_only_after_t_below_alpha() {
        let s = Duration::from_secs;
        let mut m = AreaMemory::new(0.6, s(10));
        assert!(!m.update(0.0, s(0)), "no initial area yet");
        m.initial_area = Some(1000.0);
        assert!(!m.update(500.0, s(1)));
        assert!(!m.update(500.0, s(11)));
        assert!(m.update(500.0, s(12)));
        assert!(!m.update(700.0, s(13)), "a big enough mask resets it");
        assert!(!m.update(500.0, s(14)));
    }
}
