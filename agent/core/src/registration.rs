//! Registration of a later view to the pepper's first view before it is
//! merged: point-to-plane ICP with bounded iterations and a bounded
//! correction, falling back to the reported camera pose when the fit is
//! poor (issue 22, section 4).
//!
//! The controller reports each camera pose, but a real arm's hand-eye
//! calibration is off by millimetres and about a degree, and a greenhouse
//! plant sways between views, so the pepper seen from a later viewpoint does
//! not land exactly on the pepper of viewpoint 0. Before the view is merged
//! its pepper points (at the reported pose) are registered to the cloud of
//! viewpoint 0, and the view is merged at `correction * reported pose`.
//!
//! # The reference: viewpoint 0
//!
//! Every later view is registered to the filtered cloud of viewpoint 0 (the
//! first view defines the frame), not to the cloud merged so far: then a
//! view's correction depends on that view and viewpoint 0 only, the merged
//! cloud of a set of views is the same whatever order the views came in (as
//! the voxel grid's merge is), and the trainer, which builds every view set
//! of a pepper in ascending order, merges exactly the clouds the agent
//! merges in the order its policy takes the views. Every candidate viewpoint
//! of the rig is 45-70 degrees from viewpoint 0, so each overlaps it.
//!
//! # The algorithm
//!
//! * **Reference** ([`Registrar::set_reference`]): the points of viewpoint
//!   0's filtered cloud (5 mm voxel means) with normals from a PCA of their
//!   [`NORMAL_K`] nearest neighbours (the eigenvector of the covariance's
//!   smallest eigenvalue, in closed form), oriented towards the camera that
//!   saw them. A neighbourhood that is not planar (smallest eigenvalue above
//!   [`PLANARITY`] times the middle one) has no normal and takes no part.
//! * **Source** ([`Registrar::load_view`]): the new view's masked pixels with
//!   depth, back-projected at the reported pose, on a pixel lattice whose
//!   step is chosen so that about [`RegistrationParams::source_points`]
//!   points are taken (raw points, not voxel means: no quantisation bias),
//!   with normals estimated the same way and oriented towards the new camera.
//! * **Iteration** (at most [`RegistrationParams::max_iterations`]): each
//!   source point, moved by the correction so far, is paired with its
//!   nearest reference point; a pair is kept (trimmed) only if the two are
//!   at most [`RegistrationParams::max_pair_distance_m`] apart and their
//!   normals within [`RegistrationParams::max_normal_angle_deg`] (a surface
//!   seen from both cameras faces both: this drops pairs across the edge of
//!   the overlap and across folds). The point-to-plane residuals
//!   `r = (p - q) . n_q` are linearised in a small rotation `w` about the
//!   source's centroid and a translation `t` (`r + (p - c) x n_q . w + n_q .
//!   t`), and one Gauss-Newton step solves the 6 x 6 normal equations
//!   (rotation scaled by the source's radius of gyration so that both
//!   halves are in metres) together with a Gaussian prior on the whole
//!   correction ([`RegistrationParams::prior_rotation_deg`],
//!   [`RegistrationParams::prior_translation_m`]): directions the surfaces
//!   barely constrain (a near-spherical pepper turning about its centre)
//!   keep the reported pose instead of sliding on the noise. Pairs beyond
//!   [`TRIM_SIGMAS`] times the previous RMS are dropped. Each pose is scored
//!   by its clipped mean squared residual ([`SCORE_CLIP_M`]) and the best
//!   one is kept; the iteration stops when the update is below
//!   [`CONVERGED_ROTATION_RAD`] and [`CONVERGED_TRANSLATION_M`] or after
//!   [`STALL_ITERATIONS`] poses without a better score.
//! * **Acceptance**: the fit falls back to the reported pose, saying why
//!   ([`Fallback`]), when either cloud has fewer than [`MIN_POINTS`] points
//!   with normals, when fewer than [`MIN_PAIRS`] pairs survive, when the
//!   system is ill-conditioned (smallest over largest eigenvalue below
//!   [`MIN_CONDITIONING`]: a plane, a sphere or a cylinder leaves directions
//!   unconstrained), when the correction leaves its bounds
//!   ([`RegistrationParams::max_translation_m`],
//!   [`RegistrationParams::max_rotation_deg`]), or when, at the final pose,
//!   the share of the source points paired (the overlap) or the RMS
//!   point-to-plane residual fail their limits.
//!
//! Everything runs in the [`Registrar`]'s fixed buffers (two clouds of up to
//! `N` points with normals and k-d tree indices); nothing allocates, and the
//! result is a pure function of the inputs (sums in a fixed order, in `f64`).

use crate::camera::{CameraError, DepthCamera, Rays};
use crate::kdtree::{KdTree, MAX_K, Neighbour, SpatialError};
use heapless::Vec;
use nalgebra::{
    Isometry3, Matrix6, SymmetricEigen, Translation3, UnitQuaternion, Vector3, Vector6,
};
use serde::{Deserialize, Serialize};

/// Neighbours (the point itself included) of a normal's PCA: at 5 mm voxels
/// they span about 8 mm, small against a pepper's 3-5 cm radii of curvature.
pub const NORMAL_K: usize = 12;

