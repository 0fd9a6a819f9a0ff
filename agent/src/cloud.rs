//! The pepper's point cloud: a world-aligned voxel grid that accumulates views.
//!
//! Each occupied cell keeps the mean position and mean RGB of the points that
//! fell in it (paper section 2.2.1, 5 mm cells). The grid is world-aligned: a
//! point `p` falls in cell `floor(p / size)` per axis, as PCL and Open3D's tensor
//! API do, so the cells do not move as views are added. (Open3D's legacy
//! `voxel_down_sample` puts the grid origin at `min_bound - size / 2`, which
//! shifts whenever a new view extends the bounds.)
//!
//! Views are added one at a time; merging is exact and order-independent: sums
//! are kept in fixed point (positions truncated to units of 2^-24 m, colours as
//! integers),
//! so adding view A then B gives bit for bit the cloud of gridding A ∪ B.
//! Capacity is fixed (`N` cells); a cloud that needs more cells is an error,
//! never a silent drop.

use crate::camera::{CameraError, DepthCamera};
use core::hash::{BuildHasherDefault, Hasher};
use heapless::index_map::IndexMap;

/// Fixed-point scale of accumulated positions: 2^24 units per metre.
const POS_SCALE: f32 = 16_777_216.0;

/// A point with colour, the element of every cloud in the agent.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ColoredPoint {
    /// Position in metres (robot base frame unless stated otherwise).
    pub xyz: [f32; 3],
    /// 8-bit RGB colour.
    pub rgb: [u8; 3],
}

/// Errors from building a cloud.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum CloudError {
    /// More occupied cells than the grid's capacity.
    #[error("the cloud needs more than {capacity} voxels")]
    CapacityExceeded {
        /// The grid's cell capacity.
        capacity: usize,
    },
    /// A point coordinate is not finite or too far out for the grid.
    #[error("point ({x}, {y}, {z}) is not finite or outside the grid's range")]
    BadPoint {
        /// x in metres.
        x: f32,
        /// y in metres.
        y: f32,
        /// z in metres.
        z: f32,
    },
    /// The voxel size is not a finite length of at least [`MIN_VOXEL`].
    #[error("voxel size {0} m must be finite and at least 0.1 mm")]
    BadVoxelSize(f32),
    /// Image buffers do not match the camera's width x height.
    #[error("{what} buffer has {len} entries, expected {expected} for the camera's image size")]
    FrameSize {
        /// Which buffer.
        what: &'static str,
        /// Its length.
        len: usize,
        /// The expected length.
        expected: usize,
    },
    /// Back-projection failed.
    #[error(transparent)]
    Camera(#[from] CameraError),
}

/// Hashes a packed cell key with one multiplication (Fibonacci hashing): the
/// keys are dense small integers, for which FNV's byte loop is ten times
/// slower and no better distributed.
#[derive(Default)]
struct CellHasher(u64);

impl Hasher for CellHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ b as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        }
    }

    fn write_u64(&mut self, k: u64) {
        self.0 = (k ^ (k >> 29)).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 32;
    }
}

type CellMap<const N: usize> = IndexMap<u64, Cell, BuildHasherDefault<CellHasher>, N>;

/// Bits per axis of a packed cell key.
const KEY_BITS: u32 = 21;
/// Cell indices must lie in `-KEY_HALF..KEY_HALF`.
const KEY_HALF: i32 = 1 << (KEY_BITS - 1);

#[derive(Debug, Clone, Copy, Default)]
struct Cell {
    pos: [i64; 3],
    rgb: [u32; 3],
    count: u32,
}

/// A voxel grid with room for `N` occupied cells (`N` a power of two).
pub struct VoxelGrid<const N: usize> {
    size: f32,
    cells: CellMap<N>,
}

/// Coordinates beyond this (metres) are refused: a robot's workspace is far
/// smaller, and cell indices must fit the packed key (see [`MIN_VOXEL`]).
pub const MAX_COORD: f32 = 100.0;

/// The smallest voxel size: at 0.1 mm, +-100 m spans 2^21 cells per axis.
pub const MIN_VOXEL: f32 = 1.0e-4;

impl<const N: usize> VoxelGrid<N> {
    /// An empty grid with cells of `size` metres.
    pub fn new(size: f32) -> Result<Self, CloudError> {
        if !(size.is_finite() && size >= MIN_VOXEL) {
            return Err(CloudError::BadVoxelSize(size));
        }
        Ok(VoxelGrid {
            size,
            cells: IndexMap::default(),
        })
    }

    /// The cell edge length, metres.
    pub fn voxel_size(&self) -> f32 {
        self.size
    }

    /// Number of occupied cells.
    pub fn len(&self) -> usize {
        self.cells.len()
    }

