//! The paper's rule (sections 2.2.3.2-2.2.3.3): after view 0, take the
//! viewpoint whose box of the cloud is most colour-heterogeneous (eq. 3 over
//! the hue entropies of eq. 2, [`crate::viewpoint::box_entropies`]), and only
//! when the expected gain in certainty, valued at the price of a pepper,
//! exceeds the cost of the robot time it takes (eq. 1):
//!
//! `(p_adv - p_class) * c_pepper > t_av * c_robot`
//!
//! * `p_class`: certainty of the classification from view 0 (share of trees
//!   agreeing, 0.5..=1 for two classes);
//! * `p_adv`: certainty expected after adding a viewpoint, predicted from
//!   `p_class` by the regression fitted at training time
//!   ([`crate::model::Regression`]);
//! * `c_pepper`: cost of misclassifying one pepper (its market price, EUR);
//! * `c_robot`: cost of one second of robot time (EUR/s);
//! * `t_av`: time to add the chosen viewpoint (s).
//!
//! One extra view at most; the verdict is the forest's majority on the views
//! merged. [`super::Rule::Paper`] runs it; this module holds its arithmetic.

use crate::model::Regression;
use crate::viewpoint::CANDIDATES;
use serde::{Deserialize, Serialize};

/// The paper's average cost of one second of robot operation, EUR/s
/// (section 2.2.3.2: EUR 75,000-100,000 robot, 20 h/day, 7-year payback).
pub const C_ROBOT_EUR_PER_S: f64 = 4.76e-4;
/// The paper's average 2019 price of a red sweet pepper, EUR per piece.
pub const C_PEPPER_RED_EUR: f64 = 0.196;
/// The paper's average 2019 price of a yellow sweet pepper, EUR per piece.
pub const C_PEPPER_YELLOW_EUR: f64 = 0.202;

/// Costs that price the paper's decision.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Costs {
    /// Cost of misclassifying one pepper, EUR.
    pub c_pepper: f64,
    /// Cost of one second of robot time, EUR/s.
    pub c_robot: f64,
}

/// The paper's rule: the `p_adv` regression, its costs and the move times.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperRule {
    /// `p_adv` from `p_class` (fitted by the trainer).
    pub regression: Regression,
    /// `c_pepper` and `c_robot`.
    pub costs: Costs,
    /// `t_av` of viewpoints 1..=5 (index `id - 1`), s.
    pub move_times: [f64; CANDIDATES],
}

/// Eq. 1 for the chosen viewpoint: its inputs and both sides, as the
/// decision log shows them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Eq1 {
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
    /// `expected_gain > move_cost` (strict, as eq. 1).
    pub add_view: bool,
}

impl Eq1 {
    /// Evaluates eq. 1 for one candidate viewpoint with move time `t_av`.
    pub fn evaluate(p_class: f64, p_adv: f64, costs: Costs, t_av: f64) -> Self {
        let expected_gain = (p_adv - p_class) * costs.c_pepper;
        let move_cost = t_av * costs.c_robot;
        Eq1 {
            p_class,
            p_adv,
            c_pepper: costs.c_pepper,
            c_robot: costs.c_robot,
            t_av,
            expected_gain,
            move_cost,
            add_view: expected_gain > move_cost,
        }
    }
}

/// What the paper's rule concluded on view 0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PaperStep {
    /// The next-best viewpoint (eq. 3).
    pub viewpoint: u8,
    /// Eq. 1 for it.
    pub eq1: Eq1,
}

impl PaperStep {
    /// The viewpoint to add, if eq. 1 fires.
    pub fn next(&self) -> Option<u8> {
        self.eq1.add_view.then_some(self.viewpoint)
    }
}

/// The viewpoint id (1..=5) with the highest entropy; ties go to the lowest
/// id (eq. 3). `entropies[i]` belongs to viewpoint `i + 1`.
pub fn next_best(entropies: &[f64; CANDIDATES]) -> u8 {
    let mut best = 0;
    for i in 1..CANDIDATES {
        if entropies[i] > entropies[best] {
            best = i;
        }
    }
    best as u8 + 1
}

