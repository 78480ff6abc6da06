//! Pose estimation (DESIGN.md sections 1 and 9): the [`PoseEstimator`] trait, the prepared
//! [`PoseModel`] every estimator works on, and the classical estimator ([`geometric`]).
//!
//! `register` finds the pose from one frame and a mask of the part, with no prior; `track`
//! refines a predicted pose on the next frame. Both say "no pose" with a reason
//! ([`NoPose`]) rather than return a guess. The FoundationPose ONNX estimator implements the
//! same trait.

pub mod appearance;
pub mod foundationpose;
pub mod geometric;
pub mod hypotheses;
pub mod icp;
pub mod motion;
pub mod observe;
pub mod score;
pub mod verify;

use std::sync::Arc;

use nalgebra::{Point3, Vector3};
use thiserror::Error;

use crate::frame::RgbdFrame;
use crate::geometry::{NearestGrid, PoseCo};
use crate::imaging::Mask;
use crate::mesh::Mesh;
use crate::mesh::symmetry::{self, SymmetryGroup, SymmetrySpec};
use crate::segment::PartSize;

pub use geometric::GeometricEstimator;

/// Why an estimator returned no pose for a frame.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum NoPose {
    /// The mask is empty or outside the image.
    #[error("the mask is empty")]
    EmptyMask,
    /// Too few pixels with valid depth where the part is (a depth hole, a dark part).
    #[error("only {found} pixels with valid depth on the part (need {needed})")]
    TooFewDepthPixels {
        /// Valid pixels found.
        found: usize,
        /// Minimum required.
        needed: usize,
    },
    /// The mask and the frame do not have the same size.
    #[error("mask is {mask_w}×{mask_h} but the frame is {frame_w}×{frame_h}")]
    SizeMismatch {
        /// Mask width.
        mask_w: u32,
        /// Mask height.
        mask_h: u32,
        /// Frame width.
        frame_w: u32,
        /// Frame height.
        frame_h: u32,
    },
    /// The best pose found does not explain the observation.
    #[error("best pose scores {score:.2}, below the acceptance threshold {threshold:.2}")]
    LowScore {
        /// Best score.
        score: f64,
        /// Threshold.
        threshold: f64,
    },
    /// The predicted part is behind the camera or outside the image.
    #[error("the predicted part is not in view")]
    NotInView,
    /// The learned estimator itself failed (an ONNX Runtime error): not a judgement on the
    /// frame, and logged as a fault.
    #[error("the pose model failed: {0}")]
    ModelFailed(String),
}

/// A ranked pose hypothesis.
#[derive(Clone, Copy, Debug)]
pub struct Candidate {
    /// Object-to-camera pose (the CAD file's frame).
    pub pose: PoseCo,
    /// Confidence 0..1 (see [`score`]).
    pub score: f64,
}

/// The result of one tracking step.
#[derive(Clone, Copy, Debug)]
pub struct Tracked {
    /// Refined pose.
    pub pose: PoseCo,
    /// Quality 0..1, the same render-and-compare score as registration: the supervisor
    /// declares a loss when it drops.
    pub quality: f64,
    /// Observed points that agree with the model (within the final ICP distance), 0..1.
    pub inlier_fraction: f64,
}

/// Surface samples of a part: ICP's and the score's fixed budget, whatever the CAD's size.
pub const SURFACE_SAMPLES: usize = 4000;

/// Widest ICP correspondence gate the nearest-sample grid answers in constant time, in
/// diameters (the registration's first gate); wider searches use the k-d tree.
pub const ICP_REACH: f64 = 0.25;

/// Most cells of the nearest-sample grid (a long thin part gets coarser cells).
const GRID_CELLS: usize = 150_000;

/// A part prepared for pose estimation: the mesh, a dense surface sample with normals and its
/// nearest-point index (model frame), the diameter and centre, and the symmetry group.
pub struct PoseModel {
    /// The mesh (metres, CAD frame).
    pub mesh: Arc<Mesh>,
    /// Surface samples, model frame.
    pub points: Vec<Point3<f32>>,
    /// Unit normals of the samples.
    pub normals: Vec<Vector3<f32>>,
    /// Nearest-sample index over `points` (exact; constant time for searches within
    /// [`ICP_REACH`] diameters). Shared, so that [`PoseModel::warm_in_background`] can fill
    /// it while the model is in use.
    pub nearest: Arc<NearestGrid>,
    /// Diameter, metres.
    pub diameter_m: f64,
    /// The part's thinnest extent, metres ([`Mesh::thickness`]).
    pub thickness_m: f64,
    /// Bounding-box centre, model frame.
    pub center: Point3<f64>,
    /// Radius of the sphere about `center` that holds the whole part, metres.
    pub radius_m: f64,
    /// Symmetries.
    pub symmetry: SymmetryGroup,
    /// Coarser copies of `mesh` for rendering, finest first (see [`PoseModel::mesh_at`]).
    pub levels: Vec<Level>,
    /// The least share of its diameter's disc the part's silhouette covers, over the 42
    /// icosphere views (seen from 10 diameters): a gear seen edge-on, a peg end-on (the 12 mm
    /// IndustReal peg: 0.06). How small a blob the search may take for the part.
    pub least_area_fraction: f64,
    /// The shape's symmetries its colours may break ([`appearance::twins`]), found at the
    /// first registration or by [`PoseModel::warm`] (shared with the warming thread).
    twins: Arc<std::sync::OnceLock<Vec<nalgebra::Isometry3<f64>>>>,
}

