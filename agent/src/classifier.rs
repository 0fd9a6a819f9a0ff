//! Perception, classification and the economic decision of one pepper, over
//! buffers allocated once ([`PepperClassifier`]), and the same decision
//! without a link or camera ([`classify_offline`]), the reference the bench
//! tests compare the two-process runs against.

use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;

use super::capture::CapturedFrame;
use super::setup::{DecisionRule, Setup};
use super::visual::{ViewSeen, VisualLog};
use pepper_core::decision::Costs;
use pepper_core::features::FeatureError;
use pepper_core::features::Features;
use pepper_core::model::{Classification, dynamic_decision};
use pepper_core::perception::{PerceptionError, ViewStats};
use pepper_core::cloud::{CloudSummary, PepperCloudError};
use pepper_core::policy::model::Standing;
use pepper_core::policy::{
    DecisionCosts, Policy, Step, ViewSet, ViewZero, colour, has_view, with_view,
};
use pepper_core::segment::SegmentParams;
use pepper_core::viewpoint::CANDIDATES;
use pepper_formats::buffers::PerceptionBuffers;
use pepper_formats::dataset::{DatasetError, DatasetSource, ShotLabel};
use pepper_formats::model_file::ModelFile;

/// Why a view could not be classified.
#[derive(Debug, thiserror::Error)]
pub enum ClassifyError {
    /// Segmentation found no pepper pixels, or the cloud had no points left.
    #[error("no pepper found in the view ({0})")]
    NoPepper(String),
    /// Perception failed otherwise (bad frame, buffer sizes).
    #[error(transparent)]
    Perception(PerceptionError),
    /// The learned rule was configured but the model has no policy section.
    #[error("the decision rule is the learned policy but the model file has no policy section")]
    NoPolicy,
    /// An additional view that is not a candidate (1..=5) or was merged already.
    #[error("viewpoint {0} is not a candidate 1..=5 not yet merged for this pepper")]
    Viewpoint(u8),
}

impl From<PerceptionError> for ClassifyError {
    fn from(e: PerceptionError) -> Self {
        match e {
            PerceptionError::Cloud(PepperCloudError::Features(FeatureError::EmptyCloud)) => {
                ClassifyError::NoPepper(e.to_string())
            }
            e => ClassifyError::Perception(e),
        }
    }
}

/// Milliseconds spent in each stage of one view.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct ViewTimings {
    /// Segmentation and back-projection into the voxel grid.
    pub segment_ms: f64,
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

/// The inputs and outcome of eq. 1 for the chosen viewpoint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RuleInputs {
    /// Certainty from the initial view.
    pub p_class: f64,
    /// Predicted certainty with the extra view.
    pub p_adv: f64,
    /// Cost of misclassifying a pepper, EUR.
    pub c_pepper: f64,
    /// Cost of a second of robot time, EUR/s.
    pub c_robot: f64,
    /// Time to add the chosen viewpoint, s.
    pub t_av: f64,
    /// `(p_adv - p_class) * c_pepper`, EUR.
    pub expected_gain: f64,
    /// `t_av * c_robot`, EUR.
    pub move_cost: f64,
    /// Eq. 1 fired.
    pub add_view: bool,
}

/// The initial view's classification and the decision on an extra view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FirstLook {
    /// The classification from viewpoint 0.
    pub look: Look,
    /// Hue entropies of boxes 1..=5 (eq. 2).
    pub entropies: [f64; CANDIDATES],
    /// The next-best viewpoint (eq. 3).
    pub viewpoint: u8,
    /// Eq. 1 for it (computed whichever rule decides, for the log).
    pub rule: RuleInputs,
    /// What the deciding rule concluded.
    pub decided: Decided,
    /// Milliseconds for the entropies and the decision.
    pub decide_ms: f64,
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