impl PaperRule {
    /// Eq. 3 then eq. 1 on view 0's certainty `p_class` and box entropies.
    pub fn step(&self, p_class: f64, entropies: &[f64; CANDIDATES]) -> PaperStep {
        let viewpoint = next_best(entropies);
        let t_av = self.move_times[usize::from(viewpoint) - 1];
        PaperStep {
            viewpoint,
            eq1: Eq1::evaluate(p_class, self.regression.predict(p_class), self.costs, t_av),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PAPER: Costs = Costs {
        c_pepper: C_PEPPER_RED_EUR,
        c_robot: C_ROBOT_EUR_PER_S,
    };

    #[test]
    fn paper_costs_break_even_at_the_right_certainty_gap() {
        // A 6.5 s move costs 6.5 * 4.76e-4 = 3.094e-3 EUR; at 0.196 EUR a pepper
        // that pays for a certainty gain above 3.094e-3 / 0.196 = 0.015786.
        let move_cost: f64 = 6.5 * 4.76e-4;
        let gap = move_cost / 0.196;
        assert!((gap - 0.015_785_714).abs() < 1e-8);
        let above = Eq1::evaluate(0.60, 0.60 + gap + 1e-6, PAPER, 6.5);
        assert!(above.add_view);
        let below = Eq1::evaluate(0.60, 0.60 + gap - 1e-6, PAPER, 6.5);
        assert!(!below.add_view);
        assert!((above.move_cost - 3.094e-3).abs() < 1e-12);
    }

    #[test]
    fn certain_first_view_never_pays() {
        // p_adv below p_class (regression predicts no gain): never add a view,
        // whatever the move time.
        let d = Eq1::evaluate(0.98, 0.95, PAPER, 0.0);
        assert!(!d.add_view);
        assert!(d.expected_gain < 0.0);
    }

    #[test]
    fn equality_does_not_fire() {
        // Eq. 1 is strict: gain exactly equal to cost adds no view.
        let costs = Costs {
            c_pepper: 1.0,
            c_robot: 0.25,
        };
        let d = Eq1::evaluate(0.5, 0.75, costs, 1.0);
        assert_eq!(d.expected_gain, d.move_cost);
        assert!(!d.add_view);
    }

    #[test]
    fn argmax_prefers_the_lowest_id_on_ties() {
        assert_eq!(next_best(&[0.1, 0.5, 0.5, 0.2, 0.0]), 2);
        assert_eq!(next_best(&[0.0; 5]), 1);
        assert_eq!(next_best(&[0.0, 0.0, 0.0, 0.0, 3.0]), 5);
    }

    #[test]
    fn the_rule_takes_the_most_heterogeneous_box_when_eq_1_fires() {
        // p_class 0.6 -> p_adv 0.8; gain 0.2 * 1 EUR; viewpoint 2 (highest
        // entropy) costs 2 s * 0.05 = 0.1 EUR -> fires; at 0.15 EUR/s it does not.
        let mut rule = PaperRule {
            regression: Regression {
                intercept: 0.5,
                slope: 0.5,
            },
            costs: Costs {
                c_pepper: 1.0,
                c_robot: 0.05,
            },
            move_times: [1.0, 2.0, 3.0, 4.0, 5.0],
        };
        let ent = [0.1, 0.9, 0.3, 0.2, 0.0];
        let s = rule.step(0.6, &ent);
        assert_eq!(s.viewpoint, 2);
        assert!(s.eq1.add_view);
        assert_eq!(s.next(), Some(2));
        assert!((s.eq1.expected_gain - 0.2).abs() < 1e-12);
        assert!((s.eq1.p_adv - 0.8).abs() < 1e-12);
        assert_eq!(s.eq1.t_av, 2.0);
        rule.costs.c_robot = 0.15;
        let s = rule.step(0.6, &ent);
        assert_eq!((s.viewpoint, s.next()), (2, None));
    }

    #[test]
    fn all_viewpoint_sensing_cost_matches_table_4() {
        // Paper Table 4: 54 red peppers x 44.08 s x 4.76e-4 EUR/s = EUR 1.13.
        let total = 54.0 * 44.08 * C_ROBOT_EUR_PER_S;
        assert!((total - 1.133).abs() < 5e-4, "{total}");
    }
}
