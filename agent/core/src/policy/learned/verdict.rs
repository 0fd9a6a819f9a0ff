//! The verdict as a Bayes decision with asymmetric costs (issue 10, item 4).
//!
//! Harvesting an immature pepper (a *false mature*) loses it: `c_false_mature`.
//! Leaving a mature one (a *false immature*) costs less, it is picked on a later
//! pass: `c_false_immature`. Both default to the paper's `c_pepper`, which
//! gives the paper's cost (eq. 7) unchanged. With `q = P(mature)` calibrated:
//!
//! * verdict mature iff `c_false_mature * (1 - q) < c_false_immature * q`
//!   (an exact tie is immature, as the forest's vote);
//! * its risk (expected misclassification cost) is the smaller side;
//! * `p_right` is the probability that the verdict is right.

use crate::policy::paper::Costs;

/// Costs that price the policy's decisions, EUR and EUR/s.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DecisionCosts {
    /// An immature pepper called mature (harvested, lost), EUR.
    pub c_false_mature: f64,
    /// A mature pepper called immature (left for a later pass), EUR.
    pub c_false_immature: f64,
    /// One second of robot time, EUR/s.
    pub c_robot: f64,
}

/// A cost that is not finite and `> 0`.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("{key} = {value}: a cost must be finite and > 0")]
pub struct CostError {
    /// The cost's name (`c_false_mature`, `c_false_immature`, `c_robot`).
    pub key: &'static str,
    /// The value found.
    pub value: f64,
}

impl DecisionCosts {
    /// Both errors at the paper's `c_pepper`.
    pub fn symmetric(costs: Costs) -> Self {
        DecisionCosts {
            c_false_mature: costs.c_pepper,
            c_false_immature: costs.c_pepper,
            c_robot: costs.c_robot,
        }
    }

    /// Refuses a cost that is not finite and `> 0`, naming it.
    pub fn validate(&self) -> Result<(), CostError> {
        for (key, value) in [
            ("c_false_mature", self.c_false_mature),
            ("c_false_immature", self.c_false_immature),
            ("c_robot", self.c_robot),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(CostError { key, value });
            }
        }
        Ok(())
    }

    /// The cost of getting a pepper wrong when its truth is `mature`.
    pub fn error_cost(&self, truth_mature: bool) -> f64 {
        if truth_mature {
            self.c_false_immature
        } else {
            self.c_false_mature
        }
    }
}

/// A Bayes verdict.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Verdict {
    /// Called mature.
    pub mature: bool,
    /// Calibrated `P(mature)` it was based on.
    pub p_mature: f64,
    /// Probability that the verdict is right.
    pub p_right: f64,
    /// Expected misclassification cost of the verdict, EUR.
    pub risk: f64,
    /// What the verdict costs if wrong, EUR.
    pub error_cost: f64,
}

/// The Bayes verdict on a calibrated `P(mature)`.
///
/// Both costs zero (the limit of a price sweep) decide as equal costs.
pub fn bayes(p_mature: f64, costs: &DecisionCosts) -> Verdict {
    let q = p_mature;
    let call_mature = costs.c_false_mature * (1.0 - q);
    let call_immature = costs.c_false_immature * q;
    let mature = if costs.c_false_mature + costs.c_false_immature > 0.0 {
        call_mature < call_immature
    } else {
        1.0 - q < q
    };
    if mature {
        Verdict {
            mature,
            p_mature: q,
            p_right: q,
            risk: call_mature,
            error_cost: costs.c_false_mature,
        }
    } else {
        Verdict {
            mature,
            p_mature: q,
            p_right: 1.0 - q,
            risk: call_immature,
            error_cost: costs.c_false_immature,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn costs(fm: f64, fi: f64) -> DecisionCosts {
        DecisionCosts {
            c_false_mature: fm,
            c_false_immature: fi,
            c_robot: 4.76e-4,
        }
    }

    #[test]
    fn symmetric_costs_threshold_at_one_half() {
        let c = DecisionCosts::symmetric(Costs {
            c_pepper: 0.196,
            c_robot: 4.76e-4,
        });
        assert_eq!(c, costs(0.196, 0.196));
        let v = bayes(0.7, &c);
        assert!(v.mature);
        assert!((v.p_right - 0.7).abs() < 1e-15);
        assert!((v.risk - 0.3 * 0.196).abs() < 1e-15);
        assert!(!bayes(0.3, &c).mature);
        // A tie is immature, as the forest's vote.
        assert!(!bayes(0.5, &c).mature);
        // Zero costs (a sweep's limit) decide as equal costs, at no risk.
        let zero = costs(0.0, 0.0);
        assert!(bayes(0.6, &zero).mature && !bayes(0.4, &zero).mature);
        assert_eq!(bayes(0.6, &zero).risk, 0.0);
    }

    #[test]
    fn asymmetric_costs_move_the_threshold() {
        // Losing an immature pepper costs 3x leaving a mature one: mature iff
        // 3 (1 - q) < q, i.e. q > 0.75.
        let c = costs(0.6, 0.2);
        assert!(!bayes(0.74, &c).mature);
        assert!(bayes(0.76, &c).mature);
        let v = bayes(0.74, &c);
        assert!((v.risk - 0.74 * 0.2).abs() < 1e-15);
        assert_eq!(v.error_cost, 0.2);
        assert_eq!(c.error_cost(false), 0.6);
    }

    #[test]
    fn costs_must_be_finite_and_positive() {
        assert!(costs(0.2, 0.2).validate().is_ok());
        let e = costs(0.0, 0.2).validate().unwrap_err();
        assert_eq!(e.key, "c_false_mature");
        let e = costs(0.2, f64::INFINITY).validate().unwrap_err();
        assert_eq!(e.key, "c_false_immature");
        let mut c = costs(0.2, 0.2);
        c.c_robot = -1.0;
        assert_eq!(c.validate().unwrap_err().key, "c_robot");
        assert_eq!(
            std::format!("{}", costs(f64::NAN, 1.0).validate().unwrap_err()),
            "c_false_mature = NaN: a cost must be finite and > 0"
        );
    }
}
