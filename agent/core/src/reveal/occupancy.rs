//! What may hide the target: the occluders' voxels around it, and whether a
//! ray from a camera to a surface point passes one.
//!
//! A dense bit grid of [`GRID`]^3 voxels of [`VOXEL_M`] (a 64 cm cube, 32 KiB)
//! centred on the fitted shape: every segment from a candidate camera (at
//! most [`REACH_M`] from the centre) to the target's surface lies inside it,
//! so nothing outside can hide the target and nothing of what can is ever
//! dropped (a hash set of voxel keys would need a capacity and a rule for
//! when it is full; a bit grid does not, and a look-up is one shift).
//!
//! Rays are walked voxel by voxel (the 3D DDA of Amanatides and Woo, 1987):
//! every voxel the segment passes through is tested, none is skipped, and
//! the walk stops [`END_MARGIN_M`] short of the surface point, so that the
//! voxels the target's own surface touches do not hide it.

/// Voxels per axis.
pub const GRID: usize = 64;
/// Voxel edge, metres.
pub const VOXEL_M: f32 = 0.01;
/// Half the grid's edge, metres: the farthest a camera may be from the
/// shape's centre for its whole ray to be tested (beyond, the part of the
/// ray outside the grid counts as free).
pub const REACH_M: f32 = 0.5 * GRID as f32 * VOXEL_M;
/// A ray is walked up to this distance before the surface point, metres.
pub const END_MARGIN_M: f32 = 0.015;
const WORDS: usize = GRID * GRID * GRID / 64;

/// Occupied voxels around the target.
#[derive(Debug, Clone)]
pub struct Occupancy {
    /// The grid's minimum corner, base frame.
    origin: [f32; 3],
    bits: [u64; WORDS],
    occupied: u32,
}

impl Default for Occupancy {
    fn default() -> Self {
        Occupancy {
            origin: [0.0; 3],
            bits: [0; WORDS],
            occupied: 0,
        }
    }
}

impl Occupancy {
    /// Empties the grid and centres it on `centre`.
    pub fn reset(&mut self, centre: [f32; 3]) {
        self.origin = centre.map(|c| c - REACH_M);
        self.bits = [0; WORDS];
        self.occupied = 0;
    }

    /// The voxel index of `p`, `None` outside the grid (or not finite).
    fn index(&self, p: [f32; 3]) -> Option<usize> {
        let mut idx = 0usize;
        for (x, o) in p.iter().zip(&self.origin) {
            let g = libm::floorf((x - o) / VOXEL_M);
            if !(0.0..GRID as f32).contains(&g) {
                return None;
            }
            idx = idx * GRID + g as usize;
        }
        Some(idx)
    }

    fn is_set(&self, idx: usize) -> bool {
        self.bits[idx / 64] & (1u64 << (idx % 64)) != 0
    }

    /// Marks the voxel of `p` occupied; `false` if `p` lies outside the grid.
    pub fn insert(&mut self, p: [f32; 3]) -> bool {
        let Some(idx) = self.index(p) else {
            return false;
        };
        if !self.is_set(idx) {
            self.bits[idx / 64] |= 1u64 << (idx % 64);
            self.occupied += 1;
        }
        true
    }

    /// Whether the voxel of `p` is occupied (outside the grid: no).
    pub fn contains(&self, p: [f32; 3]) -> bool {
        self.index(p).is_some_and(|i| self.is_set(i))
    }

    /// Occupied voxels.
    pub fn occupied(&self) -> u32 {
        self.occupied
    }

    /// Whether an occupied voxel lies on the segment from `from` to `to`,
    /// short of its last [`END_MARGIN_M`] (voxels by voxel; the parts outside
    /// the grid are free).
    pub fn blocked(&self, from: [f32; 3], to: [f32; 3]) -> bool {
        let d: [f32; 3] = core::array::from_fn(|k| to[k] - from[k]);
        let len = libm::sqrtf(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        if !(len > END_MARGIN_M && len.is_finite()) {
            return false;
        }
        // Grid coordinates: voxels are unit cubes; the segment is clipped to
        // the grid's box with the slab method, parameter t in [0, 1].
        let o: [f32; 3] = core::array::from_fn(|k| (from[k] - self.origin[k]) / VOXEL_M);
        let g: [f32; 3] = d.map(|x| x / VOXEL_M);
        let (mut t0, mut t1) = (0.0f32, 1.0 - END_MARGIN_M / len);
        for k in 0..3 {
            if g[k].abs() < 1e-12 {
                if !(o[k] >= 0.0 && o[k] < GRID as f32) {
                    return false;
                }
                continue;
            }
            let (a, b) = ((0.0 - o[k]) / g[k], (GRID as f32 - o[k]) / g[k]);
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
        if t0 > t1 {
            return false;
        }
        // Amanatides-Woo from the entry point.
        let mut cell = [0i32; 3];
        let mut step = [0i32; 3];
        let mut t_max = [f32::INFINITY; 3];
        let mut t_delta = [f32::INFINITY; 3];
        for k in 0..3 {
            let p = o[k] + t0 * g[k];
            cell[k] = (libm::floorf(p) as i32).clamp(0, GRID as i32 - 1);
            if g[k] > 0.0 {
                step[k] = 1;
                t_delta[k] = 1.0 / g[k];
                t_max[k] = t0 + ((cell[k] + 1) as f32 - p) / g[k];
            } else if g[k] < 0.0 {
                step[k] = -1;
                t_delta[k] = -1.0 / g[k];
                t_max[k] = t0 + (cell[k] as f32 - p) / g[k];
            }
        }
        // At most one step per voxel boundary crossed (3 GRID), plus slack.
        for _ in 0..(3 * GRID + 3) {
            let idx = (cell[0] as usize * GRID + cell[1] as usize) * GRID + cell[2] as usize;
            if self.is_set(idx) {
                return true;
            }
            let k = if t_max[0] <= t_max[1] && t_max[0] <= t_max[2] {
                0
            } else if t_max[1] <= t_max[2] {
                1
            } else {
                2
            };
            if t_max[k] > t1 {
                return false;
            }
            cell[k] += step[k];
            if !(0..GRID as i32).contains(&cell[k]) {
                return false;
            }
            t_max[k] += t_delta[k];
        }
        false
    }
}
