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

use crate::geometry::so3;
use crate::geometry::{PoseBc, PoseBf, PoseCo, PoseFc};

/// Where the camera is mounted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mount {
    /// Fixed above the cell; the robot holds the part.
    EyeToHand,
    /// On the robot's flange; the part lies fixed.
    EyeInHand,
}

/// One station: the robot's flange pose and the part's pose the appliance measured there.
#[derive(Clone, Copy, Debug)]
pub struct Station {
    /// The flange in the base, as the robot reports it.
    pub flange_in_base: PoseBf,
    /// The part in the camera, as the appliance measured it.
    pub object_in_camera: PoseCo,
}

/// The calibrated camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CameraMount {
    /// Eye-to-hand: the camera in the robot's base.
    InBase(PoseBc),
    /// Eye-in-hand: the camera in the flange.
    InFlange(PoseFc),
}

/// A calibration and how well it explains the stations.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Calibration {
    /// The camera's pose.
    pub camera: CameraMount,
    /// Stations used.
    pub stations: usize,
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
    let x0 = park_martin(&p, &q)?;
    let (x, y) = refine(&p, &q, x0);
    let (rotation_rms_deg, translation_rms_mm) = spread(&p, &q, &x, &y);
    let camera = match mount {
        Mount::EyeToHand => CameraMount::InBase(PoseBc::from_isometry(x)),
        Mount::EyeInHand => CameraMount::InFlange(PoseFc::from_isometry(x)),
    };
    Ok(Calibration {
        camera,
        stations: stations.len(),
        rotation_rms_deg,
        translation_rms_mm,
    })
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

/// The file in the state folder that holds the saved eye-to-hand calibration.
pub const STORED: &str = "handeye.json";

#[derive(serde::Serialize, serde::Deserialize)]
struct Stored {
    camera_in_base_translation_mm: [f64; 3],
    camera_in_base_quaternion_wxyz: [f64; 4],
    stations: usize,
    translation_rms_mm: f64,
    rotation_rms_deg: f64,
}

/// Saves an eye-to-hand calibration atomically as `dir/handeye.json` (the previous one stays
/// whole if this fails).
pub fn save(dir: &std::path::Path, cal: &Calibration) -> Result<(), String> {
    let CameraMount::InBase(pose) = cal.camera else {
        return Err("only an eye-to-hand calibration is stored".into());
    };
    let (t, q) = (pose.translation() * 1e3, pose.rotation());
    let stored = Stored {
        camera_in_base_translation_mm: [t.x, t.y, t.z],
        camera_in_base_quaternion_wxyz: [q.w, q.i, q.j, q.k],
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

/// The camera's pose in the base saved in `dir` (`None` when nothing is saved there).
pub fn load(dir: &std::path::Path) -> Result<Option<PoseBc>, String> {
    let path = dir.join(STORED);
    let text = match std::fs::read(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(format!("{}: {e}", path.display())),
    };
    let s: Stored =
        serde_json::from_slice(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    let [w, x, y, z] = s.camera_in_base_quaternion_wxyz;
    let q = nalgebra::Quaternion::new(w, x, y, z);
    let t = s.camera_in_base_translation_mm;
    if (q.norm() - 1.0).abs() > 1e-3 || t.iter().any(|v| !v.is_finite()) {
        return Err(format!("{}: not a pose", path.display()));
    }
    Ok(Some(PoseBc::from_parts(
        UnitQuaternion::from_quaternion(q),
        Vector3::new(t[0], t[1], t[2]) * 1e-3,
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
        let got = match cal.camera {
            CameraMount::InBase(p) => *p.isometry(),
            CameraMount::InFlange(p) => *p.isometry(),
        };
        let e = x.inverse() * got;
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

    #[test]
    fn a_saved_calibration_loads_back_and_a_bad_file_is_named() {
        let dir = std::env::temp_dir().join(format!("superpose-handeye-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(load(&dir), Ok(None), "nothing saved");
        let mut rng = Rng::new(4);
        let (x, y) = truth(&mut rng);
        let cal = calibrate(
            Mount::EyeToHand,
            &stations(Mount::EyeToHand, 6, &x, &y, (0.0, 0.0), &mut rng),
        )
        .unwrap();
        save(&dir, &cal).unwrap();
        let back = load(&dir).unwrap().unwrap();
        let (mm, deg) = error(&cal, back.isometry());
        assert!(mm < 1e-9 && deg < 1e-9, "{mm} mm {deg}°");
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