/// [`PoseModel::least_area_fraction`] of `model`: its silhouette rendered from the 42
/// icosphere views, 80 pixels across at 10 diameters, over its diameter's disc there.
fn least_area_fraction(model: &PoseModel) -> f64 {
    const SIDE: u32 = 160;
    let d = model.diameter_m;
    let f = 800.0;
    let half = SIDE as f64 / 2.0;
    let k = crate::geometry::Intrinsics::new(f, f, half, half, SIDE, SIDE);
    let disc = std::f64::consts::PI * (0.5 * f / 10.0).powi(2);
    let mut renderer = crate::render::Renderer::new();
    let (views, _) = crate::mesh::primitives::icosphere_points(1);
    views
        .iter()
        .filter_map(|v| {
            let look = hypotheses::looking_from(v);
            let t = Vector3::new(0.0, 0.0, 10.0 * d) - look * model.center.coords;
            let pose = PoseCo::from_parts(look, t);
            let w = score::render_window(&mut renderer, model, &k, &pose, score::WINDOW_RATIO)?;
            Some(w.depth.iter().filter(|&&z| z > 0.0).count() as f64 / disc)
        })
        .fold(1.0, f64::min)
}

/// A level of detail: the mesh with its vertices clustered on a grid of `cell_m`.
pub struct Level {
    /// Clustering cell, metres.
    pub cell_m: f64,
    /// The coarser mesh (same frame and units).
    pub mesh: Mesh,
}

/// Levels of detail are built at cells of the diameter over these: 1/1024 (a part 2000 px
/// across) to 1/32 (a part 64 px across), in steps of √2 (a render's level is then at most
/// √2 finer than its pixel needs, where steps of 2 left crops of FoundationPose's 160 px on
/// a level 1.7 × finer: 47 % more triangles on the small gear).
const LEVEL_DIVISORS: [f64; 11] = [
    1024.0, 724.0, 512.0, 362.0, 256.0, 181.0, 128.0, 90.5, 64.0, 45.3, 32.0,
];

/// A level is kept only if it has at most this fraction of the triangles of the previous one
/// (a flat-faced CAD stops shrinking once its cells pass its facets).
const LEVEL_REDUCTION: f64 = 0.9;

/// The levels of detail of `mesh` (diameter `d`), finest first.
fn levels_of(mesh: &Mesh, d: f64) -> Vec<Level> {
    let mut levels: Vec<Level> = Vec::new();
    for div in LEVEL_DIVISORS {
        let cell_m = d / div;
        let coarser = mesh.clustered(cell_m);
        let previous = levels
            .last()
            .map_or(mesh.triangles.len(), |l| l.mesh.triangles.len());
        if (coarser.triangles.len() as f64) <= LEVEL_REDUCTION * previous as f64 {
            levels.push(Level {
                cell_m,
                mesh: coarser,
            });
        }
    }
    levels
}

impl PoseModel {
    /// The mesh to render at `pose` under `k`: the coarsest level whose cell is at most half
    /// a pixel at the part's nearest depth (its silhouette and depth then stay within a pixel
    /// of the full mesh's), else the full mesh. The cost of a render then follows the part's
    /// size in the image, not the CAD's triangle count.
    pub fn mesh_at(&self, k: &crate::geometry::Intrinsics, pose: &PoseCo) -> &Mesh {
        let z = pose.transform_point(&self.center).z - 0.5 * self.diameter_m;
        let pixel_m = z.max(1e-3) / k.fx.max(k.fy);
        self.mesh_for_pixel(pixel_m)
    }

    /// The coarsest mesh whose clustering cell is at most half of `pixel_m`.
    pub fn mesh_for_pixel(&self, pixel_m: f64) -> &Mesh {
        self.levels
            .iter()
            .rev()
            .find(|l| l.cell_m <= 0.5 * pixel_m)
            .map_or(&*self.mesh, |l| &l.mesh)
    }

    /// The part's size as a segmenter takes it.
    pub fn size(&self) -> PartSize {
        PartSize {
            diameter_m: self.diameter_m,
            thickness_m: self.thickness_m,
        }
    }

