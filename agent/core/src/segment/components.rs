//! Connected components of the cut mask: choosing the pepper, regrowing it
//! into its edge band and filling its holes.
//!
//! The pepper's component is found by union-find over the rows' runs of
//! candidates ([`choose`]); the other components (the opening's core blobs,
//! holes, the outside) by floods. Pixel floods ([`flood`]) are breadth-first
//! over an explicit queue in the caller's scratch: a pixel is marked when it
//! is queued, so it is queued at most once and `width * height` entries
//! always suffice; after a flood, `queue[..n]` lists exactly the pixels of
//! the component. Run floods ([`span_fill`]) keep a stack of run starts
//! there.

use super::BoundingBox;

/// Division by the image width without a hardware divide (Lemire, Kaser and
/// Kurz, "Faster remainder by direct computation", 2019): exact for every
/// `u32` dividend and divisor >= 2.
#[derive(Debug, Clone, Copy)]
pub(crate) struct RowCol {
    w: u64,
    m: u64,
}

impl RowCol {
    pub(crate) fn new(w: usize) -> Self {
        Self {
            w: w as u64,
            m: u64::MAX / w as u64 + 1,
        }
    }

    /// `(i % w, i / w)`.
    #[inline(always)]
    pub(crate) fn split(&self, i: usize) -> (usize, usize) {
        let y = ((u128::from(self.m) * i as u128) >> 64) as u64;
        ((i as u64 - y * self.w) as usize, y as usize)
    }
}
use super::codes::{CAND, CUT, KEEP, OTHER, OUTSIDE, TMP};

/// The rule that picks the pepper among the components.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Chooser {
    /// Smallest eligible area, pixels.
    pub min_area: u32,
    /// Aim point, pixels.
    pub aim: (f32, f32),
    /// `1 / sigma^2`, pixels^-2.
    pub inv_sigma2: f32,
}

impl Chooser {
    /// `area / (1 + d^2 / sigma^2)`, `d` from the centroid to the aim point.
    pub(crate) fn score(&self, area: u32, sum_u: u64, sum_v: u64) -> f32 {
        let a = area as f32;
        let du = sum_u as f32 / a - self.aim.0;
        let dv = sum_v as f32 / a - self.aim.1;
        a / (1.0 + (du * du + dv * dv) * self.inv_sigma2)
    }

    /// Makes the component of `seed` (its area and centroid sums) the
    /// `best` so far if it is eligible and scores higher (the first of equal
    /// scores stays).
    #[inline]
    pub(crate) fn consider(
        &self,
        best: &mut Option<(usize, f32)>,
        seed: usize,
        area: u32,
        sum_u: u64,
        sum_v: u64,
    ) {
        if area < self.min_area.max(1) {
            return;
        }
        let s = self.score(area, sum_u, sum_v);
        if best.is_none_or(|(_, b)| s > b) {
            *best = Some((seed, s));
        }
    }
}

/// Labels the best-scoring eligible 4-connected component of `CAND` pixels
/// inside `region` `KEEP` and every other `OTHER`; returns the kept one's
/// bounding box (`None` if none is eligible) and the number of components.
///
/// The components are found by union-find over the rows' runs of
/// candidates ([`label_runs`]), each pixel read once and written once; when
/// a frame has more runs than `queue` holds records for, by flooding each
/// ([`choose_by_flooding`], then [`keep`]). Both choose the same component
/// (the first of equal scores in the raster order of their first pixels)
/// and label the same pixels.
pub(crate) fn choose(
    mask: &mut [u8],
    w: usize,
    h: usize,
    region: BoundingBox,
    rule: &Chooser,
    queue: &mut [u32],
) -> (Option<BoundingBox>, u32) {
    let Some(runs) = label_runs(mask, w, region, queue) else {
        let (seed, count) = choose_by_flooding(mask, w, region, rule, queue);
        return (seed.map(|s| keep(mask, w, h, s, queue)), count);
    };
    // Runs are in raster order and a component's root is its first run, so
    // the roots come in the order of their first pixels, as the flood finds
    // them (`best` holds a root's run index).
    let mut best: Option<(usize, f32)> = None;
    let mut count = 0;
    for r in 0..runs {
        let rec = &queue[RUN * r..RUN * (r + 1)];
        if rec[PARENT] as usize == r {
            count += 1;
            rule.consider(&mut best, r, rec[AREA], wide(rec, SU), wide(rec, SV));
        }
    }
    let best = best.map(|(r, _)| r);
    let mut bb: Option<BoundingBox> = None;
    for rec in queue[..RUN * runs].chunks_exact(RUN) {
        let (start, len) = (rec[START] as usize, rec[LEN] as usize);
        let chosen = Some(rec[PARENT] as usize) == best;
        mask[start..start + len].fill(if chosen { KEEP } else { OTHER });
        if chosen {
            let (l, y) = ((start % w) as u32, (start / w) as u32);
            bb = Some(BoundingBox::with_row(bb, y, l, l + len as u32 - 1));
        }
    }
    (bb, count)
}

