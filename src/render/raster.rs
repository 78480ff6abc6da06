//! The rasteriser.
//!
//! Two passes. Pass 1 (visibility) rasterises every triangle into a depth buffer and records
//! which object and triangle won each pixel. Coverage uses 8-bit sub-pixel fixed-point edge
//! functions with the top-left rule, so triangles that share an edge never leave a crack and
//! never both cover a pixel. Depth is `1/z` interpolated linearly in screen space from the
//! unsnapped vertex positions, which is exact for a planar triangle (perspective-correct).
//! Triangles crossing the near plane (or far outside the image) are clipped in 3D first.
//!
//! Pass 2 (attributes) runs only for the outputs asked for, only on covered pixels: it
//! intersects the pixel's viewing ray with the winning triangle, which gives perspective-correct
//! barycentric coordinates, and interpolates normals, colours and texture coordinates.
//!
//! Sample positions are pixel centres at integer image coordinates (see
//! [`Intrinsics`](crate::geometry::Intrinsics)).

use nalgebra::{Point3, Vector3};

use crate::geometry::{Intrinsics, PoseCo};
use crate::imaging::DepthImage;
use crate::mesh::Mesh;

use super::triangle::{DrawnBox, GUARD_PX, SUBPIXEL, Target, ceil_i, clip_and_draw, floor_i};

/// One mesh placed in the scene.
#[derive(Clone, Copy, Debug)]
pub struct SceneObject<'a> {
    /// The mesh (metres, model frame).
    pub mesh: &'a Mesh,
    /// Object-to-camera pose.
    pub pose: PoseCo,
    /// Id written to [`RenderOutput::object_id`]; must be non-zero (0 is background).
    pub id: u16,
}

/// What to render and how to shade it.
#[derive(Clone, Copy, Debug)]
pub struct RenderOptions {
    /// Produce camera-frame unit normals (facing the camera).
    pub normals: bool,
    /// Produce shaded colour.
    pub color: bool,
    /// Produce camera-frame XYZ of the visible surface.
    pub xyz: bool,
    /// Skip triangles facing away from the camera. Only for closed, consistently oriented
    /// meshes; off by default because CAD files often have flipped triangles.
    pub cull_back_faces: bool,
    /// Near clipping distance, metres.
    pub near_m: f64,
    /// Ambient light, 0..1.
    pub ambient: f32,
    /// Lambertian light from the camera, 0..1 (`ambient + diffuse ≤ 1` avoids clipping).
    pub diffuse: f32,
    /// Light the vertices and interpolate the light over each triangle (Gouraud), as
    /// FoundationPose's renderer does (nvdiffrast: the vertex normals' cosine with the ray to
    /// the camera, interpolated), instead of lighting every pixel by its interpolated normal
    /// (Phong, the default: a camera's image). Three lightings per triangle instead of a
    /// normalisation per pixel, and what FoundationPose's networks were trained on.
    pub vertex_light: bool,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            normals: false,
            color: false,
            xyz: false,
            cull_back_faces: false,
            near_m: 0.01,
            ambient: 0.35,
            diffuse: 0.65,
            vertex_light: false,
        }
    }
}

impl RenderOptions {
    /// Depth and ids only (the fastest).
    pub fn depth_only() -> Self {
        Self::default()
    }

    /// Every output.
    pub fn all() -> Self {
        RenderOptions {
            normals: true,
            color: true,
            xyz: true,
            ..Self::default()
        }
    }
}

/// The images of one render. Attribute images are empty unless asked for.
#[derive(Clone, Debug)]
pub struct RenderOutput {
    /// Intrinsics rendered with.
    pub intrinsics: Intrinsics,
    /// Depth along the optical axis, metres; 0 where nothing was drawn.
    pub depth: DepthImage,
    /// Id of the object seen at each pixel; 0 for background.
    pub object_id: Vec<u16>,
    /// Triangle index (in its object's mesh) seen at each pixel; `u32::MAX` for background.
    pub triangle: Vec<u32>,
    /// Camera-frame unit normals facing the camera; `[0; 3]` on background.
    pub normals: Vec<[f32; 3]>,
    /// Shaded colour, 0..1 per channel; black on background.
    pub color: Vec<[f32; 3]>,
    /// Camera-frame points, metres; `[0; 3]` on background.
    pub xyz: Vec<[f32; 3]>,
}