    /// True if no cell is occupied.
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// Empties the grid (the next pepper).
    pub fn clear(&mut self) {
        self.cells.clear();
    }

    /// Adds one point.
    pub fn add(&mut self, p: ColoredPoint) -> Result<(), CloudError> {
        let [x, y, z] = p.xyz;
        let ok = |v: f32| v.is_finite() && v.abs() < MAX_COORD;
        if !(ok(x) && ok(y) && ok(z)) {
            return Err(CloudError::BadPoint { x, y, z });
        }
        // floor(v / size) without a libm call: truncate, then step down for
        // negative non-integers. |v / size| < 2^20, so the cast is exact.
        let index = |v: f32| {
            let q = v / self.size;
            let t = q as i32;
            let f = if (t as f32) > q { t - 1 } else { t };
            f.clamp(-KEY_HALF, KEY_HALF - 1)
        };
        let pack = |i: i32| (i + KEY_HALF) as u64;
        let key = pack(index(x)) | pack(index(y)) << KEY_BITS | pack(index(z)) << (2 * KEY_BITS);
        // Truncation toward zero to 2^-24 m (60 nm): exact, deterministic.
        let fixed = |v: f32| (v * POS_SCALE) as i64;
        let cell = match self.cells.get_mut(&key) {
            Some(c) => c,
            None => {
                self.cells
                    .insert(key, Cell::default())
                    .map_err(|_| CloudError::CapacityExceeded { capacity: N })?;
                // Just inserted.
                self.cells
                    .get_mut(&key)
                    .ok_or(CloudError::CapacityExceeded { capacity: N })?
            }
        };
        cell.pos[0] += fixed(x);
        cell.pos[1] += fixed(y);
        cell.pos[2] += fixed(z);
        for (acc, &c) in cell.rgb.iter_mut().zip(&p.rgb) {
            *acc += c as u32;
        }
        cell.count += 1;
        Ok(())
    }

