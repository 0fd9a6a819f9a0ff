//! Step 4 of [`segment_target`](super::segment_target): the pepper the
//! controller named, chosen and assembled in 3D.
//!
//! The controller names the pepper by its centre in the base frame, a few
//! centimetres off (a detector's estimate). In a cluster the pepper nearest
//! the optical axis may be a neighbour, a leaf in front may cut the named one
//! into pieces, and a leaf or a neighbour may be the largest thing in view; so
//! with a target, the components the depth edges left are weighed in 3D
//! rather than by area around the image centre:
//!
//! 1. **Project** the target into the view with its pose and intrinsics
//!    ([`Projected`]). Only components inside a window around it, of radius
//!    [`WINDOW_M`] at the target's depth, are considered (the components are
//!    those of the cut mask within the window).
//! 2. **Weigh** each component by its points (camera frame, pinhole
//!    back-projection, relative to the target), from running sums so that
//!    no point is stored: `area^`[`AREA_EXPONENT`] times a Gaussian of its
//!    mean point's offset from where the target's visible surface is
//!    expected ([`SURFACE_DEPTH_M`] in front of the centre), with spreads
//!    [`LATERAL_SPREAD_M`] across the view and [`DEPTH_SPREAD_M`] in depth.
//!    A leaf hanging in front of the pepper lies centimetres nearer, a
//!    neighbour a pepper's width across, the canopy behind farther.
//! 3. **Shape**: each component's sphere, the algebraic least-squares fit
//!    of Kåsa, `|q|^2 = 2 c . q + k`, from fifteen running sums. It is
//!    pepper-like (a closed, convex-ish surface) when its radius is within
//!    [`PEPPER_RADIUS_M`], its points' RMS distance to it under
//!    [`PEPPER_RMS_M`] and its centre behind them; a component that is not
//!    (a flat sheet, a stem, a fragment) weighs [`NOT_PEPPER_FACTOR`]. The
//!    best weighed component of at least `min_component_px` pixels is the
//!    pepper.
//! 4. **Join** (after the opening, [`join_pieces`]): every other component
//!    near the target whose points lie on a pepper-like chosen sphere's
//!    shell (RMS distance under [`JOIN_RMS_M`], or 1.5 times the chosen
//!    piece's own) is part of the same pepper, cut off by a leaf or a stem
//!    in front of it; a neighbour's points lie on another sphere and a
//!    leaf's in front of the shell, so they stay out.
//!
//! Memory: the sums of at most [`MAX_PIECES`] candidate pieces for joining
//! on the stack (every component is weighed), nothing per pixel beyond the
//! mask and the queue.

use super::BoundingBox;
use super::canny::DepthRange;
use super::codes::{CAND, KEEP, OTHER};
use super::components::{Chooser, find, span_fill_4};
use crate::camera::RgbdView;
use nalgebra::Point3;

/// Radius of the window around the projected target, metres at the
/// target's depth: a pepper's largest half-height (5.5 cm) plus twice a
/// detector's error across the view (2 cm per axis).
pub const WINDOW_M: f32 = 0.095;
/// Radii of a pepper-like fitted sphere, metres (peppers 6-10 cm wide, up
/// to 11 cm tall and blocky: their fitted spheres run a little larger).
pub const PEPPER_RADIUS_M: [f64; 2] = [0.018, 0.1];
/// Largest RMS distance of a pepper-like component's points to its fitted
/// sphere, metres (lobes and grooves, depth noise).
pub const PEPPER_RMS_M: f64 = 0.007;
/// Where the visible surface of the named pepper is expected: this far in
/// front of its centre along the optical axis, metres (a 3-5 cm radius; the
/// mean depth of a visible cap lies about two thirds of it in front).
pub const SURFACE_DEPTH_M: f64 = 0.03;
/// Spread of a component's mean point across the view around the target,
/// metres: the detector's error (2 cm per axis) and the visible part's
/// offset from the centre when the pepper is partly hidden.
pub const LATERAL_SPREAD_M: f64 = 0.035;
/// Spread of its mean depth, metres: the detector's error and the pepper's
/// size. A leaf hanging 1-4 cm in front of the fruit lies 2-4 spreads off.
pub const DEPTH_SPREAD_M: f64 = 0.025;
/// Weight of a component that does not fit a pepper-like sphere (a flat or
/// concave sheet, a thin stem, a piece too small to fit).
pub const NOT_PEPPER_FACTOR: f64 = 0.25;
/// Exponent of the area in the score: large components count more, but a
/// partly hidden pepper near the target outweighs a large leaf off it.
pub const AREA_EXPONENT: f64 = 0.25;
/// RMS distance to the chosen sphere under which another component joins
/// the pepper, metres.
pub const JOIN_RMS_M: f64 = 0.005;
/// Fewest points with depth a component needs for a sphere fit, and to join.
pub const MIN_FIT_POINTS: u32 = 60;
/// Most components kept for joining (the first found in raster order of
/// those with [`MIN_FIT_POINTS`] points and a mean point within
/// [`JOIN_REACH_M`] of the target); every component is weighed.
pub const MAX_PIECES: usize = 48;
/// How far from the target a component's mean point may lie for it to join.
pub const JOIN_REACH_M: f64 = 0.12;

