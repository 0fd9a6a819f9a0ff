//! The decision layer: after each view of a pepper, the verdict the views so
//! far support and whether another view pays for its robot time, by one of
//! two rules ([`Rule`]):
//!
//! * [`paper`]: the paper's eq. 1 for the hue-entropy view (eq. 2-3), one
//!   extra view at most, the forest's majority as the verdict;
//! * [`learned`]: the learned, calibrated value-of-information policy: a
//!   calibrated `P(mature)`, the Bayes verdict with asymmetric costs, and the
//!   expected saving of every candidate plan of one or two views.
//!
//! Everything that decides calls it the same way: the agent after each
//! classified view ([`Rule::first`], then [`Rule::next`] per added view), the
//! trainer's evaluation and the Cortex-M example from their tables
//! ([`Rule::run`]). What a rule sees of a view is an [`Observation`]; what it
//! concluded, a [`Decided`]; what it keeps of a pepper between views, a
//! [`Progress`]. Both price a view by its move time, the board's `t_av` or
//! the estimate of what the arm's moves take ([`move_times`]), through
//! [`PaperRule::move_times`].

pub mod learned;
pub mod move_times;
pub mod paper;

pub use learned::{LearnedRule, LearnedStep};
pub use move_times::{MoveTimeSettings, MoveTimes};
pub use paper::{Costs, Eq1, PaperRule, PaperStep};

use crate::model::{Classification, N_COMPONENTS};
use crate::viewpoint::CANDIDATES;
use learned::colour::ViewColour;
use learned::model::{Standing, ViewZero};
use serde::Serialize;

/// A set of additional viewpoints as a bit mask: bit `i - 1` set = viewpoint
/// `i` (1..=5) taken. `0` is view 0 alone, `0b11111` all six views.
pub type ViewSet = u8;

/// Number of view sets (subsets of the five candidates).
pub const VIEW_SETS: usize = 1 << CANDIDATES;

/// Most views a cloud can merge (view 0 and the five candidates): the number of
/// calibration maps, one per view count.
pub const MAX_VIEWS: usize = CANDIDATES + 1;

/// The set with viewpoint `id` (1..=5) added.
pub const fn with_view(set: ViewSet, id: u8) -> ViewSet {
    set | (1 << (id - 1))
}

/// Whether viewpoint `id` (1..=5) is in `set`.
pub const fn has_view(set: ViewSet, id: u8) -> bool {
    set & (1 << (id - 1)) != 0
}

/// Views merged in `set` including view 0 (1..=6).
pub const fn view_count(set: ViewSet) -> usize {
    (set & 0b11111).count_ones() as usize + 1
}

/// The rule that decides on additional views.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rule<'a> {
    /// The paper's eq. 1 with the hue-entropy view.
    Paper(PaperRule),
    /// The learned value-of-information policy.
    Learned(LearnedRule<'a>),
}

/// What a rule sees of the views merged so far.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// The forest's votes `[immature, mature]` on the merged cloud.
    pub votes: [u32; 2],
    /// Coloured share of the merged cloud ([`learned::colour`]; the paper's
    /// rule does not read it).
    pub coloured_share: f64,
}

/// What a rule sees of view 0 beyond its [`Observation`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ViewZeroSeen {
    /// PCA codes of view 0's features.
    pub codes: [i16; N_COMPONENTS],
    /// Hue entropies of boxes 1..=5 (eq. 2).
    pub entropies: [f64; CANDIDATES],
    /// Colour statistics of view 0 and its boxes (its `coloured_share` is
    /// view 0's [`Observation::coloured_share`] where a cloud is at hand).
    pub colour: ViewColour,
}

/// What a rule concluded after a view.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Decided {
    /// The verdict on the views so far: the forest's majority (paper) or the
    /// Bayes decision on the calibrated `P(mature)` (learned).
    pub mature: bool,
    /// How sure: the share of trees for the winner (paper), or the calibrated
    /// probability that the verdict is right (learned).
    pub certainty: f64,
    /// The viewpoint to add next, if any.
    pub next: Option<u8>,
    /// What a verdict on these views reports of the decision.
    pub prices: Prices,
    /// The learned policy's step, when it decides.
    pub learned: Option<LearnedStep>,
}

