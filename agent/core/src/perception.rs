//! One view at a time, from an RGB-D frame to the pepper's features: segment
//! the pepper (paper 2.2.1), register a later view to viewpoint 0 when
//! registration is on ([`crate::registration`]), back-project its pixels into
//! the voxel grid at the (corrected) pose, then filter and compute features
//! and box entropies on demand.
//!
//! This is the single code path of the agent (on the arm) and the trainer (on
//! datasets), so there is no training/serving skew. [`Perception`] borrows all
//! of its memory; `pepper_formats::buffers::PerceptionBuffers` (std) owns one set, allocated once.

use crate::camera::{DepthCamera, Rays, RgbdView};
use crate::cloud::{CloudSummary, PepperCloud, PepperCloudError};
use crate::features::Features;
use crate::registration::{Registrar, Registration, RegistrationError, RegistrationParams};
use crate::segment::{self, Scratch, SegmentError, SegmentParams, SegmentStats};
use crate::viewpoint::CANDIDATES;

/// Errors from perception.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum PerceptionError {
    /// Segmentation refused the frame or its buffers.
    #[error("segmentation: {0}")]
    Segment(#[from] SegmentError),
    /// The cloud could not be built, filtered or described.
    #[error(transparent)]
    Cloud(#[from] PepperCloudError),
    /// Registration was given bad buffers (a poor fit is not an error: it
    /// falls back to the reported pose).
    #[error("registration: {0}")]
    Registration(#[from] RegistrationError),
}

/// What one view contributed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewStats {
    /// Segmentation's statistics.
    pub segment: SegmentStats,
    /// Points back-projected into the grid.
    pub points: usize,
    /// The view's registration to viewpoint 0 (`None` when registration is
    /// off or the view is the pepper's first).
    pub registration: Option<Registration>,
}

/// What the views added so far describe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Description {
    /// The 12 colour features.
    pub features: Features,
    /// Voxels and outlier statistics.
    pub cloud: CloudSummary,
}

/// Segmentation + the pepper cloud over borrowed memory, for clouds of up to `N`
/// voxels.
pub struct Perception<'a, const N: usize> {
    cloud: &'a mut PepperCloud<N>,
    scratch: Scratch<'a>,
    mask: &'a mut [u8],
    rays: Option<Rays<'a>>,
    registration: Option<(&'a mut Registrar<N>, RegistrationParams)>,
}

impl<'a, const N: usize> Perception<'a, N> {
    /// Perception over a pepper cloud, segmentation scratch and a mask buffer of at
    /// least the frame's pixel count.
    pub fn new(cloud: &'a mut PepperCloud<N>, scratch: Scratch<'a>, mask: &'a mut [u8]) -> Self {
        Perception {
            cloud,
            scratch,
            mask,
            rays: None,
            registration: None,
        }
    }

    /// Registers later views with `registrar`'s memory and `params` (nothing
    /// happens when `params.enabled` is false).
    pub fn with_registration(
        mut self,
        registrar: &'a mut Registrar<N>,
        params: RegistrationParams,
    ) -> Self {
        self.registration = Some((registrar, params));
        self
    }

    /// Back-projects with the rays of a built
    /// [`RayTable`](crate::camera::RayTable) (views of other intrinsics, and
    /// every view with `None`, invert the distortion per pixel; the points are
    /// the same either way).
    pub fn with_rays(mut self, rays: Option<Rays<'a>>) -> Self {
        self.rays = rays;
        self
    }

    /// Forgets every view and the registration reference (the next pepper).
    pub fn clear(&mut self) {
        self.cloud.clear();
        if let Some((r, _)) = &mut self.registration {
            r.clear();
        }
    }

    /// Segments one view, registers it when a reference is set
    /// ([`set_reference`](Self::set_reference)) and adds its pepper pixels
    /// to the cloud at the corrected pose: [`segment`](Self::segment),
    /// [`register_last`](Self::register_last), [`merge_last`](Self::merge_last).
    pub fn add_view(
        &mut self,
        view: &RgbdView<'_>,
        params: &SegmentParams,
    ) -> Result<ViewStats, PerceptionError> {
        self.add_view_of(view, params, None)
    }

    /// [`add_view`](Self::add_view) for the pepper the controller named:
    /// `target` is its centre in the base frame
    /// ([`segment::segment_target`]); `None` is `add_view`.
    pub fn add_view_of(
        &mut self,
        view: &RgbdView<'_>,
        params: &SegmentParams,
        target: Option<[f32; 3]>,
    ) -> Result<ViewStats, PerceptionError> {
        let segment = self.segment_of(view, params, target)?;
        let registration = self.register_last(view)?;
        let points = self.merge_last(view, registration.as_ref())?;
        Ok(ViewStats {
            segment,
            points,
            registration,
        })
    }

    /// Segments one view into the mask ([`last_mask`](Self::last_mask))
    /// without adding it to the cloud.
    pub fn segment(
        &mut self,
        view: &RgbdView<'_>,
        params: &SegmentParams,
    ) -> Result<SegmentStats, PerceptionError> {
        self.segment_of(view, params, None)
    }