/// The named target in one view: where it projects and what back-projection
/// needs.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Projected {
    /// Pixel column of the target's centre.
    pub u: f32,
    /// Pixel row.
    pub v: f32,
    /// The target's centre in the camera frame, metres.
    t: [f64; 3],
    /// The window of components considered.
    window: BoundingBox,
    fx: f64,
    fy: f64,
    ppx: f64,
    ppy: f64,
    scale: f64,
}

impl Projected {
    /// The target `centre` (base frame, metres) in `frame`; `None` when it
    /// lies behind the camera, nearer than 5 cm, or its window misses the
    /// image.
    pub(crate) fn new(frame: &RgbdView<'_>, centre: [f32; 3]) -> Option<Self> {
        if !centre.iter().all(|c| c.is_finite()) {
            return None;
        }
        let cam = &frame.camera;
        let p = cam.pose.inverse_transform_point(&Point3::from(centre));
        if p.z.is_nan() || p.z <= 0.05 {
            return None;
        }
        let k = &cam.intrinsics;
        let (u, v) = k.project(&p)?;
        let (w, h) = (frame.width() as f32, frame.height() as f32);
        let r = k.fx.max(k.fy) * WINDOW_M / p.z;
        let (u0, u1) = ((u - r).max(0.0), (u + r).min(w - 1.0));
        let (v0, v1) = ((v - r).max(0.0), (v + r).min(h - 1.0));
        if !(u0 <= u1 && v0 <= v1) {
            return None;
        }
        Some(Self {
            u,
            v,
            t: [f64::from(p.x), f64::from(p.y), f64::from(p.z)],
            window: BoundingBox {
                u_min: u0 as u32,
                v_min: v0 as u32,
                u_max: u1 as u32,
                v_max: v1 as u32,
            },
            fx: f64::from(k.fx),
            fy: f64::from(k.fy),
            ppx: f64::from(k.ppx),
            ppy: f64::from(k.ppy),
            scale: f64::from(cam.depth_scale),
        })
    }

    /// The window clipped to `b`, if they meet.
    fn region(&self, b: BoundingBox) -> Option<BoundingBox> {
        let r = BoundingBox {
            u_min: self.window.u_min.max(b.u_min),
            v_min: self.window.v_min.max(b.v_min),
            u_max: self.window.u_max.min(b.u_max),
            v_max: self.window.v_max.min(b.v_max),
        };
        (r.u_min <= r.u_max && r.v_min <= r.v_max).then_some(r)
    }
}

/// Running sums of a component's points `q` (camera frame, relative to the
/// target, metres) for the sphere fit: the normal equations of `|q|^2 = 2 c
/// . q + k` and `sum |q|^4` for the residual.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Sums {
    n: f64,
    s: [f64; 3],
    /// xx, xy, xz, yy, yz, zz.
    ss: [f64; 6],
    r2: f64,
    r2s: [f64; 3],
    r4: f64,
}

impl Sums {
    #[inline(always)]
    fn add(&mut self, q: [f64; 3]) {
        let [x, y, z] = q;
        let r2 = x * x + y * y + z * z;
        self.n += 1.0;
        self.s[0] += x;
        self.s[1] += y;
        self.s[2] += z;
        self.ss[0] += x * x;
        self.ss[1] += x * y;
        self.ss[2] += x * z;
        self.ss[3] += y * y;
        self.ss[4] += y * z;
        self.ss[5] += z * z;
        self.r2 += r2;
        self.r2s[0] += r2 * x;
        self.r2s[1] += r2 * y;
        self.r2s[2] += r2 * z;
        self.r4 += r2 * r2;
    }

