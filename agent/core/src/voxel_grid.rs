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

use crate::camera::{CameraError, DepthCamera, Rays};
use nalgebra::Isometry3;

/// Mask bytes tested at once by back-projection: a run of unmasked pixels
/// this long costs one wide OR.
const MASK_SCAN: usize = 32;

/// Points transformed and keyed at once by back-projection.
const BATCH: usize = 64;

/// Camera-frame points of one back-projection batch (structure of arrays),
/// then their base-frame coordinates, cell keys and validity.
struct Batch {
    x: [f32; BATCH],
    y: [f32; BATCH],
    z: [f32; BATCH],
    key: [u64; BATCH],
    ok: [bool; BATCH],
    /// Row-major index of each point's pixel (its colour).
    pixel: [u32; BATCH],
    len: usize,
}

impl Default for Batch {
    fn default() -> Self {
        Self {
            x: [0.0; BATCH],
            y: [0.0; BATCH],
            z: [0.0; BATCH],
            key: [0; BATCH],
            ok: [false; BATCH],
            pixel: [0; BATCH],
            len: 0,
        }
    }
}

/// A camera pose's terms for transforming many points with nalgebra's own
/// operations, bit for bit: `Isometry3 * Point3` rotates by the unit
/// quaternion `(v, w)` as `t = 2 (v x p)`, `(w t + v x t) + p`, then adds
/// the translation.
struct PoseTerms {
    v: [f32; 3],
    w: f32,
    t: [f32; 3],
}

impl PoseTerms {
    fn new(pose: &Isometry3<f32>) -> Self {
        let q = pose.rotation.quaternion();
        let t = &pose.translation.vector;
        Self {
            v: [q.i, q.j, q.k],
            w: q.w,
            t: [t.x, t.y, t.z],
        }
    }

    /// `pose * p`.
    #[inline(always)]
    fn apply(&self, p: [f32; 3]) -> [f32; 3] {
        let cross = |a: [f32; 3], b: [f32; 3]| {
            [
                a[1] * b[2] - a[2] * b[1],
                a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0],
            ]
        };
        let t = cross(self.v, p).map(|c| c * 2.0);
        let c = cross(self.v, t);
        let r = [0, 1, 2].map(|k| t[k] * self.w + c[k] + p[k]);
        [0, 1, 2].map(|k| r[k] + self.t[k])
    }
}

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
    #[error(
        "the cloud needs more than {capacity} voxels: it covers more than one pepper (check the mask or the board's segmentation thresholds) or the voxel size is too small"
    )]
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
    /// One cell would hold more than [`MAX_POINTS_PER_CELL`] points (its
    /// colour sums would overflow).
    #[error(
        "a voxel would hold more than {MAX_POINTS_PER_CELL} points (the limit of its colour sums): use a larger voxel size or fewer points"
    )]
    CellFull,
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

/// The most points one cell takes: its `u32` colour sums hold 255 times this.
/// (Six 4096 x 4096 views give at most 100 M points in all; only a crafted
/// cloud reaches this in one 5 mm cell.)
pub const MAX_POINTS_PER_CELL: u32 = u32::MAX / 255;

/// Bits per axis of a packed cell key.
const KEY_BITS: u32 = 21;
/// Cell indices must lie in `-KEY_HALF..KEY_HALF`.
const KEY_HALF: i32 = 1 << (KEY_BITS - 1);

/// One occupied cell: its packed key and the fixed-point sums of its points.
#[derive(Debug, Clone, Copy, Default)]
struct Cell {
    key: u64,
    pos: [i64; 3],
    rgb: [u32; 3],
    count: u32,
}

/// A voxel grid with room for `N` occupied cells.
///
/// The cells live in a dense array in the order they were first occupied; an
/// open-addressing table of `2 N` slots (linear probing, so at most half full)
/// maps a packed cell key to its cell. Consecutive pixels of a view mostly fall
/// in the same cell, so the last cell touched is checked before the table.
pub struct VoxelGrid<const N: usize> {
    size: f32,
    len: usize,
    /// Index of the cell the previous point fell in (`usize::MAX`: none).
    last: usize,
    cells: [Cell; N],
    /// `2 N` slots: 0 = empty, else the cell's index + 1.
    slots: [[u32; 2]; N],
}

/// Coordinates beyond this (metres) are refused: a robot's workspace is far
/// smaller, and cell indices must fit the packed key (see [`MIN_VOXEL`]).
pub const MAX_COORD: f32 = 100.0;

