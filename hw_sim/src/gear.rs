//! Involute spur gears as watertight meshes.
//!
//! The tooth outline is traced in polar form with strictly increasing angle (root arc, involute
//! flank, tip arc, flank, root arc; a short fillet joins the root circle to the base circle when
//! the root lies inside it), so every ring of the mesh (outline, bore, hub) shares the same
//! angles and the faces between rings are simple strips: no polygon triangulation, no cracks.
//! The gear axis is +z through the gear's centre, the face width spans z ∈ [−w/2, w/2] and a
//! hub, if any, stands on the +z face. Outer diameter = (teeth + 2) × module.
//!
//! What a real gear's CAD has besides (each optional): a keyway in the bore (it leaves a gear
//! without rotational symmetry: one turn, and the flip about the keyway's axis), a chamfer on
//! the outline's edges, a finer tessellation (`detail`: 30 000–60 000 triangles, as a CAD
//! library's export), and an origin off the gear's centre (the file's coordinates are the
//! gear's plus `origin_offset_m`).

use std::f64::consts::{PI, TAU};
use std::io::Write;
use std::path::Path;

use nalgebra::{Matrix4, Point3, Rotation3, Vector3};
use superpose::mesh::Mesh;

/// Gear dimensions in metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GearParams {
    /// Number of teeth (≥ 6).
    pub teeth: u32,
    /// Module, metres (pitch diameter / teeth).
    pub module_m: f64,
    /// Face width, metres.
    pub width_m: f64,
    /// Bore diameter, metres (0 for none).
    pub bore_m: f64,
    /// Hub `(diameter, height)` in metres on the +z face, if any.
    pub hub: Option<(f64, f64)>,
    /// Pressure angle, degrees (20 is the standard).
    pub pressure_angle_deg: f64,
    /// Keyway `(width, depth)` in metres, cut into the bore at +x, if any.
    pub keyway: Option<(f64, f64)>,
    /// Chamfer of the outline's edges on both faces, metres (0: sharp).
    pub chamfer_m: f64,
    /// Tessellation: points per tooth and rows of the side walls, times this (1..=8).
    pub detail: u32,
    /// Where the gear's centre lies in the file's coordinates, metres.
    pub origin_offset_m: [f64; 3],
}

impl GearParams {
    /// A standard 20° gear without a hub.
    pub fn new(teeth: u32, module_m: f64, width_m: f64, bore_m: f64) -> Self {
        GearParams {
            teeth,
            module_m,
            width_m,
            bore_m,
            hub: None,
            pressure_angle_deg: 20.0,
            keyway: None,
            chamfer_m: 0.0,
            detail: 1,
            origin_offset_m: [0.0; 3],
        }
    }

    /// Outer (tip) diameter, metres.
    pub fn outer_diameter_m(&self) -> f64 {
        (self.teeth as f64 + 2.0) * self.module_m
    }

    fn root_radius(&self) -> f64 {
        (self.teeth as f64 / 2.0 - 1.25) * self.module_m
    }

