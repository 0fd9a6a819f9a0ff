//! How well the agent's segmentation finds the pepper: intersection over union
//! of its mask with the renderer's ground-truth mask, per view.

use pepper_core::segment::{self, SegmentError};
use pepper_formats::board::BoardProfile;
use pepper_formats::buffers::ScratchBuffers;
use pepper_formats::dataset::{DatasetError, DatasetSource, ShotLabel};
use rayon::prelude::*;

/// The IoU of one view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewIou {
    /// Pepper id.
    pub pepper_id: u32,
    /// Repetition, for the repeatability set.
    pub repetition: Option<u8>,
    /// Viewpoint.
    pub viewpoint: u8,
    /// |mask ∩ truth| / |mask ∪ truth| (1 when both are empty).
    pub iou: f64,
}

/// Errors measuring segmentation.
#[derive(Debug, thiserror::Error)]
pub enum QualityError {
    /// A view could not be loaded.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// Segmentation refused a frame.
    #[error("pepper {pepper} view {view}: {error}")]
    Segment {
        /// Pepper id.
        pepper: u32,
        /// Viewpoint.
        view: u8,
        /// Why.
        error: SegmentError,
    },
    /// The source has no ground truth for a view.
    #[error("pepper {pepper} view {view}: the dataset has no ground-truth mask")]
    NoTruth {
        /// Pepper id.
        pepper: u32,
        /// Viewpoint.
        view: u8,
    },
}

/// IoU of two masks (non-zero = set); 1 when both are empty.
pub fn iou(a: &[u8], b: &[u8]) -> f64 {
    let (mut inter, mut union) = (0u64, 0u64);
    for (&x, &y) in a.iter().zip(b) {
        let (x, y) = (x != 0, y != 0);
        inter += (x && y) as u64;
        union += (x || y) as u64;
    }
    if union == 0 {
        1.0
    } else {
        inter as f64 / union as f64
    }
}

/// Segments every view of `shots` with the board's thresholds and compares
/// with the ground truth.
pub fn segmentation_iou(
    source: &dyn DatasetSource,
    board: &BoardProfile,
    shots: &[ShotLabel],
) -> Result<Vec<ViewIou>, QualityError> {
    let (w, h) = (board.camera.width, board.camera.height);
    let per_shot: Vec<Vec<ViewIou>> = shots
        .par_iter()
        .map(|shot| {
            let mut buffers = ScratchBuffers::new(w, h).map_err(|error| QualityError::Segment {
                pepper: shot.pepper_id,
                view: 0,
                error,
            })?;
            let mut mask = vec![0u8; (w * h) as usize];
            let params = board.segment.for_variety(shot.variety);
            let mut out = Vec::new();
            for v in source.load_shot(shot)? {
                let frame = v.rgbd();
                let seg_err = |error| QualityError::Segment {
                    pepper: shot.pepper_id,
                    view: v.viewpoint,
                    error,
                };
                mask.resize((v.width * v.height) as usize, 0);
                segment::segment(&frame, params, &mut buffers.scratch(), &mut mask)
                    .map_err(seg_err)?;
                let truth = v.truth_mask.as_ref().ok_or(QualityError::NoTruth {
                    pepper: shot.pepper_id,
                    view: v.viewpoint,
                })?;
                out.push(ViewIou {
                    pepper_id: shot.pepper_id,
                    repetition: shot.repetition,
                    viewpoint: v.viewpoint,
                    iou: iou(&mask, truth),
                });
            }
            Ok(out)
        })
        .collect::<Result<_, QualityError>>()?;
    Ok(per_shot.into_iter().flatten().collect())
}

/// The `q`-quantile (0..=1, nearest rank) of the IoUs.
pub fn quantile(ious: &[ViewIou], q: f64) -> f64 {
    let mut v: Vec<f64> = ious.iter().map(|x| x.iou).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let i = ((v.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    v[i]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iou_by_hand() {
        assert_eq!(iou(&[1, 1, 0, 0], &[1, 0, 1, 0]), 1.0 / 3.0);
        assert_eq!(iou(&[0, 0], &[0, 0]), 1.0);
        assert_eq!(iou(&[255, 255], &[255, 255]), 1.0);
        assert_eq!(iou(&[255, 0], &[0, 255]), 0.0);
    }
}
