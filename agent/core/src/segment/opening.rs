//! Morphology on the chosen component: an opening that cuts the thin parts
//! (stem, peduncle) joining the pepper to the plant without a depth step, and
//! a closing that restores pixels lost to noise along its outline.
//!
//! Distances are chamfer 3-4 distance transforms (two raster passes, exact
//! for that metric; 3 units per pixel along a row or column), saturated just
//! above the largest threshold used, in the `grad` scratch; the `flags`
//! scratch (the Canny edge buffer, free by then) holds the sets.
//!
//! **Opening** ([`open_component`]), radius `r`, closing radius `c`. It works
//! on the *surface* mask `S`: pixels with a depth in range that the dilated
//! depth edges did not cut, whatever their colour (so a highlight or a
//! shadowed patch on the pepper does not make it look thin), on a half
//! resolution grid over the component's box (a cell is in `S` when at least
//! half its 2x2 pixels are; radii are halved, rounding up):
//!
//! 1. **Close** `S` by `c`, the dilation: cracks and bites narrower than
//!    about `2 c` (lost depth along the silhouette or in a lobe's crease) do
//!    not count as borders in the next step.
//! 2. **Erode** by `r + c`, the closing's erosion and the opening's in one:
//!    the *core* is what lies farther than `r + c` from any cell outside the
//!    dilated `S`. A strip narrower than about `2 r` (the stem, the peduncle)
//!    has no core; each wide part (the pepper, a leaf the stem joined to it)
//!    leaves one core blob. This takes a little more than eroding by `c` and
//!    then by `r` would: a chamfer ball of radius `r + c` is larger than the
//!    sum of those of `r` and `c` (the specification's tests show one case).
//! 3. **Choose** the core blob the [`Chooser`] prefers, scoring each by its
//!    cells that hold pixels of the component.
//! 4. **Dilate** that blob by `r + c` (plus one cell) and intersect with the
//!    component: the pepper keeps its outline, while a thin part leaving it
//!    is cut a few pixels beyond the pepper's silhouette.
//!
//! The image border is not an object border: a pepper cut by it is not
//! eroded from that side.
//!
//! **Closing** ([`close_kept`]), radius `c`, at full resolution on the kept
//! pixels, with a `(2 c + 1)`-pixel square (separable: rows, then columns): pixels that
//! failed the thresholds in bites of the outline up to `2 c` wide are added,
//! mouth included (a disc's single-pixel tip would leave the mouth open).

use super::BoundingBox;
use super::canny::DepthRange;
use super::codes::{BG, CUT, EDGE, KEEP, OTHER};
use super::components::{Chooser, choose_flags, find, rfind};

/// Chamfer 3-4 step along a row or column (3 units per pixel). (The
/// closing's squares are separable and need no distance transform.)
const AXIAL: u16 = 3;
/// Chamfer 3-4 step along a diagonal.
const DIAGONAL: u16 = 4;

/// Flags in the `flags` buffer.
mod flag {
    /// Outside the (closed) set.
    pub const OUT: u8 = 0;
    /// In the (closed) set.
    pub const IN: u8 = 1;
    /// In the core, not yet labelled.
    pub const CORE: u8 = 2;
    /// In a core blob that was not chosen.
    pub const OTHER_CORE: u8 = 3;
    /// In the chosen core blob.
    pub const CHOSEN: u8 = 4;
}

/// Which sides of a grid have sources beyond them.
#[derive(Debug, Clone, Copy)]
struct Sides {
    left: bool,
    right: bool,
    top: bool,
    bottom: bool,
}

impl Sides {
    const NONE: Self = Self {
        left: false,
        right: false,
        top: false,
        bottom: false,
    };
}