    /// Checks the dimensions make a gear.
    pub fn validate(&self) -> Result<(), String> {
        if self.teeth < 6 || self.teeth > 400 {
            return Err(format!("teeth {} must be in 6..=400", self.teeth));
        }
        let positive = [self.module_m, self.width_m];
        if positive.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return Err("module and width must be positive".into());
        }
        if !(self.bore_m.is_finite() && self.bore_m >= 0.0) {
            return Err("bore must be zero or positive".into());
        }
        // The outline's face ring is drawn in by the chamfer.
        let root_inside = self.root_radius() - self.chamfer_m.max(0.0);
        let inner_limit = self.hub.map_or(root_inside, |(d, _)| d / 2.0);
        if self.bore_m / 2.0 >= inner_limit * 0.98 {
            return Err(format!(
                "bore {:.2} mm leaves no material inside {:.2} mm",
                self.bore_m * 1e3,
                inner_limit * 2e3
            ));
        }
        if let Some((d, h)) = self.hub
            && !(d > self.bore_m && d / 2.0 < root_inside && h > 0.0)
        {
            return Err(
                "hub must be wider than the bore, inside the root circle, with positive height"
                    .into(),
            );
        }
        if !(5.0..=35.0).contains(&self.pressure_angle_deg) {
            return Err("pressure angle must be 5..35 degrees".into());
        }
        if let Some((w, d)) = self.keyway {
            if self.bore_m <= 0.0 {
                return Err("a keyway needs a bore".into());
            }
            if !(w > 0.0 && d > 0.0 && w < self.bore_m) {
                return Err("keyway width must be positive and narrower than the bore".into());
            }
            if self.bore_m / 2.0 + d >= inner_limit * 0.98 {
                return Err(format!(
                    "keyway {:.2} mm deep leaves no material inside {:.2} mm",
                    d * 1e3,
                    inner_limit * 2e3
                ));
            }
        }
        let chamfer_limit = (self.width_m / 2.0).min(self.module_m / 2.0);
        if !(self.chamfer_m >= 0.0 && self.chamfer_m < chamfer_limit) {
            return Err(format!(
                "chamfer must be 0 or less than {:.2} mm (half the width and the module)",
                chamfer_limit * 1e3
            ));
        }
        if !(1..=8).contains(&self.detail) {
            return Err("detail must be 1..=8".into());
        }
        if self.origin_offset_m.iter().any(|v| !v.is_finite()) {
            return Err("origin offset must be finite".into());
        }
        Ok(())
    }

    /// The discrete symmetries as 4×4 transforms (metres, the file's coordinates): rotations
    /// by 360°/teeth about the axis, and without a hub also the half-turns about in-plane axes
    /// through tooth centres (the gear is the same seen from either face); with a keyway only
    /// the half-turn about the keyway's axis is left. Identity excluded.
    pub fn symmetries(&self) -> Vec<Matrix4<f64>> {
        let mut out = Vec::new();
        let flip = Rotation3::from_axis_angle(&Vector3::x_axis(), PI);
        let turns = if self.keyway.is_some() { 1 } else { self.teeth };
        for k in 0..turns {
            let rz =
                Rotation3::from_axis_angle(&Vector3::z_axis(), TAU * k as f64 / self.teeth as f64);
            if k > 0 {
                out.push(rz.to_homogeneous());
            }
            if self.hub.is_none() {
                out.push((rz * flip).to_homogeneous());
            }
        }
        // About the gear's centre: T · S · T⁻¹ in the file's coordinates.
        let t = Matrix4::new_translation(&Vector3::from(self.origin_offset_m));
        let t_inv = Matrix4::new_translation(&-Vector3::from(self.origin_offset_m));
        out.into_iter().map(|s| t * s * t_inv).collect()
    }

    /// The bore's radius at angle `a`: the keyway's bottom across its width at +x.
    fn bore_radius_at(&self, a: f64) -> f64 {
        let r = self.bore_m / 2.0;
        match self.keyway {
            Some((w, d)) if a.cos() > 0.0 && (r * a.sin()).abs() < w / 2.0 => r + d,
            _ => r,
        }
    }
}

fn involute(alpha: f64) -> f64 {
    alpha.tan() - alpha
}

