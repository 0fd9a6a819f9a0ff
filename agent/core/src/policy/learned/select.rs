//! Choosing the next view by its expected saving, and the verdict (issue 10,
//! item 3).
//!
//! At each step, with the views taken so far merged and classified:
//!
//! 1. `q` = calibrated `P(mature)` of the merged views (the map of their view
//!    count); the verdict is the Bayes decision on `q` ([`super::verdict`]), right with
//!    probability `P_now` and costing `c` if wrong;
//! 2. for every *plan* `D` of one or two viewpoints not taken yet (within
//!    `max_extra_views`), the policy model predicts `P_after_D`, the
//!    probability that the verdict is right once `D` is added; its expected
//!    saving is `c * (P_after_D - P_now) - sum_{i in D} t_i * c_robot` (`t_i`
//!    the move time of the board's table, as eq. 7 counts it). Looking two
//!    views ahead matters: a confident view 0 that is wrong is rarely
//!    overturned by one more view, but often by two;
//! 3. the saving of candidate `j` is the best saving of the plans that start
//!    with `j` (a two-view plan starts with its view of the larger one-view
//!    saving, ties to the lower id); the `j` with the largest saving (ties:
//!    the lower id) is added when that saving is `> 0`; otherwise the verdict
//!    stands. After each view the plans are made again on the merged views.
//!
//! [`crate::policy::Rule`] calls [`Policy::step`] after each view, in the agent
//! and in the trainer's evaluation alike.

use super::calibration::Calibration;
use super::colour::ViewColour;
use super::model::{PolicyModel, Standing, ViewZero, inputs};
use super::verdict::{DecisionCosts, Verdict, bayes};
use crate::model::N_COMPONENTS;
use crate::policy::{MAX_VIEWS, ViewSet, has_view, view_count, with_view};
use crate::viewpoint::CANDIDATES;
use serde::{Deserialize, Serialize};

/// Most additional views a policy may take (all five candidates).
pub const MAX_EXTRA_VIEWS: u8 = CANDIDATES as u8;
/// The default `[decision] max_extra_views`.
pub const DEFAULT_MAX_EXTRA_VIEWS: u8 = 2;

/// The learned policy over borrowed calibration knots.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Policy<'a> {
    /// Calibration maps by view count (index `views - 1`).
    pub calibrations: [Calibration<&'a [f64]>; MAX_VIEWS],
    /// Model of the first additional view (state: view 0 alone).
    pub first: PolicyModel,
    /// Model of every further additional view.
    pub further: PolicyModel,
}

/// Why a policy is refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum PolicyError {
    /// A calibration map is bad.
    #[error("calibration of {views} view(s): {error}")]
    Calibration {
        /// The view count.
        views: usize,
        /// What is wrong.
        error: super::calibration::CalibrationError,
    },
    /// A model is bad.
    #[error("{which} model: {error}")]
    Model {
        /// `first` or `further`.
        which: &'static str,
        /// What is wrong.
        error: super::model::PolicyModelError,
    },
}

/// One candidate's best plan: its prediction and saving.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CandidateSaving {
    /// Viewpoint id 1..=5.
    pub id: u8,
    /// Predicted probability that the verdict is right after its best plan.
    pub p_after: f64,
    /// `t_j * c_robot` of this view alone, EUR.
    pub move_cost: f64,
    /// The best saving `c * (P_after - P_now) - plan move cost` of the plans
    /// starting with this view, EUR.
    pub saving: f64,
}

/// One decision step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Step {
    /// The Bayes verdict on the views merged so far.
    pub verdict: Verdict,
    /// Candidates considered (index `id - 1`; `None`: taken already, or no
    /// more views allowed).
    pub candidates: [Option<CandidateSaving>; CANDIDATES],
    /// The view to add next, if any saving is positive.
    pub next: Option<u8>,
}

impl Step {
    /// The largest expected saving of the candidates considered (positive or
    /// not), if any was.
    pub fn best_saving(&self) -> Option<f64> {
        self.candidates
            .iter()
            .flatten()
            .map(|c| c.saving)
            .reduce(f64::max)
    }
}

