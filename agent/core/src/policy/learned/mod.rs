//! The learned, calibrated value-of-information policy (issue 10), one of the
//! two rules of [`super::Rule`].
//!
//! The paper's rule ([`super::paper`]) predicts a regression to the mean of
//! *certainty*; this policy predicts the gain in *accuracy* and prices it:
//!
//! 1. the forest's vote share on the views taken so far becomes a calibrated
//!    `P(mature)` ([`calibration`], one map per number of views);
//! 2. the verdict is the Bayes decision on it with asymmetric costs
//!    ([`verdict`]);
//! 3. for every viewpoint not taken yet a small learned model ([`model`])
//!    predicts from what view 0 shows (PCA codes, box entropies, box colour
//!    statistics, [`colour`]) and the current state the probability that the
//!    verdict after adding it is right; the expected saving
//!    `c * (P_after_i - P_now) - t_i * c_robot` picks the next view, taken only
//!    when positive, at most `max_extra_views` times ([`select`]).
//!
//! Everything is `no_std`, allocation-free and works on borrowed slices, so the
//! agent runs it per frame; the trainer's `learned` evaluation runs the same
//! [`super::Rule::run`], so what `pepper-train evaluate` measures is what the
//! agent does.

pub mod calibration;
pub mod colour;
pub mod model;
pub mod select;
pub mod verdict;

pub use calibration::Calibration;
pub use colour::{BoxColour, ViewColour};
pub use model::{PolicyModel, ViewZero};
pub use select::{CandidateSaving, Policy, PolicyError, Step};
pub use verdict::{CostError, DecisionCosts, Verdict};

use super::paper::PaperRule;
use super::{Decided, Prices, ViewSet};
use model::Standing;
use serde::Serialize;

/// The learned policy as a rule: the fitted policy, its costs and view limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearnedRule<'a> {
    /// Calibration maps and models (from the model file's policy section).
    pub policy: &'a Policy<'a>,
    /// The two error costs and the robot time's.
    pub costs: DecisionCosts,
    /// Most additional views, 0..=5.
    pub max_extra_views: u8,
    /// The paper's rule at the board's costs: its move times price the
    /// policy's views too, and its eq. 1 is shown beside the policy on view 0.
    pub paper: PaperRule,
}

/// One step of the learned policy: the calibrated state and the expected
/// saving of every candidate view.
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

impl LearnedRule<'_> {
    /// The policy's step where the pepper stands: the Bayes verdict and the
    /// next view worth adding, `added` the views merged in order (the caller
    /// sets `prices.expected_gain`).
    pub(super) fn decide(&self, view_zero: &ViewZero, now: &Standing, added: &[u8]) -> Decided {
        let step = self.policy.step(
            view_zero,
            now,
            &self.costs,
            &self.paper.move_times,
            self.max_extra_views,
        );
        // Folded from +0.0: an empty f64 sum is -0.0, and a cost is never
        // negative, not even on the wire.
        let robot_time = added
            .iter()
            .map(|&j| self.paper.move_times[usize::from(j) - 1] * self.paper.costs.c_robot)
            .fold(0.0, |sum, c| sum + c);
        Decided {
            mature: step.verdict.mature,
            certainty: step.verdict.p_right,
            next: step.next,
            prices: Prices {
                expected_gain: 0.0,
                cost: robot_time,
            },
            learned: Some(LearnedStep {
                views: now.views,
                p_mature: now.p_mature,
                coloured_share: now.coloured_share,
                step,
            }),
        }
    }
}
