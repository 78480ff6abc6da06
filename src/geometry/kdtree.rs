//! A static 3-D k-d tree for nearest-neighbour queries (ICP correspondences, metrics,
//! symmetry detection). Built once by median splits; queries never allocate.

use nalgebra::Point3;

/// Nearest-neighbour index over a fixed set of points.
#[derive(Clone, Debug)]
pub struct KdTree {
    /// Points in tree order.
    points: Vec<Point3<f32>>,
    /// Original index of each point in tree order.
    index: Vec<u32>,
}

impl KdTree {
    /// Builds the tree over `points` (indices refer to this slice).
    pub fn new(points: &[Point3<f32>]) -> Self {
        let mut items: Vec<(Point3<f32>, u32)> = points
            .iter()
            .enumerate()
            .map(|(i, p)| (*p, i as u32))
            .collect();
        build(&mut items, 0);
        KdTree {
            points: items.iter().map(|i| i.0).collect(),
            index: items.iter().map(|i| i.1).collect(),
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether the tree is empty.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Index (into the slice given to [`KdTree::new`]) and squared distance of the point
    /// nearest to `q`, if any lies within `max_dist2` (squared).
    pub fn nearest_within(&self, q: &Point3<f32>, max_dist2: f32) -> Option<(usize, f32)> {
        let mut best = (usize::MAX, max_dist2);
        self.search(0, self.points.len(), 0, q, &mut best);
        (best.0 != usize::MAX).then(|| (self.index[best.0] as usize, best.1))
    }

    /// Nearest point to `q`: index and squared distance. `None` only for an empty tree.
    pub fn nearest(&self, q: &Point3<f32>) -> Option<(usize, f32)> {
        self.nearest_within(q, f32::INFINITY)
    }

    /// Every point within `radius` of `q`, appended to `out` as (index, squared distance), in
    /// no particular order.
    pub fn within(&self, q: &Point3<f32>, radius: f32, out: &mut Vec<(usize, f32)>) {
        self.collect(0, self.points.len(), 0, q, radius * radius, out);
    }

    fn collect(
        &self,
        lo: usize,
        hi: usize,
        depth: usize,
        q: &Point3<f32>,
        r2: f32,
        out: &mut Vec<(usize, f32)>,
    ) {
        if lo >= hi {
            return;
        }
        let mid = (lo + hi) / 2;
        let p = &self.points[mid];
        let d2 = (p - q).norm_squared();
        if d2 <= r2 {
            out.push((self.index[mid] as usize, d2));
        }
        let axis = depth % 3;
        let diff = q[axis] - p[axis];
        if diff < 0.0 || diff * diff <= r2 {
            self.collect(lo, mid, depth + 1, q, r2, out);
        }
        if diff >= 0.0 || diff * diff <= r2 {
            self.collect(mid + 1, hi, depth + 1, q, r2, out);
        }
    }

    fn search(&self, lo: usize, hi: usize, depth: usize, q: &Point3<f32>, best: &mut (usize, f32)) {
        if lo >= hi {
            return;
        }
        let mid = (lo + hi) / 2;
        let p = &self.points[mid];
        let d2 = (p - q).norm_squared();
        if d2 < best.1 {
            *best = (mid, d2);
        }
        let axis = depth % 3;
        let diff = q[axis] - p[axis];
        let (near, far) = if diff < 0.0 {
            ((lo, mid), (mid + 1, hi))
        } else {
            ((mid + 1, hi), (lo, mid))
        };
        self.search(near.0, near.1, depth + 1, q, best);
        if diff * diff < best.1 {
            self.search(far.0, far.1, depth + 1, q, best);
        }
    }
}

fn build(items: &mut [(Point3<f32>, u32)], depth: usize) {
    if items.len() <= 1 {
        return;
    }
    let axis = depth % 3;
    let mid = items.len() / 2;
    items.select_nth_unstable_by(mid, |a, b| a.0[axis].total_cmp(&b.0[axis]));
    let (left, right) = items.split_at_mut(mid);
    build(left, depth + 1);
    build(&mut right[1..], depth + 1);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn matches_brute_force() {
        let mut rng = Rng::new(4);
        let pts: Vec<Point3<f32>> = (0..2000)
            .map(|_| {
                Point3::new(
                    rng.uniform() as f32,
                    rng.uniform() as f32,
                    rng.range(0.0, 0.1) as f32,
                )
            })
            .collect();
        let tree = KdTree::new(&pts);
        for _ in 0..500 {
            let q = Point3::new(
                rng.range(-0.2, 1.2) as f32,
                rng.uniform() as f32,
                rng.range(-0.1, 0.2) as f32,
            );
            let (i, d2) = tree.nearest(&q).unwrap();
            let brute = pts
                .iter()
                .map(|p| (p - q).norm_squared())
                .fold(f32::INFINITY, f32::min);
            assert_eq!(d2, brute);
            assert_eq!((pts[i] - q).norm_squared(), d2);
        }
        assert!(
            tree.nearest_within(&Point3::new(5.0, 5.0, 5.0), 1.0)
                .is_none()
        );
        let q = Point3::new(0.5, 0.5, 0.05);
        let mut found = Vec::new();
        tree.within(&q, 0.1, &mut found);
        let mut found: Vec<usize> = found.into_iter().map(|f| f.0).collect();
        found.sort();
        let brute: Vec<usize> = (0..pts.len())
            .filter(|&i| (pts[i] - q).norm_squared() <= 0.01)
            .collect();
        assert_eq!(found, brute);
    }
}
