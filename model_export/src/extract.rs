//! Features of every shot of a dataset, computed with the agent's own
//! perception (`pepper_core::perception`): segmentation, back-projection,
//! voxel grid, outlier removal, colour features and box entropies. One code
//! path for training and deployment, so there is no training/serving skew.
//!
//! Per shot, each of the six views is segmented once; the seven viewpoint
//! combinations (0, 0+i for i = 1..=5, all six) are then gridded from the
//! masked views. Viewpoint 0's cloud and depth also give what each
//! candidate view would reveal ([`crate::reveal`]).

use crate::records::{PepperFeatures, PolicyRecord};
use pepper_core::camera::RgbdView;
use pepper_core::cloud::AGENT_VOXELS;
use pepper_core::features::FEATURE_COUNT;
use pepper_core::perception::{Perception, PerceptionError};
use pepper_core::policy::VIEW_SETS;
use pepper_core::policy::learned::{ViewColour, colour};
use pepper_core::reveal::RevealEstimator;
use pepper_core::viewpoint::CANDIDATES;
use pepper_formats::board::BoardProfile;
use pepper_formats::buffers::PerceptionBuffers;
use pepper_formats::dataset::{DatasetError, DatasetSource, ShotLabel, Split, View};
use rayon::prelude::*;

/// Stack of the extraction threads: the perception buffers are built on it
/// (about a megabyte, more in debug builds).
const STACK_BYTES: usize = 64 << 20;

/// Errors extracting features.
#[derive(Debug, thiserror::Error)]
pub enum ExtractError {
    /// A view could not be loaded.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// Perception failed on a view.
    #[error("{source_name}: pepper {pepper} (repetition {repetition:?}) view {view}: {error}")]
    Perception {
        /// The dataset.
        source_name: String,
        /// Pepper id.
        pepper: u32,
        /// Repetition, for the repeatability set.
        repetition: Option<u8>,
        /// Viewpoint.
        view: u8,
        /// What went wrong.
        error: PerceptionError,
    },
    /// The worker threads could not be started.
    #[error("cannot start extraction threads: {0}")]
    Threads(String),
}

/// Extracts the records of every shot of `source`, in the source's order,
/// with `threads` workers. `progress` is called once per shot done.
pub fn records(
    source: &dyn DatasetSource,
    board: &BoardProfile,
    threads: usize,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<PepperFeatures>, ExtractError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .stack_size(STACK_BYTES)
        .build()
        .map_err(|e| ExtractError::Threads(e.to_string()))?;
    let (w, h) = (board.camera.width, board.camera.height);
    pool.install(|| {
        source
            .labels()
            .par_iter()
            .map_init(
                || PerceptionBuffers::new(w, h),
                |buffers, shot| {
                    let buffers = buffers
                        .as_mut()
                        .map_err(|e| perception_error(source, shot, 0, *e))?;
                    let rec = shot_record(source, board, buffers, shot);
                    progress();
                    rec
                },
            )
            .collect()
    })
}

fn perception_error(
    source: &dyn DatasetSource,
    shot: &ShotLabel,
    view: u8,
    error: PerceptionError,
) -> ExtractError {
    ExtractError::Perception {
        source_name: source.describe(),
        pepper: shot.pepper_id,
        repetition: shot.repetition,
        view,
        error,
    }
}

/// The `repetition` of a shot's record: the dataset counts repetitions
/// 0..=2, the records 1..=3 (`None` for the main set).
pub fn record_repetition(shot: &ShotLabel) -> Option<u8> {
    shot.repetition.map(|r| r + 1)
}

