//! Mesh loaders on the real meshes of ../shared/data, the units decision, the diameter, and
//! garbage / truncated input.

mod common;

use std::path::Path;

use superpose::mesh::{self, Mesh, MeshError, Units, primitives};
use superpose::rng::Rng;

#[test]
fn real_gear_obj_is_metres_with_its_own_origin() {
    let m = mesh::load(&common::gear_obj(), Units::Auto).unwrap();
    // 20 532 faces in the file, 10 of them with zero area (dropped, with a warning).
    assert_eq!(m.triangles.len(), 20_522);
    let (lo, hi) = m.bbox();
    // SOURCE.txt: extent 22 × 22 × 20 mm, origin not at the centre (x 39.8..61.7 mm, z 5..25 mm).
    assert!(
        (hi.x - lo.x - 0.0219).abs() < 0.0005,
        "x extent {}",
        hi.x - lo.x
    );
    assert!((lo.x - 0.0398).abs() < 0.0005 && (lo.z - 0.005).abs() < 0.0005);
    let d = m.diameter();
    assert!(d > 0.022 && d < 0.035, "diameter {d}");
    assert!(m.normals.is_some());
    // The MTL named in `mtllib` is missing; the one beside the OBJ gives the colour.
    assert!((m.materials[0].diffuse[0] - 0.956).abs() < 0.01);
}

#[test]
fn can_ply_is_millimetres_with_normals_and_colours() {
    let m = mesh::load(&common::can_ply(), Units::Auto).unwrap();
    assert_eq!(m.positions.len(), 22_831);
    assert_eq!(m.triangles.len(), 45_666);
    let e = m.extent();
    assert!((e - 0.194).abs() < 0.005, "extent {e} m");
    assert!(m.normals.is_some() && m.colors.is_some());
    let c = m.colors.as_ref().unwrap()[0];
    assert!((c[0] - 197.0 / 255.0).abs() < 1e-6);
    // Explicit units override the guess.
    let in_m = mesh::load(&common::can_ply(), Units::Metres).unwrap();
    assert!((in_m.extent() - 194.0).abs() < 5.0);
}

#[test]
fn mustard_and_textured_banana_objs() {
    let data = common::shared_data();
    let mustard = mesh::load(
        &data.join("ycb_mustard_mesh_isaac_ros/textured_simple.obj"),
        Units::Auto,
    )
    .unwrap();
    assert!(
        (mustard.extent() - 0.19).abs() < 0.03,
        "mustard {}",
        mustard.extent()
    );
    assert!(mustard.uvs.is_some());
    // Its texture is not shipped: the material colour stays.
    assert!(mustard.materials.iter().all(|m| m.texture.is_none()));
    let banana = mesh::load(
        &data.join("ycb_banana_textured_eleramp/textured_simple_reoriented.obj"),
        Units::Auto,
    )
    .unwrap();
    assert!(banana.extent() > 0.1 && banana.extent() < 0.3);
    let tex = banana.materials[0]
        .texture
        .as_ref()
        .expect("banana texture loads");
    assert_eq!(tex.dimensions(), (4096, 4096));
    assert!(banana.uvs.is_some());
}

#[test]
fn ply_and_stl_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let sphere = primitives::icosphere(2, 0.05);
    let ply = dir.path().join("s.ply");
    mesh::ply::write(&sphere, &ply, 1000.0).unwrap();
    let back = mesh::load(&ply, Units::Auto).unwrap();
    assert_eq!(back.triangles, sphere.triangles);
    for (a, b) in back.positions.iter().zip(&sphere.positions) {
        assert!((a - b).norm() < 1e-7);
    }
    // Binary and ASCII STL of a cube, in millimetres.
    let cube = primitives::cuboid([20.0, 30.0, 40.0]);
    let bin = dir.path().join("c.stl");
    std::fs::write(&bin, stl_binary(&cube)).unwrap();
    let ascii = dir.path().join("c_ascii.STL");
    std::fs::write(&ascii, stl_ascii(&cube)).unwrap();
    for p in [&bin, &ascii] {
        let m = mesh::load(p, Units::Auto).unwrap();
        assert_eq!(m.positions.len(), 8, "{} welds to 8 vertices", p.display());
        assert_eq!(m.triangles.len(), 12);
        assert!((m.extent() - 0.040).abs() < 1e-7);
        assert!(
            (m.diameter() - (0.02f64.powi(2) + 0.03f64.powi(2) + 0.04f64.powi(2)).sqrt()).abs()
                < 1e-6
        );
    }
}