    /// Prepares `mesh`. `Auto` symmetry is detected (and logged); explicit axes pass through
    /// the mesh's bounding-box centre.
    pub fn new(mesh: Arc<Mesh>, symmetry: &SymmetrySpec) -> PoseModel {
        let samples = mesh.sample_surface(SURFACE_SAMPLES, 0x5eed);
        let points: Vec<Point3<f32>> = samples.iter().map(|s| s.position).collect();
        let diameter_m = mesh.diameter();
        // Cells about 1.5 sample spacings wide: a handful of candidates each near the surface.
        let spacing = (mesh.surface_area() / SURFACE_SAMPLES as f64).sqrt();
        let nearest = Arc::new(NearestGrid::new(
            &points,
            (1.5 * spacing) as f32,
            (ICP_REACH * diameter_m) as f32,
            GRID_CELLS,
        ));
        let normals = samples.iter().map(|s| s.normal).collect();
        let center = mesh.bbox_center();
        let radius_m = mesh.radius();
        let group = match symmetry {
            SymmetrySpec::None => SymmetryGroup::none(),
            SymmetrySpec::Auto => symmetry::detect(&mesh),
            SymmetrySpec::Discrete { order, axis, flip } => {
                SymmetryGroup::discrete(*order, *axis, center).with_flip(*flip, center)
            }
            SymmetrySpec::Continuous { axis, flip } => {
                SymmetryGroup::continuous(*axis, center).with_flip(*flip, center)
            }
        };
        let mut model = PoseModel {
            levels: levels_of(&mesh, diameter_m),
            nearest,
            diameter_m,
            thickness_m: mesh.thickness(),
            points,
            normals,
            center,
            radius_m,
            symmetry: group,
            mesh,
            least_area_fraction: 0.0,
            twins: Arc::default(),
        };
        model.least_area_fraction = least_area_fraction(&model);
        model
    }

    /// Fills the nearest-point index now (every cell of [`NearestGrid`]), so that no
    /// registration pays for the cells it visits first: on the mustard bottle the first
    /// registration after load took 355 ms, the next ones 57–61 ms (252 hypotheses). The
    /// answers are the same; only the time moves here. Finds the part's colour twins too
    /// ([`PoseModel::twins`]). What the daemon does before its first frame, and `eval`
    /// before it starts timing.
    pub fn warm(&self) {
        self.nearest.warm();
        self.twins();
    }

    /// [`PoseModel::warm`] on a thread of its own, while the model is already used (a query
    /// in a cell not filled yet fills it itself, or waits for the warming thread to finish
    /// that cell).
    pub fn warm_in_background(&self) {
        let nearest = self.nearest.clone();
        let (twins, mesh, group) = (self.twins.clone(), self.mesh.clone(), self.symmetry.clone());
        let spawned = std::thread::Builder::new()
            .name("nearest-warm".into())
            .spawn(move || {
                nearest.warm();
                twins.get_or_init(|| appearance::twins(&mesh, &group));
            });
        if let Err(e) = spawned {
            tracing::warn!("cannot start the thread that prepares the part's index: {e}");
        }
    }

    /// The shape's symmetries that its colours may break (model frame; empty for most
    /// parts): [`appearance::twins`] of the mesh and the part's symmetry group, found at the
    /// first call (so `symmetry` is set before the model is used, as [`PoseModel::with_group`]
    /// does).
    pub fn twins(&self) -> &[nalgebra::Isometry3<f64>] {
        self.twins
            .get_or_init(|| appearance::twins(&self.mesh, &self.symmetry))
    }

    /// With a known symmetry group (e.g. from BOP `models_info.json`).
    pub fn with_group(mesh: Arc<Mesh>, group: SymmetryGroup) -> PoseModel {
        let mut m = PoseModel::new(mesh, &SymmetrySpec::None);
        m.symmetry = group;
        m
    }
}

/// A pose estimator: registration from a mask, tracking from a prediction.
pub trait PoseEstimator: Send {
    /// Short name for reports ("geometric", "foundationpose").
    fn name(&self) -> &'static str;

    /// Finds the part from `mask` in `frame`: candidates, the registration first, then the
    /// others (the pipeline's rivals of it: a different pose among them that passes the
    /// verification too refuses the registration).
    fn register(
        &mut self,
        frame: &RgbdFrame,
        mask: &Mask,
        model: &PoseModel,
    ) -> Result<Vec<Candidate>, NoPose>;

    /// Refines `predicted` (from the previous pose and a motion model) on `frame`; `mask`,
    /// when the segmenter has one, restricts the observation to the part.
    fn track(
        &mut self,
        frame: &RgbdFrame,
        predicted: &PoseCo,
        mask: Option<&Mask>,
        model: &PoseModel,
    ) -> Result<Tracked, NoPose>;
}