/// The outline as `(angle, radius)` points with strictly increasing angle in [0, 2π).
fn outline(p: &GearParams) -> Vec<(f64, f64)> {
    let z = p.teeth as f64;
    let r = p.module_m * z / 2.0;
    let ra = r + p.module_m;
    let rf = p.root_radius();
    let alpha = p.pressure_angle_deg.to_radians();
    let rb = r * alpha.cos();
    // Half-angle of the tooth at radius rho ≥ rb.
    let psi = |rho: f64| PI / (2.0 * z) + involute(alpha) - involute((rb / rho).min(1.0).acos());
    let half_pitch = PI / z;
    let r_start = rb.max(rf);
    let psi_start = psi(r_start);
    // Root fillet: where the root circle lies inside the base circle, the flank continues to
    // the root slightly widened instead of straight down (a straight radial line would put two
    // outline points at the same angle).
    let psi_root = if rf < rb {
        psi_start + 0.2 * (half_pitch - psi_start)
    } else {
        psi_start
    };
    let psi_tip = psi(ra).max(0.05 * half_pitch);
    let d = p.detail as usize;
    let (n_root, n_flank, n_tip) = (3 * d, 6 * d + 1, 3 * d);
    let mut pts = Vec::new();
    for k in 0..p.teeth {
        let c = TAU * k as f64 / z;
        let mut tooth = Vec::new();
        for i in 0..n_root {
            let f = i as f64 / n_root as f64;
            tooth.push((c - half_pitch + f * (half_pitch - psi_root), rf));
        }
        if rf < rb {
            tooth.push((c - psi_root, rf));
        }
        for i in 0..n_flank {
            let rho = r_start + (ra - r_start) * i as f64 / (n_flank - 1) as f64;
            tooth.push((c - psi(rho).max(psi_tip), rho));
        }
        for i in 1..n_tip {
            let f = i as f64 / n_tip as f64;
            tooth.push((c - psi_tip + 2.0 * psi_tip * f, ra));
        }
        for i in (0..n_flank).rev() {
            let rho = r_start + (ra - r_start) * i as f64 / (n_flank - 1) as f64;
            tooth.push((c + psi(rho).max(psi_tip), rho));
        }
        if rf < rb {
            tooth.push((c + psi_root, rf));
        }
        for i in 1..n_root {
            let f = i as f64 / n_root as f64;
            tooth.push((c + psi_root + f * (half_pitch - psi_root), rf));
        }
        pts.extend(tooth);
    }
    // Start at angle ≥ 0: rotate the list so the angles increase from the first point.
    for pt in &mut pts {
        pt.0 = pt.0.rem_euclid(TAU);
    }
    let start = pts
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.0.total_cmp(&b.1.0))
        .map(|(i, _)| i)
        .unwrap_or(0);
    pts.rotate_left(start);
    pts
}

