//! BOP datasets (DESIGN.md section 6): scenes with cameras, ground truth, masks and
//! `scene_gt_info`, `models_info.json`, and BOP19 results CSV.
//!
//! [`Scene`] reads one scene folder; [`SceneWriter`] writes one frame at a time and the JSON
//! files at the end (atomically). Millimetres and BOP's JSON keys live only in this module:
//! everything it hands out is in metres ([`GtEntry::pose`], [`RgbdFrame`](crate::camera::RgbdFrame)).

pub mod results;
pub mod scene;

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