/// [`choose`] by flooding each component run by run ([`span_fill`]): area
/// and centroid sums per run.
fn choose_by_flooding(
    mask: &mut [u8],
    w: usize,
    region: BoundingBox,
    rule: &Chooser,
    queue: &mut [u32],
) -> (Option<usize>, u32) {
    choose_among(mask, w, region, CAND, OTHER, rule, queue, |y, l, r| {
        let len = (r - l + 1) as u64;
        ((l + r) as u64 * len / 2, y as u64 * len, len as u32)
    })
}

/// `u32`s per run record of [`label_runs`].
const RUN: usize = 8;
/// Record fields: first pixel, length, parent run (a root is its own), and
/// for a root its component's area and column and row sums (`u64`s in two
/// words, low first: [`wide`]).
const START: usize = 0;
const LEN: usize = 1;
const PARENT: usize = 2;
const AREA: usize = 3;
const SU: usize = 4;
const SV: usize = 6;

/// The `u64` in words `at`, `at + 1` of a record (low word first).
#[inline(always)]
fn wide(rec: &[u32], at: usize) -> u64 {
    u64::from(rec[at]) | (u64::from(rec[at + 1]) << 32)
}

/// Stores `v` as [`wide`] reads it.
#[inline(always)]
fn set_wide(rec: &mut [u32], at: usize, v: u64) {
    (rec[at], rec[at + 1]) = (v as u32, (v >> 32) as u32);
}

/// The root of run `r`, halving the path on the way.
#[inline(always)]
fn root(queue: &mut [u32], mut r: usize) -> usize {
    loop {
        let p = queue[RUN * r + PARENT] as usize;
        if p == r {
            return r;
        }
        let gp = queue[RUN * p + PARENT];
        queue[RUN * r + PARENT] = gp;
        r = p;
    }
}

/// Finds the row runs of `CAND` pixels in `region`, in raster order, as
/// records in `queue`, and joins runs of adjacent rows that share a column
/// (4-connected) by union-find, a root always the lower (earlier) run, so a
/// component's root is its first run and holds its first pixel. Then every
/// root holds its component's area and sums, and its parent is itself.
/// Returns the number of runs, or `None` (nothing done with the mask) when
/// `queue` has no room for their records.
fn label_runs(mask: &[u8], w: usize, region: BoundingBox, queue: &mut [u32]) -> Option<usize> {
    let cap = queue.len() / RUN;
    let (x0, x1) = (region.u_min as usize, region.u_max as usize);
    let mut n = 0usize;
    let mut prev = 0..0;
    for y in region.v_min as usize..=region.v_max as usize {
        let row = y * w;
        let first = n;
        let mut x = x0;
        let mut p = prev.start;
        while x <= x1 {
            let Some(k) = find(&mask[row + x..=row + x1], |m| m == CAND) else {
                break;
            };
            let l = x + k;
            let r = l + run_len(&mask[row + l + 1..=row + x1], CAND);
            if n == cap {
                return None;
            }
            let rec = &mut queue[RUN * n..RUN * (n + 1)];
            rec[START] = (row + l) as u32;
            rec[LEN] = (r - l + 1) as u32;
            rec[PARENT] = n as u32;
            // Join the runs of the row above that share a column with l..=r
            // (they are in column order: skip those ending before l).
            while p < prev.end {
                let (ps, pl) = (
                    queue[RUN * p + START] as usize,
                    queue[RUN * p + LEN] as usize,
                );
                let (pa, pb) = (ps - (row - w), ps - (row - w) + pl - 1);
                if pb < l {
                    p += 1;
                    continue;
                }
                if pa > r {
                    break;
                }
                let (a, b) = (root(queue, p), root(queue, n));
                let (lo, hi) = if a < b { (a, b) } else { (b, a) };
                queue[RUN * hi + PARENT] = lo as u32;
                // The next run of this row may share the run above too.
                if pb > r {
                    break;
                }
                p += 1;
            }
            n += 1;
            x = r + 2;
        }
        prev = first..n;
    }
    // Sums into the roots, in order (a run's parent is earlier, so its root
    // is final once the run is reached).
    for r in 0..n {
        let rt = root(queue, r);
        queue[RUN * r + PARENT] = rt as u32;
        let rec = &queue[RUN * r..RUN * (r + 1)];
        let (start, len) = (rec[START] as usize, u64::from(rec[LEN]));
        let (l, y) = (start % w, start / w);
        let (su, sv) = ((2 * l as u64 + len - 1) * len / 2, y as u64 * len);
        let acc = &mut queue[RUN * rt..RUN * (rt + 1)];
        if rt == r {
            acc[AREA..].fill(0);
        }
        acc[AREA] += len as u32;
        set_wide(acc, SU, wide(acc, SU) + su);
        set_wide(acc, SV, wide(acc, SV) + sv);
    }
    Some(n)
}

