//! The pipeline (DESIGN.md sections 1, 5 and 9): one frame in, one supervised result out.
//! `superpose eval` and the daemon run the same [`Pipeline`].
//!
//! States ([`Phase`], register 2): without a reference it waits for the click
//! ([`Request::Enroll`]); enrolled, it searches (matcher → prompts → segmenter → registration)
//! until a registration explains the observation; then it tracks (motion prediction, the
//! segmenter following the part from the previous mask and the predicted silhouette, a few ICP
//! iterations). Every tracked frame passes three tests ([`supervisor`]): the tracking quality,
//! the Lorentzian centroid distance between the mask and the pose (over the threshold: the part
//! is re-registered with the current mask at once), and the area memory. A failed test makes the
//! part lost: no pose is published, and the search runs from that very frame on, in every
//! frame for `search_burst`, then at the duty cycle `search_duty` (registration attempts per
//! frame), so a part that comes back is found within a few frames however long it was away.
//! After `memory_s` lost (or when the area memory fires) the state is "lost, memory re-search"
//! and the search uses the stored reference.
//!
//! Published poses are canonical among the part's symmetric equivalents and temporally
//! consistent: the equivalent closest to the last published rotation (at first registration,
//! the one closest to the camera's axes).
//!
//! Files: this one holds the step vocabulary and the state machine (`process`, requests,
//! enrollment); `track.rs` the tracking step and its checks, `rescue.rs` the quality-drop
//! rescue, `search.rs` the search, `supervisor.rs` the thresholds, the loss verdicts and
//! the tests.

mod instances;
mod rescue;
mod search;
pub mod supervisor;
mod track;
mod verify;
mod view;

use std::sync::Arc;
use std::time::{Duration, Instant};

use nalgebra::UnitQuaternion;

use crate::frame::RgbdFrame;
use crate::geometry::{Intrinsics, PoseCo};
use crate::imaging::Mask;
use crate::matching::Matcher;
use crate::pose::motion::ConstantVelocity;
use crate::pose::score::{WINDOW_RATIO, Window, render_window};
use crate::pose::verify::{Evidence, Refusal};
use crate::pose::{Candidate, NoPose, PoseEstimator, PoseModel};
use crate::render::Renderer;
use crate::segment::{Prompt, Segmenter};
use crate::state::{Reference, ReferenceStore};
pub use instances::{Found, Instances, Preference, height_above, pickability};
use supervisor::Supervisor;
pub use supervisor::{LossReason, Settings, Verdict};

/// Largest turn from the tracked pose a registration from a fresh segmentation may make.
const FRESH_TURN: f64 = 45.0 * std::f64::consts::PI / 180.0;
/// How much better than the tracked quality that registration must score.
const FRESH_MARGIN: f64 = 0.15;

/// A pose estimator, a segmenter and a matcher.
pub type Stages = (Box<dyn PoseEstimator>, Box<dyn Segmenter>, Box<dyn Matcher>);

/// Where the pipeline stands (register 2 shows it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// No reference: waiting for the click.
    WaitingForEnrollment,
    /// Enrolled, looking for the part (never found since start or a re-register command).
    Searching,
    /// Tracking: the pose is valid.
    Tracking,
    /// Lost for less than `memory`.
    LostShort,
    /// Lost for longer than `memory` (or the area memory fired): searching with the reference.
    LostMemory,
}

/// A request from the operator or the PLC, executed on the next frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Request {
    /// Enroll: segment the part at this pixel, register it, store the reference.
    Enroll {
        /// Pixel column.
        x: f64,
        /// Pixel row.
        y: f64,
    },
    /// Drop the current pose and register afresh.
    Reregister,
    /// Forget the stored reference.
    Forget,
}

/// What happened in a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Event {
    /// Nothing published.
    #[default]
    None,
    /// Enrolled at the click, pose registered.
    Enrolled,
    /// Registered (after a search, a re-register command, or a centroid-test failure).
    Registered,
    /// Tracked from the previous frame.
    Tracked,
    /// Tracking was lost in this frame.
    Lost,
}

