//! Model inference (paper section 2.2.3.1): the fixed-point PCA projection of the
//! 12 colour features to 5 `i16` codes, the random forest vote over those codes,
//! and the linear regression that predicts `p_adv` from `p_class` (which the
//! paper's rule, [`crate::policy::paper`], uses).
//!
//! Everything here is `no_std` and allocation-free. The forest borrows its
//! 4-byte nodes ([`packed`]) straight from a `.pcm` file's bytes ([`file`](mod@file)):
//! the `std` runtime's loaded buffer, or a microcontroller's flash.
//!
//! The trainer (`model-export`) calls the same [`Pca::project`] routine when it
//! grows the trees, and the trees split on the `i16` codes themselves, so the
//! exported forest gives exactly the votes the trainer saw, on any target.

pub mod file;
mod forest;
pub mod packed;
mod pca;
mod regression;

pub use file::TrainingInfo;
pub use forest::{Child, Classification, ForestError, MAX_TREE_NODES, Node, NodeForest};
pub use packed::{Forest, MAX_PACKED_TREE_NODES, NODE_BYTES};
pub use pca::{
    FEATURE_FRAC_BITS, MAX_SHIFT, Pca, PcaError, project_quantised, quantise_feature,
    quantise_features, round_shift,
};
pub use regression::Regression;

use crate::Variety;
use crate::viewpoint::CANDIDATES;
use serde::{Deserialize, Serialize};

/// The conventions string written by the trainer by default: the feature order
/// and the hue convention of [`crate::features`]. A runtime must refuse a model
/// whose conventions differ from those of its feature extractor.
pub use crate::features::CONVENTIONS as DEFAULT_CONVENTIONS;
/// Number of colour features per pepper (3 channels x 4 statistics).
pub use crate::features::FEATURE_COUNT as N_FEATURES;
/// The feature order the model expects (see [`crate::features`]).
pub use crate::features::FEATURE_NAMES;
/// Number of principal components the classifier works on.
pub const N_COMPONENTS: usize = 5;

/// Move time of one candidate additional viewpoint, as trained for.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ViewpointTime {
    /// Viewpoint id, 1..=5 (paper Figure 4).
    pub id: u8,
    /// Time to add this viewpoint, seconds (`t_av` of eq. 1).
    pub t_av: f64,
}

/// Why a set of model parts does not form a model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// The viewpoint table must hold ids 1..=5 in order.
    #[error("viewpoint table entry {index} has id {id}, expected {}", index + 1)]
    ViewpointId {
        /// Position in the table.
        index: usize,
        /// The id found there.
        id: u8,
    },
    /// A move time is negative or not finite.
    #[error("viewpoint {id} has move time {t_av} s, expected a finite value >= 0")]
    MoveTime {
        /// Viewpoint id.
        id: u8,
        /// The bad time.
        t_av: f64,
    },
    /// The regression coefficients are not finite.
    #[error("regression coefficients ({intercept}, {slope}) are not finite")]
    Regression {
        /// Intercept found.
        intercept: f64,
        /// Slope found.
        slope: f64,
    },
}

/// A borrowed, validated model: everything the agent needs to classify a pepper
/// and decide on an additional viewpoint.
#[derive(Debug, Clone, Copy)]
pub struct Model<'a> {
    variety: Variety,
    conventions: &'a str,
    pca: Pca,
    forest: Forest<'a>,
    regression: Regression,
    viewpoints: [ViewpointTime; CANDIDATES],
}

impl<'a> Model<'a> {
    /// Bundles validated parts; checks the viewpoint table (ids 1..=5 in order,
    /// finite non-negative times) and the regression (finite coefficients).
    pub fn new(
        variety: Variety,
        conventions: &'a str,
        pca: Pca,
        forest: Forest<'a>,
        regression: Regression,
        viewpoints: [ViewpointTime; CANDIDATES],
    ) -> Result<Self, ModelError> {
        for (index, v) in viewpoints.iter().enumerate() {
            if usize::from(v.id) != index + 1 {
                return Err(ModelError::ViewpointId { index, id: v.id });
            }
            if !(v.t_av.is_finite() && v.t_av >= 0.0) {
                return Err(ModelError::MoveTime {
                    id: v.id,
                    t_av: v.t_av,
                });
            }
        }
        if !(regression.intercept.is_finite() && regression.slope.is_finite()) {
            return Err(ModelError::Regression {
                intercept: regression.intercept,
                slope: regression.slope,
            });
        }
        Ok(Self::from_validated(
            variety,
            conventions,
            pca,
            forest,
            regression,
            viewpoints,
        ))
    }

