//! What the classifier concluded, per view and per pepper: the one set of
//! result types that the classifier ([`crate::classifier`]) produces and the
//! conversation ([`crate::serve`]), the decision log ([`crate::log`]) and the
//! visual log ([`crate::visual`]) consume. It depends on nothing else of the
//! agent.

use serde::Serialize;

use pepper_core::cloud::CloudSummary;
use pepper_core::features::Features;
use pepper_core::model::Classification;
use pepper_core::perception::ViewStats;
use pepper_core::policy::{Decided, LearnedStep, PaperStep};
use pepper_core::registration::Registration;
use pepper_core::viewpoint::CANDIDATES;

/// Milliseconds spent in each stage of one view.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct ViewTimings {
    /// Segmentation and back-projection into the voxel grid.
    pub segment_ms: f64,
    /// Registration of a later view to viewpoint 0 (none when registration
    /// is off and for the first view).
    pub register_ms: Option<f64>,
    /// Outlier removal and the 12 features.
    pub features_ms: f64,
    /// PCA and forest vote.
    pub classify_ms: f64,
}

/// What the views so far say.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Look {
    /// The forest's vote on the merged cloud.
    pub classification: Classification,
    /// The 12 features of the merged cloud.
    pub features: Features,
    /// What the last view contributed.
    pub view: ViewStats,
    /// The merged cloud.
    pub cloud: CloudSummary,
    /// Stage times of the last view.
    pub timings: ViewTimings,
}

/// The initial view's classification and the decision on an extra view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FirstLook {
    /// The classification from viewpoint 0.
    pub look: Look,
    /// Hue entropies of boxes 1..=5 (eq. 2).
    pub entropies: [f64; CANDIDATES],
    /// The next-best viewpoint (eq. 3) and eq. 1 for it (evaluated whichever
    /// rule decides, for the log).
    pub paper: PaperStep,
    /// What the deciding rule concluded.
    pub decided: Decided,
    /// Milliseconds for the entropies and the decision.
    pub decide_ms: f64,
    /// With a named target: its distance from the centroid of the view-0
    /// cloud, m (a few cm when the segmented pepper is the one named).
    pub target_offset_m: Option<f64>,
}

/// An additional view merged into the cloud, and the decision after it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaterLook {
    /// The classification of the merged cloud.
    pub look: Look,
    /// What the deciding rule concluded.
    pub decided: Decided,
    /// Milliseconds for the decision.
    pub decide_ms: f64,
}

/// A verdict reached without the link (`classify_offline`).
#[derive(Debug, Clone, PartialEq)]
pub struct OfflineVerdict {
    /// The pepper.
    pub pepper_id: u32,
    /// Mature.
    pub mature: bool,
    /// Certainty of the final decision ([`Decided::certainty`]).
    pub certainty: f64,
    /// Viewpoints used, in the order taken: `[0]`, `[0, j]`, `[0, j, k]`, ...
    pub viewpoints: Vec<u8>,
    /// The decision on viewpoint 0.
    pub first: FirstLook,
    /// The decision after each additional view, in order.
    pub later: Vec<Decided>,
    /// Each additional view's registration to viewpoint 0, in order (empty
    /// when registration is off).
    pub registrations: Vec<Registration>,
}

impl OfflineVerdict {
    /// The learned policy's steps, one per view, when it decided.
    pub fn learned_steps(&self) -> Vec<LearnedStep> {
        std::iter::once(&self.first.decided)
            .chain(&self.later)
            .filter_map(|d| d.learned)
            .collect()
    }
}

/// A view just classified, as the visual log is told of it.
#[derive(Debug, Clone, Copy)]
pub enum Classified<'a> {
    /// Viewpoint 0 of a pepper.
    First(&'a FirstLook),
    /// An additional view merged into the pepper's cloud.
    Later(&'a LaterLook),
}

impl Classified<'_> {
    /// What the views so far say.
    pub fn look(&self) -> &Look {
        match self {
            Classified::First(f) => &f.look,
            Classified::Later(l) => &l.look,
        }
    }

    /// The decision after this view.
    pub fn decided(&self) -> &Decided {
        match self {
            Classified::First(f) => &f.decided,
            Classified::Later(l) => &l.decided,
        }
    }
}
