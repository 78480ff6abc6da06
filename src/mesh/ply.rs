//! PLY: ASCII and binary little-endian, as BOP ships its models (vertex positions, normals,
//! colours and texture coordinates; polygon faces, fan-triangulated), and a writer for the
//! simulator's BOP `models/` folder.

use std::io::Write;
use std::path::Path;

use nalgebra::{Point3, Vector3};

use super::{MAX_TRIANGLES, MAX_VERTICES, Mesh, MeshError};

#[derive(Clone, Copy, Debug, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Scalar> {
        Some(match s {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn is_float(self) -> bool {
        matches!(self, Scalar::F32 | Scalar::F64)
    }
}

#[derive(Debug)]
enum Property {
    Scalar {
        name: String,
        ty: Scalar,
    },
    List {
        name: String,
        count: Scalar,
        item: Scalar,
    },
}

#[derive(Debug)]
struct Element {
    name: String,
    count: usize,
    properties: Vec<Property>,
}

#[derive(PartialEq)]
enum Format {
    Ascii,
    BinaryLittleEndian,
}

/// Where the values of one element instance come from.
trait Values {
    fn scalar(&mut self, ty: Scalar) -> Result<f64, String>;
}

struct Binary<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl Values for Binary<'_> {
    fn scalar(&mut self, ty: Scalar) -> Result<f64, String> {
        let n = ty.size();
        let b = self
            .bytes
            .get(self.pos..self.pos + n)
            .ok_or_else(|| format!("truncated at byte {} (file ends)", self.pos))?;
        self.pos += n;
        Ok(match ty {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::I32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::F64 => f64::from_le_bytes(b.try_into().expect("8 bytes")),
        })
    }
}

struct Ascii<'a> {
    tokens: std::str::SplitAsciiWhitespace<'a>,
    line: usize,
}

impl Values for Ascii<'_> {
    fn scalar(&mut self, _ty: Scalar) -> Result<f64, String> {
        let tok = self
            .tokens
            .next()
            .ok_or_else(|| format!("line {}: too few values", self.line))?;
        tok.parse::<f64>()
            .map_err(|_| format!("line {}: {tok:?} is not a number", self.line))
    }
}

