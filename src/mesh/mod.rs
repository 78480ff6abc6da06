//! CAD models: loading (OBJ, PLY, STL), units, and the facts every stage needs (bounding box,
//! diameter, area-weighted surface samples).
//!
//! [`load`] reads a file into a [`Mesh`] in metres, in the file's own frame (never re-centred:
//! a robot grasps in the frame the user drew). Units are `mm`, `m` or `auto`; `auto` decides
//! from the extent and logs the decision, because a wrong guess is the most common user error
//! in this field. Broken, truncated or oversized files give a [`MeshError`] naming the file and
//! where it broke; no input panics.

mod obj;
pub mod ply;
pub mod primitives;
mod stl;
pub mod symmetry;

use std::fmt;
use std::path::Path;
use std::str::FromStr;
use std::sync::{Arc, OnceLock};

use nalgebra::{Point3, Vector3};
use thiserror::Error;

use crate::rng::Rng;

/// Files larger than this are refused before reading (2 GiB).
pub const MAX_FILE_BYTES: u64 = 2 << 30;
/// Meshes with more vertices than this are refused.
pub const MAX_VERTICES: usize = 20_000_000;
/// Meshes with more triangles than this are refused.
pub const MAX_TRIANGLES: usize = 40_000_000;
/// `auto` units: a file whose largest bounding-box side exceeds this many file units is taken
/// to be in millimetres, otherwise in metres. Parts this appliance sees are 5 mm to 2 m.
pub const AUTO_MM_THRESHOLD: f64 = 2.0;

/// Errors loading a mesh. Every variant names the file.
#[derive(Debug, Error)]
pub enum MeshError {
    /// The file could not be opened or read.
    #[error("mesh {path}: {error}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        error: std::io::Error,
    },
    /// The file's contents are not a valid mesh; `reason` says where it broke.
    #[error("mesh {path}: {reason}")]
    Parse {
        /// The file.
        path: String,
        /// What is wrong and where (line, byte offset, element index).
        reason: String,
    },
    /// The file type is not supported.
    #[error("mesh {path}: unsupported file type (expected .obj, .ply or .stl)")]
    Unsupported {
        /// The file.
        path: String,
    },
}

impl MeshError {
    pub(crate) fn parse(path: &Path, reason: impl Into<String>) -> Self {
        MeshError::Parse {
            path: path.display().to_string(),
            reason: reason.into(),
        }
    }
}

/// Length units of a CAD file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Units {
    /// Millimetres (BOP models, most CAD exports).
    #[serde(rename = "mm")]
    Millimetres,
    /// Metres (robotics assets, URDF meshes).
    #[serde(rename = "m")]
    Metres,
    /// Decide from the extent (see [`AUTO_MM_THRESHOLD`]) and log the decision.
    #[default]
    Auto,
}

impl Units {
    /// Metres per file unit; `None` for `Auto`.
    pub fn metres_per_unit(self) -> Option<f64> {
        match self {
            Units::Millimetres => Some(0.001),
            Units::Metres => Some(1.0),
            Units::Auto => None,
        }
    }
}

impl FromStr for Units {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "mm" => Ok(Units::Millimetres),
            "m" => Ok(Units::Metres),
            "auto" => Ok(Units::Auto),
            other => Err(format!("unknown units {other:?} (expected mm, m or auto)")),
        }
    }
}

impl fmt::Display for Units {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Units::Millimetres => "mm",
            Units::Metres => "m",
            Units::Auto => "auto",
        })
    }
}

/// An RGB texture (8-bit sRGB) sampled with OBJ's convention: `v = 0` is the bottom row.
pub type Texture = image::RgbImage;

/// Surface appearance of a group of triangles.
#[derive(Clone, Debug)]
pub struct Material {
    /// Material name in the file.
    pub name: String,
    /// Diffuse colour, linear 0..1 (OBJ `Kd`).
    pub diffuse: [f32; 3],
    /// Diffuse texture (OBJ `map_Kd`), when present and readable.
    pub texture: Option<Arc<Texture>>,
}

