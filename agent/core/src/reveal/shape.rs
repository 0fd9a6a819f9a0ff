//! The target's shape: a spheroid with a vertical axis fitted to the observed
//! points of one side, with a size prior.
//!
//! One view sees one side of the fruit, a cap of at most a hemisphere, and an
//! unconstrained ellipsoid fit (nine algebraic parameters) to a cap is
//! ill-posed: a flat cap fits a huge ellipsoid, noise a saddle. So the model
//! is small and the prior explicit:
//!
//! * **Model**: a spheroid in the base frame (z up, the way a pepper hangs),
//!   centre `c`, horizontal semi-axis `h` and vertical semi-axis `v`: the
//!   surface `((x - cx)^2 + (y - cy)^2) / h^2 + (z - cz)^2 / v^2 = 1`. A
//!   pepper's tilt is not fitted (one side does not determine it).
//! * **Residual** of a point `p`: its radial distance to the surface, along
//!   the ray from the centre, `|q| (1 - 1 / s)` with `q = p - c` and `s` the
//!   spheroid's norm of `q` (positive outside). For a sphere it is the exact
//!   distance; for the shapes allowed here it is within a few per cent of it.
//! * **Prior** (a maximum a posteriori fit): each semi-axis is normal around
//!   [`PRIOR_SEMI_AXIS_M`] with spread [`PRIOR_SPREAD_M`] and clamped to
//!   [`SEMI_AXIS_RANGE_M`] (a sweet pepper is 6-12 cm), and the centre is
//!   weakly pulled ([`CENTRE_SPREAD_M`]) to the start: the points' centroid
//!   pushed [`START_DEPTH`] times the prior semi-axis away from the camera
//!   along the viewing ray, behind the visible surface. Residuals are in
//!   units of the points' noise [`POINT_SPREAD_M`], so a well-observed cap
//!   outweighs the prior and a few points lean on it.
//! * **Solver**: Gauss-Newton on the five parameters (analytic Jacobian,
//!   normal equations solved by Cholesky), with Huber weights
//!   ([`HUBER_M`]) against stray points (a stem, a leaf edge the mask kept),
//!   steps limited to [`MAX_STEP_M`], at most [`ITERATIONS`] iterations.
//!
//! The fit's quality ([`FitQuality`]: RMS residual, share of points within
//! [`FIT_TOLERANCE_M`]) says how far to trust what is derived from it.

use crate::voxel_grid::ColoredPoint;
use nalgebra::{SMatrix, SVector};

/// Smallest and largest semi-axis, metres: a sweet pepper is 6-12 cm.
pub const SEMI_AXIS_RANGE_M: [f64; 2] = [0.03, 0.06];
/// Prior mean of both semi-axes, metres (an 8 cm pepper).
pub const PRIOR_SEMI_AXIS_M: f64 = 0.04;
/// Prior spread of each semi-axis, metres.
pub const PRIOR_SPREAD_M: f64 = 0.01;
/// Spread of the centre's prior around the start, metres (weak: it only
/// fixes what the points leave free, e.g. all points in one spot).
pub const CENTRE_SPREAD_M: f64 = 0.03;
/// The points' noise, metres: the unit of the residuals (depth noise at
/// 25 cm, 5 mm voxels, a pepper's lobes).
pub const POINT_SPREAD_M: f64 = 0.003;
/// Residual beyond which a point's weight falls off as `HUBER_M / |r|`.
pub const HUBER_M: f64 = 0.006;
/// Where the fit starts: the centroid pushed this many prior semi-axes
/// along the viewing ray (the centroid of a seen cap lies in front of the
/// centre by about half to two thirds of the radius).
pub const START_DEPTH: f64 = 0.6;
/// Largest centre step per iteration, metres.
pub const MAX_STEP_M: f64 = 0.01;
/// Gauss-Newton iterations at most.
pub const ITERATIONS: usize = 20;
/// Fewest finite points the fit accepts.
pub const MIN_POINTS: usize = 12;
/// A point within this radial distance of the surface counts as fitted
/// ([`FitQuality::within_share`]), metres.
pub const FIT_TOLERANCE_M: f64 = 0.005;