/// The verdict the views so far support and what to do next.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decided {
    /// The verdict: the forest's majority (paper) or the Bayes decision on the
    /// calibrated `P(mature)` (learned).
    pub mature: bool,
    /// How sure: the share of trees for the winner (paper), or the calibrated
    /// probability that the verdict is right (learned).
    pub certainty: f64,
    /// The viewpoint to add next, if any.
    pub next: Option<u8>,
    /// The learned policy's step, when it decides.
    pub learned: Option<LearnedStep>,
}

/// One step of the learned policy (issue 10): the calibrated state and the
/// expected saving of every candidate view.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LearnedStep {
    /// The merged views as a bit mask of viewpoints 1..=5.
    pub views: ViewSet,
    /// Calibrated `P(mature)` of the merged views.
    pub p_mature: f64,
    /// Coloured share of the merged cloud.
    pub coloured_share: f64,
    /// The verdict and the candidates' savings.
    pub step: Step,
}

/// How the classifier prices and segments (from the board profile).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClassifierConfig {
    /// Segmentation thresholds for the model's variety.
    pub segment: SegmentParams,
    /// Costs for the model's variety.
    pub costs: Costs,
    /// Move times `t_av` of viewpoints 1..=5, s.
    pub move_times: [f64; CANDIDATES],
    /// The rule that decides on additional views.
    pub rule: DecisionRule,
}

impl ClassifierConfig {
    /// The configuration a loaded setup implies.
    pub fn from_setup(setup: &Setup) -> Self {
        ClassifierConfig {
            segment: setup.segment_params(),
            costs: setup.costs(),
            move_times: setup.move_times(),
            rule: setup.decision_rule(),
        }
    }
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

/// Perception + model for one pepper at a time, over memory allocated once.
pub struct PepperClassifier {
    model: Arc<ModelFile>,
    config: ClassifierConfig,
    buffers: PerceptionBuffers,
    /// The learned policy's memory of the pepper in progress: what it kept of
    /// view 0 and the views merged since.
    learned: Option<(ViewZero, ViewSet)>,
    /// The visual log, when one was asked for, and the pepper it is told of.
    visual: Option<(Box<dyn VisualLog>, u32)>,
}

impl PepperClassifier {
    /// A classifier for `width x height` frames. The perception buffers are
    /// about a megabyte: call this on a thread with a large stack in debug
    /// builds.
    pub fn new(
        model: Arc<ModelFile>,
        config: ClassifierConfig,
        width: u32,
        height: u32,
    ) -> Result<Self, PerceptionError> {
        Ok(PepperClassifier {
            model,
            config,
            buffers: PerceptionBuffers::new(width, height)?,
            learned: None,
            visual: None,
        })
    }

    /// Sends every view classified from now on to `visual` (`--rerun`).
    pub fn set_visual_log(&mut self, visual: Box<dyn VisualLog>) {
        self.visual = Some((visual, 0));
    }

    /// Names the pepper the next views belong to, for the visual log (no-op
    /// without one).
    pub fn visual_pepper(&mut self, pepper_id: u32) {
        if let Some((_, id)) = &mut self.visual {
            *id = pepper_id;
        }
    }

    /// Hands one classified view to the visual log, if there is one.
    fn show(
        &mut self,
        frame: &CapturedFrame<'_>,
        viewpoint: u8,
        look: &Look,
        first: Option<&FirstLook>,
        decided: &Decided,
    ) {
        let Some((visual, pepper_id)) = &mut self.visual else {
            return;
        };
        visual.view(&ViewSeen {
            pepper_id: *pepper_id,
            viewpoint,
            frame,
            mask: self.buffers.mask(),
            merged: self.buffers.filtered(),
            look,
            first,
            decided,
        });
    }

    /// The model.
    pub fn model(&self) -> &ModelFile {
        &self.model
    }

    /// The configuration.
    pub fn config(&self) -> &ClassifierConfig {
        &self.config
    }