/// Builds the gear mesh (metres), or says why the dimensions do not make one.
pub fn spur_gear(p: &GearParams) -> Result<Mesh, String> {
    p.validate()?;
    let outline = outline(p);
    if outline.windows(2).any(|w| w[1].0 <= w[0].0) {
        return Err("teeth too pointed or too crowded for this module and pressure angle".into());
    }
    let mut positions: Vec<Point3<f32>> = Vec::new();
    let mut triangles = Vec::new();
    // Rings at one height: the outline drawn `inset` inwards, a circle, or the bore.
    let shape = |positions: &mut Vec<Point3<f32>>, inset: f64, z: f64| {
        ring_at(positions, &outline, |_, r| r - inset, z)
    };
    let circle = |positions: &mut Vec<Point3<f32>>, radius: f64, z: f64| {
        ring_at(positions, &outline, |_, _| radius, z)
    };
    let bore = |positions: &mut Vec<Point3<f32>>, z: f64| {
        ring_at(positions, &outline, |a, _| p.bore_radius_at(a), z)
    };
    let rows = p.detail as usize;
    let h = p.width_m / 2.0;
    let c = p.chamfer_m;
    // The outline's wall: the faces' rings drawn in by the chamfer, the full outline `c` in
    // from each face, and `rows` strips between.
    let out_bot = shape(&mut positions, c, -h);
    let out_top = shape(&mut positions, c, h);
    let mut wall_rings = vec![out_bot.clone()];
    if c > 0.0 {
        wall_rings.push(shape(&mut positions, 0.0, -h + c));
    }
    for k in 1..rows {
        let z = -(h - c) + 2.0 * (h - c) * k as f64 / rows as f64;
        wall_rings.push(shape(&mut positions, 0.0, z));
    }
    if c > 0.0 {
        wall_rings.push(shape(&mut positions, 0.0, h - c));
    }
    wall_rings.push(out_top.clone());
    for pair in wall_rings.windows(2) {
        wall(&mut triangles, &pair[0], &pair[1], true);
    }
    let has_bore = p.bore_m > 0.0;
    let top_z = h + p.hub.map_or(0.0, |(_, hh)| hh);
    // Inner edge of the +z face: the hub's foot, or the bore at the face.
    let (face_inner, bore_top) = match p.hub {
        Some((d, hh)) => {
            let foot = circle(&mut positions, d / 2.0, h);
            let hub_top = circle(&mut positions, d / 2.0, h + hh);
            wall(&mut triangles, &foot, &hub_top, true);
            let inner_top = has_bore.then(|| bore(&mut positions, top_z));
            cap(
                &mut triangles,
                &mut positions,
                inner_top.as_deref(),
                &hub_top,
                top_z,
                true,
            );
            (foot, inner_top)
        }
        None => {
            let inner_top = has_bore.then(|| bore(&mut positions, h));
            (out_top.clone(), inner_top)
        }
    };
    if p.hub.is_some() {
        ring_strip(&mut triangles, &face_inner, &out_top, true);
    } else {
        cap(
            &mut triangles,
            &mut positions,
            bore_top.as_deref(),
            &out_top,
            h,
            true,
        );
    }
    let bore_bot = has_bore.then(|| bore(&mut positions, -h));
    cap(
        &mut triangles,
        &mut positions,
        bore_bot.as_deref(),
        &out_bot,
        -h,
        false,
    );
    if let (Some(bot), Some(top)) = (&bore_bot, &bore_top) {
        let mut bore_rings = vec![bot.clone()];
        for k in 1..rows {
            bore_rings.push(bore(
                &mut positions,
                -h + (top_z + h) * k as f64 / rows as f64,
            ));
        }
        bore_rings.push(top.clone());
        for pair in bore_rings.windows(2) {
            wall(&mut triangles, &pair[0], &pair[1], false);
        }
    }
    let offset = Vector3::from(p.origin_offset_m).cast::<f32>();
    for q in &mut positions {
        *q += offset;
    }
    Ok(Mesh::from_triangles(
        &format!("spur gear z={} m={} mm", p.teeth, p.module_m * 1e3),
        positions,
        triangles,
    ))
}

/// Adds one ring of vertices at height `z`, one per outline angle, at the radius
/// `radius(angle, outline radius)`.
fn ring_at(
    positions: &mut Vec<Point3<f32>>,
    outline: &[(f64, f64)],
    radius: impl Fn(f64, f64) -> f64,
    z: f64,
) -> Vec<u32> {
    let base = positions.len() as u32;
    for &(a, r) in outline {
        let rr = radius(a, r);
        positions.push(Point3::new(
            (rr * a.cos()) as f32,
            (rr * a.sin()) as f32,
            z as f32,
        ));
    }
    (base..positions.len() as u32).collect()
}

/// Side wall between two rings of equal angles, facing outwards (away from the axis) or in.
fn wall(tris: &mut Vec<[u32; 3]>, lower: &[u32], upper: &[u32], outward: bool) {
    let n = lower.len();
    for i in 0..n {
        let j = (i + 1) % n;
        if outward {
            tris.push([lower[i], lower[j], upper[j]]);
            tris.push([lower[i], upper[j], upper[i]]);
        } else {
            tris.push([lower[i], upper[j], lower[j]]);
            tris.push([lower[i], upper[i], upper[j]]);
        }
    }
}

/// Flat strip between an inner and an outer ring of equal angles, facing +z (`up`) or −z.
fn ring_strip(tris: &mut Vec<[u32; 3]>, inner: &[u32], outer: &[u32], up: bool) {
    let n = inner.len();
    for i in 0..n {
        let j = (i + 1) % n;
        if up {
            tris.push([inner[i], outer[i], outer[j]]);
            tris.push([inner[i], outer[j], inner[j]]);
        } else {
            tris.push([inner[i], outer[j], outer[i]]);
            tris.push([inner[i], inner[j], outer[j]]);
        }
    }
}

