//! The SAM2 segmenter through ONNX Runtime (DESIGN.md section 10), for the public samexporter
//! exports: an image encoder run once per frame and a prompt decoder.
//!
//! Coordinates. The frame is resized to 1024×1024 (both axes stretched, as the exports expect)
//! and normalised with the ImageNet mean and standard deviation. A prompt at pixel (x, y) goes
//! to the decoder at ((x + 0.5)·1024/w, (y + 0.5)·1024/h): pixel centres, the same convention
//! the low-resolution masks are read back with (a 256×256 logit at index i covers the continuous
//! position i + 0.5; an image pixel's centre is at (x + 0.5)·256/w; logits are interpolated
//! bilinearly there). Exports with `orig_im_size` return full-size masks, read as they are. Of
//! the three masks the one with the highest predicted IoU is kept. While tracking, the
//! previous frame's low-resolution logits of the kept mask are the `mask_input`
//! (`has_mask_input` = 1) and the interior point of the projected (or previous) mask is the
//! prompt.

use std::path::Path;

use ort::session::Session;
use ort::value::{Tensor, TensorElementType as T};

use super::{NoMask, PartSize, Prompt, Segmentation, Segmenter};
use crate::frame::RgbdFrame;
use crate::imaging::Mask;
use crate::onnx::{self, OnnxError, RuntimeOptions, TensorSpec};

const SIDE: u32 = 1024;
const LOW: usize = 256;
const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
const STD: [f32; 3] = [0.229, 0.224, 0.225];

const ENCODER_IN: [TensorSpec; 1] = [TensorSpec {
    name: "image",
    ty: T::Float32,
    dims: &[1, 3, 1024, 1024],
}];
const FEATURES: [TensorSpec; 3] = [
    TensorSpec {
        name: "high_res_feats_0",
        ty: T::Float32,
        dims: &[1, 32, 256, 256],
    },
    TensorSpec {
        name: "high_res_feats_1",
        ty: T::Float32,
        dims: &[1, 64, 128, 128],
    },
    TensorSpec {
        name: "image_embed",
        ty: T::Float32,
        dims: &[1, 256, 64, 64],
    },
];
const DECODER_IN: [TensorSpec; 7] = [
    FEATURES[0],
    FEATURES[1],
    FEATURES[2],
    TensorSpec {
        name: "point_coords",
        ty: T::Float32,
        dims: &[-1, -1, 2],
    },
    TensorSpec {
        name: "point_labels",
        ty: T::Float32,
        dims: &[-1, -1],
    },
    TensorSpec {
        name: "mask_input",
        ty: T::Float32,
        dims: &[-1, 1, 256, 256],
    },
    TensorSpec {
        name: "has_mask_input",
        ty: T::Float32,
        dims: &[-1],
    },
];
const DECODER_OPTIONAL: [TensorSpec; 1] = [TensorSpec {
    name: "orig_im_size",
    ty: T::Int32,
    dims: &[2],
}];
const DECODER_OUT: [TensorSpec; 2] = [
    TensorSpec {
        name: "masks",
        ty: T::Float32,
        dims: &[-1, 3, -1, -1],
    },
    TensorSpec {
        name: "iou_predictions",
        ty: T::Float32,
        dims: &[-1, 3],
    },
];

/// The encoder's output for one frame: (seq, stamp) and the three feature tensors.
type Encoded = ((u64, std::time::Duration), [Vec<f32>; 3]);

/// SAM2 encoder + decoder.
pub struct Sam2Segmenter {
    encoder: Session,
    decoder: Session,
    encoder_file: String,
    decoder_file: String,
    with_orig_size: bool,
    /// Features of the last encoded frame: (seq, stamp) and the three tensors' data.
    features: Option<Encoded>,
    /// Low-resolution logits of the last kept mask (when the export gives them).
    low_res: Option<Vec<f32>>,
}

