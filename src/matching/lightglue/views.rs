//! Where the learned match runs (see the module's notes): the whole frame for a part at
//! least [`WHOLE_FRAME_PX`](super::WHOLE_FRAME_PX) across in the reference, else square views
//! around each part-sized depth blob, scaled by the blob's depth.

use super::*;

impl LightGlueMatcher {
    /// Prompts from the learned match alone; empty when the part is not found. `candidates`
    /// are where the depth blobs are (used for parts smaller than [`WHOLE_FRAME_PX`]).
    pub fn feature_prompts(
        &mut self,
        reference: &Reference,
        frame: &RgbdFrame,
        candidates: &[Prompt],
        diameter_m: f64,
    ) -> Result<Vec<Prompt>, OnnxError> {
        self.prepare(reference)?;
        let Some(prepared) = &self.reference else {
            return Ok(Vec::new());
        };
        let (centre, f_over_z, margin) = (prepared.centre, prepared.f_over_z, prepared.margin);
        let Some(reference_view) = prepared.view else {
            return Ok(match self.match_image(&frame.color, ANY_SCALE, 4.0)? {
                Some((sim, points)) => prompts_from(&sim, centre, &points, frame),
                None => Vec::new(),
            });
        };
        let fx = frame.intrinsics.fx;
        let mut best: Option<(usize, Similarity, Vec<Point2<f64>>)> = None;
        for c in candidates {
            let Some(&(x, y)) = c.positive.first() else {
                continue;
            };
            let Some(z) = frame.depth.median_around(x, y, 2) else {
                continue;
            };
            // The window that shows the part as large as the reference's view does, with
            // the candidates' margin.
            let widen = CANDIDATE_MARGIN / margin;
            let side = match f_over_z {
                Some(fz) => widen * reference_view.side * (fx / z) / fz,
                None => CANDIDATE_MARGIN * diameter_m * fx / z,
            };
            if !(4.0..=4.0 * frame.intrinsics.width as f64).contains(&side) {
                continue;
            }
            let view = SquareView {
                cx: x + 0.5,
                cy: y + 0.5,
                side,
                size: (reference_view.size as f64 * widen).round() as u32,
            };
            let img = view.cut(&frame.color);
            tracing::debug!(
                "lightglue: candidate ({x:.0}, {y:.0}) at {z:.3} m, window {side:.1} px"
            );
            // Depth-normalised views: the part has the same size in both.
            let part_px = reference_view.size as f64 / margin;
            let Some((sim, points)) =
                self.match_image(&img, DEPTH_SCALES, VIEW_INLIER * part_px)?
            else {
                continue;
            };
            if best.as_ref().is_none_or(|b| points.len() > b.0) {
                let points: Vec<Point2<f64>> = points
                    .iter()
                    .map(|p| {
                        let (x, y) = view.to_source((p.x, p.y));
                        Point2::new(x, y)
                    })
                    .collect();
                best = Some((points.len(), view_similarity(view).after(&sim), points));
            }
        }
        Ok(match best {
            Some((_, sim, points)) => prompts_from(&sim, centre, &points, frame),
            None => Vec::new(),
        })
    }
}

/// The similarity taking a view's pixel-index coordinates to the source's.
pub(super) fn view_similarity(view: SquareView) -> Similarity {
    let (tx, ty) = view.to_source((0.0, 0.0));
    Similarity {
        scale: view.scale(),
        angle: 0.0,
        t: nalgebra::Vector2::new(tx, ty),
    }
}
