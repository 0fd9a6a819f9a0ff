//! A k-d tree over a caller-provided index buffer, for k-nearest-neighbour
//! queries on a few thousand points without allocating.
//!
//! The tree is implicit: building reorders a slice of point indices in place so
//! that every subrange `[lo, hi)` has its median (by the subrange's split axis) at
//! `(lo + hi) / 2`, points before it no greater and points after it no smaller on
//! that axis. The split axis cycles x, y, z with depth. No node structure is
//! stored, so the only memory is one `u32` per point.
//!
//! Why not a crate: kiddo's `ImmutableKdTree` (fastest measured here) allocates
//! on every build, which the core may not do per frame; its `MutableKdTree`
//! fails when many points share a coordinate, which back-projected depth
//! produces. This tree is exact for any input, duplicates included (it is checked
//! against brute force in the tests).

use heapless::Vec;

/// Largest `k` a query supports.
pub const MAX_K: usize = 64;

/// A neighbour found by a query: squared distance and the point's index.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    /// Squared Euclidean distance to the query point.
    pub dist2: f64,
    /// Index of the point in the slice the tree was built over.
    pub index: u32,
}

/// Errors building a tree.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SpatialError {
    /// The index buffer is shorter than the number of points.
    #[error("index buffer holds {capacity} entries but the cloud has {points} points")]
    BufferTooSmall {
        /// Entries the buffer holds.
        capacity: usize,
        /// Points to index.
        points: usize,
    },
    /// More points than a `u32` index can name.
    #[error("{0} points exceed the u32 index range")]
    TooManyPoints(usize),
}

/// An implicit k-d tree borrowing the points and an index buffer.
pub struct KdTree<'a> {
    points: &'a [[f32; 3]],
    order: &'a [u32],
}

impl<'a> KdTree<'a> {
    /// Builds the tree over `points`, using the first `points.len()` entries of
    /// `buffer` for the index order. O(n log n), no allocation.
    pub fn build(points: &'a [[f32; 3]], buffer: &'a mut [u32]) -> Result<Self, SpatialError> {
        let n = points.len();
        if n > u32::MAX as usize {
            return Err(SpatialError::TooManyPoints(n));
        }
        if buffer.len() < n {
            return Err(SpatialError::BufferTooSmall {
                capacity: buffer.len(),
                points: n,
            });
        }
        let order = &mut buffer[..n];
        for (i, slot) in order.iter_mut().enumerate() {
            *slot = i as u32;
        }
        partition(points, order, 0);
        Ok(KdTree { points, order })
    }

    /// Number of points in the tree.
    pub fn len(&self) -> usize {
        self.order.len()
    }

    /// True if the tree holds no points.
    pub fn is_empty(&self) -> bool {
        self.order.is_empty()
    }

    /// The `k` nearest points to `query` (fewer if the tree holds fewer), sorted
    /// by increasing distance. A point at the query position itself is included
    /// (distance 0). `k` is clamped to [`MAX_K`].
    pub fn nearest(&self, query: [f32; 3], k: usize, out: &mut Vec<Neighbour, MAX_K>) {
        out.clear();
        let k = k.min(MAX_K);
        if k == 0 {
            return;
        }
        let q = [query[0] as f64, query[1] as f64, query[2] as f64];
        self.search(&q, k, 0, self.order.len(), 0, out);
        out.sort_unstable_by(|a, b| a.dist2.total_cmp(&b.dist2).then(a.index.cmp(&b.index)));
    }

    fn search(
        &self,
        q: &[f64; 3],
        k: usize,
        lo: usize,
        hi: usize,
        depth: usize,
        best: &mut Vec<Neighbour, MAX_K>,
    ) {
        if lo >= hi {
            return;
        }
        let mid = (lo + hi) / 2;
        let idx = self.order[mid];
        let p = self.points[idx as usize];
        let dist2 = dist2(q, &p);
        offer(best, k, Neighbour { dist2, index: idx });

        let axis = depth % 3;
        let diff = q[axis] - p[axis] as f64;
        let (near, far) = if diff <= 0.0 {
            ((lo, mid), (mid + 1, hi))
        } else {
            ((mid + 1, hi), (lo, mid))
        };
        self.search(q, k, near.0, near.1, depth + 1, best);
        if best.len() < k || diff * diff <= worst(best) {
            self.search(q, k, far.0, far.1, depth + 1, best);
        }
    }
}