/// The record of one shot.
pub fn shot_record(
    source: &dyn DatasetSource,
    board: &BoardProfile,
    buffers: &mut PerceptionBuffers,
    shot: &ShotLabel,
) -> Result<PepperFeatures, ExtractError> {
    let views: Vec<View> = source.load_shot(shot)?;
    let params = board.segment.for_variety(shot.variety);
    let err = |view: u8| move |e: PerceptionError| perception_error(source, shot, view, e);
    // Built once for the dataset's camera, reused by every later shot; a view
    // of other intrinsics back-projects per pixel (the same points).
    if let Some(v) = views.first() {
        let _ = buffers.prepare_rays(&v.camera.intrinsics);
    }
    buffers.set_registration(board.registration);
    let mut p = buffers.perception();

    // Segment every view once; keep the masks.
    let mut masks: Vec<Vec<u8>> = Vec::with_capacity(views.len());
    for v in &views {
        p.clear();
        p.add_view(&v.rgbd(), params).map_err(err(v.viewpoint))?;
        masks.push(p.last_mask()[..v.rgb.len() / 3].to_vec());
    }
    // Each later view registered once to viewpoint 0's cloud (when the
    // board turns registration on), as the agent registers it before merging:
    // the correction depends on the view and viewpoint 0 only, so every view
    // set merges the views at the same poses.
    let mut cameras: Vec<_> = views.iter().map(|v| v.camera).collect();
    if board.registration.enabled && !views.is_empty() {
        p.clear();
        p.add_masked_view(&views[0].rgbd(), &masks[0])
            .map_err(err(views[0].viewpoint))?;
        p.describe().map_err(err(views[0].viewpoint))?;
        p.set_reference(&views[0].camera)
            .map_err(err(views[0].viewpoint))?;
        for (i, v) in views.iter().enumerate().skip(1) {
            if let Some(r) = p
                .register_masked(&v.rgbd(), &masks[i])
                .map_err(err(v.viewpoint))?
            {
                cameras[i] = r.corrected(&v.camera);
            }
        }
    }
    let describe = |p: &mut Perception<'_, AGENT_VOXELS>, ids: &[usize]| {
        p.clear();
        for &i in ids {
            let v = &views[i];
            let view = RgbdView {
                camera: cameras[i],
                ..v.rgbd()
            };
            p.add_masked_view(&view, &masks[i])
                .map_err(err(v.viewpoint))?;
        }
        p.describe()
            .map_err(err(views[ids[ids.len() - 1]].viewpoint))
    };
    // Every view set (views in ascending order, as the paper's combinations
    // were always built): the paper's 7 rows and the policy's records.
    let mut features = [[0.0; FEATURE_COUNT]; VIEW_SETS];
    let mut coloured = [0.0; VIEW_SETS];
    let mut colour0 = ViewColour::default();
    let mut entropies = [0.0; CANDIDATES];
    let mut reveal = None;
    let mut estimator = Box::<RevealEstimator>::default();
    for m in 0..VIEW_SETS {
        let ids: Vec<usize> = std::iter::once(0)
            .chain((1..=CANDIDATES).filter(|i| m & (1 << (i - 1)) != 0))
            .collect();
        features[m] = describe(&mut p, &ids)?.features;
        coloured[m] = colour::coloured_share(p.filtered(), shot.variety);
        if m == 0 {
            // Figure 7's boxes are taken on the initial view's cloud.
            entropies = p.box_entropies(&views[0].camera);
            colour0 = colour::view_colour(p.filtered(), &views[0].camera.pose, shot.variety);
            reveal = crate::reveal::view0_reveal(
                &mut estimator,
                p.filtered(),
                &views,
                &masks[0],
                p.rays(),
            );
        }
    }
    let view0 = features[0];
    let pairs: [_; CANDIDATES] = std::array::from_fn(|i| features[1 << i]);
    let all = features[VIEW_SETS - 1];
    Ok(PepperFeatures {
        pepper_id: shot.pepper_id,
        variety: shot.variety,
        class: shot.class,
        mature: shot.mature,
        validation: shot.split == Split::Validation,
        repetition: record_repetition(shot),
        view0,
        pairs,
        all,
        entropies,
        policy: Some(PolicyRecord {
            features,
            coloured,
            colour0,
        }),
        // The truth's, for the evaluation's occlusion bands only.
        visible_fraction: views[0].truth.as_ref().map(|t| t.visible_fraction),
        reveal,
    })
}
