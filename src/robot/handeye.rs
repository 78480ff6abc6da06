//! Hand-eye calibration: where the camera is, from the robot's flange poses and the poses the
//! appliance measured of the same part at N ≥ 3 stations (6 or more in practice).
//!
//! - Eye-to-hand (camera fixed, the robot holds the part): unknown the camera in the base `X`
//!   and the part in the flange `Y`, with `X · T_co,i = T_bf,i · Y` at every station.
//! - Eye-in-hand (camera on the flange, the part fixed): unknown the camera in the flange `X`
//!   and the part in the base `Y`, with `T_bf,i · X · T_co,i = Y`.
//!
//! Both are `A · X = X · B` over pairs of stations (Park & Martin 1994: the rotation from the
//! axes of the relative motions, then the translation by least squares), refined by
//! Gauss–Newton on the station equations themselves, `X` and `Y` together. The residuals are
//! the spread of what each station says `Y` is: what an integrator checks before saving.

use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

use super::{CameraMount, Mount};
use crate::geometry::so3;
use crate::geometry::{PoseBf, PoseCo};

/// One station: the robot's flange pose and the part's pose the appliance measured there.
#[derive(Clone, Copy, Debug)]
pub struct Station {
    /// The flange in the base, as the robot reports it.
    pub flange_in_base: PoseBf,
    /// The part in the camera, as the appliance measured it.
    pub object_in_camera: PoseCo,
}

/// A calibration and how well it explains the stations.
#[derive(Clone, Debug, PartialEq)]
pub struct Calibration {
    /// The camera's pose.
    pub camera: CameraMount,
    /// Stations used.
    pub stations: usize,
    /// Stations left out (0-based, in the order given): they disagree with the others (a
    /// pose flipped onto a near-symmetry, a flange pose mistyped).
    pub rejected: Vec<usize>,
    /// RMS over the stations of the rotation of `Y` each one implies against their common
    /// `Y`, degrees.
    pub rotation_rms_deg: f64,
    /// The same for the translation, mm.
    pub translation_rms_mm: f64,
}

/// Why no calibration came out.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum HandEyeError {
    /// Fewer than three stations.
    #[error("hand-eye: {0} stations, at least 3 are needed (6 or more recommended)")]
    TooFew(usize),
    /// The stations do not turn the flange about two different axes.
    #[error(
        "hand-eye: the stations' rotations span fewer than two axes (turn the flange about at least two different axes, by 20° or more)"
    )]
    Degenerate,
    /// Fewer than three stations, or fewer than half of them, agree on one calibration.
    #[error(
        "hand-eye: only {agreeing} of {of} stations agree on one camera pose, at least 3 and half are needed (the part must show its orientation: a part with a near-symmetry, e.g. a flat gear, can be seen upside down)"
    )]
    Disagree {
        /// The most stations that agree.
        agreeing: usize,
        /// Stations given.
        of: usize,
    },
}

/// Relative motions smaller than this carry no axis.
const MIN_PAIR_ROTATION: f64 = 0.035; // 2°

/// Calibrates from `stations`.
pub fn calibrate(mount: Mount, stations: &[Station]) -> Result<Calibration, HandEyeError> {
    if stations.len() < 3 {
        return Err(HandEyeError::TooFew(stations.len()));
    }
    // Station equations as `P_i · X · Q_i = Y` with untyped isometries.
    let (p, q): (Vec<Isometry3<f64>>, Vec<Isometry3<f64>>) = stations
        .iter()
        .map(|s| {
            let (bf, co) = (*s.flange_in_base.isometry(), *s.object_in_camera.isometry());
            match mount {
                // X · co = bf · Y  ⇔  bf⁻¹ · X · co = Y.
                Mount::EyeToHand => (bf.inverse(), co),
                Mount::EyeInHand => (bf, co),
            }
        })
        .unzip();
    let mut agree = consensus(&p, &q)?;
    let (x, y, pa, qa) = loop {
        let (pa, qa) = pick(&p, &q, &agree);
        let (x, y) = refine(&pa, &qa, park_martin(&pa, &qa)?);
        // Stations the refined calibration explains join (or leave) the set once more: now
        // within three times the median disagreement (no tighter than half a degree and 2 mm).
        let again = agreeing(&p, &q, &x, &y, Some(&agree));
        if again == agree || again.len() < 3 {
            break (x, y, pa, qa);
        }
        agree = again;
    };
    if !enough(agree.len(), p.len()) {
        return Err(HandEyeError::Disagree {
            agreeing: agree.len(),
            of: p.len(),
        });
    }
    let (rotation_rms_deg, translation_rms_mm) = spread(&pa, &qa, &x, &y);
    let rejected: Vec<usize> = (0..p.len()).filter(|i| !agree.contains(i)).collect();
    if !rejected.is_empty() {
        tracing::warn!(
            "hand-eye: stations {:?} (1-based) disagree with the other {} by more than {AGREE_DEG}° or {AGREE_MM} mm: left out",
            rejected.iter().map(|i| i + 1).collect::<Vec<_>>(),
            agree.len()
        );
    }
    Ok(Calibration {
        camera: CameraMount::of(mount, x),
        stations: agree.len(),
        rejected,
        rotation_rms_deg,
        translation_rms_mm,
    })
}