/// A neighbourhood is planar enough for a normal when its covariance's
/// smallest eigenvalue is at most this share of the middle one (an
/// isotropic blob of noise or a line of points has no normal).
pub const PLANARITY: f64 = 0.5;

/// Fewest points with normals in either cloud for a fit.
pub const MIN_POINTS: usize = 50;

/// Fewest pairs an iteration (and the final pose) must keep: 6 unknowns from
/// fewer pairs than this would fit the noise.
pub const MIN_PAIRS: usize = 40;

/// Smallest accepted ratio of the smallest to the largest eigenvalue of the
/// normalised 6 x 6 system. A plane leaves three directions unconstrained
/// (ratio near 0); a pepper's lobed, boxy surface seen from two viewpoints
/// constrains all six (0.02-0.2 on the simulated lab).
pub const MIN_CONDITIONING: f64 = 1.0e-4;

/// The residuals' noise the prior is weighed against is their RMS, but at
/// least this (metres): a D435's depth noise at 25 cm.
pub const RESIDUAL_FLOOR_M: f64 = 0.0005;

/// Reference points whose planes, weighted by a Gaussian of the distance
/// ([`SURFACE_H_M`]), make the surface a view's point is measured against
/// (the nearest of them must be within the pair distance and have a
/// normal). 1 is the nearest voxel's plane alone: the pairing can then cycle
/// between neighbouring voxels, which the best-score rule
/// ([`STALL_ITERATIONS`]) ends.
pub const SURFACE_K: usize = 1;

/// Width of the Gaussian weight of those planes, metres (the voxel size).
pub const SURFACE_H_M: f64 = 0.005;

/// Pairs whose point-to-plane residual exceeds this many times the previous
/// iteration's RMS are dropped (flying pixels at the silhouette, stray
/// points).
pub const TRIM_SIGMAS: f64 = 3.0;

/// Residuals are clipped at this in a pose's score (metres): three times a
/// D435's depth noise at 25 cm.
pub const SCORE_CLIP_M: f64 = 0.003;

/// The iteration stops when this many poses in a row scored no better than
/// the best so far (the pairing cycles), and the best is taken.
pub const STALL_ITERATIONS: u32 = 4;

/// The iteration has converged when an update rotates by less than this
/// (0.003 degrees) ...
pub const CONVERGED_ROTATION_RAD: f64 = 5.0e-5;

/// ... and moves the centroid by less than this (10 micrometres).
pub const CONVERGED_TRANSLATION_M: f64 = 1.0e-5;

/// How registration runs, from the board profile's `[registration]` table
/// (docs/runtime.md; absent keys take the [`Default`] values, unknown keys
/// are an error). Ranges are checked by [`validate`](Self::validate).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RegistrationParams {
    /// Register later views before merging them (default `false`: views
    /// merge at their reported poses, as before registration existed, so a
    /// board profile without a `[registration]` table keeps its verdicts
    /// and features bit for bit; a rig with hand-eye error or plant motion
    /// sets `enabled = true`).
    pub enabled: bool,
    /// Most ICP iterations, `1..=100` (default 30; the simulated lab's
    /// views converge in 4-10).
    pub max_iterations: u32,
    /// Largest distance of a kept pair, metres, `0.001..=0.05` (default 12
    /// mm): the expected misalignment (a few mm of hand-eye error, a degree
    /// at 25-50 cm, plant sway) plus the 5 mm voxel spacing of the reference.
    pub max_pair_distance_m: f32,
    /// Largest angle between the normals of a kept pair, degrees, `1..=90`
    /// (default 45: the source's normals carry the depth noise).
    pub max_normal_angle_deg: f32,
    /// Largest accepted correction of the view's centroid, metres,
    /// `0.001..=0.1` (default 2 cm). Hand-eye error is millimetres, plant
    /// sway about a centimetre: a larger fit has locked onto the wrong part
    /// of the pepper.
    pub max_translation_m: f32,
    /// Largest accepted rotation of the correction, degrees, `0.1..=20`
    /// (default 3: three times the degree of hand-eye error).
    pub max_rotation_deg: f32,
    /// Smallest share of the view's points paired at the final pose,
    /// `0..=1` (default 0.1): less overlap with viewpoint 0 leaves the fit
    /// to a sliver of the surface.
    pub min_overlap: f32,
    /// Largest RMS point-to-plane residual at the final pose, metres,
    /// `0.0001..=0.02` (default 2.5 mm: the D435's 1 mm depth noise at 25 cm
    /// and the reference's voxel means give about 1-1.5 mm on a good fit).
    pub max_rms_m: f32,
    /// Points of the view sampled for the fit, `64..=16384` (default 600;
    /// at most the registrar's capacity).
    pub source_points: u32,
    /// The expected rotation error of a reported pose (standard deviation
    /// of the prior on the correction's rotation), degrees, `0.05..=10`
    /// (default 1: the degree of hand-eye error). Directions the
    /// surfaces constrain weakly (a pepper turning about its own axis) keep
    /// the reported pose instead of sliding on the depth noise.
    pub prior_rotation_deg: f32,
    /// The expected error of the view's centroid (the prior's standard
    /// deviation on the translation), metres, `0.0005..=0.05` (default 5
    /// mm: millimetres of hand-eye offset, a degree of it at 25-50 cm, plant
    /// sway).
    pub prior_translation_m: f32,
}

