//! How well the agent's segmentation finds the pepper: intersection over union
//! of its mask with the renderer's ground-truth mask, per view; with a named
//! target and the greenhouse's truth, also what the mask lies on and how
//! occluded the target is, for the per-band summary ([`bands`]).

use pepper_core::segment::{self, SegmentError};
use pepper_formats::board::BoardProfile;
use pepper_formats::buffers::ScratchBuffers;
use pepper_formats::dataset::{DatasetError, DatasetSource, ShotLabel, label};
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
    /// Pixels of the mask.
    pub mask_pixels: u32,
    /// Share of the mask on the target (its fruit wall, calyx or peduncle)
    /// by the view's label image; `None` without one (the lab).
    pub on_target: Option<f64>,
    /// The target's occlusion in this view, `1 - visible fraction`; `None`
    /// without a greenhouse truth.
    pub occlusion: Option<f32>,
}

impl ViewIou {
    /// The mask lies mostly on something other than the target (a
    /// neighbour, a leaf, a stem): under half of its pixels on the target.
    /// An empty mask is not a wrong pepper (it is a miss, IoU 0).
    pub fn wrong_pepper(&self) -> bool {
        self.mask_pixels > 0 && self.on_target.is_some_and(|s| s < 0.5)
    }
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
/// with the ground truth (no target named: the pepper nearest the optical
/// axis).
pub fn segmentation_iou(
    source: &dyn DatasetSource,
    board: &BoardProfile,
    shots: &[ShotLabel],
) -> Result<Vec<ViewIou>, QualityError> {
    segmentation_iou_named(source, board, shots, &vec![None; shots.len()])
}

/// [`segmentation_iou`] with the pepper of shot `i` named by `targets[i]`
/// (its centre in the base frame, as the arm sends it in `Classify`), for
/// every view of the shot (`segment::segment_target`). `targets` is as long
/// as `shots`.
pub fn segmentation_iou_named(
    source: &dyn DatasetSource,
    board: &BoardProfile,
    shots: &[ShotLabel],
    targets: &[Option<[f32; 3]>],
) -> Result<Vec<ViewIou>, QualityError> {
    assert_eq!(shots.len(), targets.len(), "one target per shot");
    let (w, h) = (board.camera.width, board.camera.height);
    let per_shot: Vec<Vec<ViewIou>> = shots
        .par_iter()
        .zip(targets)
        .map(|(shot, &target)| {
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
                segment::segment_target(&frame, params, target, &mut buffers.scratch(), &mut mask)
                    .map_err(seg_err)?;
                let truth = v.truth_mask.as_ref().ok_or(QualityError::NoTruth {
                    pepper: shot.pepper_id,
                    view: v.viewpoint,
                })?;
                let mask_pixels = mask.iter().filter(|&&m| m != 0).count() as u32;
                let labels = v.truth.as_ref().and_then(|t| t.labels.as_ref());
                let on_target = labels.map(|l| share_on_target(&mask, l, mask_pixels));
                out.push(ViewIou {
                    pepper_id: shot.pepper_id,
                    repetition: shot.repetition,
                    viewpoint: v.viewpoint,
                    iou: iou(&mask, truth),
                    mask_pixels,
                    on_target,
                    occlusion: v.truth.as_ref().map(|t| 1.0 - t.visible_fraction),
                });
            }
            Ok(out)
        })
        .collect::<Result<_, QualityError>>()?;
    Ok(per_shot.into_iter().flatten().collect())
}

/// Share of the `count` mask pixels whose label is the target's fruit wall,
/// calyx or peduncle (0 for an empty mask).
fn share_on_target(mask: &[u8], labels: &[u8], count: u32) -> f64 {
    if count == 0 {
        return 0.0;
    }
    let on = mask
        .iter()
        .zip(labels)
        .filter(|&(&m, &l)| {
            let code = l & !label::SILHOUETTE;
            m != 0 && (code == label::TARGET || code == label::TARGET_CALYX)
        })
        .count();
    on as f64 / f64::from(count)
}