impl Event {
    /// Lower-case name for reports and logs.
    pub fn name(&self) -> &'static str {
        match self {
            Event::None => "none",
            Event::Enrolled => "enrolled",
            Event::Registered => "registered",
            Event::Tracked => "tracked",
            Event::Lost => "lost",
        }
    }
}

/// Stage latencies of one frame, milliseconds (absent: the stage did not run).
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct Timings {
    /// Matcher (search prompts).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub matching: Option<f64>,
    /// Segmenter (all masks of the frame).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub segment: Option<f64>,
    /// Registration (all attempts of the frame).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub register: Option<f64>,
    /// Tracking step.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub track: Option<f64>,
}

fn add(slot: &mut Option<f64>, since: Instant) {
    *slot = Some(slot.unwrap_or(0.0) + since.elapsed().as_secs_f64() * 1e3);
}

/// Why a request (a click, a PLC command) failed. Nothing changed: the pipeline goes on
/// with what it had.
#[derive(Clone, Debug, thiserror::Error)]
pub enum RequestError {
    /// Re-register without a reference.
    #[error("nothing to re-register: no reference is enrolled")]
    NotEnrolled,
    /// The click is not on a part: the segmenter found nothing there.
    #[error("enroll at ({x:.0}, {y:.0}): {reason}")]
    NotOnPart {
        /// The click, pixels.
        x: f64,
        /// The click, pixels.
        y: f64,
        /// The segmenter's words.
        reason: String,
    },
    /// The mask gave no pose.
    #[error("enroll at ({x:.0}, {y:.0}): no pose: {reason}")]
    NoPose {
        /// The click, pixels.
        x: f64,
        /// The click, pixels.
        y: f64,
        /// The estimator's words.
        reason: String,
    },
    /// The click's registration did not pass the verification: nothing is enrolled or stored
    /// (the segment may hold a touching neighbour's pixels, and the pose is not known to be
    /// right); until a click is verified the search looks for the part with the segment.
    #[error("enroll at ({x:.0}, {y:.0}): the pose is not verified: {refusal}")]
    NotVerified {
        /// The click, pixels.
        x: f64,
        /// The click, pixels.
        y: f64,
        /// Why the verification refused the click's pose.
        refusal: Refusal,
    },
    /// The reference could not be stored (read-only or full state directory, no permission).
    #[error("enroll at ({x:.0}, {y:.0}): reference not stored: {error}")]
    NotStored {
        /// The click, pixels.
        x: f64,
        /// The click, pixels.
        y: f64,
        /// What the store said (names the path).
        error: crate::state::StateError,
    },
    /// The stored reference could not be removed.
    #[error("forget: {0}")]
    Forget(crate::state::StateError),
}

impl RequestError {
    /// Whether it is an enrollment that failed (error code 21 for the PLC).
    pub fn is_enrollment(&self) -> bool {
        matches!(
            self,
            RequestError::NotOnPart { .. }
                | RequestError::NoPose { .. }
                | RequestError::NotVerified { .. }
                | RequestError::NotStored { .. }
        )
    }
}

/// The result of one frame.
#[derive(Clone, Debug)]
pub struct Step {
    /// The phase after this frame.
    pub phase: Phase,
    /// What happened.
    pub event: Event,
    /// The valid pose of this frame and its confidence 0..1; `None`: no valid pose.
    pub pose: Option<(PoseCo, f64)>,
    /// The part's mask in this frame: with a pose, the pose's visible silhouette; otherwise
    /// the segmenter's mask, when it made one.
    pub mask: Option<Mask>,
    /// The segmenter's own mask, when it made one.
    pub segmenter_mask: Option<Mask>,
    /// Stage latencies.
    pub timings: Timings,
    /// How the frame's request ended (`Err` says why it failed).
    pub request: Option<Result<(), RequestError>>,
    /// Frames since a valid pose was last published.
    pub frames_since_seen: u32,
    /// Tracking was lost in this frame (`event` may still say the part was registered
    /// again in the same frame).
    pub lost: bool,
    /// Why the loss happened.
    pub loss_reason: Option<LossReason>,
    /// The supervisor's verdict on the tracked pose (`None`: nothing was tracked).
    pub verdict: Option<Verdict>,
    /// The evidence for the pose, when there is one (`pose::verify`).
    pub evidence: Option<Evidence>,
    /// A pose found in this frame but not published, and why (`pose::verify`).
    pub refused: Option<(PoseCo, Refusal)>,
    /// The candidates the search registered in this frame, in the order tried (the one
    /// published, if any, last), each with its evidence and the verification's verdict.
    pub candidates: Vec<SearchCandidate>,
    /// Camera pixels per pixel the frame's pose was found and verified at: 1 for the whole
    /// frame, more when a large part was tracked in a coarser view (`view.rs`).
    pub decimation: u32,
    /// The registration's other candidates, best first, where the verification has not
    /// weighed them yet: the registered pose is refused if one of them, another pose, passes
    /// too (`verify.rs`).
    pub rivals: Vec<Candidate>,
}

