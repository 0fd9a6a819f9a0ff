//! A naive specification of [`super::segment`]: the plainest code that states
//! each step of the [module docs](super), one function per rule, with no
//! regard for speed (it allocates freely and visits every pixel of the image
//! for every rule). The fast code must equal it bit for bit, masks and every
//! [`SegmentStats`] field: the tests in `segment/tests.rs` (rendered scenes,
//! random frames) and, with the feature `segment-spec`, the simulator's
//! (`boards/sim/tests/segment_spec.rs`, rendered shots). Not for production.
//!
//! It shares with the fast code only what defines the inputs: frame and
//! parameter validation ([`super::validate`], the conversion of
//! [`SegmentParams`] to raw depth units), OpenCV's 8-bit HSV
//! ([`rgb_to_hsv8`], held to OpenCV's own table in [`crate::hue`]) and the
//! result types. Nothing here is structured like the fast code: no runs, no
//! chunks, no union-find, no distance transforms, no scratch buffers.

mod canny;
mod morphology;
mod regions;

use alloc::vec;
use alloc::vec::Vec;

use super::rgb_to_hsv8;
use super::{BoundingBox, MASK_ON, SegmentError, SegmentParams, SegmentStats};
use crate::camera::RgbdView;
use regions::{Aim, Connectivity, best, components};

/// A `w x h` image of `T`, indexed by `(x, y)` (column, row).
#[derive(Debug, Clone)]
struct Image<T> {
    w: usize,
    h: usize,
    px: Vec<T>,
}

impl<T: Copy> Image<T> {
    /// The image whose pixel `(x, y)` is `f(x, y)`.
    fn from_fn(w: usize, h: usize, mut f: impl FnMut(usize, usize) -> T) -> Self {
        let mut px = Vec::with_capacity(w * h);
        for y in 0..h {
            for x in 0..w {
                px.push(f(x, y));
            }
        }
        Self { w, h, px }
    }

    fn get(&self, x: usize, y: usize) -> T {
        self.px[y * self.w + x]
    }

    fn set(&mut self, x: usize, y: usize, v: T) {
        self.px[y * self.w + x] = v;
    }

    /// The pixel at `(x, y)`, `None` off the image.
    fn at(&self, x: isize, y: isize) -> Option<T> {
        let inside = x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h;
        inside.then(|| self.get(x as usize, y as usize))
    }

    /// Every `(x, y)`, in raster order.
    fn coords(&self) -> impl Iterator<Item = (usize, usize)> + use<T> {
        let (w, h) = (self.w, self.h);
        (0..h).flat_map(move |y| (0..w).map(move |x| (x, y)))
    }

    /// How many pixels satisfy `f`.
    fn count(&self, f: impl Fn(T) -> bool) -> u32 {
        self.px.iter().filter(|&&p| f(p)).count() as u32
    }

    /// The smallest box holding every pixel that satisfies `f`.
    fn bounding_box(&self, f: impl Fn(T) -> bool) -> Option<BoundingBox> {
        let mut b: Option<BoundingBox> = None;
        for (x, y) in self.coords() {
            if f(self.get(x, y)) {
                let (x, y) = (x as u32, y as u32);
                b = Some(match b {
                    None => BoundingBox {
                        u_min: x,
                        v_min: y,
                        u_max: x,
                        v_max: y,
                    },
                    Some(b) => BoundingBox {
                        u_min: b.u_min.min(x),
                        v_min: b.v_min.min(y),
                        u_max: b.u_max.max(x),
                        v_max: b.v_max.max(y),
                    },
                });
            }
        }
        b
    }
}

/// What a pixel is, as the steps relabel it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Px {
    /// Failed the depth or colour thresholds.
    Failed,
    /// Passed them, not yet part of a component.
    Candidate,
    /// A candidate within the dilation radius of a depth edge (may be
    /// regrown into).
    CutBand,
    /// A candidate on a depth edge (never regrown into).
    OnEdge,
    /// Of a component that is not the pepper, or cut off it by the opening.
    Elsewhere,
    /// The pepper.
    Pepper,
}

