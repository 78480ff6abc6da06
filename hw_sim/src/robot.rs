//! A simulated robot cell for the hand-eye calibration: a robot whose camera pose is known
//! exactly moves to stations, reports its flange pose (with a real arm's repeatability), and
//! the simulation renders what the camera sees there — the frames the appliance measures the
//! part in, so a calibration is tested with the pipeline's own pose errors.
//!
//! - Eye-to-hand: the camera stays where the simulation put it; the robot holds the part in
//!   front of it, 0.40–0.50 m away, turned 20–46° about a random axis from facing the camera.
//! - Eye-in-hand: the part lies where the scenario put it on the table; the camera, on the
//!   flange, looks at it from 0.40–0.55 m, from the simulation's view direction swung 17–34°
//!   (never below 30° from the table) and rolled up to 34° about its axis.

use nalgebra::{Isometry3, Translation3, Vector3};
use superpose::geometry::{PoseBf, PoseCw, PoseWo, so3};
use superpose::rng::Rng;
use superpose::robot::Mount;

use crate::scene::{SimFrame, Simulation};

/// The cell's true geometry.
#[derive(Clone, Copy, Debug)]
pub struct Cell {
    /// How the camera is mounted.
    pub mount: Mount,
    /// The camera's true pose: in the base (eye-to-hand) or in the flange (eye-in-hand).
    pub camera: Isometry3<f64>,
    /// The simulation's table (its world frame) in the robot's base.
    pub table_in_base: Isometry3<f64>,
    /// Eye-to-hand: the part in the flange (the gripper's hold).
    pub grip: Isometry3<f64>,
    /// σ of the flange pose the robot reports, per axis: mm and degrees.
    pub repeatability: (f64, f64),
}

/// One station: the flange pose the robot reports, and the frame the camera took there.
#[derive(Clone, Debug)]
pub struct Shot {
    /// As the robot reports it (with its repeatability).
    pub flange_in_base: PoseBf,
    /// The rendered frame, with the part's true pose in its ground truth.
    pub frame: SimFrame,
}

impl Cell {
    /// A cell around `sim`'s camera, its unknowns drawn from `seed`: the table 0.6 m in front
    /// of the base turned about its vertical, a camera on the flange 8–12 cm out along the
    /// tool axis and tilted up to 15°, a grip 10–14 cm out. Repeatability 0.03 mm and 0.01°.
    pub fn new(mount: Mount, sim: &Simulation, seed: u64) -> Cell {
        let mut rng = Rng::new(seed).fork(0xCE11);
        let table_in_base = Isometry3::from_parts(
            Translation3::new(0.6, rng.range(-0.1, 0.1), rng.range(-0.1, 0.0)),
            so3::about_axis(&Vector3::z(), rng.range(-1.0, 1.0)),
        );
        let mut near_tool = |lo: f64, hi: f64| {
            let axis = random_axis(&mut rng);
            Isometry3::from_parts(
                Translation3::new(
                    rng.range(-0.03, 0.03),
                    rng.range(-0.03, 0.03),
                    rng.range(lo, hi),
                ),
                so3::about_axis(&axis, rng.range(0.0, 0.26)),
            )
        };
        let in_flange = near_tool(0.08, 0.12);
        let grip = near_tool(0.10, 0.14);
        let camera = match mount {
            Mount::EyeToHand => table_in_base * sim.pose_cw().isometry().inverse(),
            Mount::EyeInHand => in_flange,
        };
        Cell {
            mount,
            camera,
            table_in_base,
            grip,
            repeatability: (0.03, 0.01),
        }
    }

    /// Moves the robot to `n` stations drawn from `seed` and renders each (frames 0..n of
    /// `sim`, which is left at the last station).
    pub fn stations(&self, sim: &mut Simulation, n: usize, seed: u64) -> Vec<Shot> {
        let mut rng = Rng::new(seed).fork(0x57A7);
        let table_cam = sim.pose_cw();
        let (lo, hi) = sim.part().bbox();
        let centre = nalgebra::center(&lo, &hi).coords;
        let resting = sim.part_pose_wo(0.0).unwrap_or_else(PoseWo::identity);
        if self.mount == Mount::EyeInHand {
            // Fixed where it lies (the scenario may turn it slowly).
            sim.hold_part(resting);
        }
        (0..n)
            .map(|i| {
                let flange = match self.mount {
                    Mount::EyeToHand => {
                        // The part facing the camera as it faces it on the table, turned.
                        let facing = table_cam.rotation() * resting.rotation();
                        let turn = random_axis(&mut rng);
                        let rotation = so3::about_axis(&turn, rng.range(0.35, 0.8)) * facing;
                        let at = Vector3::new(
                            rng.range(-0.05, 0.05),
                            rng.range(-0.04, 0.04),
                            rng.range(0.40, 0.50),
                        );
                        let co = Isometry3::from_parts(
                            Translation3::from(at - rotation * centre),
                            rotation,
                        );
                        sim.hold_part(PoseWo::from_isometry(table_cam.isometry().inverse() * co));
                        self.camera * co * self.grip.inverse()
                    }
                    Mount::EyeInHand => {
                        // The camera 0.40–0.55 m from the part's centre, looking at it from
                        // the home view's direction swung about a random axis, rolled.
                        let home = table_cam.isometry().inverse();
                        let c = resting.isometry() * nalgebra::Point3::from(centre);
                        let from_home = (c - home.translation.vector).coords.normalize();
                        let dir = loop {
                            let swing =
                                so3::about_axis(&random_axis(&mut rng), rng.range(0.3, 0.6));
                            let d = swing * from_home;
                            if d.z < -0.5 {
                                break d;
                            }
                        };
                        let roll = rng.range(-0.6, 0.6);
                        let at = c.coords - dir * rng.range(0.40, 0.55);
                        let camera_in_table = looking(at, dir, roll);
                        sim.move_camera(PoseCw::from_isometry(camera_in_table.inverse()));
                        self.table_in_base * camera_in_table * self.camera.inverse()
                    }
                };
                let (mm, deg) = self.repeatability;
                let reported = flange
                    * Isometry3::from_parts(
                        Translation3::from(
                            Vector3::new(rng.normal(), rng.normal(), rng.normal()) * mm * 1e-3,
                        ),
                        so3::exp(
                            &(Vector3::new(rng.normal(), rng.normal(), rng.normal())
                                * deg.to_radians()),
                        ),
                    );
                Shot {
                    flange_in_base: PoseBf::from_isometry(reported),
                    frame: sim.frame(i as u32),
                }
            })
            .collect()
    }
}

fn random_axis(rng: &mut Rng) -> Vector3<f64> {
    Vector3::new(rng.normal(), rng.normal(), rng.normal()).normalize()
}

/// A camera at `at` whose optical (z) axis is `dir`, its x axis level with the table, then
/// turned `roll` about its axis.
fn looking(at: Vector3<f64>, dir: Vector3<f64>, roll: f64) -> Isometry3<f64> {
    let z = dir.normalize();
    let x = z.cross(&Vector3::z()).normalize();
    let y = z.cross(&x);
    let level =
        nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, z]));
    Isometry3::from_parts(
        Translation3::from(at),
        nalgebra::UnitQuaternion::from_rotation_matrix(&level)
            * so3::about_axis(&Vector3::z(), roll),
    )
}
