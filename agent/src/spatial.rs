//! A k-d tree over a caller-provided index buffer, for k-nearest-neighbour
//! queries on a few thousand points without allocating.
//!
//! The tree is implicit: building reorders a slice of point indices in place so
//! that every subrange `[lo, hi)` longer than a leaf has its median (by the
//! subrange's split axis, the axis of largest extent) at `(lo + hi) / 2`, points
//! before it no greater and points after it no smaller on that axis; the split
//! axis is kept in a byte at the median's position. Leaves of up to
//! [`LEAF`] points are scanned linearly. No node structure is stored, so the
//! memory is one `u32` and one `u8` per point.
//!
//! Why not a crate: kiddo's `ImmutableKdTree` (fastest measured here) allocates
//! on every build, which the core may not do per frame; its `MutableKdTree`
//! fails when many points share a coordinate, which back-projected depth
//! produces. The k best candidates live in a fixed-size max-heap. This tree is exact for any input, duplicates included (it is checked
//! against brute force in the tests).

use core::cmp::Ordering;
use heapless::Vec;

/// Subranges of at most this many points are leaves, scanned linearly.
pub const LEAF: usize = 8;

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
    axes: &'a [u8],
}

impl<'a> KdTree<'a> {
    /// Builds the tree over `points`, using the first `points.len()` entries of
    /// `buffer` for the index order and of `axes` for the split axes.
    /// O(n log n), no allocation.
    pub fn build(
        points: &'a [[f32; 3]],
        buffer: &'a mut [u32],
        axes: &'a mut [u8],
    ) -> Result<Self, SpatialError> {
        let n = points.len();
        if n > u32::MAX as usize {
            return Err(SpatialError::TooManyPoints(n));
        }
        if buffer.len() < n || axes.len() < n {
            return Err(SpatialError::BufferTooSmall {
                capacity: buffer.len().min(axes.len()),
                points: n,
            });
        }
        let order = &mut buffer[..n];
        let axes = &mut axes[..n];
        for (i, slot) in order.iter_mut().enumerate() {
            *slot = i as u32;
        }
        partition(points, order, axes);
        Ok(KdTree {
            points,
            order,
            axes,
        })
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
    /// by increasing distance, ties by index. A point at the query position
    /// itself is included (distance 0). `k` is clamped to [`MAX_K`].
    pub fn nearest(&self, query: [f32; 3], k: usize, out: &mut Vec<Neighbour, MAX_K>) {
        self.nearest_unordered(query, k, out);
        out.sort_unstable_by_key(|a| Candidate(*a));
    }

    /// The same set as [`nearest`](Self::nearest), in no particular (but
    /// deterministic) order: for callers that only aggregate, it saves a sort.
    pub fn nearest_unordered(&self, query: [f32; 3], k: usize, out: &mut Vec<Neighbour, MAX_K>) {
        out.clear();
        let k = k.min(MAX_K);
        if k == 0 {
            return;
        }
        let q = [query[0] as f64, query[1] as f64, query[2] as f64];
        let mut best = KBest::new(k);
        self.search(&q, 0, self.order.len(), &mut best);
        for c in &best.items[..best.len] {
            // Cannot fail: at most k <= MAX_K items.
            let _ = out.push(c.0);
        }
    }

    fn search(&self, q: &[f64; 3], lo: usize, hi: usize, best: &mut KBest) {
        if hi - lo <= LEAF {
            for &idx in &self.order[lo..hi] {
                best.offer(q, idx, &self.points[idx as usize]);
            }
            return;
        }
        let mid = (lo + hi) / 2;
        let idx = self.order[mid];
        let p = self.points[idx as usize];
        best.offer(q, idx, &p);
        let axis = self.axes[mid] as usize;
        let diff = q[axis] - p[axis] as f64;
        let (near, far) = if diff <= 0.0 {
            ((lo, mid), (mid + 1, hi))
        } else {
            ((mid + 1, hi), (lo, mid))
        };
        self.search(q, near.0, near.1, best);
        if best.len < best.k || diff * diff <= best.items[0].0.dist2 {
            self.search(q, far.0, far.1, best);
        }
    }
}

/// The `k` best candidates so far, as a binary max-heap in a fixed array: the
/// worst is at the root, and a better candidate replaces it with one sift-down.
struct KBest {
    items: [Candidate; MAX_K],
    len: usize,
    k: usize,
}

impl KBest {
    fn new(k: usize) -> Self {
        KBest {
            items: [Candidate(Neighbour {
                dist2: 0.0,
                index: 0,
            }); MAX_K],
            len: 0,
            k,
        }
    }

