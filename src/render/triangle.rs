//! Pass 1 of the rasteriser for one triangle: clipping in 3D against the near plane and the
//! guard band, snapping to the sub-pixel grid, the fixed-point edge functions with the top-left
//! rule, and the perspective-correct depth test (see `raster.rs` for the whole picture).

use nalgebra::Point3;

use crate::geometry::Intrinsics;

/// Sub-pixel precision of the coverage test: 1/256 pixel.
pub(super) const SUBPIXEL: f64 = 256.0;
/// Screen coordinates beyond ±this many pixels are clipped away before snapping, which keeps
/// the fixed-point edge products inside i64.
pub(super) const GUARD_PX: f64 = (1 << 20) as f64;

/// The buffers pass 1 writes for one object.
pub(super) struct Target<'a> {
    pub(super) k: &'a Intrinsics,
    /// `1/z` of the nearest surface so far, 0 where none.
    pub(super) inv_depth: &'a mut [f64],
    pub(super) object_id: &'a mut [u16],
    pub(super) triangle: &'a mut [u32],
    pub(super) slot: &'a mut [u16],
    pub(super) id: u16,
    pub(super) slot_id: u16,
    /// The pixels whose depth was tested, grown by every triangle.
    pub(super) drawn: &'a mut DrawnBox,
}

/// A box of pixels, inclusive; empty while `x0 > x1`.
#[derive(Clone, Copy, Debug)]
pub(super) struct DrawnBox {
    pub(super) x0: i64,
    pub(super) x1: i64,
    pub(super) y0: i64,
    pub(super) y1: i64,
}

impl DrawnBox {
    pub(super) const EMPTY: DrawnBox = DrawnBox {
        x0: i64::MAX,
        x1: -1,
        y0: i64::MAX,
        y1: -1,
    };

    pub(super) fn union(&self, o: &DrawnBox) -> DrawnBox {
        DrawnBox {
            x0: self.x0.min(o.x0),
            x1: self.x1.max(o.x1),
            y0: self.y0.min(o.y0),
            y1: self.y1.max(o.y1),
        }
    }
}

impl Target<'_> {
    /// Rasterises one triangle given as screen `[x, y, 1/z]` per vertex.
    pub(super) fn triangle(&mut self, v: [[f64; 3]; 3], tri: u32) {
        // Truncation, not rounding: any deterministic snap keeps shared edges consistent, and
        // `as` is one instruction where `round` is a libm call on baseline x86-64.
        let fixed = |c: f64| (c * SUBPIXEL) as i64;
        let mut p = v.map(|s| (fixed(s[0]), fixed(s[1])));
        let mut v = v;
        let area = edge(p[0], p[1], p[2]);
        if area == 0 {
            return;
        }
        if area < 0 {
            p.swap(1, 2);
            v.swap(1, 2);
        }
        let (w, h) = (self.k.width as i64, self.k.height as i64);
        let sub = SUBPIXEL as i64;
        let min_x = p.iter().map(|q| q.0).min().unwrap();
        let max_x = p.iter().map(|q| q.0).max().unwrap();
        let min_y = p.iter().map(|q| q.1).min().unwrap();
        let max_y = p.iter().map(|q| q.1).max().unwrap();
        // Pixels whose centres (multiples of `sub`) lie in the box, clamped to the image.
        let x0 = div_ceil(min_x, sub).max(0);
        let x1 = max_x.div_euclid(sub).min(w - 1);
        let y0 = div_ceil(min_y, sub).max(0);
        let y1 = max_y.div_euclid(sub).min(h - 1);
        if x0 > x1 || y0 > y1 {
            return;
        }
        *self.drawn = self.drawn.union(&DrawnBox { x0, x1, y0, y1 });
        // Edge e_i is opposite vertex i: e0 = (p1 → p2), e1 = (p2 → p0), e2 = (p0 → p1).
        let edges = [(p[1], p[2]), (p[2], p[0]), (p[0], p[1])];
        let bias = edges.map(|(a, b)| {
            let (dx, dy) = (b.0 - a.0, b.1 - a.1);
            if dy < 0 || (dy == 0 && dx > 0) { 0 } else { -1 }
        });
        let step_x = edges.map(|(a, b)| -(b.1 - a.1) * sub);
        let step_y = edges.map(|(a, b)| (b.0 - a.0) * sub);
        let start = (x0 * sub, y0 * sub);
        let mut row = [0i64; 3];
        for i in 0..3 {
            row[i] = edge(edges[i].0, edges[i].1, start) + bias[i];
        }
        let plane = InvDepthPlane::new(&v);
        let area = area.abs() as f64;
        // Walk the shorter side of the box and solve each line's span along the longer one,
        // so a long thin triangle costs its covered pixels plus its short side, not its box.
        // Spans come from a float solve; it is widened by far more than its rounding error
        // (< 1e-11 pixel here), so it never drops a pixel, and every pixel is still tested
        // exactly in integers.
        let by_rows = (y1 - y0) <= (x1 - x0);
        let (outer, inner, outer_step, inner_step) = if by_rows {
            ((y0, y1), (x0, x1), step_y, step_x)
        } else {
            ((x0, x1), (y0, y1), step_x, step_y)
        };
        let inv_step = inner_step.map(|a| if a != 0 { 1.0 / a as f64 } else { 0.0 });
        // A span's ends are clamped a pixel beyond the line, which leaves an empty span empty.
        let beyond = (inner.1 - inner.0 + 1) as f64;
        let mut line = row;
        for o in outer.0..=outer.1 {
            let (mut lo, mut hi) = inner;
            for i in 0..3 {
                let (e, a) = (line[i], inner_step[i]);
                if a > 0 {
                    if e < 0 {
                        let start = -e as f64 * inv_step[i] - 1e-6;
                        lo = lo.max(inner.0 + ceil_i(start.min(beyond)));
                    }
                } else if a < 0 {
                    let end = e as f64 * -inv_step[i] + 1e-6;
                    hi = hi.min(inner.0 + floor_i(end.clamp(-1.0, beyond)));
                } else if e < 0 {
                    hi = lo - 1;
                }
            }
            for q in lo..=hi {
                let d = q - inner.0;
                let e = [0, 1, 2].map(|i| line[i] + inner_step[i] * d);
                if (e[0] | e[1] | e[2]) < 0 {
                    continue;
                }
                let (x, y) = if by_rows { (q, o) } else { (o, q) };
                let inv_z = match &plane {
                    Some(pl) => pl.at(x as f64, y as f64),
                    None => {
                        let l = [0, 1, 2].map(|i| (e[i] - bias[i]) as f64 / area);
                        l[0] * v[0][2] + l[1] * v[1][2] + l[2] * v[2][2]
                    }
                };
                let i = (y * w + x) as usize;
                if inv_z > self.inv_depth[i] {
                    self.inv_depth[i] = inv_z;
                    self.object_id[i] = self.id;
                    self.triangle[i] = tri;
                    self.slot[i] = self.slot_id;
                }
            }
            for i in 0..3 {
                line[i] += outer_step[i];
            }
        }
    }
}