/// Parses a PLY file already read into memory.
pub(crate) fn parse(path: &Path, bytes: &[u8]) -> Result<Mesh, MeshError> {
    let err = |reason: String| MeshError::parse(path, reason);
    let (elements, format, body_start, header_lines) = parse_header(bytes).map_err(err)?;
    let body = &bytes[body_start..];

    let mut mesh = Mesh::default();
    let mut normals = Vec::new();
    let mut colors = Vec::new();
    let mut uvs = Vec::new();
    let (mut has_normals, mut has_colors, mut has_uvs) = (false, false, false);

    // Guard allocations: every instance needs at least one byte (binary) or two (ASCII).
    let min_bytes: usize = elements
        .iter()
        .map(|e| {
            e.count
                .saturating_mul(if format == Format::Ascii { 2 } else { 1 })
        })
        .fold(0usize, |a, b| a.saturating_add(b));
    if min_bytes > body.len().saturating_add(1) {
        return Err(err(format!(
            "header declares {} elements but only {} bytes follow the header (truncated?)",
            elements.iter().map(|e| e.count).sum::<usize>(),
            body.len()
        )));
    }

    let text;
    let mut ascii_lines = None;
    if format == Format::Ascii {
        text = std::str::from_utf8(body).map_err(|e| {
            err(format!(
                "byte {} after the header is not text (ASCII PLY)",
                body_start + e.valid_up_to()
            ))
        })?;
        ascii_lines = Some(
            text.lines()
                .enumerate()
                .map(|(i, l)| (i + header_lines + 1, l))
                .filter(|(_, l)| !l.trim().is_empty()),
        );
    }
    let mut binary = Binary {
        bytes,
        pos: body_start,
    };

    for element in &elements {
        let is_vertex = element.name == "vertex";
        let is_face = element.name == "face";
        if is_vertex {
            if element.count > MAX_VERTICES {
                return Err(err(format!(
                    "{} vertices, over the limit {MAX_VERTICES}",
                    element.count
                )));
            }
            has_normals = ["nx", "ny", "nz"].iter().all(|n| has_prop(element, n));
            has_colors = ["red", "green", "blue"]
                .iter()
                .all(|n| has_prop(element, n));
            has_uvs = (has_prop(element, "texture_u") && has_prop(element, "texture_v"))
                || (has_prop(element, "s") && has_prop(element, "t"))
                || (has_prop(element, "u") && has_prop(element, "v"));
            mesh.positions.reserve(element.count);
        }
        if is_face && element.count > MAX_TRIANGLES {
            return Err(err(format!(
                "{} faces, over the limit {MAX_TRIANGLES}",
                element.count
            )));
        }
        for index in 0..element.count {
            let mut ascii_values;
            let values: &mut dyn Values = match ascii_lines.as_mut() {
                Some(lines) => {
                    let (line, content) = lines.next().ok_or_else(|| {
                        err(format!(
                            "file ends before {} {index} of {} (truncated?)",
                            element.name, element.count
                        ))
                    })?;
                    ascii_values = Ascii {
                        tokens: content.split_ascii_whitespace(),
                        line,
                    };
                    &mut ascii_values
                }
                None => &mut binary,
            };
            let mut p = [0.0f64; 3];
            let mut n = [0.0f64; 3];
            let mut c = [0.0f64; 3];
            let mut uv = [0.0f64; 2];
            for prop in &element.properties {
                match prop {
                    Property::Scalar { name, ty } => {
                        let v = values
                            .scalar(*ty)
                            .map_err(|e| err(format!("{} {index}: {e}", element.name)))?;
                        if is_vertex {
                            let color_scale = if ty.is_float() { 1.0 } else { 1.0 / 255.0 };
                            match name.as_str() {
                                "x" => p[0] = v,
                                "y" => p[1] = v,
                                "z" => p[2] = v,
                                "nx" => n[0] = v,
                                "ny" => n[1] = v,
                                "nz" => n[2] = v,
                                "red" => c[0] = v * color_scale,
                                "green" => c[1] = v * color_scale,
                                "blue" => c[2] = v * color_scale,
                                "texture_u" | "s" | "u" => uv[0] = v,
                                "texture_v" | "t" | "v" => uv[1] = v,
                                _ => {}
                            }
                        }
                    }
                    Property::List { name, count, item } => {
                        let len = values
                            .scalar(*count)
                            .map_err(|e| err(format!("{} {index}: {e}", element.name)))?;
                        if !(0.0..=1024.0).contains(&len) || len.fract() != 0.0 {
                            return Err(err(format!(
                                "{} {index}: list length {len} is not in 0..=1024",
                                element.name
                            )));
                        }
                        let mut items = Vec::with_capacity(len as usize);
                        for _ in 0..len as usize {
                            items.push(
                                values
                                    .scalar(*item)
                                    .map_err(|e| err(format!("{} {index}: {e}", element.name)))?,
                            );
                        }
                        if is_face && (name == "vertex_indices" || name == "vertex_index") {
                            add_polygon(&mut mesh, &items)
                                .map_err(|e| err(format!("face {index}: {e}")))?;
                        }
                    }
                }
            }
            if is_vertex {
                mesh.positions
                    .push(Point3::new(p[0] as f32, p[1] as f32, p[2] as f32));
                if has_normals {
                    normals.push(
                        Vector3::new(n[0] as f32, n[1] as f32, n[2] as f32)
                            .try_normalize(0.0)
                            .unwrap_or_else(Vector3::zeros),
                    );
                }
                if has_colors {
                    colors.push(c.map(|v| v.clamp(0.0, 1.0) as f32));
                }
                if has_uvs {
                    uvs.push([uv[0] as f32, uv[1] as f32]);
                }
            }
        }
    }
    if has_normals {
        mesh.normals = Some(normals);
    }
    if has_colors {
        mesh.colors = Some(colors);
    }
    if has_uvs {
        mesh.uvs = Some(uvs);
    }
    Ok(mesh)
}

fn has_prop(e: &Element, name: &str) -> bool {
    e.properties
        .iter()
        .any(|p| matches!(p, Property::Scalar { name: n, .. } if n == name))
}

fn add_polygon(mesh: &mut Mesh, items: &[f64]) -> Result<(), String> {
    if items.len() < 3 {
        return Err(format!(
            "a face needs 3 or more vertices, found {}",
            items.len()
        ));
    }
    let mut idx = Vec::with_capacity(items.len());
    for &v in items {
        if v < 0.0 || v.fract() != 0.0 || v > u32::MAX as f64 {
            return Err(format!("vertex index {v} is not a valid index"));
        }
        idx.push(v as u32);
    }
    for k in 1..idx.len() - 1 {
        mesh.triangles.push([idx[0], idx[k], idx[k + 1]]);
    }
    Ok(())
}