    /// Adds the masked pixels of one RGB-D frame: every pixel with a non-zero
    /// mask value and a non-zero depth is back-projected into the base frame.
    /// `rgb` is row-major RGB8, `depth` row-major raw depth units, `mask`
    /// row-major, all `width x height` of the camera's intrinsics. Returns the
    /// number of points added.
    pub fn add_view(
        &mut self,
        camera: &DepthCamera,
        rgb: &[u8],
        depth: &[u16],
        mask: &[u8],
    ) -> Result<usize, CloudError> {
        let w = camera.intrinsics.width as usize;
        let h = camera.intrinsics.height as usize;
        let n = w * h;
        let check = |what, len, expected| {
            if len == expected {
                Ok(())
            } else {
                Err(CloudError::FrameSize {
                    what,
                    len,
                    expected,
                })
            }
        };
        check("colour", rgb.len(), n * 3)?;
        check("depth", depth.len(), n)?;
        check("mask", mask.len(), n)?;
        let mut added = 0;
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                if mask[i] == 0 {
                    continue;
                }
                if let Some(p) = camera.back_project(u as u32, v as u32, depth[i])? {
                    let c = [rgb[3 * i], rgb[3 * i + 1], rgb[3 * i + 2]];
                    self.add(ColoredPoint {
                        xyz: p.coords.into(),
                        rgb: c,
                    })?;
                    added += 1;
                }
            }
        }
        Ok(added)
    }

    /// The filtered cloud: one point per occupied cell, the mean of its points'
    /// positions and colours (colours rounded to nearest, halves up), in the
    /// order the cells were first occupied.
    pub fn points(&self) -> impl Iterator<Item = ColoredPoint> + '_ {
        self.cells.values().map(|c| {
            let n = c.count as i64;
            let mean = |s: i64| (s as f64 / n as f64 / POS_SCALE as f64) as f32;
            let n32 = c.count;
            let col = |s: u32| ((s + n32 / 2) / n32) as u8;
            ColoredPoint {
                xyz: [mean(c.pos[0]), mean(c.pos[1]), mean(c.pos[2])],
                rgb: [col(c.rgb[0]), col(c.rgb[1]), col(c.rgb[2])],
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;
    use nalgebra::Isometry3;

    fn pt(x: f32, y: f32, z: f32, rgb: [u8; 3]) -> ColoredPoint {
        ColoredPoint {
            xyz: [x, y, z],
            rgb,
        }
    }

    #[test]
    fn points_in_one_cell_average_exactly() {
        let mut g = VoxelGrid::<16>::new(0.005).unwrap();
        g.add(pt(0.001, 0.001, 0.001, [10, 20, 30])).unwrap();
        g.add(pt(0.003, 0.002, 0.004, [20, 40, 61])).unwrap();
        g.add(pt(0.002, 0.003, 0.001, [30, 60, 90])).unwrap();
        let pts: std::vec::Vec<_> = g.points().collect();
        assert_eq!(pts.len(), 1);
        assert!((pts[0].xyz[0] - 0.002).abs() < 1e-7);
        assert!((pts[0].xyz[1] - 0.002).abs() < 1e-7);
        assert!((pts[0].xyz[2] - 0.002).abs() < 1e-7);
        // 60/3 = 20, 120/3 = 40, 181/3 = 60.33 -> 60.
        assert_eq!(pts[0].rgb, [20, 40, 60]);
    }

    #[test]
    fn cells_are_world_aligned_including_negative_coordinates() {
        let mut g = VoxelGrid::<16>::new(0.005).unwrap();
        // -0.001 is in cell -1, 0.001 in cell 0: two cells, not one.
        g.add(pt(-0.001, 0.0, 0.0, [0; 3])).unwrap();
        g.add(pt(0.001, 0.0, 0.0, [0; 3])).unwrap();
        assert_eq!(g.len(), 2);
        // 0.0049 and 0.0001 share cell 0 wherever other points are.
        g.add(pt(0.0049, 0.0, 0.0, [0; 3])).unwrap();
        assert_eq!(g.len(), 2);
    }

    #[test]
    fn merging_two_views_equals_gridding_their_union() {
        let view_a: std::vec::Vec<ColoredPoint> = (0..200)
            .map(|i| {
                pt(
                    i as f32 * 0.0013,
                    (i % 7) as f32 * 0.0021,
                    0.25,
                    [i as u8, 7, 200],
                )
            })
            .collect();
        let view_b: std::vec::Vec<ColoredPoint> = (0..150)
            .map(|i| {
                pt(
                    i as f32 * 0.0017,
                    (i % 5) as f32 * 0.0019,
                    0.2531,
                    [3, i as u8, 9],
                )
            })
            .collect();
        let mut merged = VoxelGrid::<1024>::new(0.005).unwrap();
        for p in &view_a {
            merged.add(*p).unwrap();
        }
        for p in &view_b {
            merged.add(*p).unwrap();
        }
        // The union in the opposite order, with the points shuffled.
        let mut union = VoxelGrid::<1024>::new(0.005).unwrap();
        for p in view_b.iter().rev().chain(view_a.iter().rev()) {
            union.add(*p).unwrap();
        }
        let mut a: std::vec::Vec<_> = merged
            .points()
            .map(|p| (p.xyz.map(f32::to_bits), p.rgb))
            .collect();
        let mut b: std::vec::Vec<_> = union
            .points()
            .map(|p| (p.xyz.map(f32::to_bits), p.rgb))
            .collect();
        a.sort();
        b.sort();
        assert_eq!(a, b);
    }

    #[test]
    fn capacity_is_an_error_not_a_drop() {
        let mut g = VoxelGrid::<4>::new(0.005).unwrap();
        for i in 0..4 {
            g.add(pt(i as f32 * 0.01, 0.0, 0.0, [0; 3])).unwrap();
        }
        assert_eq!(
            g.add(pt(1.0, 0.0, 0.0, [0; 3])),
            Err(CloudError::CapacityExceeded { capacity: 4 })
        );
        // A point in an existing cell still fits.
        g.add(pt(0.0, 0.0, 0.0, [0; 3])).unwrap();
    }

    #[test]
    fn bad_points_and_sizes_are_refused() {
        assert!(VoxelGrid::<4>::new(0.0).is_err());
        assert!(VoxelGrid::<4>::new(f32::NAN).is_err());
        let mut g = VoxelGrid::<4>::new(0.005).unwrap();
        assert!(g.add(pt(f32::NAN, 0.0, 0.0, [0; 3])).is_err());
        assert!(g.add(pt(1e9, 0.0, 0.0, [0; 3])).is_err());
        assert!(g.is_empty());
    }

    #[test]
    fn add_view_back_projects_only_masked_pixels_with_depth() {
        let cam = DepthCamera {
            intrinsics: Intrinsics::pinhole(4, 2, 100.0, 100.0, 1.5, 0.5),
            depth_scale: 0.001,
            pose: Isometry3::identity(),
        };
        let rgb = [255u8; 4 * 2 * 3];
        let depth = [250u16, 250, 0, 250, 250, 250, 250, 250];
        let mask = [1u8, 0, 1, 1, 0, 0, 0, 0];
        let mut g = VoxelGrid::<16>::new(0.005).unwrap();
        // Pixels 0 and 3 are masked with depth; pixel 2 has no depth.
        assert_eq!(g.add_view(&cam, &rgb, &depth, &mask).unwrap(), 2);
        assert!(g.add_view(&cam, &rgb[..3], &depth, &mask).is_err());
    }
}
