//! What a candidate view would reveal: for each candidate camera pose, the
//! share of the target's surface that is unseen so far and that the camera
//! would show (issue 23 §1).
//!
//! This is the volumetric information gain of next-best-view planning
//! (Connolly 1985; Vasquez-Gomez et al. 2014; Delmerico et al. 2018: count
//! the unknown a view's rays would uncover, stop at what is occupied),
//! simplified to a fitted shape so that it runs on the core in fixed memory:
//!
//! 1. **Shape** ([`shape`]): a spheroid with a vertical axis fitted to the
//!    target's filtered points (base frame) with a size prior, since one
//!    view sees one side; [`FitQuality`] says how well it fits.
//! 2. **Seen surface** ([`surface`]): the spheroid sampled in [`CELLS`]
//!    cells of an equi-angular cube map with their normals and areas; a cell
//!    is seen when an observed target point lies on the surface in it. So
//!    what a leaf hid in the views taken stays unseen, and what the cloud
//!    holds is seen whatever camera took it.
//! 3. **Occluders** ([`occupancy`]): the target's points that are not on
//!    the fitted shape (a neighbour the mask let in) and the frame's other
//!    depth pixels (every [`OCCLUDER_STRIDE_PX`]th pixel each way, not the
//!    target's mask) that could lie between a candidate camera and the
//!    target, in a dense 1 cm bit grid around the shape (a fixed 32 KiB
//!    that cannot fill up, where a set of voxel keys would need a capacity
//!    and a rule for when it is full). Points on or inside the shape (the
//!    target's own pixels the mask left out) and points behind it, farther
//!    along the viewing ray than its largest semi-axis and a voxel diagonal
//!    (the lab's wall, the canopy behind), cannot hide a surface point from
//!    a camera on the viewing side, so they are left out.
//! 4. **Reveal** ([`RevealEstimator::reveal`]): a candidate camera reveals
//!    an unseen cell when the cell faces it (normal . (eye - p) > 0: the
//!    shape is convex, so this is its self-occlusion), projects inside its
//!    image, and the ray from the eye to it passes no occupied voxel.
//!
//! Unknown space (behind what view 0 saw) counts as free: the estimate is
//! optimistic where a leaf may hide more than it showed. All memory is in
//! [`RevealEstimator`] (under 44 KiB); nothing allocates, and no input
//! panics: bad points are skipped, too few give an error and no reveal.

pub mod occupancy;
pub mod shape;
pub mod surface;

#[cfg(test)]
mod tests;

use crate::camera::{CameraError, DepthCamera, Rays, RgbdView};
use crate::cloud::VOXEL_SIZE_M;
use crate::viewpoint::CANDIDATES;
use crate::voxel_grid::ColoredPoint;
use nalgebra::{Isometry3, Point3};
pub use occupancy::Occupancy;
pub use shape::{FitError, FitQuality, Spheroid};
pub use surface::{CELLS, Surface};

/// Every this many pixels along rows and columns are tested as occluders:
/// at 60 cm a D435 colour pixel is about 1 mm wide, so every third pixel
/// still marks every 1 cm voxel of a surface facing the camera.
pub const OCCLUDER_STRIDE_PX: usize = 3;

/// Errors estimating the reveal.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum RevealError {
    /// No shape could be fitted.
    #[error("shape fit: {0}")]
    Fit(#[from] FitError),
    /// The view's pixels could not be back-projected.
    #[error("occluders: {0}")]
    Camera(#[from] CameraError),
    /// A mask or depth image does not match the view's size.
    #[error("occluders: {what} has {actual} pixels, the view {expected}")]
    FrameSize {
        /// `mask` or `depth`.
        what: &'static str,
        /// The view's pixels.
        expected: usize,
        /// The buffer's.
        actual: usize,
    },
    /// Occluders were added before a shape was fitted.
    #[error("occluders need a fitted shape first")]
    NoShape,
}

/// What one candidate camera would reveal.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CandidateReveal {
    /// The share of the surface's area, unseen so far, that the camera
    /// would show, 0..=1.
    pub share: f32,
    /// Unseen cells it would show (of [`CELLS`]).
    pub cells: u16,
    /// Unseen cells facing it inside its image but hidden by occluders.
    pub blocked: u16,
}

