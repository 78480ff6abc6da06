//! STL, ASCII and binary. Vertices are welded where their coordinates are bit-identical, so the
//! result is an indexed mesh like the other formats.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::Point3;

use super::{MAX_TRIANGLES, Mesh, MeshError};

pub(crate) fn parse(path: &Path, bytes: &[u8]) -> Result<Mesh, MeshError> {
    let err = |reason: String| MeshError::parse(path, reason);
    let mut welder = Welder::default();
    if bytes.len() >= 84 {
        let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
        let expected = 84usize.saturating_add(n.saturating_mul(50));
        let looks_ascii = bytes.trim_ascii_start().starts_with(b"solid") && expected != bytes.len();
        if !looks_ascii {
            if expected != bytes.len() {
                return Err(err(format!(
                    "binary STL declares {n} triangles ({expected} bytes) but the file has {} bytes (truncated?)",
                    bytes.len()
                )));
            }
            if n > MAX_TRIANGLES {
                return Err(err(format!(
                    "{n} triangles, over the limit {MAX_TRIANGLES}"
                )));
            }
            for t in 0..n {
                let rec = &bytes[84 + 50 * t..84 + 50 * t + 50];
                let mut tri = [0u32; 3];
                for (k, v) in tri.iter_mut().enumerate() {
                    let f = |o: usize| {
                        let o = 12 + 12 * k + o;
                        f32::from_le_bytes([rec[o], rec[o + 1], rec[o + 2], rec[o + 3]])
                    };
                    *v = welder.add(Point3::new(f(0), f(4), f(8)));
                }
                welder.mesh.triangles.push(tri);
            }
            return Ok(welder.mesh);
        }
    }
    let text = std::str::from_utf8(bytes).map_err(|e| {
        err(format!(
            "not a binary STL and not text at byte {}",
            e.valid_up_to()
        ))
    })?;
    if !text.trim_start().starts_with("solid") {
        return Err(err(
            "not an STL file (no 'solid' at the start, wrong size for binary)".into(),
        ));
    }
    let mut corners = Vec::with_capacity(3);
    for (i, line) in text.lines().enumerate() {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.first().copied() {
            Some("vertex") => {
                if words.len() != 4 {
                    return Err(err(format!("line {}: 'vertex' needs 3 coordinates", i + 1)));
                }
                let mut p = [0f32; 3];
                for k in 0..3 {
                    p[k] = words[k + 1].parse().map_err(|_| {
                        err(format!(
                            "line {}: {:?} is not a number",
                            i + 1,
                            words[k + 1]
                        ))
                    })?;
                }
                if corners.len() == 3 {
                    return Err(err(format!(
                        "line {}: a facet has more than 3 vertices",
                        i + 1
                    )));
                }
                corners.push(welder.add(Point3::from(p)));
            }
            Some("endloop") => {
                if corners.len() != 3 {
                    return Err(err(format!(
                        "line {}: a facet has {} vertices, expected 3",
                        i + 1,
                        corners.len()
                    )));
                }
                welder
                    .mesh
                    .triangles
                    .push([corners[0], corners[1], corners[2]]);
                corners.clear();
            }
            Some("solid" | "facet" | "outer" | "endfacet" | "endsolid") | None => {}
            Some(other) => {
                return Err(err(format!("line {}: unexpected keyword {other:?}", i + 1)));
            }
        }
    }
    if !corners.is_empty() {
        return Err(err("file ends inside a facet (truncated?)".into()));
    }
    Ok(welder.mesh)
}

#[derive(Default)]
struct Welder {
    mesh: Mesh,
    index: HashMap<[u32; 3], u32>,
}

impl Welder {
    fn add(&mut self, p: Point3<f32>) -> u32 {
        let key = [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()];
        *self.index.entry(key).or_insert_with(|| {
            self.mesh.positions.push(p);
            self.mesh.positions.len() as u32 - 1
        })
    }
}
