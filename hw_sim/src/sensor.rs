//! The RGB-D sensor model: what turns a perfect render into what a RealSense or a Kinect
//! delivers.
//!
//! Depth: active-stereo disparity quantisation (steps grow with z²), Gaussian noise whose σ
//! grows with z², dropouts at depth discontinuities, invalid depth at grazing angles, holes on
//! dark and on shiny (specular) patches, and random blob holes; out-of-range depth is invalid.
//! Colour: exposure and white-balance drift over time, per-pixel noise, and motion blur (the
//! scene averages several sub-frame renders, see [`crate::scene`]). Everything draws from the
//! frame's seeded [`Rng`], so a frame is the same bytes on every run.

use superpose::imaging::DepthImage;
use superpose::render::RenderOutput;
use superpose::rng::Rng;

/// Sensor characteristics.
#[derive(Clone, Debug, PartialEq)]
pub struct SensorParams {
    /// Depth noise σ at the camera (metres): `σ(z) = sigma0_m + sigma_z2 · z²`.
    pub sigma0_m: f64,
    /// Growth of the depth noise σ with z², metres per square metre.
    pub sigma_z2: f64,
    /// Stereo baseline × focal length in metre·pixels (disparity = this / z); 0 disables
    /// disparity quantisation.
    pub baseline_focal_m_px: f64,
    /// Disparity resolution, pixels (1/8 for RealSense subpixel mode).
    pub disparity_step_px: f64,
    /// Probability that a pixel at a depth discontinuity (relative jump above 3 %) is invalid.
    pub edge_dropout: f64,
    /// Angle between surface normal and viewing ray beyond which depth starts to drop out, deg.
    pub grazing_deg: f64,
    /// Albedo luminance below which depth drops out (dark, absorbing surfaces).
    pub dark_luminance: f32,
    /// Probability of a dropout on a dark pixel.
    pub dark_dropout: f64,
    /// Cosine between normal and ray above which a specular highlight blinds the sensor.
    pub specular_cos: f64,
    /// Random elliptical holes per frame (mean).
    pub holes_per_frame: f64,
    /// Valid depth range, metres.
    pub range_m: (f64, f64),
    /// Colour noise σ, 8-bit levels.
    pub color_sigma: f64,
    /// Relative exposure drift amplitude (0.1 = ±10 %).
    pub exposure_drift: f64,
    /// Relative per-channel white-balance drift amplitude.
    pub white_balance_drift: f64,
    /// Sub-frames averaged for motion blur when the part moves fast (1 = off).
    pub blur_subframes: u32,
    /// Exposure time for motion blur, seconds.
    pub exposure_s: f64,
}

impl SensorParams {
    /// A well-behaved sensor close to a RealSense D435 at half a metre on a matte part.
    pub fn realistic() -> Self {
        SensorParams {
            sigma0_m: 0.0002,
            sigma_z2: 0.0012,
            baseline_focal_m_px: 0.050 * 615.0,
            disparity_step_px: 1.0 / 16.0,
            edge_dropout: 0.35,
            grazing_deg: 80.0,
            dark_luminance: 0.06,
            dark_dropout: 0.5,
            specular_cos: 0.9995,
            holes_per_frame: 0.0,
            range_m: (0.15, 4.0),
            color_sigma: 1.5,
            exposure_drift: 0.03,
            white_balance_drift: 0.01,
            blur_subframes: 5,
            exposure_s: 0.008,
        }
    }

    /// The `noise` scenario: everything a bad day on the line brings.
    pub fn harsh() -> Self {
        SensorParams {
            sigma0_m: 0.0005,
            sigma_z2: 0.004,
            disparity_step_px: 1.0 / 8.0,
            edge_dropout: 0.8,
            grazing_deg: 70.0,
            dark_luminance: 0.12,
            dark_dropout: 0.8,
            specular_cos: 0.995,
            holes_per_frame: 3.0,
            color_sigma: 5.0,
            exposure_drift: 0.15,
            white_balance_drift: 0.06,
            ..Self::realistic()
        }
    }

