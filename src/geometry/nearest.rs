//! Exact nearest-neighbour queries in constant time near a fixed point set: a voxel grid over
//! the points' box, padded by a reach, whose every cell lists the only points that can be
//! nearest to a query in it (ICP's correspondences, issue 13: the k-d tree's descent was 80 %
//! of a registration).
//!
//! For a cell with centre `c`, half-diagonal `h` and `r0` the distance from `c` to its nearest
//! point, the nearest point to any `q` in the cell lies within `r0 + 2h` of `c`
//! (`|s − c| ≤ |s − q| + h ≤ |s0 − q| + h ≤ r0 + 2h`), and a point within `reach` of `q` lies
//! within `reach + h` of `c`. The cell lists the points within the smaller of the two radii,
//! sorted by their distance to `c`; a query scans them until that distance, less `|q − c|`, passes
//! the best found. So the answer is the k-d tree's (up to exact ties), for any query whose
//! search radius is at most `reach`; a wider search goes to the tree. A cell's list is made
//! the first time a query lands in it, or all at once by [`NearestGrid::warm`] (what the daemon
//! and `eval` do when a part is put to use: otherwise the first registrations pay for the
//! cells they visit, 180 ms against 36 ms on the 52 k-triangle gear).

use std::sync::OnceLock;

use nalgebra::{Point3, Vector3};

use super::KdTree;

/// A cell's candidates: (point index, distance to the cell's centre), nearest first.
type Candidates = Box<[(u32, f32)]>;

/// Nearest-point index: a grid of candidate lists, with a k-d tree for wide searches.
#[derive(Clone, Debug)]
pub struct NearestGrid {
    points: Vec<Point3<f32>>,
    tree: KdTree,
    /// Corner of cell (0, 0, 0).
    origin: Point3<f32>,
    cell: f32,
    dims: [usize; 3],
    reach: f32,
    /// Per cell, once visited: (point index, distance to the cell's centre), nearest first.
    cells: Vec<OnceLock<Candidates>>,
}