/// Why there is no shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FitError {
    /// Too few finite points to fit.
    #[error("{points} finite target points, the shape fit needs at least {needed}")]
    TooFewPoints {
        /// Finite points given.
        points: usize,
        /// [`MIN_POINTS`].
        needed: usize,
    },
    /// The camera is at the points' centroid or not finite: no viewing ray.
    #[error("the camera is at the target points (no viewing direction)")]
    NoViewingRay,
    /// The normal equations had no solution (non-finite values).
    #[error("the shape fit diverged")]
    Diverged,
}

/// A spheroid with a vertical axis (base frame, metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spheroid {
    /// Centre.
    pub centre: [f64; 3],
    /// Horizontal semi-axis (x and y).
    pub horizontal: f64,
    /// Vertical semi-axis (z).
    pub vertical: f64,
}

impl Spheroid {
    /// A sphere.
    pub fn sphere(centre: [f64; 3], radius: f64) -> Self {
        Spheroid {
            centre,
            horizontal: radius,
            vertical: radius,
        }
    }

    /// The semi-axes along x, y and z.
    pub fn axes(&self) -> [f64; 3] {
        [self.horizontal, self.horizontal, self.vertical]
    }

    /// `p` in the unit sphere's coordinates: `A^-1 (p - c)`; a point of the
    /// surface has norm 1.
    pub fn to_unit(&self, p: [f64; 3]) -> [f64; 3] {
        let a = self.axes();
        core::array::from_fn(|k| (p[k] - self.centre[k]) / a[k])
    }

    /// The surface point of unit direction `u`: `c + A u`.
    pub fn from_unit(&self, u: [f64; 3]) -> [f64; 3] {
        let a = self.axes();
        core::array::from_fn(|k| self.centre[k] + a[k] * u[k])
    }

    /// The outward unit normal at the surface point of unit direction `u`.
    pub fn normal_at_unit(&self, u: [f64; 3]) -> [f64; 3] {
        let a = self.axes();
        normalised(core::array::from_fn(|k| u[k] / a[k]))
    }

    /// The radial distance of `p` to the surface (see the module docs),
    /// positive outside; `None` at the centre.
    pub fn radial_distance(&self, p: [f64; 3]) -> Option<f64> {
        let q: [f64; 3] = core::array::from_fn(|k| p[k] - self.centre[k]);
        let len = norm(q);
        let s = norm(self.to_unit(p));
        (len > 1e-12 && s > 1e-12).then(|| len * (1.0 - 1.0 / s))
    }
}

/// How well the shape fits the points it was fitted to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitQuality {
    /// Finite points fitted.
    pub points: u32,
    /// RMS radial distance of the points to the surface, millimetres.
    pub rms_mm: f32,
    /// Share of the points within [`FIT_TOLERANCE_M`] of the surface, 0..=1.
    pub within_share: f32,
    /// Gauss-Newton iterations run.
    pub iterations: u8,
}

/// Fits the target's spheroid to `points` (base frame) seen from a camera
/// at `eye` (see the module docs).
pub fn fit(points: &[ColoredPoint], eye: [f32; 3]) -> Result<(Spheroid, FitQuality), FitError> {
    let finite = |p: &&ColoredPoint| p.xyz.iter().all(|v| v.is_finite());
    let pts = || points.iter().filter(finite).map(|p| p.xyz.map(f64::from));
    let n = pts().count();
    if n < MIN_POINTS {
        return Err(FitError::TooFewPoints {
            points: n,
            needed: MIN_POINTS,
        });
    }
    let mut mean = [0.0; 3];
    for p in pts() {
        for k in 0..3 {
            mean[k] += p[k] / n as f64;
        }
    }
    let eye = eye.map(f64::from);
    let ray: [f64; 3] = core::array::from_fn(|k| mean[k] - eye[k]);
    let len = norm(ray);
    if !(len > 1e-6 && len.is_finite()) {
        return Err(FitError::NoViewingRay);
    }
    let start: [f64; 3] =
        core::array::from_fn(|k| mean[k] + ray[k] / len * START_DEPTH * PRIOR_SEMI_AXIS_M);
    let mut s = Spheroid::sphere(start, PRIOR_SEMI_AXIS_M);
    let mut iterations = 0u8;
    for _ in 0..ITERATIONS {
        iterations += 1;
        let step = gauss_newton_step(&s, pts(), start).ok_or(FitError::Diverged)?;
        let centre_step = norm([step[0], step[1], step[2]]);
        let shrink = if centre_step > MAX_STEP_M {
            MAX_STEP_M / centre_step
        } else {
            1.0
        };
        for (c, d) in s.centre.iter_mut().zip(&step) {
            *c += shrink * d;
        }
        let [lo, hi] = SEMI_AXIS_RANGE_M;
        s.horizontal = (s.horizontal + shrink * step[3]).clamp(lo, hi);
        s.vertical = (s.vertical + shrink * step[4]).clamp(lo, hi);
        if !s.centre.iter().all(|v| v.is_finite()) {
            return Err(FitError::Diverged);
        }
        if centre_step < 1e-6 && step[3].abs() < 1e-6 && step[4].abs() < 1e-6 {
            break;
        }
    }
    let (mut sse, mut within) = (0.0, 0usize);
    for p in pts() {
        let d = s.radial_distance(p).unwrap_or(-s.horizontal);
        sse += d * d;
        within += usize::from(d.abs() <= FIT_TOLERANCE_M);
    }
    let quality = FitQuality {
        points: n.min(u32::MAX as usize) as u32,
        rms_mm: (libm::sqrt(sse / n as f64) * 1e3) as f32,
        within_share: (within as f64 / n as f64) as f32,
        iterations,
    };
    Ok((s, quality))
}

