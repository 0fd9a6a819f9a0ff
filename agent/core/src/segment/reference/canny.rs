//! The depth Canny detector before issue 13 (parity reference).

use crate::segment::canny::{CannyThresholds, DepthRange};
use crate::segment::{BoundingBox, SegmentError};

// Codes in the `edges` buffer while the detector runs. Direction sectors are
// written by the gradient pass; states by suppression and hysteresis. Both
// sets are disjoint so that the 1-pixel ring around the region (which keeps its
// sector codes) is never taken for a weak edge.
const SECTOR_H: u8 = 0; // gradient ~horizontal: compare left / right
const SECTOR_D1: u8 = 1; // gx, gy same sign: compare up-left / down-right
const SECTOR_V: u8 = 2; // gradient ~vertical: compare up / down
const SECTOR_D2: u8 = 3; // opposite signs: compare up-right / down-left
const NONE: u8 = 8;
const WEAK: u8 = 9;
/// The code of an edge pixel in the `edges` buffer after [`canny_depth`].
const EDGE: u8 = 10;

/// `tan(22.5 deg)` in Q15, as OpenCV's `canny.cpp` (`TG22`).
const TG22: i64 = 13573;

/// Runs Canny on `depth` (row-major, `width * height`) inside `roi`.
///
/// Returns the number of edge pixels `n`. On return `queue[..n]` lists them
/// (row-major indices, in no particular order), and inside `roi` (clipped to
/// the image interior) `edges[i] == EDGE` exactly at them; `grad` holds the
/// L1 magnitudes over `roi` grown by a pixel, the rest is scratch. Each buffer
/// must hold at least `width * height` elements.
#[allow(clippy::too_many_arguments)]
pub fn canny_depth(
    depth: &[u16],
    width: u32,
    height: u32,
    roi: BoundingBox,
    range: DepthRange,
    thresholds: CannyThresholds,
    grad: &mut [u16],
    edges: &mut [u8],
    queue: &mut [u32],
) -> Result<u32, SegmentError> {
    let n = crate::segment::frame::pixel_count(width, height)?;
    crate::segment::check_len("depth", depth.len(), n, true)?;
    crate::segment::check_len("scratch.grad", grad.len(), n, false)?;
    crate::segment::check_len("scratch.edges", edges.len(), n, false)?;
    crate::segment::check_len("scratch.queue", queue.len(), n, false)?;
    let Some(roi) = roi.clip_interior(width, height) else {
        return Ok(0);
    };
    gradient(
        depth,
        width as usize,
        height as usize,
        roi,
        range,
        grad,
        edges,
    );
    Ok(suppress_and_link(
        width as usize,
        roi,
        thresholds,
        grad,
        edges,
        queue,
    ))
}

