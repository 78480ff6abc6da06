//! Scenes: a part on a textured table (or in a bin) under a simulated RGB-D camera, with
//! distractors and an occluder, rendered with superpose's renderer and degraded by the sensor
//! model, with exact ground truth.

use std::sync::Arc;
use std::time::Duration;

use nalgebra::{Matrix3, Translation3, UnitQuaternion, Vector3};
use superpose::bop::GtInfo;
use superpose::geometry::{Intrinsics, PoseCo, PoseCw, PoseWo};
use superpose::imaging::{DepthImage, Mask};
use superpose::mesh::{Material, Mesh, primitives};
use superpose::render::{RenderOptions, RenderOutput, Renderer, SceneObject};
use superpose::rng::Rng;

use crate::gear::{GearParams, spur_gear};
use crate::scenario::{FPS, Motion, Scenario};
use crate::sensor::{self, SensorParams};

/// Render id of the part (BOP obj_id 1).
const PART_ID: u16 = 1;
/// Render ids ≥ this are scenery (table, bin, occluder), never in the ground truth.
const SCENERY_ID: u16 = 1000;

/// RGB-D camera presets (colour-aligned depth at the given resolution).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CameraPreset {
    /// Intel RealSense D435, 640×480.
    D435,
    /// Azure Kinect, NFOV unbinned depth mode, 640×576.
    KinectNfov,
    /// Intel RealSense D415 colour at 1920×1080 (depth aligned to it), the stereo sensor model
    /// of the D435.
    D415Hd,
}

impl CameraPreset {
    /// Intrinsics of the preset.
    pub fn intrinsics(self) -> Intrinsics {
        match self {
            CameraPreset::D435 => Intrinsics::new(615.9, 616.2, 319.6, 241.3, 640, 480),
            CameraPreset::KinectNfov => Intrinsics::new(504.2, 504.4, 321.9, 334.1, 640, 576),
            CameraPreset::D415Hd => Intrinsics::new(1375.6, 1375.1, 953.2, 544.8, 1920, 1080),
        }
    }

    /// The sensor model of the preset.
    pub fn sensor(self) -> SensorParams {
        let mut s = SensorParams::realistic();
        if self == CameraPreset::KinectNfov {
            // Time of flight: no disparity steps, flatter noise, more multipath at edges.
            s.baseline_focal_m_px = 0.0;
            s.sigma0_m = 0.0008;
            s.sigma_z2 = 0.0008;
            s.edge_dropout = 0.6;
        }
        s
    }
}

impl std::str::FromStr for CameraPreset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "d435" => Ok(CameraPreset::D435),
            "kinect-nfov" => Ok(CameraPreset::KinectNfov),
            "d415-1080p" => Ok(CameraPreset::D415Hd),
            _ => Err(format!(
                "unknown camera {s:?} (expected d435, kinect-nfov or d415-1080p)"
            )),
        }
    }
}

/// One object of the ground truth of a frame.
#[derive(Clone, Debug)]
pub struct SimInstance {
    /// BOP object id (1 = the part, 2.. = distractors).
    pub obj_id: u32,
    /// Exact object-to-camera pose (at the middle of the exposure).
    pub pose: PoseCo,
    /// Whole silhouette inside the image.
    pub mask: Mask,
    /// Visible silhouette.
    pub mask_visib: Mask,
    /// BOP statistics.
    pub info: GtInfo,
}

/// One simulated frame.
#[derive(Clone, Debug)]
pub struct SimFrame {
    /// Frame index (BOP im_id).
    pub index: u32,
    /// Capture time on the simulated clock.
    pub stamp: Duration,
    /// Colour after the sensor model.
    pub color: image::RgbImage,
    /// Depth after the sensor model, metres.
    pub depth: DepthImage,
    /// Camera intrinsics.
    pub intrinsics: Intrinsics,
    /// Ground truth of every visible object (the part first when visible).
    pub instances: Vec<SimInstance>,
    /// The sensor model's depth noise growing with z² ([`SensorParams::sigma_per_m2`]).
    pub depth_sigma_per_m2: f32,
}