    fn look(&mut self, frame: &CapturedFrame<'_>) -> Result<Look, ClassifyError> {
        let params = self.config.segment;
        let model = self.model.model();
        // Once per camera: later frames compare the intrinsics and reuse the
        // table. A camera it cannot serve back-projects per pixel (same points).
        let _ = self.buffers.prepare_rays(&frame.camera.intrinsics);
        let mut p = self.buffers.perception();
        let t = Instant::now();
        let view = p.add_view(&frame.camera, frame.rgb, frame.depth, &params)?;
        let segment_ms = ms(t);
        if view.segment.pixel_count == 0 {
            return Err(ClassifyError::NoPepper(
                "segmentation found no pepper pixels".into(),
            ));
        }
        let t = Instant::now();
        let d = p.describe()?;
        let features_ms = ms(t);
        let t = Instant::now();
        let classification = model.classify(&d.features);
        let classify_ms = ms(t);
        Ok(Look {
            classification,
            features: d.features,
            view,
            cloud: d.cloud,
            timings: ViewTimings {
                segment_ms,
                features_ms,
                classify_ms,
            },
        })
    }

    /// A new pepper: forgets earlier views, classifies the initial view and
    /// decides on an extra view (eq. 1 and the next-best viewpoint, eq. 3,
    /// always; the learned policy's step too when it decides).
    pub fn first_view(&mut self, frame: &CapturedFrame<'_>) -> Result<FirstLook, ClassifyError> {
        self.buffers.perception().clear();
        self.learned = None;
        let look = self.look(frame)?;
        let t = Instant::now();
        let entropies = self.buffers.perception().box_entropies(&frame.camera);
        let model = self.model.model();
        let p_class = look.classification.certainty;
        let costs = self.config.costs;
        let (viewpoint, d) = dynamic_decision(
            p_class,
            model.regression(),
            &entropies,
            &self.config.move_times,
            costs,
        );
        let rule = RuleInputs {
            p_class,
            p_adv: model.regression().predict(p_class),
            c_pepper: costs.c_pepper,
            c_robot: costs.c_robot,
            t_av: self.config.move_times[usize::from(viewpoint) - 1],
            expected_gain: d.expected_gain,
            move_cost: d.move_cost,
            add_view: d.add_view,
        };
        let decided = match self.config.rule {
            DecisionRule::Paper => Decided {
                mature: look.classification.mature,
                certainty: p_class,
                next: d.add_view.then_some(viewpoint),
                learned: None,
            },
            DecisionRule::Learned {
                costs,
                max_extra_views,
            } => {
                let variety = self.model.parts().variety;
                let colour =
                    colour::view_colour(self.buffers.filtered(), &frame.camera.pose, variety);
                let policy = self.model.policy().ok_or(ClassifyError::NoPolicy)?;
                let v0 = policy.view_zero(
                    model.codes(&look.features),
                    entropies,
                    colour,
                    look.classification.votes,
                );
                self.learned = Some((v0, 0));
                let now = Standing {
                    views: 0,
                    p_mature: v0.p_mature,
                    coloured_share: colour.coloured_share,
                };
                learned_decision(&policy, &v0, &now, &costs, &self.config, max_extra_views)
            }
        };
        let first = FirstLook {
            look,
            entropies,
            viewpoint,
            rule,
            decided,
            decide_ms: ms(t),
        };
        if self.visual.is_some() {
            self.show(frame, 0, &first.look, Some(&first), &first.decided);
        }
        Ok(first)
    }