/// Labels every 4-connected component of `member` codes in `codes` inside
/// `region` as `other`, then relabels the best-scoring eligible one `chosen`;
/// returns its seed pixel (`None`, with every component `other`, if none is
/// eligible). A component's area and centroid count only its pixels `(x,
/// y)` with `counts(x, y)`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn choose_flags(
    codes: &mut [u8],
    w: usize,
    region: BoundingBox,
    member: u8,
    other: u8,
    chosen: u8,
    rule: &Chooser,
    queue: &mut [u32],
    counts: impl Fn(usize, usize) -> bool,
) -> Option<usize> {
    let (seed, _) = choose_among(codes, w, region, member, other, rule, queue, |y, l, r| {
        let (mut su, mut area) = (0u64, 0u32);
        for x in l..=r {
            if counts(x, y) {
                su += x as u64;
                area += 1;
            }
        }
        (su, y as u64 * u64::from(area), area)
    });
    let seed = seed?;
    span_fill::<false>(
        codes,
        w,
        region,
        seed,
        |c| c == other,
        chosen,
        queue,
        |_, _, _| {},
    );
    Some(seed)
}

/// Labels every 4-connected component of `member` codes inside `region` as
/// `label`, run by run ([`span_fill`]), and returns the seed pixel (its first
/// in raster order) of the best-scoring eligible one by the [`Chooser`],
/// plus the number of components. `run_sums(y, x_first, x_last)` gives a
/// run's column sum, row sum and area as the component counts them.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn choose_among(
    mask: &mut [u8],
    w: usize,
    region: BoundingBox,
    member: u8,
    label: u8,
    rule: &Chooser,
    queue: &mut [u32],
    mut run_sums: impl FnMut(usize, usize, usize) -> (u64, u64, u32),
) -> (Option<usize>, u32) {
    let mut best: Option<(usize, f32)> = None;
    let mut count = 0;
    for y in region.v_min as usize..=region.v_max as usize {
        let row = y * w;
        let mut x = region.u_min as usize;
        let x1 = region.u_max as usize;
        while x <= x1 {
            // Skip to the next member of the row.
            let Some(k) = find(&mask[row + x..=row + x1], |m| m == member) else {
                break;
            };
            x += k;
            let seed = row + x;
            count += 1;
            let (mut su, mut sv, mut area) = (0u64, 0u64, 0u32);
            span_fill::<false>(
                mask,
                w,
                region,
                seed,
                |m| m == member,
                label,
                queue,
                |y, l, r| {
                    let (u, v, a) = run_sums(y, l, r);
                    su += u;
                    sv += v;
                    area += a;
                },
            );
            x += 1;
            rule.consider(&mut best, seed, area, su, sv);
        }
    }
    (best.map(|(seed, _)| seed), count)
}

