//! One view at a time, from an RGB-D frame to the pepper's features: segment
//! the pepper (paper 2.2.1), back-project its pixels into the voxel grid, then
//! filter and compute features and box entropies on demand.
//!
//! This is the single code path of the agent (on the arm) and the trainer (on
//! datasets), so there is no training/serving skew. [`Perception`] borrows all
//! of its memory; `pepper_formats::buffers::PerceptionBuffers` (std) owns one set, allocated once.

use crate::camera::{DepthCamera, Rays, RgbdView};
use crate::cloud::{CloudSummary, PepperCloud, PepperCloudError};
use crate::features::Features;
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
}

/// What one view contributed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewStats {
    /// Segmentation's statistics.
    pub segment: SegmentStats,
    /// Points back-projected into the grid.
    pub points: usize,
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
        }
    }

    /// Back-projects with the rays of a built
    /// [`RayTable`](crate::camera::RayTable) (views of other intrinsics, and
    /// every view with `None`, invert the distortion per pixel; the points are
    /// the same either way).
    pub fn with_rays(mut self, rays: Option<Rays<'a>>) -> Self {
        self.rays = rays;
        self
    }

    /// Forgets every view (the next pepper).
    pub fn clear(&mut self) {
        self.cloud.clear();
    }

    /// Segments one view and adds its pepper pixels to the cloud.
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
        let n = (view.width() as usize) * (view.height() as usize);
        let actual = self.mask.len();
        let mask = self.mask.get_mut(..n).ok_or(SegmentError::BufferSize {
            buffer: "mask",
            expected: n,
            actual,
        })?;
        let stats = segment::segment_target(view, params, target, &mut self.scratch, mask)?;
        let points =
            self.cloud
                .add_view_with_rays(&view.camera, self.rays, view.rgb, view.depth, mask)?;
        Ok(ViewStats {
            segment: stats,
            points,
        })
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