impl<'a> Policy<'a> {
    /// Checks every map and model.
    pub fn validate(&self) -> Result<(), PolicyError> {
        for (i, c) in self.calibrations.iter().enumerate() {
            c.validate().map_err(|error| PolicyError::Calibration {
                views: i + 1,
                error,
            })?;
        }
        self.first.validate().map_err(|error| PolicyError::Model {
            which: "first",
            error,
        })?;
        self.further.validate().map_err(|error| PolicyError::Model {
            which: "further",
            error,
        })
    }

    /// The calibration map of a view set.
    pub fn calibration(&self, views: ViewSet) -> &Calibration<&'a [f64]> {
        &self.calibrations[view_count(views) - 1]
    }

    /// Calibrated `P(mature)` of the votes on the merged views `views`, whose
    /// cloud has coloured share `coloured`.
    pub fn p_mature(&self, views: ViewSet, votes: [u32; 2], coloured: f64) -> f64 {
        self.calibration(views).p_mature(votes, coloured)
    }

    /// What the policy keeps of view 0: its codes, box entropies, colour
    /// statistics and calibrated `P(mature)` from its votes (and coloured share).
    pub fn view_zero(
        &self,
        codes: [i16; N_COMPONENTS],
        entropies: [f64; CANDIDATES],
        colour: ViewColour,
        votes: [u32; 2],
    ) -> ViewZero {
        ViewZero {
            codes,
            entropies,
            colour,
            p_mature: self.p_mature(0, votes, colour.coloured_share),
        }
    }

    /// One decision: the verdict on `now` and the next view worth adding.
    pub fn step(
        &self,
        v0: &ViewZero,
        now: &Standing,
        costs: &DecisionCosts,
        move_times: &[f64; CANDIDATES],
        max_extra_views: u8,
    ) -> Step {
        let verdict = bayes(now.p_mature, costs);
        let mut candidates: [Option<CandidateSaving>; CANDIDATES] = [None; CANDIDATES];
        let taken = view_count(now.views) - 1;
        let room = usize::from(max_extra_views.min(MAX_EXTRA_VIEWS)).saturating_sub(taken);
        let model = if now.views == 0 {
            &self.first
        } else {
            &self.further
        };
        let move_cost = |j: u8| move_times[usize::from(j) - 1] * costs.c_robot;
        let saving_of = |plan: ViewSet, len: usize, cost: f64| {
            let p = model.predict(now.views | plan, len, &inputs(v0, now, plan).to_array());
            (p, verdict.error_cost * (p - verdict.p_right) - cost)
        };
        let free = |j: u8| !has_view(now.views, j);
        if room >= 1 {
            for j in (1..=CANDIDATES as u8).filter(|&j| free(j)) {
                let (p_after, saving) = saving_of(with_view(0, j), 1, move_cost(j));
                candidates[usize::from(j) - 1] = Some(CandidateSaving {
                    id: j,
                    p_after,
                    move_cost: move_cost(j),
                    saving,
                });
            }
        }
        if room >= 2 {
            for a in (1..=CANDIDATES as u8).filter(|&a| free(a)) {
                for b in (a + 1..=CANDIDATES as u8).filter(|&b| free(b)) {
                    let plan = with_view(with_view(0, a), b);
                    let (p, saving) = saving_of(plan, 2, move_cost(a) + move_cost(b));
                    // The plan starts with the view that pays better alone.
                    let (sa, sb) = (
                        candidates[usize::from(a) - 1].map_or(f64::NEG_INFINITY, |c| c.saving),
                        candidates[usize::from(b) - 1].map_or(f64::NEG_INFINITY, |c| c.saving),
                    );
                    let first = if sb > sa { b } else { a };
                    if let Some(c) = candidates[usize::from(first) - 1].as_mut()
                        && saving > c.saving
                    {
                        c.saving = saving;
                        c.p_after = p;
                    }
                }
            }
        }
        let mut next: Option<(u8, f64)> = None;
        for c in candidates.iter().flatten() {
            if c.saving > 0.0 && next.is_none_or(|(_, best)| c.saving > best) {
                next = Some((c.id, c.saving));
            }
        }
        Step {
            verdict,
            candidates,
            next: next.map(|(j, _)| j),
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::policy::VIEW_SETS;
    use crate::policy::learned::model::{MAX_PLAN, N_INPUTS};

    /// A model whose prediction for target set T is sigmoid(intercept[T]).
    pub(crate) fn flat(intercept: [f64; VIEW_SETS]) -> PolicyModel {
        PolicyModel {
            mean: [0.0; N_INPUTS],
            scale: [1.0; N_INPUTS],
            intercept,
            weights: [[0.0; N_INPUTS]; MAX_PLAN],
        }
    }

    pub(crate) fn logit(p: f64) -> f64 {
        libm::log(p / (1.0 - p))
    }

    pub(crate) const COSTS: DecisionCosts = DecisionCosts {
        c_false_mature: 0.2,
        c_false_immature: 0.2,
        c_robot: 1e-3,
    };
    pub(crate) const T: [f64; CANDIDATES] = [5.0, 10.0, 10.0, 10.0, 5.0];

    pub(crate) fn policy() -> Policy<'static> {
        // First decision: {2} 0.95, {1} and {5} 0.8, {1, 5} 0.99, the rest 0.5.
        let mut first = [0.0; VIEW_SETS];
        first[0b00010] = logit(0.95);
        first[0b00001] = logit(0.8);
        first[0b10000] = logit(0.8);
        first[0b10001] = logit(0.99);
        // Further: any set with view 5 added 0.99, others 0.6.
        let further = core::array::from_fn(|t| {
            if t & 0b10000 != 0 {
                logit(0.99)
            } else {
                logit(0.6)
            }
        });
        Policy {
            calibrations: [Calibration::Identity; MAX_VIEWS],
            first: flat(first),
            further: flat(further),
        }
    }

    #[test]
    fn saving_by_hand_picks_the_best_plan() {
        let p = policy();
        let v0 = ViewZero::default();
        // P(mature) 0.7: verdict mature, right with 0.7, 0.2 EUR if wrong.
        let now = Standing {
            views: 0,
            p_mature: 0.7,
            coloured_share: 0.5,
        };
        // One view allowed: candidate 2 saves 0.2 (0.95 - 0.7) - 0.01 = 0.04;
        // 1: 0.2 (0.8 - 0.7) - 0.005 = 0.015; 3: 0.2 (0.5 - 0.7) - 0.01 = -0.05.
        let s = p.step(&v0, &now, &COSTS, &T, 1);
        assert!(s.verdict.mature);
        let c = s.candidates.map(|c| c.unwrap());
        assert!((c[1].saving - 0.04).abs() < 1e-12, "{c:?}");
        assert!((c[0].saving - 0.015).abs() < 1e-12);
        assert!((c[2].saving + 0.05).abs() < 1e-12);
        assert_eq!(s.next, Some(2));
        // Two views allowed: the plan {1, 5} saves 0.2 (0.99 - 0.7) - 0.01 =
        // 0.048 > 0.04 and starts with view 1 (a tie with 5 alone: lower id).
        let s = p.step(&v0, &now, &COSTS, &T, 2);
        let c1 = s.candidates[0].unwrap();
        assert!((c1.saving - 0.048).abs() < 1e-12, "{c1:?}");
        assert!((c1.p_after - 0.99).abs() < 1e-12);
        assert_eq!(s.next, Some(1));
        // No more views allowed: no candidates.
        let s = p.step(&v0, &now, &COSTS, &T, 0);
        assert_eq!(s.next, None);
        assert!(s.candidates.iter().all(Option::is_none));
        // A sure verdict: nothing pays.
        let sure = Standing {
            p_mature: 0.999,
            ..now
        };
        assert_eq!(p.step(&v0, &sure, &COSTS, &T, 2).next, None);
    }
}