impl NearestGrid {
    /// The index over `points` with cells of side `cell_m`, exact for searches up to
    /// `reach_m`. At most `max_cells` cells: a larger grid is made coarser.
    pub fn new(points: &[Point3<f32>], cell_m: f32, reach_m: f32, max_cells: usize) -> Self {
        let tree = KdTree::new(points);
        let (mut lo, mut hi) = (
            Point3::from(Vector3::repeat(f32::INFINITY)),
            Point3::from(Vector3::repeat(f32::NEG_INFINITY)),
        );
        for p in points {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        if points.is_empty() || cell_m.is_nan() || cell_m <= 0.0 {
            return NearestGrid {
                points: points.to_vec(),
                tree,
                origin: Point3::origin(),
                cell: 1.0,
                dims: [0; 3],
                reach: 0.0,
                cells: Vec::new(),
            };
        }
        let reach = reach_m.max(0.0);
        let pad = Vector3::repeat(reach);
        let (lo, hi) = (lo - pad, hi + pad);
        let extent = hi - lo;
        let mut cell = cell_m;
        let dims_for = |cell: f32| -> [usize; 3] {
            extent.map(|e| ((e / cell).ceil() as usize).max(1)).into()
        };
        while dims_for(cell).iter().product::<usize>() > max_cells.max(1) {
            cell *= 1.25;
        }
        let dims = dims_for(cell);
        let cells = (0..dims.iter().product::<usize>())
            .map(|_| OnceLock::new())
            .collect();
        NearestGrid {
            points: points.to_vec(),
            tree,
            origin: lo,
            cell,
            dims,
            reach,
            cells,
        }
    }

    /// The candidates of the cell centred at `c`.
    fn candidates(&self, c: &Point3<f32>) -> Candidates {
        let h = 0.5 * self.cell * 3f32.sqrt();
        let r0 = self
            .tree
            .nearest(c)
            .map_or(f32::INFINITY, |(_, d2)| d2.sqrt());
        let radius = (r0 + 2.0 * h).min(self.reach + h);
        let mut found = Vec::new();
        if r0 <= radius {
            self.tree.within(c, radius, &mut found);
        }
        found.sort_by(|a, b| a.1.total_cmp(&b.1));
        found.iter().map(|&(p, d2)| (p as u32, d2.sqrt())).collect()
    }

    /// Makes every cell's list now (what the first queries in each cell would do), so that no
    /// later query pays for one: the answers are the same either way.
    pub fn warm(&self) {
        for k in 0..self.dims[2] {
            for j in 0..self.dims[1] {
                for i in 0..self.dims[0] {
                    let cell = (k * self.dims[1] + j) * self.dims[0] + i;
                    let c = self.origin
                        + Vector3::new(i as f32 + 0.5, j as f32 + 0.5, k as f32 + 0.5) * self.cell;
                    self.cells[cell].get_or_init(|| self.candidates(&c));
                }
            }
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether there are no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Cells, cells visited so far and their listed candidates, for the cost report.
    pub fn size(&self) -> (usize, usize, usize) {
        let visited = self.cells.iter().filter_map(|c| c.get());
        let (n, items) = visited.fold((0, 0), |(n, i), c| (n + 1, i + c.len()));
        (self.cells.len(), n, items)
    }

    /// The k-d tree over the same points.
    pub fn tree(&self) -> &KdTree {
        &self.tree
    }

    /// Index and squared distance of the point nearest to `q`, if one lies within `max_dist2`
    /// (squared): the same answer as [`KdTree::nearest_within`].
    pub fn nearest_within(&self, q: &Point3<f32>, max_dist2: f32) -> Option<(usize, f32)> {
        if max_dist2 > self.reach * self.reach {
            return self.tree.nearest_within(q, max_dist2);
        }
        let rel = (q - self.origin) / self.cell;
        let (fi, fj, fk) = (rel.x.floor(), rel.y.floor(), rel.z.floor());
        if fi < 0.0
            || fj < 0.0
            || fk < 0.0
            || fi >= self.dims[0] as f32
            || fj >= self.dims[1] as f32
            || fk >= self.dims[2] as f32
        {
            // Outside the box padded by the reach: farther than the search radius from all.
            return None;
        }
        let (i, j, k) = (fi as usize, fj as usize, fk as usize);
        let cell = (k * self.dims[1] + j) * self.dims[0] + i;
        let c = self.origin + Vector3::new(fi + 0.5, fj + 0.5, fk + 0.5) * self.cell;
        let dq = (q - c).norm();
        let mut best = (usize::MAX, max_dist2);
        let mut best_d = max_dist2.sqrt();
        for &(p, dc) in self.cells[cell].get_or_init(|| self.candidates(&c)).iter() {
            if dc - dq > best_d {
                break;
            }
            let d2 = (self.points[p as usize] - q).norm_squared();
            if d2 < best.1 {
                best = (p as usize, d2);
                best_d = d2.sqrt();
            }
        }
        (best.0 != usize::MAX).then_some(best)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn answers_as_the_tree_does_within_reach_and_beyond() {
        // Points on two planes (a thin part's faces), queries anywhere around.
        let mut rng = Rng::new(11);
        let pts: Vec<Point3<f32>> = (0..3000)
            .map(|i| {
                let z = if i % 2 == 0 { 0.0 } else { 0.006 };
                Point3::new(
                    rng.range(-0.02, 0.02) as f32,
                    rng.range(-0.02, 0.02) as f32,
                    z,
                )
            })
            .collect();
        let grid = NearestGrid::new(&pts, 0.0015, 0.01, 1 << 20);
        // The same index filled before any query: every cell listed, the same answers.
        let warm = NearestGrid::new(&pts, 0.0015, 0.01, 1 << 20);
        warm.warm();
        let (cells, visited, _) = warm.size();
        assert_eq!(visited, cells);
        let tree = KdTree::new(&pts);
        for n in 0..4000 {
            let q = Point3::new(
                rng.range(-0.04, 0.04) as f32,
                rng.range(-0.04, 0.04) as f32,
                rng.range(-0.02, 0.026) as f32,
            );
            let gate = [0.001f32, 0.004, 0.01, 0.03][n % 4];
            let want = tree.nearest_within(&q, gate * gate);
            let got = grid.nearest_within(&q, gate * gate);
            assert_eq!(
                got.map(|g| g.1),
                want.map(|w| w.1),
                "query {q:?} gate {gate}"
            );
            assert_eq!(
                warm.nearest_within(&q, gate * gate),
                got,
                "warm: query {q:?}"
            );
        }
    }

    #[test]
    fn a_grid_too_large_is_made_coarser() {
        let pts = vec![Point3::new(0.0f32, 0.0, 0.0), Point3::new(1.0, 1.0, 1.0)];
        let grid = NearestGrid::new(&pts, 0.001, 0.1, 1000);
        assert!(grid.size().0 <= 1000);
        assert_eq!(
            grid.nearest_within(&Point3::new(0.95, 0.97, 1.0), 0.01)
                .map(|g| g.0),
            Some(1)
        );
    }
}
