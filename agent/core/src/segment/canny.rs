//! Integer Canny edge detection on a 16-bit depth image.
//!
//! * **Gradient**: 3x3 Sobel, `i32`; magnitude is the L1 norm `|Gx| + |Gy|`
//!   (OpenCV's default, `L2gradient = false`), saturated to `u16`.
//! * **Holes and out-of-range depth**: only depths inside the segmentation's
//!   depth range are *valid*. A pixel that is not valid has magnitude 0 and is
//!   never an edge; in the Sobel neighbourhood of a valid pixel, every invalid
//!   neighbour is replaced by the centre pixel's own depth. So a hole (raw 0),
//!   or the far background, contributes no gradient at all: it neither creates
//!   a ring of edges that would eat the pepper nor bends real edges. Holes and
//!   background still separate objects, because the depth threshold already
//!   drops them from the mask; the edges are needed only between two valid
//!   surfaces (a leaf a few cm in front of the pepper).
//! * **Non-maximum suppression** on 4 direction sectors (0, 45, 90, 135
//!   degrees, split at 22.5 degrees with OpenCV's fixed-point `tan 22.5`).
//!   Ties are broken as OpenCV does: along x and y a pixel must be greater than
//!   its predecessor and at least its successor; diagonally greater than both.
//!   On an ideal step the edge therefore lies on the last pixel before the
//!   step (left or upper side).
//! * **Hysteresis**: magnitude `> high` is strong, `> low` weak; weak pixels
//!   8-connected (through other weak ones) to a strong one are kept. The walk
//!   uses an explicit queue in the caller's `queue` buffer; every pixel is
//!   queued at most once, so `roi` pixels is enough capacity.
//! * Work is restricted to a region of interest; pixels on the image border are
//!   never edges.

use super::components::{find_chunked, rfind_chunked};
use super::{BoundingBox, SegmentError};

// Direction sectors (computed where the magnitude passes the low threshold)
// and the codes in the `edges` buffer while the detector runs.
const SECTOR_H: u8 = 0; // gradient ~horizontal: compare left / right
const SECTOR_D1: u8 = 1; // gx, gy same sign: compare up-left / down-right
const SECTOR_V: u8 = 2; // gradient ~vertical: compare up / down
const SECTOR_D2: u8 = 3; // opposite signs: compare up-right / down-left
const NONE: u8 = 8;
const WEAK: u8 = 9;
/// The code of an edge pixel in the `edges` buffer after [`canny_depth`].
pub const EDGE: u8 = 10;

/// `tan(22.5 deg)` in Q15, as OpenCV's `canny.cpp` (`TG22`).
const TG22: i64 = 13573;

/// Depth values inside this inclusive raw range are valid surface samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DepthRange {
    /// Smallest valid raw depth (should be >= 1: 0 means "no data").
    pub min: u16,
    /// Largest valid raw depth.
    pub max: u16,
}

impl DepthRange {
    /// Whether `d` is a valid depth.
    #[inline(always)]
    pub fn contains(self, d: u16) -> bool {
        d.wrapping_sub(self.min) <= self.max.wrapping_sub(self.min)
    }
}

/// Canny thresholds on the L1 Sobel magnitude, in raw depth units (an ideal
/// axis-aligned step of `s` units has magnitude `4 s`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CannyThresholds {
    /// Weak-edge threshold: magnitude must exceed it.
    pub low: u32,
    /// Strong-edge threshold: magnitude must exceed it.
    pub high: u32,
}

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
    let n = super::frame::pixel_count(width, height)?;
    super::check_len("depth", depth.len(), n, true)?;
    super::check_len("scratch.grad", grad.len(), n, false)?;
    super::check_len("scratch.edges", edges.len(), n, false)?;
    super::check_len("scratch.queue", queue.len(), n, false)?;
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
        depth,
        range,
        width as usize,
        roi,
        thresholds,
        grad,
        edges,
        queue,
    ))
}