/// What a `Verdict` reports of the decision (`expected_gain_eur` and
/// `cost_eur`, `docs/protocol.md`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Prices {
    /// The paper's rule: eq. 1's expected gain for the chosen view; the
    /// learned policy: the largest expected saving of its decision on view 0
    /// (0 when no view was open), EUR.
    pub expected_gain: f64,
    /// The paper's rule: eq. 1's move cost for the chosen view; the learned
    /// policy: the robot time of the views merged, `sum t_j c_robot`, EUR
    /// (never negative).
    pub cost: f64,
}

/// The decision on view 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FirstDecision {
    /// What the rule concluded.
    pub decided: Decided,
    /// Eq. 3 and eq. 1 on view 0, evaluated whichever rule decides (the
    /// decision log shows them beside the learned policy's step).
    pub paper: PaperStep,
}

/// What a rule keeps of a pepper between its views.
#[derive(Debug, Clone, PartialEq)]
pub struct Progress {
    views: ViewSet,
    /// The additional views in the order they were merged.
    added: heapless::Vec<u8, CANDIDATES>,
    /// What the learned policy kept of view 0 (unused by the paper's rule).
    view_zero: ViewZero,
    /// The prices of the decision on view 0.
    first: Prices,
}

impl Progress {
    /// The additional views merged so far.
    pub fn views(&self) -> ViewSet {
        self.views
    }

    /// The additional views in the order they were merged.
    pub fn added(&self) -> &[u8] {
        &self.added
    }

    /// Refuses a viewpoint that is not a candidate 1..=5 not merged yet.
    pub fn check(&self, viewpoint: u8) -> Result<(), ViewpointError> {
        if (1..=CANDIDATES as u8).contains(&viewpoint) && !has_view(self.views, viewpoint) {
            Ok(())
        } else {
            Err(ViewpointError(viewpoint))
        }
    }
}

/// A viewpoint that is not a candidate 1..=5 not merged yet for the pepper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("viewpoint {0} is not a candidate 1..=5 not yet merged for this pepper")]
pub struct ViewpointError(pub u8);

/// What a rule did with one pepper from view 0 to its verdict.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// The decision on view 0.
    pub first: FirstDecision,
    /// Views added, in order.
    pub added: heapless::Vec<u8, CANDIDATES>,
    /// The decision after the last view (its `next` is `None`).
    pub last: Decided,
    /// The views merged at the end.
    pub views: ViewSet,
}