/// Opens the `KEEP` component (bounding box `kept`) as the module docs
/// describe. Pixels the opening removes become `OTHER`. Returns the new
/// bounding box of `KEEP`; `None` when no core blob holds a `KEEP` pixel
/// (the mask unchanged) or no `KEEP` pixel is left. `queue` is overwritten.
#[allow(clippy::too_many_arguments)]
pub(crate) fn open_component(
    mask: &mut [u8],
    depth: &[u16],
    range: DepthRange,
    w: usize,
    h: usize,
    kept: BoundingBox,
    radius: u8,
    close: u8,
    rule: &Chooser,
    dist: &mut [u16],
    flags: &mut [u8],
    queue: &mut [u32],
) -> Option<BoundingBox> {
    let (r2, c2) = (u16::from(radius).div_ceil(2), u16::from(close).div_ceil(2));
    // Far enough out that the box border, taken as outside, erodes no pixel
    // of the component.
    let margin = 2 * u32::from(r2 + 2 * c2) + 2;
    let b = kept.grow(margin, w as u32, h as u32);
    let (bw, bh) = (b.width() as usize, b.height() as usize);
    let (gw, gh) = (bw.div_ceil(2), bh.div_ceil(2));
    let grid = BoundingBox {
        u_min: 0,
        v_min: 0,
        u_max: gw as u32 - 1,
        v_max: gh as u32 - 1,
    };
    let (x0, y0) = (b.u_min as usize, b.v_min as usize);
    // The surface mask on the grid: per pixel row first (into `dist`, free
    // until the transforms), then 2x2 cells.
    let surface_row = |y: usize, out: &mut [u16]| {
        let (m, d) = (
            &mask[y * w + x0..y * w + x0 + bw],
            &depth[y * w + x0..y * w + x0 + bw],
        );
        for ((o, &m), &d) in out.iter_mut().zip(m).zip(d) {
            *o = u16::from(range.contains(d) & (m != CUT) & (m != EDGE));
        }
    };
    for gy in 0..gh {
        let (sa, rest) = dist.split_at_mut(bw);
        let sb = &mut rest[..bw];
        surface_row(y0 + 2 * gy, sa);
        // A missing second row counts as the first (the cell is judged on
        // the pixels it has).
        if 2 * gy + 1 < bh {
            surface_row(y0 + 2 * gy + 1, sb);
        } else {
            sb.copy_from_slice(sa);
        }
        let out = &mut flags[gy * gw..(gy + 1) * gw];
        let pairs = sa.chunks_exact(2).zip(sb.chunks_exact(2));
        for (o, (a, b)) in out.iter_mut().zip(pairs) {
            *o = if a[0] + a[1] + b[0] + b[1] >= 2 {
                flag::IN
            } else {
                flag::OUT
            };
        }
        if bw % 2 == 1 {
            // The last column alone.
            out[gw - 1] = if sa[bw - 1] + sb[bw - 1] >= 1 {
                flag::IN
            } else {
                flag::OUT
            };
        }
    }
    let (r, c) = (AXIAL * r2, AXIAL * c2);
    // 1. Close: dilate by c (distance to S)...
    chamfer(flags, gw, grid, dist, c, flag::IN, Sides::NONE);
    for (f, &d) in flags[..gw * gh].iter_mut().zip(&dist[..gw * gh]) {
        *f = if d <= c { flag::IN } else { flag::OUT };
    }
    // ...then erode by c and by r (2.) at once: the core is farther than
    // r + c from the dilated set's outside. Beyond the box is outside, except
    // beyond the image border.
    let beyond = Sides {
        left: b.u_min > 0,
        right: (b.u_max as usize) + 1 < w,
        top: b.v_min > 0,
        bottom: (b.v_max as usize) + 1 < h,
    };
    chamfer(flags, gw, grid, dist, r + c, flag::OUT, beyond);
    for (f, &d) in flags[..gw * gh].iter_mut().zip(&dist[..gw * gh]) {
        *f = if d > r + c { flag::CORE } else { *f };
    }
    // 3. Choose a core blob by its cells holding component pixels.
    let holds_kept = |gx: usize, gy: usize| {
        let p = (y0 + 2 * gy) * w + x0 + 2 * gx;
        let right = 2 * gx + 1 < bw;
        let down = 2 * gy + 1 < bh;
        mask[p] == KEEP
            || (right && mask[p + 1] == KEEP)
            || (down && mask[p + w] == KEEP)
            || (right && down && mask[p + w + 1] == KEEP)
    };
    let grid_rule = Chooser {
        aim: (
            (rule.aim.0 - x0 as f32) / 2.0,
            (rule.aim.1 - y0 as f32) / 2.0,
        ),
        inv_sigma2: rule.inv_sigma2 * 4.0,
        ..*rule
    };
    choose_flags(
        flags,
        gw,
        grid,
        flag::CORE,
        flag::OTHER_CORE,
        flag::CHOSEN,
        &grid_rule,
        queue,
        holds_kept,
    )?;
    // 4. Dilate it by r + c and a cell, within the component.
    let reach = r + c + AXIAL;
    chamfer(flags, gw, grid, dist, reach, flag::CHOSEN, Sides::NONE);
    let mut bb: Option<BoundingBox> = None;
    let (u0, u1) = (kept.u_min as usize, kept.u_max as usize);
    let cut_off = |m: &mut u8, d: u16| {
        *m = if (*m == KEEP) & (d > reach) {
            OTHER
        } else {
            *m
        }
    };
    for y in kept.v_min as usize..=kept.v_max as usize {
        // Pixel u0 + k lies in cell (u0 + k - x0) / 2: a pixel alone first
        // when u0 - x0 is odd, then pairs.
        let cells = &dist[((y - y0) / 2) * gw + (u0 - x0) / 2..((y - y0) / 2 + 1) * gw];
        let row = &mut mask[y * w + u0..=y * w + u1];
        let odd = (u0 - x0) % 2;
        let (lone, pairs) = row.split_at_mut(odd);
        if let Some(m) = lone.first_mut() {
            cut_off(m, cells[0]);
        }
        let cells = &cells[odd..];
        let mut pairs = pairs.chunks_exact_mut(2);
        for (pair, &d) in (&mut pairs).zip(cells) {
            cut_off(&mut pair[0], d);
            cut_off(&mut pair[1], d);
        }
        let n_pairs = (u1 - u0 + 1 - odd) / 2;
        if let Some(m) = pairs.into_remainder().first_mut() {
            cut_off(m, cells[n_pairs]);
        }
        let row = &mut mask[y * w + u0..=y * w + u1];
        if let Some(lo) = find(row, |m| m == KEEP) {
            let hi = rfind(row, |m| m == KEEP).unwrap_or(lo);
            let (lo, hi) = ((u0 + lo) as u32, (u0 + hi) as u32);
            bb = Some(BoundingBox::with_row(bb, y as u32, lo, hi));
        }
    }
    bb
}