impl Sam2Segmenter {
    /// Loads and checks both models.
    pub fn open(
        options: &RuntimeOptions,
        encoder: &Path,
        decoder: &Path,
    ) -> Result<Self, OnnxError> {
        let (encoder_session, _) = onnx::open(options, encoder, &ENCODER_IN, &[], &FEATURES)?;
        let (decoder_session, present) = onnx::open(
            options,
            decoder,
            &DECODER_IN,
            &DECODER_OPTIONAL,
            &DECODER_OUT,
        )?;
        Ok(Sam2Segmenter {
            encoder: encoder_session,
            decoder: decoder_session,
            encoder_file: encoder.display().to_string(),
            decoder_file: decoder.display().to_string(),
            with_orig_size: present[0],
            features: None,
            low_res: None,
        })
    }

    fn encode(&mut self, frame: &RgbdFrame) -> Result<(), OnnxError> {
        let key = (frame.seq, frame.stamp);
        if self.features.as_ref().is_some_and(|f| f.0 == key) {
            return Ok(());
        }
        let resized = image::imageops::resize(
            &frame.color,
            SIDE,
            SIDE,
            image::imageops::FilterType::Triangle,
        );
        let n = (SIDE * SIDE) as usize;
        let mut data = vec![0f32; 3 * n];
        for (i, p) in resized.pixels().enumerate() {
            for c in 0..3 {
                data[c * n + i] = (p[c] as f32 / 255.0 - MEAN[c]) / STD[c];
            }
        }
        let image = Tensor::from_array(([1usize, 3, SIDE as usize, SIDE as usize], data))
            .map_err(|e| OnnxError::run(&self.encoder_file, e))?;
        let outputs = self
            .encoder
            .run(ort::inputs!["image" => image])
            .map_err(|e| OnnxError::run(&self.encoder_file, e))?;
        let get = |name: &str| -> Result<Vec<f32>, OnnxError> {
            let (_, d) = outputs[name]
                .try_extract_tensor::<f32>()
                .map_err(|e| OnnxError::run(&self.encoder_file, e))?;
            Ok(d.to_vec())
        };
        let feats = [
            get("high_res_feats_0")?,
            get("high_res_feats_1")?,
            get("image_embed")?,
        ];
        self.features = Some((key, feats));
        Ok(())
    }

    /// Runs the decoder on the encoded frame; returns the best mask (full size) and its
    /// predicted IoU.
    fn decode(
        &mut self,
        frame: &RgbdFrame,
        points: &[(f64, f64, f32)],
        mask_input: Option<&[f32]>,
    ) -> Result<(Mask, f64), OnnxError> {
        let (w, h) = (frame.intrinsics.width, frame.intrinsics.height);
        let feats = &self.features.as_ref().expect("encoded before decoding").1;
        let coords: Vec<f32> = points
            .iter()
            .flat_map(|&(x, y, _)| {
                [
                    ((x + 0.5) * SIDE as f64 / w as f64) as f32,
                    ((y + 0.5) * SIDE as f64 / h as f64) as f32,
                ]
            })
            .collect();
        let labels: Vec<f32> = points.iter().map(|p| p.2).collect();
        let p = points.len();
        let f = &self.decoder_file;
        let t = |shape: Vec<usize>, v: Vec<f32>| {
            Tensor::from_array((shape, v)).map_err(|e| OnnxError::run(f, e))
        };
        let mut inputs = ort::inputs![
            "high_res_feats_0" => t(vec![1, 32, 256, 256], feats[0].clone())?,
            "high_res_feats_1" => t(vec![1, 64, 128, 128], feats[1].clone())?,
            "image_embed" => t(vec![1, 256, 64, 64], feats[2].clone())?,
            "point_coords" => t(vec![1, p, 2], coords)?,
            "point_labels" => t(vec![1, p], labels)?,
            "mask_input" => t(
                vec![1, 1, LOW, LOW],
                mask_input.map_or_else(|| vec![0.0; LOW * LOW], <[f32]>::to_vec),
            )?,
            "has_mask_input" => t(vec![1], vec![if mask_input.is_some() { 1.0 } else { 0.0 }])?,
        ];
        if self.with_orig_size {
            let size = Tensor::from_array((vec![2usize], vec![h as i32, w as i32]))
                .map_err(|e| OnnxError::run(f, e))?;
            inputs.push(("orig_im_size".into(), size.into()));
        }
        let outputs = self
            .decoder
            .run(inputs)
            .map_err(|e| OnnxError::run(&self.decoder_file, e))?;
        let (mshape, masks) = outputs["masks"]
            .try_extract_tensor::<f32>()
            .map_err(|e| OnnxError::run(&self.decoder_file, e))?;
        let (_, iou) = outputs["iou_predictions"]
            .try_extract_tensor::<f32>()
            .map_err(|e| OnnxError::run(&self.decoder_file, e))?;
        let best = (0..3)
            .max_by(|&a, &b| iou[a].total_cmp(&iou[b]))
            .expect("three masks");
        let (mh, mw) = (mshape[2] as usize, mshape[3] as usize);
        let logits = &masks[best * mh * mw..(best + 1) * mh * mw];
        let mut mask = Mask::new(w, h);
        if (mw, mh) == (w as usize, h as usize) {
            for (m, &l) in mask.data.iter_mut().zip(logits) {
                *m = l > 0.0;
            }
            self.low_res = None;
        } else {
            // Bilinear on the logits at each pixel centre's low-resolution position.
            let at = |x: isize, y: isize| {
                logits[(y.clamp(0, mh as isize - 1) as usize) * mw
                    + x.clamp(0, mw as isize - 1) as usize]
            };
            for y in 0..h as usize {
                let fy = (y as f64 + 0.5) * mh as f64 / h as f64 - 0.5;
                let (y0, ty) = (fy.floor() as isize, (fy - fy.floor()) as f32);
                for x in 0..w as usize {
                    let fx = (x as f64 + 0.5) * mw as f64 / w as f64 - 0.5;
                    let (x0, tx) = (fx.floor() as isize, (fx - fx.floor()) as f32);
                    let top = at(x0, y0) * (1.0 - tx) + at(x0 + 1, y0) * tx;
                    let bottom = at(x0, y0 + 1) * (1.0 - tx) + at(x0 + 1, y0 + 1) * tx;
                    mask.data[y * w as usize + x] = top * (1.0 - ty) + bottom * ty > 0.0;
                }
            }
            self.low_res = (mw == LOW && mh == LOW).then(|| logits.to_vec());
        }
        Ok((mask, iou[best] as f64))
    }