/// Segments `frame` as the module docs of [`super`] state it; returns the
/// mask ([`MASK_ON`] or 0 per pixel) and the statistics [`super::segment`]
/// must report. Errors are those of the frame and parameter checks.
pub fn segment(
    frame: &RgbdView<'_>,
    params: &SegmentParams,
) -> Result<(Vec<u8>, SegmentStats), SegmentError> {
    super::validate(frame)?;
    let t = params.resolve(frame.depth_scale())?;
    let (w, h) = (frame.width() as usize, frame.height() as usize);
    let valid = |d: u16| t.depth_min <= d && d <= t.depth_max;
    let depth = Image::from_fn(w, h, |x, y| frame.depth[y * w + x]);
    let rgb = |x: usize, y: usize| {
        let i = 3 * (y * w + x);
        [frame.rgb[i], frame.rgb[i + 1], frame.rgb[i + 2]]
    };
    let mut stats = SegmentStats::default();
    let nothing = vec![0u8; w * h];

    // 1. Thresholds.
    let candidate = Image::from_fn(w, h, |x, y| {
        valid(depth.get(x, y)) && colour_passes(params, rgb(x, y))
    });
    stats.candidate_count = candidate.count(|c| c);
    let Some(cand_box) = candidate.bounding_box(|c| c) else {
        return Ok((nothing, stats));
    };

    // 2. Depth Canny in the candidates' box grown by the dilation radius.
    let r = usize::from(params.edge_dilation_px);
    let roi = grow(cand_box, r, w, h);
    let edges = canny::depth_edges(&depth, &valid, roi, t.canny_low, t.canny_high);
    stats.edge_count = edges.count(|e| e);

    // 3. Cut the dilated edges out of the candidates.
    let mut px = cut(&candidate, &edges, r);

    // 4. Choose the pepper among the 4-connected components.
    let short = frame.width().min(frame.height()) as f32;
    let sigma = params.center_sigma_frac * short;
    let aim = Aim {
        at: (params.aim_u * (w - 1) as f32, params.aim_v * (h - 1) as f32),
        inv_sigma2: 1.0 / (sigma * sigma),
    };
    let parts = components(
        w,
        h,
        |x, y| px.get(x, y) == Px::Candidate,
        Connectivity::Four,
    );
    stats.component_count = parts.len() as u32;
    let chosen = best(
        parts.iter().map(|p| regions::area_and_sums(p)),
        params.min_component_px,
        &aim,
    );
    for (k, part) in parts.iter().enumerate() {
        let label = if Some(k) == chosen {
            Px::Pepper
        } else {
            Px::Elsewhere
        };
        for &(x, y) in part {
            px.set(x, y, label);
        }
    }
    if chosen.is_none() {
        return Ok((nothing, stats));
    }

    // 5. Open: cut the thin parts off the pepper.
    if params.open_radius_px > 0 {
        morphology::open(
            &mut px,
            &depth,
            &valid,
            params.open_radius_px,
            params.close_radius_px,
            &aim,
        );
    }

    // 6. Regrow into the cut band, then close.
    regions::regrow(&mut px, params.regrow_px);
    if params.close_radius_px > 0 {
        stats.filled_count += morphology::close(&mut px, params.close_radius_px);
    }

    // 7. Fill holes.
    if params.max_hole_px > 0 {
        stats.filled_count += regions::fill_holes(&mut px, params.max_hole_px);
    }

    summarise(&px, &depth, &valid, &mut stats);
    let mask = px
        .px
        .iter()
        .map(|&p| if p == Px::Pepper { MASK_ON } else { 0 })
        .collect();
    Ok((mask, stats))
}

/// Step 1's colour test: OpenCV's 8-bit HSV value at least `min_value`,
/// saturation at least `min_saturation`, and hue in `hue_min..=hue_max`, or,
/// when `hue_min > hue_max`, in the band wrapping through red (`hue >=
/// hue_min` or `hue <= hue_max`) ([`SegmentParams`] field docs).
fn colour_passes(p: &SegmentParams, [r, g, b]: [u8; 3]) -> bool {
    let (hue, sat, val) = rgb_to_hsv8(r, g, b);
    let hue_ok = if p.hue_min <= p.hue_max {
        p.hue_min <= hue && hue <= p.hue_max
    } else {
        hue >= p.hue_min || hue <= p.hue_max
    };
    val >= p.min_value && sat >= p.min_saturation && hue_ok
}

/// `b` grown by `r` pixels on every side, clipped to the `w x h` image.
fn grow(b: BoundingBox, r: usize, w: usize, h: usize) -> BoundingBox {
    let r = r as u32;
    BoundingBox {
        u_min: b.u_min.saturating_sub(r),
        v_min: b.v_min.saturating_sub(r),
        u_max: (b.u_max + r).min(w as u32 - 1),
        v_max: (b.v_max + r).min(h as u32 - 1),
    }
}

/// Whether `(x, y)` lies in `b`.
fn contains(b: &BoundingBox, x: usize, y: usize) -> bool {
    let (x, y) = (x as u32, y as u32);
    b.u_min <= x && x <= b.u_max && b.v_min <= y && y <= b.v_max
}

/// Step 3: a candidate that is itself an edge pixel is [`Px::OnEdge`]; one
/// within Chebyshev distance `r` of an edge pixel (which need not be a
/// candidate) is [`Px::CutBand`]; the other candidates stay candidates.
fn cut(candidate: &Image<bool>, edges: &Image<bool>, r: usize) -> Image<Px> {
    let r = r as isize;
    let near_edge = |x: usize, y: usize| {
        let (x, y) = (x as isize, y as isize);
        (-r..=r).any(|dy| (-r..=r).any(|dx| edges.at(x + dx, y + dy) == Some(true)))
    };
    Image::from_fn(candidate.w, candidate.h, |x, y| {
        if !candidate.get(x, y) {
            Px::Failed
        } else if edges.get(x, y) {
            Px::OnEdge
        } else if near_edge(x, y) {
            Px::CutBand
        } else {
            Px::Candidate
        }
    })
}

/// The statistics of the final pepper ([`SegmentStats`] field docs): its
/// pixels, those with a depth in range, their bounding box and centroid (the
/// mean of the columns and of the rows, summed as integers, divided in
/// `f32`).
fn summarise(
    px: &Image<Px>,
    depth: &Image<u16>,
    valid: &impl Fn(u16) -> bool,
    stats: &mut SegmentStats,
) {
    let (mut n, mut with_depth, mut su, mut sv) = (0u32, 0u32, 0u64, 0u64);
    for (x, y) in px.coords() {
        if px.get(x, y) == Px::Pepper {
            n += 1;
            with_depth += u32::from(valid(depth.get(x, y)));
            su += x as u64;
            sv += y as u64;
        }
    }
    stats.pixel_count = n;
    stats.depth_pixel_count = with_depth;
    stats.bbox = px.bounding_box(|p| p == Px::Pepper);
    stats.centroid = (su as f32 / n as f32, sv as f32 / n as f32);
}