/// Whether `agreeing` of `of` stations carry a calibration: three at least, and half of them.
/// Any three stations fit a calibration of their own; on stations seen from around a keyed
/// gear (its turn and its faces ambiguous), three of nine agreed on one 0.7 m and 100° off.
fn enough(agreeing: usize, of: usize) -> bool {
    agreeing >= 3 && 2 * agreeing >= of
}

/// The station equations numbered `which`.
fn pick(
    p: &[Isometry3<f64>],
    q: &[Isometry3<f64>],
    which: &[usize],
) -> (Vec<Isometry3<f64>>, Vec<Isometry3<f64>>) {
    which.iter().map(|&i| (p[i], q[i])).unzip()
}

/// A station agrees with a calibration when the part pose it implies is within this of the
/// common one: far above a pose estimate's error (a degree, a millimetre or two, times the
/// lever of the camera's distance), far below a pose flipped onto a near-symmetry.
const AGREE_DEG: f64 = 5.0;
const AGREE_MM: f64 = 20.0;

/// The stations that agree with `x` and `y`: within `AGREE_DEG` and `AGREE_MM`, and with
/// `within` (the set they were fitted to) within three times its median disagreement, no
/// tighter than `TIGHT_DEG` and `TIGHT_MM`.
fn agreeing(
    p: &[Isometry3<f64>],
    q: &[Isometry3<f64>],
    x: &Isometry3<f64>,
    y: &Isometry3<f64>,
    within: Option<&[usize]>,
) -> Vec<usize> {
    let off: Vec<(f64, f64)> = implied(p, q, x)
        .iter()
        .map(|yi| {
            let e = y.inverse() * yi;
            (
                e.rotation.angle().to_degrees(),
                e.translation.vector.norm() * 1e3,
            )
        })
        .collect();
    let (mut deg, mut mm) = (AGREE_DEG, AGREE_MM);
    if let Some(set) = within {
        let median = |f: &dyn Fn(&(f64, f64)) -> f64| {
            let mut v: Vec<f64> = set.iter().map(|&i| f(&off[i])).collect();
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        deg = deg.min((3.0 * median(&|o| o.0)).max(TIGHT_DEG));
        mm = mm.min((3.0 * median(&|o| o.1)).max(TIGHT_MM));
    }
    (0..off.len())
        .filter(|&i| off[i].0 < deg && off[i].1 < mm)
        .collect()
}

/// The tightest agreement asked of a station after the refinement.
const TIGHT_DEG: f64 = 0.5;
const TIGHT_MM: f64 = 2.0;

/// The largest set of stations that agree on one calibration: each triple's closed form (all
/// of them up to 14 stations, 400 drawn at random beyond) and all stations' closed form are
/// tried, the one most stations agree with wins. One pose flipped onto a near-symmetry of the
/// part (a gear upside down) would otherwise pull every station's solution off.
fn consensus(p: &[Isometry3<f64>], q: &[Isometry3<f64>]) -> Result<Vec<usize>, HandEyeError> {
    let n = p.len();
    let mut triples: Vec<[usize; 3]> = Vec::new();
    if n <= 14 {
        for a in 0..n {
            for b in a + 1..n {
                for c in b + 1..n {
                    triples.push([a, b, c]);
                }
            }
        }
    } else {
        let mut rng = crate::rng::Rng::new(n as u64);
        while triples.len() < 400 {
            let (a, b, c) = (rng.below(n), rng.below(n), rng.below(n));
            if a != b && b != c && a != c {
                triples.push([a, b, c]);
            }
        }
    }
    let mut best: Option<Vec<usize>> = park_martin(p, q).ok().map(|x| {
        let y = mean(&implied(p, q, &x));
        agreeing(p, q, &x, &y, None)
    });
    for t in triples {
        let (pt, qt) = pick(p, q, &t);
        let Ok(x) = park_martin(&pt, &qt) else {
            continue;
        };
        let y = mean(&implied(&pt, &qt, &x));
        let agree = agreeing(p, q, &x, &y, None);
        if best.as_ref().is_none_or(|b| agree.len() > b.len()) {
            best = Some(agree);
        }
    }
    match best {
        Some(b) if enough(b.len(), n) => Ok(b),
        Some(b) => Err(HandEyeError::Disagree {
            agreeing: b.len(),
            of: n,
        }),
        None => Err(HandEyeError::Degenerate),
    }
}

/// `P_j⁻¹ P_i · X = X · Q_j Q_i⁻¹` for every pair: the closed form.
fn park_martin(p: &[Isometry3<f64>], q: &[Isometry3<f64>]) -> Result<Isometry3<f64>, HandEyeError> {
    let mut pairs = Vec::new();
    for i in 0..p.len() {
        for j in i + 1..p.len() {
            let a = p[j].inverse() * p[i];
            let b = q[j] * q[i].inverse();
            if so3::log(&a.rotation).norm() > MIN_PAIR_ROTATION {
                pairs.push((a, b));
            }
        }
    }
    // α = R_X β for the rotation vectors: R_X is the rotation nearest to Σ α βᵀ.
    let mut m = Matrix3::zeros();
    for (a, b) in &pairs {
        m += so3::log(&a.rotation) * so3::log(&b.rotation).transpose();
    }
    let singular = m.svd(false, false).singular_values;
    if pairs.len() < 2 || singular[1] < 1e-3 * singular[0].max(1e-12) {
        return Err(HandEyeError::Degenerate);
    }
    let r = so3::orthonormalize(&m);
    // (R_A − I) t_X = R_X t_B − t_A, least squares.
    let (mut ata, mut atb) = (Matrix3::zeros(), Vector3::zeros());
    for (a, b) in &pairs {
        let c = a.rotation.to_rotation_matrix().into_inner() - Matrix3::identity();
        let d = r * b.translation.vector - a.translation.vector;
        ata += c.transpose() * c;
        atb += c.transpose() * d;
    }
    let t = ata.try_inverse().ok_or(HandEyeError::Degenerate)? * atb;
    Ok(Isometry3::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_rotation_matrix(&r),
    ))
}