impl Default for RegistrationParams {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// A bad registration parameter.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("{field}: {value} is not in {range}")]
pub struct BadParam {
    /// The field's name in the board profile.
    pub field: &'static str,
    /// Its value.
    pub value: f64,
    /// The accepted range.
    pub range: &'static str,
}

impl RegistrationParams {
    /// The defaults (see each field): registration off.
    pub const DEFAULT: Self = Self {
        enabled: false,
        max_iterations: 30,
        max_pair_distance_m: 0.012,
        max_normal_angle_deg: 45.0,
        max_translation_m: 0.02,
        max_rotation_deg: 3.0,
        min_overlap: 0.1,
        max_rms_m: 0.0025,
        source_points: 600,
        prior_rotation_deg: 1.0,
        prior_translation_m: 0.005,
    };

    /// The defaults with registration turned on.
    pub const ENABLED: Self = Self {
        enabled: true,
        ..Self::DEFAULT
    };

    /// Checks every field against its documented range; the error names the
    /// first bad one.
    pub fn validate(&self) -> Result<(), BadParam> {
        let checks: [(&'static str, f64, f64, f64, &'static str); 10] = [
            (
                "max_iterations",
                self.max_iterations as f64,
                1.0,
                100.0,
                "1..=100",
            ),
            (
                "max_pair_distance_m",
                self.max_pair_distance_m as f64,
                0.001,
                0.05,
                "0.001..=0.05",
            ),
            (
                "max_normal_angle_deg",
                self.max_normal_angle_deg as f64,
                1.0,
                90.0,
                "1..=90",
            ),
            (
                "max_translation_m",
                self.max_translation_m as f64,
                0.001,
                0.1,
                "0.001..=0.1",
            ),
            (
                "max_rotation_deg",
                self.max_rotation_deg as f64,
                0.1,
                20.0,
                "0.1..=20",
            ),
            ("min_overlap", self.min_overlap as f64, 0.0, 1.0, "0..=1"),
            (
                "max_rms_m",
                self.max_rms_m as f64,
                0.0001,
                0.02,
                "0.0001..=0.02",
            ),
            (
                "source_points",
                self.source_points as f64,
                64.0,
                16384.0,
                "64..=16384",
            ),
            (
                "prior_rotation_deg",
                self.prior_rotation_deg as f64,
                0.05,
                10.0,
                "0.05..=10",
            ),
            (
                "prior_translation_m",
                self.prior_translation_m as f64,
                0.0005,
                0.05,
                "0.0005..=0.05",
            ),
        ];
        for (field, value, lo, hi, range) in checks {
            // NaN fails both comparisons.
            if !(value >= lo && value <= hi) {
                return Err(BadParam {
                    field,
                    value,
                    range,
                });
            }
        }
        Ok(())
    }
}

/// Why a fit was refused and the view merged at its reported pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Fallback {
    /// The view or the reference has fewer than [`MIN_POINTS`] points with
    /// normals.
    TooFewPoints,
    /// Fewer than [`MIN_PAIRS`] pairs survived the distance and normal rules.
    TooFewPairs,
    /// The 6 x 6 system is ill-conditioned (below [`MIN_CONDITIONING`]):
    /// the surfaces leave a motion unconstrained.
    Degenerate,
    /// The correction left its bounds (translation or rotation).
    OutOfBounds,
    /// Too small a share of the view's points paired at the final pose.
    LowOverlap,
    /// The RMS point-to-plane residual at the final pose is too large.
    ResidualTooLarge,
}

impl Fallback {
    /// The reason's name in logs.
    pub fn name(self) -> &'static str {
        match self {
            Fallback::TooFewPoints => "too_few_points",
            Fallback::TooFewPairs => "too_few_pairs",
            Fallback::Degenerate => "degenerate",
            Fallback::OutOfBounds => "out_of_bounds",
            Fallback::LowOverlap => "low_overlap",
            Fallback::ResidualTooLarge => "residual_too_large",
        }
    }
}

/// The outcome of registering one view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Registration {
    /// The base-frame correction to apply to the reported camera pose
    /// (`correction * pose`): the fit when accepted, the identity on a
    /// fallback.
    pub correction: Isometry3<f32>,
    /// `None` when the fit was accepted, else why it was refused.
    pub fallback: Option<Fallback>,
    /// How far the fit moved the view's centroid, metres, base frame (what
    /// it found, also when refused; zero when no iteration ran).
    pub translation_m: [f32; 3],
    /// The fit's rotation angle, degrees.
    pub rotation_deg: f32,
    /// RMS point-to-plane residual of the pairs, metres (at the final pose;
    /// at the last iteration when refused during the iteration).
    pub rms_m: f32,
    /// RMS point-to-plane residual of the same rule at the reported pose.
    pub rms_before_m: f32,
    /// Pairs kept (at the final pose, or at the last iteration).
    pub pairs: u32,
    /// Points of the view with normals (the fit's source).
    pub source_points: u32,
    /// `pairs / source_points`: the share of the view that overlaps the
    /// reference.
    pub overlap: f32,
    /// Iterations run.
    pub iterations: u32,
    /// The last update was below the convergence thresholds.
    pub converged: bool,
    /// Smallest over largest eigenvalue of the last iteration's normalised
    /// system (0 when no iteration ran).
    pub conditioning: f32,
}