    /// Adds viewpoint `viewpoint` of the same pepper, classifies the merged
    /// cloud and decides again (the paper's rule takes no further view).
    pub fn add_view(
        &mut self,
        frame: &CapturedFrame<'_>,
        viewpoint: u8,
    ) -> Result<LaterLook, ClassifyError> {
        let learned = match (self.config.rule, self.learned) {
            (DecisionRule::Learned { .. }, Some((v0, views))) => {
                if !(1..=CANDIDATES as u8).contains(&viewpoint) || has_view(views, viewpoint) {
                    return Err(ClassifyError::Viewpoint(viewpoint));
                }
                Some((v0, with_view(views, viewpoint)))
            }
            _ => None,
        };
        let look = self.look(frame)?;
        let t = Instant::now();
        let decided = match (self.config.rule, learned) {
            (
                DecisionRule::Learned {
                    costs,
                    max_extra_views,
                },
                Some((v0, views)),
            ) => {
                let variety = self.model.parts().variety;
                let coloured = colour::coloured_share(self.buffers.filtered(), variety);
                let policy = self.model.policy().ok_or(ClassifyError::NoPolicy)?;
                let p_mature = policy.p_mature(views, look.classification.votes, coloured);
                self.learned = Some((v0, views));
                let now = Standing {
                    views,
                    p_mature,
                    coloured_share: coloured,
                };
                learned_decision(&policy, &v0, &now, &costs, &self.config, max_extra_views)
            }
            _ => Decided {
                mature: look.classification.mature,
                certainty: look.classification.certainty,
                next: None,
                learned: None,
            },
        };
        let later = LaterLook {
            look,
            decided,
            decide_ms: ms(t),
        };
        if self.visual.is_some() {
            self.show(frame, viewpoint, &later.look, None, &later.decided);
        }
        Ok(later)
    }
}

/// The learned policy's step on the merged views of `now`.
fn learned_decision(
    policy: &Policy<'_>,
    v0: &ViewZero,
    now: &Standing,
    costs: &DecisionCosts,
    config: &ClassifierConfig,
    max_extra_views: u8,
) -> Decided {
    let step = policy.step(v0, now, costs, &config.move_times, max_extra_views);
    Decided {
        mature: step.verdict.mature,
        certainty: step.verdict.p_right,
        next: step.next,
        learned: Some(LearnedStep {
            views: now.views,
            p_mature: now.p_mature,
            coloured_share: now.coloured_share,
            step,
        }),
    }
}

/// A verdict reached without the link ([`classify_offline`]).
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

/// Why [`classify_offline`] failed.
#[derive(Debug, thiserror::Error)]
pub enum OfflineError {
    /// A view could not be loaded.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// A view could not be classified.
    #[error("pepper {pepper_id}, viewpoint {viewpoint}: {source}")]
    Classify {
        /// The pepper.
        pepper_id: u32,
        /// The viewpoint.
        viewpoint: u8,
        /// Why.
        source: ClassifyError,
    },
}

/// The agent's decision on one shot of a dataset, without link or camera:
/// viewpoint 0, then every view the deciding rule asks for, as `run` takes
/// them. Views pass through their JSON metadata (`View::meta().camera()`)
/// exactly as a spooled frame does, so the result is the one the agent
/// reaches on the simulated board.
pub fn classify_offline(
    classifier: &mut PepperClassifier,
    source: &dyn DatasetSource,
    shot: &ShotLabel,
) -> Result<OfflineVerdict, OfflineError> {
    let pepper_id = shot.pepper_id;
    let wrap = |viewpoint: u8| {
        move |source: ClassifyError| OfflineError::Classify {
            pepper_id,
            viewpoint,
            source,
        }
    };
    classifier.visual_pepper(pepper_id);
    let v0 = source.load_view(shot, 0)?;
    let f0 = CapturedFrame {
        camera: v0.meta().camera(),
        rgb: &v0.rgb,
        depth: &v0.depth,
    };
    let first = classifier.first_view(&f0).map_err(wrap(0))?;
    let mut out = OfflineVerdict {
        pepper_id,
        mature: first.decided.mature,
        certainty: first.decided.certainty,
        viewpoints: vec![0],
        first,
        later: Vec::new(),
    };
    let mut next = first.decided.next;
    while let Some(j) = next {
        let v = source.load_view(shot, j)?;
        let f = CapturedFrame {
            camera: v.meta().camera(),
            rgb: &v.rgb,
            depth: &v.depth,
        };
        let later = classifier.add_view(&f, j).map_err(wrap(j))?;
        out.mature = later.decided.mature;
        out.certainty = later.decided.certainty;
        out.viewpoints.push(j);
        out.later.push(later.decided);
        next = later.decided.next;
    }
    Ok(out)
}
