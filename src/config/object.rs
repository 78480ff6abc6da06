//! `[object]` (the part: its CAD, units and symmetry) and `[enroll]` (the click or the
//! user-made reference image).

use std::path::PathBuf;

use nalgebra::Vector3;

use super::ConfigError;
use super::check::Checker;
use super::raw::{RawEnroll, RawObject, RawSymmetry};
use crate::mesh::Units;
use crate::mesh::symmetry::SymmetrySpec;

/// `[object]`, checked.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectConfig {
    /// CAD file.
    pub mesh: PathBuf,
    /// Its units.
    pub units: Units,
    /// Its symmetry.
    pub symmetry: SymmetrySpec,
}

/// `[enroll]`, checked.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EnrollConfig {
    /// The click, pixels.
    pub point: Option<(f64, f64)>,
    /// A user-made reference image.
    pub reference: Option<PathBuf>,
}

/// `o` is `section` (`object`, or `part.object` of a recipe).
pub(super) fn check_object(
    ck: &Checker,
    section: &str,
    o: &RawObject,
) -> Result<ObjectConfig, ConfigError> {
    let mesh = ck.existing(section, "mesh", &o.mesh)?;
    let units = match o.units.as_deref() {
        None => Units::Auto,
        Some(u) => u.parse().map_err(|e: String| ck.err(section, "units", e))?,
    };
    let axis = |a: [f64; 3]| -> Result<Vector3<f64>, ConfigError> {
        Vector3::from(a)
            .try_normalize(1e-9)
            .ok_or_else(|| ck.err(section, "symmetry", "axis must not be zero"))
    };
    // A flip axis must lie across the symmetry axis: a half-turn about any other does not
    // map a part with that axis onto itself.
    let flip = |f: &Option<[f64; 3]>, a: &Vector3<f64>| -> Result<_, ConfigError> {
        let Some(raw) = f else { return Ok(None) };
        let f = Vector3::from(*raw)
            .try_normalize(1e-9)
            .ok_or_else(|| ck.err(section, "symmetry", "flip axis must not be zero"))?;
        if f.dot(a).abs() > 1e-3 {
            return Err(ck.err(
                section,
                "symmetry",
                format!("flip = {raw:?} is not across the axis: a half-turn about it must turn the axis end over end"),
            ));
        }
        Ok(Some(f))
    };
    let symmetry = match &o.symmetry {
        None => SymmetrySpec::Auto,
        Some(RawSymmetry::Name(n)) if n == "none" => SymmetrySpec::None,
        Some(RawSymmetry::Name(n)) if n == "auto" => SymmetrySpec::Auto,
        Some(RawSymmetry::Name(n)) => {
            return Err(ck.err(
                section,
                "symmetry",
                format!(
                    "{n:?} is not none, auto, {{ discrete = N, axis = [..] }} or {{ continuous = true, axis = [..] }}"
                ),
            ));
        }
        Some(RawSymmetry::Discrete {
            discrete,
            axis: a,
            flip: f,
        }) => {
            if !(2..=360).contains(discrete) {
                return Err(ck.err(
                    section,
                    "symmetry",
                    format!("discrete = {discrete} is outside 2..=360"),
                ));
            }
            let axis = axis(*a)?;
            SymmetrySpec::Discrete {
                order: *discrete,
                flip: flip(f, &axis)?,
                axis,
            }
        }
        Some(RawSymmetry::Continuous {
            continuous,
            axis: a,
            flip: f,
        }) => {
            if !continuous {
                return Err(ck.err(section, "symmetry", "continuous = false: use \"none\""));
            }
            let axis = axis(*a)?;
            SymmetrySpec::Continuous {
                flip: flip(f, &axis)?,
                axis,
            }
        }
    };
    Ok(ObjectConfig {
        mesh,
        units,
        symmetry,
    })
}

/// `size` is the camera's requested image size, which a click must lie inside.
pub(super) fn check_enroll(
    ck: &Checker,
    section: &str,
    e: &RawEnroll,
    size: Option<(u32, u32)>,
) -> Result<EnrollConfig, ConfigError> {
    let point = match e.point {
        Some([x, y]) => {
            if let Some((w, h)) = size
                && !(x >= 0.0 && y >= 0.0 && x < w as f64 && y < h as f64)
            {
                return Err(ck.err(
                    section,
                    "point",
                    format!("({x}, {y}) is outside the {w}×{h} image"),
                ));
            }
            if !(x.is_finite() && y.is_finite() && x >= 0.0 && y >= 0.0) {
                return Err(ck.err(section, "point", "needs two non-negative pixel coordinates"));
            }
            Some((x, y))
        }
        None => None,
    };
    let reference = e
        .reference
        .as_ref()
        .map(|p| ck.existing(section, "reference", p))
        .transpose()?;
    Ok(EnrollConfig { point, reference })
}