impl RenderOutput {
    fn new(k: &Intrinsics) -> Self {
        RenderOutput {
            intrinsics: *k,
            depth: DepthImage::new(k.width, k.height),
            object_id: Vec::new(),
            triangle: Vec::new(),
            normals: Vec::new(),
            color: Vec::new(),
            xyz: Vec::new(),
        }
    }

    /// Pixels where object `id` is visible.
    pub fn mask(&self, id: u16) -> crate::imaging::Mask {
        crate::imaging::Mask {
            width: self.intrinsics.width,
            height: self.intrinsics.height,
            data: self.object_id.iter().map(|&o| o == id).collect(),
        }
    }

    /// Number of pixels where object `id` is visible.
    pub fn count(&self, id: u16) -> usize {
        self.object_id.iter().filter(|&&o| o == id).count()
    }

    /// The colour as an 8-bit image (black background).
    pub fn color_image(&self) -> image::RgbImage {
        let (w, h) = (self.intrinsics.width, self.intrinsics.height);
        let mut img = image::RgbImage::new(w, h);
        for (px, c) in img.pixels_mut().zip(&self.color) {
            *px = image::Rgb(c.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8));
        }
        img
    }
}

/// The renderer. Holds scratch buffers so repeated renders allocate little; one per thread.
#[derive(Default)]
pub struct Renderer {
    /// Camera-frame vertices of each object of the current render.
    cam_vertices: Vec<Vec<Point3<f64>>>,
    /// Per vertex: screen x, y and 1/z, or NaN x when the vertex needs clipping.
    screen: Vec<[f64; 3]>,
    /// Per pixel: index + 1 of the object in the scene slice (0 = background).
    slot: Vec<u16>,
    /// Per pixel: `1/z` of the nearest surface so far (0 = nothing), the depth test's
    /// buffer (comparing `1/z` saves a division per tested pixel). All zeros between renders
    /// (each render clears the box it drew in), so a small part in a large image costs its box.
    inv_depth: Vec<f64>,
    /// Whether `inv_depth` is all zeros (false from a render's start to its end, so a render
    /// that never finished is cleared in full by the next).
    inv_depth_clear: bool,
    /// Camera-frame vertex normals of each object (empty where its mesh has none).
    cam_normals: Vec<Vec<Vector3<f64>>>,
    /// Per object, the shading's set-up of each triangle that won a pixel of this render.
    facets: Vec<Facets>,
    /// Counts the renders that shaded, to tell this render's facets from older ones.
    generation: u32,
}

/// The shading's set-up of one object's triangles, computed at a triangle's first covered
/// pixel and reused for the rest (a triangle of a level of detail covers a handful).
#[derive(Default)]
struct Facets {
    /// The render generation each facet was computed for (0: never).
    stamp: Vec<u32>,
    facet: Vec<Facet>,
}

/// What shading needs of a triangle `abc` in the camera frame. With `s = −a`, `e1 = b − a`,
/// `e2 = c − a` and `n = e2 × e1`, a ray `r = (x, y, 1)` from the camera centre meets the
/// triangle's plane at depth `z = n·a / n·r` and barycentric coordinates
/// `(r·(e2 × s), r·(s × e1)) / n·r` (Möller–Trumbore's triple products, the ray left free),
/// that is `z · (r·u, r·v)` with `u = e2 × s / n·a` and `v = s × e1 / n·a`: no division per
/// pixel, whose depth the visibility pass has already found.
#[derive(Clone, Copy, Default)]
struct Facet {
    u: Vector3<f64>,
    v: Vector3<f64>,
    /// The face normal `n`; zero where the plane passes through the camera centre.
    n: Vector3<f64>,
    /// The albedo where it does not vary over the triangle (no vertex colours or texture).
    albedo: Option<[f32; 3]>,
    /// With [`RenderOptions::vertex_light`], the Lambertian cosine at each vertex.
    light: [f32; 3],
}