impl SimFrame {
    /// The frame as a camera delivers it (no ground truth).
    pub fn rgbd(&self) -> superpose::frame::RgbdFrame {
        superpose::frame::RgbdFrame {
            seq: self.index as u64,
            stamp: self.stamp,
            color: self.color.clone(),
            depth: self.depth.clone(),
            intrinsics: self.intrinsics,
            depth_edge_px: 0.0,
            depth_sigma_per_m2: self.depth_sigma_per_m2,
        }
    }

    /// The frame with the part's (`obj_id`) visible mask and fraction, for scoring a matcher.
    pub fn labelled(&self, obj_id: u32) -> superpose::eval::matching::Labelled {
        let part = self.instances.iter().find(|i| i.obj_id == obj_id);
        superpose::eval::matching::Labelled {
            im_id: self.index,
            frame: self.rgbd(),
            mask: part.map(|p| p.mask_visib.clone()),
            visib_fract: part.map_or(0.0, |p| p.info.visib_fract),
        }
    }
}

struct Distractor {
    mesh: Arc<Mesh>,
    pose_wo: PoseWo,
    /// BOP object id: 1 for another copy of the part (a bin), 2.. for other objects.
    obj_id: u32,
}

/// A configured simulation: part, scene, camera, motion and sensor.
pub struct Simulation {
    /// The scenario.
    pub scenario: Scenario,
    /// Frames in one run.
    pub frames: u32,
    /// Camera intrinsics.
    pub intrinsics: Intrinsics,
    /// Sensor model in use.
    pub sensor: SensorParams,
    seed: u64,
    part: Arc<Mesh>,
    part_center: Vector3<f64>,
    pose_cw: PoseCw,
    motion: Motion,
    table: Mesh,
    walls: Vec<(Mesh, PoseWo)>,
    distractors: Vec<Distractor>,
    occluder: Option<(Mesh, f64, f64)>,
    /// The part where a robot holds it, instead of where the motion puts it.
    held: Option<PoseWo>,
    renderer: Renderer,
}

impl Simulation {
    /// Sets up a run of `frames` frames of `scenario` for `part` (metres), seeded.
    /// `family` gives the gear the part belongs to, for same-family distractors.
    pub fn new(
        part: Mesh,
        scenario: Scenario,
        frames: u32,
        seed: u64,
        camera: CameraPreset,
        family: Option<GearParams>,
    ) -> Self {
        let rng = Rng::new(seed);
        let intrinsics = camera.intrinsics();
        let (lo, hi) = part.bbox();
        let diameter = part.diameter();
        let distance = (diameter * 12.0).clamp(0.45, 2.5);
        let pose_cw = look_at(distance, 35f64.to_radians());
        let motion = Motion::new(scenario, frames, hi.z - lo.z, seed);
        let mut sensor = camera.sensor();
        if scenario == Scenario::Noise {
            sensor = SensorParams {
                baseline_focal_m_px: sensor.baseline_focal_m_px,
                ..SensorParams::harsh()
            };
        }
        if scenario != Scenario::Fast {
            sensor.blur_subframes = 1;
        }
        let table = textured_table(&mut rng.fork(1));
        let walls = match scenario {
            Scenario::Clutter => bin_walls(0.36, 0.28, 0.08),
            Scenario::Bin => bin_walls(BIN_INNER.0, BIN_INNER.1, 0.04),
            _ => Vec::new(),
        };
        let part_center = nalgebra::center(&lo, &hi).coords;
        let part = Arc::new(part);
        let distractors = match scenario {
            Scenario::Bin => {
                let first = motion.part(0.0).expect("a bin's part is always there");
                bin(&part, part_center, first.center, family, &mut rng.fork(3))
            }
            _ => Vec::new(),
        };
        let mut sim = Simulation {
            scenario,
            frames,
            intrinsics,
            sensor,
            seed,
            part_center,
            part,
            pose_cw,
            motion,
            table,
            walls,
            distractors,
            occluder: None,
            held: None,
            renderer: Renderer::new(),
        };
        if scenario == Scenario::Occlusion {
            sim.occluder = Some(sim.calibrate_occluder(0.70));
        }
        if scenario == Scenario::Clutter {
            let part = Arc::clone(&sim.part);
            sim.distractors = clutter(
                &part,
                diameter,
                hi.z - lo.z,
                family,
                &mut rng.fork(2),
                &mut |mesh, pose| sim.hidden_share(mesh, pose),
            );
        }
        sim
    }

