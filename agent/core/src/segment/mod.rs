//! Pepper segmentation of one RGB-D frame (paper section 2.2.1).
//!
//! "The sweet peppers were segmented from the background and plant using a
//! combination of empirically chosen depth and color thresholds [...] followed
//! by Canny edge detection on the depth image to separate the leaves from the
//! peppers." [`segment`] does this in seven steps, without allocating:
//!
//! 1. **Thresholds**: a pixel is a candidate when its depth lies in
//!    `depth_min_m..=depth_max_m` (so no-data pixels and the far background
//!    drop out) and its colour passes the HSV saturation / value / hue limits.
//!    The candidates' bounding box is the region of interest of what follows.
//! 2. **Depth Canny** ([`canny::canny_depth`]) inside that box (grown by the
//!    dilation radius), on valid depths only: holes and background are
//!    transparent to the gradient, so they never make edges.
//! 3. **Cut**: candidates within `edge_dilation_px` (Chebyshev) of an edge are
//!    removed, separating a leaf in front of the pepper from it.
//! 4. **Choose**: among the 4-connected components left, the pepper is the one
//!    maximising `area / (1 + (d / sigma)^2)`, with `d` the distance from its
//!    centroid to the aim point (the image centre by default: the camera is
//!    aimed at the pepper) and `sigma = center_sigma_frac * min(width,
//!    height)`; components under `min_component_px` are ignored.
//! 5. **Open** (when `open_radius_px > 0`): seen from above,
//!    the peduncle and stem touch the pepper with no depth step, so the chosen
//!    component may run up the stem into the leaves. Its *surface* (valid
//!    depth, not cut by an edge, any colour) is eroded by a disc: the thin
//!    stem and peduncle vanish, wide parts leave core blobs; the blob the
//!    same centre-weighted rule prefers is dilated back within the component
//!    and the rest dropped.
//! 6. **Regrow** the pepper by `regrow_px` pixels into the cut band (never
//!    through an edge pixel), restoring the border the dilation took, and
//!    **close** it (when `close_radius_px > 0`): pixels that failed the
//!    thresholds in narrow bites of its outline (depth lost along the
//!    silhouette) are added.
//! 7. **Fill** the pepper's enclosed holes up to `max_hole_px` pixels, unless
//!    they hold pixels of another component (a leaf tip in front).
//!
//! The mask is `MASK_ON` (255) on pepper pixels and 0 elsewhere. Filled holes
//! may have no depth; whoever projects the mask to a point cloud skips raw
//! depth 0 (see [`SegmentStats::depth_pixel_count`]).

pub mod canny;
mod colour;
mod components;
mod error;
mod frame;
mod opening;
mod params;
mod scratch;
mod target;

/// A naive specification of [`segment`], the oracle of the tests (feature
/// `segment-spec` for other crates' tests).
#[cfg(any(test, feature = "segment-spec"))]
pub mod spec;

#[cfg(test)]
mod test_scene;
#[cfg(test)]
mod tests;

use crate::camera::RgbdView;
pub use colour::rgb_to_hsv8;
pub use error::SegmentError;
pub use frame::{BoundingBox, pixel_count, validate};
pub use params::{MAX_OPEN_RADIUS_PX, MAX_RADIUS_PX, SegmentParams};
pub use scratch::Scratch;

use canny::{CannyThresholds, DepthRange};
use codes::{CAND, CUT, EDGE, KEEP};
use colour::ColourGate;

/// Mask value of a pepper pixel.
pub const MASK_ON: u8 = 255;

/// Pixel codes in the mask buffer while [`segment`] runs.
mod codes {
    /// Failed the thresholds.
    pub const BG: u8 = 0;
    /// Passed the thresholds, not yet labelled.
    pub const CAND: u8 = 1;
    /// Candidate removed by the dilated edges (may be regrown).
    pub const CUT: u8 = 2;
    /// Candidate on an edge (a barrier to regrowth).
    pub const EDGE: u8 = 3;
    /// Labelled, in a component that is not the pepper.
    pub const OTHER: u8 = 4;
    /// The pepper.
    pub const KEEP: u8 = 5;
    /// Hole filling: connected to the outside, or a hole left open.
    pub const OUTSIDE: u8 = 6;
    /// Hole filling: being flooded.
    pub const TMP: u8 = 7;
    const _: () = assert!(BG == 0);
}

