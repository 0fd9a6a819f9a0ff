//! The trainer and evaluator behind `pepper-train`: per-pepper feature
//! records, PCA, a random forest grown on the agent's fixed-point codes, the
//! `p_adv` regression, the `.pcm` export, and the paper's evaluation
//! (leave-one-out, Tables 3-5, Figures 8-9).

pub mod cart;
pub mod evaluate;
pub mod extract;
pub mod feature_cache;
pub mod forest_train;
pub mod metrics;
pub mod occlusion;
pub mod pca_fit;
pub mod policy_fit;
pub mod pool;
pub mod records;
pub mod repeatability;
pub mod report;
#[cfg(feature = "rerun")]
pub mod rerun_eval;
pub mod reveal;
pub mod sensitivity;
pub mod synth;
pub mod train;
pub mod transfer;

#[cfg(test)]
mod policy_tests;
#[cfg(test)]
mod tests;