/// A triangle mesh in metres, in the model frame of its file.
#[derive(Clone, Debug, Default)]
pub struct Mesh {
    /// Where it came from (for messages).
    pub name: String,
    /// Vertex positions, metres.
    pub positions: Vec<Point3<f32>>,
    /// Triangles as vertex indices.
    pub triangles: Vec<[u32; 3]>,
    /// Per-vertex unit normals, when the file has them.
    pub normals: Option<Vec<Vector3<f32>>>,
    /// Per-vertex colours 0..1, when the file has them (PLY `red green blue`).
    pub colors: Option<Vec<[f32; 3]>>,
    /// Per-vertex texture coordinates, when the file has them.
    pub uvs: Option<Vec<[f32; 2]>>,
    /// Materials referenced by `triangle_material`.
    pub materials: Vec<Material>,
    /// Material index of each triangle; empty when the mesh has no materials.
    pub triangle_material: Vec<u32>,
    /// Cache of [`Mesh::diameter`]: change `positions` only before the first call.
    diameter: OnceLock<f64>,
    /// Cache of [`Mesh::is_closed`]: change `positions` or `triangles` only before the first
    /// call.
    closed: OnceLock<bool>,
}

/// A point on the surface with the normal of its triangle.
#[derive(Clone, Copy, Debug)]
pub struct SurfacePoint {
    /// Position, metres, model frame.
    pub position: Point3<f32>,
    /// Unit face normal.
    pub normal: Vector3<f32>,
}

/// Loads a mesh by extension (`.obj`, `.ply`, `.stl`, case-insensitive) and converts it to
/// metres. With [`Units::Auto`] the decision and the extent it rests on are logged at INFO.
pub fn load(path: &Path, units: Units) -> Result<Mesh, MeshError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    let size = std::fs::metadata(path)
        .map_err(|error| MeshError::Io {
            path: path.display().to_string(),
            error,
        })?
        .len();
    if size > MAX_FILE_BYTES {
        return Err(MeshError::parse(
            path,
            format!("file is {size} bytes, over the limit of {MAX_FILE_BYTES}"),
        ));
    }
    let read = || {
        std::fs::read(path).map_err(|error| MeshError::Io {
            path: path.display().to_string(),
            error,
        })
    };
    let mut mesh = match ext.as_deref() {
        Some("obj") => obj::load(path)?,
        Some("ply") => ply::parse(path, &read()?)?,
        Some("stl") => stl::parse(path, &read()?)?,
        _ => {
            return Err(MeshError::Unsupported {
                path: path.display().to_string(),
            });
        }
    };
    mesh.name = path.display().to_string();
    mesh.finish(path, units)?;
    Ok(mesh)
}

impl Mesh {
    /// Whether the surface is closed and oriented outwards: with the vertices at one position
    /// taken as one, every edge is used as often in one direction as in the other, and the
    /// enclosed volume is positive (counter-clockwise seen from outside). The back faces of
    /// such a mesh are hidden from any viewpoint outside it, so a render may skip them; a
    /// CAD file with a hole, a flipped triangle or inside-out is not. Edges used by four
    /// triangles (two sheets touching along a line, as a level of detail's clustering leaves
    /// them) are closed when two go each way.
    pub fn is_closed(&self) -> bool {
        *self.closed.get_or_init(|| {
            let mut ids = std::collections::HashMap::new();
            let weld: Vec<u32> = self
                .positions
                .iter()
                .map(|p| {
                    let next = ids.len() as u32;
                    *ids.entry(p.coords.map(f32::to_bits)).or_insert(next)
                })
                .collect();
            let mut edges = std::collections::HashMap::with_capacity(3 * self.triangles.len());
            let mut volume = 0.0;
            for t in &self.triangles {
                let v = t.map(|i| weld[i as usize]);
                for k in 0..3 {
                    *edges.entry((v[k], v[(k + 1) % 3])).or_insert(0u32) += 1;
                }
                let [a, b, c] = t.map(|i| self.positions[i as usize].coords.cast::<f64>());
                volume += a.dot(&b.cross(&c));
            }
            volume > 0.0
                && edges
                    .iter()
                    .all(|(&(a, b), &n)| a != b && edges.get(&(b, a)) == Some(&n))
        })
    }