/// Sobel magnitude and direction sector over `roi` grown by one pixel.
fn gradient(
    depth: &[u16],
    w: usize,
    h: usize,
    roi: BoundingBox,
    range: DepthRange,
    grad: &mut [u16],
    edges: &mut [u8],
) {
    let (x0, x1) = (roi.u_min as usize - 1, roi.u_max as usize + 1);
    let (y0, y1) = (roi.v_min as usize - 1, roi.v_max as usize + 1);
    for y in y0..=y1 {
        let row = y * w;
        if y == 0 || y == h - 1 {
            grad[row + x0..=row + x1].fill(0);
            edges[row + x0..=row + x1].fill(SECTOR_H);
            continue;
        }
        // Image-border columns of the grown region get no gradient.
        let (xa, xb) = (x0.max(1), x1.min(w - 2));
        for x in (x0..xa).chain(xb + 1..=x1) {
            grad[row + x] = 0;
            edges[row + x] = SECTOR_H;
        }
        let (up, mid, down) = (
            &depth[row - w + xa - 1..=row - w + xb + 1],
            &depth[row + xa - 1..=row + xb + 1],
            &depth[row + w + xa - 1..=row + w + xb + 1],
        );
        let out_g = &mut grad[row + xa..=row + xb];
        let out_e = &mut edges[row + xa..=row + xb];
        let windows = up.windows(3).zip(mid.windows(3)).zip(down.windows(3));
        for (((u, m), d), (g, e)) in windows.zip(out_g.iter_mut().zip(out_e.iter_mut())) {
            let c = m[1];
            if !range.contains(c) {
                *g = 0;
                *e = SECTOR_H;
                continue;
            }
            let all_valid = range.contains(u[0])
                & range.contains(u[1])
                & range.contains(u[2])
                & range.contains(m[0])
                & range.contains(m[2])
                & range.contains(d[0])
                & range.contains(d[1])
                & range.contains(d[2]);
            let (gx, gy) = if all_valid {
                sobel([u[0], u[1], u[2], m[0], m[2], d[0], d[1], d[2]].map(i32::from))
            } else {
                let pick = |v: u16| i32::from(if range.contains(v) { v } else { c });
                sobel([u[0], u[1], u[2], m[0], m[2], d[0], d[1], d[2]].map(pick))
            };
            let (ax, ay) = (i64::from(gx.unsigned_abs()), i64::from(gy.unsigned_abs()));
            *g = (ax + ay).min(i64::from(u16::MAX)) as u16;
            let tg22x = ax * TG22;
            let y15 = ay << 15;
            *e = if y15 < tg22x {
                SECTOR_H
            } else if y15 > tg22x + (ax << 16) {
                SECTOR_V
            } else if (gx ^ gy) < 0 {
                SECTOR_D2
            } else {
                SECTOR_D1
            };
        }
    }
}

/// Sobel `(Gx, Gy)` from the 8 neighbours `[tl, tc, tr, ml, mr, bl, bc, br]`.
#[inline(always)]
fn sobel(n: [i32; 8]) -> (i32, i32) {
    let [tl, tc, tr, ml, mr, bl, bc, br] = n;
    (
        (tr + 2 * mr + br) - (tl + 2 * ml + bl),
        (bl + 2 * bc + br) - (tl + 2 * tc + tr),
    )
}

/// Non-maximum suppression, double threshold and hysteresis over `roi`.
fn suppress_and_link(
    w: usize,
    roi: BoundingBox,
    t: CannyThresholds,
    grad: &[u16],
    edges: &mut [u8],
    queue: &mut [u32],
) -> u32 {
    let mut tail = 0usize;
    for y in roi.v_min as usize..=roi.v_max as usize {
        for x in roi.u_min as usize..=roi.u_max as usize {
            let i = y * w + x;
            let m = grad[i];
            if u32::from(m) <= t.low {
                edges[i] = NONE;
                continue;
            }
            let keep = match edges[i] {
                SECTOR_H => m > grad[i - 1] && m >= grad[i + 1],
                SECTOR_V => m > grad[i - w] && m >= grad[i + w],
                SECTOR_D1 => m > grad[i - w - 1] && m > grad[i + w + 1],
                _ => m > grad[i - w + 1] && m > grad[i + w - 1],
            };
            edges[i] = if !keep {
                NONE
            } else if u32::from(m) > t.high {
                queue[tail] = i as u32;
                tail += 1;
                EDGE
            } else {
                WEAK
            };
        }
    }
    // Grow strong edges through 8-connected weak ones, breadth-first with the
    // queue as an append-only list, so that afterwards `queue[..tail]` lists
    // every edge pixel. Pixels outside the region hold sector codes, never
    // WEAK, so the walk stays inside.
    let mut head = 0;
    while head < tail {
        let i = queue[head] as usize;
        head += 1;
        for j in [
            i - w - 1,
            i - w,
            i - w + 1,
            i - 1,
            i + 1,
            i + w - 1,
            i + w,
            i + w + 1,
        ] {
            if edges[j] == WEAK {
                edges[j] = EDGE;
                queue[tail] = j as u32;
                tail += 1;
            }
        }
    }
    tail as u32
}
