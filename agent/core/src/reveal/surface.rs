//! The fitted surface as a fixed set of cells, and which of them are seen.
//!
//! Directions on the unit sphere (the spheroid's own coordinates,
//! [`Spheroid::to_unit`]) are split into the cells of an equi-angular cube
//! map: six faces of [`FACE_CELLS`] x [`FACE_CELLS`] cells, each face
//! coordinate mapped through `atan` so that cells span equal angles (their
//! solid angles differ by at most a factor of 1.4, against 5.2 for a plain
//! cube map, and there are no slivers at the poles as a latitude-longitude
//! grid has). A direction's cell is found in constant time, so marking the
//! seen cells costs one look-up per observed point and corner, not a
//! nearest-neighbour search.
//!
//! Each cell has a sample: the surface point of its centre direction, its
//! outward normal and its area on the spheroid (the cell's solid angle times
//! the area scale `det A |A^-1 u|` of the map `u -> c + A u` at the centre).
//! Shares of the surface are area-weighted.
//!
//! A cell is **seen** when an observed target point on the surface (within
//! [`SHELL_M`] of it) lies within [`SEEN_REACH`] voxels of the cell's
//! sample: a per-sample test, so that a cell on the rim of the seen patch
//! counts as seen only when its centre is covered (marking every cell a
//! point falls in would widen the patch by half a cell). The candidates
//! are the cells of the point's direction and of eight directions around
//! it, so the cost is a few look-ups per point.

use super::shape::{Spheroid, norm, normalised};
use crate::voxel_grid::ColoredPoint;

/// Cells per face side: 8 x 8 x 6 = 384 cells, about 8 mm across on a
/// pepper of 4 cm radius (the merged cloud's voxels are 5 mm).
pub const FACE_CELLS: usize = 8;
/// Cells of the surface.
pub const CELLS: usize = 6 * FACE_CELLS * FACE_CELLS;
/// An observed point farther than this from the fitted surface (radially)
/// is not on it (a stem, a stray point) and marks nothing, metres.
pub const SHELL_M: f64 = 0.012;
/// A cell is seen when an observed point lies within this many voxels of
/// its sample: a voxel's point stands for the surface half a voxel around
/// it, and the points of a surface seen at a slant lie a little farther
/// apart, so 0.8 leaves no holes and widens a seen patch by about a
/// third of a voxel.
pub const SEEN_REACH: f64 = 0.8;

/// The offsets (in units of the reach's angle) whose cells are tested
/// around a point.
const NEIGHBOURHOOD: [(f64, f64); 9] = [
    (0.0, 0.0),
    (1.0, 0.0),
    (-1.0, 0.0),
    (0.0, 1.0),
    (0.0, -1.0),
    (1.0, 1.0),
    (1.0, -1.0),
    (-1.0, 1.0),
    (-1.0, -1.0),
];

/// The face (0..6: +x, -x, +y, -y, +z, -z) and face coordinates in -1..=1
/// (equi-angular) of a non-zero direction.
fn face_coords(u: [f64; 3]) -> Option<(usize, f64, f64)> {
    let ax = [u[0].abs(), u[1].abs(), u[2].abs()];
    let axis = if ax[0] >= ax[1] && ax[0] >= ax[2] {
        0
    } else if ax[1] >= ax[2] {
        1
    } else {
        2
    };
    let m = ax[axis];
    if !(m > 0.0 && m.is_finite()) {
        return None;
    }
    let face = 2 * axis + usize::from(u[axis] < 0.0);
    let (a, b) = (u[(axis + 1) % 3] / m, u[(axis + 2) % 3] / m);
    let warp = |x: f64| libm::atan(x) * (4.0 / core::f64::consts::PI);
    Some((face, warp(a), warp(b)))
}

/// The cell of a non-zero direction.
pub fn cell_of(u: [f64; 3]) -> Option<usize> {
    let (face, a, b) = face_coords(u)?;
    let n = FACE_CELLS as f64;
    let idx = |x: f64| ((libm::floor((x + 1.0) * 0.5 * n)).max(0.0) as usize).min(FACE_CELLS - 1);
    Some((face * FACE_CELLS + idx(a)) * FACE_CELLS + idx(b))
}

/// A point of face `face` at equi-angular coordinates `(a, b)`, on the cube
/// (not normalised).
fn on_face(face: usize, a: f64, b: f64) -> [f64; 3] {
    let axis = face / 2;
    let sign = if face.is_multiple_of(2) { 1.0 } else { -1.0 };
    let unwarp = |x: f64| libm::tan(x * core::f64::consts::FRAC_PI_4);
    let mut u = [0.0; 3];
    u[axis] = sign;
    u[(axis + 1) % 3] = unwarp(a);
    u[(axis + 2) % 3] = unwarp(b);
    u
}

