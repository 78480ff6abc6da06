//! Wavefront OBJ through tobj, with MTL diffuse colours and `map_Kd` textures.
//!
//! tobj reports what broke but not where, so the reader is wrapped in a line counter and the
//! error names the line tobj stopped at. A missing MTL or texture is logged and the mesh keeps
//! its flat colour: meshes often travel without their textures.

use std::cell::Cell;
use std::io::{BufRead, BufReader, Read};
use std::path::Path;
use std::rc::Rc;
use std::sync::Arc;

use nalgebra::{Point3, Vector3};

use super::{Material, Mesh, MeshError};

struct LineCounter<R> {
    inner: R,
    lines: Rc<Cell<usize>>,
}

impl<R: BufRead> Read for LineCounter<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.lines
            .set(self.lines.get() + buf[..n].iter().filter(|&&b| b == b'\n').count());
        Ok(n)
    }
}

impl<R: BufRead> BufRead for LineCounter<R> {
    fn fill_buf(&mut self) -> std::io::Result<&[u8]> {
        self.inner.fill_buf()
    }
    fn consume(&mut self, amt: usize) {
        if let Ok(buf) = self.inner.fill_buf() {
            let n = buf[..amt.min(buf.len())]
                .iter()
                .filter(|&&b| b == b'\n')
                .count();
            self.lines.set(self.lines.get() + n);
        }
        self.inner.consume(amt)
    }
}

pub(crate) fn load(path: &Path) -> Result<Mesh, MeshError> {
    let file = std::fs::File::open(path).map_err(|error| MeshError::Io {
        path: path.display().to_string(),
        error,
    })?;
    let lines = Rc::new(Cell::new(0));
    let mut reader = LineCounter {
        inner: BufReader::new(file),
        lines: lines.clone(),
    };
    let dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
    let options = tobj::LoadOptions {
        single_index: true,
        triangulate: true,
        ignore_points: true,
        ignore_lines: true,
    };
    let (models, materials) =
        tobj::load_obj_buf(&mut reader, &options, |mtl| {
            let named = dir.join(mtl);
            // Exported assets are often renamed without their `mtllib` line: fall back to the
            // MTL file named like the OBJ.
            let beside = path.with_extension("mtl");
            if !named.exists() && beside.exists() {
                tracing::warn!(mesh = %path.display(), "mtllib {} not found; using {}", mtl.display(), beside.display());
                return tobj::load_mtl(beside);
            }
            tobj::load_mtl(named)
        })
            .map_err(|e| MeshError::parse(path, format!("line {}: {e}", lines.get() + 1)))?;
    let materials = materials.unwrap_or_else(|e| {
        tracing::warn!(mesh = %path.display(), "materials not loaded ({e}); using flat grey");
        Vec::new()
    });

    let mut mesh = Mesh::default();
    let mut normals = Vec::new();
    let mut uvs = Vec::new();
    let mut colors = Vec::new();
    let all_normals = models
        .iter()
        .all(|m| m.mesh.normals.len() == m.mesh.positions.len());
    let all_uvs = models
        .iter()
        .all(|m| m.mesh.texcoords.len() / 2 == m.mesh.positions.len() / 3);
    let all_colors = models.iter().all(|m| {
        !m.mesh.vertex_color.is_empty() && m.mesh.vertex_color.len() == m.mesh.positions.len()
    });
    for model in &models {
        let m = &model.mesh;
        let base = mesh.positions.len() as u32;
        if m.indices.len() % 3 != 0 {
            return Err(MeshError::parse(
                path,
                format!(
                    "object {:?}: index count is not a multiple of 3",
                    model.name
                ),
            ));
        }
        mesh.positions.extend(
            m.positions
                .chunks_exact(3)
                .map(|p| Point3::new(p[0], p[1], p[2])),
        );
        if all_normals {
            normals.extend(m.normals.chunks_exact(3).map(|n| {
                Vector3::new(n[0], n[1], n[2])
                    .try_normalize(0.0)
                    .unwrap_or_else(Vector3::zeros)
            }));
        }
        if all_uvs {
            uvs.extend(m.texcoords.chunks_exact(2).map(|t| [t[0], t[1]]));
        }
        if all_colors {
            colors.extend(m.vertex_color.chunks_exact(3).map(|c| [c[0], c[1], c[2]]));
        }
        let material = m.material_id.unwrap_or(usize::MAX);
        for t in m.indices.chunks_exact(3) {
            mesh.triangles.push([base + t[0], base + t[1], base + t[2]]);
            mesh.triangle_material.push(material as u32);
        }
    }
    if all_normals && !normals.is_empty() {
        mesh.normals = Some(normals);
    }
    if all_uvs && !uvs.is_empty() {
        mesh.uvs = Some(uvs);
    }
    if all_colors && !colors.is_empty() {
        mesh.colors = Some(colors);
    }
    mesh.materials = materials
        .iter()
        .map(|m| Material {
            name: m.name.clone(),
            diffuse: m.diffuse.unwrap_or([0.7, 0.7, 0.7]),
            texture: m
                .diffuse_texture
                .as_ref()
                .and_then(|t| load_texture(path, &path.parent().unwrap_or(Path::new(".")).join(t))),
        })
        .collect();
    // Triangles without a material (or with an index tobj could not resolve) use a default.
    let n_materials = mesh.materials.len() as u32;
    if mesh.triangle_material.iter().any(|&m| m >= n_materials) {
        mesh.materials.push(Material {
            name: "default".into(),
            diffuse: [0.7, 0.7, 0.7],
            texture: None,
        });
        for m in &mut mesh.triangle_material {
            if *m >= n_materials {
                *m = n_materials;
            }
        }
    }
    Ok(mesh)
}

fn load_texture(mesh: &Path, file: &Path) -> Option<Arc<super::Texture>> {
    match crate::imaging::read_rgb(file) {
        Ok(img) => Some(Arc::new(img)),
        Err(e) => {
            tracing::warn!(mesh = %mesh.display(), "texture not loaded ({e}); using the material colour");
            None
        }
    }
}