/// The smallest voxel size: at 0.1 mm, +-100 m spans 2^21 cells per axis.
pub const MIN_VOXEL: f32 = 1.0e-4;

/// Cell indices of accepted points fit the packed key (and the cast-free
/// floor's range, |v / size| < 2^22), with room for the quotient's rounding.
const KEY_RANGE_OK: () = assert!(MAX_COORD / MIN_VOXEL < KEY_HALF as f32 * 0.99);

/// The home slot of a packed key in a table of `slots` slots: Fibonacci
/// hashing (one multiplication, high bits), reduced by a multiply-shift.
fn home_slot(key: u64, slots: usize) -> usize {
    let h = (key ^ (key >> 29)).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 32;
    ((h * slots as u64) >> 32) as usize
}

impl<const N: usize> VoxelGrid<N> {
    /// An empty grid with cells of `size` metres.
    pub fn new(size: f32) -> Result<Self, CloudError> {
        if !(size.is_finite() && size >= MIN_VOXEL) {
            return Err(CloudError::BadVoxelSize(size));
        }
        Ok(VoxelGrid {
            size,
            len: 0,
            last: usize::MAX,
            cells: [Cell::default(); N],
            slots: [[0; 2]; N],
        })
    }

    /// The cell edge length, metres.
    pub fn voxel_size(&self) -> f32 {
        self.size
    }

    /// Number of occupied cells.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True if no cell is occupied.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Empties the grid (the next pepper).
    pub fn clear(&mut self) {
        let slots = self.slots.as_flattened_mut();
        if self.len * 8 > slots.len() {
            slots.fill(0);
        } else {
            // Few cells: empty just their slots, each found along its probe
            // sequence (slots emptied before it are skipped, not a stop).
            for (i, cell) in self.cells[..self.len].iter().enumerate() {
                let mut s = home_slot(cell.key, slots.len());
                while slots[s] as usize != i + 1 {
                    s = if s + 1 == slots.len() { 0 } else { s + 1 };
                }
                slots[s] = 0;
            }
        }
        self.len = 0;
        self.last = usize::MAX;
    }

    /// The packed key of the cell holding a checked point.
    fn key(&self, p: [f32; 3]) -> u64 {
        let () = KEY_RANGE_OK;
        // floor(v / size) without a float-to-int cast (whose saturation
        // checks cost more than the rest): |v / size| < 2^20 (see
        // `MIN_VOXEL`), so adding 1.5 * 2^23 rounds it to an integer held in
        // the sum's low mantissa bits, exactly; one step down where the
        // rounding went up gives the floor.
        const MAGIC: f32 = 12_582_912.0; // 1.5 * 2^23
        let index = |v: f32| {
            let q = v / self.size;
            let s = q + MAGIC;
            let r = (s.to_bits() as i32).wrapping_sub(MAGIC.to_bits() as i32);
            let f = r - ((s - MAGIC) > q) as i32;
            // In -KEY_HALF..KEY_HALF by `KEY_RANGE_OK`: no clamp needed.
            (f + KEY_HALF) as u32 as u64
        };
        index(p[0]) | index(p[1]) << KEY_BITS | index(p[2]) << (2 * KEY_BITS)
    }

    /// The index of the cell with `key`, occupying a new one if needed.
    fn cell_index(&mut self, key: u64) -> Result<usize, CloudError> {
        let slots = self.slots.as_flattened_mut();
        if slots.is_empty() {
            return Err(CloudError::CapacityExceeded { capacity: N });
        }
        let mut s = home_slot(key, slots.len());
        loop {
            let v = slots[s] as usize;
            if v == 0 {
                break;
            }
            if self.cells[v - 1].key == key {
                return Ok(v - 1);
            }
            s = if s + 1 == slots.len() { 0 } else { s + 1 };
        }
        // A new cell: the table is at most half full, so the probe ended.
        let i = self.len;
        if i == N {
            return Err(CloudError::CapacityExceeded { capacity: N });
        }
        slots[s] = i as u32 + 1;
        self.cells[i] = Cell {
            key,
            ..Cell::default()
        };
        self.len += 1;
        Ok(i)
    }

    /// Adds one point.
    pub fn add(&mut self, p: ColoredPoint) -> Result<(), CloudError> {
        let [x, y, z] = p.xyz;
        let ok = |v: f32| v.abs() < MAX_COORD; // false for NaN
        if !(ok(x) && ok(y) && ok(z)) {
            return Err(CloudError::BadPoint { x, y, z });
        }
        self.add_keyed(self.key(p.xyz), p.xyz, p.rgb)
    }

