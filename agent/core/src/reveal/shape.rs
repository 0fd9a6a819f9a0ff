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
//!   weakly pulled ([`CENTRE_SPREAD_M`]) to the start: the centroid of the
//!   points near the camera's optical axis (within [`AXIS_RADIUS_M`]; the
//!   camera is aimed at the target, and a neighbour the mask let in lies
//!   off the axis) pushed [`START_DEPTH`] times the prior semi-axis along
//!   the axis, behind the visible surface (without [`MIN_POINTS`] points
//!   near the axis: all points' centroid, pushed along the ray from the
//!   camera to it). Residuals are in
//!   units of the points' noise [`POINT_SPREAD_M`], so a well-observed cap
//!   outweighs the prior and a few points lean on it.
//! * **Solver**: Gauss-Newton on the five parameters (analytic Jacobian,
//!   normal equations solved by Cholesky), steps limited to [`MAX_STEP_M`],
//!   at most [`ITERATIONS`] iterations, with robust weights against points
//!   that are not the target's (a stem, a leaf edge, a neighbouring fruit
//!   the mask kept): Huber's ([`HUBER_M`]) for the first
//!   [`HUBER_ITERATIONS`], which pull the shape onto the points from the
//!   start, then Tukey's biweight ([`TUKEY_M`]), under which a point that
//!   far from the surface has no weight at all.
//!
//! The fit's quality ([`FitQuality`]: RMS residual, share of points within
//! [`FIT_TOLERANCE_M`]) says how far to trust what is derived from it.

use crate::voxel_grid::ColoredPoint;
use nalgebra::{Isometry3, SMatrix, SVector, Vector3};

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
/// Iterations with Huber weights before Tukey's.
pub const HUBER_ITERATIONS: usize = 6;
/// Residual at and beyond which a point has no weight (Tukey's biweight
/// `(1 - (r / c)^2)^2`), metres.
pub const TUKEY_M: f64 = 0.015;
/// Points within this distance of the camera's optical axis choose where
/// the fit starts, metres (a detector's aim is off by about 2 cm).
pub const AXIS_RADIUS_M: f64 = 0.03;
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

/// Fits the target's spheroid to `points` (base frame) seen by the camera
/// at `camera` (its camera-to-base pose; see the module docs).
pub fn fit(
    points: &[ColoredPoint],
    camera: &Isometry3<f32>,
) -> Result<(Spheroid, FitQuality), FitError> {
    let finite = |p: &&ColoredPoint| p.xyz.iter().all(|v| v.is_finite());
    let pts = || points.iter().filter(finite).map(|p| p.xyz.map(f64::from));
    let n = pts().count();
    if n < MIN_POINTS {
        return Err(FitError::TooFewPoints {
            points: n,
            needed: MIN_POINTS,
        });
    }
    let eye: [f64; 3] = camera.translation.vector.map(f64::from).into();
    let axis: [f64; 3] = (camera.rotation * Vector3::z()).map(f64::from).into();
    if !eye.iter().chain(&axis).all(|v| v.is_finite()) {
        return Err(FitError::NoViewingRay);
    }
    let near_axis = |p: &[f64; 3]| {
        let q: [f64; 3] = core::array::from_fn(|k| p[k] - eye[k]);
        let along = q[0] * axis[0] + q[1] * axis[1] + q[2] * axis[2];
        let off: [f64; 3] = core::array::from_fn(|k| q[k] - along * axis[k]);
        along > 0.0 && norm(off) <= AXIS_RADIUS_M
    };
    let centroid = |keep: &dyn Fn(&[f64; 3]) -> bool| {
        let (mut sum, mut n) = ([0.0; 3], 0usize);
        for p in pts().filter(|p| keep(p)) {
            for (s, x) in sum.iter_mut().zip(p) {
                *s += x;
            }
            n += 1;
        }
        (sum.map(|s| s / n.max(1) as f64), n)
    };
    let (on_axis, n_axis) = centroid(&near_axis);
    let (mean, ray) = if n_axis >= MIN_POINTS {
        (on_axis, axis)
    } else {
        let (mean, _) = centroid(&|_| true);
        let ray: [f64; 3] = core::array::from_fn(|k| mean[k] - eye[k]);
        let len = norm(ray);
        if !(len > 1e-6 && len.is_finite()) {
            return Err(FitError::NoViewingRay);
        }
        (mean, ray.map(|x| x / len))
    };
    let start: [f64; 3] =
        core::array::from_fn(|k| mean[k] + ray[k] * START_DEPTH * PRIOR_SEMI_AXIS_M);
    let mut s = Spheroid::sphere(start, PRIOR_SEMI_AXIS_M);
    let mut iterations = 0u8;
    for it in 0..ITERATIONS {
        iterations += 1;
        let tukey = it >= HUBER_ITERATIONS;
        let step = gauss_newton_step(&s, pts(), start, tukey).ok_or(FitError::Diverged)?;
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

/// One robustly weighted Gauss-Newton step `(dc, dh, dv)` with the priors
/// (Huber's weights, or Tukey's when `tukey`); `None` if the normal
/// equations have no finite solution.
fn gauss_newton_step(
    s: &Spheroid,
    points: impl Iterator<Item = [f64; 3]>,
    start: [f64; 3],
    tukey: bool,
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
        let w = if tukey {
            let u = r / TUKEY_M;
            if u.abs() >= 1.0 {
                continue;
            }
            (1.0 - u * u) * (1.0 - u * u)
        } else if r.abs() > HUBER_M {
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