/// Chamfer 3-4 distance (saturated at `cap + 1`) from the cells of `codes`
/// equal to `source`, over the box `b` of a grid `stride` cells wide, into
/// `dist` (whose entries past the box's last row are scratch). Beyond the box, a side in `sources` is all sources, the others
/// are infinitely far.
#[allow(clippy::too_many_arguments)]
fn chamfer(
    codes: &[u8],
    stride: usize,
    b: BoundingBox,
    dist: &mut [u16],
    cap: u16,
    source: u8,
    sources: Sides,
) {
    let far = cap.saturating_add(1);
    let (x0, x1) = (b.u_min as usize, b.u_max as usize);
    let (y0, y1) = (b.v_min as usize, b.v_max as usize);
    let n = x1 - x0 + 1;
    let out = |s: bool| if s { 0 } else { far };
    let (left_out, right_out) = (out(sources.left), out(sources.right));
    let (top_out, bottom_out) = (out(sources.top), out(sources.bottom));
    // Rows past the box's last are free: a row of them is the doubling
    // scan's scratch (else the scan runs one cell at a time).
    let end = (y1 + 1) * stride;
    let (dist, mut tmp) = if dist.len() >= end + n {
        let (d, t) = dist.split_at_mut(end);
        (d, Some(&mut t[..n]))
    } else {
        (dist, None)
    };
    // Forward pass: up-left, up, up-right (vectorisable), then left.
    for y in y0..=y1 {
        let row = y * stride + x0;
        let (done, cur) = dist.split_at_mut(row);
        let cur = &mut cur[..n];
        if y > y0 {
            let up = &done[row - stride..row - stride + n];
            min_from_row(cur, up, left_out, right_out, true);
        } else {
            cur.fill(top_out.saturating_add(AXIAL).min(far));
        }
        for (d, &m) in cur.iter_mut().zip(&codes[row..row + n]) {
            *d = if m == source { 0 } else { (*d).min(far) };
        }
        if let Some(tmp) = tmp.as_deref_mut() {
            scan_doubling(cur, tmp, left_out, far, false);
        } else {
            let mut left = left_out;
            for d in cur.iter_mut() {
                let v = (*d).min(left + AXIAL);
                *d = v;
                left = v;
            }
        }
    }
    // Backward pass: down-left, down, down-right (vectorisable), then right.
    for y in (y0..=y1).rev() {
        let row = y * stride + x0;
        let (cur, below) = dist.split_at_mut(row + n);
        let cur = &mut cur[row..];
        if y < y1 {
            let below = &below[stride - n..stride];
            min_from_row(cur, below, left_out, right_out, false);
        } else {
            let v = bottom_out.saturating_add(AXIAL);
            cur.iter_mut().for_each(|d| *d = (*d).min(v));
        }
        if let Some(tmp) = tmp.as_deref_mut() {
            scan_doubling(cur, tmp, right_out, far, true);
        } else {
            let mut right = right_out;
            for d in cur.iter_mut().rev() {
                let v = (*d).min(right + AXIAL);
                *d = v;
                right = v;
            }
        }
    }
}