    /// Bundles parts that [`Model::new`] accepted before (a loaded model
    /// file keeps its checked parts and lends a `Model` over them per use).
    pub fn from_validated(
        variety: Variety,
        conventions: &'a str,
        pca: Pca,
        forest: Forest<'a>,
        regression: Regression,
        viewpoints: [ViewpointTime; CANDIDATES],
    ) -> Self {
        Model {
            variety,
            conventions,
            pca,
            forest,
            regression,
            viewpoints,
        }
    }

    /// The variety the model was trained for.
    pub fn variety(&self) -> Variety {
        self.variety
    }
    /// The feature and hue conventions the model was trained with.
    pub fn conventions(&self) -> &'a str {
        self.conventions
    }
    /// The quantised PCA.
    pub fn pca(&self) -> &Pca {
        &self.pca
    }
    /// The forest.
    pub fn forest(&self) -> &Forest<'a> {
        &self.forest
    }
    /// The `p_adv` regression.
    pub fn regression(&self) -> Regression {
        self.regression
    }
    /// The viewpoint table (ids 1..=5 in order).
    pub fn viewpoints(&self) -> &[ViewpointTime; CANDIDATES] {
        &self.viewpoints
    }
    /// Move times indexed by `id - 1`.
    pub fn move_times(&self) -> [f64; CANDIDATES] {
        self.viewpoints.map(|v| v.t_av)
    }
    /// Move time of viewpoint `id` (1..=5), `None` for another id.
    pub fn t_av(&self, id: u8) -> Option<f64> {
        let i = usize::from(id).checked_sub(1)?;
        self.viewpoints.get(i).map(|v| v.t_av)
    }

    /// The PCA codes of one feature vector.
    pub fn codes(&self, features: &[f64; N_FEATURES]) -> [i16; N_COMPONENTS] {
        self.pca.project(features)
    }

    /// Classifies one feature vector (one viewpoint or a merged cloud).
    pub fn classify(&self, features: &[f64; N_FEATURES]) -> Classification {
        self.forest.classify(&self.codes(features))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> [ViewpointTime; CANDIDATES] {
        [1, 2, 3, 4, 5].map(|id| ViewpointTime {
            id,
            t_av: f64::from(id),
        })
    }

    #[test]
    fn model_classifies_end_to_end() {
        // PCA: component 0 = hue_mean (weight 1.0), others zero.
        let mut w = [[0i32; N_FEATURES]; N_COMPONENTS];
        w[0][0] = 1 << 10; // 1.0 at shift 30 with 20 feature fraction bits
        let pca = Pca::new([0; N_FEATURES], w, [30; N_COMPONENTS]).unwrap();
        // One stump: hue_mean <= 50 -> mature (a red pepper's hue is low).
        let nodes = packed::pack_node(packed::PackedNode {
            feature: 0,
            threshold: 50,
            link: 0b01, // left leaf mature, right leaf immature
        });
        let starts = 0u32.to_le_bytes();
        let forest = Forest::new(&nodes, &starts).unwrap();
        let reg = Regression {
            intercept: 0.5,
            slope: 0.5,
        };
        let m = Model::new(Variety::Red, DEFAULT_CONVENTIONS, pca, forest, reg, table()).unwrap();
        let mut f = [0.0; N_FEATURES];
        f[0] = 20.0;
        assert_eq!(m.codes(&f), [20, 0, 0, 0, 0]);
        let c = m.classify(&f);
        assert!(c.mature);
        assert_eq!(c.votes, [0, 1]);
        f[0] = 50.6;
        assert!(!m.classify(&f).mature);
        assert_eq!(m.t_av(3), Some(3.0));
        assert_eq!(m.t_av(0), None);
        assert_eq!(m.t_av(6), None);
    }

    #[test]
    fn model_rejects_bad_viewpoint_tables() {
        let pca = Pca::new([0; N_FEATURES], [[0; N_FEATURES]; N_COMPONENTS], [0; 5]).unwrap();
        let nodes = packed::pack_node(packed::PackedNode {
            feature: 0,
            threshold: 0,
            link: 0b11,
        });
        let starts = 0u32.to_le_bytes();
        let forest = Forest::new(&nodes, &starts).unwrap();
        let reg = Regression {
            intercept: 0.0,
            slope: 1.0,
        };
        let mut t = table();
        t.swap(0, 1);
        assert_eq!(
            Model::new(Variety::Red, "x", pca, forest, reg, t).unwrap_err(),
            ModelError::ViewpointId { index: 0, id: 2 }
        );
        let mut t = table();
        t[4].t_av = f64::NAN;
        assert!(matches!(
            Model::new(Variety::Red, "x", pca, forest, reg, t),
            Err(ModelError::MoveTime { id: 5, .. })
        ));
        let bad = Regression {
            intercept: f64::INFINITY,
            slope: 1.0,
        };
        assert!(matches!(
            Model::new(Variety::Red, "x", pca, forest, bad, table()),
            Err(ModelError::Regression { .. })
        ));
    }
}