impl Facet {
    /// The set-up of triangle `t` (vertices `tri`) of `mesh`, whose camera-frame vertices
    /// are `verts` and vertex normals `normals` (empty: none, the face's normal lights it).
    fn new(
        mesh: &Mesh,
        t: usize,
        tri: &[usize; 3],
        verts: &[Point3<f64>],
        normals: &[Vector3<f64>],
        options: &RenderOptions,
    ) -> Facet {
        let a = verts[tri[0]];
        let (e1, e2, s) = (verts[tri[1]] - a, verts[tri[2]] - a, -a.coords);
        let n = e2.cross(&e1);
        let albedo = constant_albedo(mesh, t);
        let light = if options.vertex_light && options.color {
            tri.map(|v| {
                let normal = normals.get(v).filter(|m| m.norm_squared() > 1e-12);
                lambert(normal.unwrap_or(&n), &verts[v].coords)
            })
        } else {
            [0.0; 3]
        };
        let na = n.dot(&a.coords);
        if na.abs() < 1e-300 {
            // Seen edge-on: it covers no pixel centre but by the snap's slack.
            return Facet {
                albedo,
                light,
                ..Facet::default()
            };
        }
        Facet {
            u: e2.cross(&s) / na,
            v: s.cross(&e1) / na,
            n,
            albedo,
            light,
        }
    }

    /// Barycentric coordinates of the point of the plane at depth `z` on `ray`, clamped into
    /// the triangle (a pixel centre just outside the triangle that won it by the sub-pixel
    /// snap); the centroid for a triangle seen edge-on.
    #[inline(always)]
    fn barycentric(&self, ray: &Vector3<f64>, z: f64) -> [f64; 3] {
        if self.n == Vector3::zeros() {
            return [1.0 / 3.0; 3];
        }
        let u = (z * ray.dot(&self.u)).max(0.0);
        let v = (z * ray.dot(&self.v)).max(0.0);
        if u + v > 1.0 {
            // Beyond the far edge: scaled back onto it.
            let inside = 1.0 / (u + v);
            return [0.0, u * inside, v * inside];
        }
        [1.0 - u - v, u, v]
    }
}

impl Renderer {
    /// A renderer with empty scratch buffers.
    pub fn new() -> Self {
        Self::default()
    }