/// A candidate of the search (a prompt's segment, registered and verified).
#[derive(Clone, Debug)]
pub struct SearchCandidate {
    /// Its best registration.
    pub pose: PoseCo,
    /// That registration's render-and-compare score.
    pub score: f64,
    /// That registration's evidence.
    pub evidence: Evidence,
    /// The registration thresholds' verdict (`Ok`: it was published).
    pub verdict: Result<(), Refusal>,
}

impl Step {
    /// A step in `phase` in which nothing happened (yet).
    pub fn nothing(phase: Phase) -> Self {
        Step {
            phase,
            event: Event::None,
            pose: None,
            mask: None,
            segmenter_mask: None,
            timings: Timings::default(),
            request: None,
            frames_since_seen: 0,
            lost: false,
            loss_reason: None,
            verdict: None,
            evidence: None,
            refused: None,
            candidates: Vec::new(),
            decimation: 1,
            rivals: Vec::new(),
        }
    }
}

/// The supervised pipeline over one part.
pub struct Pipeline {
    model: PoseModel,
    estimator: Box<dyn PoseEstimator>,
    segmenter: Box<dyn Segmenter>,
    matcher: Box<dyn Matcher>,
    renderer: Renderer,
    /// The part rendered at the last pose verified in this frame (and the intrinsics of the
    /// frame or view it was rendered for), which the pose's mask reuses (cleared every frame).
    window: Option<(PoseCo, Intrinsics, Window)>,
    motion: ConstantVelocity,
    supervisor: Supervisor,
    store: Option<ReferenceStore>,
    reference: Option<Arc<Reference>>,
    /// The reference is a refused click's segment, held in memory for the search until a
    /// pose is verified (`enroll`): nothing is enrolled or stored yet.
    provisional: bool,
    /// Depth of the part's centre when the reference was taken (area normalisation).
    reference_depth: Option<f64>,
    oracle: bool,
    phase: Phase,
    prev_mask: Option<Mask>,
    last_published: Option<PoseCo>,
    lost_since: Option<Duration>,
    search_credit: f64,
    /// Running mean of the tracking quality since the last registration.
    usual_quality: Option<f64>,
    /// This frame's tracked pose as measured, where the published one holds a symmetric
    /// part's turn (`track.rs`, `steady_turn`): the motion model follows the measurement.
    measured: Option<PoseCo>,
    frames_since_seen: u32,
    frame_size: Option<(u32, u32)>,
}

impl Pipeline {
    /// A pipeline over `model`. Without a reference it waits for enrollment.
    pub fn new(
        model: PoseModel,
        estimator: Box<dyn PoseEstimator>,
        segmenter: Box<dyn Segmenter>,
        mut matcher: Box<dyn Matcher>,
        settings: Settings,
    ) -> Self {
        let mut motion = ConstantVelocity::new(model.center);
        // Damped: the velocity is the average of the last steps (weight 0.5 on the latest), so
        // a still part's noise is not carried on as momentum (`pose::motion`).
        motion.gain = 0.5;
        motion.rotation_gain = 0.5;
        matcher.fit_part(model.least_area_fraction);
        Pipeline {
            model,
            estimator,
            segmenter,
            matcher,
            renderer: Renderer::new(),
            window: None,
            motion,
            supervisor: Supervisor::new(settings),
            store: None,
            reference: None,
            provisional: false,
            reference_depth: None,
            oracle: false,
            phase: Phase::WaitingForEnrollment,
            prev_mask: None,
            last_published: None,
            lost_since: None,
            search_credit: 1.0,
            usual_quality: None,
            measured: None,
            frames_since_seen: 0,
            frame_size: None,
        }
    }