impl Registration {
    /// The fit was accepted (the correction is applied).
    pub fn accepted(&self) -> bool {
        self.fallback.is_none()
    }

    /// The translation's length, metres.
    pub fn translation_norm_m(&self) -> f32 {
        let [x, y, z] = self.translation_m;
        libm::sqrtf(x * x + y * y + z * z)
    }

    /// The camera to merge the view with: `correction * reported pose`.
    pub fn corrected(&self, camera: &DepthCamera) -> DepthCamera {
        DepthCamera {
            pose: self.correction * camera.pose,
            ..*camera
        }
    }

    fn refused(why: Fallback, source_points: usize) -> Self {
        Registration {
            correction: Isometry3::identity(),
            fallback: Some(why),
            translation_m: [0.0; 3],
            rotation_deg: 0.0,
            rms_m: 0.0,
            rms_before_m: 0.0,
            pairs: 0,
            source_points: source_points as u32,
            overlap: 0.0,
            iterations: 0,
            converged: false,
            conditioning: 0.0,
        }
    }
}

/// Errors registering (bad buffers, not a poor fit: that is a [`Fallback`]).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum RegistrationError {
    /// An image buffer does not match the camera's width x height.
    #[error("{what} buffer has {len} entries, expected {expected} for the camera's image size")]
    FrameSize {
        /// Which buffer.
        what: &'static str,
        /// Its length.
        len: usize,
        /// The expected length.
        expected: usize,
    },
    /// Back-projection failed.
    #[error(transparent)]
    Camera(#[from] CameraError),
    /// A k-d tree could not be built.
    #[error(transparent)]
    Spatial(#[from] SpatialError),
    /// [`Registrar::register`] before [`Registrar::set_reference`].
    #[error("registration needs the reference cloud of viewpoint 0 first")]
    NoReference,
}

/// A cloud with normals and a k-d tree's index buffers, `N` points at most.
struct Cloud<const N: usize> {
    xyz: [[f32; 3]; N],
    /// Unit normals; zero where the neighbourhood gave none.
    normal: [[f32; 3]; N],
    order: [u32; N],
    axes: [u8; N],
    len: usize,
    /// Points with a normal.
    with_normal: usize,
}

impl<const N: usize> Cloud<N> {
    const fn new() -> Self {
        Cloud {
            xyz: [[0.0; 3]; N],
            normal: [[0.0; 3]; N],
            order: [0; N],
            axes: [0; N],
            len: 0,
            with_normal: 0,
        }
    }

    /// Estimates every point's normal, oriented towards `viewpoint`; with
    /// `boundary`, points on the cloud's boundary ([`on_boundary`]) get none.
    fn estimate_normals(
        &mut self,
        viewpoint: [f32; 3],
        boundary: bool,
    ) -> Result<(), SpatialError> {
        let Cloud {
            xyz,
            normal,
            order,
            axes,
            len,
            with_normal,
        } = self;
        let points = &xyz[..*len];
        let tree = KdTree::build(points, order, axes)?;
        let mut nb: Vec<Neighbour, MAX_K> = Vec::new();
        *with_normal = 0;
        for (p, n) in points.iter().zip(normal.iter_mut()) {
            tree.nearest_unordered(*p, NORMAL_K, &mut nb);
            *n = match plane_normal(points, &nb) {
                Some((_, mean)) if boundary && on_boundary(*p, mean, points, &nb) => [0.0; 3],
                Some((mut v, _)) => {
                    let to_eye = [0, 1, 2].map(|a| viewpoint[a] - p[a]);
                    if dot(v, to_eye) < 0.0 {
                        v = v.map(|c| -c);
                    }
                    *with_normal += 1;
                    v
                }
                None => [0.0; 3],
            };
        }
        Ok(())
    }
}

/// Fixed memory for registering views to a reference cloud, `N` points per
/// cloud (60 bytes a point for the two clouds: allocate once and reuse).
pub struct Registrar<const N: usize> {
    reference: Cloud<N>,
    source: Cloud<N>,
    /// Which reference points an iteration paired.
    marks: [bool; N],
    has_reference: bool,
}

impl<const N: usize> Default for Registrar<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> Registrar<N> {
    /// An empty registrar.
    pub const fn new() -> Self {
        Registrar {
            reference: Cloud::new(),
            source: Cloud::new(),
            marks: [false; N],
            has_reference: false,
        }
    }

    /// Forgets the reference (the next pepper).
    pub fn clear(&mut self) {
        self.has_reference = false;
        self.reference.len = 0;
        self.reference.with_normal = 0;
        self.source.len = 0;
        self.source.with_normal = 0;
    }

    /// True once [`set_reference`](Self::set_reference) ran since the last
    /// [`clear`](Self::clear).
    pub fn has_reference(&self) -> bool {
        self.has_reference
    }

    /// Points in the reference, and how many of them have a normal.
    pub fn reference_points(&self) -> (usize, usize) {
        (self.reference.len, self.reference.with_normal)
    }

    /// Makes `points` (base frame, seen from `viewpoint`, the camera centre)
    /// the reference later views are registered to, and estimates its
    /// normals. Points beyond the capacity `N` are ignored (the pipeline's
    /// clouds never exceed it).
    pub fn set_reference(
        &mut self,
        points: impl IntoIterator<Item = [f32; 3]>,
        viewpoint: [f32; 3],
    ) -> Result<(), RegistrationError> {
        let r = &mut self.reference;
        r.len = 0;
        for (slot, p) in r.xyz.iter_mut().zip(points) {
            *slot = p;
            r.len += 1;
        }
        r.estimate_normals(viewpoint, true)?;
        self.has_reference = true;
        Ok(())
    }

    /// Makes `points` (base frame at the reported pose, seen from
    /// `viewpoint`) the source of the next [`register`](Self::register), at
    /// most `N` of them.
    pub fn load_points(
        &mut self,
        points: impl IntoIterator<Item = [f32; 3]>,
        viewpoint: [f32; 3],
    ) -> Result<(), RegistrationError> {
        let s = &mut self.source;
        s.len = 0;
        for (slot, p) in s.xyz.iter_mut().zip(points) {
            *slot = p;
            s.len += 1;
        }
        s.estimate_normals(viewpoint, false)?;
        Ok(())
    }

    /// Makes the masked pixels with depth of one view (back-projected at the
    /// reported pose in `camera`, through `rays` when they were built for
    /// its intrinsics) the source of the next [`register`](Self::register):
    /// every pixel of a square lattice whose step is the smallest that takes
    /// at most `target` of them (at most `N`). Returns the points taken.
    pub fn load_view(
        &mut self,
        camera: &DepthCamera,
        rays: Option<Rays<'_>>,
        depth: &[u16],
        mask: &[u8],
        target: usize,
    ) -> Result<usize, RegistrationError> {
        let k = &camera.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let n = w * h;
        for (what, len) in [("depth", depth.len()), ("mask", mask.len())] {
            if len != n {
                return Err(RegistrationError::FrameSize {
                    what,
                    len,
                    expected: n,
                });
            }
        }
        let usable = mask
            .iter()
            .zip(depth)
            .filter(|&(&m, &d)| m != 0 && d != 0)
            .count();
        let target = target.clamp(1, N);
        // The smallest step s with ceil(w / s) * ceil(h / s) lattice sites'
        // share of the usable pixels at most `target`: start from the
        // area ratio and grow until the count fits.
        let mut step = 1usize;
        while usable.div_ceil(step * step) > target {
            step += 1;
        }
        let table = rays.and_then(|r| r.for_intrinsics(k));
        let s = &mut self.source;
        loop {
            s.len = 0;
            let mut full = false;
            'rows: for v in (0..h).step_by(step) {
                for u in (0..w).step_by(step) {
                    let i = v * w + u;
                    if mask[i] == 0 || depth[i] == 0 {
                        continue;
                    }
                    let p = match table {
                        Some(t) => camera.back_project_ray(t[i], depth[i]),
                        None => camera.back_project(u as u32, v as u32, depth[i])?,
                    };
                    let Some(p) = p else { continue };
                    if s.len == target {
                        full = true;
                        break 'rows;
                    }
                    s.xyz[s.len] = p.coords.into();
                    s.len += 1;
                }
            }
            // A lattice can catch more than its share of the pixels: then
            // the next step, so the sample stays spread over the whole view.
            if !full {
                break;
            }
            step += 1;
        }
        let t = camera.pose.translation.vector;
        s.estimate_normals([t.x, t.y, t.z], false)?;
        Ok(s.len)
    }

    /// Registers the loaded source to the reference (see the [module
    /// docs](self)).
    pub fn register(
        &mut self,
        params: &RegistrationParams,
    ) -> Result<Registration, RegistrationError> {
        if !self.has_reference {
            return Err(RegistrationError::NoReference);
        }
        let source_points = self.source.with_normal;
        if source_points < MIN_POINTS || self.reference.with_normal < MIN_POINTS {
            return Ok(Registration::refused(Fallback::TooFewPoints, source_points));
        }
        let Registrar {
            reference,
            source,
            marks,
            ..
        } = self;
        let ref_points = &reference.xyz[..reference.len];
        let tree = KdTree::build(ref_points, &mut reference.order, &mut reference.axes)?;
        let pairs = Pairs {
            tree: &tree,
            ref_points,
            ref_normals: &reference.normal[..reference.len],
            src_points: &source.xyz[..source.len],
            src_normals: &source.normal[..source.len],
            gate2: sq(params.max_pair_distance_m as f64),
            cos_max: libm::cos((params.max_normal_angle_deg as f64).to_radians()),
        };
        Ok(fit(
            &pairs,
            &mut marks[..reference.len],
            params,
            source_points,
        ))
    }
}

