//! The hook for a visual log of what the agent saw (issue 15): frames,
//! masks, clouds, poses and decisions, per pepper. The classifier and the
//! recorder hold an `Option<Box<dyn VisualLog>>`; with none (no `--rerun`
//! flag, or a build without the `rerun` feature) the per-frame path calls
//! nothing. The one implementation is `runtime::rerun_log::RerunLog`
//! (feature `rerun`).

use super::capture::CapturedFrame;
use super::classifier::{Decided, FirstLook, Look};
use pepper_core::voxel_grid::ColoredPoint;

/// One view classified, with everything the classifier already computed.
#[derive(Clone, Copy)]
pub struct ViewSeen<'a> {
    /// The pepper (the controller's id, or the dataset's).
    pub pepper_id: u32,
    /// The viewpoint of the frame, 0..=5.
    pub viewpoint: u8,
    /// The frame: camera (intrinsics, depth scale, camera-to-base pose),
    /// colour and depth.
    pub frame: &'a CapturedFrame<'a>,
    /// The segmentation mask of this frame (`width * height`, 255 on pepper
    /// pixels).
    pub mask: &'a [u8],
    /// The filtered cloud of all views merged so far, base frame.
    pub merged: &'a [ColoredPoint],
    /// The classification of the merged views.
    pub look: &'a Look,
    /// The initial view's entropies, chosen box and eq. 1 (viewpoint 0 only).
    pub first: Option<&'a FirstLook>,
    /// The decision after this view (the learned policy's step included).
    pub decided: &'a Decided,
}

/// Receives what the agent saw. Every method has a no-op default.
pub trait VisualLog: Send {
    /// A view classified (`run`, `offline`).
    fn view(&mut self, _seen: &ViewSeen<'_>) {}

    /// A frame taken but not classified (`record`), with the segmentation
    /// thresholds of the shot's variety when known.
    fn frame(
        &mut self,
        _pepper_id: u32,
        _viewpoint: u8,
        _frame: &CapturedFrame<'_>,
        _segment: Option<&pepper_core::segment::SegmentParams>,
    ) {
    }
}