/// Marks the component of `seed` (`OTHER`) as `KEEP`; returns its bounding
/// box (`queue` is overwritten). [`choose`]'s fallback.
pub(crate) fn keep(
    mask: &mut [u8],
    w: usize,
    h: usize,
    seed: usize,
    queue: &mut [u32],
) -> BoundingBox {
    let image = BoundingBox {
        u_min: 0,
        v_min: 0,
        u_max: w as u32 - 1,
        v_max: h as u32 - 1,
    };
    let mut bb: Option<BoundingBox> = None;
    span_fill::<false>(
        mask,
        w,
        image,
        seed,
        |m| m == OTHER,
        KEEP,
        queue,
        |y, l, r| {
            bb = Some(BoundingBox::with_row(bb, y as u32, l as u32, r as u32));
        },
    );
    bb.unwrap_or(image)
}

/// Grows the `KEEP` pixels (bounding box `kept`) by up to `steps`
/// 4-connected pixels into `CUT` pixels, one breadth-first layer a step
/// (`queue` is overwritten). Returns the new bounding box.
///
/// The first layer is the `CUT` pixels 4-adjacent to a `KEEP` one: they are
/// found by scanning the box grown by a pixel for `CUT` pixels (the few of
/// the cut band, 32 bytes at a time) rather than by visiting every kept
/// pixel's neighbours, and marked `TMP` until the layer is complete; the
/// later layers grow from the pixels added.
pub(crate) fn regrow(
    mask: &mut [u8],
    w: usize,
    h: usize,
    kept: BoundingBox,
    steps: u8,
    queue: &mut [u32],
) -> BoundingBox {
    if steps == 0 {
        return kept;
    }
    let n = 0;
    let b = kept.grow(1, w as u32, h as u32);
    let (x0, x1) = (b.u_min as usize, b.u_max as usize);
    let mut next = n;
    for y in b.v_min as usize..=b.v_max as usize {
        let row = y * w;
        let mut x = x0;
        while x <= x1 {
            let Some(k) = find(&mask[row + x..=row + x1], |m| m == CUT) else {
                break;
            };
            x += k;
            let i = row + x;
            let touches = (x > 0 && mask[i - 1] == KEEP)
                || (x + 1 < w && mask[i + 1] == KEEP)
                || (y > 0 && mask[i - w] == KEEP)
                || (y + 1 < h && mask[i + w] == KEEP);
            if touches {
                mask[i] = TMP;
                queue[next] = i as u32;
                next += 1;
            }
            x += 1;
        }
    }
    for &i in &queue[n..next] {
        mask[i as usize] = KEEP;
    }
    let (mut start, mut end) = (n, next);
    let rc = RowCol::new(w);
    for _ in 1..steps {
        if start == end {
            break;
        }
        let mut next = end;
        for k in start..end {
            let i = queue[k] as usize;
            let (x, y) = rc.split(i);
            let mut visit = |j: usize| {
                if mask[j] == CUT {
                    mask[j] = KEEP;
                    queue[next] = j as u32;
                    next += 1;
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < w {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - w);
            }
            if y + 1 < h {
                visit(i + w);
            }
        }
        (start, end) = (end, next);
    }
    if end == n {
        return kept;
    }
    kept.union(bounds(&queue[n..end], w))
}

/// Bounding box of a non-empty pixel list.
fn bounds(list: &[u32], w: usize) -> BoundingBox {
    let rc = RowCol::new(w);
    let (fx, fy) = rc.split(list[0] as usize);
    let mut bb = BoundingBox {
        u_min: fx as u32,
        v_min: fy as u32,
        u_max: fx as u32,
        v_max: fy as u32,
    };
    for &i in list {
        let (x, y) = rc.split(i as usize);
        let (x, y) = (x as u32, y as u32);
        bb.u_min = bb.u_min.min(x);
        bb.u_max = bb.u_max.max(x);
        bb.v_min = bb.v_min.min(y);
        bb.v_max = bb.v_max.max(y);
    }
    bb
}

/// Fills the holes of the kept component (`KEEP`, bounding box `kept`): the
/// 8-connected regions of other pixels that do not reach the box's border,
/// have at most `max_hole` pixels and contain no candidate pixel of another
/// component: neither `OTHER` nor `CUT` (cut pixels left after regrowth lie
/// beyond an edge, e.g. a small leaf tip in front of the pepper that the
/// dilated edges removed whole). Depth holes, highlights (failed thresholds)
/// and the pepper's own edge lines are filled. Returns the pixels filled.
pub(crate) fn fill_holes(
    mask: &mut [u8],
    w: usize,
    h: usize,
    kept: BoundingBox,
    max_hole: u32,
    queue: &mut [u32],
) -> u32 {
    let r = kept.grow(1, w as u32, h as u32);
    let not_kept = |c: u8| c != KEEP && c != OUTSIDE;
    // Everything reachable from the border of the grown box is outside.
    let (x0, x1, y0, y1) = (
        r.u_min as usize,
        r.u_max as usize,
        r.v_min as usize,
        r.v_max as usize,
    );
    for y in y0..=y1 {
        let step = if y == y0 || y == y1 {
            1
        } else {
            (x1 - x0).max(1)
        };
        for x in (x0..=x1).step_by(step) {
            let i = y * w + x;
            if not_kept(mask[i]) {
                span_fill::<true>(mask, w, r, i, not_kept, OUTSIDE, queue, |_, _, _| {});
            }
        }
    }
    let mut filled = 0;
    let hole = |c: u8| c != KEEP && c != OUTSIDE && c != TMP;
    for y in y0..=y1 {
        let mut x = x0;
        while x <= x1 {
            // Skip to the next hole pixel of the row.
            let Some(k) = find(&mask[y * w + x..=y * w + x1], hole) else {
                break;
            };
            x += k;
            let seed = y * w + x;
            x += 1;
            let mut foreign = false;
            let n = flood::<true>(mask, w, r, seed, hole, TMP, queue, |_, c| {
                foreign |= c == OTHER || c == CUT;
            });
            let fill = !foreign && n as u32 <= max_hole;
            let code = if fill { KEEP } else { OUTSIDE };
            for &i in &queue[..n] {
                mask[i as usize] = code;
            }
            if fill {
                filled += n as u32;
            }
        }
    }
    filled
}

/// Scanline flood from `seed` (a pixel passing `member`) over the 4- or
/// 8-connected (`EIGHT`) pixels of `region` passing `member`: labels them
/// `label` (which fails `member`) a maximal row run at a time and calls
/// `on_run(y, x_first, x_last)` once per run. A run's neighbours are the
/// pixels of the rows above and below over its columns, 8-connected from one
/// column before it to one after. The same pixels as a pixel-by-pixel flood
/// ([`flood`]), in fewer steps. `queue` is a stack of run starts: a run is
/// pushed once, so `width * height` entries suffice. A popped run's end is
/// found again by scanning its label: the pixel after a maximal run failed
/// `member` when the run was labelled, so it never takes `label` in this
/// flood, and it cannot hold `label` from an earlier flood (it would have
/// been connected to the run).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn span_fill<const EIGHT: bool>(
    mask: &mut [u8],
    w: usize,
    region: BoundingBox,
    seed: usize,
    member: impl Fn(u8) -> bool + Copy,
    label: u8,
    queue: &mut [u32],
    mut on_run: impl FnMut(usize, usize, usize),
) {
    let (x0, x1) = (region.u_min as usize, region.u_max as usize);
    let (y0, y1) = (region.v_min as usize, region.v_max as usize);
    let mut top = 0usize;
    // Labels the maximal member run through (x, y), pushes its start and
    // returns its last x.
    let mut fill_run = |mask: &mut [u8], queue: &mut [u32], top: &mut usize, x: usize, y: usize| {
        let row = y * w;
        let mut l = x;
        while l > x0 && member(mask[row + l - 1]) {
            l -= 1;
        }
        let r = x + find(&mask[row + x + 1..=row + x1], |m| !member(m)).unwrap_or(x1 - x);
        mask[row + l..=row + r].fill(label);
        on_run(y, l, r);
        queue[*top] = (row + l) as u32;
        *top += 1;
        r
    };
    let rc = RowCol::new(w);
    let (sx, sy) = rc.split(seed);
    fill_run(mask, queue, &mut top, sx, sy);
    while top > 0 {
        top -= 1;
        let start = queue[top] as usize;
        let (l, y) = rc.split(start);
        let row = y * w;
        let r = l + run_len(&mask[row + l + 1..=row + x1], label);
        let (a, b) = if EIGHT {
            (l.saturating_sub(1).max(x0), (r + 1).min(x1))
        } else {
            (l, r)
        };
        for yy in [y.wrapping_sub(1), y + 1] {
            if yy < y0 || yy > y1 {
                continue;
            }
            let mut x = a;
            while x <= b {
                // The next member pixel over the run, if any.
                let over = &mask[yy * w + x..=yy * w + b];
                let Some(k) = find(over, member) else {
                    break;
                };
                x = fill_run(mask, queue, &mut top, x + k, yy) + 1;
            }
        }
    }
}