/// The row scan of [`chamfer`]: `v[x] = min(a[x], v[x - 1] + AXIAL)` from
/// the left with `v[-1] = beyond` (from the right when `reverse`), over
/// `a = row` with every `a[x] <= far`, in place. Unrolled, `v[x]` is the
/// least `a[x - k] + AXIAL k` (and `beyond + AXIAL (x + 1)`); terms with
/// `AXIAL k >= far` never win (`v[x] <= a[x] <= far`), so doubling steps
/// (`v = min(v, v shifted by s + AXIAL s)`, `s = 1, 2, 4, ...`, covering
/// `k < 2 s`) until `2 s AXIAL >= far` give it exactly, each step a
/// vectorisable pass ping-ponged through `tmp` (at least as long as `row`).
fn scan_doubling(row: &mut [u16], tmp: &mut [u16], beyond: u16, far: u16, reverse: bool) {
    let n = row.len();
    let tmp = &mut tmp[..n];
    // The term from beyond the end, where it can win.
    if beyond < far {
        let mut t = beyond;
        let mut near = |v: &mut u16| {
            t = t.saturating_add(AXIAL);
            *v = (*v).min(t);
            t < far
        };
        if reverse {
            let _ = row.iter_mut().rev().all(&mut near);
        } else {
            let _ = row.iter_mut().all(&mut near);
        }
    }
    let (mut src, mut dst) = (row, tmp);
    let mut s = 1usize;
    let mut in_row = true;
    loop {
        let add = AXIAL * s as u16;
        let k = s.min(n);
        // From the left, v[x] takes v[x - s]; from the right, v[x + s].
        let (kept, near, from) = if reverse {
            (n - k..n, 0..n - k, k..n)
        } else {
            (0..k, k..n, 0..n - k)
        };
        dst[kept.clone()].copy_from_slice(&src[kept]);
        for ((d, &a), &b) in dst[near.clone()].iter_mut().zip(&src[near]).zip(&src[from]) {
            *d = a.min(b.saturating_add(add));
        }
        core::mem::swap(&mut src, &mut dst);
        in_row = !in_row;
        if 2 * u32::from(add) >= u32::from(far) || s >= n {
            break;
        }
        s *= 2;
    }
    // `src` holds the result: back into the row if it ended in `tmp`.
    if !in_row {
        dst.copy_from_slice(src);
    }
}

/// `out[k] = min(row[k] + axial, row[k-1] + diagonal, row[k+1] + diagonal)`,
/// with `left` / `right` beyond the ends; `min`ed with the old `out[k]`
/// unless `replace`.
#[inline(always)]
fn min_from_row(out: &mut [u16], row: &[u16], left: u16, right: u16, replace: bool) {
    let (axial, diagonal) = (AXIAL, DIAGONAL);
    let n = out.len();
    let edge = |k: usize, l: u16, r: u16| (row[k] + axial).min(l + diagonal).min(r + diagonal);
    let first = edge(0, left, if n > 1 { row[1] } else { right });
    let last = (n > 1).then(|| edge(n - 1, row[n - 2], right));
    if n > 2 {
        let inner = out[1..n - 1].iter_mut().zip(row.windows(3));
        if replace {
            for (o, t) in inner {
                *o = (t[1] + axial).min(t[0] + diagonal).min(t[2] + diagonal);
            }
        } else {
            for (o, t) in inner {
                *o = (*o)
                    .min(t[1] + axial)
                    .min(t[0] + diagonal)
                    .min(t[2] + diagonal);
            }
        }
    }
    let put = |o: &mut u16, v: u16| *o = if replace { v } else { (*o).min(v) };
    put(&mut out[0], first);
    if let Some(v) = last {
        put(&mut out[n - 1], v);
    }
}