impl Rule<'_> {
    /// `paper` or `learned`, as the board profile and the decision log name it.
    pub fn name(&self) -> &'static str {
        match self {
            Rule::Paper(_) => "paper",
            Rule::Learned(_) => "learned",
        }
    }

    /// The paper's rule: itself, or the one the learned policy is shown beside.
    pub fn paper(&self) -> &PaperRule {
        match self {
            Rule::Paper(paper) => paper,
            Rule::Learned(rule) => &rule.paper,
        }
    }

    /// The decision on view 0 of a new pepper.
    pub fn first(&self, seen: &Observation, view0: &ViewZeroSeen) -> (FirstDecision, Progress) {
        let forest = Classification::from_votes(seen.votes);
        let paper = self.paper().step(forest.certainty, &view0.entropies);
        let mut progress = Progress {
            views: 0,
            added: heapless::Vec::new(),
            view_zero: ViewZero::default(),
            first: Prices::default(),
        };
        let decided = match self {
            Rule::Paper(_) => Decided {
                mature: forest.mature,
                certainty: forest.certainty,
                next: paper.next(),
                prices: Prices {
                    expected_gain: paper.eq1.expected_gain,
                    cost: paper.eq1.move_cost,
                },
                learned: None,
            },
            Rule::Learned(rule) => {
                progress.view_zero =
                    rule.policy
                        .view_zero(view0.codes, view0.entropies, view0.colour, seen.votes);
                let now = Standing {
                    views: 0,
                    p_mature: rule.policy.p_mature(0, seen.votes, seen.coloured_share),
                    coloured_share: seen.coloured_share,
                };
                let mut decided = rule.decide(&progress.view_zero, &now, &[]);
                decided.prices.expected_gain = decided
                    .learned
                    .and_then(|l| l.step.best_saving())
                    .filter(|s| s.is_finite())
                    .unwrap_or(0.0);
                decided
            }
        };
        progress.first = decided.prices;
        (FirstDecision { decided, paper }, progress)
    }

    /// The decision after `viewpoint` (a candidate 1..=5 not merged yet,
    /// [`Progress::check`]) is merged into the pepper's cloud.
    pub fn next(
        &self,
        progress: &mut Progress,
        viewpoint: u8,
        seen: &Observation,
    ) -> Result<Decided, ViewpointError> {
        progress.check(viewpoint)?;
        Ok(self.merged(progress, viewpoint, seen))
    }

    /// [`Rule::next`] for a viewpoint known to be a new candidate.
    fn merged(&self, progress: &mut Progress, viewpoint: u8, seen: &Observation) -> Decided {
        progress.views = with_view(progress.views, viewpoint);
        // At most five distinct candidates: the push cannot fail.
        let _ = progress.added.push(viewpoint);
        match self {
            Rule::Paper(_) => {
                let forest = Classification::from_votes(seen.votes);
                Decided {
                    mature: forest.mature,
                    certainty: forest.certainty,
                    next: None,
                    prices: progress.first,
                    learned: None,
                }
            }
            Rule::Learned(rule) => {
                let views = progress.views;
                let now = Standing {
                    views,
                    p_mature: rule.policy.p_mature(views, seen.votes, seen.coloured_share),
                    coloured_share: seen.coloured_share,
                };
                let mut decided = rule.decide(&progress.view_zero, &now, &progress.added);
                decided.prices.expected_gain = progress.first.expected_gain;
                decided
            }
        }
    }

    /// Decides one pepper from view 0 to its verdict: `observe(views)` gives
    /// what the merged cloud of `views` shows (the trainer: its tables; the
    /// Cortex-M example: its compiled-in views); its error ends the run.
    pub fn run<E>(
        &self,
        seen: &Observation,
        view0: &ViewZeroSeen,
        mut observe: impl FnMut(ViewSet) -> Result<Observation, E>,
    ) -> Result<Episode, E> {
        let (first, mut progress) = self.first(seen, view0);
        let mut last = first.decided;
        // A rule names only candidates it has not taken.
        while let Some(j) = last.next {
            let seen = observe(with_view(progress.views, j))?;
            last = self.merged(&mut progress, j, &seen);
        }
        Ok(Episode {
            first,
            added: progress.added,
            last,
            views: progress.views,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Regression;
    use learned::select::tests::{COSTS, T, policy};

    #[test]
    fn view_sets_are_bit_masks() {
        assert_eq!(with_view(0, 1), 1);
        assert_eq!(with_view(0, 5), 16);
        assert_eq!(with_view(with_view(0, 2), 4), 0b01010);
        assert!(has_view(0b01010, 2) && has_view(0b01010, 4) && !has_view(0b01010, 3));
        assert_eq!(view_count(0), 1);
        assert_eq!(view_count(0b11111), 6);
        assert_eq!(VIEW_SETS, 32);
    }

    /// `p_adv = 0.5 + 0.5 p_class` at 1 EUR a pepper and 0.01 EUR/s.
    fn paper() -> PaperRule {
        PaperRule {
            regression: Regression {
                intercept: 0.5,
                slope: 0.5,
            },
            costs: Costs {
                c_pepper: 1.0,
                c_robot: 0.01,
            },
            move_times: T,
        }
    }

    static POLICY: std::sync::LazyLock<learned::Policy<'static>> = std::sync::LazyLock::new(policy);

    fn learned(max_extra_views: u8) -> Rule<'static> {
        Rule::Learned(LearnedRule {
            policy: &POLICY,
            costs: COSTS,
            max_extra_views,
            paper: paper(),
        })
    }

    /// View 0 with box 3 the most heterogeneous.
    fn view0() -> ViewZeroSeen {
        ViewZeroSeen {
            entropies: [0.1, 0.2, 0.9, 0.3, 0.0],
            ..ViewZeroSeen::default()
        }
    }

    const SEEN0: Observation = Observation {
        votes: [30, 70],
        coloured_share: 0.5,
    };

    #[test]
    fn the_paper_rule_adds_the_box_view_when_eq_1_fires_then_stops() {
        let rule = Rule::Paper(paper());
        // p_class 0.7 -> p_adv 0.85: gain 0.15 EUR > 10 s * 0.01 EUR/s.
        let mut asked = std::vec::Vec::new();
        let e: Result<Episode, ()> = rule.run(&SEEN0, &view0(), |views| {
            asked.push(views);
            Ok(Observation {
                votes: [60, 40],
                coloured_share: 0.0,
            })
        });
        let e = e.unwrap();
        assert_eq!(e.first.paper.viewpoint, 3);
        assert!((e.first.paper.eq1.expected_gain - 0.15).abs() < 1e-12);
        assert_eq!(e.first.decided.next, Some(3));
        assert!(e.first.decided.mature);
        assert_eq!(e.first.decided.certainty, 0.7);
        assert_eq!(asked, [0b00100]);
        assert_eq!(&e.added[..], &[3]);
        assert_eq!(e.views, 0b00100);
        // The verdict is the forest's majority on the merged views.
        assert!(!e.last.mature);
        assert_eq!(e.last.certainty, 0.6);
        assert_eq!(e.last.next, None);
        assert!(e.last.learned.is_none());
        // Prices: eq. 1's two sides for view 3, on view 0 and after it.
        let eq1 = e.first.paper.eq1;
        assert!((eq1.move_cost - 0.1).abs() < 1e-15);
        for d in [e.first.decided, e.last] {
            assert_eq!(d.prices.expected_gain, eq1.expected_gain);
            assert_eq!(d.prices.cost, eq1.move_cost);
        }
        // A sure view 0 takes no view: p_adv 0.995 - 0.99 is 0.005 EUR < 0.1.
        let sure = Observation {
            votes: [10, 990],
            ..SEEN0
        };
        let e: Result<Episode, ()> = rule.run(&sure, &view0(), |_| Err(()));
        let e = e.unwrap();
        assert!(e.added.is_empty() && e.last.mature && e.first.paper.next().is_none());
    }

    #[test]
    fn a_learned_run_takes_two_views_then_stops_at_the_limit() {
        let mut seen = std::vec::Vec::new();
        // View 0 votes 30/70 -> smoothed share 70.5/101.
        let e: Result<Episode, ()> = learned(2).run(&SEEN0, &view0(), |views| {
            seen.push(views);
            Ok(Observation {
                votes: [45, 55],
                coloured_share: 0.5,
            })
        });
        let e = e.unwrap();
        // Plan {1, 5} first: view 1; then, with 55.5/101 mature, view 5 (0.99).
        assert_eq!(&e.added[..], &[1, 5]);
        assert_eq!(seen, [0b00001, 0b10001]);
        assert_eq!(e.views, 0b10001);
        assert!(e.last.mature);
        let step = e.last.learned.unwrap();
        assert!((step.p_mature - 55.5 / 101.0).abs() < 1e-15);
        assert_eq!(step.step.verdict.p_mature, step.p_mature);
        assert_eq!(e.last.certainty, step.step.verdict.p_right);
        // Eq. 1 is evaluated on view 0 beside the policy, for the log.
        assert_eq!(e.first.paper, paper().step(0.7, &view0().entropies));
        // Prices: the best saving on view 0, plan {1, 5}: 0.2 (0.99 - 70.5 /
        // 101) - (5 + 5) s * 1e-3 EUR/s; the robot time of the views taken at
        // the board's 0.01 EUR/s: none on view 0 (+0, not -0), then 10 s.
        let best = 0.2 * (0.99 - 70.5 / 101.0) - 0.01;
        let p0 = e.first.decided.prices;
        assert!((p0.expected_gain - best).abs() < 1e-12, "{p0:?}");
        assert!(p0.cost == 0.0 && p0.cost.is_sign_positive());
        assert_eq!(e.last.prices.expected_gain, p0.expected_gain);
        assert!((e.last.prices.cost - 0.1).abs() < 1e-15);
        // With one view allowed the run stops after view 2.
        let e: Result<Episode, ()> = learned(1).run(&SEEN0, &view0(), |_| {
            Ok(Observation {
                votes: [80, 20],
                coloured_share: 0.1,
            })
        });
        let e = e.unwrap();
        assert_eq!(&e.added[..], &[2]);
        assert!(!e.last.mature);
        // An observation error ends the run.
        let e: Result<Episode, &str> = learned(2).run(&SEEN0, &view0(), |_| Err("camera"));
        assert_eq!(e, Err("camera"));
    }

    #[test]
    fn next_refuses_views_that_are_not_new_candidates() {
        for rule in [Rule::Paper(paper()), learned(2)] {
            let (_, mut progress) = rule.first(&SEEN0, &view0());
            for bad in [0, 6, 255] {
                assert_eq!(
                    rule.next(&mut progress, bad, &SEEN0),
                    Err(ViewpointError(bad))
                );
            }
            assert!(rule.next(&mut progress, 4, &SEEN0).is_ok());
            assert_eq!(progress.views(), 0b01000);
            assert_eq!(rule.next(&mut progress, 4, &SEEN0), Err(ViewpointError(4)));
            assert_eq!(progress.views(), 0b01000);
        }
        assert_eq!(Rule::Paper(paper()).name(), "paper");
        assert_eq!(learned(0).name(), "learned");
    }
}