    /// A mesh from positions (metres) and triangles, without normals, colours or materials.
    pub fn from_triangles(
        name: &str,
        positions: Vec<Point3<f32>>,
        triangles: Vec<[u32; 3]>,
    ) -> Mesh {
        Mesh {
            name: name.to_string(),
            positions,
            triangles,
            ..Default::default()
        }
    }

    /// Checks a freshly parsed mesh (in file units), converts it to metres and drops degenerate
    /// triangles (logged with their count).
    pub(crate) fn finish(&mut self, path: &Path, units: Units) -> Result<(), MeshError> {
        if self.positions.len() > MAX_VERTICES || self.triangles.len() > MAX_TRIANGLES {
            return Err(MeshError::parse(
                path,
                format!(
                    "{} vertices / {} triangles, over the limits {MAX_VERTICES} / {MAX_TRIANGLES}",
                    self.positions.len(),
                    self.triangles.len()
                ),
            ));
        }
        if let Some(i) = self
            .positions
            .iter()
            .position(|p| !p.iter().all(|c| c.is_finite()))
        {
            return Err(MeshError::parse(
                path,
                format!("vertex {i} has a non-finite coordinate"),
            ));
        }
        let n = self.positions.len() as u32;
        if let Some(t) = self
            .triangles
            .iter()
            .position(|t| t.iter().any(|&i| i >= n))
        {
            return Err(MeshError::parse(
                path,
                format!("triangle {t} refers to a vertex beyond the {n} vertices"),
            ));
        }
        let scale = match units.metres_per_unit() {
            Some(s) => s,
            None => {
                let extent = self.extent();
                let decided = if extent > AUTO_MM_THRESHOLD {
                    Units::Millimetres
                } else {
                    Units::Metres
                };
                tracing::info!(
                    mesh = %path.display(),
                    "units auto: largest extent {extent:.4} file units → {} ({}); set units explicitly if this is wrong",
                    decided,
                    if decided == Units::Millimetres {
                        format!("{extent:.1} mm part")
                    } else {
                        format!("{:.1} mm part", extent * 1000.0)
                    },
                );
                decided
                    .metres_per_unit()
                    .expect("decided units are concrete")
            }
        };
        if scale != 1.0 {
            for p in &mut self.positions {
                *p = (p.coords * scale as f32).into();
            }
        }
        let before = self.triangles.len();
        let keep: Vec<bool> = (0..before).map(|t| self.triangle_area(t) > 0.0).collect();
        if keep.iter().any(|k| !k) {
            let mut idx = 0;
            self.triangles.retain(|_| {
                idx += 1;
                keep[idx - 1]
            });
            if !self.triangle_material.is_empty() {
                let mut idx = 0;
                self.triangle_material.retain(|_| {
                    idx += 1;
                    keep[idx - 1]
                });
            }
            tracing::warn!(
                mesh = %path.display(),
                "dropped {} degenerate (zero-area) triangles of {before}",
                before - self.triangles.len()
            );
        }
        if self.triangles.is_empty() {
            return Err(MeshError::parse(
                path,
                "the mesh has no triangles with area",
            ));
        }
        Ok(())
    }

    /// Axis-aligned bounding box `(min, max)`, metres.
    pub fn bbox(&self) -> (Point3<f64>, Point3<f64>) {
        let mut lo = Point3::from([f64::INFINITY; 3]);
        let mut hi = Point3::from([f64::NEG_INFINITY; 3]);
        for p in &self.positions {
            for i in 0..3 {
                lo[i] = lo[i].min(p[i] as f64);
                hi[i] = hi[i].max(p[i] as f64);
            }
        }
        (lo, hi)
    }

    /// Centre of the bounding box, model frame, metres.
    pub fn bbox_center(&self) -> Point3<f64> {
        let (lo, hi) = self.bbox();
        nalgebra::center(&lo, &hi)
    }

    /// The thinnest extent, metres: the smallest side of the bounding box (a gear's face
    /// width, lying in its CAD frame as usual; an upper bound for a part turned in its file).
    pub fn thickness(&self) -> f64 {
        let (lo, hi) = self.bbox();
        (hi - lo).min()
    }