/// The reveal estimate's memory and state for one pepper.
#[derive(Debug, Clone, Default)]
pub struct RevealEstimator {
    shape: Option<(Spheroid, FitQuality)>,
    /// Unit viewing ray of the fit's camera, towards the centre.
    ray: [f32; 3],
    surface: Surface,
    occupancy: Occupancy,
}

impl RevealEstimator {
    /// An estimator with nothing fitted.
    pub fn new() -> Self {
        Self::default()
    }

    /// Forgets the shape and the occluders (the next pepper).
    pub fn clear(&mut self) {
        self.shape = None;
    }

    /// Fits the target's shape to its filtered `points` (base frame, the
    /// merged cloud's 5 mm voxels) seen by the camera at `camera` (its
    /// camera-to-base pose), samples it, marks the cells the points cover
    /// seen, empties the occluder grid around it and puts in the points
    /// that are not on the shape (a neighbour or a leaf the mask let in; see
    /// [`add_occluder`](Self::add_occluder)). On an error nothing is fitted
    /// and every reveal is zero.
    pub fn fit(
        &mut self,
        points: &[ColoredPoint],
        camera: &Isometry3<f32>,
    ) -> Result<FitQuality, RevealError> {
        self.shape = None;
        let (shape, quality) = shape::fit(points, camera)?;
        let eye: [f32; 3] = camera.translation.vector.into();
        self.surface.sample(&shape);
        self.surface
            .mark_seen(&shape, points, f64::from(VOXEL_SIZE_M));
        let c = shape.centre.map(|x| x as f32);
        self.occupancy.reset(c);
        let ray: [f32; 3] = core::array::from_fn(|k| c[k] - eye[k]);
        let len = libm::sqrtf(ray.iter().map(|x| x * x).sum());
        self.ray = if len > 0.0 {
            ray.map(|x| x / len)
        } else {
            [0.0; 3]
        };
        self.shape = Some((shape, quality));
        for p in points {
            self.add_occluder(p.xyz);
        }
        Ok(quality)
    }

    /// Marks more observed target points seen (a later view's, in the same
    /// merged cloud), without refitting. Returns the points on the surface.
    pub fn add_seen(&mut self, points: &[ColoredPoint]) -> usize {
        match &self.shape {
            Some((shape, _)) => self
                .surface
                .mark_seen(shape, points, f64::from(VOXEL_SIZE_M)),
            None => 0,
        }
    }

    /// Adds one occluder point (base frame) unless it is on or inside the
    /// shape, behind it, or outside the grid (see the module docs). Returns
    /// whether it was added (or its voxel was occupied already).
    pub fn add_occluder(&mut self, p: [f32; 3]) -> bool {
        let Some((shape, _)) = &self.shape else {
            return false;
        };
        if !p.iter().all(|x| x.is_finite()) {
            return false;
        }
        let pd = p.map(f64::from);
        match shape.radial_distance(pd) {
            Some(d) if d > surface::SHELL_M => {}
            _ => return false,
        }
        let c = shape.centre;
        let along: f64 = (0..3)
            .map(|k| (pd[k] - c[k]) * f64::from(self.ray[k]))
            .sum();
        let back =
            shape.horizontal.max(shape.vertical) + f64::from(occupancy::VOXEL_M) * libm::sqrt(3.0);
        if along > back {
            return false;
        }
        self.occupancy.insert(p)
    }