/// The unit centre direction of a cell and its solid angle, steradians.
pub fn cell_direction(cell: usize) -> ([f64; 3], f64) {
    let face = cell / (FACE_CELLS * FACE_CELLS);
    let (i, j) = ((cell / FACE_CELLS) % FACE_CELLS, cell % FACE_CELLS);
    let n = FACE_CELLS as f64;
    let edge = |k: usize| 2.0 * k as f64 / n - 1.0;
    let centre = |k: usize| (2.0 * k as f64 + 1.0) / n - 1.0;
    let dir = normalised(on_face(face, centre(i), centre(j)));
    // The solid angle of the rectangle [x0, x1] x [y0, y1] on the plane at
    // distance 1: sum of +-atan(x y / sqrt(1 + x^2 + y^2)) at its corners.
    let t = |x: f64| libm::tan(x * core::f64::consts::FRAC_PI_4);
    let (x0, x1, y0, y1) = (t(edge(i)), t(edge(i + 1)), t(edge(j)), t(edge(j + 1)));
    let f = |x: f64, y: f64| libm::atan(x * y / libm::sqrt(1.0 + x * x + y * y));
    (dir, f(x1, y1) - f(x0, y1) - f(x1, y0) + f(x0, y0))
}

/// One cell's sample on the fitted surface.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample {
    /// Surface point, base frame, metres.
    pub point: [f32; 3],
    /// Outward unit normal.
    pub normal: [f32; 3],
    /// Area, square metres.
    pub area: f32,
}

/// The samples of a fitted surface and which are seen.
#[derive(Debug, Clone)]
pub struct Surface {
    samples: [Sample; CELLS],
    seen: [bool; CELLS],
    area: f64,
}

impl Default for Surface {
    fn default() -> Self {
        Surface {
            samples: [Sample::default(); CELLS],
            seen: [false; CELLS],
            area: 0.0,
        }
    }
}

impl Surface {
    /// Samples `shape` with nothing seen.
    pub fn sample(&mut self, shape: &Spheroid) {
        let a = shape.axes();
        let det = a[0] * a[1] * a[2];
        let mut total = 0.0;
        for (cell, s) in self.samples.iter_mut().enumerate() {
            let (u, omega) = cell_direction(cell);
            let scale = det * norm(core::array::from_fn(|k| u[k] / a[k]));
            let area = omega * scale;
            total += area;
            *s = Sample {
                point: shape.from_unit(u).map(|x| x as f32),
                normal: shape.normal_at_unit(u).map(|x| x as f32),
                area: area as f32,
            };
        }
        self.seen = [false; CELLS];
        self.area = total;
    }

    /// Marks seen the cells whose sample lies within [`SEEN_REACH`] voxels
    /// (of `voxel_m`) of an observed point, the point taken radially onto
    /// the surface; points farther than [`SHELL_M`] from the surface mark
    /// nothing. Returns the points on the surface.
    pub fn mark_seen(&mut self, shape: &Spheroid, points: &[ColoredPoint], voxel_m: f64) -> usize {
        let reach = SEEN_REACH * voxel_m;
        // The angle on the unit sphere that `reach` spans at most.
        let angle = reach / shape.horizontal.min(shape.vertical);
        let mut on = 0;
        for p in points {
            let p = p.xyz.map(f64::from);
            let Some(d) = shape.radial_distance(p) else {
                continue;
            };
            if d.abs() > SHELL_M {
                continue;
            }
            on += 1;
            let u = normalised(shape.to_unit(p));
            let on_surface = shape.from_unit(u);
            // The cells around u: those of u and of eight directions
            // `angle` away across the sphere (across face edges too).
            let helper = if u[2].abs() < 0.9 {
                [0.0, 0.0, 1.0]
            } else {
                [1.0, 0.0, 0.0]
            };
            let t1 = normalised(cross(u, helper));
            let t2 = cross(u, t1);
            let mut tried = [usize::MAX; 9];
            for (n, (a, b)) in NEIGHBOURHOOD.into_iter().enumerate() {
                let q: [f64; 3] = core::array::from_fn(|k| u[k] + angle * (a * t1[k] + b * t2[k]));
                let Some(c) = cell_of(q) else { continue };
                if self.seen[c] || tried[..n].contains(&c) {
                    continue;
                }
                tried[n] = c;
                let s = self.samples[c].point;
                let d2: f64 = (0..3)
                    .map(|k| (on_surface[k] - f64::from(s[k])) * (on_surface[k] - f64::from(s[k])))
                    .sum();
                self.seen[c] = d2 <= reach * reach;
            }
        }
        on
    }

    /// The samples, by cell.
    pub fn samples(&self) -> &[Sample; CELLS] {
        &self.samples
    }

    /// Whether each cell is seen.
    pub fn seen(&self) -> &[bool; CELLS] {
        &self.seen
    }

    /// The surface's area, square metres.
    pub fn area(&self) -> f64 {
        self.area
    }

    /// The seen share of the area, 0..=1.
    pub fn seen_share(&self) -> f64 {
        if self.area <= 0.0 {
            return 0.0;
        }
        let seen: f64 = self
            .samples
            .iter()
            .zip(&self.seen)
            .filter(|(_, s)| **s)
            .map(|(x, _)| f64::from(x.area))
            .sum();
        (seen / self.area).clamp(0.0, 1.0)
    }
}

/// `a x b`.
pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