    /// The part mesh.
    pub fn part(&self) -> &Mesh {
        &self.part
    }

    /// The models of the scene with their BOP object ids (1 = part).
    pub fn models(&self) -> Vec<(u32, &Mesh)> {
        let mut v = vec![(1, self.part.as_ref())];
        // A bin's copies of the part are obj_id 1 too: one model.
        v.extend(
            self.distractors
                .iter()
                .filter(|d| d.obj_id != 1)
                .map(|d| (d.obj_id, d.mesh.as_ref())),
        );
        v
    }

    /// The motion of this run.
    pub fn motion(&self) -> &Motion {
        &self.motion
    }

    /// Camera pose relative to the table (world → camera).
    pub fn pose_cw(&self) -> PoseCw {
        self.pose_cw
    }

    /// Puts the part at `pose` in every frame from now on, whatever the scenario's motion
    /// says (a robot holding it for a hand-eye station).
    pub fn hold_part(&mut self, pose: PoseWo) {
        self.held = Some(pose);
    }

    /// Moves the camera to `pose_cw` (a camera on the robot's arm).
    pub fn move_camera(&mut self, pose_cw: PoseCw) {
        self.pose_cw = pose_cw;
    }

    /// The part's pose at time `t`: held, or where the motion puts it.
    pub fn part_pose_wo(&self, t: f64) -> Option<PoseWo> {
        self.held.or_else(|| {
            self.motion.part(t).map(|s| {
                // Rotate about the bounding-box centre, then put that centre where the motion says.
                PoseWo::from_parts(s.rotation, s.center - s.rotation * self.part_center)
            })
        })
    }

    fn occluder_pose(&self, t: f64) -> Option<(&Mesh, PoseWo)> {
        let (mesh, start, peak) = self.occluder.as_ref()?;
        let phase = self.motion.occluder_phase(t)?;
        Some((
            mesh,
            occluder_at(
                start + (peak - start) * phase,
                self.motion.part(t)?.center.z,
            ),
        ))
    }