    /// The normal matrix of `(x, y, z, 1)` and the right-hand side.
    fn normal(&self) -> ([[f64; 4]; 4], [f64; 4]) {
        let [xx, xy, xz, yy, yz, zz] = self.ss;
        let [x, y, z] = self.s;
        (
            [
                [xx, xy, xz, x],
                [xy, yy, yz, y],
                [xz, yz, zz, z],
                [x, y, z, self.n],
            ],
            [self.r2s[0], self.r2s[1], self.r2s[2], self.r2],
        )
    }

    /// RMS distance of the points to `sphere` (the algebraic residual
    /// `|q - c|^2 - rho^2` over `2 rho`, its first-order geometric value).
    fn rms_to(&self, sphere: &Sphere) -> f64 {
        let (m, b) = self.normal();
        let s = sphere.coefficients();
        let mut sms = 0.0;
        for i in 0..4 {
            for j in 0..4 {
                sms += s[i] * m[i][j] * s[j];
            }
        }
        let sb: f64 = s.iter().zip(&b).map(|(a, b)| a * b).sum();
        let sse = (self.r4 - 2.0 * sb + sms).max(0.0);
        libm::sqrt(sse / self.n.max(1.0)) / (2.0 * sphere.radius)
    }

    /// The mean point.
    fn mean(&self) -> [f64; 3] {
        let n = self.n.max(1.0);
        [self.s[0] / n, self.s[1] / n, self.s[2] / n]
    }

    /// The least-squares sphere, if the points determine one.
    fn fit(&self) -> Option<Sphere> {
        let (m, b) = self.normal();
        let s = solve4(m, b)?;
        let c = [s[0] / 2.0, s[1] / 2.0, s[2] / 2.0];
        let rho2 = s[3] + c[0] * c[0] + c[1] * c[1] + c[2] * c[2];
        (rho2 > 0.0).then(|| Sphere {
            centre: c,
            radius: libm::sqrt(rho2),
        })
    }
}

/// A sphere relative to the target (camera frame, metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Sphere {
    /// Centre, relative to the target.
    pub centre: [f64; 3],
    /// Radius.
    pub radius: f64,
}

impl Sphere {
    /// `(2 cx, 2 cy, 2 cz, rho^2 - |c|^2)`: the fit's unknowns.
    fn coefficients(&self) -> [f64; 4] {
        let c = self.centre;
        let c2 = c[0] * c[0] + c[1] * c[1] + c[2] * c[2];
        [
            2.0 * c[0],
            2.0 * c[1],
            2.0 * c[2],
            self.radius * self.radius - c2,
        ]
    }
}