/// What [`segment`] found.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SegmentStats {
    /// Pepper pixels in the mask.
    pub pixel_count: u32,
    /// Pepper pixels whose depth is inside the depth range (the ones that
    /// project to 3D points).
    pub depth_pixel_count: u32,
    /// Bounding box of the pepper pixels; `None` when no pepper was found.
    pub bbox: Option<BoundingBox>,
    /// Centroid `(u, v)` of the pepper pixels, pixels; `(0, 0)` when empty.
    pub centroid: (f32, f32),
    /// Pixels that passed the depth and colour thresholds.
    pub candidate_count: u32,
    /// Depth-edge pixels found by Canny.
    pub edge_count: u32,
    /// Connected components among the cut candidates.
    pub component_count: u32,
    /// Pixels added by closing the outline and filling holes.
    pub filled_count: u32,
}

/// Segments the pepper of `frame` into `mask` (`width * height` bytes,
/// [`MASK_ON`] or 0).
///
/// Errors (frame or mask sizes, too small scratch, bad parameters or depth
/// scale) are reported before anything is written. Finding no pepper is not
/// an error: the mask is all 0 and `stats.bbox` is `None`.
pub fn segment(
    frame: &RgbdView<'_>,
    params: &SegmentParams,
    scratch: &mut Scratch<'_>,
    mask: &mut [u8],
) -> Result<SegmentStats, SegmentError> {
    segment_target(frame, params, None, scratch, mask)
}

/// [`segment`] for the pepper the controller named: `target` is its centre
/// in the robot base frame (metres, a few centimetres off, as a detector
/// gives it), and step 4 chooses and assembles the pepper around it in 3D
/// (the private `target` module) instead of by the centre weighting. `None`, or a
/// target that does not project into the view, is [`segment`] itself.
pub fn segment_target(
    frame: &RgbdView<'_>,
    params: &SegmentParams,
    target: Option<[f32; 3]>,
    scratch: &mut Scratch<'_>,
    mask: &mut [u8],
) -> Result<SegmentStats, SegmentError> {
    let n = validate(frame)?;
    check_len("mask", mask.len(), n, true)?;
    scratch.check(n)?;
    let t = params.resolve(frame.depth_scale())?;
    let (w, h) = (frame.width() as usize, frame.height() as usize);
    let range = DepthRange {
        min: t.depth_min,
        max: t.depth_max,
    };
    let mut stats = SegmentStats::default();

    // 1. Thresholds.
    let Some(cand_box) = threshold(frame, range, &ColourGate::new(params), mask, &mut stats) else {
        return Ok(stats);
    };

    // 2. Depth Canny around the candidates.
    let r = u32::from(params.edge_dilation_px);
    let roi = cand_box.grow(r, frame.width(), frame.height());
    let thresholds = CannyThresholds {
        low: t.canny_low,
        high: t.canny_high,
    };
    stats.edge_count = canny::canny_depth(
        frame.depth,
        frame.width(),
        frame.height(),
        roi,
        range,
        thresholds,
        scratch.grad,
        scratch.edges,
        scratch.queue,
    )?;

    // 3. Cut the dilated edges out of the candidates.
    let edge_list = &scratch.queue[..stats.edge_count as usize];
    cut_edges(mask, edge_list, w, h, params.edge_dilation_px as usize);

    // 4. Choose the pepper and regrow it.
    let short = frame.width().min(frame.height()) as f32;
    let sigma = params.center_sigma_frac * short;
    let mut rule = components::Chooser {
        min_area: params.min_component_px.max(1),
        aim: (params.aim_u * (w - 1) as f32, params.aim_v * (h - 1) as f32),
        inv_sigma2: 1.0 / (sigma * sigma),
    };
    let named = target.and_then(|c| target::Projected::new(frame, c));
    let chosen = match &named {
        Some(p) => {
            // The opening's core blobs are weighed around the target too.
            rule.aim = (p.u, p.v);
            target::choose(frame, range, mask, cand_box, p, &rule, scratch.queue)
        }
        None => {
            let (kept, count) = components::choose(mask, w, h, cand_box, &rule, scratch.queue);
            (kept, count, None)
        }
    };
    let (kept, count, pieces) = chosen;
    stats.component_count = count;
    let Some(mut kept) = kept else {
        mask.fill(0);
        return Ok(stats);
    };

    // 5. Open: cut thin parts (stem, peduncle) off the pepper.
    if params.open_radius_px > 0 {
        let core_rule = components::Chooser {
            min_area: 1,
            ..rule
        };
        if let Some(b) = opening::open_component(
            mask,
            frame.depth,
            range,
            w,
            h,
            kept,
            params.open_radius_px,
            params.close_radius_px,
            &core_rule,
            scratch.grad,
            scratch.edges,
            scratch.queue,
        ) {
            kept = b;
        }
    }
    // 5b. With a target: the pieces a leaf cut off the pepper rejoin it.
    if let Some(pieces) = &pieces {
        kept = target::join_pieces(frame, mask, kept, pieces, scratch.queue);
    }
    // 6. Regrow into the cut band and close.
    let kept = components::regrow(mask, w, h, kept, params.regrow_px, scratch.queue);
    if params.close_radius_px > 0 {
        stats.filled_count += opening::close_kept(
            mask,
            w,
            h,
            kept,
            params.close_radius_px,
            scratch.grad,
            scratch.edges,
        );
    }

    // 7. Fill holes.
    if params.max_hole_px > 0 {
        stats.filled_count +=
            components::fill_holes(mask, w, h, kept, params.max_hole_px, scratch.queue);
    }

    for m in mask.iter_mut() {
        *m = if *m == KEEP { MASK_ON } else { 0 };
    }
    summarise(frame, range, mask, kept, &mut stats);
    Ok(stats)
}