    /// Renders `objects` with intrinsics `k`.
    pub fn render(
        &mut self,
        k: &Intrinsics,
        objects: &[SceneObject<'_>],
        options: &RenderOptions,
    ) -> RenderOutput {
        let mut out = RenderOutput::new(k);
        self.render_into(k, objects, options, &mut out);
        out
    }

    /// Renders into `out`, reusing its buffers.
    pub fn render_into(
        &mut self,
        k: &Intrinsics,
        objects: &[SceneObject<'_>],
        options: &RenderOptions,
        out: &mut RenderOutput,
    ) {
        let drawn = self.visibility(k, objects, options, out);
        let n = k.pixel_count();
        let sized = |wanted: bool| if wanted { n } else { 0 };
        reset(&mut out.normals, sized(options.normals), [0.0; 3]);
        reset(&mut out.color, sized(options.color), [0.0; 3]);
        reset(&mut out.xyz, sized(options.xyz), [0.0; 3]);
        let RenderOutput {
            depth,
            triangle,
            normals,
            color,
            xyz,
            ..
        } = out;
        self.shade(
            k,
            objects,
            options,
            drawn,
            &depth.data,
            triangle,
            |i, _, a| {
                if options.normals {
                    normals[i] = a.normal;
                }
                if options.color {
                    color[i] = a.color;
                }
                if options.xyz {
                    xyz[i] = a.xyz;
                }
            },
        );
    }

    /// Renders like [`Renderer::render_into`], but hands each covered pixel's attributes, in
    /// pixel order (row by row), to `visit` (pixel index, index of its object in `objects`,
    /// the attributes `options` asks for) instead of storing them: `out`'s attribute images
    /// are left empty. For a caller that copies the attributes elsewhere (the FoundationPose
    /// crops into the networks' tensors), this saves clearing, writing and re-reading three
    /// images.
    pub fn render_visiting(
        &mut self,
        k: &Intrinsics,
        objects: &[SceneObject<'_>],
        options: &RenderOptions,
        out: &mut RenderOutput,
        visit: impl FnMut(usize, usize, &Attributes),
    ) {
        let drawn = self.visibility(k, objects, options, out);
        out.normals.clear();
        out.color.clear();
        out.xyz.clear();
        let (depth, triangle) = (&out.depth.data, &out.triangle);
        self.shade(k, objects, options, drawn, depth, triangle, visit);
    }

    /// Pass 1 into `out`: depth, ids and triangles (attribute images untouched). Returns the
    /// box of pixels it drew in.
    fn visibility(
        &mut self,
        k: &Intrinsics,
        objects: &[SceneObject<'_>],
        options: &RenderOptions,
        out: &mut RenderOutput,
    ) -> DrawnBox {
        let n = k.pixel_count();
        out.intrinsics = *k;
        out.depth.width = k.width;
        out.depth.height = k.height;
        reset(&mut out.object_id, n, 0);
        reset(&mut out.triangle, n, u32::MAX);
        reset(&mut self.slot, n, 0);
        reset(&mut out.depth.data, n, 0.0);
        if !self.inv_depth_clear || self.inv_depth.len() != n {
            reset(&mut self.inv_depth, n, 0.0);
        }
        self.inv_depth_clear = false;
        // The pixels drawn in: columns x0..=x1, rows y0..=y1 (empty while x0 > x1).
        let mut drawn = DrawnBox::EMPTY;
        self.cam_vertices.resize_with(objects.len(), Vec::new);

        for (slot, obj) in objects.iter().enumerate() {
            debug_assert!(obj.id != 0, "object id 0 is reserved for background");
            let (r, t) = (obj.pose.rotation_matrix(), obj.pose.translation());
            let verts = &mut self.cam_vertices[slot];
            verts.clear();
            verts.extend(
                obj.mesh
                    .positions
                    .iter()
                    .map(|p| Point3::from(r * p.coords.cast::<f64>() + t)),
            );
            self.screen.clear();
            self.screen.extend(verts.iter().map(|p| {
                let inv_z = 1.0 / p.z;
                let sx = k.fx * p.x * inv_z + k.cx;
                let sy = k.fy * p.y * inv_z + k.cy;
                if p.z >= options.near_m && sx.abs() < GUARD_PX && sy.abs() < GUARD_PX {
                    [sx, sy, inv_z]
                } else {
                    [f64::NAN, f64::NAN, f64::NAN]
                }
            }));
            let mut target = Target {
                k,
                inv_depth: &mut self.inv_depth,
                object_id: &mut out.object_id,
                triangle: &mut out.triangle,
                slot: &mut self.slot,
                id: obj.id,
                slot_id: slot as u16 + 1,
                drawn: &mut drawn,
            };
            let (w, h) = (k.width as i64, k.height as i64);
            // Snapping moves a vertex by less than a sub-pixel: widen the quick-reject box by one
            // so it never rejects a triangle the exact test would draw.
            let slack = 1.0 / SUBPIXEL;
            for (t, tri) in obj.mesh.triangles.iter().enumerate() {
                let [a, b, c] = tri.map(|i| i as usize);
                let (sa, sb, sc) = (self.screen[a], self.screen[b], self.screen[c]);
                if sa[0].is_nan() || sb[0].is_nan() || sc[0].is_nan() {
                    let (pa, pb, pc) = (verts[a], verts[b], verts[c]);
                    if options.cull_back_faces && (pb - pa).cross(&(pc - pa)).dot(&pa.coords) >= 0.0
                    {
                        continue;
                    }
                    clip_and_draw(&mut target, [pa, pb, pc], options.near_m, t as u32);
                    continue;
                }
                // With y pointing down, a triangle facing the camera has negative screen area.
                let area = (sb[0] - sa[0]) * (sc[1] - sa[1]) - (sb[1] - sa[1]) * (sc[0] - sa[0]);
                if options.cull_back_faces && area >= 0.0 {
                    continue;
                }
                let min_x = ceil_i(sa[0].min(sb[0]).min(sc[0]) - slack).max(0);
                let max_x = floor_i(sa[0].max(sb[0]).max(sc[0]) + slack).min(w - 1);
                let min_y = ceil_i(sa[1].min(sb[1]).min(sc[1]) - slack).max(0);
                let max_y = floor_i(sa[1].max(sb[1]).max(sc[1]) + slack).min(h - 1);
                if min_x > max_x || min_y > max_y {
                    continue;
                }
                target.triangle([sa, sb, sc], t as u32);
            }
        }
        let w = k.width as usize;
        for y in drawn.y0..=drawn.y1 {
            let row = y as usize * w;
            for i in row + drawn.x0 as usize..=row + drawn.x1 as usize {
                let inv_z = std::mem::take(&mut self.inv_depth[i]);
                if inv_z > 0.0 {
                    let z = (1.0 / inv_z) as f32;
                    out.depth.data[i] = if z.is_finite() { z } else { 0.0 };
                }
            }
        }
        self.inv_depth_clear = true;
        drawn
    }

    /// Pass 2: the attributes `options` asks for at every covered pixel of the last
    /// [`Renderer::visibility`] (which drew in `drawn`), handed to `visit` in pixel order.
    #[allow(clippy::too_many_arguments)]
    fn shade(
        &mut self,
        k: &Intrinsics,
        objects: &[SceneObject<'_>],
        options: &RenderOptions,
        drawn: DrawnBox,
        depth: &[f32],
        triangle: &[u32],
        mut visit: impl FnMut(usize, usize, &Attributes),
    ) {
        let want_n = options.normals;
        let want_c = options.color;
        let want_x = options.xyz;
        if !(want_n || want_c || want_x) {
            return;
        }
        // Vertex normals turned into the camera once per vertex, not once per pixel.
        self.cam_normals.resize_with(objects.len(), Vec::new);
        for (normals, obj) in self.cam_normals.iter_mut().zip(objects) {
            normals.clear();
            if let Some(ns) = obj.mesh.normals.as_ref().filter(|_| want_n || want_c) {
                let r = obj.pose.rotation_matrix();
                normals.extend(ns.iter().map(|n| r * n.cast::<f64>()));
            }
        }
        self.generation = self.generation.wrapping_add(1);
        if self.generation == 0 {
            // Wrapped: every stamp could pass for this render's.
            self.facets.iter_mut().for_each(|f| f.stamp.fill(0));
            self.generation = 1;
        }
        self.facets.resize_with(objects.len(), Facets::default);
        for (facets, obj) in self.facets.iter_mut().zip(objects) {
            let n = obj.mesh.triangles.len();
            facets.stamp.resize(n, 0);
            facets.facet.resize(n, Facet::default());
        }
        // The viewing rays' slopes by column and row, over the box drawn in.
        if drawn.x0 > drawn.x1 {
            return;
        }
        let (cols, rows) = (
            drawn.x0 as usize..=drawn.x1 as usize,
            drawn.y0 as usize..=drawn.y1 as usize,
        );
        let slope_x: Vec<(usize, f64)> = cols.map(|x| (x, k.ray(x as f64, 0.0).x)).collect();
        let slope_y: Vec<(usize, f64)> = rows.map(|y| (y, k.ray(0.0, y as f64).y)).collect();
        let mut a = Attributes::default();
        for &(y, ry) in &slope_y {
            let row = y * k.width as usize;
            for &(x, rx) in &slope_x {
                let i = row + x;
                let slot = self.slot[i];
                if slot == 0 {
                    continue;
                }
                let o = slot as usize - 1;
                let ray = Vector3::new(rx, ry, 1.0);
                let z = depth[i] as f64;
                if want_x {
                    let p = ray * z;
                    a.xyz = [p.x as f32, p.y as f32, p.z as f32];
                }
                if want_n || want_c {
                    let (obj, t) = (&objects[o], triangle[i] as usize);
                    let tri = obj.mesh.triangles[t].map(|v| v as usize);
                    let facets = &mut self.facets[o];
                    if facets.stamp[t] != self.generation {
                        facets.stamp[t] = self.generation;
                        let (verts, normals) = (&self.cam_vertices[o], &self.cam_normals[o]);
                        facets.facet[t] = Facet::new(obj.mesh, t, &tri, verts, normals, options);
                    }
                    let facet = &facets.facet[t];
                    let normals = &self.cam_normals[o];
                    surface(obj.mesh, facet, t, &tri, normals, &ray, z, options, &mut a);
                }
                visit(i, o, &a);
            }
        }
    }
}

/// The normal and the shaded colour where `ray` meets triangle `t` (vertices `tri`, set up
/// as `facet`, at depth `z`) of `mesh`, whose camera-frame vertex normals are `normals`
/// (empty: none).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn surface(
    mesh: &Mesh,
    facet: &Facet,
    t: usize,
    tri: &[usize; 3],
    normals: &[Vector3<f64>],
    ray: &Vector3<f64>,
    z: f64,
    options: &RenderOptions,
    a: &mut Attributes,
) {
    let bary = facet.barycentric(ray, z);
    // The interpolated normal, where the normals or the pixel's light need it (the face
    // normal's sign does not matter: only |n · ray| and the side facing the camera are used).
    let n = if options.normals || !options.vertex_light {
        (!normals.is_empty())
            .then(|| {
                normals[tri[0]] * bary[0] + normals[tri[1]] * bary[1] + normals[tri[2]] * bary[2]
            })
            .filter(|n| n.norm_squared() > 1e-12)
            .unwrap_or(facet.n)
    } else {
        facet.n
    };
    if options.normals {
        // The unit normal, facing the camera (the ray's reverse where none).
        let n2 = n.norm_squared();
        let normal = if n2 > 0.0 {
            n * (if n.dot(ray) > 0.0 { -1.0 } else { 1.0 } / n2.sqrt())
        } else {
            -ray.normalize()
        };
        a.normal = [normal.x as f32, normal.y as f32, normal.z as f32];
    }
    if options.color {
        let base = facet
            .albedo
            .unwrap_or_else(|| varying_albedo(mesh, t, tri, &bary));
        let light = if options.vertex_light {
            (0..3).map(|k| facet.light[k] * bary[k] as f32).sum()
        } else {
            lambert(&n, ray)
        };
        let shade = options.ambient + options.diffuse * light;
        a.color = base.map(|c| c * shade);
    }
}

/// The cosine between normal `n` and the ray `ray` from the camera, either side (CAD files
/// often have flipped normals); 1 where either is zero.
fn lambert(n: &Vector3<f64>, ray: &Vector3<f64>) -> f32 {
    let norms = (n.norm_squared() * ray.norm_squared()) as f32;
    if norms > 0.0 {
        n.dot(ray).abs() as f32 / norms.sqrt()
    } else {
        1.0
    }
}

/// A covered pixel's attributes (zeros for those not asked for).
#[derive(Clone, Copy, Debug, Default)]
pub struct Attributes {
    /// Camera-frame unit normal facing the camera.
    pub normal: [f32; 3],
    /// Shaded colour, 0..1 per channel.
    pub color: [f32; 3],
    /// Camera-frame point, metres.
    pub xyz: [f32; 3],
}

fn reset<T: Copy>(v: &mut Vec<T>, n: usize, value: T) {
    v.clear();
    v.resize(n, value);
}

/// The base colour of a triangle without a material.
const GREY: [f32; 3] = [0.7, 0.7, 0.7];

/// The base colour of triangle `t` where it is the same all over it (no vertex colours, no
/// texture): its material's diffuse colour, else light grey. `None` where it varies (see
/// [`varying_albedo`]).
fn constant_albedo(mesh: &Mesh, t: usize) -> Option<[f32; 3]> {
    if mesh.colors.is_some() {
        return None;
    }
    match material(mesh, t) {
        None => Some(GREY),
        Some(m) if m.texture.is_some() && mesh.uvs.is_some() => None,
        Some(m) => Some(m.diffuse),
    }
}

/// The base colour at barycentric `bary` of triangle `t` (vertices `tri`) where it varies
/// over it: the vertex colours, else the material's texture.
fn varying_albedo(mesh: &Mesh, t: usize, tri: &[usize; 3], bary: &[f64; 3]) -> [f32; 3] {
    if let Some(colors) = &mesh.colors {
        let mut c = [0.0f32; 3];
        for k in 0..3 {
            for (ch, v) in c.iter_mut().enumerate() {
                *v += colors[tri[k]][ch] * bary[k] as f32;
            }
        }
        return c;
    }
    let texture = material(mesh, t).and_then(|m| m.texture.as_ref());
    let (Some(tex), Some(uvs)) = (texture, &mesh.uvs) else {
        // Not varying after all (constant_albedo answers these).
        return constant_albedo(mesh, t).unwrap_or(GREY);
    };
    let mut uv = [0.0f64; 2];
    for k in 0..3 {
        uv[0] += uvs[tri[k]][0] as f64 * bary[k];
        uv[1] += uvs[tri[k]][1] as f64 * bary[k];
    }
    sample_bilinear(tex, uv[0], uv[1])
}

/// The material of triangle `t`, if it has one.
fn material(mesh: &Mesh, t: usize) -> Option<&crate::mesh::Material> {
    mesh.triangle_material
        .get(t)
        .and_then(|&m| mesh.materials.get(m as usize))
}

/// Bilinear texture lookup, tiling; OBJ's `v = 0` is the bottom row.
fn sample_bilinear(tex: &image::RgbImage, u: f64, v: f64) -> [f32; 3] {
    let (x, y) = (u * tex.width() as f64, (1.0 - v) * tex.height() as f64);
    crate::imaging::bilinear(tex, x, y, crate::imaging::Edge::Wrap).map(|c| c * (1.0 / 255.0))
}