/// What each station says `Y` is, for a given `X`.
fn implied(p: &[Isometry3<f64>], q: &[Isometry3<f64>], x: &Isometry3<f64>) -> Vec<Isometry3<f64>> {
    p.iter().zip(q).map(|(p, q)| p * x * q).collect()
}

/// The mean of poses (rotation: the chordal mean; translation: the average).
fn mean(poses: &[Isometry3<f64>]) -> Isometry3<f64> {
    let mut m = Matrix3::zeros();
    let mut t = Vector3::zeros();
    for y in poses {
        m += y.rotation.to_rotation_matrix().into_inner();
        t += y.translation.vector;
    }
    Isometry3::from_parts(
        Translation3::from(t / poses.len() as f64),
        UnitQuaternion::from_rotation_matrix(&so3::orthonormalize(&m)),
    )
}

/// Metres per radian when rotation and translation residuals are summed.
const LEVER_M: f64 = 0.1;

/// Gauss–Newton over `X` and `Y` (12 unknowns) on `P_i · X · Q_i = Y`.
fn refine(
    p: &[Isometry3<f64>],
    q: &[Isometry3<f64>],
    x0: Isometry3<f64>,
) -> (Isometry3<f64>, Isometry3<f64>) {
    let residuals = |x: &Isometry3<f64>, y: &Isometry3<f64>| -> DVector<f64> {
        let mut r = DVector::zeros(6 * p.len());
        for (i, (pi, qi)) in p.iter().zip(q).enumerate() {
            let e = y.inverse() * (pi * x * qi);
            let w = so3::log(&e.rotation) * LEVER_M;
            for k in 0..3 {
                r[6 * i + k] = w[k];
                r[6 * i + 3 + k] = e.translation.vector[k];
            }
        }
        r
    };
    let nudge = |pose: &Isometry3<f64>, d: &[f64]| -> Isometry3<f64> {
        let delta = Isometry3::from_parts(
            Translation3::new(d[3], d[4], d[5]),
            so3::exp(&Vector3::new(d[0], d[1], d[2])),
        );
        pose * delta
    };
    let (mut x, mut y) = (x0, mean(&implied(p, q, &x0)));
    let mut r = residuals(&x, &y);
    for _ in 0..20 {
        let h = 1e-7;
        let mut jac = DMatrix::zeros(r.len(), 12);
        for k in 0..12 {
            let mut d = [0.0; 12];
            d[k] = h;
            let (xk, yk) = (nudge(&x, &d[..6]), nudge(&y, &d[6..]));
            jac.set_column(k, &((residuals(&xk, &yk) - &r) / h));
        }
        let jt = jac.transpose();
        let Some(step) = (&jt * &jac)
            .try_inverse()
            .map(|inv| inv * (&jt * &r) * -1.0)
        else {
            break;
        };
        let (xn, yn) = (
            nudge(&x, &step.as_slice()[..6]),
            nudge(&y, &step.as_slice()[6..]),
        );
        let rn = residuals(&xn, &yn);
        if rn.norm() >= r.norm() {
            break;
        }
        let converged = r.norm() - rn.norm() < 1e-12;
        (x, y, r) = (xn, yn, rn);
        if converged {
            break;
        }
    }
    (x, y)
}