    /// Adds the depth pixels of `view` outside `mask` (the target's pixels,
    /// non-zero) as occluders, every [`OCCLUDER_STRIDE_PX`]th pixel each way,
    /// with the view's per-pixel `rays` when they match its intrinsics.
    /// Returns the points added.
    pub fn add_occluders(
        &mut self,
        view: &RgbdView<'_>,
        mask: &[u8],
        rays: Option<Rays<'_>>,
    ) -> Result<usize, RevealError> {
        if self.shape.is_none() {
            return Err(RevealError::NoShape);
        }
        let (w, h) = (view.width() as usize, view.height() as usize);
        let n = w * h;
        for (what, actual) in [("mask", mask.len()), ("depth", view.depth.len())] {
            if actual < n {
                return Err(RevealError::FrameSize {
                    what,
                    expected: n,
                    actual,
                });
            }
        }
        let camera = &view.camera;
        let table = rays.and_then(|r| r.for_intrinsics(&camera.intrinsics));
        let mut added = 0;
        for v in (0..h).step_by(OCCLUDER_STRIDE_PX) {
            for u in (0..w).step_by(OCCLUDER_STRIDE_PX) {
                let i = v * w + u;
                let d = view.depth[i];
                if mask[i] != 0 || d == 0 {
                    continue;
                }
                let p = match table.and_then(|t| t.get(i)) {
                    Some(ray) => camera.back_project_ray(*ray, d),
                    None => camera.back_project(u as u32, v as u32, d)?,
                };
                if let Some(p) = p {
                    added += usize::from(self.add_occluder(p.coords.into()));
                }
            }
        }
        Ok(added)
    }

    /// What `camera` would reveal (zero without a fitted shape).
    pub fn reveal(&self, camera: &DepthCamera) -> CandidateReveal {
        let Some(_) = &self.shape else {
            return CandidateReveal::default();
        };
        let eye: [f32; 3] = camera.pose.translation.vector.into();
        let to_camera = camera.pose.inverse();
        let (w, h) = (
            camera.intrinsics.width as f32,
            camera.intrinsics.height as f32,
        );
        let (mut area, mut cells, mut blocked) = (0.0f64, 0u16, 0u16);
        for (s, &seen) in self.surface.samples().iter().zip(self.surface.seen()) {
            if seen {
                continue;
            }
            let to_eye: [f32; 3] = core::array::from_fn(|k| eye[k] - s.point[k]);
            let facing: f32 = (0..3).map(|k| s.normal[k] * to_eye[k]).sum();
            if facing <= 0.0 || facing.is_nan() {
                continue;
            }
            let in_image = camera
                .intrinsics
                .project(&(to_camera * Point3::from(s.point)))
                .is_some_and(|(x, y)| x >= 0.0 && x < w && y >= 0.0 && y < h);
            if !in_image {
                continue;
            }
            if self.occupancy.blocked(eye, s.point) {
                blocked += 1;
                continue;
            }
            area += f64::from(s.area);
            cells += 1;
        }
        let total = self.surface.area();
        CandidateReveal {
            share: if total > 0.0 {
                (area / total).clamp(0.0, 1.0) as f32
            } else {
                0.0
            },
            cells,
            blocked,
        }
    }

    /// [`reveal`](Self::reveal) of each candidate camera (viewpoints 1..=5).
    pub fn reveal_all(&self, cameras: &[DepthCamera; CANDIDATES]) -> [CandidateReveal; CANDIDATES] {
        cameras.each_ref().map(|c| self.reveal(c))
    }

    /// The fitted shape and its quality.
    pub fn shape(&self) -> Option<(&Spheroid, &FitQuality)> {
        self.shape.as_ref().map(|(s, q)| (s, q))
    }

    /// The seen share of the fitted surface's area, 0..=1 (0 without one).
    pub fn seen_share(&self) -> f32 {
        match self.shape {
            Some(_) => self.surface.seen_share() as f32,
            None => 0.0,
        }
    }

    /// The sampled surface (cells, seen flags).
    pub fn surface(&self) -> &Surface {
        &self.surface
    }

    /// The occluder grid.
    pub fn occupancy(&self) -> &Occupancy {
        &self.occupancy
    }
}