/// The pairing rule and its inputs.
struct Pairs<'a> {
    tree: &'a KdTree<'a>,
    ref_points: &'a [[f32; 3]],
    ref_normals: &'a [[f32; 3]],
    src_points: &'a [[f32; 3]],
    src_normals: &'a [[f32; 3]],
    gate2: f64,
    cos_max: f64,
}

/// A rigid motion about the source's centroid `c`: `p -> R (p - c) + c + t`.
#[derive(Clone, Copy)]
struct Motion {
    rotation: UnitQuaternion<f64>,
    translation: Vector3<f64>,
}

/// The normal equations of one pass over the pairs.
#[derive(Clone)]
struct System {
    a: Matrix6<f64>,
    b: Vector6<f64>,
    pairs: usize,
    /// Reference points in the pairs (each counted once).
    distinct: usize,
    sum_r2: f64,
    /// Sum over the candidates of `min(r^2, SCORE_CLIP_M^2)`.
    clipped_r2: f64,
    /// Pairs before trimming (distance, normal and boundary rules only).
    candidates: usize,
}

impl System {
    fn rms(&self) -> f64 {
        if self.pairs == 0 {
            0.0
        } else {
            libm::sqrt(self.sum_r2 / self.pairs as f64)
        }
    }

    /// The pose's score, lower is better: the mean over the pairs before
    /// trimming of the squared residual clipped at [`SCORE_CLIP_M`]. Unlike
    /// the trimmed pairs' RMS, its pairs do not depend on the previous
    /// iteration's trim.
    fn score(&self) -> f64 {
        self.clipped_r2 / self.candidates.max(1) as f64
    }
}