    /// Registration masks come from the caller (`eval --init gt-mask`): no enrollment, no
    /// segmenter, tracking without masks.
    pub fn with_oracle(mut self) -> Self {
        self.oracle = true;
        self.phase = Phase::Searching;
        self
    }

    /// Enrollment stores its reference in `store`.
    pub fn with_store(mut self, store: ReferenceStore) -> Self {
        self.store = Some(store);
        self
    }

    /// Starts from a reference (stored, or a user-made segmented image): searching, no click.
    pub fn with_reference(mut self, reference: Reference) -> Self {
        self.set_reference(reference);
        self.phase = Phase::Searching;
        self
    }

    /// Puts `reference` to use as the enrolled one (`enroll` marks a refused click's
    /// provisional after).
    fn set_reference(&mut self, reference: Reference) {
        self.provisional = false;
        self.reference_depth = reference
            .pose()
            .map(|p| p.transform_point(&self.model.center).z);
        self.supervisor.memory.initial_area = Some(reference.mask().count() as f64);
        self.reference = Some(Arc::new(reference));
    }

    /// Starts, on threads of their own, what the part and its reference need before they are
    /// used: the part's nearest-point index and the matcher's features of the reference (so
    /// that neither the first registration nor the first search waits for them). The daemon
    /// calls it for the recipe in use, at start and on a switch (a parked recipe prepares
    /// nothing); an enrollment prepares its new reference itself.
    pub fn prepare_in_background(&mut self) {
        self.model.warm_in_background();
        self.prepare_reference();
    }

    /// The matcher's features of the reference, on a thread of their own.
    fn prepare_reference(&mut self) {
        if let Some(r) = &self.reference {
            self.matcher.prepare_reference(r);
        }
    }

    /// The part.
    pub fn model(&self) -> &PoseModel {
        &self.model
    }

    /// The current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The enrolled reference, if any.
    pub fn reference(&self) -> Option<&Reference> {
        self.reference.as_deref()
    }

    /// Whether a reference is enrolled (or the oracle stands in for one).
    pub fn enrolled(&self) -> bool {
        self.oracle || (self.reference.is_some() && !self.provisional)
    }

    /// Whether a click is awaited: nothing is enrolled, or only a refused click's segment
    /// is being searched with (`enroll`), so a repeated click may do better.
    pub fn awaits_click(&self) -> bool {
        self.phase == Phase::WaitingForEnrollment || self.provisional
    }

    /// Names of the stages' backends: (segmenter, matcher, pose).
    pub fn backends(&self) -> (&'static str, &'static str, &'static str) {
        (
            if self.oracle {
                "oracle"
            } else {
                self.segmenter.name()
            },
            if self.oracle {
                "none"
            } else {
                self.matcher.name()
            },
            self.estimator.name(),
        )
    }