/// One Huber-weighted Gauss-Newton step `(dc, dh, dv)` with the priors;
/// `None` if the normal equations have no finite solution.
fn gauss_newton_step(
    s: &Spheroid,
    points: impl Iterator<Item = [f64; 3]>,
    start: [f64; 3],
) -> Option<[f64; 5]> {
    let mut jtj = SMatrix::<f64, 5, 5>::zeros();
    let mut jtr = SVector::<f64, 5>::zeros();
    let (h, v) = (s.horizontal, s.vertical);
    let inv2 = [1.0 / (h * h), 1.0 / (h * h), 1.0 / (v * v)];
    let unit = 1.0 / POINT_SPREAD_M;
    for p in points {
        let q: [f64; 3] = core::array::from_fn(|k| p[k] - s.centre[k]);
        let len = norm(q);
        let g = q[0] * q[0] * inv2[0] + q[1] * q[1] * inv2[1] + q[2] * q[2] * inv2[2];
        let sn = libm::sqrt(g);
        if len < 1e-9 || sn < 1e-9 {
            continue;
        }
        let r = len * (1.0 - 1.0 / sn);
        // d r / d q = (q / len) (1 - 1/s) + (len / s^2) ds/dq, ds/dq = A^-2 q / s.
        let k1 = (1.0 - 1.0 / sn) / len;
        let k2 = len / (sn * sn * sn);
        let dq: [f64; 3] = core::array::from_fn(|k| k1 * q[k] + k2 * q[k] * inv2[k]);
        let dh = -k2 * (q[0] * q[0] + q[1] * q[1]) / (h * h * h);
        let dv = -k2 * q[2] * q[2] / (v * v * v);
        let j = SVector::<f64, 5>::from([-dq[0], -dq[1], -dq[2], dh, dv]) * unit;
        let w = if r.abs() > HUBER_M {
            HUBER_M / r.abs()
        } else {
            1.0
        };
        jtj += j * j.transpose() * w;
        jtr += j * (r * unit * w);
    }
    // Priors as residual rows (value - mean) / spread.
    let mut prior = |i: usize, value: f64, mean: f64, spread: f64| {
        let k = 1.0 / spread;
        jtj[(i, i)] += k * k;
        jtr[i] += k * k * (value - mean);
    };
    for (k, (c, c0)) in s.centre.iter().zip(&start).enumerate() {
        prior(k, *c, *c0, CENTRE_SPREAD_M);
    }
    prior(3, h, PRIOR_SEMI_AXIS_M, PRIOR_SPREAD_M);
    prior(4, v, PRIOR_SEMI_AXIS_M, PRIOR_SPREAD_M);
    let step = -jtj.cholesky()?.solve(&jtr);
    step.iter()
        .all(|x| x.is_finite())
        .then(|| core::array::from_fn(|i| step[i]))
}

/// Euclidean norm.
pub(crate) fn norm(v: [f64; 3]) -> f64 {
    libm::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
}

/// `v` scaled to unit length (zero stays zero).
pub(crate) fn normalised(v: [f64; 3]) -> [f64; 3] {
    let n = norm(v);
    if n > 0.0 { v.map(|x| x / n) } else { v }
}