impl Pairs<'_> {
    /// Pairs every source point moved by `m` and accumulates the normal
    /// equations (rotation columns divided by `scale`).
    fn system(
        &self,
        m: &Motion,
        c: &Vector3<f64>,
        scale: f64,
        trim: f64,
        marks: &mut [bool],
    ) -> System {
        let mut sys = System {
            a: Matrix6::zeros(),
            b: Vector6::zeros(),
            pairs: 0,
            distinct: 0,
            sum_r2: 0.0,
            clipped_r2: 0.0,
            candidates: 0,
        };
        marks.fill(false);
        let mut nb: Vec<Neighbour, MAX_K> = Vec::new();
        let centre = c + m.translation;
        for (p, ns) in self.src_points.iter().zip(self.src_normals) {
            if *ns == [0.0; 3] {
                continue;
            }
            let rel = m.rotation * (v3(*p) - c);
            let moved = rel + centre;
            let q32 = [moved.x as f32, moved.y as f32, moved.z as f32];
            self.tree.nearest_unordered(q32, SURFACE_K, &mut nb);
            let Some(best) = nb
                .iter()
                .min_by(|a, b| a.dist2.total_cmp(&b.dist2).then(a.index.cmp(&b.index)))
            else {
                continue;
            };
            let i = best.index as usize;
            if best.dist2 > self.gate2 || self.ref_normals[i] == [0.0; 3] {
                continue;
            }
            // The implicit surface of the nearest reference points: their
            // planes, weighted by a Gaussian of the distance.
            let (mut sum_w, mut sum_r, mut sum_n) = (0.0, 0.0, Vector3::zeros());
            for q in &nb {
                let nq = self.ref_normals[q.index as usize];
                if nq == [0.0; 3] || q.dist2 > self.gate2 {
                    continue;
                }
                let w = libm::exp(-q.dist2 / (SURFACE_H_M * SURFACE_H_M));
                let nq = v3(nq);
                sum_w += w;
                sum_r += w * (moved - v3(self.ref_points[q.index as usize])).dot(&nq);
                sum_n += nq * w;
            }
            let Some(nq) = sum_n.try_normalize(1.0e-12) else {
                continue;
            };
            if nq.dot(&(m.rotation * v3(*ns))) < self.cos_max {
                continue;
            }
            let r = sum_r / sum_w;
            sys.candidates += 1;
            sys.clipped_r2 += (r * r).min(SCORE_CLIP_M * SCORE_CLIP_M);
            if r.abs() > trim {
                continue;
            }
            let arm = rel.cross(&nq) / scale;
            let j = Vector6::new(arm.x, arm.y, arm.z, nq.x, nq.y, nq.z);
            sys.a += j * j.transpose();
            sys.b -= j * r;
            sys.pairs += 1;
            sys.sum_r2 += r * r;
            if !marks[i] {
                marks[i] = true;
                sys.distinct += 1;
            }
        }
        sys
    }
}