/// [`span_fill`], 4-connected, over the pixels equal to `member`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn span_fill_4(
    mask: &mut [u8],
    w: usize,
    region: BoundingBox,
    seed: usize,
    member: u8,
    label: u8,
    queue: &mut [u32],
    on_run: impl FnMut(usize, usize, usize),
) {
    span_fill::<false>(mask, w, region, seed, |m| m == member, label, queue, on_run);
}

/// How many leading pixels of `row` equal `code`.
#[inline(always)]
fn run_len(row: &[u8], code: u8) -> usize {
    find(row, |m| m != code).unwrap_or(row.len())
}

/// Bytes tested at once by [`find`] and [`rfind`].
const SCAN: usize = 32;

/// The index of the first byte of `s` for which `hit` holds, [`SCAN`] at a
/// time ([`find_chunked`]).
#[inline(always)]
pub(crate) fn find(s: &[u8], hit: impl Fn(u8) -> bool + Copy) -> Option<usize> {
    find_chunked::<u8, SCAN>(s, hit)
}

/// The index of the last byte of `s` for which `hit` holds (see [`find`]).
#[inline(always)]
pub(crate) fn rfind(s: &[u8], hit: impl Fn(u8) -> bool + Copy) -> Option<usize> {
    rfind_chunked::<u8, SCAN>(s, hit)
}