/// Closes the `KEEP` pixels (bounding box `kept`) with a square of
/// `2 radius + 1` pixels: pixels that failed the thresholds (`BG`: no depth,
/// or a colour off the gate) in bites of the outline up to `2 radius` wide
/// become `KEEP`. Pixels of other components, and the cut band of depth edges, are
/// never added. Returns the number of pixels added, all inside `kept` (an
/// added pixel lies between kept ones).
pub(crate) fn close_kept(
    mask: &mut [u8],
    w: usize,
    h: usize,
    kept: BoundingBox,
    radius: u8,
    rows: &mut [u16],
    flags: &mut [u8],
) -> u32 {
    // The square is separable: dilate (then erode) along rows, then along
    // columns, with slice operations the compiler vectorises.
    let c = usize::from(radius);
    let b = kept.grow(u32::from(radius) + 1, w as u32, h as u32);
    let (x0, y0) = (b.u_min as usize, b.v_min as usize);
    let (bw, bh) = (b.width() as usize, b.height() as usize);
    let (rows, flags) = (&mut rows[..bw * bh], &mut flags[..bw * bh]);
    for (gy, out) in flags.chunks_exact_mut(bw).enumerate() {
        let m = &mask[(y0 + gy) * w + x0..(y0 + gy) * w + x0 + bw];
        for (o, &m) in out.iter_mut().zip(m) {
            *o = u8::from(m == KEEP);
        }
    }
    // Dilate along rows (rows = 1 within c of a kept pixel in the row), then
    // along columns (flags = 1 in the dilated set).
    for (out, src) in rows.chunks_exact_mut(bw).zip(flags.chunks_exact(bw)) {
        window(src, out, c, u16::max, None);
    }
    for gy in 0..bh {
        let out = &mut flags[gy * bw..(gy + 1) * bw];
        out.fill(0);
        for y in gy.saturating_sub(c)..=(gy + c).min(bh - 1) {
            for (o, &r) in out.iter_mut().zip(&rows[y * bw..(y + 1) * bw]) {
                *o |= r as u8;
            }
        }
    }
    // Erode along rows (beyond the box and the image is outside), then along
    // columns for the pixels that may be added.
    for (out, src) in rows.chunks_exact_mut(bw).zip(flags.chunks_exact(bw)) {
        window(src, out, c, u16::min, Some(0));
    }
    // A pixel may be added when its whole column window is in the eroded
    // rows: AND the rows into `flags` (free again), one vectorisable pass
    // per offset, then add the `BG` pixels there without a branch.
    let mut added = 0;
    let (u0, u1) = (kept.u_min as usize, kept.u_max as usize);
    for y in kept.v_min as usize..=kept.v_max as usize {
        let gy = y - y0;
        if gy < c || gy + c >= bh {
            continue;
        }
        let all = &mut flags[gy * bw + u0 - x0..=gy * bw + u1 - x0];
        for (o, &r) in all.iter_mut().zip(&rows[(gy - c) * bw + u0 - x0..]) {
            *o = r as u8;
        }
        for yy in gy - c + 1..=gy + c {
            for (o, &r) in all.iter_mut().zip(&rows[yy * bw + u0 - x0..]) {
                *o &= r as u8;
            }
        }
        let row = &mut mask[y * w + u0..=y * w + u1];
        let mut n = 0u32;
        for (m, &a) in row.iter_mut().zip(all.iter()) {
            let add = (*m == BG) & (a == 1);
            n += u32::from(add);
            *m = if add { KEEP } else { *m };
        }
        added += n;
    }
    added
}

