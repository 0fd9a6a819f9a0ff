//! The connected-component steps before issue 13 (parity reference).

use crate::segment::BoundingBox;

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
use crate::segment::codes::{CAND, CUT, KEEP, OTHER, OUTSIDE, TMP};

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
}

/// Labels every 4-connected component of `CAND` pixels inside `region` as
/// `OTHER` and returns the seed pixel of the best-scoring eligible one, plus
/// the number of components.
pub(crate) fn choose(
    mask: &mut [u8],
    w: usize,
    region: BoundingBox,
    rule: &Chooser,
    queue: &mut [u32],
) -> (Option<usize>, u32) {
    choose_among(mask, w, region, CAND, OTHER, rule, queue, |_| true)
}

/// Labels every 4-connected component of `member` codes in `codes` inside
/// `region` as `other`, then relabels the best-scoring eligible one `chosen`;
/// returns its seed pixel (`None`, with every component `other`, if none is
/// eligible). A component's area and centroid count only its pixels `i`
/// with `counts(i)`.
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
    counts: impl Fn(usize) -> bool,
) -> Option<usize> {
    let (seed, _) = choose_among(codes, w, region, member, other, rule, queue, counts);
    let seed = seed?;
    flood::<false>(
        codes,
        w,
        region,
        seed,
        |c| c == other,
        chosen,
        queue,
        |_, _| {},
    );
    Some(seed)
}

/// [`choose`] with the member and label codes and the counted pixels as
/// parameters.
#[allow(clippy::too_many_arguments)]
fn choose_among(
    mask: &mut [u8],
    w: usize,
    region: BoundingBox,
    member: u8,
    label: u8,
    rule: &Chooser,
    queue: &mut [u32],
    counts: impl Fn(usize) -> bool,
) -> (Option<usize>, u32) {
    let mut best: Option<(usize, f32)> = None;
    let mut count = 0;
    let rc = RowCol::new(w);
    for y in region.v_min as usize..=region.v_max as usize {
        for x in region.u_min as usize..=region.u_max as usize {
            let seed = y * w + x;
            if mask[seed] != member {
                continue;
            }
            count += 1;
            let (mut su, mut sv, mut area) = (0u64, 0u64, 0u32);
            flood::<false>(
                mask,
                w,
                region,
                seed,
                |c| c == member,
                label,
                queue,
                |i, _| {
                    if counts(i) {
                        let (x, y) = rc.split(i);
                        su += x as u64;
                        sv += y as u64;
                        area += 1;
                    }
                },
            );
            if area < rule.min_area.max(1) {
                continue;
            }
            let s = rule.score(area, su, sv);
            if best.is_none_or(|(_, b)| s > b) {
                best = Some((seed, s));
            }
        }
    }
    (best.map(|(seed, _)| seed), count)
}

/// Marks the component of `seed` (`OTHER`) as `KEEP`. Returns its pixel
/// count `n` (the pixels are `queue[..n]`) and bounding box.
pub(crate) fn keep(
    mask: &mut [u8],
    w: usize,
    h: usize,
    seed: usize,
    queue: &mut [u32],
) -> (usize, BoundingBox) {
    let image = BoundingBox {
        u_min: 0,
        v_min: 0,
        u_max: w as u32 - 1,
        v_max: h as u32 - 1,
    };
    let n = flood::<false>(mask, w, image, seed, |c| c == OTHER, KEEP, queue, |_, _| {});
    (n, bounds(&queue[..n], w))
}

/// Lists the `KEEP` pixels inside `b` in `queue`; returns their count.
pub(crate) fn list_kept(mask: &[u8], w: usize, b: BoundingBox, queue: &mut [u32]) -> usize {
    let mut n = 0;
    for y in b.v_min as usize..=b.v_max as usize {
        let start = y * w + b.u_min as usize;
        let row = &mask[start..=y * w + b.u_max as usize];
        for (k, _) in row.iter().enumerate().filter(|&(_, &m)| m == KEEP) {
            queue[n] = (start + k) as u32;
            n += 1;
        }
    }
    n
}

/// Grows the `KEEP` pixels listed in `queue[..n]` (bounding box `kept`) by
/// up to `steps` 4-connected pixels into `CUT` pixels. Returns the new
/// bounding box.
pub(crate) fn regrow(
    mask: &mut [u8],
    w: usize,
    h: usize,
    n: usize,
    kept: BoundingBox,
    steps: u8,
    queue: &mut [u32],
) -> BoundingBox {
    let (mut start, mut end) = (0, n);
    let rc = RowCol::new(w);
    for _ in 0..steps {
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
        if next == end {
            break;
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
                flood::<true>(mask, w, r, i, not_kept, OUTSIDE, queue, |_, _| {});
            }
        }
    }
    let mut filled = 0;
    let hole = |c: u8| c != KEEP && c != OUTSIDE && c != TMP;
    for y in y0..=y1 {
        for x in x0..=x1 {
            let seed = y * w + x;
            if !hole(mask[seed]) {
                continue;
            }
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