/// Pixels per depth pre-test of [`threshold`].
const DEPTH_CHUNK: usize = 16;

/// Writes `CAND` / 0 for every pixel; returns the candidates' bounding box.
fn threshold(
    frame: &RgbdView<'_>,
    range: DepthRange,
    gate: &ColourGate,
    mask: &mut [u8],
    stats: &mut SegmentStats,
) -> Option<BoundingBox> {
    let w = frame.width() as usize;
    let (mut bb, mut count) = (None::<BoundingBox>, 0u32);
    let table = gate.diff_table();
    let rows = frame
        .rgb
        .chunks_exact(3 * w)
        .zip(frame.depth.chunks_exact(w))
        .zip(mask.chunks_exact_mut(w));
    for (v, ((rgb, depth), out)) in rows.enumerate() {
        // Most of a frame is beyond the depth range (background) or has no
        // depth: chunks whose depths all fail skip the colour test, which
        // would decide nothing there. Full chunks are fixed-size arrays, so
        // the compiler unrolls them.
        let (rgb, _) = rgb.as_chunks::<3>();
        let (rgb_c, rgb_r) = rgb.as_chunks::<DEPTH_CHUNK>();
        let (depth_c, depth_r) = depth.as_chunks::<DEPTH_CHUNK>();
        let (out_c, out_r) = out.as_chunks_mut::<DEPTH_CHUNK>();
        // The columns of the chunks that were tested (any depth in range).
        let (mut first, mut last) = (usize::MAX, 0);
        for (k, ((p, d), o)) in rgb_c.iter().zip(depth_c).zip(out_c.iter_mut()).enumerate() {
            if gate_chunk(p, d, o, range, gate, table.as_ref()) {
                first = first.min(k * DEPTH_CHUNK);
                last = k * DEPTH_CHUNK + DEPTH_CHUNK - 1;
            }
        }
        if !out_r.is_empty() {
            // The last, partial chunk, padded (the padding's result unused).
            let n = out_r.len();
            let (mut p, mut d, mut o) = (
                [[0u8; 3]; DEPTH_CHUNK],
                [0u16; DEPTH_CHUNK],
                [0u8; DEPTH_CHUNK],
            );
            p[..n].copy_from_slice(rgb_r);
            d[..n].copy_from_slice(depth_r);
            if gate_chunk(&p, &d, &mut o, range, gate, table.as_ref()) {
                first = first.min(w - n);
                last = w - 1;
            }
            out_r.copy_from_slice(&o[..n]);
        }
        if first > last {
            continue;
        }
        let Some(lo) = components::find(&out[first..=last], |m| m != 0) else {
            continue;
        };
        let lo = first + lo;
        let hi = first + components::rfind(&out[first..=last], |m| m != 0).unwrap_or(0);
        count += out[lo..=hi].iter().map(|&m| u32::from(m != 0)).sum::<u32>();
        bb = Some(BoundingBox::with_row(bb, v as u32, lo as u32, hi as u32));
    }
    stats.candidate_count = count;
    bb
}