    /// Renders the scene at time `t` (ids: part 1, distractors 2.., scenery ≥ 1000).
    fn render_at(&mut self, t: f64, options: &RenderOptions) -> RenderOutput {
        let part_pose = self.part_pose_wo(t);
        let occ = self.occluder_pose(t).map(|(m, p)| (m.clone(), p));
        let cw = self.pose_cw;
        let mut objects: Vec<SceneObject<'_>> = vec![SceneObject {
            mesh: &self.table,
            pose: cw * PoseWo::identity(),
            id: SCENERY_ID,
        }];
        for (i, (m, p)) in self.walls.iter().enumerate() {
            objects.push(SceneObject {
                mesh: m,
                pose: cw * *p,
                id: SCENERY_ID + 1 + i as u16,
            });
        }
        if let Some(p) = part_pose {
            objects.push(SceneObject {
                mesh: &self.part,
                pose: cw * p,
                id: PART_ID,
            });
        }
        for (i, d) in self.distractors.iter().enumerate() {
            objects.push(SceneObject {
                mesh: &d.mesh,
                pose: cw * d.pose_wo,
                id: 2 + i as u16,
            });
        }
        if let Some((m, p)) = &occ {
            objects.push(SceneObject {
                mesh: m,
                pose: cw * *p,
                id: SCENERY_ID + 10,
            });
        }
        self.renderer.render(&self.intrinsics, &objects, options)
    }

    /// Finds the occluder's sweep so that at the peak `cover` of the part is hidden.
    fn calibrate_occluder(&mut self, cover: f64) -> (Mesh, f64, f64) {
        let plate = primitives::cuboid([0.25, 0.25, 0.004]);
        let t_peak = self.motion.duration_s() / 2.0;
        let z = self.motion.part(t_peak).map_or(0.0, |s| s.center.z);
        let alone = self.visible_part_pixels(t_peak, None);
        let (mut lo, mut hi) = (-0.3, 0.3);
        for _ in 0..24 {
            let mid = 0.5 * (lo + hi);
            let seen = self.visible_part_pixels(t_peak, Some((&plate, occluder_at(mid, z))));
            if 1.0 - seen as f64 / alone.max(1) as f64 > cover {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        let peak = 0.5 * (lo + hi);
        (plate, peak - 0.25, peak)
    }

    /// The largest share of the part's pixels that `mesh` at `pose_wo` hides, at the run's
    /// start, middle and end.
    fn hidden_share(&mut self, mesh: &Mesh, pose_wo: PoseWo) -> f64 {
        let end = self.motion.duration_s();
        let mut worst = 0.0f64;
        for t in [0.0, end / 2.0, end] {
            if self.part_pose_wo(t).is_none() {
                continue;
            }
            let alone = self.visible_part_pixels(t, None);
            let seen = self.visible_part_pixels(t, Some((mesh, pose_wo)));
            worst = worst.max(1.0 - seen as f64 / alone.max(1) as f64);
        }
        worst
    }

    /// The part's pixels at time `t`, rendered alone or with `in_front` (a mesh at its pose);
    /// 0 without the part.
    fn visible_part_pixels(&mut self, t: f64, in_front: Option<(&Mesh, PoseWo)>) -> usize {
        let cw = self.pose_cw;
        let Some(part) = self.part_pose_wo(t) else {
            return 0;
        };
        let mut objects = vec![SceneObject {
            mesh: &self.part,
            pose: cw * part,
            id: PART_ID,
        }];
        if let Some((mesh, pose_wo)) = in_front {
            objects.push(SceneObject {
                mesh,
                pose: cw * pose_wo,
                id: SCENERY_ID,
            });
        }
        self.renderer
            .render(&self.intrinsics, &objects, &RenderOptions::depth_only())
            .count(PART_ID)
    }

    /// Frame `index`'s time on the run's clock, seconds (wrapping around the run length).
    fn time_of(&self, index: u32) -> f64 {
        (index % self.frames.max(1)) as f64 / FPS
    }

    /// Frame `index`'s depth as a separate depth sensor sees it (a RealSense's left imager, a
    /// Kinect's IR camera): from its own pose (`color_from_depth`: the depth sensor's pose in
    /// the colour sensor's frame, the colour sensor being this simulation's camera) through
    /// its own ideal pinhole `intrinsics`, with the sensor model. Its lens is the caller's
    /// ([`crate::streams`]).
    pub fn depth_sensor_view(
        &mut self,
        index: u32,
        intrinsics: Intrinsics,
        color_from_depth: nalgebra::Isometry3<f64>,
    ) -> DepthImage {
        let t = self.time_of(index);
        let (cw, k) = (self.pose_cw, self.intrinsics);
        self.pose_cw = PoseCw::from_isometry(color_from_depth.inverse() * cw.isometry());
        self.intrinsics = intrinsics;
        let clean = self.render_at(t, &RenderOptions::depth_only());
        (self.pose_cw, self.intrinsics) = (cw, k);
        let rng = Rng::new(self.seed).fork(0x2000 + index as u64);
        sensor::degrade_depth(&clean, &self.sensor, &mut rng.fork(2))
    }

    /// Frame `index`'s exact depth from this simulation's camera (the colour sensor), without
    /// the sensor model: what a registration should reproduce.
    pub fn clean_depth(&mut self, index: u32) -> DepthImage {
        let t = self.time_of(index);
        self.render_at(t, &RenderOptions::depth_only()).depth
    }

    /// Renders frame `index` (its time is `index / 30 s`, wrapping around the run length so a
    /// live source can loop).
    pub fn frame(&mut self, index: u32) -> SimFrame {
        let t = self.time_of(index);
        let rng = Rng::new(self.seed).fork(0x1000 + index as u64);
        let clean = self.render_at(t, &RenderOptions::all());
        // Motion blur: average the colour over the exposure.
        let mut color = clean.color.clone();
        let subframes = self.sensor.blur_subframes.max(1);
        if subframes > 1 {
            let colour_only = RenderOptions {
                color: true,
                ..RenderOptions::default()
            };
            let mut summed = 1.0f32;
            for s in 0..subframes {
                let dt = (s as f64 / (subframes - 1) as f64 - 0.5) * self.sensor.exposure_s;
                if dt == 0.0 {
                    continue;
                }
                let sub = self.render_at(t + dt, &colour_only);
                summed += 1.0;
                for (c, v) in color.iter_mut().zip(&sub.color) {
                    for ch in 0..3 {
                        c[ch] += v[ch];
                    }
                }
            }
            for c in &mut color {
                for ch in c.iter_mut() {
                    *ch /= summed;
                }
            }
        }
        let (w, h) = (self.intrinsics.width, self.intrinsics.height);
        let drift_phase = (self.seed % 1000) as f64;
        let color =
            sensor::degrade_color(&color, w, h, t, &self.sensor, drift_phase, &mut rng.fork(1));
        let depth = sensor::degrade_depth(&clean, &self.sensor, &mut rng.fork(2));
        let instances = self.ground_truth(t, &clean, &depth);
        SimFrame {
            index,
            stamp: Duration::from_secs_f64(index as f64 / FPS),
            color,
            depth,
            intrinsics: self.intrinsics,
            instances,
            depth_sigma_per_m2: self.sensor.sigma_per_m2() as f32,
        }
    }

    fn ground_truth(
        &mut self,
        t: f64,
        clean: &RenderOutput,
        depth: &DepthImage,
    ) -> Vec<SimInstance> {
        let cw = self.pose_cw;
        let mut poses: Vec<(u32, u16, PoseCo, Arc<Mesh>)> = Vec::new();
        if let Some(p) = self.part_pose_wo(t) {
            poses.push((1, PART_ID, cw * p, self.part.clone()));
        }
        for (i, d) in self.distractors.iter().enumerate() {
            poses.push((d.obj_id, 2 + i as u16, cw * d.pose_wo, d.mesh.clone()));
        }
        let k = self.intrinsics;
        // A canvas three times the image, centred on it, for the whole silhouette.
        let (w, h) = (k.width as f64, k.height as f64);
        let big = k.cropped(
            -0.5 - w,
            -0.5 - h,
            3.0 * w,
            3.0 * h,
            3 * k.width,
            3 * k.height,
        );
        let mut out = Vec::new();
        for (obj_id, render_id, pose, mesh) in poses {
            let visib = clean.mask(render_id);
            let px_visib = visib.count();
            if px_visib == 0 {
                continue;
            }
            let alone = [SceneObject {
                mesh: &mesh,
                pose,
                id: 1,
            }];
            let mask = self
                .renderer
                .render(&k, &alone, &RenderOptions::depth_only())
                .mask(1);
            let in_image_box = mask.bbox().map(|b| b.map(|v| v as i64)).unwrap_or([-1; 4]);
            let touches_border = in_image_box[0] <= 0
                || in_image_box[1] <= 0
                || in_image_box[0] + in_image_box[2] >= k.width as i64
                || in_image_box[1] + in_image_box[3] >= k.height as i64;
            // Only a silhouette cut by the image border needs the big canvas.
            let (px_all, bbox_obj) = if touches_border {
                let whole = self
                    .renderer
                    .render(&big, &alone, &RenderOptions::depth_only())
                    .mask(1);
                let b = whole.bbox().map(|b| {
                    [
                        b[0] as i64 - k.width as i64,
                        b[1] as i64 - k.height as i64,
                        b[2] as i64,
                        b[3] as i64,
                    ]
                });
                (whole.count(), b.unwrap_or([-1; 4]))
            } else {
                (mask.count(), in_image_box)
            };
            let px_valid = visib
                .data
                .iter()
                .zip(&depth.data)
                .filter(|(m, d)| **m && **d > 0.0)
                .count();
            let bbox_visib = visib.bbox().map(|b| b.map(|v| v as i64)).unwrap_or([-1; 4]);
            out.push(SimInstance {
                obj_id,
                pose,
                info: GtInfo {
                    bbox_obj,
                    bbox_visib,
                    px_count_all: px_all as u64,
                    px_count_valid: px_valid as u64,
                    px_count_visib: px_visib as u64,
                    visib_fract: px_visib as f64 / px_all.max(1) as f64,
                },
                mask,
                mask_visib: visib,
            });
        }
        out
    }
}

impl Motion {
    /// Length of the run, seconds.
    pub fn duration_s(&self) -> f64 {
        self.duration()
    }
}

/// The occluder plate with its leading (+x) edge at `edge` and its underside 4 cm above the
/// top of the part.
fn occluder_at(edge: f64, part_center_z: f64) -> PoseWo {
    PoseWo::from_parts(
        UnitQuaternion::identity(),
        Vector3::new(edge - 0.125, -0.01, 2.0 * part_center_z + 0.042),
    )
}

/// Camera `distance` metres from the table origin, tilted `tilt` from looking straight down.
fn look_at(distance: f64, tilt: f64) -> PoseCw {
    let eye = Vector3::new(0.0, -distance * tilt.sin(), distance * tilt.cos());
    let forward = (-eye).normalize();
    let right = forward.cross(&Vector3::z()).normalize();
    let down = forward.cross(&right);
    let r_wc = Matrix3::from_columns(&[right, down, forward]);
    let pose_wc = superpose::geometry::Pose::<
        superpose::geometry::World,
        superpose::geometry::Camera,
    >::from_matrix(&r_wc, eye);
    pose_wc.inverse()
}

/// A table top with a procedural wood-and-speckle texture.
fn textured_table(rng: &mut Rng) -> Mesh {
    // 4 m square so the far edge stays out of view; the texture repeats every 0.5 m.
    let mut table = primitives::grid(4.0, 4.0, 8, 8);
    if let Some(uvs) = table.uvs.as_mut() {
        for uv in uvs.iter_mut() {
            *uv = [uv[0] * 8.0, uv[1] * 8.0];
        }
    }
    let n = 512u32;
    let phase: Vec<f64> = (0..8)
        .map(|_| rng.range(0.0, std::f64::consts::TAU))
        .collect();
    let mut tex = image::RgbImage::new(n, n);
    for (x, y, px) in tex.enumerate_pixels_mut() {
        let (u, v) = (x as f64 / n as f64, y as f64 / n as f64);
        let grain =
            (u * 160.0 + 3.0 * (v * 7.0 + phase[0]).sin() + 1.5 * (v * 23.0 + phase[1]).sin())
                .sin();
        let plank = ((v * 6.0).floor() * 1.7 + phase[2]).sin() * 0.06;
        let speckle = rng.range(-0.08, 0.08);
        let l = (0.62 + 0.08 * grain + plank + speckle).clamp(0.0, 1.0);
        *px = image::Rgb([(l * 235.0) as u8, (l * 200.0) as u8, (l * 160.0) as u8]);
    }
    table.materials = vec![Material {
        name: "table".into(),
        diffuse: [0.6, 0.5, 0.4],
        texture: Some(Arc::new(tex)),
    }];
    table.triangle_material = vec![0; table.triangles.len()];
    table
}

fn bin_walls(width: f64, depth: f64, height: f64) -> Vec<(Mesh, PoseWo)> {
    let t = 0.006;
    let grey = |mut m: Mesh| {
        m.materials = vec![Material {
            name: "bin".into(),
            diffuse: [0.25, 0.32, 0.45],
            texture: None,
        }];
        m.triangle_material = vec![0; m.triangles.len()];
        m
    };
    let at = |x: f64, y: f64| {
        PoseWo::from_parts(UnitQuaternion::identity(), Vector3::new(x, y, height / 2.0))
    };
    vec![
        (
            grey(primitives::cuboid([width, t, height])),
            at(0.0, depth / 2.0),
        ),
        (
            grey(primitives::cuboid([width, t, height])),
            at(0.0, -depth / 2.0),
        ),
        (
            grey(primitives::cuboid([t, depth, height])),
            at(width / 2.0, 0.0),
        ),
        (
            grey(primitives::cuboid([t, depth, height])),
            at(-width / 2.0, 0.0),
        ),
    ]
}

/// How many of the clutter's distractors touch the part (the look-alikes).
const TOUCHING: usize = 2;

/// The most of the part a clutter's distractor may hide from the camera: clutter is
/// neighbours, not an occluder (that is the `occlusion` scenario).
const CLUTTER_MAX_HIDDEN: f64 = 0.05;

/// Distractors around the part at the origin: two look-alikes touching it, two gears of its
/// family (same module, other tooth counts), a box and a cylinder; none where it hides more
/// than [`CLUTTER_MAX_HIDDEN`] of the part (`hidden`: the share a mesh at a pose hides).
fn clutter(
    part: &Mesh,
    diameter: f64,
    height: f64,
    family: Option<GearParams>,
    rng: &mut Rng,
    hidden: &mut dyn FnMut(&Mesh, PoseWo) -> f64,
) -> Vec<Distractor> {
    let base =
        family.unwrap_or_else(|| GearParams::new(20, diameter / 22.0, height.max(0.003), 0.0));
    // Look-alikes first (the part's gear scaled 8 % down and 9 % up: the same teeth, the
    // same colour), both touching the part; then gears of the family with other tooth counts.
    let lookalikes = [0.92, 1.09].map(|f| GearParams {
        module_m: base.module_m * f,
        ..base
    });
    let family = [base.teeth + 8, base.teeth.saturating_sub(6).max(8)]
        .map(|z| GearParams { teeth: z, ..base });
    let mut meshes: Vec<Mesh> = lookalikes
        .iter()
        .chain(&family)
        .filter_map(|p| spur_gear(p).ok())
        .map(|mut m| {
            let c = part
                .materials
                .first()
                .map_or([0.62, 0.64, 0.68], |m| m.diffuse);
            m.materials = vec![Material {
                name: "gear".into(),
                diffuse: c.map(|v| v * 0.95),
                texture: None,
            }];
            m.triangle_material = vec![0; m.triangles.len()];
            m
        })
        .collect();
    let colored = |mut m: Mesh, c: [f32; 3]| {
        m.materials = vec![Material {
            name: "d".into(),
            diffuse: c,
            texture: None,
        }];
        m.triangle_material = vec![0; m.triangles.len()];
        m
    };
    meshes.push(colored(
        primitives::cuboid([diameter * 1.2, diameter * 0.7, height * 0.8]),
        [0.7, 0.25, 0.2],
    ));
    meshes.push(colored(
        primitives::cylinder(diameter * 0.3, height * 1.5, 24),
        [0.2, 0.5, 0.3],
    ));
    let r_part = diameter / 2.0;
    let mut placed: Vec<(f64, f64, f64)> = vec![(0.0, 0.0, r_part)];
    let mut out = Vec::new();
    for (i, mesh) in meshes.into_iter().enumerate() {
        let (lo, hi) = mesh.bbox();
        let r = ((hi.x - lo.x).max(hi.y - lo.y)) / 2.0 * 1.05;
        let center = nalgebra::center(&lo, &hi).coords;
        let mut found = None;
        for _ in 0..200 {
            let angle = rng.range(0.0, std::f64::consts::TAU);
            // The look-alikes touch the part; the others keep a gap.
            let touching = i < TOUCHING;
            let dist = if touching {
                r_part + r + 0.0005
            } else {
                rng.range(r_part + r + 0.004, 0.11)
            };
            let (x, y) = (dist * angle.cos(), dist * angle.sin());
            if !placed
                .iter()
                .skip(usize::from(touching))
                .all(|&(px, py, pr)| ((x - px).powi(2) + (y - py).powi(2)).sqrt() > pr + r + 0.001)
            {
                continue;
            }
            let yaw = UnitQuaternion::from_axis_angle(
                &Vector3::z_axis(),
                rng.range(0.0, std::f64::consts::TAU),
            );
            let lift = Vector3::new(x, y, (hi.z - lo.z) / 2.0);
            let pose_wo = PoseWo::from_isometry(nalgebra::Isometry3::from_parts(
                Translation3::from(lift - yaw * center),
                yaw,
            ));
            if hidden(&mesh, pose_wo) <= CLUTTER_MAX_HIDDEN {
                found = Some((x, y, pose_wo));
                break;
            }
        }
        let Some((x, y, pose_wo)) = found else {
            continue;
        };
        placed.push((x, y, r));
        out.push(Distractor {
            mesh: Arc::new(mesh),
            pose_wo,
            obj_id: out.len() as u32 + 2,
        });
    }
    out
}

/// Inner size of the bin of the `bin` scenario (x, y), metres.
const BIN_INNER: (f64, f64) = (0.30, 0.22);

/// The other parts of a bin around the part (its bounding-box centre at `first`): copies of
/// it (obj_id 1), 5–12 copies in all. Three quarters lie on the bin's floor, most of them
/// touching one already there (0.5 mm between the teeth's tips), some upside down; a quarter
/// lie flat on top of one on the floor, offset by up to a third of the radius. With the
/// part's gear `family`, two more on the floor, the last ones, are look-alikes (obj_ids 2 and 3):
/// the same gear 8 % and 12 % smaller, the same colour — what a trigger must never publish.
fn bin(
    part: &Arc<Mesh>,
    center: Vector3<f64>,
    first: Vector3<f64>,
    family: Option<GearParams>,
    rng: &mut Rng,
) -> Vec<Distractor> {
    let (lo, hi) = part.bbox();
    let r = (hi.x - lo.x).max(hi.y - lo.y) / 2.0;
    let height = hi.z - lo.z;
    // 5-12 copies of the part, and the look-alikes besides.
    let copies = 5 + rng.below(8);
    let stacked = copies / 4;
    let total = copies + if family.is_some() { 2 } else { 0 };
    let (half_x, half_y) = (BIN_INNER.0 / 2.0 - r - 0.002, BIN_INNER.1 / 2.0 - r - 0.002);
    let inside = |x: f64, y: f64| x.abs() <= half_x && y.abs() <= half_y;
    let apart = |placed: &[(f64, f64)], x: f64, y: f64| {
        placed
            .iter()
            .all(|&(px, py)| ((x - px).powi(2) + (y - py).powi(2)).sqrt() > 2.0 * r + 0.0003)
    };
    let mut floor = vec![(first.x, first.y)];
    while floor.len() < total - stacked {
        let mut spot = None;
        for _ in 0..300 {
            let (x, y) = if rng.chance(0.7) {
                let (px, py) = floor[rng.below(floor.len())];
                let a = rng.range(0.0, std::f64::consts::TAU);
                (
                    px + (2.0 * r + 0.0005) * a.cos(),
                    py + (2.0 * r + 0.0005) * a.sin(),
                )
            } else {
                (rng.range(-half_x, half_x), rng.range(-half_y, half_y))
            };
            if inside(x, y) && apart(&floor, x, y) {
                spot = Some((x, y));
                break;
            }
        }
        let Some(spot) = spot else { break };
        floor.push(spot);
    }
    let mut top: Vec<(f64, f64)> = Vec::new();
    for &(bx, by) in floor.iter().skip(1).take(stacked) {
        let (d, a) = (
            rng.range(0.0, r / 3.0),
            rng.range(0.0, std::f64::consts::TAU),
        );
        let (x, y) = (bx + d * a.cos(), by + d * a.sin());
        if inside(x, y) && apart(&top, x, y) {
            top.push((x, y));
        }
    }
    // The look-alikes take the last two floor spots (none has a part on top of it).
    let lookalikes: Vec<Arc<Mesh>> = family
        .into_iter()
        .flat_map(|p| {
            [0.92, 0.88].map(|f| GearParams {
                module_m: p.module_m * f,
                ..p
            })
        })
        .filter_map(|p| spur_gear(&p).ok())
        .map(|mut m| {
            m.materials = part.materials.clone();
            m.triangle_material = vec![0; m.triangles.len()];
            Arc::new(m)
        })
        .collect();
    let on_floor = floor.len() - 1;
    let spots = floor
        .iter()
        .skip(1)
        .map(|&(x, y)| (x, y, height / 2.0))
        .chain(top.iter().map(|&(x, y)| (x, y, 1.5 * height)));
    spots
        .enumerate()
        .map(|(n, (x, y, z))| {
            // The last floor spots (none of them has a part on top) are the look-alikes.
            let lookalike = (n < on_floor && n >= stacked)
                .then(|| (n + lookalikes.len()).checked_sub(on_floor))
                .flatten()
                .and_then(|k| lookalikes.get(k).map(|m| (k, m)));
            let (mesh, obj_id, z, center) = match lookalike {
                Some((k, m)) => {
                    let (lo, hi) = m.bbox();
                    let centre = nalgebra::center(&lo, &hi).coords;
                    (m.clone(), k as u32 + 2, (hi.z - lo.z) / 2.0, centre)
                }
                None => (part.clone(), 1, z, center),
            };
            let yaw = UnitQuaternion::from_axis_angle(
                &Vector3::z_axis(),
                rng.range(0.0, std::f64::consts::TAU),
            );
            let flip = if rng.chance(0.3) {
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
            } else {
                UnitQuaternion::identity()
            };
            let rotation = yaw * flip;
            Distractor {
                mesh,
                pose_wo: PoseWo::from_parts(rotation, Vector3::new(x, y, z) - rotation * center),
                obj_id,
            }
        })
        .collect()
}