/// RMS rotation (degrees) and translation (mm) of the implied `Y`s about `y`.
fn spread(
    p: &[Isometry3<f64>],
    q: &[Isometry3<f64>],
    x: &Isometry3<f64>,
    y: &Isometry3<f64>,
) -> (f64, f64) {
    let ys = implied(p, q, x);
    let n = ys.len() as f64;
    let (mut rot, mut tr) = (0.0, 0.0);
    for yi in &ys {
        let e = y.inverse() * yi;
        rot += e.rotation.angle().powi(2);
        tr += e.translation.vector.norm_squared();
    }
    ((rot / n).sqrt().to_degrees(), (tr / n).sqrt() * 1e3)
}

/// Reads stations from a CSV file with a header row, one station per line: the flange's pose
/// as the robot reports it, `flange_x_mm, flange_y_mm, flange_z_mm` and its rotation in
/// `convention` (`flange_r1..flange_r3`, or `..flange_r4` for the quaternion), then the part's
/// pose as the appliance published it there (registers 10–23): `object_x_mm, object_y_mm,
/// object_z_mm, object_qw, object_qx, object_qy, object_qz`. Errors name the file and line.
pub fn read_stations(
    path: &std::path::Path,
    convention: super::Convention,
) -> Result<Vec<Station>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let n_rot = convention.arity();
    let want = 3 + n_rot + 7;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let at = |reason: String| format!("{}:{}: {reason}", path.display(), i + 1);
        if line.trim().is_empty() || line.trim_start().starts_with('#') {
            continue;
        }
        let v: Vec<f64> = line
            .split(',')
            .map(|c| c.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| at(format!("not {want} numbers: {line:?}")))?;
        if v.len() != want {
            return Err(at(format!(
                "{} values, {want} expected (x y z, {n_rot} for {}, x y z qw qx qy qz)",
                v.len(),
                convention.name()
            )));
        }
        let rotation = convention
            .rotation(&v[3..3 + n_rot])
            .map_err(|e| at(format!("flange rotation: {e}")))?;
        let o = &v[3 + n_rot..];
        let q = super::Convention::Quaternion
            .rotation(&o[3..7])
            .map_err(|e| at(format!("object quaternion: {e}")))?;
        out.push(Station {
            flange_in_base: PoseBf::from_parts(rotation, Vector3::new(v[0], v[1], v[2]) * 1e-3),
            object_in_camera: PoseCo::from_parts(q, Vector3::new(o[0], o[1], o[2]) * 1e-3),
        });
    }
    Ok(out)
}

/// The file in the state folder that holds the saved calibration.
pub const STORED: &str = "handeye.json";