/// The thresholds of [`threshold`] on one chunk of pixels: `CAND` or 0 into
/// `out`, all 0 without a test of colour when no depth is in range (then
/// returns false). Fixed sizes, so the compiler unrolls every loop.
#[inline(always)]
fn gate_chunk(
    rgb: &[[u8; 3]; DEPTH_CHUNK],
    depth: &[u16; DEPTH_CHUNK],
    out: &mut [u8; DEPTH_CHUNK],
    range: DepthRange,
    gate: &ColourGate,
    table: Option<&[u16; 256]>,
) -> bool {
    let (lo_d, span) = (range.min, range.max.wrapping_sub(range.min));
    let any = depth
        .iter()
        .fold(false, |a, &d| a | (d.wrapping_sub(lo_d) <= span));
    if !any {
        *out = [0; DEPTH_CHUNK];
        return false;
    }
    if let Some(t) = table {
        // Every hue passes: branch-free, value and saturation by table.
        for ((&[r, g, b], &d), m) in rgb.iter().zip(depth).zip(out.iter_mut()) {
            let v = r.max(g).max(b);
            let dv = v - r.min(g).min(b);
            let on = (d.wrapping_sub(lo_d) <= span) & (u16::from(dv) >= t[usize::from(v)]);
            *m = u8::from(on) * CAND;
        }
    } else {
        let px = rgb.iter().zip(depth).zip(out.iter_mut());
        for ((&[r, g, b], &d), m) in px {
            let on = range.contains(d) && gate.passes(r, g, b);
            *m = u8::from(on) * CAND;
        }
    }
    true
}

/// Marks candidates on an edge (`edge_list`) `EDGE` and candidates within
/// `r` of one `CUT`.
fn cut_edges(mask: &mut [u8], edge_list: &[u32], w: usize, h: usize, r: usize) {
    for &i in edge_list {
        let i = i as usize;
        let (x, y) = (i % w, i / w);
        for yy in y.saturating_sub(r)..=(y + r).min(h - 1) {
            let row = &mut mask[yy * w + x.saturating_sub(r)..=yy * w + (x + r).min(w - 1)];
            for m in row {
                if *m == CAND {
                    *m = CUT;
                }
            }
        }
        if mask[i] != 0 {
            mask[i] = EDGE;
        }
    }
}

/// Pixels per block of [`summarise`]'s column sums (a block's sum of
/// in-block columns, under `SUM_BLOCK^2 / 2`, fits in 32 bits).
const SUM_BLOCK: usize = 256;

/// Pixel count, depth count and centroid of the final mask inside `kept`.
fn summarise(
    frame: &RgbdView<'_>,
    range: DepthRange,
    mask: &[u8],
    kept: BoundingBox,
    stats: &mut SegmentStats,
) {
    let w = frame.width() as usize;
    let (mut count, mut with_depth, mut su, mut sv) = (0u32, 0u32, 0u64, 0u64);
    let (lo, span) = (range.min, range.max.wrapping_sub(range.min));
    let (u0, u1) = (kept.u_min as usize, kept.u_max as usize);
    for v in kept.v_min as usize..=kept.v_max as usize {
        // Branch-free per row; column sums relative to the box.
        let (m, d) = (
            &mask[v * w + u0..=v * w + u1],
            &frame.depth[v * w + u0..=v * w + u1],
        );
        let (mut n, mut nd, mut s) = (0u32, 0u32, 0u64);
        // Column sums in 32-bit lanes within blocks, relative to the block.
        for (b, (m, d)) in m.chunks(SUM_BLOCK).zip(d.chunks(SUM_BLOCK)).enumerate() {
            let (mut bn, mut bs) = (0u32, 0u32);
            for (k, (&m, &d)) in m.iter().zip(d).enumerate() {
                let on = u32::from(m == MASK_ON);
                bn += on;
                nd += on & u32::from(d.wrapping_sub(lo) <= span);
                bs += on * k as u32;
            }
            n += bn;
            s += u64::from(bs) + (b * SUM_BLOCK) as u64 * u64::from(bn);
        }
        count += n;
        with_depth += nd;
        su += s + u0 as u64 * u64::from(n);
        sv += v as u64 * u64::from(n);
    }
    stats.pixel_count = count;
    stats.depth_pixel_count = with_depth;
    stats.bbox = Some(kept);
    stats.centroid = (su as f32 / count as f32, sv as f32 / count as f32);
}

/// Checks a buffer length: equal to `expected` when `exact`, else at least it.
pub(crate) fn check_len(
    buffer: &'static str,
    actual: usize,
    expected: usize,
    exact: bool,
) -> Result<(), SegmentError> {
    let ok = if exact {
        actual == expected
    } else {
        actual >= expected
    };
    if ok {
        Ok(())
    } else {
        Err(SegmentError::BufferSize {
            buffer,
            expected,
            actual,
        })
    }
}