    /// Radius of the sphere about the bounding-box centre that holds every vertex, metres.
    pub fn radius(&self) -> f64 {
        let c = self.bbox_center();
        self.positions
            .iter()
            .map(|p| (p.cast::<f64>() - c).norm())
            .fold(0.0, f64::max)
    }

    /// Largest side of the bounding box.
    pub fn extent(&self) -> f64 {
        let (lo, hi) = self.bbox();
        (hi - lo).max()
    }

    /// The diameter: the largest distance between two points of the surface, metres.
    ///
    /// That maximum is reached at two vertices, so it is computed exactly over vertex pairs.
    /// To avoid the full O(n²) scan, a lower bound `L` comes first from the extreme vertices
    /// along 642 directions; a vertex can only be in a pair longer than `L` if it lies at least
    /// `L − r_max` from the bounding-box centre, and only those vertices are compared, in
    /// decreasing distance from the centre with an early exit. Cached after the first call.
    pub fn diameter(&self) -> f64 {
        *self
            .diameter
            .get_or_init(|| exact_diameter(&self.positions))
    }

    /// Area of triangle `t`, square metres.
    pub fn triangle_area(&self, t: usize) -> f64 {
        let [a, b, c] = self.corners(t);
        0.5 * (b - a).cross(&(c - a)).norm()
    }

    /// Unit normal of triangle `t` by the right-hand rule (zero for a degenerate one).
    pub fn face_normal(&self, t: usize) -> Vector3<f64> {
        let [a, b, c] = self.corners(t);
        (b - a)
            .cross(&(c - a))
            .try_normalize(0.0)
            .unwrap_or_else(Vector3::zeros)
    }

    fn corners(&self, t: usize) -> [Point3<f64>; 3] {
        self.triangles[t].map(|i| self.positions[i as usize].cast::<f64>())
    }

    /// A coarser copy for rendering small images: vertices are clustered on a grid of
    /// `cell_m` (each cluster becomes its first vertex), triangles that collapse are dropped,
    /// normals, colours and texture coordinates follow their kept vertex. With `cell_m` below
    /// half a pixel at the rendering scale the silhouette and depth stay within a pixel and
    /// `cell_m` of the original. Materials are kept; the frame and units do not change.
    pub fn clustered(&self, cell_m: f64) -> Mesh {
        use std::collections::HashMap;
        let mut cell_of: HashMap<(i64, i64, i64), u32> = HashMap::new();
        let mut remap = Vec::with_capacity(self.positions.len());
        let mut keep = Vec::new();
        for (i, p) in self.positions.iter().enumerate() {
            let key = (
                (p.x as f64 / cell_m).floor() as i64,
                (p.y as f64 / cell_m).floor() as i64,
                (p.z as f64 / cell_m).floor() as i64,
            );
            let next = keep.len() as u32;
            let id = *cell_of.entry(key).or_insert(next);
            if id == next {
                keep.push(i);
            }
            remap.push(id);
        }
        let mut out = Mesh {
            name: format!("{} (clustered {:.2} mm)", self.name, cell_m * 1e3),
            positions: keep.iter().map(|&i| self.positions[i]).collect(),
            normals: self
                .normals
                .as_ref()
                .map(|n| keep.iter().map(|&i| n[i]).collect()),
            colors: self
                .colors
                .as_ref()
                .map(|c| keep.iter().map(|&i| c[i]).collect()),
            uvs: self
                .uvs
                .as_ref()
                .map(|u| keep.iter().map(|&i| u[i]).collect()),
            materials: self.materials.clone(),
            ..Default::default()
        };
        for (t, tri) in self.triangles.iter().enumerate() {
            let [a, b, c] = tri.map(|v| remap[v as usize]);
            if a != b && b != c && a != c {
                out.triangles.push([a, b, c]);
                if let Some(&m) = self.triangle_material.get(t) {
                    out.triangle_material.push(m);
                }
            }
        }
        out
    }

    /// Total surface area, square metres.
    pub fn surface_area(&self) -> f64 {
        (0..self.triangles.len())
            .map(|t| self.triangle_area(t))
            .sum()
    }