    /// No degradation at all (for ground-truth consistency checks).
    pub fn perfect() -> Self {
        SensorParams {
            sigma0_m: 0.0,
            sigma_z2: 0.0,
            baseline_focal_m_px: 0.0,
            disparity_step_px: 0.0,
            edge_dropout: 0.0,
            grazing_deg: 90.0,
            dark_luminance: 0.0,
            dark_dropout: 0.0,
            specular_cos: 2.0,
            holes_per_frame: 0.0,
            range_m: (0.0, f64::INFINITY),
            color_sigma: 0.0,
            exposure_drift: 0.0,
            white_balance_drift: 0.0,
            blur_subframes: 1,
            exposure_s: 0.0,
        }
    }

    /// Depth noise σ at depth `z`, metres.
    pub fn sigma_at(&self, z: f64) -> f64 {
        self.sigma0_m + self.sigma_z2 * z * z
    }

    /// The part of the depth's noise that grows with z², as σ in metres at 1 m: the Gaussian
    /// noise's and the disparity steps' (uniform, a step of z² · step / (baseline · focal)),
    /// what a frame declares ([`superpose::frame::RgbdFrame::depth_sigma_per_m2`]).
    pub fn sigma_per_m2(&self) -> f64 {
        let steps = if self.baseline_focal_m_px > 0.0 {
            self.disparity_step_px / self.baseline_focal_m_px / 12f64.sqrt()
        } else {
            0.0
        };
        self.sigma_z2.hypot(steps)
    }
}

/// Applies the depth model to a clean render (needs its normals and colour).
pub fn degrade_depth(clean: &RenderOutput, p: &SensorParams, rng: &mut Rng) -> DepthImage {
    let k = &clean.intrinsics;
    let (w, h) = (k.width as i64, k.height as i64);
    let src = &clean.depth.data;
    let mut out = DepthImage::new(k.width, k.height);
    let cos_graze = p.grazing_deg.to_radians().cos();
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) as usize;
            let z = src[i] as f64;
            if z <= 0.0 {
                continue;
            }
            // Depth discontinuity: any 4-neighbour much nearer or farther (or missing).
            let jump = [(-1, 0), (1, 0), (0, -1), (0, 1)].iter().any(|(dx, dy)| {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= w || ny >= h {
                    return false;
                }
                let zn = src[(ny * w + nx) as usize] as f64;
                zn <= 0.0 || (zn - z).abs() > 0.03 * z
            });
            if jump && rng.chance(p.edge_dropout) {
                continue;
            }
            if !clean.normals.is_empty() {
                let n = clean.normals[i];
                let ray = k.ray(x as f64, y as f64).normalize();
                let cos = -(n[0] as f64 * ray.x + n[1] as f64 * ray.y + n[2] as f64 * ray.z);
                if cos < cos_graze
                    && rng.chance(((cos_graze - cos) / cos_graze.max(0.05)).clamp(0.3, 1.0))
                {
                    continue;
                }
                if cos > p.specular_cos && rng.chance(0.9) {
                    continue;
                }
            }
            if !clean.color.is_empty() {
                let c = clean.color[i];
                let lum = 0.299 * c[0] + 0.587 * c[1] + 0.114 * c[2];
                if lum < p.dark_luminance && rng.chance(p.dark_dropout) {
                    continue;
                }
            }
            let mut zn = z + rng.normal() * p.sigma_at(z);
            if p.baseline_focal_m_px > 0.0 && p.disparity_step_px > 0.0 {
                let d = p.baseline_focal_m_px / zn;
                let dq = (d / p.disparity_step_px).round() * p.disparity_step_px;
                if dq <= 0.0 {
                    continue;
                }
                zn = p.baseline_focal_m_px / dq;
            }
            if zn < p.range_m.0 || zn > p.range_m.1 {
                continue;
            }
            out.data[i] = zn as f32;
        }
    }
    // Blob holes (specular glints, IR pattern loss): a few ellipses of 3–15 px.
    let holes = poisson(p.holes_per_frame, rng);
    for _ in 0..holes {
        let (cx, cy) = (rng.range(0.0, w as f64), rng.range(0.0, h as f64));
        let (a, b) = (rng.range(3.0, 15.0), rng.range(3.0, 15.0));
        for y in (cy - b).max(0.0) as i64..((cy + b) as i64).min(h) {
            for x in (cx - a).max(0.0) as i64..((cx + a) as i64).min(w) {
                let (u, v) = ((x as f64 - cx) / a, (y as f64 - cy) / b);
                if u * u + v * v <= 1.0 {
                    out.data[(y * w + x) as usize] = 0.0;
                }
            }
        }
    }
    out
}