fn v3(p: [f32; 3]) -> Vector3<f64> {
    Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

/// The ICP iteration and the acceptance tests.
fn fit(
    pairs: &Pairs<'_>,
    marks: &mut [bool],
    params: &RegistrationParams,
    source_points: usize,
) -> Registration {
    // Centroid and radius of gyration of the source points with normals.
    let mut c = Vector3::zeros();
    let mut used = 0.0;
    for (p, n) in pairs.src_points.iter().zip(pairs.src_normals) {
        if *n != [0.0; 3] {
            c += v3(*p);
            used += 1.0;
        }
    }
    c /= used;
    let mut spread = 0.0;
    for (p, n) in pairs.src_points.iter().zip(pairs.src_normals) {
        if *n != [0.0; 3] {
            spread += (v3(*p) - c).norm_squared();
        }
    }
    let scale = libm::sqrt(spread / used).max(1.0e-3);
    let max_rotation = (params.max_rotation_deg as f64).to_radians();
    let max_translation = params.max_translation_m as f64;
    let prior_rotation = (params.prior_rotation_deg as f64).to_radians();
    let prior_translation = params.prior_translation_m as f64;

    let mut out = Registration::refused(Fallback::TooFewPairs, source_points);
    // Reports the pose `m` and its pairs into `out`.
    let report = |out: &mut Registration, m: &Motion, s: &System| {
        let t = m.translation;
        out.translation_m = [t.x as f32, t.y as f32, t.z as f32];
        out.rotation_deg = m.rotation.angle().to_degrees() as f32;
        out.pairs = s.pairs as u32;
        out.rms_m = s.rms() as f32;
        out.overlap = s.pairs as f32 / source_points as f32;
    };
    let mut m = Motion {
        rotation: UnitQuaternion::identity(),
        translation: Vector3::zeros(),
    };
    // The best pose evaluated so far: the score, the pose, its pairs.
    let mut best: Option<(f64, Motion, System)> = None;
    let mut since_best = 0;
    let mut trim = f64::INFINITY;
    let mut small_step = false;
    for evaluation in 0..=params.max_iterations {
        let sys = pairs.system(&m, &c, scale, trim, marks);
        if evaluation == 0 {
            out.rms_before_m = sys.rms() as f32;
        }
        if sys.pairs < MIN_PAIRS {
            if best.is_none() {
                report(&mut out, &m, &sys);
                out.fallback = Some(Fallback::TooFewPairs);
                return out;
            }
            break;
        }
        let score = sys.score();
        if best.as_ref().is_none_or(|b| score < b.0) {
            best = Some((score, m, sys.clone()));
            since_best = 0;
        } else {
            since_best += 1;
        }
        if small_step || since_best >= STALL_ITERATIONS {
            out.converged = true;
            break;
        }
        if evaluation == params.max_iterations {
            break;
        }
        let n = sys.pairs as f64;
        let data = sys.a / n;
        let eig = SymmetricEigen::new(data);
        let (lo, hi) = eig
            .eigenvalues
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(lo, hi), &l| {
                (lo.min(l), hi.max(l))
            });
        let conditioning = if hi > 0.0 { lo / hi } else { 0.0 };
        out.conditioning = conditioning as f32;
        if conditioning.is_nan() || conditioning < MIN_CONDITIONING {
            report(&mut out, &m, &sys);
            out.fallback = Some(Fallback::Degenerate);
            return out;
        }
        // Gauss-Newton on the residuals (noise: their RMS, at least
        // RESIDUAL_FLOOR_M; one measurement per reference point paired)
        // and the prior on the whole correction, all divided by the pairs:
        // (A / n + P) dx = b / n - P x, x the correction so far in the
        // scaled coordinates (rotation vector times the radius of gyration,
        // centroid translation).
        let noise2 = (sys.sum_r2 / n).max(RESIDUAL_FLOOR_M * RESIDUAL_FLOOR_M);
        trim = TRIM_SIGMAS * libm::sqrt(noise2);
        let independent = sys.distinct as f64;
        let prior_rot = noise2 / sq(scale * prior_rotation) / independent;
        let prior_t = noise2 / (prior_translation * prior_translation) / independent;
        let prior = Vector6::new(prior_rot, prior_rot, prior_rot, prior_t, prior_t, prior_t);
        let so_far = m.rotation.scaled_axis() * scale;
        let x_now = Vector6::new(
            so_far.x,
            so_far.y,
            so_far.z,
            m.translation.x,
            m.translation.y,
            m.translation.z,
        );
        let h = data + Matrix6::from_diagonal(&prior);
        let g = sys.b / n - prior.component_mul(&x_now);
        // The prior makes h positive definite.
        let Some(chol) = h.cholesky() else {
            report(&mut out, &m, &sys);
            out.fallback = Some(Fallback::Degenerate);
            return out;
        };
        let x = chol.solve(&g);
        let w = Vector3::new(x[0], x[1], x[2]) / scale;
        let dt = Vector3::new(x[3], x[4], x[5]);
        m.rotation = UnitQuaternion::from_scaled_axis(w) * m.rotation;
        m.translation += dt;
        out.iterations = evaluation + 1;
        if m.rotation.angle() > max_rotation || m.translation.norm() > max_translation {
            report(&mut out, &m, &sys);
            out.fallback = Some(Fallback::OutOfBounds);
            return out;
        }
        small_step = w.norm() < CONVERGED_ROTATION_RAD && dt.norm() < CONVERGED_TRANSLATION_M;
    }
    // `best` is set: the first evaluation either returned or set it.
    let Some((_, m, sys)) = best else {
        return out;
    };
    report(&mut out, &m, &sys);
    out.fallback = if out.overlap < params.min_overlap {
        Some(Fallback::LowOverlap)
    } else if out.rms_m > params.max_rms_m {
        Some(Fallback::ResidualTooLarge)
    } else {
        None
    };
    if out.fallback.is_none() {
        // p -> R (p - c) + c + t = R p + (c + t - R c).
        let r: UnitQuaternion<f32> = nalgebra::convert(m.rotation);
        let shift = c + m.translation - m.rotation * c;
        out.correction = Isometry3::from_parts(
            Translation3::new(shift.x as f32, shift.y as f32, shift.z as f32),
            r,
        );
    }
    out
}