/// `handeye.json`: the camera's pose in the base (eye-to-hand) or in the flange (eye-in-hand).
/// Files of the first version have no `mount` and name the pose `camera_in_base_…`.
#[derive(serde::Serialize, serde::Deserialize)]
struct Stored {
    #[serde(default = "eye_to_hand")]
    mount: String,
    #[serde(alias = "camera_in_base_translation_mm")]
    camera_translation_mm: [f64; 3],
    #[serde(alias = "camera_in_base_quaternion_wxyz")]
    camera_quaternion_wxyz: [f64; 4],
    stations: usize,
    translation_rms_mm: f64,
    rotation_rms_deg: f64,
}

fn eye_to_hand() -> String {
    Mount::EyeToHand.name().into()
}

/// Saves a calibration atomically as `dir/handeye.json` (the previous one stays whole if this
/// fails).
pub fn save(dir: &std::path::Path, cal: &Calibration) -> Result<(), String> {
    let iso = cal.camera.isometry();
    let (t, q) = (iso.translation.vector * 1e3, iso.rotation);
    let stored = Stored {
        mount: cal.camera.mount().name().into(),
        camera_translation_mm: [t.x, t.y, t.z],
        camera_quaternion_wxyz: [q.w, q.i, q.j, q.k],
        stations: cal.stations,
        translation_rms_mm: cal.translation_rms_mm,
        rotation_rms_deg: cal.rotation_rms_deg,
    };
    let path = dir.join(STORED);
    let text = serde_json::to_vec_pretty(&stored).map_err(|e| e.to_string())?;
    std::fs::create_dir_all(dir)
        .and_then(|()| crate::atomic::write_atomic(&path, &text))
        .map_err(|e| format!("{}: {e}", path.display()))
}

