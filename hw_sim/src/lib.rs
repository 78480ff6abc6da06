//! hw_sim: the hardware simulator of superpose.
//!
//! It stands in for the camera and the part on the line, so every feature is built and measured
//! without hardware: [`gear`] makes involute spur gears, [`scene`] places a part on a table in
//! front of a simulated RGB-D camera, [`scenario`] moves it (the cases of DESIGN.md section 3),
//! [`sensor`] degrades the clean render the way real depth cameras do, [`writer`] writes
//! the result as a BOP scene with exact ground truth, and [`source::SimSource`] serves the same
//! frames live through superpose's `RgbdSource`; [`faults`] makes any source misbehave like a
//! real camera on a schedule; [`streams`] encodes frames as a RealSense's or a Kinect's
//! V4L2 byte streams (two sensors apart, their lenses, their formats); [`robot`] is a robot cell whose hand-eye
//! transform is known, for the calibration.

pub mod faults;
pub mod gear;
pub mod plc;
pub mod robot;
pub mod scenario;
pub mod scene;
pub mod sensor;
pub mod source;
pub mod streams;
pub mod writer;

pub use scenario::Scenario;
pub use scene::{CameraPreset, SimFrame, Simulation};
