//! The learned policy as owned data (std): the model file's policy section
//! (format version 2, `docs/model-format.md`) and the trainer's fitted policy
//! per fold. [`PolicySection::policy`] borrows it as the core's
//! [`pepper_core::policy::learned::Policy`].

use pepper_core::policy::MAX_VIEWS;
use pepper_core::policy::learned::calibration::Calibration;
use pepper_core::policy::learned::select::MAX_EXTRA_VIEWS;
use pepper_core::policy::learned::{CostError, DecisionCosts, Policy, PolicyError, PolicyModel};
use serde::{Deserialize, Serialize};

/// A calibration map with owned knots, as the policy section stores it.
pub type CalibrationMap = Calibration<Vec<f64>>;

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
    Cost(#[from] CostError),
    /// `max_extra_views` above 5.
    #[error("policy: max_extra_views is {0}, expected 0..={MAX_EXTRA_VIEWS}")]
    MaxExtraViews(u8),
}

impl PolicySection {
    /// The borrowed policy.
    pub fn policy(&self) -> Policy<'_> {
        Policy {
            calibrations: core::array::from_fn(|i| self.calibrations[i].borrowed()),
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