fn stl_binary(m: &Mesh) -> Vec<u8> {
    let mut out = vec![0u8; 80];
    out.extend_from_slice(&(m.triangles.len() as u32).to_le_bytes());
    for t in &m.triangles {
        out.extend_from_slice(&[0u8; 12]);
        for &i in t {
            for c in m.positions[i as usize].iter() {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
        out.extend_from_slice(&[0, 0]);
    }
    out
}

fn stl_ascii(m: &Mesh) -> String {
    let mut s = String::from("solid cube\n");
    for t in &m.triangles {
        s.push_str("  facet normal 0 0 0\n    outer loop\n");
        for &i in t {
            let p = m.positions[i as usize];
            s.push_str(&format!("      vertex {} {} {}\n", p.x, p.y, p.z));
        }
        s.push_str("    endloop\n  endfacet\n");
    }
    s.push_str("endsolid cube\n");
    s
}

fn expect_clean_error(path: &Path) {
    match mesh::load(path, Units::Auto) {
        Err(e) => {
            let msg = e.to_string();
            assert!(
                msg.contains(&path.display().to_string()),
                "error names the file: {msg}"
            );
            assert!(!msg.contains('\n'), "one line: {msg}");
        }
        Ok(m) => panic!(
            "{} loaded {} triangles from garbage",
            path.display(),
            m.triangles.len()
        ),
    }
}

#[test]
fn random_bytes_give_errors_not_panics() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = Rng::new(99);
    for trial in 0..60 {
        let len = [0, 1, 5, 84, 134, 1000, 20_000][trial % 7];
        let mut bytes: Vec<u8> = (0..len).map(|_| rng.next_u64() as u8).collect();
        // Some trials look like the right format at first glance.
        match trial % 4 {
            1 => bytes.splice(0..0, b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n".iter().copied()).for_each(drop),
            2 => bytes.splice(0..0, b"solid x\nfacet normal 0 0 0\nouter loop\nvertex 1 2\n".iter().copied()).for_each(drop),
            3 => bytes.splice(0..0, b"v 1 2 3\nv 1 2 nan_or_what\nf 1 2 9\n".iter().copied()).for_each(drop),
            _ => {}
        }
        for ext in ["ply", "stl", "obj"] {
            let p = dir.path().join(format!("garbage{trial}.{ext}"));
            std::fs::write(&p, &bytes).unwrap();
            expect_clean_error(&p);
        }
    }
    expect_clean_error(&dir.path().join("missing.ply"));
    assert!(matches!(
        mesh::load(&dir.path().join("x.dae"), Units::Auto),
        Err(MeshError::Io { .. }) | Err(MeshError::Unsupported { .. })
    ));
}

#[test]
fn truncated_files_give_errors_not_panics() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = Rng::new(5);
    // Binary PLY and STL declare their sizes: any cut is an error.
    let sphere = primitives::icosphere(3, 0.05);
    let ply = dir.path().join("full.ply");
    mesh::ply::write(&sphere, &ply, 1000.0).unwrap();
    let stl = stl_binary(&sphere);
    let ply_bytes = std::fs::read(&ply).unwrap();
    for _ in 0..30 {
        let cut = rng.below(ply_bytes.len() - 1);
        let p = dir.path().join("cut.ply");
        std::fs::write(&p, &ply_bytes[..cut]).unwrap();
        expect_clean_error(&p);
        let cut = 1 + rng.below(stl.len() - 2);
        let p = dir.path().join("cut.stl");
        std::fs::write(&p, &stl[..cut]).unwrap();
        expect_clean_error(&p);
    }
    // The real ASCII PLY cut anywhere before its last line is an error.
    let can = std::fs::read(common::can_ply()).unwrap();
    for _ in 0..5 {
        let cut = rng.below(can.len() - 200);
        let p = dir.path().join("can_cut.ply");
        std::fs::write(&p, &can[..cut]).unwrap();
        expect_clean_error(&p);
    }
    // OBJ has no declared size: a cut at a line end is a smaller valid mesh, a cut inside a
    // face line is an error; neither panics, and a mesh that loads is a subset.
    let gear = std::fs::read(common::gear_obj()).unwrap();
    let full = mesh::load(&common::gear_obj(), Units::Metres)
        .unwrap()
        .triangles
        .len();
    for _ in 0..10 {
        let cut = rng.below(gear.len());
        let p = dir.path().join("gear_cut.obj");
        std::fs::write(&p, &gear[..cut]).unwrap();
        if let Ok(m) = mesh::load(&p, Units::Metres) {
            assert!(m.triangles.len() <= full);
        }
    }
}