    /// Processes one frame. `request` is executed first; `oracle` is the ground-truth mask in
    /// oracle mode (ignored otherwise).
    pub fn process(
        &mut self,
        frame: &RgbdFrame,
        request: Option<Request>,
        oracle: Option<&Mask>,
    ) -> Step {
        let mut step = Step::nothing(self.phase);
        self.window = None;
        self.measured = None;
        let size = (frame.intrinsics.width, frame.intrinsics.height);
        if self.frame_size.is_some_and(|s| s != size) {
            // A new resolution: masks and predictions of the old one mean nothing here.
            tracing::warn!(
                "frame {}: the image is now {}×{}; registering afresh",
                frame.seq,
                size.0,
                size.1
            );
            if self.phase == Phase::Tracking {
                self.phase = Phase::Searching;
            }
            self.prev_mask = None;
            self.motion.reset();
        }
        self.frame_size = Some(size);
        if let Some(r) = request {
            step.request = Some(self.execute(r, frame, &mut step));
        }
        // The frame the step's pose and masks are in: a tracked part much larger in the image
        // than tracking needs is tracked in a coarser view around it (`view.rs`).
        let mut view = None;
        if self.phase == Phase::Tracking && step.event == Event::None {
            view = self.tracking_view(frame);
            let (work, decimation) = view
                .as_ref()
                .map_or((frame, 1), |v| (&v.frame, v.grid.step));
            self.track(work, decimation, oracle, &mut step);
        }
        let searching = |p: &Pipeline, step: &Step| {
            step.pose.is_none()
                && step.event != Event::Enrolled
                && matches!(
                    p.phase,
                    Phase::Searching | Phase::LostShort | Phase::LostMemory
                )
        };
        let searched = searching(self, &step);
        if searched {
            self.search_frame(frame, oracle, &mut step, &mut view);
        }
        if let Some(since) = self.lost_since
            && self.phase == Phase::LostShort
            && frame.stamp.saturating_sub(since) > self.supervisor.settings.memory
        {
            tracing::info!(
                "frame {}: lost for more than {:?}: memory re-search with the stored reference",
                frame.seq,
                self.supervisor.settings.memory
            );
            self.phase = Phase::LostMemory;
        }
        step.segmenter_mask = step.mask.clone();
        // Every pose, whatever found it, is verified before it is published.
        self.verify(view.as_ref().map_or(frame, |v| &v.frame), &mut step);
        // A tracked pose the verification refused is a loss as a failed tracking step is, and
        // the search repairs it in the same frame, as it does theirs.
        if !searched && step.lost && searching(self, &step) {
            self.search_frame(frame, oracle, &mut step, &mut view);
            step.segmenter_mask = step.mask.clone();
            self.verify(view.as_ref().map_or(frame, |v| &v.frame), &mut step);
        }
        let work = view.as_ref().map_or(frame, |v| &v.frame);
        // The mask of the pose: the model's silhouette where nothing is in front of it. It
        // is the pipeline's mask output and seeds the segmenter in the next frame; the
        // segmenter's own mask (independent of the pose) is what the tests above judged.
        if !self.oracle
            && let Some((p, _)) = step.pose
        {
            let m = self.pose_mask(work, &p);
            if m.count() > 0 {
                self.prev_mask = Some(m.clone());
                step.mask = Some(m);
            }
        }
        if let Some(v) = &view {
            self.lift_masks(v, frame, &mut step);
            step.decimation = v.grid.step;
        }
        if self.provisional && step.event == Event::Registered {
            self.complete_enrollment(frame, &mut step);
        }
        // Canonical and temporally consistent among symmetric equivalents.
        if let Some((p, s)) = step.pose {
            let reference = self
                .last_published
                .map_or(UnitQuaternion::identity(), |l| l.rotation());
            let p = self.model.symmetry.canonicalize(&p, &reference);
            step.pose = Some((p, s));
            let measured = self
                .measured
                .take()
                .filter(|_| step.event == Event::Tracked);
            self.motion
                .push(measured.map_or(p, |m| self.model.symmetry.canonicalize(&m, &p.rotation())));
            self.last_published = Some(p);
            self.frames_since_seen = 0;
        } else {
            self.frames_since_seen = self.frames_since_seen.saturating_add(1);
        }
        step.frames_since_seen = self.frames_since_seen;
        step.phase = self.phase;
        step
    }

    /// The search over the whole frame, at the level of the part's enrolled size: `view`
    /// becomes the search's view (the tracking's, if any, gives its masks back to the frame
    /// first).
    fn search_frame(
        &mut self,
        frame: &RgbdFrame,
        oracle: Option<&Mask>,
        step: &mut Step,
        view: &mut Option<view::View>,
    ) {
        if let Some(v) = view.take() {
            self.lift_masks(&v, frame, step);
        }
        // (Built only when the search will look: a rationed one may skip this frame.)
        *view = self
            .search_runs(frame.stamp)
            .then(|| self.search_view(frame))
            .flatten();
        let work = view.as_ref().map_or(frame, |v| &v.frame);
        self.search(work, oracle, step);
    }

