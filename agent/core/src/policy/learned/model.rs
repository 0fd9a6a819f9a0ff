//! The policy model (issue 10, item 3): the probability that the verdict is
//! right after adding the views of a *plan* `D` (one candidate viewpoint, or
//! two) to the views `S` taken so far, from what view 0 shows and where the
//! decision stands.
//!
//! For the target set `T = S + D` the model is a logistic regression on
//! [`N_INPUTS`] standardised inputs ([`Inputs`], from [`inputs`]):
//!
//! `P_after_T = sigmoid(intercept_T + sum_k w_{|D|,k} (x_k - mean_k) / scale_k)`
//!
//! with an intercept per target view set (the trainer builds it from one term
//! per viewpoint plus a shrunk per-set deviation) and one weight vector per plan
//! length. A policy has one model for the first decision (state: view 0 alone)
//! and one for the further ones.

use super::calibration::{logit, sigmoid};
use super::colour::ViewColour;
use crate::model::N_COMPONENTS;
use crate::policy::{VIEW_SETS, ViewSet, view_count};
use crate::viewpoint::CANDIDATES;
use serde::{Deserialize, Serialize};

/// Number of inputs of a policy model.
pub const N_INPUTS: usize = 17;

/// Longest plan (views added in one look-ahead).
pub const MAX_PLAN: usize = 2;