    /// [`segment`](Self::segment) for the pepper named by `target` (its
    /// centre in the base frame; [`segment::segment_target`]).
    pub fn segment_of(
        &mut self,
        view: &RgbdView<'_>,
        params: &SegmentParams,
        target: Option<[f32; 3]>,
    ) -> Result<SegmentStats, PerceptionError> {
        let n = (view.width() as usize) * (view.height() as usize);
        let actual = self.mask.len();
        let mask = self.mask.get_mut(..n).ok_or(SegmentError::BufferSize {
            buffer: "mask",
            expected: n,
            actual,
        })?;
        Ok(segment::segment_target(
            view,
            params,
            target,
            &mut self.scratch,
            mask,
        )?)
    }

    /// Registers the last segmented view (its mask) to the reference:
    /// `None` when registration is off or no reference is set.
    pub fn register_last(
        &mut self,
        view: &RgbdView<'_>,
    ) -> Result<Option<Registration>, PerceptionError> {
        let n = (view.width() as usize) * (view.height() as usize);
        let mask = self.mask.get(..n).unwrap_or(&[]);
        register(&mut self.registration, self.rays, view, mask)
    }

    /// Registers a view with a mask computed earlier (see
    /// [`register_last`](Self::register_last)).
    pub fn register_masked(
        &mut self,
        view: &RgbdView<'_>,
        mask: &[u8],
    ) -> Result<Option<Registration>, PerceptionError> {
        register(&mut self.registration, self.rays, view, mask)
    }

    /// Adds the last segmented view's pepper pixels to the cloud, at the
    /// pose `registration` corrects (the reported pose without one or on a
    /// fallback). Returns the points added.
    pub fn merge_last(
        &mut self,
        view: &RgbdView<'_>,
        registration: Option<&Registration>,
    ) -> Result<usize, PerceptionError> {
        let camera = registration.map_or(view.camera, |r| r.corrected(&view.camera));
        let n = (view.width() as usize) * (view.height() as usize);
        let mask = self.mask.get(..n).unwrap_or(&[]);
        Ok(self
            .cloud
            .add_view_with_rays(&camera, self.rays, view.rgb, view.depth, mask)?)
    }

    /// Makes the filtered cloud (after [`describe`](Self::describe) on the
    /// pepper's first view, seen by `camera`) the reference later views are
    /// registered to. Does nothing when registration is off.
    pub fn set_reference(&mut self, camera: &DepthCamera) -> Result<(), PerceptionError> {
        if let Some((r, params)) = &mut self.registration
            && params.enabled
        {
            let eye = camera.pose.translation.vector;
            r.set_reference(
                self.cloud.filtered().iter().map(|p| p.xyz),
                [eye.x, eye.y, eye.z],
            )?;
        }
        Ok(())
    }

    /// Adds one view with a mask computed earlier (by [`add_view`](Self::add_view)
    /// and [`last_mask`](Self::last_mask)), skipping segmentation. Returns the
    /// number of points added.
    pub fn add_masked_view(
        &mut self,
        view: &RgbdView<'_>,
        mask: &[u8],
    ) -> Result<usize, PerceptionError> {
        Ok(self
            .cloud
            .add_view_with_rays(&view.camera, self.rays, view.rgb, view.depth, mask)?)
    }

    /// The ray table back-projection uses (see [`with_rays`](Self::with_rays)).
    pub fn rays(&self) -> Option<Rays<'a>> {
        self.rays
    }

    /// The mask of the last view added.
    pub fn last_mask(&self) -> &[u8] {
        self.mask
    }

    /// Filters the cloud of the views added so far and computes its features.
    pub fn describe(&mut self) -> Result<Description, PerceptionError> {
        let cloud = self.cloud.filter()?;
        let features = self.cloud.features()?;
        Ok(Description { features, cloud })
    }

    /// The five box entropies of the filtered cloud (call after
    /// [`describe`](Self::describe) on the initial view alone).
    pub fn box_entropies(&self, initial: &DepthCamera) -> [f64; CANDIDATES] {
        self.cloud.box_entropies(&initial.pose)
    }

    /// The filtered cloud (after [`describe`](Self::describe)).
    pub fn filtered(&self) -> &[crate::voxel_grid::ColoredPoint] {
        self.cloud.filtered()
    }
}

/// The one registration step of [`Perception`]: `view`'s `mask`ed pixels
/// fitted to the reference, when registration is on and a reference is set.
fn register<const N: usize>(
    registration: &mut Option<(&mut Registrar<N>, RegistrationParams)>,
    rays: Option<Rays<'_>>,
    view: &RgbdView<'_>,
    mask: &[u8],
) -> Result<Option<Registration>, PerceptionError> {
    let Some((r, params)) = registration else {
        return Ok(None);
    };
    if !params.enabled || !r.has_reference() {
        return Ok(None);
    }
    r.load_view(
        &view.camera,
        rays,
        view.depth,
        mask,
        params.source_points as usize,
    )?;
    Ok(Some(r.register(params)?))
}