fn dist2(q: &[f64; 3], p: &[f32; 3]) -> f64 {
    let dx = q[0] - p[0] as f64;
    let dy = q[1] - p[1] as f64;
    let dz = q[2] - p[2] as f64;
    dx * dx + dy * dy + dz * dz
}

fn worst(best: &Vec<Neighbour, MAX_K>) -> f64 {
    best.iter()
        .map(|n| n.dist2)
        .fold(f64::NEG_INFINITY, f64::max)
}

/// Keeps the `k` smallest candidates seen so far (an unsorted bounded set; k is
/// small, so a linear scan for the worst beats a heap here).
fn offer(best: &mut Vec<Neighbour, MAX_K>, k: usize, cand: Neighbour) {
    if best.len() < k {
        // Cannot fail: len < k <= MAX_K.
        let _ = best.push(cand);
        return;
    }
    let (wi, w) =
        best.iter().enumerate().fold(
            (0, best[0]),
            |acc, (i, n)| if worse(n, &acc.1) { (i, *n) } else { acc },
        );
    if worse(&w, &cand) {
        best[wi] = cand;
    }
}

/// Total order on neighbours: larger distance is worse, then larger index.
fn worse(a: &Neighbour, b: &Neighbour) -> bool {
    a.dist2
        .total_cmp(&b.dist2)
        .then(a.index.cmp(&b.index))
        .is_gt()
}

fn partition(points: &[[f32; 3]], order: &mut [u32], depth: usize) {
    if order.len() <= 1 {
        return;
    }
    let axis = depth % 3;
    let mid = order.len() / 2;
    order.select_nth_unstable_by(mid, |&a, &b| {
        points[a as usize][axis].total_cmp(&points[b as usize][axis])
    });
    let (left, rest) = order.split_at_mut(mid);
    partition(points, left, depth + 1);
    partition(points, &mut rest[1..], depth + 1);
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn brute(points: &[[f32; 3]], q: [f32; 3], k: usize) -> std::vec::Vec<f64> {
        let qd = [q[0] as f64, q[1] as f64, q[2] as f64];
        let mut d: std::vec::Vec<f64> = points.iter().map(|p| dist2(&qd, p)).collect();
        d.sort_by(f64::total_cmp);
        d.truncate(k);
        d
    }

    #[test]
    fn matches_brute_force_with_many_duplicates() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        // Coordinates on a coarse lattice: many shared coordinates and exact
        // duplicate points, as back-projected depth gives.
        let points: std::vec::Vec<[f32; 3]> = (0..800)
            .map(|_| {
                [
                    rng.random_range(0..12) as f32 * 0.005,
                    rng.random_range(0..12) as f32 * 0.005,
                    rng.random_range(0..3) as f32 * 0.005,
                ]
            })
            .collect();
        let mut buf = [0u32; 800];
        let tree = KdTree::build(&points, &mut buf).unwrap();
        let mut out = Vec::new();
        for (i, &q) in points.iter().enumerate().step_by(7) {
            tree.nearest(q, 50, &mut out);
            let got: std::vec::Vec<f64> = out.iter().map(|n| n.dist2).collect();
            assert_eq!(got, brute(&points, q, 50), "query {i}");
        }
    }

    #[test]
    fn fewer_points_than_k_returns_all() {
        let points = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0]];
        let mut buf = [0u32; 3];
        let tree = KdTree::build(&points, &mut buf).unwrap();
        let mut out = Vec::new();
        tree.nearest([0.0, 0.0, 0.0], 50, &mut out);
        let d: std::vec::Vec<f64> = out.iter().map(|n| n.dist2).collect();
        assert_eq!(d, [0.0, 1.0, 4.0]);
        assert_eq!(out[0].index, 0);
    }

    #[test]
    fn buffer_too_small_is_an_error() {
        let points = [[0.0; 3]; 4];
        let mut buf = [0u32; 3];
        assert_eq!(
            KdTree::build(&points, &mut buf).err(),
            Some(SpatialError::BufferTooSmall {
                capacity: 3,
                points: 4
            })
        );
    }
}