fn parse_header(bytes: &[u8]) -> Result<(Vec<Element>, Format, usize, usize), String> {
    let limit = bytes.len().min(64 * 1024);
    let head = &bytes[..limit];
    if !head.starts_with(b"ply") {
        return Err("not a PLY file (no 'ply' magic at byte 0)".into());
    }
    let end_marker = b"end_header";
    let end = head
        .windows(end_marker.len())
        .position(|w| w == end_marker)
        .ok_or("no 'end_header' within the first 64 KiB (truncated or not PLY)")?;
    let mut body_start = end + end_marker.len();
    // The header ends with "end_header" and a line break (\n or \r\n).
    if bytes.get(body_start) == Some(&b'\r') {
        body_start += 1;
    }
    if bytes.get(body_start) == Some(&b'\n') {
        body_start += 1;
    }
    let header = std::str::from_utf8(&head[..end])
        .map_err(|e| format!("header is not text at byte {}", e.valid_up_to()))?;
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    let mut lines = 0;
    for (i, line) in header.lines().enumerate() {
        lines = i + 1;
        let line_no = i + 1;
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            [] | ["ply"] => {}
            ["comment", ..] | ["obj_info", ..] => {}
            ["format", f, _version] => {
                format = Some(match *f {
                    "ascii" => Format::Ascii,
                    "binary_little_endian" => Format::BinaryLittleEndian,
                    "binary_big_endian" => {
                        return Err(format!(
                            "line {line_no}: binary_big_endian PLY is not supported (convert to little-endian or ASCII)"
                        ));
                    }
                    other => return Err(format!("line {line_no}: unknown format {other:?}")),
                })
            }
            ["element", name, count] => {
                let count = count.parse::<usize>().map_err(|_| {
                    format!("line {line_no}: element count {count:?} is not a number")
                })?;
                elements.push(Element {
                    name: name.to_string(),
                    count,
                    properties: Vec::new(),
                });
            }
            ["property", "list", count, item, name] => {
                let e = elements
                    .last_mut()
                    .ok_or(format!("line {line_no}: property before any element"))?;
                let (count, item) = (
                    Scalar::parse(count)
                        .ok_or(format!("line {line_no}: unknown type {count:?}"))?,
                    Scalar::parse(item).ok_or(format!("line {line_no}: unknown type {item:?}"))?,
                );
                e.properties.push(Property::List {
                    name: name.to_string(),
                    count,
                    item,
                });
            }
            ["property", ty, name] => {
                let e = elements
                    .last_mut()
                    .ok_or(format!("line {line_no}: property before any element"))?;
                let ty = Scalar::parse(ty).ok_or(format!("line {line_no}: unknown type {ty:?}"))?;
                e.properties.push(Property::Scalar {
                    name: name.to_string(),
                    ty,
                });
            }
            _ => return Err(format!("line {line_no}: cannot read header line {line:?}")),
        }
    }
    let format = format.ok_or("header has no 'format' line")?;
    let vertex = elements
        .iter()
        .find(|e| e.name == "vertex")
        .ok_or("header declares no 'vertex' element")?;
    for axis in ["x", "y", "z"] {
        if !has_prop(vertex, axis) {
            return Err(format!("vertex element has no '{axis}' property"));
        }
    }
    Ok((elements, format, body_start, lines + 1))
}

/// Writes `mesh` as binary little-endian PLY with positions scaled by `units_per_metre`
/// (1000 for BOP's millimetres), normals (vertex normals or, without them, none) and vertex
/// colours when the mesh has them. The file is written to a temporary name and renamed.
pub fn write(mesh: &Mesh, path: &Path, units_per_metre: f64) -> std::io::Result<()> {
    let mut out = Vec::with_capacity(64 + mesh.positions.len() * 27 + mesh.triangles.len() * 13);
    let has_n = mesh.normals.is_some();
    let has_c = mesh.colors.is_some();
    writeln!(
        out,
        "ply\nformat binary_little_endian 1.0\ncomment written by superpose"
    )?;
    writeln!(out, "element vertex {}", mesh.positions.len())?;
    writeln!(out, "property float x\nproperty float y\nproperty float z")?;
    if has_n {
        writeln!(
            out,
            "property float nx\nproperty float ny\nproperty float nz"
        )?;
    }
    if has_c {
        writeln!(
            out,
            "property uchar red\nproperty uchar green\nproperty uchar blue"
        )?;
    }
    writeln!(out, "element face {}", mesh.triangles.len())?;
    writeln!(out, "property list uchar int vertex_indices\nend_header")?;
    for (i, p) in mesh.positions.iter().enumerate() {
        for c in p.iter() {
            out.extend_from_slice(&((*c as f64 * units_per_metre) as f32).to_le_bytes());
        }
        if let Some(n) = &mesh.normals {
            for c in n[i].iter() {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
        if let Some(col) = &mesh.colors {
            for c in col[i] {
                out.push((c.clamp(0.0, 1.0) * 255.0).round() as u8);
            }
        }
    }
    for t in &mesh.triangles {
        out.push(3);
        for &i in t {
            out.extend_from_slice(&(i as i32).to_le_bytes());
        }
    }
    crate::atomic::write_atomic(path, &out)
}