    /// The surface's centroid (area-weighted, exact: it does not depend on how the surface is
    /// tessellated, and a symmetry axis of the surface passes through it).
    pub fn surface_centroid(&self) -> Point3<f64> {
        let (mut sum, mut area) = (Vector3::zeros(), 0.0);
        for t in 0..self.triangles.len() {
            let [a, b, c] = self.corners(t);
            let w = self.triangle_area(t);
            sum += w * (a.coords + b.coords + c.coords) / 3.0;
            area += w;
        }
        if area > 0.0 {
            Point3::from(sum / area)
        } else {
            self.bbox_center()
        }
    }

    /// `n` points drawn uniformly over the surface (triangles chosen by area), reproducibly
    /// from `seed`.
    pub fn sample_surface(&self, n: usize, seed: u64) -> Vec<SurfacePoint> {
        let mut cumulative = Vec::with_capacity(self.triangles.len());
        let mut total = 0.0;
        for t in 0..self.triangles.len() {
            total += self.triangle_area(t);
            cumulative.push(total);
        }
        let mut rng = Rng::new(seed);
        (0..n)
            .map(|_| {
                let target = rng.uniform() * total;
                let t = cumulative
                    .partition_point(|&c| c <= target)
                    .min(cumulative.len() - 1);
                let [a, b, c] = self.corners(t);
                let (r1, r2) = (rng.uniform().sqrt(), rng.uniform());
                let p = a.coords * (1.0 - r1) + b.coords * (r1 * (1.0 - r2)) + c.coords * (r1 * r2);
                SurfacePoint {
                    position: Point3::from(p).cast(),
                    normal: self.face_normal(t).cast(),
                }
            })
            .collect()
    }
}

