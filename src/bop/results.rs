//! BOP19 results CSV: `scene_id,im_id,obj_id,score,R,t,time`, R row-major and t in mm, both
//! space-separated, time in seconds; one row per published pose.

use std::fmt::Write as _;
use std::path::Path;

use super::BopError;
use crate::atomic::write_atomic;
use crate::geometry::PoseCo;

/// One row of a BOP19 results file.
#[derive(Clone, Debug, PartialEq)]
pub struct ResultRow {
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// Object id.
    pub obj_id: u32,
    /// Confidence.
    pub score: f64,
    /// Object-to-camera pose (metres inside; mm in the file).
    pub pose: PoseCo,
    /// Processing time for the image, seconds.
    pub time_s: f64,
}

const HEADER: &str = "scene_id,im_id,obj_id,score,R,t,time";

/// Writes rows as a BOP19 CSV file, atomically.
pub fn write_results(path: &Path, rows: &[ResultRow]) -> Result<(), BopError> {
    let mut s = String::with_capacity(64 + rows.len() * 200);
    s.push_str(HEADER);
    s.push('\n');
    for r in rows {
        let (m, t) = super::pose_to_bop(&r.pose);
        let rot: Vec<String> = m.iter().map(|v| format!("{v}")).collect();
        let _ = writeln!(
            s,
            "{},{},{},{},{},{} {} {},{}",
            r.scene_id,
            r.im_id,
            r.obj_id,
            r.score,
            rot.join(" "),
            t[0],
            t[1],
            t[2],
            r.time_s
        );
    }
    write_atomic(path, s.as_bytes()).map_err(|e| BopError::io(path, e))
}

/// Reads a BOP19 CSV file; errors name the line.
pub fn read_results(path: &Path) -> Result<Vec<ResultRow>, BopError> {
    let text = std::fs::read_to_string(path).map_err(|e| BopError::io(path, e))?;
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || (i == 0 && line.starts_with("scene_id")) {
            continue;
        }
        let fail = |what: &str| BopError::format(path, format!("line {}: {what}", i + 1));
        let cols: Vec<&str> = line.split(',').collect();
        if cols.len() != 7 {
            return Err(fail(&format!("expected 7 columns, found {}", cols.len())));
        }
        let int = |s: &str, name: &str| {
            s.trim()
                .parse::<u32>()
                .map_err(|_| fail(&format!("{name} {s:?} is not an id")))
        };
        let nums = |s: &str, n: usize, name: &str| -> Result<Vec<f64>, BopError> {
            let v: Result<Vec<f64>, _> = s.split_whitespace().map(str::parse::<f64>).collect();
            match v {
                Ok(v) if v.len() == n && v.iter().all(|x| x.is_finite()) => Ok(v),
                _ => Err(fail(&format!("{name} needs {n} finite numbers"))),
            }
        };
        let r = nums(cols[4], 9, "R")?;
        let t = nums(cols[5], 3, "t")?;
        rows.push(ResultRow {
            scene_id: int(cols[0], "scene_id")?,
            im_id: int(cols[1], "im_id")?,
            obj_id: int(cols[2], "obj_id")?,
            score: nums(cols[3], 1, "score")?[0],
            pose: super::pose_from_bop(
                &r.try_into().expect("nine numbers"),
                &t.try_into().expect("three numbers"),
            ),
            time_s: nums(cols[6], 1, "time")?[0],
        });
    }
    Ok(rows)
}