fn poisson(mean: f64, rng: &mut Rng) -> u32 {
    if mean <= 0.0 {
        return 0;
    }
    let l = (-mean).exp();
    let (mut k, mut prod) = (0, rng.uniform());
    while prod > l && k < 100 {
        k += 1;
        prod *= rng.uniform();
    }
    k
}

/// Applies exposure, white balance (both drifting slowly with time `t_s`) and noise to a
/// linear 0..1 colour image and quantises it to 8 bits.
pub fn degrade_color(
    color: &[[f32; 3]],
    width: u32,
    height: u32,
    t_s: f64,
    p: &SensorParams,
    drift_phase: f64,
    rng: &mut Rng,
) -> image::RgbImage {
    let exposure = 1.0 + p.exposure_drift * (0.7 * t_s + drift_phase).sin();
    let wb = [0.0, 2.1, 4.2]
        .map(|ph: f64| 1.0 + p.white_balance_drift * (0.45 * t_s + ph + drift_phase).sin());
    let mut img = image::RgbImage::new(width, height);
    for (px, c) in img.pixels_mut().zip(color) {
        let mut v = [0u8; 3];
        for ch in 0..3 {
            let level = c[ch] as f64 * exposure * wb[ch] * 255.0 + rng.normal() * p.color_sigma;
            v[ch] = (level.clamp(0.0, 255.0) + 0.5) as u8;
        }
        *px = image::Rgb(v);
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};
    use superpose::geometry::{Intrinsics, PoseCo};
    use superpose::mesh::primitives::grid;
    use superpose::render::{RenderOptions, Renderer, SceneObject};

    /// The RMS depth error `p` gives a wall facing the camera at `z` metres.
    fn wall_rms(p: &SensorParams, z: f64) -> f64 {
        let k = Intrinsics::new(600.0, 600.0, 80.0, 60.0, 160, 120);
        let plane = grid(10.0, 10.0, 1, 1);
        let pose = PoseCo::from_parts(UnitQuaternion::identity(), Vector3::new(0.0, 0.0, z));
        let clean = Renderer::new().render(
            &k,
            &[SceneObject {
                mesh: &plane,
                pose,
                id: 1,
            }],
            &RenderOptions::all(),
        );
        let noisy = degrade_depth(&clean, p, &mut Rng::new(1));
        let vals: Vec<f64> = noisy
            .data
            .iter()
            .filter(|&&d| d > 0.0)
            .map(|&d| d as f64 - z)
            .collect();
        (vals.iter().map(|v| v * v).sum::<f64>() / vals.len() as f64).sqrt()
    }

    #[test]
    fn depth_noise_grows_with_z_squared() {
        let p = SensorParams {
            edge_dropout: 0.0,
            ..SensorParams::realistic()
        };
        let spread: Vec<f64> = [0.5, 1.0, 2.0].iter().map(|&z| wall_rms(&p, z)).collect();
        assert!(
            spread[1] > 2.0 * spread[0] && spread[2] > 2.5 * spread[1],
            "{spread:?}"
        );
        assert!(spread[0] < 0.002, "{spread:?}");
    }

    /// What a frame declares of the noise (its z² part) is what the model puts in, far off.
    #[test]
    fn the_declared_noise_is_the_models_far_off() {
        for p in [SensorParams::realistic(), SensorParams::harsh()] {
            let p = SensorParams {
                edge_dropout: 0.0,
                holes_per_frame: 0.0,
                ..p
            };
            let (rms, declared) = (wall_rms(&p, 2.0), p.sigma_per_m2() * 4.0);
            assert!((declared / rms - 1.0).abs() < 0.15, "{rms} vs {declared}");
        }
    }
}
