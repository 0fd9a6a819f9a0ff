//! The segmentation exactly as it was before issue 13's speed work, kept as
//! the parity reference: the tests (and, with the `segment-reference`
//! feature, the simulator's tests) check that [`super::segment`] gives the
//! same masks and statistics bit for bit. Not for production use.

mod canny;
mod components;
mod opening;

use super::canny::{CannyThresholds, DepthRange};
use super::check_len;
use super::codes::{CAND, CUT, EDGE, KEEP};
use super::colour::ColourGate;
use super::{BoundingBox, MASK_ON, RgbdFrame, Scratch, SegmentError, SegmentParams, SegmentStats};

/// The old [`super::segment`]: segments the pepper of `frame` into `mask` (`width * height` bytes,
/// [`MASK_ON`] or 0).
///
/// Errors (frame or mask sizes, too small scratch, bad parameters or depth
/// scale) are reported before anything is written. Finding no pepper is not
/// an error: the mask is all 0 and `stats.bbox` is `None`.
pub fn segment(
    frame: &RgbdFrame<'_>,
    params: &SegmentParams,
    scratch: &mut Scratch<'_>,
    mask: &mut [u8],
) -> Result<SegmentStats, SegmentError> {
    let n = frame.validate()?;
    check_len("mask", mask.len(), n, true)?;
    scratch.check(n)?;
    let t = params.resolve(frame.depth_scale)?;
    let (w, h) = (frame.width as usize, frame.height as usize);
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
    let roi = cand_box.grow(r, frame.width, frame.height);
    let thresholds = CannyThresholds {
        low: t.canny_low,
        high: t.canny_high,
    };
    stats.edge_count = canny::canny_depth(
        frame.depth,
        frame.width,
        frame.height,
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
    let short = frame.width.min(frame.height) as f32;
    let sigma = params.center_sigma_frac * short;
    let rule = components::Chooser {
        min_area: params.min_component_px.max(1),
        aim: (params.aim_u * (w - 1) as f32, params.aim_v * (h - 1) as f32),
        inv_sigma2: 1.0 / (sigma * sigma),
    };
    let (seed, count) = components::choose(mask, w, cand_box, &rule, scratch.queue);
    stats.component_count = count;
    let Some(seed) = seed else {
        mask.fill(0);
        return Ok(stats);
    };
    let (mut n_kept, mut kept) = components::keep(mask, w, h, seed, scratch.queue);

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
            (kept, n_kept) = b;
        } else {
            // The opening used the queue: list the component again.
            n_kept = components::list_kept(mask, w, kept, scratch.queue);
        }
    }
    // 6. Regrow into the cut band and close.
    let kept = components::regrow(mask, w, h, n_kept, kept, params.regrow_px, scratch.queue);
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

/// Writes `CAND` / 0 for every pixel; returns the candidates' bounding box.
fn threshold(
    frame: &RgbdFrame<'_>,
    range: DepthRange,
    gate: &ColourGate,
    mask: &mut [u8],
    stats: &mut SegmentStats,
) -> Option<BoundingBox> {
    let w = frame.width as usize;
    let (mut bb, mut count) = (None::<BoundingBox>, 0u32);
    let rows = frame
        .rgb
        .chunks_exact(3 * w)
        .zip(frame.depth.chunks_exact(w))
        .zip(mask.chunks_exact_mut(w));
    for (v, ((rgb, depth), out)) in rows.enumerate() {
        let (mut lo, mut hi) = (usize::MAX, 0usize);
        for (u, ((px, &d), m)) in rgb
            .chunks_exact(3)
            .zip(depth)
            .zip(out.iter_mut())
            .enumerate()
        {
            let on = range.contains(d) && gate.passes(px[0], px[1], px[2]);
            *m = u8::from(on) * CAND;
            if on {
                lo = lo.min(u);
                hi = u;
                count += 1;
            }
        }
        if lo <= hi {
            bb = Some(BoundingBox::with_row(bb, v as u32, lo as u32, hi as u32));
        }
    }
    stats.candidate_count = count;
    bb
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

/// Pixel count, depth count and centroid of the final mask inside `kept`.
fn summarise(
    frame: &RgbdFrame<'_>,
    range: DepthRange,
    mask: &[u8],
    kept: BoundingBox,
    stats: &mut SegmentStats,
) {
    let w = frame.width as usize;
    let (mut count, mut with_depth, mut su, mut sv) = (0u32, 0u32, 0u64, 0u64);
    for v in kept.v_min as usize..=kept.v_max as usize {
        for u in kept.u_min as usize..=kept.u_max as usize {
            let i = v * w + u;
            if mask[i] == MASK_ON {
                count += 1;
                with_depth += u32::from(range.contains(frame.depth[i]));
                su += u as u64;
                sv += v as u64;
            }
        }
    }
    stats.pixel_count = count;
    stats.depth_pixel_count = with_depth;
    stats.bbox = Some(kept);
    stats.centroid = (su as f32 / count as f32, sv as f32 / count as f32);
}