/// The index of the first element of `s` for which `hit` holds: `N` at a
/// time (the test of a whole chunk vectorises), then within the chunk.
#[inline(always)]
pub(crate) fn find_chunked<T: Copy, const N: usize>(
    s: &[T],
    hit: impl Fn(T) -> bool + Copy,
) -> Option<usize> {
    let mut chunks = s.chunks_exact(N);
    let mut base = 0;
    for c in &mut chunks {
        if c.iter().fold(false, |a, &m| a | hit(m)) {
            return c.iter().position(|&m| hit(m)).map(|k| base + k);
        }
        base += N;
    }
    chunks
        .remainder()
        .iter()
        .position(|&m| hit(m))
        .map(|k| base + k)
}

/// The index of the last element of `s` for which `hit` holds (see
/// [`find_chunked`]).
#[inline(always)]
pub(crate) fn rfind_chunked<T: Copy, const N: usize>(
    s: &[T],
    hit: impl Fn(T) -> bool + Copy,
) -> Option<usize> {
    let mut chunks = s.rchunks_exact(N);
    let mut end = s.len();
    for c in &mut chunks {
        let start = end - N;
        if c.iter().fold(false, |a, &m| a | hit(m)) {
            return c.iter().rposition(|&m| hit(m)).map(|k| start + k);
        }
        end = start;
    }
    chunks.remainder().iter().rposition(|&m| hit(m))
}

/// Breadth-first flood from `seed` over pixels of `region` whose code passes
/// `member`, 4- or 8-connected; marks them `mark` (which must fail `member`)
/// and calls `on_push(pixel, old_code)` for each. Returns the pixel count;
/// the pixels are `queue[..count]`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn flood<const EIGHT: bool>(
    mask: &mut [u8],
    w: usize,
    region: BoundingBox,
    seed: usize,
    member: impl Fn(u8) -> bool,
    mark: u8,
    queue: &mut [u32],
    mut on_push: impl FnMut(usize, u8),
) -> usize {
    on_push(seed, mask[seed]);
    mask[seed] = mark;
    queue[0] = seed as u32;
    let (mut head, mut tail) = (0usize, 1usize);
    let (x0, x1) = (region.u_min as usize, region.u_max as usize);
    let (y0, y1) = (region.v_min as usize, region.v_max as usize);
    let rc = RowCol::new(w);
    while head < tail {
        let i = queue[head] as usize;
        head += 1;
        let (x, y) = rc.split(i);
        let (l, r, u, d) = (x > x0, x < x1, y > y0, y < y1);
        let mut visit = |j: usize| {
            let c = mask[j];
            if member(c) {
                on_push(j, c);
                mask[j] = mark;
                queue[tail] = j as u32;
                tail += 1;
            }
        };
        if l {
            visit(i - 1);
        }
        if r {
            visit(i + 1);
        }
        if u {
            visit(i - w);
        }
        if d {
            visit(i + w);
        }
        if EIGHT {
            if u && l {
                visit(i - w - 1);
            }
            if u && r {
                visit(i - w + 1);
            }
            if d && l {
                visit(i + w - 1);
            }
            if d && r {
                visit(i + w + 1);
            }
        }
    }
    tail
}