/// Sobel magnitude over `roi` grown by one pixel, branch-free per row so
/// that the compiler vectorises it. The direction sector is needed only
/// where the magnitude passes the low threshold, so [`suppress_and_link`]
/// computes it there ([`sector_at`]). The `edges` ring just outside `roi`
/// is set to [`NONE`] (never [`WEAK`]), which keeps the hysteresis walk
/// inside.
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
    let (lo, span) = (range.min, range.max.wrapping_sub(range.min));
    for y in y0..=y1 {
        let row = y * w;
        if y == y0 || y == y1 {
            edges[row + x0..=row + x1].fill(NONE);
        } else {
            edges[row + x0] = NONE;
            edges[row + x1] = NONE;
        }
        if y == 0 || y == h - 1 {
            grad[row + x0..=row + x1].fill(0);
            continue;
        }
        // Image-border columns of the grown region get no gradient.
        let (xa, xb) = (x0.max(1), x1.min(w - 2));
        for x in (x0..xa).chain(xb + 1..=x1) {
            grad[row + x] = 0;
        }
        // Only a valid centre has a magnitude: the row's run from its first
        // to its last valid depth is computed, the rest is 0.
        let valid = |d: u16| d.wrapping_sub(lo) <= span;
        let centres = &depth[row + xa..=row + xb];
        let Some(first) = find_u16(centres, valid) else {
            grad[row + xa..=row + xb].fill(0);
            continue;
        };
        let last = rfind_u16(centres, valid).unwrap_or(first);
        grad[row + xa..row + xa + first].fill(0);
        grad[row + xa + last + 1..=row + xb].fill(0);
        let (xa, n) = (xa + first, last + 1 - first);
        let at = |r: usize, k: usize| &depth[r + xa - 1 + k..r + xa - 1 + k + n];
        let (tl, tc, tr) = (at(row - w, 0), at(row - w, 1), at(row - w, 2));
        let (ml, mc, mr) = (at(row, 0), at(row, 1), at(row, 2));
        let (bl, bc, br) = (at(row + w, 0), at(row + w, 1), at(row + w, 2));
        let out = &mut grad[row + xa..row + xa + n];
        if span <= NARROW_SPAN {
            // Depth offsets from `lo` fit in 12 bits, so the Sobel sums fit
            // in i16 (|Gx| + |Gy| <= 8 * span): twice the lanes, same values.
            // An invalid centre's offset is clamped only to keep the
            // discarded sums in range.
            for k in 0..n {
                let c = mc[k].wrapping_sub(lo);
                let cv = c.min(span);
                let pick = |v: u16| {
                    let o = v.wrapping_sub(lo);
                    (if o <= span { o } else { cv }) as i16
                };
                let (a, b, cc) = (pick(tl[k]), pick(tc[k]), pick(tr[k]));
                let (d, e) = (pick(ml[k]), pick(mr[k]));
                let (f, g, hh) = (pick(bl[k]), pick(bc[k]), pick(br[k]));
                let gx = (cc + 2 * e + hh) - (a + 2 * d + f);
                let gy = (f + 2 * g + hh) - (a + 2 * b + cc);
                let m = gx.unsigned_abs() + gy.unsigned_abs();
                out[k] = if c <= span { m } else { 0 };
            }
            continue;
        }
        for k in 0..n {
            let c = mc[k];
            let valid = |v: u16| v.wrapping_sub(lo) <= span;
            // Invalid neighbours take the centre's depth.
            let pick = |v: u16| i32::from(if valid(v) { v } else { c });
            let (a, b, cc) = (pick(tl[k]), pick(tc[k]), pick(tr[k]));
            let (d, e) = (pick(ml[k]), pick(mr[k]));
            let (f, g, hh) = (pick(bl[k]), pick(bc[k]), pick(br[k]));
            let gx = (cc + 2 * e + hh) - (a + 2 * d + f);
            let gy = (f + 2 * g + hh) - (a + 2 * b + cc);
            let m = (gx.abs() + gy.abs()).min(i32::from(u16::MAX)) as u16;
            out[k] = if valid(c) { m } else { 0 };
        }
    }
}

/// Depths tested at once when [`gradient`] looks for a row's first and last
/// valid depth.
const SCAN16: usize = 16;

/// The index of the first depth of `s` for which `hit` holds.
#[inline(always)]
fn find_u16(s: &[u16], hit: impl Fn(u16) -> bool + Copy) -> Option<usize> {
    find_chunked::<u16, SCAN16>(s, hit)
}

/// The index of the last depth of `s` for which `hit` holds.
#[inline(always)]
fn rfind_u16(s: &[u16], hit: impl Fn(u16) -> bool + Copy) -> Option<usize> {
    rfind_chunked::<u16, SCAN16>(s, hit)
}

