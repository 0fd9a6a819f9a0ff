//! Step 2, Canny edge detection on depth, stated pixel by pixel (the rules
//! of [`crate::segment::canny`]'s module docs).

use alloc::collections::VecDeque;

use super::{BoundingBox, Image, contains};

/// `tan(22.5 deg)` in Q15, OpenCV's `TG22` (`canny.cpp`); `tan(67.5 deg)` is
/// `tan(22.5 deg) + 2`.
const TAN_22_5_Q15: i64 = 13573;

/// The Sobel gradient `(Gx, Gy)` at an interior pixel: the 3x3 kernels
/// `[-1 0 1; -2 0 2; -1 0 1]` and its transpose, where every neighbour whose
/// depth is not valid takes the centre's depth (holes and background add no
/// gradient).
fn sobel(depth: &Image<u16>, valid: &impl Fn(u16) -> bool, x: usize, y: usize) -> (i64, i64) {
    let centre = depth.get(x, y);
    let d = |dx: isize, dy: isize| {
        let v = depth.get((x as isize + dx) as usize, (y as isize + dy) as usize);
        i64::from(if valid(v) { v } else { centre })
    };
    let gx = (d(1, -1) + 2 * d(1, 0) + d(1, 1)) - (d(-1, -1) + 2 * d(-1, 0) + d(-1, 1));
    let gy = (d(-1, 1) + 2 * d(0, 1) + d(1, 1)) - (d(-1, -1) + 2 * d(0, -1) + d(1, -1));
    (gx, gy)
}

/// The gradient magnitude: the L1 norm `|Gx| + |Gy|` (OpenCV's default)
/// saturated at `u16::MAX`; 0 on the image border and where the depth is not
/// valid.
fn magnitude(depth: &Image<u16>, valid: &impl Fn(u16) -> bool, x: usize, y: usize) -> i64 {
    let border = x == 0 || y == 0 || x == depth.w - 1 || y == depth.h - 1;
    if border || !valid(depth.get(x, y)) {
        return 0;
    }
    let (gx, gy) = sobel(depth, valid, x, y);
    (gx.abs() + gy.abs()).min(i64::from(u16::MAX))
}

/// The gradient's direction, one of four sectors split at 22.5 degrees
/// (OpenCV's fixed-point test).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Direction {
    /// Within 22.5 degrees of the x axis.
    Horizontal,
    /// Within 22.5 degrees of the y axis.
    Vertical,
    /// Along the diagonal through up-left and down-right (`Gx`, `Gy` of one
    /// sign).
    Falling,
    /// Along the diagonal through up-right and down-left (opposite signs).
    Rising,
}

/// The sector of `(gx, gy)`: horizontal when `|Gy| < tan(22.5) |Gx|`,
/// vertical when `|Gy| > tan(67.5) |Gx|`, else diagonal by the signs.
fn direction(gx: i64, gy: i64) -> Direction {
    let (ax, ay) = (gx.abs(), gy.abs());
    if ay << 15 < TAN_22_5_Q15 * ax {
        Direction::Horizontal
    } else if ay << 15 > (TAN_22_5_Q15 + (2 << 15)) * ax {
        Direction::Vertical
    } else if (gx < 0) != (gy < 0) {
        Direction::Rising
    } else {
        Direction::Falling
    }
}

/// Non-maximum suppression: the magnitude `m` at `(x, y)` must be a maximum
/// across the edge, along the gradient's direction. Ties as OpenCV: along x
/// and y greater than the predecessor (left, up) and at least the successor;
/// diagonally greater than both neighbours.
fn is_maximum(mag: &Image<i64>, x: usize, y: usize, dir: Direction) -> bool {
    let m = mag.get(x, y);
    let n = |dx: isize, dy: isize| mag.get((x as isize + dx) as usize, (y as isize + dy) as usize);
    match dir {
        Direction::Horizontal => m > n(-1, 0) && m >= n(1, 0),
        Direction::Vertical => m > n(0, -1) && m >= n(0, 1),
        Direction::Falling => m > n(-1, -1) && m > n(1, 1),
        Direction::Rising => m > n(1, -1) && m > n(-1, 1),
    }
}

/// The depth edges inside `roi` (never on the image border): pixels whose
/// magnitude exceeds `low` and survives non-maximum suppression are weak;
/// weak pixels whose magnitude exceeds `high` are strong; the edges are the
/// strong pixels and the weak ones 8-connected to a strong one through other
/// weak ones (hysteresis).
pub(super) fn depth_edges(
    depth: &Image<u16>,
    valid: &impl Fn(u16) -> bool,
    roi: BoundingBox,
    low: u32,
    high: u32,
) -> Image<bool> {
    let (w, h) = (depth.w, depth.h);
    let mag = Image::from_fn(w, h, |x, y| magnitude(depth, valid, x, y));
    let weak = Image::from_fn(w, h, |x, y| {
        let interior = x > 0 && y > 0 && x < w - 1 && y < h - 1;
        if !(interior && contains(&roi, x, y) && mag.get(x, y) > i64::from(low)) {
            return false;
        }
        let (gx, gy) = sobel(depth, valid, x, y);
        is_maximum(&mag, x, y, direction(gx, gy))
    });
    let mut edge = Image::from_fn(w, h, |x, y| {
        weak.get(x, y) && mag.get(x, y) > i64::from(high)
    });
    let mut queue: VecDeque<(usize, usize)> =
        edge.coords().filter(|&(x, y)| edge.get(x, y)).collect();
    while let Some((x, y)) = queue.pop_front() {
        for dy in -1..=1isize {
            for dx in -1..=1isize {
                let (nx, ny) = (x as isize + dx, y as isize + dy);
                if weak.at(nx, ny) == Some(true) && edge.at(nx, ny) == Some(false) {
                    edge.set(nx as usize, ny as usize, true);
                    queue.push_back((nx as usize, ny as usize));
                }
            }
        }
    }
    edge
}