fn sq(x: f64) -> f64 {
    x * x
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// A point whose neighbours' mean lies more than this share of their radius
/// of gyration from it (in any direction) is on the cloud's boundary: the
/// neighbours of an interior point surround it (share near 0), those of a
/// point on a straight edge lie on one side (0.7 for a half disc).
pub const BOUNDARY: f64 = 0.4;

/// Whether `p` is on the boundary of the cloud its neighbours `nb` (of mean
/// `mean`) come from ([`BOUNDARY`]). A reference point on the boundary pairs
/// with nothing: a view's points beyond the edge of the reference would
/// otherwise all pair with the edge and pull the fit outwards (Turk and
/// Levoy's rule for zippering range images).
fn on_boundary(p: [f32; 3], mean: [f64; 3], points: &[[f32; 3]], nb: &[Neighbour]) -> bool {
    let offset2: f64 = (0..3).map(|a| sq(mean[a] - p[a] as f64)).sum();
    let spread2: f64 = nb
        .iter()
        .map(|q| {
            let x = points[q.index as usize];
            (0..3).map(|a| sq(x[a] as f64 - mean[a])).sum::<f64>()
        })
        .sum::<f64>()
        / nb.len() as f64;
    offset2 > BOUNDARY * BOUNDARY * spread2
}

/// The unit normal of the plane through the neighbours `nb` of a point in
/// `points` (the eigenvector of their covariance's smallest eigenvalue) and
/// their mean, or `None` when there are fewer than 3 of them or they are not
/// planar ([`PLANARITY`]).
fn plane_normal(points: &[[f32; 3]], nb: &[Neighbour]) -> Option<([f32; 3], [f64; 3])> {
    if nb.len() < 3 {
        return None;
    }
    let n = nb.len() as f64;
    let mut mean = [0.0f64; 3];
    for q in nb {
        let p = points[q.index as usize];
        for a in 0..3 {
            mean[a] += p[a] as f64;
        }
    }
    let mean = mean.map(|m| m / n);
    let mut cov = [[0.0f64; 3]; 3];
    for q in nb {
        let p = points[q.index as usize];
        let d = [0, 1, 2].map(|a| p[a] as f64 - mean[a]);
        for i in 0..3 {
            for j in i..3 {
                cov[i][j] += d[i] * d[j];
            }
        }
    }
    cov[1][0] = cov[0][1];
    cov[2][0] = cov[0][2];
    cov[2][1] = cov[1][2];
    let (values, v) = smallest_eigenvector(&cov)?;
    if values[0] > PLANARITY * values[1] {
        return None;
    }
    Some((v.map(|c| c as f32), mean))
}

/// The eigenvalues (ascending) of a symmetric 3 x 3 matrix in closed form
/// (the trigonometric solution of the characteristic cubic), and a unit
/// eigenvector of the smallest: the longest cross product of two rows of
/// `m - l_min I`. `None` when the matrix is zero or not finite, or the
/// smallest eigenvalue is not separated from the middle one.
fn smallest_eigenvector(m: &[[f64; 3]; 3]) -> Option<([f64; 3], [f64; 3])> {
    let scale = m.iter().flatten().fold(0.0f64, |s, v| s.max(v.abs()));
    if !(scale > 0.0 && scale.is_finite()) {
        return None;
    }
    let a = m.map(|row| row.map(|v| v / scale));
    let q = (a[0][0] + a[1][1] + a[2][2]) / 3.0;
    let p1 = a[0][1] * a[0][1] + a[0][2] * a[0][2] + a[1][2] * a[1][2];
    let p2 = sq(a[0][0] - q) + sq(a[1][1] - q) + sq(a[2][2] - q) + 2.0 * p1;
    let p = libm::sqrt(p2 / 6.0);
    if p < 1.0e-12 {
        // A multiple of the identity: every direction is an eigenvector.
        return None;
    }
    let b = |i: usize, j: usize| (a[i][j] - if i == j { q } else { 0.0 }) / p;
    let det = b(0, 0) * (b(1, 1) * b(2, 2) - b(1, 2) * b(2, 1))
        - b(0, 1) * (b(1, 0) * b(2, 2) - b(1, 2) * b(2, 0))
        + b(0, 2) * (b(1, 0) * b(2, 1) - b(1, 1) * b(2, 0));
    let phi = libm::acos((det / 2.0).clamp(-1.0, 1.0)) / 3.0;
    let third = 2.0 * core::f64::consts::PI / 3.0;
    let l_max = q + 2.0 * p * libm::cos(phi);
    let l_min = q + 2.0 * p * libm::cos(phi + third);
    let l_mid = 3.0 * q - l_max - l_min;
    let rows = [0, 1, 2].map(|i| [0, 1, 2].map(|j| a[i][j] - if i == j { l_min } else { 0.0 }));
    let cross = |u: [f64; 3], v: [f64; 3]| {
        [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ]
    };
    let norm2 = |v: [f64; 3]| v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    let candidates = [
        cross(rows[0], rows[1]),
        cross(rows[0], rows[2]),
        cross(rows[1], rows[2]),
    ];
    let mut best = candidates[0];
    for c in &candidates[1..] {
        if norm2(*c) > norm2(best) {
            best = *c;
        }
    }
    let len2 = norm2(best);
    // The rows of m - l_min I span a plane only if l_min is simple (the
    // trigonometric solution is accurate to about 1e-8 at a double root).
    if !(l_mid - l_min > 1.0e-6 && len2 > 1.0e-18) {
        return None;
    }
    let len = libm::sqrt(len2);
    Some((
        [l_min, l_mid, l_max].map(|l| l * scale),
        best.map(|c| c / len),
    ))
}

#[cfg(test)]
mod tests;