    /// Adds one checked point whose cell key is `key`.
    #[inline(always)]
    fn add_keyed(&mut self, key: u64, xyz: [f32; 3], rgb: [u8; 3]) -> Result<(), CloudError> {
        let i = match self.cells.get(self.last) {
            Some(c) if c.key == key => self.last,
            _ => self.cell_index(key)?,
        };
        self.last = i;
        // Truncation toward zero to 2^-24 m (60 nm): exact, deterministic.
        let fixed = |v: f32| (v * POS_SCALE) as i64;
        let cell = &mut self.cells[i];
        if cell.count == MAX_POINTS_PER_CELL {
            return Err(CloudError::CellFull);
        }
        cell.pos[0] += fixed(xyz[0]);
        cell.pos[1] += fixed(xyz[1]);
        cell.pos[2] += fixed(xyz[2]);
        for (acc, &c) in cell.rgb.iter_mut().zip(&rgb) {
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
        self.add_view_with_rays(camera, None, rgb, depth, mask)
    }

    /// [`add_view`](Self::add_view) with the pixels' rays taken from `rays`
    /// when it was built for the camera's intrinsics (the same points bit for
    /// bit, without inverting the distortion per pixel); otherwise, or with
    /// `None`, as `add_view`.
    pub fn add_view_with_rays(
        &mut self,
        camera: &DepthCamera,
        rays: Option<Rays<'_>>,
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
        if let Some(r) = rays
            && let Some(table) = r.for_intrinsics(&camera.intrinsics)
        {
            return self.add_view_from_table(camera, table, r.separable(), rgb, depth, mask);
        }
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

    /// The table path of [`add_view_with_rays`](Self::add_view_with_rays):
    /// every slice is `w x h` long (checked by the caller). Pixels are visited
    /// in row-major order as by the per-pixel path (the cells' order depends
    /// on it), skipping runs of [`MASK_SCAN`] unmasked pixels at once; with
    /// `separable` rays (see [`Rays::separable`]) only the table's first row
    /// and first column are read. Up to [`BATCH`] points are transformed and
    /// keyed at once (loops the compiler vectorises), then added in order.
    fn add_view_from_table(
        &mut self,
        camera: &DepthCamera,
        rays: &[[f32; 2]],
        separable: bool,
        rgb: &[u8],
        depth: &[u16],
        mask: &[u8],
    ) -> Result<usize, CloudError> {
        let w = camera.intrinsics.width as usize;
        let pose = PoseTerms::new(&camera.pose);
        let mut batch = Batch::default();
        let mut added = 0;
        let first_row = &rays[..w];
        for (v, row) in mask.chunks_exact(w).enumerate() {
            let start = v * w;
            let y = rays[start][1];
            let mut u0 = 0;
            for chunk in row.chunks(MASK_SCAN) {
                if chunk.iter().fold(0u8, |a, &m| a | m) != 0 {
                    for (k, &m) in chunk.iter().enumerate() {
                        let u = u0 + k;
                        let i = start + u;
                        let d = depth[i];
                        if m == 0 || d == 0 {
                            continue;
                        }
                        let ray = if separable {
                            [first_row[u][0], y]
                        } else {
                            rays[i]
                        };
                        // As `DepthCamera::back_project_ray`.
                        let z = d as f32 * camera.depth_scale;
                        let n = batch.len;
                        (batch.x[n], batch.y[n], batch.z[n]) = (z * ray[0], z * ray[1], z);
                        batch.pixel[n] = i as u32;
                        batch.len += 1;
                        if batch.len == BATCH {
                            added += self.add_batch(&mut batch, &pose, rgb)?;
                        }
                    }
                }
                u0 += chunk.len();
            }
        }
        added += self.add_batch(&mut batch, &pose, rgb)?;
        Ok(added)
    }

    /// Transforms the camera-frame points of `batch` to the base frame, keys
    /// them and adds them in order (the first bad point is the error, after
    /// the points before it were added, as one [`add`](Self::add) at a time);
    /// empties the batch and returns how many it held.
    fn add_batch(
        &mut self,
        batch: &mut Batch,
        pose: &PoseTerms,
        rgb: &[u8],
    ) -> Result<usize, CloudError> {
        let n = batch.len;
        batch.len = 0;
        let (x, y, z) = (&mut batch.x[..n], &mut batch.y[..n], &mut batch.z[..n]);
        let keys = &mut batch.key[..n];
        let ok = &mut batch.ok[..n];
        for k in 0..n {
            let [px, py, pz] = pose.apply([x[k], y[k], z[k]]);
            let good = |v: f32| v.abs() < MAX_COORD; // false for NaN
            let g = good(px) & good(py) & good(pz);
            ok[k] = g;
            // A bad point is keyed as the origin (never used).
            let pick = |v: f32| if g { v } else { 0.0 };
            keys[k] = self.key([pick(px), pick(py), pick(pz)]);
            (x[k], y[k], z[k]) = (px, py, pz);
        }
        for k in 0..n {
            let (px, py, pz) = (x[k], y[k], z[k]);
            if !ok[k] {
                return Err(CloudError::BadPoint {
                    x: px,
                    y: py,
                    z: pz,
                });
            }
            let i = batch.pixel[k] as usize;
            let c = &rgb[3 * i..3 * i + 3];
            self.add_keyed(keys[k], [px, py, pz], [c[0], c[1], c[2]])?;
        }
        Ok(n)
    }

    /// The filtered cloud: one point per occupied cell, the mean of its points'
    /// positions and colours (colours rounded to nearest, halves up), in the
    /// order the cells were first occupied.
    pub fn points(&self) -> impl Iterator<Item = ColoredPoint> + '_ {
        self.cells[..self.len].iter().map(|c| {
            let n = c.count as i64;
            let mean = |s: i64| (s as f64 / n as f64 / POS_SCALE as f64) as f32;
            // s <= 255 n and n <= MAX_POINTS_PER_CELL: no overflow.
            let n32 = c.count;
            let col = |s: u32| ((s as u64 + n32 as u64 / 2) / n32 as u64) as u8;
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
    use nalgebra::{Point3, Translation3, UnitQuaternion};
    use proptest::prelude::*;

    proptest! {
        /// The batched transform is nalgebra's `Isometry3 * Point3`, bit for bit.
        #[test]
        fn pose_terms_apply_equals_nalgebra(
            angles in proptest::array::uniform3(-3.2f32..3.2),
            shift in proptest::array::uniform3(-2.0f32..2.0),
            p in proptest::array::uniform3(-1.5f32..1.5),
        ) {
            let pose = Isometry3::from_parts(
                Translation3::new(shift[0], shift[1], shift[2]),
                UnitQuaternion::from_euler_angles(angles[0], angles[1], angles[2]),
            );
            let want = pose * Point3::new(p[0], p[1], p[2]);
            let got = PoseTerms::new(&pose).apply(p);
            prop_assert_eq!(got.map(f32::to_bits), [want.x, want.y, want.z].map(f32::to_bits));
        }
    }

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
    fn cell_index_is_the_floor_of_the_quotient() {
        let mask = (1u64 << KEY_BITS) - 1;
        for size in [0.005f32, MIN_VOXEL, 0.0123, 1.0] {
            let g = VoxelGrid::<1>::new(size).unwrap();
            let mut values = std::vec![0.0f32, -0.0, 1e-30, -1e-30, 99.99, -99.99];
            for k in -300..300 {
                let b = k as f32 * size;
                // Cell boundaries and their neighbouring floats.
                values.extend([
                    b,
                    f32::from_bits(b.to_bits() + 1),
                    f32::from_bits(b.to_bits().max(1) - 1),
                ]);
            }
            let mut x = 0.123_456_7f32;
            for _ in 0..2000 {
                x = (x * 7919.0 + 0.4142).rem_euclid(199.0) - 99.5;
                values.push(x);
            }
            for v in values.into_iter().filter(|v| v.abs() < MAX_COORD) {
                let key = g.key([v, -v, v * 0.5]);
                let got = |shift: u32| ((key >> shift) & mask) as i32 - KEY_HALF;
                let want = |w: f32| (w / size).floor() as i32;
                assert_eq!(got(0), want(v), "size {size} v {v}");
                assert_eq!(got(KEY_BITS), want(-v), "size {size} v {}", -v);
                assert_eq!(
                    got(2 * KEY_BITS),
                    want(v * 0.5),
                    "size {size} v {}",
                    v * 0.5
                );
            }
        }
    }

    #[test]
    fn clear_then_refill_matches_a_fresh_grid() {
        let cloud = |n: usize, seed: u32| -> std::vec::Vec<ColoredPoint> {
            (0..n as u32)
                .map(|i| {
                    let h = i.wrapping_mul(2_654_435_761).wrapping_add(seed);
                    pt(
                        (h % 40) as f32 * 0.003 - 0.06,
                        (h / 40 % 30) as f32 * 0.0027 - 0.04,
                        (h / 1200 % 2) as f32 * 0.004,
                        [(h % 251) as u8, 9, 77],
                    )
                })
                .collect()
        };
        let sorted = |g: &VoxelGrid<1024>| {
            let mut v: std::vec::Vec<_> = g
                .points()
                .map(|p| (p.xyz.map(f32::to_bits), p.rgb))
                .collect();
            v.sort();
            v
        };
        let mut reused = std::boxed::Box::new(VoxelGrid::<1024>::new(0.005).unwrap());
        // Few cells (slots emptied one by one), then many (table wiped):
        // at most 24 x 17 x 2 = 816 cells.
        for (n, seed) in [(40, 1), (3000, 2), (500, 3)] {
            let mut fresh = std::boxed::Box::new(VoxelGrid::<1024>::new(0.005).unwrap());
            reused.clear();
            assert!(reused.is_empty());
            for p in cloud(n, seed) {
                reused.add(p).unwrap();
                fresh.add(p).unwrap();
            }
            assert_eq!(reused.len(), fresh.len());
            assert_eq!(sorted(&reused), sorted(&fresh));
        }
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

    #[test]
    fn a_ray_table_gives_the_same_cloud_and_one_of_other_intrinsics_is_not_used() {
        use crate::camera::{Distortion, RayTable};
        let mut k = Intrinsics::pinhole(8, 6, 9.0, 9.5, 3.6, 2.4);
        k.model = Distortion::InverseBrownConrady;
        k.coeffs = [0.12, -0.25, 0.001, -0.0015, 0.1];
        let cam = DepthCamera {
            intrinsics: k,
            depth_scale: 0.001,
            pose: Isometry3::identity(),
        };
        let n = 48;
        let rgb: [u8; 48 * 3] = core::array::from_fn(|i| (i * 7) as u8);
        let depth: [u16; 48] =
            core::array::from_fn(|i| if i % 5 == 0 { 0 } else { 200 + 3 * i as u16 });
        let mask: [u8; 48] = core::array::from_fn(|i| u8::from(i % 3 != 0));
        let cloud = |g: &VoxelGrid<64>| {
            g.points()
                .map(|p| (p.xyz.map(f32::to_bits), p.rgb))
                .collect::<heapless::Vec<_, 64>>()
        };
        let mut plain = VoxelGrid::<64>::new(0.002).unwrap();
        let added = plain.add_view(&cam, &rgb, &depth, &mask).unwrap();
        assert!(added > 20, "{added}");
        let mut t = RayTable::new([[0.0f32; 2]; 48]);
        t.prepare(&k).unwrap();
        let mut tabled = VoxelGrid::<64>::new(0.002).unwrap();
        let r = tabled
            .add_view_with_rays(&cam, t.rays(), &rgb, &depth, &mask)
            .unwrap();
        assert_eq!(r, added);
        assert_eq!(cloud(&tabled), cloud(&plain));
        // A table of another camera: ignored, the same cloud again.
        let mut other = k;
        other.coeffs[0] = 0.5;
        t.prepare(&other).unwrap();
        let mut fallback = VoxelGrid::<64>::new(0.002).unwrap();
        fallback
            .add_view_with_rays(&cam, t.rays(), &rgb, &depth, &mask)
            .unwrap();
        assert_eq!(cloud(&fallback), cloud(&plain));
        // Sizes are still checked on the table path.
        assert!(
            tabled
                .add_view_with_rays(&cam, t.rays(), &rgb, &depth[..n - 1], &mask)
                .is_err()
        );
    }

    #[test]
    fn a_cell_past_its_colour_sums_limit_is_an_error_not_a_wrong_colour() {
        let mut g = VoxelGrid::<2>::new(0.005).unwrap();
        let p = pt(0.001, 0.001, 0.001, [255, 255, 255]);
        for _ in 0..MAX_POINTS_PER_CELL {
            g.add(p).unwrap();
        }
        assert_eq!(g.points().next().unwrap().rgb, [255, 255, 255]);
        assert_eq!(g.add(p), Err(CloudError::CellFull));
        assert_eq!(g.points().next().unwrap().rgb, [255, 255, 255]);
    }
}