fn exact_diameter(points: &[Point3<f32>]) -> f64 {
    if points.len() < 2 {
        return 0.0;
    }
    let pts: Vec<Point3<f64>> = points.iter().map(|p| p.cast()).collect();
    // Lower bound from extreme vertices along well-spread directions (golden-spiral sphere).
    let dirs = 642;
    let mut extremes = Vec::with_capacity(2 * dirs);
    for i in 0..dirs {
        let z = 1.0 - (i as f64 + 0.5) * 2.0 / dirs as f64;
        let r = (1.0 - z * z).sqrt();
        let phi = i as f64 * std::f64::consts::PI * (3.0 - 5f64.sqrt());
        let d = Vector3::new(r * phi.cos(), r * phi.sin(), z);
        let (mut imin, mut imax) = (0, 0);
        let (mut vmin, mut vmax) = (f64::INFINITY, f64::NEG_INFINITY);
        for (j, p) in pts.iter().enumerate() {
            let v = p.coords.dot(&d);
            if v < vmin {
                (vmin, imin) = (v, j);
            }
            if v > vmax {
                (vmax, imax) = (v, j);
            }
        }
        extremes.push(imin);
        extremes.push(imax);
    }
    extremes.sort_unstable();
    extremes.dedup();
    let mut best2 = 0.0f64;
    for (a, &i) in extremes.iter().enumerate() {
        for &j in &extremes[a + 1..] {
            best2 = best2.max((pts[i] - pts[j]).norm_squared());
        }
    }
    // Exact pass over the vertices that can still beat the bound.
    let mut lo = pts[0];
    let mut hi = pts[0];
    for p in &pts {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    let c = nalgebra::center(&lo, &hi);
    let mut by_radius: Vec<(f64, usize)> = pts
        .iter()
        .enumerate()
        .map(|(i, p)| ((p - c).norm(), i))
        .collect();
    by_radius.sort_unstable_by(|a, b| b.0.total_cmp(&a.0));
    let r_max = by_radius[0].0;
    let cutoff = best2.sqrt() - r_max;
    let candidates: Vec<(f64, usize)> = by_radius
        .into_iter()
        .filter(|&(r, _)| r >= cutoff)
        .collect();
    for (a, &(ra, i)) in candidates.iter().enumerate() {
        if 2.0 * ra <= best2.sqrt() {
            break;
        }
        for &(rb, j) in &candidates[a + 1..] {
            if ra + rb <= best2.sqrt() {
                break;
            }
            best2 = best2.max((pts[i] - pts[j]).norm_squared());
        }
    }
    best2.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute_diameter(p: &[Point3<f32>]) -> f64 {
        let mut best = 0.0f64;
        for a in p {
            for b in p {
                best = best.max((a.cast::<f64>() - b.cast::<f64>()).norm());
            }
        }
        best
    }

    /// A closed, outward mesh is closed however its vertices are split (here every triangle
    /// with its own three, as an OBJ's seams have them); a hole, a flipped triangle or the
    /// whole mesh inside-out is not.
    #[test]
    fn a_closed_outward_surface_is_told_from_a_holed_flipped_or_inside_out_one() {
        let sphere = primitives::icosphere(2, 0.01);
        let split = Mesh::from_triangles(
            "split",
            sphere
                .triangles
                .iter()
                .flat_map(|t| t.map(|i| sphere.positions[i as usize]))
                .collect(),
            (0..sphere.triangles.len() as u32)
                .map(|t| [3 * t, 3 * t + 1, 3 * t + 2])
                .collect(),
        );
        for closed in [primitives::cuboid([0.02, 0.03, 0.01]), sphere, split] {
            // The variants are cloned before `closed` caches its answer.
            let mut holed = closed.clone();
            holed.triangles.pop();
            let mut flipped = closed.clone();
            flipped.triangles[0].swap(1, 2);
            let mut inside_out = closed.clone();
            inside_out.triangles.iter_mut().for_each(|t| t.swap(1, 2));
            assert!(closed.is_closed(), "{}", closed.name);
            assert!(!holed.is_closed(), "{}", closed.name);
            assert!(!flipped.is_closed(), "{}", closed.name);
            assert!(!inside_out.is_closed(), "{}", closed.name);
        }
        // Two boxes touching along an edge (four triangles on it, two each way) are closed.
        let cube = primitives::cuboid([1.0, 1.0, 1.0]);
        let n = cube.positions.len() as u32;
        let touching = Mesh::from_triangles(
            "touching",
            cube.positions
                .iter()
                .copied()
                .chain(
                    cube.positions
                        .iter()
                        .map(|p| p + Vector3::new(1.0, 1.0, 0.0)),
                )
                .collect(),
            cube.triangles
                .iter()
                .copied()
                .chain(cube.triangles.iter().map(|t| t.map(|i| i + n)))
                .collect(),
        );
        assert!(touching.is_closed());
    }

    #[test]
    fn diameter_matches_brute_force_on_random_clouds() {
        let mut rng = Rng::new(11);
        for trial in 0..20 {
            let n = 50 + trial * 20;
            let pts: Vec<Point3<f32>> = (0..n)
                .map(|_| {
                    Point3::new(
                        rng.range(-1.0, 1.0) as f32,
                        rng.range(-0.3, 0.3) as f32,
                        rng.range(-0.5, 2.0) as f32,
                    )
                })
                .collect();
            let d = exact_diameter(&pts);
            assert!((d - brute_diameter(&pts)).abs() < 1e-9, "trial {trial}");
        }
    }

    #[test]
    fn sampling_is_seeded_and_on_the_surface() {
        let mesh = Mesh {
            positions: vec![
                Point3::new(0.0, 0.0, 0.0),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(0.0, 1.0, 0.0),
                Point3::new(0.0, 0.0, 1.0),
            ],
            triangles: vec![[0, 1, 2], [0, 1, 3]],
            ..Default::default()
        };
        let a = mesh.sample_surface(1000, 5);
        let b = mesh.sample_surface(1000, 5);
        assert!(a.iter().zip(&b).all(|(x, y)| x.position == y.position));
        assert!(
            a.iter()
                .all(|s| s.position.y.abs() < 1e-7 || s.position.z.abs() < 1e-7)
        );
        // Equal areas → about half the points on each triangle.
        let on_first = a.iter().filter(|s| s.position.z.abs() < 1e-7).count();
        assert!((400..600).contains(&on_first), "{on_first}");
    }
}