    fn finish(
        &mut self,
        frame: &RgbdFrame,
        points: &[(f64, f64, f32)],
        prior: Option<Vec<f32>>,
    ) -> Result<Segmentation, NoMask> {
        let result = self
            .encode(frame)
            .and_then(|_| self.decode(frame, points, prior.as_deref()));
        match result {
            Ok((mask, score)) if mask.count() > 0 => Ok(Segmentation { mask, score }),
            Ok(_) => Err(NoMask::Background {
                x: points[0].0,
                y: points[0].1,
            }),
            Err(e) => {
                tracing::warn!("sam2: {e}");
                Err(NoMask::NothingToTrack)
            }
        }
    }
}

impl Segmenter for Sam2Segmenter {
    fn name(&self) -> &'static str {
        "sam2"
    }

    fn segment(
        &mut self,
        frame: &RgbdFrame,
        prompt: &Prompt,
        _part: PartSize,
    ) -> Result<Segmentation, NoMask> {
        let k = &frame.intrinsics;
        for &(x, y) in prompt.positive.iter().chain(&prompt.negative) {
            if !k.contains(x, y) {
                return Err(NoMask::OutsideImage {
                    x,
                    y,
                    width: k.width,
                    height: k.height,
                });
            }
        }
        if prompt.positive.is_empty() {
            return Err(NoMask::NothingToTrack);
        }
        let points: Vec<(f64, f64, f32)> = prompt
            .positive
            .iter()
            .map(|&(x, y)| (x, y, 1.0))
            .chain(prompt.negative.iter().map(|&(x, y)| (x, y, 0.0)))
            .collect();
        self.finish(frame, &points, None)
    }

    fn track(
        &mut self,
        frame: &RgbdFrame,
        previous: &Mask,
        projected: Option<&Mask>,
        _part: PartSize,
    ) -> Result<Segmentation, NoMask> {
        let source = projected.unwrap_or(previous);
        let Some((x, y)) = source.most_interior_point() else {
            return Err(NoMask::NothingToTrack);
        };
        let prior = self.low_res.take();
        self.finish(frame, &[(x as f64, y as f64, 1.0)], prior)
    }
}
