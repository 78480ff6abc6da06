//! The interfaces the learned matcher's ONNX files must have (DESIGN.md section 10), checked
//! name by name, type by type and rank by rank when a file is opened: SuperPoint, ALIKED, the
//! fused SuperPoint + LightGlue export, and LightGlue with its two output namings.

use ort::value::TensorElementType as T;

use crate::onnx::TensorSpec;

pub(super) const SUPERPOINT: ([TensorSpec; 1], [TensorSpec; 3]) = (
    [TensorSpec {
        name: "image",
        ty: T::Float32,
        dims: &[1, 1, -1, -1],
    }],
    [
        TensorSpec {
            name: "keypoints",
            ty: T::Int64,
            dims: &[1, -1, 2],
        },
        TensorSpec {
            name: "scores",
            ty: T::Float32,
            dims: &[1, -1],
        },
        TensorSpec {
            name: "descriptors",
            ty: T::Float32,
            dims: &[1, -1, 256],
        },
    ],
);
pub(super) const FUSED: ([TensorSpec; 1], [TensorSpec; 3]) = (
    [TensorSpec {
        name: "images",
        ty: T::Float32,
        dims: &[-1, 1, -1, -1],
    }],
    [
        TensorSpec {
            name: "keypoints",
            ty: T::Int64,
            dims: &[-1, -1, 2],
        },
        TensorSpec {
            name: "matches",
            ty: T::Int64,
            dims: &[-1, 3],
        },
        TensorSpec {
            name: "mscores",
            ty: T::Float32,
            dims: &[-1],
        },
    ],
);
pub(super) const ALIKED: ([TensorSpec; 1], [TensorSpec; 3]) = (
    [TensorSpec {
        name: "image",
        ty: T::Float32,
        dims: &[1, 3, -1, -1],
    }],
    [
        TensorSpec {
            name: "keypoints",
            ty: T::Float32,
            dims: &[1, -1, 2],
        },
        TensorSpec {
            name: "scores",
            ty: T::Float32,
            dims: &[1, -1],
        },
        TensorSpec {
            name: "descriptors",
            ty: T::Float32,
            dims: &[1, -1, 128],
        },
    ],
);

pub(super) fn glue_inputs(dim: i64) -> [TensorSpec; 4] {
    let d: &'static [i64] = if dim == 256 {
        &[1, -1, 256]
    } else {
        &[1, -1, 128]
    };
    [
        TensorSpec {
            name: "kpts0",
            ty: T::Float32,
            dims: &[1, -1, 2],
        },
        TensorSpec {
            name: "kpts1",
            ty: T::Float32,
            dims: &[1, -1, 2],
        },
        TensorSpec {
            name: "desc0",
            ty: T::Float32,
            dims: d,
        },
        TensorSpec {
            name: "desc1",
            ty: T::Float32,
            dims: d,
        },
    ]
}

pub(super) fn glue_outputs(names: (&'static str, &'static str)) -> [TensorSpec; 2] {
    [
        TensorSpec {
            name: names.0,
            ty: T::Int64,
            dims: &[-1, 2],
        },
        TensorSpec {
            name: names.1,
            ty: T::Float32,
            dims: &[-1],
        },
    ]
}
