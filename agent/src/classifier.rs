//! Perception, classification and the economic decision of one pepper, over
//! buffers allocated once ([`PepperClassifier`]), and the same decision
//! without a link or camera ([`classify_offline`]), the reference the bench
//! tests compare the two-process runs against.

use std::sync::Arc;
use std::time::Instant;

use super::setup::{DecisionRule, Setup};
use crate::results::{Classified, FirstLook, LaterLook, Look, OfflineVerdict, ViewTimings};
use crate::target::cloud_offset_m;
use crate::visual::{self, VisualLog};
use pepper_core::camera::RgbdView;
use pepper_core::cloud::PepperCloudError;
use pepper_core::features::FeatureError;
use pepper_core::perception::{PerceptionError, ViewStats};
use pepper_core::policy::learned::colour;
use pepper_core::policy::{
    Costs, LearnedRule, Observation, PaperRule, Progress, Rule, ViewZeroSeen, ViewpointError,
};
use pepper_core::registration::RegistrationParams;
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
    #[error(transparent)]
    Viewpoint(#[from] ViewpointError),
    /// An additional view before the pepper's first.
    #[error("viewpoint {0} comes before viewpoint 0 of a pepper")]
    NoFirstView(u8),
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

/// How the classifier prices and segments (from the board profile).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClassifierConfig {
    /// Segmentation thresholds for the model's variety.
    pub segment: SegmentParams,
    /// Costs for the model's variety.
    pub costs: Costs,
    /// The board's move times `t_av` of viewpoints 1..=5, s.
    pub move_times: [f64; CANDIDATES],
    /// The rule that decides on additional views.
    pub rule: DecisionRule,
    /// How later views are registered to viewpoint 0 before they are merged.
    pub registration: RegistrationParams,
}

impl ClassifierConfig {
    /// The core's decision rule this configuration names, over `model`'s
    /// regression and `policy` (the model's policy section, borrowed), with
    /// views priced at `move_times` (s, viewpoints 1..=5: the board's
    /// [`ClassifierConfig::move_times`], or what the arm's moves take,
    /// `pepper_core::policy::move_times`).
    pub fn decision<'m>(
        &self,
        model: &ModelFile,
        policy: &'m Option<pepper_core::policy::learned::Policy<'m>>,
        move_times: [f64; CANDIDATES],
    ) -> Result<Rule<'m>, ClassifyError> {
        let paper = PaperRule {
            regression: model.model().regression(),
            costs: self.costs,
            move_times,
        };
        Ok(match self.rule {
            DecisionRule::Paper => Rule::Paper(paper),
            DecisionRule::Learned {
                costs,
                max_extra_views,
            } => Rule::Learned(LearnedRule {
                policy: policy.as_ref().ok_or(ClassifyError::NoPolicy)?,
                costs,
                max_extra_views,
                paper,
            }),
        })
    }
}