    fn offer(&mut self, q: &[f64; 3], index: u32, p: &[f32; 3]) {
        let cand = Candidate(Neighbour {
            dist2: dist2(q, p),
            index,
        });
        if self.len < self.k {
            // Sift up.
            let mut i = self.len;
            self.items[i] = cand;
            self.len += 1;
            while i > 0 {
                let parent = (i - 1) / 2;
                if self.items[parent] >= self.items[i] {
                    break;
                }
                self.items.swap(parent, i);
                i = parent;
            }
        } else if cand < self.items[0] {
            // Replace the worst and sift down.
            self.items[0] = cand;
            let mut i = 0;
            loop {
                let l = 2 * i + 1;
                if l >= self.len {
                    break;
                }
                let r = l + 1;
                let c = if r < self.len && self.items[r] > self.items[l] {
                    r
                } else {
                    l
                };
                if self.items[i] >= self.items[c] {
                    break;
                }
                self.items.swap(i, c);
                i = c;
            }
        }
    }
}

fn dist2(q: &[f64; 3], p: &[f32; 3]) -> f64 {
    let dx = q[0] - p[0] as f64;
    let dy = q[1] - p[1] as f64;
    let dz = q[2] - p[2] as f64;
    dx * dx + dy * dy + dz * dz
}

/// A neighbour ordered by distance, then index (a total order, so results do
/// not depend on the search order even with ties).
#[derive(Debug, Clone, Copy)]
struct Candidate(Neighbour);

impl PartialEq for Candidate {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}

impl Eq for Candidate {}

impl PartialOrd for Candidate {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Candidate {
    fn cmp(&self, other: &Self) -> Ordering {
        self.0
            .dist2
            .total_cmp(&other.0.dist2)
            .then(self.0.index.cmp(&other.0.index))
    }
}

fn partition(points: &[[f32; 3]], order: &mut [u32], axes: &mut [u8]) {
    if order.len() <= LEAF {
        return;
    }
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for &i in order.iter() {
        for a in 0..3 {
            lo[a] = lo[a].min(points[i as usize][a]);
            hi[a] = hi[a].max(points[i as usize][a]);
        }
    }
    let spread = |a: usize| hi[a] - lo[a];
    let axis = if spread(0) >= spread(1) && spread(0) >= spread(2) {
        0
    } else if spread(1) >= spread(2) {
        1
    } else {
        2
    };
    let mid = order.len() / 2;
    order.select_nth_unstable_by(mid, |&a, &b| {
        points[a as usize][axis].total_cmp(&points[b as usize][axis])
    });
    axes[mid] = axis as u8;
    let (left, rest) = order.split_at_mut(mid);
    let (left_axes, rest_axes) = axes.split_at_mut(mid);
    partition(points, left, left_axes);
    partition(points, &mut rest[1..], &mut rest_axes[1..]);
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
        let mut axes = [0u8; 800];
        let tree = KdTree::build(&points, &mut buf, &mut axes).unwrap();
        let mut out = Vec::new();
        for (i, &q) in points.iter().enumerate().step_by(7) {
            tree.nearest(q, 50, &mut out);
            let got: std::vec::Vec<f64> = out.iter().map(|n| n.dist2).collect();
            assert_eq!(got, brute(&points, q, 50), "query {i}");
        }
    }

    #[test]
    fn unordered_holds_the_same_set() {
        let points: std::vec::Vec<[f32; 3]> = (0..300)
            .map(|i| {
                [
                    (i % 17) as f32 * 0.01,
                    (i % 13) as f32 * 0.01,
                    (i % 3) as f32 * 0.01,
                ]
            })
            .collect();
        let mut buf = [0u32; 300];
        let mut axes = [0u8; 300];
        let tree = KdTree::build(&points, &mut buf, &mut axes).unwrap();
        let (mut a, mut b) = (Vec::new(), Vec::new());
        tree.nearest(points[42], 20, &mut a);
        tree.nearest_unordered(points[42], 20, &mut b);
        b.sort_unstable_by_key(|x| Candidate(*x));
        assert_eq!(a, b);
    }

    #[test]
    fn fewer_points_than_k_returns_all() {
        let points = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0]];
        let mut buf = [0u32; 3];
        let mut axes = [0u8; 3];
        let tree = KdTree::build(&points, &mut buf, &mut axes).unwrap();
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
        let mut axes = [0u8; 4];
        assert_eq!(
            KdTree::build(&points, &mut buf, &mut axes).err(),
            Some(SpatialError::BufferTooSmall {
                capacity: 3,
                points: 4
            })
        );
    }
}