/// `m x = b` by Gaussian elimination with partial pivoting; `None` when `m`
/// is (numerically) singular.
fn solve4(mut m: [[f64; 4]; 4], mut b: [f64; 4]) -> Option<[f64; 4]> {
    let scale = m.iter().flatten().fold(0.0f64, |a, &x| a.max(x.abs()));
    if !(scale > 0.0 && scale.is_finite()) {
        return None;
    }
    for col in 0..4 {
        let piv = (col..4).max_by(|&a, &b| m[a][col].abs().total_cmp(&m[b][col].abs()))?;
        if m[piv][col].abs() <= 1e-14 * scale || m[piv][col].is_nan() {
            return None;
        }
        m.swap(col, piv);
        b.swap(col, piv);
        let pivot = m[col];
        for row in col + 1..4 {
            let f = m[row][col] / pivot[col];
            for (x, p) in m[row][col..].iter_mut().zip(&pivot[col..]) {
                *x -= f * p;
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0; 4];
    for row in (0..4).rev() {
        let s: f64 = (row + 1..4).map(|k| m[row][k] * x[k]).sum();
        x[row] = (b[row] - s) / m[row][row];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// One component of the window.
#[derive(Debug, Clone, Copy, Default)]
struct Piece {
    /// Its first pixel in raster order.
    seed: usize,
    /// Its pixels.
    area: u32,
    /// Its points (pixels with depth in range).
    sums: Sums,
}

/// What [`choose`] found beyond the kept component: the chosen sphere and
/// the other components, for [`join_pieces`].
#[derive(Debug, Clone)]
pub(crate) struct Chosen {
    /// The chosen component's sphere, if it is pepper-like.
    sphere: Option<Sphere>,
    /// The chosen component's RMS distance to its sphere.
    rms: f64,
    pieces: [Piece; MAX_PIECES],
    count: usize,
    region: BoundingBox,
}

/// The sphere of `sums` if it is pepper-like (radius, residual, centre
/// behind the points), with its RMS residual.
fn pepper_sphere(sums: &Sums) -> Option<(Sphere, f64)> {
    if sums.n < f64::from(MIN_FIT_POINTS) {
        return None;
    }
    let s = sums.fit()?;
    let rms = sums.rms_to(&s);
    let ok = (PEPPER_RADIUS_M[0]..=PEPPER_RADIUS_M[1]).contains(&s.radius)
        && rms <= PEPPER_RMS_M
        && s.centre[2] > sums.mean()[2];
    ok.then_some((s, rms))
}

/// The chooser's score of a component: `area^AREA_EXPONENT` times a
/// Gaussian of its mean point's offset from where the target's visible
/// surface is expected ([`SURFACE_DEPTH_M`] in front of its centre).
fn score(p: &Piece) -> f64 {
    if p.sums.n < 1.0 {
        return 0.0;
    }
    let m = p.sums.mean();
    let dz = m[2] + SURFACE_DEPTH_M;
    let e = (m[0] * m[0] + m[1] * m[1]) / (2.0 * LATERAL_SPREAD_M * LATERAL_SPREAD_M)
        + dz * dz / (2.0 * DEPTH_SPREAD_M * DEPTH_SPREAD_M);
    let shape = if pepper_sphere(&p.sums).is_some() {
        1.0
    } else {
        NOT_PEPPER_FACTOR
    };
    shape * libm::pow(f64::from(p.area), AREA_EXPONENT) * libm::exp(-e)
}

/// Labels the components of `CAND` pixels in the target's window (within
/// `cand_box`) `OTHER`, the chosen one `KEEP`, and every other candidate
/// `OTHER`; returns the kept one's bounding box (`None` if none is eligible,
/// by `rule.min_area`), the number of components and what [`join_pieces`]
/// needs. `queue` is overwritten.
#[allow(clippy::too_many_arguments)]
pub(crate) fn choose(
    frame: &RgbdView<'_>,
    range: DepthRange,
    mask: &mut [u8],
    cand_box: BoundingBox,
    p: &Projected,
    rule: &Chooser,
    queue: &mut [u32],
) -> (Option<BoundingBox>, u32, Option<Chosen>) {
    let w = frame.width() as usize;
    let Some(region) = p.region(cand_box) else {
        relabel(mask, w, cand_box, CAND, OTHER);
        return (None, 0, None);
    };
    let mut pieces = [Piece::default(); MAX_PIECES];
    let (mut count, mut stored) = (0u32, 0usize);
    let mut best: Option<(Piece, f64)> = None;
    let (x0, x1) = (region.u_min as usize, region.u_max as usize);
    for y in region.v_min as usize..=region.v_max as usize {
        let row = y * w;
        let mut x = x0;
        while x <= x1 {
            let Some(k) = find(&mask[row + x..=row + x1], |m| m == CAND) else {
                break;
            };
            x += k;
            let seed = row + x;
            x += 1;
            count += 1;
            let mut piece = Piece {
                seed,
                ..Piece::default()
            };
            span_fill_4(mask, w, region, seed, CAND, OTHER, queue, |y, l, r| {
                piece.area += (r - l + 1) as u32;
                add_run(frame, range, p, y, l, r, &mut piece.sums);
            });
            if piece.area >= rule.min_area.max(1) {
                let s = score(&piece);
                if best.is_none_or(|(_, b)| s > b) {
                    best = Some((piece, s));
                }
            }
            // Pieces that may join: enough points, near the target.
            let near =
                piece.sums.mean().iter().map(|c| c * c).sum::<f64>() < JOIN_REACH_M * JOIN_REACH_M;
            if stored < MAX_PIECES && piece.sums.n >= f64::from(MIN_FIT_POINTS) && near {
                pieces[stored] = piece;
                stored += 1;
            }
        }
    }
    relabel(mask, w, cand_box, CAND, OTHER);
    let Some((best, _)) = best else {
        return (None, count, None);
    };
    let mut bb: Option<BoundingBox> = None;
    span_fill_4(mask, w, region, best.seed, OTHER, KEEP, queue, |y, l, r| {
        bb = Some(BoundingBox::with_row(bb, y as u32, l as u32, r as u32));
    });
    let fit = pepper_sphere(&best.sums);
    let chosen = Chosen {
        sphere: fit.map(|(s, _)| s),
        rms: fit.map_or(0.0, |(_, r)| r),
        pieces,
        count: stored,
        region,
    };
    (bb, count, Some(chosen))
}

/// Adds the points of run `l..=r` of row `y` with depth in range to `sums`.
#[inline(always)]
fn add_run(
    frame: &RgbdView<'_>,
    range: DepthRange,
    p: &Projected,
    y: usize,
    l: usize,
    r: usize,
    sums: &mut Sums,
) {
    let w = frame.width() as usize;
    let yn = (y as f64 - p.ppy) / p.fy;
    for (x, &d) in (l..=r).zip(&frame.depth[y * w + l..=y * w + r]) {
        if !range.contains(d) {
            continue;
        }
        let z = f64::from(d) * p.scale;
        let xn = (x as f64 - p.ppx) / p.fx;
        sums.add([xn * z - p.t[0], yn * z - p.t[1], z - p.t[2]]);
    }
}

/// Every `from` pixel of `b` becomes `to`.
fn relabel(mask: &mut [u8], w: usize, b: BoundingBox, from: u8, to: u8) {
    for y in b.v_min as usize..=b.v_max as usize {
        for m in &mut mask[y * w + b.u_min as usize..=y * w + b.u_max as usize] {
            if *m == from {
                *m = to;
            }
        }
    }
}

/// Joins to the kept pepper (`KEEP`, bounding box `kept`) every other
/// component of [`choose`] whose points lie on its sphere's shell; returns
/// the new bounding box. Nothing joins a pepper that did not fit a sphere.
#[allow(clippy::too_many_arguments)]
pub(crate) fn join_pieces(
    frame: &RgbdView<'_>,
    mask: &mut [u8],
    kept: BoundingBox,
    chosen: &Chosen,
    queue: &mut [u32],
) -> BoundingBox {
    let Some(sphere) = chosen.sphere else {
        return kept;
    };
    let w = frame.width() as usize;
    let tol = JOIN_RMS_M.max(1.5 * chosen.rms);
    let mut bb = kept;
    for pc in &chosen.pieces[..chosen.count] {
        // The chosen piece is KEEP by now.
        if mask[pc.seed] != OTHER {
            continue;
        }
        if pc.sums.rms_to(&sphere) > tol {
            continue;
        }
        span_fill_4(
            mask,
            w,
            chosen.region,
            pc.seed,
            OTHER,
            KEEP,
            queue,
            |y, l, r| {
                bb = bb.union(BoundingBox::row(y as u32, l as u32, r as u32));
            },
        );
    }
    bb
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sphere_is_fitted_exactly_from_its_points() {
        // Points of the front half of a sphere of radius 4 cm centred 1 cm
        // right of, 2 cm above and 3 cm behind the target.
        let (c, rho) = ([0.01, -0.02, 0.03], 0.04);
        let mut sums = Sums::default();
        for i in 0..20 {
            for j in 0..20 {
                let th = core::f64::consts::PI * (0.05 + 0.9 * f64::from(i) / 19.0);
                let ph = core::f64::consts::PI * (0.05 + 0.9 * f64::from(j) / 19.0);
                let dir = [
                    libm::cos(th),
                    libm::sin(th) * libm::cos(ph),
                    -libm::sin(th) * libm::sin(ph),
                ];
                sums.add(core::array::from_fn(|k| c[k] + rho * dir[k]));
            }
        }
        let s = sums.fit().unwrap();
        for (got, want) in s.centre.iter().zip(c) {
            assert!((got - want).abs() < 1e-9, "{s:?}");
        }
        assert!((s.radius - rho).abs() < 1e-9, "{s:?}");
        assert!(sums.rms_to(&s) < 1e-7);
        // The same points are 1 cm off a sphere 1 cm larger: RMS 1 cm.
        let bigger = Sphere {
            radius: rho + 0.01,
            ..s
        };
        assert!((sums.rms_to(&bigger) - 0.01).abs() < 0.002);
        let (_, rms) = pepper_sphere(&sums).expect("pepper-like");
        assert!(rms < 1e-7);
    }

    #[test]
    fn a_flat_sheet_is_not_pepper_like() {
        let mut sums = Sums::default();
        for i in 0..30 {
            for j in 0..30 {
                let q = [f64::from(i) * 0.003, f64::from(j) * 0.003, -0.05];
                sums.add(q);
            }
        }
        assert!(pepper_sphere(&sums).is_none());
    }

    #[test]
    fn a_singular_system_has_no_solution() {
        assert_eq!(solve4([[0.0; 4]; 4], [1.0; 4]), None);
        let m = [
            [2.0, 0.0, 0.0, 0.0],
            [0.0, 4.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 8.0],
        ];
        assert_eq!(solve4(m, [2.0, 2.0, 3.0, 4.0]), Some([1.0, 0.5, 3.0, 0.5]));
    }
}
