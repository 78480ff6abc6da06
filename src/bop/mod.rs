//! BOP datasets (DESIGN.md section 6): scenes with cameras, ground truth, masks and
//! `scene_gt_info`, `models_info.json`, and BOP19 results CSV.
//!
//! [`Scene`] reads one scene folder; [`SceneWriter`] writes one frame at a time and the JSON
//! files at the end (atomically). Millimetres and BOP's JSON keys live only in this module:
//! everything it hands out is in metres ([`GtEntry::pose`], [`RgbdFrame`](crate::frame::RgbdFrame)).

pub mod results;
pub mod scene;

use crate::geometry::PoseCo;

/// A pose as BOP files hold it: the rotation row-major, the translation in millimetres
/// (`cam_R_m2c` and `cam_t_m2c` of `scene_gt.json`, R and t of the results CSV, and the stored
/// reference's manifest). The one home of this conversion.
pub fn pose_to_bop(pose: &PoseCo) -> ([f64; 9], [f64; 3]) {
    let r = pose.rotation_matrix();
    let mut rows = [0.0; 9];
    for (k, v) in rows.iter_mut().enumerate() {
        *v = r[(k / 3, k % 3)];
    }
    (rows, pose.position_mm())
}

/// The pose (metres) of a BOP row-major rotation and a translation in millimetres; the
/// rotation is orthonormalised (files carry rounded values).
pub fn pose_from_bop(r: &[f64; 9], t_mm: &[f64; 3]) -> PoseCo {
    PoseCo::from_matrix(
        &nalgebra::Matrix3::from_row_slice(r),
        nalgebra::Vector3::from(*t_mm) / 1000.0,
    )
}

pub use results::{ResultRow, read_results, write_results};
pub use scene::{
    CameraEntry, ContinuousSymmetry, GtEntry, GtInfo, ModelInfo, Scene, SceneWriter,
    read_models_info, write_models_info,
};

use thiserror::Error;

/// Errors reading or writing BOP files. Every variant names the file.
#[derive(Debug, Error)]
pub enum BopError {
    /// A file could not be read or written.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        error: std::io::Error,
    },
    /// A file's contents are not what BOP specifies.
    #[error("{path}: {reason}")]
    Format {
        /// The file.
        path: String,
        /// What is wrong and where.
        reason: String,
    },
    /// An image could not be read or written.
    #[error(transparent)]
    Image(#[from] crate::imaging::ImageError),
}

impl BopError {
    /// An I/O error on `path`.
    pub fn io(path: &std::path::Path, error: std::io::Error) -> Self {
        BopError::Io {
            path: path.display().to_string(),
            error,
        }
    }
    /// A format error in `path`.
    pub fn format(path: &std::path::Path, reason: impl Into<String>) -> Self {
        BopError::Format {
            path: path.display().to_string(),
            reason: reason.into(),
        }
    }
}