/// `out[x] = op(src[x - c..=x + c])`, with `beyond` past the ends (`None`:
/// the window is clipped to the row); one vectorisable pass per offset.
fn window(src: &[u8], out: &mut [u16], c: usize, op: fn(u16, u16) -> u16, beyond: Option<u16>) {
    let n = src.len();
    for (o, &s) in out.iter_mut().zip(src) {
        *o = u16::from(s);
    }
    for k in 1..=c.min(n) {
        for (o, &s) in out[..n - k].iter_mut().zip(&src[k..]) {
            *o = op(*o, u16::from(s));
        }
        for (o, &s) in out[k..].iter_mut().zip(&src[..n - k]) {
            *o = op(*o, u16::from(s));
        }
    }
    if let Some(p) = beyond {
        let edge = c.min(n);
        for x in (0..edge).chain(n - edge..n) {
            out[x] = op(out[x], p);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::vec;
    use std::vec::Vec;

    /// Chamfer 3-4 distance between two cells, by its closed form.
    fn chamfer_between(a: (i64, i64), b: (i64, i64)) -> i64 {
        let (dx, dy) = ((a.0 - b.0).abs(), (a.1 - b.1).abs());
        4 * dx.min(dy) + 3 * (dx.max(dy) - dx.min(dy))
    }

    #[test]
    fn window_equals_the_window_max_and_min() {
        let base: [u8; 11] = [0, 1, 1, 0, 0, 0, 1, 0, 1, 1, 1];
        for n in [1usize, 2, 3, 5, 11] {
            for c in 0..5usize {
                let src = &base[..n];
                let range = |x: usize| x.saturating_sub(c)..=(x + c).min(n - 1);
                let (mut max, mut min) = (vec![9u16; n], vec![9u16; n]);
                window(src, &mut max, c, u16::max, None);
                window(src, &mut min, c, u16::min, Some(0));
                for x in 0..n {
                    let want_max = range(x).map(|k| u16::from(src[k])).max().unwrap();
                    let inside = x >= c && x + c < n;
                    let want_min = if inside {
                        range(x).map(|k| u16::from(src[k])).min().unwrap()
                    } else {
                        0
                    };
                    assert_eq!(max[x], want_max, "max n {n} c {c} x {x}");
                    assert_eq!(min[x], want_min, "min n {n} c {c} x {x}");
                }
            }
        }
    }

    #[test]
    fn chamfer_equals_the_closed_form_minimum() {
        // A pseudo-random grid (xorshift), sources about 1 in 25 cells.
        let (gw, gh) = (37usize, 23usize);
        let mut s = 0x2545_f491_u32;
        let codes: Vec<u8> = (0..gw * gh)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 17;
                s ^= s << 5;
                u8::from(s.is_multiple_of(25))
            })
            .collect();
        let grid = BoundingBox {
            u_min: 0,
            v_min: 0,
            u_max: gw as u32 - 1,
            v_max: gh as u32 - 1,
        };
        let all = Sides {
            left: true,
            right: true,
            top: true,
            bottom: true,
        };
        // Without room past the grid the row scans run one cell at a time,
        // with a row of room by doubling steps: both are checked.
        let cases = [
            (Sides::NONE, 1000u16),
            (Sides::NONE, 20),
            (all, 1000),
            (Sides::NONE, 3),
            (all, 27),
        ];
        for ((sides, cap), room) in cases.into_iter().flat_map(|c| [(c, 0), (c, gw)]) {
            let mut dist = vec![0u16; gw * gh + room];
            chamfer(&codes, gw, grid, &mut dist, cap, 1, sides);
            for y in 0..gh as i64 {
                for x in 0..gw as i64 {
                    let mut best = i64::from(cap) + 1;
                    for (k, &c) in codes.iter().enumerate() {
                        if c == 1 {
                            let src = ((k % gw) as i64, (k / gw) as i64);
                            best = best.min(chamfer_between((x, y), src));
                        }
                    }
                    if sides.left {
                        // The nearest source beyond a side is the cell just
                        // past it in the same row or column.
                        best = best
                            .min(3 * (x + 1))
                            .min(3 * (gw as i64 - x))
                            .min(3 * (y + 1))
                            .min(3 * (gh as i64 - y));
                    }
                    let got = i64::from(dist[y as usize * gw + x as usize]);
                    assert_eq!(got, best, "cell {x},{y} cap {cap} room {room}");
                }
            }
        }
    }
}