impl ClassifierConfig {
    /// The configuration a loaded setup implies.
    pub fn from_setup(setup: &Setup) -> Self {
        ClassifierConfig {
            segment: setup.segment_params(),
            costs: setup.costs(),
            move_times: setup.move_times(),
            rule: setup.decision_rule(),
            registration: setup.registration(),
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
    /// The rule's memory of the pepper in progress (none before its view 0).
    progress: Option<Progress>,
    /// The move times views are priced at, s (the board's unless
    /// [`PepperClassifier::price_moves`] said otherwise).
    move_times: [f64; CANDIDATES],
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
        let mut buffers = PerceptionBuffers::new(width, height)?;
        buffers.set_registration(config.registration);
        Ok(PepperClassifier {
            model,
            config,
            buffers,
            progress: None,
            move_times: config.move_times,
        })
    }

    /// Prices the views of the peppers that follow at `move_times` (s,
    /// viewpoints 1..=5) instead of the board's: `run` passes what the
    /// arm's moves take (`pepper_core::policy::MoveTimes::priced`) with each
    /// view. Set it before a pepper's view 0 and keep it for its later views:
    /// the learned policy's plan and the robot time it reports assume one
    /// price per viewpoint for the pepper.
    pub fn price_moves(&mut self, move_times: [f64; CANDIDATES]) {
        self.move_times = move_times;
    }

    /// The move times views are priced at, s.
    pub fn move_times(&self) -> [f64; CANDIDATES] {
        self.move_times
    }

    /// The segmentation mask of the last frame classified (`width *
    /// height`, 255 on pepper pixels).
    pub fn mask(&self) -> &[u8] {
        self.buffers.mask()
    }

    /// The filtered cloud of the views merged so far (base frame).
    pub fn merged(&self) -> &[pepper_core::voxel_grid::ColoredPoint] {
        self.buffers.filtered()
    }

    /// The model.
    pub fn model(&self) -> &ModelFile {
        &self.model
    }

    /// The configuration.
    pub fn config(&self) -> &ClassifierConfig {
        &self.config
    }

    fn look(&mut self, frame: &RgbdView<'_>) -> Result<Look, ClassifyError> {
        let params = self.config.segment;
        let model = self.model.model();
        // Once per camera: later frames compare the intrinsics and reuse the
        // table. A camera it cannot serve back-projects per pixel (same points).
        let _ = self.buffers.prepare_rays(&frame.camera.intrinsics);
        let mut p = self.buffers.perception();
        let t = Instant::now();
        let segment = p.segment(frame, &params)?;
        if segment.pixel_count == 0 {
            return Err(ClassifyError::NoPepper(
                "segmentation found no pepper pixels".into(),
            ));
        }
        let mut segment_ms = ms(t);
        // A later view is fitted to viewpoint 0 (when registration is on;
        // the first view sets the reference below).
        let t = Instant::now();
        let registration = p.register_last(frame)?;
        let register_ms = registration.map(|_| ms(t));
        let t = Instant::now();
        let points = p.merge_last(frame, registration.as_ref())?;
        segment_ms += ms(t);
        let view = ViewStats {
            segment,
            points,
            registration,
        };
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
                register_ms,
                features_ms,
                classify_ms,
            },
        })
    }

    /// A new pepper: forgets earlier views, classifies the initial view and
    /// decides on an extra view (the rule's [`Rule::first`]: eq. 1 and the
    /// next-best viewpoint, eq. 3, always; the learned policy's step too when
    /// it decides). `target` is the pepper the controller named (its centre,
    /// base frame), `None` for the pepper nearest the optical axis.
    pub fn first_view(
        &mut self,
        frame: &RgbdView<'_>,
        target: Option<[f32; 3]>,
    ) -> Result<FirstLook, ClassifyError> {
        self.buffers.perception().clear();
        self.progress = None;
        let look = self.look(frame)?;
        self.buffers.perception().set_reference(&frame.camera)?;
        let t = Instant::now();
        let entropies = self.buffers.perception().box_entropies(&frame.camera);
        let variety = self.model.parts().variety;
        let colour = colour::view_colour(self.buffers.filtered(), &frame.camera.pose, variety);
        let seen = Observation {
            votes: look.classification.votes,
            coloured_share: colour.coloured_share,
        };
        let view0 = ViewZeroSeen {
            codes: self.model.model().codes(&look.features),
            entropies,
            colour,
        };
        let policy = self.model.policy();
        let rule = self
            .config
            .decision(&self.model, &policy, self.move_times)?;
        let (first, progress) = rule.first(&seen, &view0);
        self.progress = Some(progress);
        let first = FirstLook {
            look,
            entropies,
            paper: first.paper,
            decided: first.decided,
            decide_ms: ms(t),
            target_offset_m: target.and_then(|t| cloud_offset_m(t, self.buffers.filtered())),
        };
        Ok(first)
    }

    /// Adds viewpoint `viewpoint` of the same pepper, classifies the merged
    /// cloud and decides again ([`Rule::next`]; the paper's rule takes no
    /// further view).
    pub fn add_view(
        &mut self,
        frame: &RgbdView<'_>,
        viewpoint: u8,
    ) -> Result<LaterLook, ClassifyError> {
        // Refused before the view is merged into the cloud.
        let mut progress = self
            .progress
            .clone()
            .ok_or(ClassifyError::NoFirstView(viewpoint))?;
        progress.check(viewpoint)?;
        let look = self.look(frame)?;
        let t = Instant::now();
        let variety = self.model.parts().variety;
        let seen = Observation {
            votes: look.classification.votes,
            coloured_share: colour::coloured_share(self.buffers.filtered(), variety),
        };
        let policy = self.model.policy();
        let rule = self
            .config
            .decision(&self.model, &policy, self.move_times)?;
        let decided = rule.next(&mut progress, viewpoint, &seen)?;
        self.progress = Some(progress);
        let later = LaterLook {
            look,
            decided,
            decide_ms: ms(t),
        };
        Ok(later)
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
/// reaches on the simulated board. `visual`, if given, is told of each view.
pub fn classify_offline<'v>(
    classifier: &mut PepperClassifier,
    source: &dyn DatasetSource,
    shot: &ShotLabel,
    mut visual: Option<&mut (dyn VisualLog + 'v)>,
) -> Result<OfflineVerdict, OfflineError> {
    let pepper_id = shot.pepper_id;
    let wrap = |viewpoint: u8| {
        move |source: ClassifyError| OfflineError::Classify {
            pepper_id,
            viewpoint,
            source,
        }
    };
    let v0 = source.load_view(shot, 0)?;
    let f0 = RgbdView {
        camera: v0.meta().camera(),
        rgb: &v0.rgb,
        depth: &v0.depth,
    };
    let first = classifier.first_view(&f0, None).map_err(wrap(0))?;
    if let Some(v) = visual.as_deref_mut() {
        visual::show(v, classifier, pepper_id, 0, &f0, Classified::First(&first));
    }
    let mut out = OfflineVerdict {
        pepper_id,
        mature: first.decided.mature,
        certainty: first.decided.certainty,
        viewpoints: vec![0],
        first,
        later: Vec::new(),
        registrations: Vec::new(),
    };
    let mut next = first.decided.next;
    while let Some(j) = next {
        let v = source.load_view(shot, j)?;
        let f = RgbdView {
            camera: v.meta().camera(),
            rgb: &v.rgb,
            depth: &v.depth,
        };
        let later = classifier.add_view(&f, j).map_err(wrap(j))?;
        if let Some(v) = visual.as_deref_mut() {
            visual::show(v, classifier, pepper_id, j, &f, Classified::Later(&later));
        }
        out.mature = later.decided.mature;
        out.certainty = later.decided.certainty;
        out.viewpoints.push(j);
        out.later.push(later.decided);
        out.registrations.extend(later.look.view.registration);
        next = later.decided.next;
    }
    Ok(out)
}
