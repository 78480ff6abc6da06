//! superpose: the 6D pose of an industrial part from its CAD model and an RGB-D camera.
//!
//! The crate holds everything the appliance runs. Its modules follow the data flow of
//! `DESIGN.md` section 1, from the ground up:
//!
//! - [`geometry`]: frame-tagged poses ([`geometry::Pose`]), pinhole intrinsics
//!   ([`geometry::Intrinsics`]), depth images and organised point clouds.
//! - [`mesh`]: CAD models ([`mesh::Mesh`]) from OBJ, PLY and STL, units, diameter, sampling.
//! - [`render`]: the one software rasteriser ([`render::Renderer`]) shared by the simulator,
//!   render-and-compare scoring and the FoundationPose crops.
//! - [`frame`]: [`frame::RgbdFrame`], registered colour + depth, what every stage works on.
//! - [`bop`]: BOP scenes and BOP19 results, the dataset format of the field (and the one
//!   conversion of poses to its row-major rotation and millimetres).
//! - [`imaging`]: masks, depth images, colour sampling; [`rng`], [`atomic`] (atomic writes),
//!   [`parallel`] (a list's work on a few threads, in its order).
//! - [`camera`]: the [`camera::RgbdSource`] trait every camera (V4L2, replay, simulator) implements.
//! - [`reference`]: the enrolled part's segmented image; [`onnx`]: ONNX Runtime for the learned
//!   stages.
//! - The stages: [`matching`] (reference → prompts), [`segment`] (prompt → mask), [`pose`]
//!   (mask → pose, tracking, the score and the verification of every pose).
//! - [`pipeline`]: the supervised pipeline (tracking, search, rescue, the supervisor's verdicts).
//! - [`state`]: the stored reference on disk; [`config`]: the checked TOML; [`plc`]: the Modbus
//!   register map and server.
//! - [`robot`]: the robot cell — poses in the robot's base frame, rotation conventions.
//! - At the top: [`assemble`] (the composition root), [`daemon`] (`superpose run`), [`web`]
//!   (its operator page and metrics), [`mqtt`] (results to a broker), [`opcua`] (the OPC UA
//!   server for a line's MES) and [`eval`];
//!   [`overlay`] draws poses for the page and eval.
//!
//! ```
//! use superpose::geometry::{Intrinsics, PoseCo};
//! use nalgebra::{Point3, Vector3, UnitQuaternion};
//!
//! let k = Intrinsics::new(615.0, 615.0, 320.0, 240.0, 640, 480);
//! let pose = PoseCo::from_parts(UnitQuaternion::identity(), Vector3::new(0.0, 0.0, 0.5));
//! let uv = k.project(&pose.transform_point(&Point3::origin())).unwrap();
//! assert_eq!((uv.x, uv.y), (320.0, 240.0));
//! ```
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod assemble;
pub mod atomic;
pub mod bop;
pub mod camera;
pub mod config;
pub mod daemon;
pub mod eval;
pub mod frame;
pub mod geometry;
pub mod imaging;
pub mod matching;
pub mod mesh;
pub mod mqtt;
pub mod onnx;
pub mod opcua;
pub mod overlay;
pub mod parallel;
pub mod pipeline;
pub mod plc;
pub mod pose;
pub mod reference;
pub mod render;
pub mod rng;
pub mod robot;
pub mod segment;
pub mod state;
pub mod web;