#[cfg(test)]
mod tests {
    use super::super::codes::{BG, CUT, OTHER};
    use super::*;
    use proptest::prelude::*;
    use std::vec::Vec;

    /// `n` pixels: `on` for about `density` % of them, else one of `others`,
    /// from the random `bits`.
    fn random_mask(n: usize, bits: &[u32], density: u32, on: u8, others: [u8; 4]) -> Vec<u8> {
        (0..n)
            .map(|i| {
                let b = bits[i % bits.len()].rotate_left((i / bits.len()) as u32);
                if b % 100 < density {
                    on
                } else {
                    others[(b >> 8) as usize % 4]
                }
            })
            .collect()
    }

    /// The `w x h` image's box inset by `(left, top, right, bottom)`, at
    /// least one pixel.
    fn inset(w: usize, h: usize, (l, t, r, b): (u32, u32, u32, u32)) -> BoundingBox {
        let (u_min, v_min) = (l.min(w as u32 - 1), t.min(h as u32 - 1));
        BoundingBox {
            u_min,
            v_min,
            u_max: (w as u32 - 1).saturating_sub(r).max(u_min),
            v_max: (h as u32 - 1).saturating_sub(b).max(v_min),
        }
    }

    proptest! {
        /// The scanline flood, 8- and 4-connected, labels the pixels the
        /// pixel-by-pixel flood does, also for several floods with one label
        /// (the outside of `fill_holes`, seeded from a region's border), and
        /// its runs cover exactly those pixels.
        #[test]
        fn span_fill_equals_the_pixel_flood(
            eight in any::<bool>(),
            w in 3usize..40,
            h in 3usize..30,
            density in 0u32..100,
            bits in proptest::collection::vec(any::<u32>(), 1200),
            region in (0u32..6, 0u32..6, 0u32..6, 0u32..6),
        ) {
            // Codes: kept about `density`% of pixels, else a mix of others.
            let mask = random_mask(w * h, &bits, density, KEEP, [BG, CUT, OTHER, CAND]);
            let r = inset(w, h, region);
            let not_kept = |c: u8| c != KEEP && c != OUTSIDE;
            let (mut a, mut b) = (mask.clone(), mask);
            let mut queue = std::vec![0u32; w * h];
            let (mut flooded, mut in_runs) = (0usize, 0usize);
            for y in r.v_min as usize..=r.v_max as usize {
                for x in r.u_min as usize..=r.u_max as usize {
                    let border = y == r.v_min as usize || y == r.v_max as usize
                        || x == r.u_min as usize || x == r.u_max as usize;
                    let i = y * w + x;
                    if border && not_kept(a[i]) {
                        flooded += if eight {
                            flood::<true>(&mut a, w, r, i, not_kept, OUTSIDE, &mut queue, |_, _| {})
                        } else {
                            flood::<false>(&mut a, w, r, i, not_kept, OUTSIDE, &mut queue, |_, _| {})
                        };
                    }
                    if border && not_kept(b[i]) {
                        let on_run = |_, l, r| in_runs += r - l + 1;
                        if eight {
                            span_fill::<true>(&mut b, w, r, i, not_kept, OUTSIDE, &mut queue, on_run);
                        } else {
                            span_fill::<false>(&mut b, w, r, i, not_kept, OUTSIDE, &mut queue, on_run);
                        }
                    }
                }
            }
            prop_assert_eq!(a, b);
            prop_assert_eq!(flooded, in_runs);
        }
    }