/// The camera's pose saved in `dir` (`None` when nothing is saved there).
pub fn load(dir: &std::path::Path) -> Result<Option<CameraMount>, String> {
    let path = dir.join(STORED);
    let text = match std::fs::read(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(format!("{}: {e}", path.display())),
    };
    let s: Stored =
        serde_json::from_slice(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    let mount = Mount::from_name(&s.mount).ok_or_else(|| {
        format!(
            "{}: mount {:?}: eye_to_hand or eye_in_hand",
            path.display(),
            s.mount
        )
    })?;
    let [w, x, y, z] = s.camera_quaternion_wxyz;
    let q = nalgebra::Quaternion::new(w, x, y, z);
    let t = s.camera_translation_mm;
    if (q.norm() - 1.0).abs() > 1e-3 || t.iter().any(|v| !v.is_finite()) {
        return Err(format!("{}: not a pose", path.display()));
    }
    Ok(Some(CameraMount::of(
        mount,
        Isometry3::from_parts(
            Translation3::from(Vector3::new(t[0], t[1], t[2]) * 1e-3),
            UnitQuaternion::from_quaternion(q),
        ),
    )))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{PoseBo, PoseCo};
    use crate::rng::Rng;

    /// Station poses of a simulated robot as a calibration routine moves it: the part within
    /// 15 cm of a point 0.5 m in front of the camera, turned 20–57° about random axes; the measured part pose with the given noise
    /// (σ per axis: mm and degrees).
    fn stations(
        mount: Mount,
        n: usize,
        x: &Isometry3<f64>,
        y: &Isometry3<f64>,
        noise: (f64, f64),
        rng: &mut Rng,
    ) -> Vec<Station> {
        let mut out = Vec::new();
        for _ in 0..n {
            let axis = Vector3::new(rng.normal(), rng.normal(), rng.normal()).normalize();
            let turn = so3::about_axis(&axis, rng.range(0.35, 1.0));
            let near = Vector3::new(
                rng.range(-0.15, 0.15),
                rng.range(-0.15, 0.15),
                rng.range(-0.1, 0.1),
            );
            let (bf, co) = match mount {
                Mount::EyeToHand => {
                    // The part 0.5 m in front of the camera, turned; the flange follows.
                    let co = Isometry3::from_parts(
                        Translation3::from(Vector3::new(0.0, 0.0, 0.5) + near),
                        turn,
                    );
                    (x * co * y.inverse(), co)
                }
                Mount::EyeInHand => {
                    // The camera 0.5 m from the fixed part, looking at it from around.
                    let cam_in_obj = Isometry3::from_parts(Translation3::from(near), turn)
                        * Isometry3::translation(0.0, 0.0, -0.5);
                    let co = cam_in_obj.inverse();
                    (y * co.inverse() * x.inverse(), co)
                }
            };
            // Noise about the part's own origin (a pose estimate errs there, not about the
            // camera's centre, where 0.1° would move the part 0.9 mm at 0.5 m).
            let noisy = co
                * Isometry3::from_parts(
                    Translation3::from(
                        Vector3::new(rng.normal(), rng.normal(), rng.normal()) * noise.0 * 1e-3,
                    ),
                    so3::exp(
                        &(Vector3::new(rng.normal(), rng.normal(), rng.normal())
                            * noise.1.to_radians()),
                    ),
                );
            out.push(Station {
                flange_in_base: PoseBf::from_isometry(bf),
                object_in_camera: PoseCo::from_isometry(noisy),
            });
        }
        out
    }

    fn truth(rng: &mut Rng) -> (Isometry3<f64>, Isometry3<f64>) {
        let x = Isometry3::from_parts(Translation3::new(0.8, -0.2, 1.1), so3::random_rotation(rng));
        let y = Isometry3::from_parts(
            Translation3::new(0.01, -0.02, 0.12),
            so3::random_rotation(rng),
        );
        (x, y)
    }

    fn error(cal: &Calibration, x: &Isometry3<f64>) -> (f64, f64) {
        let e = x.inverse() * cal.camera.isometry();
        (
            e.translation.vector.norm() * 1e3,
            e.rotation.angle().to_degrees(),
        )
    }

    #[test]
    fn exact_stations_give_the_exact_transform() {
        let mut rng = Rng::new(1);
        for mount in [Mount::EyeToHand, Mount::EyeInHand] {
            let (x, y) = truth(&mut rng);
            let s = stations(mount, 6, &x, &y, (0.0, 0.0), &mut rng);
            let cal = calibrate(mount, &s).unwrap();
            let (mm, deg) = error(&cal, &x);
            assert!(mm < 1e-6 && deg < 1e-6, "{mount:?}: {mm} mm {deg}°");
            assert!(cal.translation_rms_mm < 1e-6 && cal.rotation_rms_deg < 1e-6);
        }
        let _ = PoseBo::identity();
    }

    /// The measured poses with noise (σ per axis 0.3 mm and 0.1° about the part's origin; the
    /// robot's own repeatability is far smaller): the error over 20 cells at 6, 10 and 20
    /// stations, both mounts. Measured (median / worst): eye-to-hand 0.90 / 2.36 mm and
    /// 0.095 / 0.26° at 6, 0.74 / 1.33 mm and 0.082 / 0.17° at 10, 0.41 / 0.88 mm and
    /// 0.052 / 0.11° at 20; eye-in-hand 1.05, 0.64 and 0.31 mm median. The camera's position
    /// error is mostly its rotation error times the 0.5 m to the part, so the goal (0.5 mm and
    /// 0.1°) needs about 20 stations at this noise.
    #[test]
    fn noisy_stations_recover_the_transform() {
        let mut rng = Rng::new(3);
        for mount in [Mount::EyeToHand, Mount::EyeInHand] {
            for n in [6, 10, 20] {
                let (mut mms, mut degs) = (Vec::new(), Vec::new());
                for _ in 0..20 {
                    let (x, y) = truth(&mut rng);
                    let s = stations(mount, n, &x, &y, (0.3, 0.1), &mut rng);
                    let cal = calibrate(mount, &s).unwrap();
                    let (mm, deg) = error(&cal, &x);
                    mms.push(mm);
                    degs.push(deg);
                }
                mms.sort_by(f64::total_cmp);
                degs.sort_by(f64::total_cmp);
                let (mm, deg) = (mms[10], degs[10]);
                println!(
                    "{mount:?} {n} stations: median {mm:.3} mm, {deg:.4}°; worst {:.3} mm, {:.4}°",
                    mms[19], degs[19]
                );
                if n >= 20 {
                    assert!(mm < 0.5 && deg < 0.1, "{mount:?} {n}: {mm} mm {deg}°");
                }
            }
        }
    }

    /// Two of ten stations with the part seen upside down (turned half a turn about an axis
    /// of its own): left out, and the rest give the exact transform. When no three stations
    /// agree, no calibration.
    #[test]
    fn stations_that_disagree_are_left_out() {
        let mut rng = Rng::new(5);
        for mount in [Mount::EyeToHand, Mount::EyeInHand] {
            let (x, y) = truth(&mut rng);
            let mut s = stations(mount, 10, &x, &y, (0.0, 0.0), &mut rng);
            for (i, axis) in [(3, Vector3::x()), (7, Vector3::y())] {
                let flipped = *s[i].object_in_camera.isometry()
                    * Isometry3::rotation(axis * std::f64::consts::PI);
                s[i].object_in_camera = PoseCo::from_isometry(flipped);
            }
            let cal = calibrate(mount, &s).unwrap();
            assert_eq!(cal.rejected, vec![3, 7], "{mount:?}");
            assert_eq!(cal.stations, 8);
            let (mm, deg) = error(&cal, &x);
            assert!(mm < 1e-6 && deg < 1e-6, "{mount:?}: {mm} mm {deg}°");
        }
        // Two stations agreeing at most: refused.
        let (x, y) = truth(&mut rng);
        let mut s = stations(Mount::EyeToHand, 4, &x, &y, (0.0, 0.0), &mut rng);
        for (i, st) in s.iter_mut().enumerate().skip(1) {
            let axis = [Vector3::x(), Vector3::y(), Vector3::z()][i - 1];
            st.object_in_camera = PoseCo::from_isometry(
                *st.object_in_camera.isometry() * Isometry3::rotation(axis * 2.0),
            );
        }
        assert!(matches!(
            calibrate(Mount::EyeToHand, &s),
            Err(HandEyeError::Disagree { .. })
        ));
    }

    #[test]
    fn a_saved_calibration_loads_back_and_a_bad_file_is_named() {
        let dir = std::env::temp_dir().join(format!("superpose-handeye-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(load(&dir), Ok(None), "nothing saved");
        let mut rng = Rng::new(4);
        for mount in [Mount::EyeToHand, Mount::EyeInHand] {
            let (x, y) = truth(&mut rng);
            let cal = calibrate(mount, &stations(mount, 6, &x, &y, (0.0, 0.0), &mut rng)).unwrap();
            save(&dir, &cal).unwrap();
            let back = load(&dir).unwrap().unwrap();
            assert_eq!(back.mount(), mount);
            let e = cal.camera.isometry().inverse() * back.isometry();
            assert!(e.translation.vector.norm() < 1e-12 && e.rotation.angle() < 1e-9);
        }
        // A file of the first version (eye-to-hand only, no mount).
        std::fs::write(
            dir.join(STORED),
            r#"{"camera_in_base_translation_mm": [800, -200, 1100],
                "camera_in_base_quaternion_wxyz": [0, 1, 0, 0],
                "stations": 6, "translation_rms_mm": 0.2, "rotation_rms_deg": 0.03}"#,
        )
        .unwrap();
        let CameraMount::InBase(p) = load(&dir).unwrap().unwrap() else {
            panic!("an eye-to-hand calibration");
        };
        assert!((p.translation() - Vector3::new(0.8, -0.2, 1.1)).norm() < 1e-12);
        std::fs::write(dir.join(STORED), "{").unwrap();
        let e = load(&dir).unwrap_err();
        assert!(e.contains("handeye.json"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn too_few_or_parallel_stations_are_refused() {
        let mut rng = Rng::new(2);
        let (x, y) = truth(&mut rng);
        let s = stations(Mount::EyeToHand, 2, &x, &y, (0.0, 0.0), &mut rng);
        assert_eq!(
            calibrate(Mount::EyeToHand, &s),
            Err(HandEyeError::TooFew(2))
        );
        // Turns about one axis only: the rotation about it is not observable.
        let same_axis: Vec<Station> = (0..6)
            .map(|i| {
                let co = Isometry3::from_parts(
                    Translation3::new(0.0, 0.0, 0.5),
                    so3::about_axis(&Vector3::z(), 0.3 * i as f64),
                );
                Station {
                    flange_in_base: PoseBf::from_isometry(x * co * y.inverse()),
                    object_in_camera: PoseCo::from_isometry(co),
                }
            })
            .collect();
        assert_eq!(
            calibrate(Mount::EyeToHand, &same_axis),
            Err(HandEyeError::Degenerate)
        );
    }
}