/// Defines [`Inputs`] and its names from one list, so that a name and its
/// value cannot drift apart.
macro_rules! inputs {
    ($($(#[doc = $doc:literal])+ $name:ident,)+) => {
        /// The inputs of a policy model for one plan, by name
        /// ([`Inputs::NAMES`] gives the order of [`Inputs::to_array`]).
        /// `_plan` inputs are means over the plan's viewpoints' boxes of view 0.
        #[derive(Debug, Clone, Copy, PartialEq, Default)]
        pub struct Inputs {
            $($(#[doc = $doc])+ pub $name: f64,)+
        }

        impl Inputs {
            /// The inputs' names in the model's order (`inspect` shows them).
            pub const NAMES: [&'static str; N_INPUTS] = [$(stringify!($name)),+];

            /// The values in the model's order.
            pub fn to_array(&self) -> [f64; N_INPUTS] {
                [$(self.$name),+]
            }
        }
    };
}

inputs! {
    /// Clipped logit of the calibrated `P(mature)` now.
    z_now,
    /// Its absolute value (how sure the verdict is).
    abs_z_now,
    /// Clipped logit of view 0's calibrated `P(mature)`.
    z_view0,
    /// Coloured share of the merged cloud, minus 0.5.
    coloured_now,
    /// Its absolute value.
    abs_coloured_now,
    /// Coloured share of view 0, minus 0.5.
    coloured_view0,
    /// Additional views taken so far.
    extra_views,
    /// Box hue entropy (eq. 2) over `ln 256`.
    entropy_plan,
    /// Box coloured share, minus 0.5.
    box_coloured_plan,
    /// Box coloured share minus view 0's.
    box_contrast_plan,
    /// Share of view 0's points in the box.
    box_share_plan,
    /// Box coloured share minus 0.5, signed towards the other verdict
    /// (positive when the box may flip it).
    toward_flip_plan,
    /// View 0's first PCA code over 32768.
    code_0,
    /// Second PCA code over 32768.
    code_1,
    /// Third PCA code over 32768.
    code_2,
    /// Fourth PCA code over 32768.
    code_3,
    /// Fifth PCA code over 32768.
    code_4,
}

/// Logits are clipped to `+-LOGIT_CLIP` before use.
pub const LOGIT_CLIP: f64 = 8.0;

/// What the policy knows about view 0 (computed once per pepper).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ViewZero {
    /// PCA codes of view 0.
    pub codes: [i16; N_COMPONENTS],
    /// Hue entropies of boxes 1..=5 (eq. 2).
    pub entropies: [f64; CANDIDATES],
    /// Colour statistics of view 0 and its boxes.
    pub colour: ViewColour,
    /// Calibrated `P(mature)` of view 0 alone.
    pub p_mature: f64,
}

/// Where the decision stands: the views merged and what they give.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Standing {
    /// Additional views taken.
    pub views: ViewSet,
    /// Calibrated `P(mature)` of the merged views.
    pub p_mature: f64,
    /// Coloured share of the merged cloud.
    pub coloured_share: f64,
}

/// Clipped logit of a probability.
pub fn clipped_logit(p: f64) -> f64 {
    let p = p.clamp(1e-9, 1.0 - 1e-9);
    logit(p).clamp(-LOGIT_CLIP, LOGIT_CLIP)
}

/// The inputs for adding the plan `plan` (a non-empty set of viewpoints not in
/// `now.views`).
pub fn inputs(v0: &ViewZero, now: &Standing, plan: ViewSet) -> Inputs {
    let z = clipped_logit(now.p_mature);
    let b = &v0.colour.boxes;
    let sign = if z > 0.0 { 1.0 } else { -1.0 };
    let codes = v0.codes.map(|c| f64::from(c) / 32768.0);
    let mut box_mean = [0.0; 5];
    let mut n = 0.0;
    for i in 0..CANDIDATES {
        if plan & (1 << i) != 0 {
            box_mean[0] += v0.entropies[i] / libm::log(256.0);
            box_mean[1] += b.coloured[i] - 0.5;
            box_mean[2] += b.coloured[i] - v0.colour.coloured_share;
            box_mean[3] += b.share[i];
            // Positive when the box is on the other side of the class boundary
            // than the current verdict: the view may flip it.
            box_mean[4] += -sign * (b.coloured[i] - 0.5);
            n += 1.0;
        }
    }
    if n > 0.0 {
        box_mean = box_mean.map(|x| x / n);
    }
    Inputs {
        z_now: z,
        abs_z_now: libm::fabs(z),
        z_view0: clipped_logit(v0.p_mature),
        coloured_now: now.coloured_share - 0.5,
        abs_coloured_now: libm::fabs(now.coloured_share - 0.5),
        coloured_view0: v0.colour.coloured_share - 0.5,
        extra_views: (view_count(now.views) - 1) as f64,
        entropy_plan: box_mean[0],
        box_coloured_plan: box_mean[1],
        box_contrast_plan: box_mean[2],
        box_share_plan: box_mean[3],
        toward_flip_plan: box_mean[4],
        code_0: codes[0],
        code_1: codes[1],
        code_2: codes[2],
        code_3: codes[3],
        code_4: codes[4],
    }
}

/// A logistic model with an intercept per target view set and a weight vector
/// per plan length, over standardised inputs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PolicyModel {
    /// Input means subtracted before scaling.
    pub mean: [f64; N_INPUTS],
    /// Input scales (> 0) divided by.
    pub scale: [f64; N_INPUTS],
    /// Intercept per target view set `T` (index: the [`ViewSet`] mask).
    pub intercept: [f64; VIEW_SETS],
    /// Weights per plan length (index `|D| - 1`).
    pub weights: [[f64; N_INPUTS]; MAX_PLAN],
}

/// Why a policy model is refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum PolicyModelError {
    /// A value is not finite (or a scale not > 0).
    #[error("{what}[{index}] = {value} is not finite{}", if *.what == "scale" { " and > 0" } else { "" })]
    Value {
        /// Which array.
        what: &'static str,
        /// Index in it (plan-length-major for weights).
        index: usize,
        /// The value found.
        value: f64,
    },
}

impl PolicyModel {
    /// Checks that every number is finite and every scale `> 0`.
    pub fn validate(&self) -> Result<(), PolicyModelError> {
        let bad = |what, index, value| Err(PolicyModelError::Value { what, index, value });
        for (k, &v) in self.mean.iter().enumerate() {
            if !v.is_finite() {
                return bad("mean", k, v);
            }
        }
        for (k, &v) in self.scale.iter().enumerate() {
            if !(v.is_finite() && v > 0.0) {
                return bad("scale", k, v);
            }
        }
        for (k, &v) in self.intercept.iter().enumerate() {
            if !v.is_finite() {
                return bad("intercept", k, v);
            }
        }
        for (j, w) in self.weights.iter().enumerate() {
            for (k, &v) in w.iter().enumerate() {
                if !v.is_finite() {
                    return bad("weights", j * N_INPUTS + k, v);
                }
            }
        }
        Ok(())
    }

    /// The standardised inputs.
    pub fn standardise(&self, x: &[f64; N_INPUTS]) -> [f64; N_INPUTS] {
        let mut out = [0.0; N_INPUTS];
        for k in 0..N_INPUTS {
            out[k] = (x[k] - self.mean[k]) / self.scale[k];
        }
        out
    }

    /// `P(right after reaching target set `target` with a plan of `plan_len`
    /// views)` for raw inputs `x`.
    pub fn predict(&self, target: ViewSet, plan_len: usize, x: &[f64; N_INPUTS]) -> f64 {
        let s = self.standardise(x);
        let w = &self.weights[plan_len.clamp(1, MAX_PLAN) - 1];
        let mut z = self.intercept[usize::from(target) % VIEW_SETS];
        for (w, v) in w.iter().zip(&s) {
            z += w * v;
        }
        sigmoid(z)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::learned::colour::BoxColour;

    fn v0() -> ViewZero {
        ViewZero {
            codes: [16384, -8192, 0, 0, 32767],
            entropies: [0.0, libm::log(256.0), 0.0, 0.0, 0.0],
            colour: ViewColour {
                coloured_share: 0.6,
                boxes: BoxColour {
                    coloured: [0.2, 0.9, 0.5, 0.5, 0.5],
                    share: [0.1, 0.2, 0.1, 0.1, 0.1],
                },
            },
            p_mature: 0.75,
        }
    }

    #[test]
    fn inputs_by_hand() {
        let now = Standing {
            views: 0,
            p_mature: 0.75,
            coloured_share: 0.6,
        };
        let i = inputs(&v0(), &now, 0b00001);
        assert_eq!(i.toward_flip_plan, i.to_array()[11]);
        let x = i.to_array();
        let z = 3f64.ln();
        assert!((x[0] - z).abs() < 1e-12 && (x[1] - z).abs() < 1e-12);
        assert!((x[2] - z).abs() < 1e-12);
        assert!((x[3] - 0.1).abs() < 1e-12 && (x[4] - 0.1).abs() < 1e-12);
        assert_eq!(x[6], 0.0);
        assert_eq!(x[7], 0.0);
        assert!((x[8] + 0.3).abs() < 1e-12);
        assert!((x[9] + 0.4).abs() < 1e-12);
        assert_eq!(x[10], 0.1);
        // Leaning mature, box 1 mostly green: towards a flip, +0.3.
        assert!((x[11] - 0.3).abs() < 1e-12);
        assert_eq!(&x[12..], &[0.5, -0.25, 0.0, 0.0, 32767.0 / 32768.0]);
        // A plan of boxes 1 and 2 averages them; two views taken so far.
        let x2 = inputs(
            &v0(),
            &Standing {
                views: 0b10100,
                ..now
            },
            0b00011,
        )
        .to_array();
        assert_eq!(x2[6], 2.0);
        assert!((x2[7] - 0.5).abs() < 1e-12);
        assert!((x2[8] - 0.05).abs() < 1e-12);
        assert!((x2[10] - 0.15).abs() < 1e-12);
        assert!((x2[11] + 0.05).abs() < 1e-12);
        // Clipping of certain logits.
        assert_eq!(clipped_logit(1.0), LOGIT_CLIP);
        assert_eq!(clipped_logit(0.0), -LOGIT_CLIP);
    }

    #[test]
    fn logistic_prediction_by_hand() {
        let mut m = PolicyModel {
            mean: [0.0; N_INPUTS],
            scale: [1.0; N_INPUTS],
            intercept: [0.0; VIEW_SETS],
            weights: [[0.0; N_INPUTS]; MAX_PLAN],
        };
        let mut x = [0.0; N_INPUTS];
        assert_eq!(m.predict(3, 2, &x), 0.5);
        // Target {1, 2}: intercept ln 3, two-view weight 2 on input 1 with
        // mean 1, scale 2: x_1 = 2 -> standardised 0.5 -> z = ln 3 + 1.
        m.intercept[3] = 3f64.ln();
        m.weights[1][1] = 2.0;
        m.mean[1] = 1.0;
        m.scale[1] = 2.0;
        x[1] = 2.0;
        let want = 1.0 / (1.0 + libm::exp(-(3f64.ln() + 1.0)));
        assert!((m.predict(3, 2, &x) - want).abs() < 1e-15);
        // One-view plans use the other weights: sigmoid(ln 3) = 0.75.
        assert!((m.predict(3, 1, &x) - 0.75).abs() < 1e-15);
        assert_eq!(m.predict(2, 1, &x), 0.5);
        m.validate().unwrap();
        m.scale[4] = 0.0;
        assert_eq!(
            m.validate(),
            Err(PolicyModelError::Value {
                what: "scale",
                index: 4,
                value: 0.0
            })
        );
    }
}