/// A flat face from `inner` (or the axis when there is no bore) out to `outer`.
fn cap(
    tris: &mut Vec<[u32; 3]>,
    positions: &mut Vec<Point3<f32>>,
    inner: Option<&[u32]>,
    outer: &[u32],
    z: f64,
    up: bool,
) {
    match inner {
        Some(inner) => ring_strip(tris, inner, outer, up),
        None => {
            positions.push(Point3::new(0.0, 0.0, z as f32));
            let c = positions.len() as u32 - 1;
            let n = outer.len();
            for i in 0..n {
                let j = (i + 1) % n;
                tris.push(if up {
                    [c, outer[i], outer[j]]
                } else {
                    [c, outer[j], outer[i]]
                });
            }
        }
    }
}

/// Writes a gear as OBJ in millimetres with an MTL colour beside it, and a header comment
/// recording its parameters (read back by `hw-sim render` for the symmetries).
pub fn write_obj(mesh: &Mesh, p: &GearParams, path: &Path, rgb: [f32; 3]) -> std::io::Result<()> {
    let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("gear");
    let mtl_name = format!("{stem}.mtl");
    let mut s = Vec::new();
    writeln!(s, "# involute spur gear written by hw-sim; units: mm")?;
    writeln!(
        s,
        "# hw-sim-gear teeth={} module_mm={} width_mm={} bore_mm={} hub={}",
        p.teeth,
        p.module_m * 1e3,
        p.width_m * 1e3,
        p.bore_m * 1e3,
        p.hub.map_or("none".to_string(), |(d, h)| format!(
            "{}x{}",
            d * 1e3,
            h * 1e3
        ))
    )?;
    let [ox, oy, oz] = p.origin_offset_m.map(|v| v * 1e3);
    writeln!(
        s,
        "# hw-sim-gear-cad keyway={} chamfer_mm={} detail={} origin_mm={ox},{oy},{oz}",
        p.keyway.map_or("none".to_string(), |(w, d)| format!(
            "{}x{}",
            w * 1e3,
            d * 1e3
        )),
        p.chamfer_m * 1e3,
        p.detail,
    )?;
    writeln!(s, "mtllib {mtl_name}\no gear\nusemtl gear_steel")?;
    for v in &mesh.positions {
        writeln!(
            s,
            "v {} {} {}",
            v.x as f64 * 1e3,
            v.y as f64 * 1e3,
            v.z as f64 * 1e3
        )?;
    }
    for t in &mesh.triangles {
        writeln!(s, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1)?;
    }
    superpose::atomic::write_atomic(path, &s)?;
    let mtl = format!(
        "newmtl gear_steel\nKd {} {} {}\nKa 0 0 0\nKs 0.5 0.5 0.5\nillum 2\n",
        rgb[0], rgb[1], rgb[2]
    );
    superpose::atomic::write_atomic(&path.with_file_name(mtl_name), mtl.as_bytes())
}