fn edge(a: (i64, i64), b: (i64, i64), p: (i64, i64)) -> i64 {
    (b.0 - a.0) * (p.1 - a.1) - (b.1 - a.1) * (p.0 - a.0)
}

/// Arguments of [`floor_i`] and [`ceil_i`] lie within ±this (a screen coordinate inside the
/// guard band, with room to spare).
const FLOOR_RANGE: f64 = 2.0 * GUARD_PX;

/// `⌊x⌋` for `|x| ≤ FLOOR_RANGE`: shifted positive, where truncation is the floor (one
/// conversion, where truncating and checking takes two and a compare; `floor` is a libm
/// call on baseline x86-64). The shift costs precision: the result is one too large where `x`
/// lies less than 2⁻³¹ below an integer, far inside the margins the callers leave (a span
/// or a box one pixel wider, whose pixels are then tested exactly).
pub(super) fn floor_i(x: f64) -> i64 {
    debug_assert!(x.abs() <= FLOOR_RANGE, "{x}");
    (x + FLOOR_RANGE) as i64 - FLOOR_RANGE as i64
}

/// `⌈x⌉` for `|x| ≤ FLOOR_RANGE` (see [`floor_i`]).
pub(super) fn ceil_i(x: f64) -> i64 {
    -floor_i(-x)
}

fn div_ceil(a: i64, b: i64) -> i64 {
    -((-a).div_euclid(b))
}

/// `1/z` as an affine function of screen coordinates, from the exact (unsnapped) vertices.
struct InvDepthPlane {
    a: f64,
    b: f64,
    c: f64,
}

impl InvDepthPlane {
    fn new(v: &[[f64; 3]; 3]) -> Option<Self> {
        let (x0, y0, w0) = (v[0][0], v[0][1], v[0][2]);
        let (dx1, dy1, dw1) = (v[1][0] - x0, v[1][1] - y0, v[1][2] - w0);
        let (dx2, dy2, dw2) = (v[2][0] - x0, v[2][1] - y0, v[2][2] - w0);
        let det = dx1 * dy2 - dx2 * dy1;
        if det.abs() < 1e-9 {
            return None;
        }
        let a = (dw1 * dy2 - dw2 * dy1) / det;
        let b = (dx1 * dw2 - dx2 * dw1) / det;
        Some(InvDepthPlane {
            a,
            b,
            c: w0 - a * x0 - b * y0,
        })
    }

    fn at(&self, x: f64, y: f64) -> f64 {
        self.a * x + self.b * y + self.c
    }
}

/// Clips a camera-frame triangle against the near plane and the guard band, then draws the
/// pieces (a convex polygon, fanned into triangles).
pub(super) fn clip_and_draw(target: &mut Target<'_>, tri: [Point3<f64>; 3], near: f64, id: u32) {
    let k = *target.k;
    // Half-spaces a·x + b·y + c·z + d ≥ 0.
    let planes = [
        [0.0, 0.0, 1.0, -near],
        [k.fx, 0.0, k.cx + GUARD_PX * 0.5, 0.0],
        [-k.fx, 0.0, GUARD_PX * 0.5 - k.cx, 0.0],
        [0.0, k.fy, k.cy + GUARD_PX * 0.5, 0.0],
        [0.0, -k.fy, GUARD_PX * 0.5 - k.cy, 0.0],
    ];
    let mut poly: Vec<Point3<f64>> = tri.to_vec();
    for pl in planes {
        let dist = |p: &Point3<f64>| pl[0] * p.x + pl[1] * p.y + pl[2] * p.z + pl[3];
        let mut next = Vec::with_capacity(poly.len() + 2);
        for i in 0..poly.len() {
            let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
            let (da, db) = (dist(&a), dist(&b));
            if da >= 0.0 {
                next.push(a);
            }
            if (da >= 0.0) != (db >= 0.0) {
                let s = da / (da - db);
                next.push(a + (b - a) * s);
            }
        }
        poly = next;
        if poly.len() < 3 {
            return;
        }
    }
    let screen: Vec<[f64; 3]> = poly
        .iter()
        .map(|p| {
            let inv_z = 1.0 / p.z;
            [k.fx * p.x * inv_z + k.cx, k.fy * p.y * inv_z + k.cy, inv_z]
        })
        .collect();
    for i in 1..screen.len() - 1 {
        target.triangle([screen[0], screen[i], screen[i + 1]], id);
    }
}
