//! The `no_std` core of the sweet-pepper perception agent: everything from an
//! RGB-D frame to a verdict and the bytes on the wire, in caller-provided,
//! fixed-capacity memory, with no allocation and no operating system.
//!
//! The data path, one module per step (the README has the picture):
//!
//! [`camera`] (RealSense intrinsics, back-projection, the RGB-D view:
//! [`camera::RgbdView`]) ->
//! [`segment`] (colour and depth thresholds, Canny on depth, components) ->
//! [`registration`] (a later view fitted to viewpoint 0 by ICP) ->
//! [`voxel_grid`] (5 mm world-aligned voxel grid) ->
//! [`outlier`] over [`kdtree`] (statistical outlier removal) ->
//! [`hue`] and [`features`] (the 12 colour features) ->
//! [`model`] (fixed-point PCA, random forest, `p_adv` regression) ->
//! [`viewpoint`] (the six viewpoints, box entropies: eq. 2) ->
//! [`reveal`] (what each candidate view would reveal of the unseen surface:
//! a fitted shape, the occluders' voxels, rays) ->
//! [`policy`] (the decision layer: one [`policy::Rule`], the paper's eq. 1 with
//! the hue-entropy view, or the learned value-of-information policy) ->
//! [`protocol`] (messages, COBS framing, CRC, CAN fragmentation) ->
//! [`reliable`] (sequence numbers, resends, duplicates, heartbeats).
//!
//! [`perception`] takes one view at a time through segmentation into the
//! pepper's merged cloud ([`cloud`]: voxel grid, outlier removal, features)
//! over fixed buffers; the same code runs in the agent (`pepper-agent`), the
//! trainer (`model-export`) and on a microcontroller.
//!
//! The method is the paper "Dynamic Viewpoint Selection for Sweet Pepper
//! Maturity Classification Using Online Economic Decisions" (`shared/paper.md`),
//! sections 2.2.1 to 2.2.3.
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

#[cfg(test)]
extern crate std;
// The segmentation's specification (tests only) allocates.
#[cfg(any(test, feature = "segment-spec"))]
extern crate alloc;

pub mod camera;
pub mod cloud;
pub mod features;
pub mod hue;
pub mod kdtree;
pub mod model;
pub mod outlier;
pub mod perception;
pub mod policy;
pub mod protocol;
pub mod registration;
pub mod reliable;
pub mod reveal;
pub mod segment;
pub mod variety;
pub mod viewpoint;
pub mod voxel_grid;

pub use variety::Variety;