    /// Pixels where the model at `pose` is visible in `frame`: its rendered silhouette minus
    /// the pixels where the observed depth lies clearly in front (an occluder).
    fn pose_mask(&mut self, frame: &RgbdFrame, pose: &PoseCo) -> Mask {
        let (w, h) = (frame.intrinsics.width, frame.intrinsics.height);
        self.with_window(frame, pose, |win, model| {
            visible_silhouette(win, model, frame)
        })
        .unwrap_or_else(|| Mask::new(w, h))
    }

    /// How far what lies in front of the part at `pose` moves the centroid of its silhouette
    /// in `frame`, pixels: the centroid of the visible silhouette less the whole one's (zero
    /// when nothing is in front, or nothing of the part is visible).
    fn occlusion_shift(&mut self, frame: &RgbdFrame, pose: &PoseCo) -> (f64, f64) {
        let (w, h) = (frame.intrinsics.width, frame.intrinsics.height);
        self.with_window(frame, pose, |win, model| {
            let whole = win.centroid(w, h, |_, _| true)?;
            let seen = win.centroid(w, h, visible_at(model, frame, 0.0))?;
            Some((seen.0 - whole.0, seen.1 - whole.1))
        })
        .flatten()
        .unwrap_or((0.0, 0.0))
    }

    /// `f` of the part rendered at `pose` in `frame` (the verification's window, rendered
    /// once per pose and frame); `None` when the part is behind the camera.
    fn with_window<R>(
        &mut self,
        frame: &RgbdFrame,
        pose: &PoseCo,
        f: impl FnOnce(&Window, &PoseModel) -> R,
    ) -> Option<R> {
        let cached = matches!(&self.window, Some((p, k, _))
            if p.isometry() == pose.isometry() && *k == frame.intrinsics);
        if !cached {
            self.window = render_window(
                &mut self.renderer,
                &self.model,
                &frame.intrinsics,
                pose,
                WINDOW_RATIO,
            )
            .map(|w| (*pose, frame.intrinsics, w));
        }
        self.window.as_ref().map(|(_, _, w)| f(w, &self.model))
    }

    fn execute(
        &mut self,
        r: Request,
        frame: &RgbdFrame,
        step: &mut Step,
    ) -> Result<(), RequestError> {
        match r {
            Request::Enroll { x, y } => self.enroll(frame, x, y, step),
            Request::Reregister => {
                if !self.enrolled() {
                    return Err(RequestError::NotEnrolled);
                }
                self.phase = Phase::Searching;
                self.search_credit = 1.0;
                self.motion.reset();
                Ok(())
            }
            Request::Forget => {
                self.reference = None;
                self.provisional = false;
                self.reference_depth = None;
                self.supervisor.memory.initial_area = None;
                if !self.oracle {
                    self.phase = Phase::WaitingForEnrollment;
                }
                self.motion.reset();
                self.prev_mask = None;
                match &self.store {
                    Some(s) => s.forget().map_err(RequestError::Forget),
                    None => Ok(()),
                }
            }
        }
    }

