//! Procedural meshes: icospheres (also the viewpoint sets of pose hypotheses), boxes, grids and
//! cylinders, for tests, the simulator's scenes and distractors. All closed meshes are
//! oriented outwards (counter-clockwise seen from outside).

use std::collections::HashMap;

use nalgebra::{Point3, Vector3};

use super::Mesh;

fn mesh(positions: Vec<Point3<f32>>, triangles: Vec<[u32; 3]>, name: &str) -> Mesh {
    Mesh {
        name: name.to_string(),
        positions,
        triangles,
        ..Default::default()
    }
}

/// Unit-sphere vertices of an icosahedron subdivided `level` times (12, 42, 162, 642, …
/// vertices), with its triangles.
pub fn icosphere_points(level: u32) -> (Vec<Vector3<f64>>, Vec<[u32; 3]>) {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut v: Vec<Vector3<f64>> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .iter()
    .map(|p| Vector3::from(*p).normalize())
    .collect();
    let mut f: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..level {
        let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
        let mut midpoint = |a: u32, b: u32, v: &mut Vec<Vector3<f64>>| {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                v.push(((v[a as usize] + v[b as usize]) * 0.5).normalize());
                v.len() as u32 - 1
            })
        };
        let mut next = Vec::with_capacity(f.len() * 4);
        for [a, b, c] in f {
            let ab = midpoint(a, b, &mut v);
            let bc = midpoint(b, c, &mut v);
            let ca = midpoint(c, a, &mut v);
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        f = next;
    }
    (v, f)
}

/// A sphere of `radius` metres centred at the origin, with exact normals.
pub fn icosphere(level: u32, radius: f64) -> Mesh {
    let (v, f) = icosphere_points(level);
    let mut m = mesh(
        v.iter().map(|p| Point3::from(p * radius).cast()).collect(),
        f,
        "icosphere",
    );
    m.normals = Some(v.iter().map(|p| p.cast()).collect());
    m
}

/// An axis-aligned box with the given side lengths (metres), centred at the origin.
pub fn cuboid(size: [f64; 3]) -> Mesh {
    let h = size.map(|s| s * 0.5);
    let positions = (0..8)
        .map(|i| {
            Point3::new(
                if i & 1 == 0 { -h[0] } else { h[0] },
                if i & 2 == 0 { -h[1] } else { h[1] },
                if i & 4 == 0 { -h[2] } else { h[2] },
            )
            .cast()
        })
        .collect();
    let quads = [
        [0, 2, 3, 1], // z−
        [4, 5, 7, 6], // z+
        [0, 1, 5, 4], // y−
        [2, 6, 7, 3], // y+
        [0, 4, 6, 2], // x−
        [1, 3, 7, 5], // x+
    ];
    let triangles = quads
        .iter()
        .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
        .collect();
    mesh(positions, triangles, "cuboid")
}

/// A flat rectangle in the z = 0 plane, `width × height` metres centred at the origin, split
/// into `nx × ny` cells, facing +z, with texture coordinates 0..1 spanning it.
pub fn grid(width: f64, height: f64, nx: u32, ny: u32) -> Mesh {
    let mut positions = Vec::new();
    let mut uvs = Vec::new();
    for j in 0..=ny {
        for i in 0..=nx {
            let (u, v) = (i as f64 / nx as f64, j as f64 / ny as f64);
            positions.push(Point3::new((u - 0.5) * width, (v - 0.5) * height, 0.0).cast());
            uvs.push([u as f32, v as f32]);
        }
    }
    let mut triangles = Vec::new();
    let idx = |i: u32, j: u32| j * (nx + 1) + i;
    for j in 0..ny {
        for i in 0..nx {
            let (a, b, c, d) = (idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1));
            triangles.extend([[a, b, c], [a, c, d]]);
        }
    }
    let mut m = mesh(positions, triangles, "grid");
    m.normals = Some(vec![Vector3::z(); m.positions.len()]);
    m.uvs = Some(uvs);
    m
}

/// A closed cylinder about the z axis from z = 0 to z = `height`, with `segments` sides.
pub fn cylinder(radius: f64, height: f64, segments: u32) -> Mesh {
    let mut positions = vec![
        Point3::new(0.0, 0.0, 0.0),
        Point3::new(0.0, 0.0, height as f32),
    ];
    for i in 0..segments {
        let a = std::f64::consts::TAU * i as f64 / segments as f64;
        let (x, y) = ((radius * a.cos()) as f32, (radius * a.sin()) as f32);
        positions.push(Point3::new(x, y, 0.0));
        positions.push(Point3::new(x, y, height as f32));
    }
    let mut triangles = Vec::new();
    for i in 0..segments {
        let j = (i + 1) % segments;
        let (b0, t0, b1, t1) = (2 + 2 * i, 3 + 2 * i, 2 + 2 * j, 3 + 2 * j);
        triangles.extend([[0, b1, b0], [1, t0, t1], [b0, b1, t1], [b0, t1, t0]]);
    }
    mesh(positions, triangles, "cylinder")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn icosphere_counts_and_outward_orientation() {
        let (v, f) = icosphere_points(1);
        assert_eq!(v.len(), 42);
        assert_eq!(f.len(), 80);
        for m in [
            icosphere(2, 1.0),
            cuboid([1.0, 2.0, 3.0]),
            cylinder(0.5, 1.0, 16),
        ] {
            let c = m.bbox_center();
            for t in 0..m.triangles.len() {
                let p = m.positions[m.triangles[t][0] as usize].cast::<f64>();
                assert!(
                    m.face_normal(t).dot(&(p - c)) > 0.0,
                    "{} triangle {t}",
                    m.name
                );
            }
        }
    }
}