    proptest! {
        /// Choosing by union-find over runs gives the seed, component count
        /// and labels of flooding every component.
        #[test]
        fn run_labelling_chooses_as_flooding(
            w in 3usize..60,
            h in 3usize..40,
            density in 0u32..100,
            bits in proptest::collection::vec(any::<u32>(), 1500),
            region in (0u32..6, 0u32..6, 0u32..6, 0u32..6),
            min_area in 1u32..20,
            aim in (0f32..1.0, 0f32..1.0),
        ) {
            let mask = random_mask(w * h, &bits, density, CAND, [BG, CUT, BG, CUT]);
            let r = inset(w, h, region);
            let rule = Chooser {
                min_area,
                aim: (aim.0 * w as f32, aim.1 * h as f32),
                inv_sigma2: 1.0 / (0.2 * h as f32).powi(2),
            };
            let (mut a, mut b) = (mask.clone(), mask);
            // Room for a record per pixel: the runs are always labelled.
            let mut queue = std::vec![0u32; RUN * w * h];
            prop_assert!(label_runs(&a, w, r, &mut queue).is_some());
            let (kept, count) = choose(&mut a, w, h, r, &rule, &mut queue);
            let (seed, floods) = choose_by_flooding(&mut b, w, r, &rule, &mut queue);
            let flooded = seed.map(|s| keep(&mut b, w, h, s, &mut queue));
            prop_assert_eq!(count, floods);
            prop_assert_eq!(kept, flooded);
            prop_assert_eq!(a, b);
        }
    }

    #[test]
    fn too_many_runs_for_the_records_fall_back_to_flooding() {
        // Columns 0, 2, ..., 14 of a 16 x 16 frame: 128 runs, room for 32.
        let (w, h) = (16usize, 16usize);
        let mut mask: Vec<u8> = (0..w * h)
            .map(|i| if i % 2 == 0 { CAND } else { BG })
            .collect();
        let mut queue = std::vec![0u32; w * h];
        let all = BoundingBox {
            u_min: 0,
            v_min: 0,
            u_max: 15,
            v_max: 15,
        };
        assert_eq!(label_runs(&mask, w, all, &mut queue), None);
        let rule = Chooser {
            min_area: 1,
            aim: (7.5, 7.5),
            inv_sigma2: 0.01,
        };
        // Eight columns of 16 pixels; column 8 is nearest the aim (0.5 px).
        let column_8 = BoundingBox {
            u_min: 8,
            v_min: 0,
            u_max: 8,
            v_max: 15,
        };
        assert_eq!(
            choose(&mut mask, w, h, all, &rule, &mut queue),
            (Some(column_8), 8)
        );
        for (i, &m) in mask.iter().enumerate() {
            let want = match i % w {
                8 => KEEP,
                x if x % 2 == 0 => OTHER,
                _ => BG,
            };
            assert_eq!(m, want, "pixel {i}");
        }
    }

    #[test]
    fn find_and_rfind_equal_position_and_rposition() {
        let mut s = [0u8; 200];
        for len in [0usize, 1, 31, 32, 33, 64, 95, 200] {
            for at in [
                None,
                Some(0),
                Some(5),
                Some(31),
                Some(32),
                Some(63),
                Some(150),
                Some(199),
            ] {
                s.fill(0);
                for k in [Some(2usize), at, Some(len.saturating_sub(3))]
                    .into_iter()
                    .flatten()
                {
                    if k < len {
                        s[k] = 7;
                    }
                }
                let v = &s[..len];
                let hit = |m: u8| m == 7;
                assert_eq!(
                    find(v, hit),
                    v.iter().position(|&m| hit(m)),
                    "len {len} at {at:?}"
                );
                assert_eq!(
                    rfind(v, hit),
                    v.iter().rposition(|&m| hit(m)),
                    "len {len} at {at:?}"
                );
            }
        }
    }

    #[test]
    fn row_col_equals_division() {
        for w in [3usize, 7, 160, 320, 640, 641, 1280, 4095] {
            let rc = RowCol::new(w);
            for i in (0..2_000_000usize)
                .step_by(997)
                .chain([0, w - 1, w, w + 1, u32::MAX as usize])
            {
                assert_eq!(rc.split(i), (i % w, i / w), "i {i} w {w}");
            }
        }
    }
}
