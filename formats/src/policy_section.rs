//! The learned policy as owned data (std): the model file's policy section
//! (format version 2, `docs/model-format.md`) and the trainer's fitted policy
//! per fold. [`PolicySection::policy`] borrows it as the core's
//! [`pepper_core::policy::Policy`].

use pepper_core::policy::calibration::{Calibration, CalibrationError};
use pepper_core::policy::select::MAX_EXTRA_VIEWS;
use pepper_core::policy::{DecisionCosts, MAX_VIEWS, Policy, PolicyError, PolicyModel};
use serde::{Deserialize, Serialize};

/// A calibration map, owned.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum CalibrationMap {
    /// No calibration.
    Identity,
    /// `sigmoid(a logit(s) + b)`.
    Platt {
        /// Slope.
        a: f64,
        /// Offset.
        b: f64,
    },
    /// Piecewise linear through knots.
    Isotonic {
        /// Positions.
        x: Vec<f64>,
        /// Values.
        y: Vec<f64>,
    },
    /// `sigmoid(a logit(s) + b + c (coloured - 0.5))`.
    PlattColour {
        /// Slope.
        a: f64,
        /// Offset.
        b: f64,
        /// Coloured-share slope.
        c: f64,
    },
}

impl CalibrationMap {
    /// The borrowed form.
    pub fn borrow(&self) -> Calibration<'_> {
        match self {
            CalibrationMap::Identity => Calibration::Identity,
            CalibrationMap::Platt { a, b } => Calibration::Platt { a: *a, b: *b },
            CalibrationMap::PlattColour { a, b, c } => Calibration::PlattColour {
                a: *a,
                b: *b,
                c: *c,
            },
            CalibrationMap::Isotonic { x, y } => Calibration::Isotonic { x, y },
        }
    }
    /// Checks the map.
    pub fn validate(&self) -> Result<(), CalibrationError> {
        self.borrow().validate()
    }
    /// A short description for `inspect`.
    pub fn describe(&self) -> String {
        match self {
            CalibrationMap::Identity => "identity (vote share)".into(),
            CalibrationMap::Platt { a, b } => format!("Platt sigmoid({a:.4} logit(s) + {b:.4})"),
            CalibrationMap::PlattColour { a, b, c } => format!(
                "Platt with coloured share k: sigmoid({a:.4} logit(s) + {b:.4} + {c:.4} (k - 0.5))"
            ),
            CalibrationMap::Isotonic { x, y } => {
                let pts: Vec<String> = x
                    .iter()
                    .zip(y)
                    .map(|(x, y)| format!("{x:.3}->{y:.3}"))
                    .collect();
                format!("isotonic, {} knots: {}", x.len(), pts.join(" "))
            }
        }
    }
}

/// How a verdict is reached and priced: the cost semantics the policy was
/// fitted and evaluated with.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CostSemantics {
    /// The costs (EUR, EUR/s).
    pub costs: DecisionCosts,
    /// `[decision] max_extra_views` the policy was evaluated with (0..=5).
    pub max_extra_views: u8,
}

/// The learned policy, owned.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicySection {
    /// Calibration maps of `P(mature)` by view count 1..=6.
    pub calibrations: [CalibrationMap; MAX_VIEWS],
    /// The first extra view's model.
    pub first: PolicyModel,
    /// Every further extra view's model.
    pub further: PolicyModel,
    /// Cost semantics.
    pub semantics: CostSemantics,
}

/// Why a policy section is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PolicySectionError {
    /// A map or model is bad.
    #[error("policy: {0}")]
    Policy(#[from] PolicyError),
    /// A cost is not finite and > 0.
    #[error("policy: costs: {0}")]
    Cost(#[from] pepper_core::policy::CostError),
    /// `max_extra_views` above 5.
    #[error("policy: max_extra_views is {0}, expected 0..={MAX_EXTRA_VIEWS}")]
    MaxExtraViews(u8),
}

impl PolicySection {
    /// The borrowed policy.
    pub fn policy(&self) -> Policy<'_> {
        Policy {
            calibrations: core::array::from_fn(|i| self.calibrations[i].borrow()),
            first: self.first,
            further: self.further,
        }
    }
    /// Checks maps, models and cost semantics.
    pub fn validate(&self) -> Result<(), PolicySectionError> {
        self.policy().validate()?;
        self.semantics.costs.validate()?;
        if self.semantics.max_extra_views > MAX_EXTRA_VIEWS {
            return Err(PolicySectionError::MaxExtraViews(
                self.semantics.max_extra_views,
            ));
        }
        Ok(())
    }
}