    fn enroll(
        &mut self,
        frame: &RgbdFrame,
        x: f64,
        y: f64,
        step: &mut Step,
    ) -> Result<(), RequestError> {
        let t0 = Instant::now();
        let click = Prompt::click(x, y);
        // Where the click's mask is refused (a colour model that cut the part below its least
        // size), the segmenter's other one stands in for it.
        let seg = self
            .segmenter
            .segment(frame, &click, self.model.size())
            .or_else(|e| {
                let other = self
                    .segmenter
                    .alternatives(frame, &click, self.model.size());
                other.into_iter().next().ok_or(e)
            });
        add(&mut step.timings.segment, t0);
        let seg = seg.map_err(|e| RequestError::NotOnPart {
            x,
            y,
            reason: e.to_string(),
        })?;
        let judged = self
            .register_click(frame, x, y, seg.mask, step)
            .map_err(|e| RequestError::NoPose {
                x,
                y,
                reason: e.to_string(),
            })?;
        let pose = self
            .model
            .symmetry
            .canonicalize(&judged.cands[0].pose, &UnitQuaternion::identity());
        if let Err(refusal) = judged.verdict {
            // The reference is what the search will look for for months: an image of a
            // refused pose's segment (merged with a touching look-alike, or half the table)
            // is neither stored nor enrolled. Where nothing is enrolled yet, the search
            // looks for the part with it in memory, and the first pose it verifies enrolls
            // that pose's visible silhouette (`complete_enrollment`); a verified reference
            // already enrolled stays as it is.
            step.evidence = Some(judged.evidence);
            step.refused = Some((pose, refusal));
            if self.reference.is_none() || self.provisional {
                self.set_reference(Reference::from_frame(
                    &frame.color,
                    &judged.mask,
                    pose,
                    frame.intrinsics,
                ));
                self.prepare_reference();
                self.provisional = true;
                self.phase = Phase::Searching;
                self.search_credit = 1.0;
                self.motion.reset();
            }
            return Err(RequestError::NotVerified { x, y, refusal });
        }
        let reference = Reference::from_frame(&frame.color, &judged.mask, pose, frame.intrinsics);
        if let Some(s) = &self.store {
            // Not stored (read-only or full state directory, no permission): the enrollment
            // failed and nothing changes — the previous reference stays, in memory and on
            // disk, so a restart finds what the pipeline uses.
            s.save(&reference)
                .map_err(|error| RequestError::NotStored { x, y, error })?;
        }
        self.set_reference(reference);
        self.prepare_reference();
        // The verification (in `process`) reads this evidence.
        step.evidence = Some(judged.evidence);
        self.accept(&judged.cands, judged.mask, step);
        step.event = Event::Enrolled;
        tracing::info!(
            "frame {}: enrolled at ({x:.0}, {y:.0}), score {:.2}",
            frame.seq,
            judged.cands[0].score
        );
        Ok(())
    }

    /// A refused click's search verified the step's registration: its visible silhouette (the
    /// step's mask) in `frame` is enrolled and stored as the reference, and the step is the
    /// enrollment. Where it cannot be
    /// stored, nothing is enrolled and the pose is not published, as for a click.
    fn complete_enrollment(&mut self, frame: &RgbdFrame, step: &mut Step) {
        let (Some((pose, _)), Some(mask)) = (step.pose, &step.mask) else {
            return;
        };
        let pose = self
            .model
            .symmetry
            .canonicalize(&pose, &UnitQuaternion::identity());
        let reference = Reference::from_frame(&frame.color, mask, pose, frame.intrinsics);
        if let Some(s) = &self.store
            && let Err(e) = s.save(&reference)
        {
            tracing::error!("frame {}: enrollment not completed: {e}", frame.seq);
            step.pose = None;
            self.phase = Phase::Searching;
            return;
        }
        self.set_reference(reference);
        self.prepare_reference();
        // The click's enrollment, completed (the metrics and the report count it so).
        step.event = Event::Enrolled;
        tracing::info!(
            "frame {}: enrolled from the search's verified pose after a refused click",
            frame.seq
        );
    }

    /// The click's registration: on the click's segment, or — where the verification refuses
    /// that one — on the segmenter's other masks of the click ([`Segmenter::alternatives`]),
    /// then on the segments the search's depth prompts near the click give, those
    /// that hold the clicked pixel (the same part, segmented from another seed point as a
    /// search would segment it; on a noisy table the click's segment took in a strip of it),
    /// the first verified one taken. `Err` only when nothing registers at all.
    fn register_click(
        &mut self,
        frame: &RgbdFrame,
        x: f64,
        y: f64,
        mask: Mask,
        step: &mut Step,
    ) -> Result<verify::Judged, NoPose> {
        let d = self.model.diameter_m;
        let first = self.register_judged(frame, mask.clone(), step);
        if first.as_ref().is_ok_and(|j| j.verdict.is_ok()) {
            return first;
        }
        let click = Prompt::click(x, y);
        for seg in self
            .segmenter
            .alternatives(frame, &click, self.model.size())
        {
            if let Some(judged) = self.verified_instead(frame, seg.mask, &mask, step) {
                tracing::debug!(
                    "frame {}: the click's segment refused; the segmenter's other one verified",
                    frame.seq
                );
                return Ok(judged);
            }
        }
        let (px, py) = (x.max(0.0) as u32, y.max(0.0) as u32);
        let prompts = self.matcher.locate(None, frame, d, Some((x, y)));
        for prompt in prompts.iter().take(self.supervisor.settings.max_candidates) {
            let Ok(seg) = self.segmenter.segment(frame, prompt, self.model.size()) else {
                continue;
            };
            if !seg.mask.get(px, py) {
                continue;
            }
            if let Some(judged) = self.verified_instead(frame, seg.mask, &mask, step) {
                tracing::debug!(
                    "frame {}: the click's segment refused; a prompt at {prompt:?} verified",
                    frame.seq
                );
                return Ok(judged);
            }
        }
        first
    }