/// The occlusion bands of issue 22 section 3: `[lo, hi)` (the last one
/// closed), fractions.
pub const BANDS: [(f32, f32); 4] = [(0.0, 0.2), (0.2, 0.4), (0.4, 0.6), (0.6, 0.8)];

/// One band's summary.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Band {
    /// Occlusion bounds.
    pub range: (f32, f32),
    /// Views in the band.
    pub views: usize,
    /// Median IoU (NaN when empty).
    pub median: f64,
    /// 10th percentile of the IoU.
    pub p10: f64,
    /// Share of the views whose mask is mostly not on the target
    /// ([`ViewIou::wrong_pepper`]).
    pub wrong_pepper: f64,
    /// Share of the views with an empty mask.
    pub missed: f64,
}

/// The views of `ious` with a greenhouse truth, by their occlusion band;
/// views with an occlusion beyond the last band fall in it.
pub fn bands(ious: &[ViewIou]) -> Vec<Band> {
    BANDS
        .iter()
        .enumerate()
        .map(|(k, &(lo, hi))| {
            let last = k + 1 == BANDS.len();
            let of: Vec<ViewIou> = ious
                .iter()
                .filter(|x| {
                    x.occlusion
                        .is_some_and(|o| o >= lo && (o < hi || last) || (k == 0 && o < 0.0))
                })
                .copied()
                .collect();
            let n = of.len();
            let share = |f: fn(&ViewIou) -> bool| {
                if n == 0 {
                    f64::NAN
                } else {
                    of.iter().filter(|x| f(x)).count() as f64 / n as f64
                }
            };
            Band {
                range: (lo, hi),
                views: n,
                median: quantile(&of, 0.5),
                p10: quantile(&of, 0.1),
                wrong_pepper: share(ViewIou::wrong_pepper),
                missed: share(|x| x.mask_pixels == 0),
            }
        })
        .collect()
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

    fn view(iou: f64, occlusion: f32, on_target: f64, mask_pixels: u32) -> ViewIou {
        ViewIou {
            pepper_id: 1,
            repetition: None,
            viewpoint: 0,
            iou,
            mask_pixels,
            on_target: Some(on_target),
            occlusion: Some(occlusion),
        }
    }

    #[test]
    fn bands_by_hand() {
        let ious = [
            view(0.9, 0.05, 1.0, 10),
            view(0.8, 0.19, 0.9, 10),
            view(0.1, 0.1, 0.3, 10),
            view(0.0, 0.45, 0.0, 0),
            view(0.7, 0.85, 0.6, 10),
        ];
        let b = bands(&ious);
        assert_eq!(b.iter().map(|b| b.views).collect::<Vec<_>>(), [3, 0, 1, 1]);
        // Nearest rank: median of (0.1, 0.8, 0.9) is 0.8, p10 is 0.1.
        assert_eq!((b[0].median, b[0].p10), (0.8, 0.1));
        assert!((b[0].wrong_pepper - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(b[0].missed, 0.0);
        assert!(b[1].median.is_nan() && b[1].wrong_pepper.is_nan());
        // An empty mask is a miss, not a wrong pepper.
        assert_eq!((b[2].wrong_pepper, b[2].missed), (0.0, 1.0));
        // 85 % falls in the last band.
        assert_eq!(b[3].median, 0.7);
        assert!(!view(0.5, 0.3, 0.5, 10).wrong_pepper());
    }

    #[test]
    fn the_share_on_target_counts_wall_and_calyx() {
        let mask = [255, 255, 255, 255, 0];
        let labels = [
            label::TARGET | label::SILHOUETTE,
            label::TARGET_CALYX,
            label::NEIGHBOUR,
            label::LEAF,
            label::TARGET,
        ];
        assert_eq!(share_on_target(&mask, &labels, 4), 0.5);
        assert_eq!(share_on_target(&[0; 5], &labels, 0), 0.0);
    }
}
