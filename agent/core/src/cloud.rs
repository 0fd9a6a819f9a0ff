//! From masked RGB-D views to the pepper's features: voxel grid, outlier
//! removal, colour features and box entropies, in fixed memory.
//!
//! [`PepperCloud`] owns every buffer it needs for clouds of up to `N` voxels,
//! so one instance, allocated once, serves every pepper (`clear` between
//! peppers). It is the one code path for the agent and the trainer.

use crate::camera::{DepthCamera, Rays};
use crate::features::{self, FeatureError, Features};
use crate::outlier::{self, OutlierError, OutlierParams, OutlierScratch, OutlierStats};
use crate::viewpoint::{self, CANDIDATES};
use crate::voxel_grid::{CloudError, ColoredPoint, VoxelGrid};
use heapless::Vec;
use nalgebra::Isometry3;

/// The paper's voxel size, metres.
pub const VOXEL_SIZE_M: f32 = 0.005;

/// Voxel capacity of the agent's pepper cloud: a whole pepper from six views is
/// about 2,000 voxels at 5 mm, so this leaves room for what segmentation lets
/// through.
pub const AGENT_VOXELS: usize = 8192;

/// Errors from the pepper cloud.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum PepperCloudError {
    /// Building the cloud failed.
    #[error(transparent)]
    Cloud(#[from] CloudError),
    /// Outlier removal failed.
    #[error(transparent)]
    Outlier(#[from] OutlierError),
    /// No features (empty cloud).
    #[error(transparent)]
    Features(#[from] FeatureError),
}

/// What the pepper cloud derived from the views added so far.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CloudSummary {
    /// Voxels before outlier removal.
    pub voxels: usize,
    /// The outlier filter's statistics (`kept` = points in the filtered cloud).
    pub outliers: OutlierStats,
}

/// Voxel grid, outlier removal and features over fixed buffers of `N` voxels.
pub struct PepperCloud<const N: usize> {
    grid: VoxelGrid<N>,
    params: OutlierParams,
    scratch: OutlierScratch<N>,
    voxels: Vec<ColoredPoint, N>,
    xyz: Vec<[f32; 3], N>,
    keep: [bool; N],
    filtered: Vec<ColoredPoint, N>,
}

impl<const N: usize> PepperCloud<N> {
    /// An empty cloud with the given voxel size and outlier parameters.
    pub fn new(voxel_size: f32, params: OutlierParams) -> Result<Self, PepperCloudError> {
        Ok(PepperCloud {
            grid: VoxelGrid::new(voxel_size)?,
            params,
            scratch: OutlierScratch::new(),
            voxels: Vec::new(),
            xyz: Vec::new(),
            keep: [false; N],
            filtered: Vec::new(),
        })
    }

    /// The paper's settings: 5 mm voxels, 50 neighbours, 1 standard deviation.
    pub fn paper() -> Self {
        // The paper's constants are valid by construction.
        match Self::new(VOXEL_SIZE_M, OutlierParams::default()) {
            Ok(p) => p,
            Err(_) => unreachable!("the paper's voxel size is valid"),
        }
    }

    /// Forgets every view (the next pepper).
    pub fn clear(&mut self) {
        self.grid.clear();
        self.voxels.clear();
        self.xyz.clear();
        self.filtered.clear();
    }

    /// Adds the masked pixels of one view (see [`VoxelGrid::add_view`]).
    pub fn add_view(
        &mut self,
        camera: &DepthCamera,
        rgb: &[u8],
        depth: &[u16],
        mask: &[u8],
    ) -> Result<usize, PepperCloudError> {
        Ok(self.grid.add_view(camera, rgb, depth, mask)?)
    }

    /// Adds the masked pixels of one view with the rays of a
    /// [`RayTable`](crate::camera::RayTable) (see [`VoxelGrid::add_view_with_rays`]).
    pub fn add_view_with_rays(
        &mut self,
        camera: &DepthCamera,
        rays: Option<Rays<'_>>,
        rgb: &[u8],
        depth: &[u16],
        mask: &[u8],
    ) -> Result<usize, PepperCloudError> {
        Ok(self
            .grid
            .add_view_with_rays(camera, rays, rgb, depth, mask)?)
    }

    /// Adds one point (already in the base frame).
    pub fn add_point(&mut self, p: ColoredPoint) -> Result<(), PepperCloudError> {
        Ok(self.grid.add(p)?)
    }

    /// Voxelises what was added and removes outliers; the result is in
    /// [`filtered`](Self::filtered).
    pub fn filter(&mut self) -> Result<CloudSummary, PepperCloudError> {
        self.voxels.clear();
        self.xyz.clear();
        self.filtered.clear();
        for p in self.grid.points() {
            // The grid holds at most N cells, so these cannot overflow.
            let _ = self.voxels.push(p);
            let _ = self.xyz.push(p.xyz);
        }
        let stats =
            outlier::mark_inliers(&self.xyz, self.params, &mut self.scratch, &mut self.keep)?;
        for (p, &k) in self.voxels.iter().zip(&self.keep) {
            if k {
                let _ = self.filtered.push(*p);
            }
        }
        Ok(CloudSummary {
            voxels: self.voxels.len(),
            outliers: stats,
        })
    }

    /// The voxelised cloud before outlier removal (after [`filter`](Self::filter)).
    pub fn voxels(&self) -> &[ColoredPoint] {
        &self.voxels
    }

    /// The filtered cloud (after [`filter`](Self::filter)).
    pub fn filtered(&self) -> &[ColoredPoint] {
        &self.filtered
    }

    /// The 12 colour features of the filtered cloud.
    pub fn features(&self) -> Result<Features, PepperCloudError> {
        Ok(features::compute(self.filtered.iter())?)
    }

    /// The hue entropies of the filtered cloud's five candidate boxes, seen
    /// from the initial camera at `initial_pose` (use on the initial view).
    pub fn box_entropies(&self, initial_pose: &Isometry3<f32>) -> [f64; CANDIDATES] {
        viewpoint::box_entropies(&self.filtered, initial_pose)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cloud_filters_then_computes_features() {
        let mut p = std::boxed::Box::new(PepperCloud::<1024>::paper());
        // A 20 x 20 grid of points 2.5 mm apart -> 10 x 10 voxels, all red,
        // plus one far green point that outlier removal must drop.
        for i in 0..20 {
            for j in 0..20 {
                let xyz = [i as f32 * 0.0025 + 0.001, j as f32 * 0.0025 + 0.001, 0.25];
                p.add_point(ColoredPoint {
                    xyz,
                    rgb: [200, 10, 10],
                })
                .unwrap();
            }
        }
        p.add_point(ColoredPoint {
            xyz: [0.5, 0.5, 0.5],
            rgb: [0, 255, 0],
        })
        .unwrap();
        let s = p.filter().unwrap();
        assert_eq!(s.voxels, 101);
        assert!(!p.filtered().iter().any(|q| q.rgb == [0, 255, 0]));
        let f = p.features().unwrap();
        // Every kept point is (200, 10, 10): red 200, r - g 190, no spread.
        assert_eq!(f[4], 200.0);
        assert_eq!(f[5], 0.0);
        assert_eq!(f[8], 190.0);
        p.clear();
        assert_eq!(p.filter().unwrap().voxels, 0);
        assert!(p.features().is_err());
    }
}