/// Reads the `# hw-sim-gear` header of an OBJ written by [`write_obj`].
pub fn read_params(path: &Path) -> Option<GearParams> {
    let text = std::fs::read_to_string(path).ok()?;
    let head: Vec<&str> = text.lines().take(5).collect();
    let line = head.iter().find(|l| l.starts_with("# hw-sim-gear "))?;
    let cad = head.iter().find(|l| l.starts_with("# hw-sim-gear-cad "));
    let mut p = GearParams::new(0, 0.0, 0.0, 0.0);
    let pair = |v: &str, sep: char| -> Option<(f64, f64)> {
        let (a, b) = v.split_once(sep)?;
        Some((a.parse::<f64>().ok()? * 1e-3, b.parse::<f64>().ok()? * 1e-3))
    };
    for kv in cad.map_or("", |l| l).split_whitespace().skip(2) {
        let (k, v) = kv.split_once('=')?;
        match k {
            "keyway" if v != "none" => p.keyway = Some(pair(v, 'x')?),
            "chamfer_mm" => p.chamfer_m = v.parse::<f64>().ok()? * 1e-3,
            "detail" => p.detail = v.parse().ok()?,
            "origin_mm" => {
                let xyz: Vec<f64> = v
                    .split(',')
                    .map(|c| c.parse::<f64>().ok())
                    .collect::<Option<_>>()?;
                let [x, y, z] = <[f64; 3]>::try_from(xyz).ok()?;
                p.origin_offset_m = [x * 1e-3, y * 1e-3, z * 1e-3];
            }
            _ => {}
        }
    }
    for kv in line.split_whitespace().skip(2) {
        let (k, v) = kv.split_once('=')?;
        match k {
            "teeth" => p.teeth = v.parse().ok()?,
            "module_mm" => p.module_m = v.parse::<f64>().ok()? * 1e-3,
            "width_mm" => p.width_m = v.parse::<f64>().ok()? * 1e-3,
            "bore_mm" => p.bore_m = v.parse::<f64>().ok()? * 1e-3,
            "hub" if v != "none" => p.hub = Some(pair(v, 'x')?),
            _ => {}
        }
    }
    p.validate().ok().map(|_| p)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn check_watertight(m: &Mesh) {
        let mut edges: HashMap<(u32, u32), i32> = HashMap::new();
        for t in &m.triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                *edges.entry((a, b)).or_default() += 1;
            }
        }
        for (&(a, b), &c) in &edges {
            assert_eq!(c, 1, "edge {a}-{b} used {c} times in one direction");
            assert_eq!(
                edges.get(&(b, a)),
                Some(&1),
                "edge {a}-{b} has no twin: a hole"
            );
        }
    }

    fn signed_volume(m: &Mesh) -> f64 {
        m.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| m.positions[i as usize].coords.cast::<f64>());
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum()
    }

    #[test]
    fn gears_are_watertight_outward_and_the_right_size() {
        for (p, _) in [
            (GearParams::new(20, 0.001, 0.008, 0.005), "plain"),
            (
                GearParams::new(12, 0.002, 0.01, 0.0),
                "no bore, undercut root",
            ),
            (
                GearParams {
                    hub: Some((0.012, 0.004)),
                    ..GearParams::new(32, 0.0008, 0.006, 0.004)
                },
                "hub",
            ),
            (
                GearParams {
                    hub: Some((0.010, 0.004)),
                    ..GearParams::new(40, 0.001, 0.006, 0.0)
                },
                "hub, no bore",
            ),
        ] {
            let m = spur_gear(&p).unwrap();
            check_watertight(&m);
            assert!(signed_volume(&m) > 0.0, "outward orientation");
            let (lo, hi) = m.bbox();
            let od = p.outer_diameter_m();
            assert!(
                ((hi.x - lo.x) - od).abs() < 0.02 * od,
                "od {} vs {od}",
                hi.x - lo.x
            );
            // Volume between the root and tip discs, less the bore.
            let v = signed_volume(&m);
            let ra = od / 2.0;
            let rf = p.root_radius();
            let w = p.width_m;
            let bore = PI * (p.bore_m / 2.0).powi(2) * w;
            assert!(v < PI * ra * ra * w * 1.5 && v > PI * rf * rf * w - bore);
        }
    }

    #[test]
    fn symmetries_map_the_gear_onto_itself() {
        let p = GearParams::new(18, 0.001, 0.006, 0.004);
        let m = spur_gear(&p).unwrap();
        let syms = p.symmetries();
        assert_eq!(syms.len(), 2 * 18 - 1);
        // Every transformed vertex lands on a vertex (the outline is sampled per tooth).
        for s in &syms {
            assert!(
                maps_onto_itself(&m, s),
                "symmetry maps a vertex off the mesh"
            );
        }
    }

    /// Whether `t` moves every 7th vertex of `m` onto a vertex of `m` (within 2 µm).
    fn maps_onto_itself(m: &Mesh, t: &Matrix4<f64>) -> bool {
        let key = |q: &Point3<f64>| {
            (
                (q.x * 1e6).round() as i64,
                (q.y * 1e6).round() as i64,
                (q.z * 1e6).round() as i64,
            )
        };
        let set: std::collections::HashSet<_> =
            m.positions.iter().map(|q| key(&q.cast())).collect();
        m.positions.iter().step_by(7).all(|q| {
            let k = key(&t.transform_point(&q.cast::<f64>()));
            (-2..=2).any(|dx| {
                (-2..=2).any(|dy| (-2..=2).any(|dz| set.contains(&(k.0 + dx, k.1 + dy, k.2 + dz))))
            })
        })
    }

    /// What a real gear's CAD has: a keyway, chamfers, a fine tessellation, an origin off the
    /// centre. Still watertight and outward; 30 000–60 000 triangles at detail 3; the
    /// parameters survive the OBJ header; the keyway leaves only the flip about its axis, which
    /// (moved with the origin) maps the mesh onto itself, and a turn by one tooth does not.
    #[test]
    fn cad_features_keep_the_mesh_closed_and_break_the_symmetry() {
        let p = GearParams {
            keyway: Some((0.002, 0.001)),
            chamfer_m: 0.0004,
            detail: 3,
            origin_offset_m: [0.012, -0.005, 0.003],
            ..GearParams::new(40, 0.001, 0.006, 0.008)
        };
        let m = spur_gear(&p).unwrap();
        check_watertight(&m);
        assert!(signed_volume(&m) > 0.0, "outward orientation");
        assert!(
            (30_000..=60_000).contains(&m.triangles.len()),
            "{} triangles",
            m.triangles.len()
        );
        let (lo, hi) = m.bbox();
        let centre = (lo.coords + hi.coords).cast::<f64>() / 2.0;
        assert!((centre - nalgebra::Vector3::new(0.012, -0.005, 0.003)).norm() < 5e-4);
        let tmp = std::env::temp_dir().join(format!("hw-sim-cad-{}.obj", std::process::id()));
        write_obj(&m, &p, &tmp, [0.5; 3]).unwrap();
        assert_eq!(read_params(&tmp), Some(p));
        let syms = p.symmetries();
        assert_eq!(syms.len(), 1, "only the flip about the keyway's axis");
        assert!(
            maps_onto_itself(&m, &syms[0]),
            "the flip maps the mesh onto itself"
        );
        let o = Matrix4::new_translation(&nalgebra::Vector3::from(p.origin_offset_m));
        let one_tooth = o
            * Rotation3::from_axis_angle(&Vector3::z_axis(), TAU / 40.0).to_homogeneous()
            * o.try_inverse().unwrap();
        assert!(
            !maps_onto_itself(&m, &one_tooth),
            "a tooth's turn moves the keyway"
        );
        let _ = std::fs::remove_file(&tmp);
        let _ = std::fs::remove_file(tmp.with_extension("mtl"));
    }

    #[test]
    fn bad_dimensions_are_refused() {
        for (p, why) in [
            (
                GearParams {
                    keyway: Some((0.002, 0.001)),
                    ..GearParams::new(20, 0.001, 0.005, 0.0)
                },
                "keyway without a bore",
            ),
            (
                GearParams {
                    keyway: Some((0.002, 0.007)),
                    ..GearParams::new(20, 0.001, 0.005, 0.005)
                },
                "keyway through the root",
            ),
            (
                GearParams {
                    chamfer_m: 0.003,
                    ..GearParams::new(20, 0.001, 0.005, 0.0)
                },
                "chamfer over half the width",
            ),
            (
                GearParams {
                    detail: 9,
                    ..GearParams::new(20, 0.001, 0.005, 0.0)
                },
                "detail 9",
            ),
        ] {
            assert!(spur_gear(&p).is_err(), "{why}");
        }
        assert!(spur_gear(&GearParams::new(3, 0.001, 0.005, 0.0)).is_err());
        assert!(spur_gear(&GearParams::new(20, 0.001, 0.005, 0.03)).is_err());
        assert!(spur_gear(&GearParams::new(20, -1.0, 0.005, 0.0)).is_err());
    }
}