/// Widest depth range (raw units) whose Sobel sums [`gradient`] takes in
/// 16-bit lanes.
const NARROW_SPAN: u16 = 4095;

/// The direction sector of the gradient at interior pixel `i` (whose depth
/// is valid), from the same Sobel sums as [`gradient`].
fn sector_at(depth: &[u16], w: usize, i: usize, range: DepthRange) -> u8 {
    let c = depth[i];
    let pick = |j: usize| {
        let v = depth[j];
        i32::from(if range.contains(v) { v } else { c })
    };
    let (gx, gy) = sobel([
        pick(i - w - 1),
        pick(i - w),
        pick(i - w + 1),
        pick(i - 1),
        pick(i + 1),
        pick(i + w - 1),
        pick(i + w),
        pick(i + w + 1),
    ]);
    let (ax, ay) = (i64::from(gx.unsigned_abs()), i64::from(gy.unsigned_abs()));
    let tg22x = ax * TG22;
    let y15 = ay << 15;
    if y15 < tg22x {
        SECTOR_H
    } else if y15 > tg22x + (ax << 16) {
        SECTOR_V
    } else if (gx ^ gy) < 0 {
        SECTOR_D2
    } else {
        SECTOR_D1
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
#[allow(clippy::too_many_arguments)]
fn suppress_and_link(
    depth: &[u16],
    range: DepthRange,
    w: usize,
    roi: BoundingBox,
    t: CannyThresholds,
    grad: &[u16],
    edges: &mut [u8],
    queue: &mut [u32],
) -> u32 {
    let mut tail = 0usize;
    // A magnitude passes when it exceeds `low` (never, past u16::MAX).
    let low = t.low.min(u32::from(u16::MAX)) as u16;
    /// Pixels skipped at once when none of them passes (vectorised max).
    const CHUNK: usize = 32;
    for y in roi.v_min as usize..=roi.v_max as usize {
        let (a, b) = (y * w + roi.u_min as usize, y * w + roi.u_max as usize + 1);
        edges[a..b].fill(NONE);
        for (c, chunk) in grad[a..b].chunks(CHUNK).enumerate() {
            if chunk.iter().fold(0u16, |acc, &m| acc.max(m)) <= low {
                continue;
            }
            for (k, &m) in chunk.iter().enumerate() {
                if m <= low {
                    continue;
                }
                let i = a + c * CHUNK + k;
                let keep = match sector_at(depth, w, i, range) {
                    SECTOR_H => m > grad[i - 1] && m >= grad[i + 1],
                    SECTOR_V => m > grad[i - w] && m >= grad[i + w],
                    SECTOR_D1 => m > grad[i - w - 1] && m > grad[i + w + 1],
                    _ => m > grad[i - w + 1] && m > grad[i + w - 1],
                };
                if !keep {
                    continue;
                }
                edges[i] = if u32::from(m) > t.high {
                    queue[tail] = i as u32;
                    tail += 1;
                    EDGE
                } else {
                    WEAK
                };
            }
        }
    }
    // Grow strong edges through 8-connected weak ones, breadth-first with the
    // queue as an append-only list, so that afterwards `queue[..tail]` lists
    // every edge pixel. Pixels just outside the region hold NONE, never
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

#[cfg(test)]
mod tests {
    use super::{find_u16, rfind_u16};

    #[test]
    fn find_u16_and_rfind_u16_equal_position_and_rposition() {
        let mut s = [0u16; 100];
        for len in [0usize, 1, 15, 16, 17, 32, 47, 100] {
            for at in [
                None,
                Some(0),
                Some(7),
                Some(15),
                Some(16),
                Some(40),
                Some(99),
            ] {
                s.fill(0);
                for k in [Some(3usize), at, Some(len.saturating_sub(2))]
                    .into_iter()
                    .flatten()
                {
                    if k < len {
                        s[k] = 300;
                    }
                }
                let v = &s[..len];
                let hit = |d: u16| d.wrapping_sub(120) <= 380;
                assert_eq!(
                    find_u16(v, hit),
                    v.iter().position(|&d| hit(d)),
                    "{len} {at:?}"
                );
                assert_eq!(
                    rfind_u16(v, hit),
                    v.iter().rposition(|&d| hit(d)),
                    "{len} {at:?}"
                );
            }
        }
    }
}