    /// The registration on `other`, a mask of the click in place of its refused segment
    /// `refused`, where the verification passes it; `None` for a mask that is the refused
    /// one again (it registers as that did).
    fn verified_instead(
        &mut self,
        frame: &RgbdFrame,
        other: Mask,
        refused: &Mask,
        step: &mut Step,
    ) -> Option<verify::Judged> {
        if other.iou(refused) >= rescue::SAME_MASK_IOU {
            return None;
        }
        let judged = self.register_judged(frame, other, step).ok()?;
        judged.verdict.is_ok().then_some(judged)
    }

    /// A registration was accepted: publish it (once verified, its other candidates with it)
    /// and track from it.
    fn accept(&mut self, cands: &[Candidate], mask: Mask, step: &mut Step) {
        self.usual_quality = Some(cands[0].score);
        step.pose = Some((cands[0].pose, cands[0].score));
        step.rivals = cands[1..].to_vec();
        step.event = Event::Registered;
        step.mask = Some(mask.clone());
        self.prev_mask = Some(mask);
        self.phase = Phase::Tracking;
        self.lost_since = None;
        self.supervisor.memory.reset();
        if self.frames_since_seen > 0 {
            // A fresh start: the motion of the old track does not carry over.
            self.motion.reset();
        }
    }

    fn lose(&mut self, frame: &RgbdFrame, step: &mut Step, reason: LossReason) {
        tracing::info!("frame {}: tracking lost: {reason}", frame.seq);
        let memory = matches!(reason, LossReason::AreaMemory { .. });
        step.event = Event::Lost;
        step.pose = None;
        step.lost = true;
        step.loss_reason = Some(reason);
        self.phase = if memory {
            Phase::LostMemory
        } else {
            Phase::LostShort
        };
        self.lost_since = Some(frame.stamp);
        self.search_credit = 1.0;
        // The motion history stays: a registration in this same frame continues the track
        // (fast parts), and `accept` drops it after a gap.
    }
}

/// Whether the part rendered at depth `zr` in the frame pixel `i` is visible there: nothing
/// measured clearly in front of it (an occluder: more than a tenth of the part's diameter, at
/// least 3 mm and 3 σ of the frame's declared depth noise, nearer; and `slack_m` more, for a
/// pose that may be that far off).
fn visible_at<'a>(
    model: &PoseModel,
    frame: &'a RgbdFrame,
    slack_m: f64,
) -> impl Fn(usize, f32) -> bool + 'a {
    let least = (0.1 * model.diameter_m).max(0.003) as f32;
    let depth = &frame.depth.data;
    move |i, zr| {
        let tol = least.max(3.0 * frame.depth_sigma_at(zr)) + slack_m as f32;
        let z = depth[i];
        !(z > 0.0 && z < zr - tol)
    }
}

/// The pixels of `win` (the part rendered in `frame`) where it is visible ([`visible_at`]).
fn visible_silhouette(win: &Window, model: &PoseModel, frame: &RgbdFrame) -> Mask {
    let (w, h) = (frame.intrinsics.width, frame.intrinsics.height);
    win.silhouette(w, h, visible_at(model, frame, 0.0))
}
