//! The training pipeline for one variety: 7 rows per pepper, PCA, quantised
//! codes, the forest, and the `p_adv` regression on out-of-bag certainties.

use crate::cart::Codes;
use crate::forest_train::{self, ForestParams, TrainSet, TrainedForest};
use crate::pca_fit::{self, PcaFit};
use crate::policy_fit::{self, PolicyOptions, PolicyRecordVotes};
use crate::records::{Combination, Features, PepperFeatures};
use anyhow::{Result, bail};
use indicatif::ProgressBar;
use pepper_core::Variety;
use pepper_core::model::{Classification, Regression, ViewpointTime};
use pepper_core::policy::VIEW_SETS;
use pepper_core::viewpoint::CANDIDATES;
use pepper_formats::forest_table::ForestTable;
use pepper_formats::model_file::{ModelFile, ModelParts, TrainingInfo};
use pepper_formats::policy_section::PolicySection;
use std::sync::Arc;

/// Training hyper-parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrainParams {
    /// Trees (paper: 1000).
    pub n_trees: usize,
    /// Components per split (paper: red 1, yellow 2).
    pub m_try: usize,
    /// Seed.
    pub seed: u64,
    /// Class weight of immature rows in the forest (1: the paper's),
    /// [`ForestParams::immature_weight`].
    pub immature_weight: u32,
}

impl TrainParams {
    /// The paper's settings for a variety (section 2.2.3.1), seed 1.
    pub fn paper(variety: Variety) -> Self {
        TrainParams {
            n_trees: 1000,
            m_try: match variety {
                Variety::Red => 1,
                Variety::Yellow => 2,
            },
            seed: 1,
            immature_weight: 1,
        }
    }
}

/// A trained model, trainer side.
#[derive(Debug, Clone)]
pub struct Trained {
    /// The PCA.
    pub pca: PcaFit,
    /// The forest.
    pub forest: TrainedForest,
    /// The `p_adv` regression.
    pub regression: Regression,
    /// Training peppers.
    pub n_peppers: usize,
    /// Training rows.
    pub n_rows: usize,
    /// Pairs the regression was fitted on.
    pub n_regression_pairs: usize,
    /// Parameters used.
    pub params: TrainParams,
    /// The learned policy, fitted on out-of-bag records (when the records
    /// have every view set and a policy was asked for).
    pub policy: Option<Arc<PolicySection>>,
}

/// Least-squares line `y = a + b x` through `pairs`; a zero-variance `x`
/// gives the flat line through the mean of `y`.
pub fn fit_regression(pairs: &[(f64, f64)]) -> Result<Regression> {
    if pairs.is_empty() {
        bail!("no out-of-bag pairs to fit the p_adv regression");
    }
    let n = pairs.len() as f64;
    let mx = pairs.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pairs.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = pairs.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pairs.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let slope = if sxx > 1e-15 { sxy / sxx } else { 0.0 };
    Ok(Regression {
        intercept: my - slope * mx,
        slope,
    })
}

/// Trains on `peppers` (all their 7 rows). Uses the current rayon pool;
/// `progress` advances per tree. No policy.
pub fn train(
    peppers: &[&PepperFeatures],
    params: TrainParams,
    progress: Option<&ProgressBar>,
) -> Result<Trained> {
    train_with_policy(peppers, params, None, progress)
}

/// [`train`], then, with `policy` options and every pepper's view sets, the
/// learned policy on the forest's out-of-bag votes ([`policy_fit`]).
pub fn train_with_policy(
    peppers: &[&PepperFeatures],
    params: TrainParams,
    policy: Option<&PolicyOptions>,
    progress: Option<&ProgressBar>,
) -> Result<Trained> {
    if peppers.len() < 2 {
        bail!("training needs at least 2 peppers, got {}", peppers.len());
    }
    let mut rows: Vec<Features> = Vec::with_capacity(7 * peppers.len());
    let mut labels = Vec::with_capacity(rows.capacity());
    let mut group = Vec::with_capacity(rows.capacity());
    for (g, p) in peppers.iter().enumerate() {
        for f in p.rows() {
            rows.push(*f);
            labels.push(p.mature);
            group.push(g as u32);
        }
    }
    let pca = pca_fit::fit(&rows)?;
    let codes: Vec<Codes> = rows.iter().map(|r| pca.quantised.project(r)).collect();
    let set = TrainSet {
        codes: &codes,
        labels: &labels,
        group: &group,
        n_groups: peppers.len(),
    };
    let fp = ForestParams {
        n_trees: params.n_trees,
        m_try: params.m_try,
        seed: params.seed,
        immature_weight: params.immature_weight,
    };
    let forest = forest_train::train(&set, &fp, progress)?;
    // Every out-of-bag vote the fit needs, in one pass over the trees: per
    // pepper, view 0 and each 0+i (the regression), then, for the policy,
    // every view set.
    let with_sets = policy.is_some();
    let probes: Vec<Vec<Codes>> = peppers
        .iter()
        .map(|p| {
            let mut c = Vec::with_capacity(1 + CANDIDATES + VIEW_SETS);
            c.push(pca.quantised.project(&p.view0));
            c.extend(p.pairs.iter().map(|f| pca.quantised.project(f)));
            if let (true, Some(pr)) = (with_sets, &p.policy) {
                c.extend(pr.features.iter().map(|f| pca.quantised.project(f)));
            }
            c
        })
        .collect();
    let oob = forest.oob_votes_groups(&probes);
    // Regression pairs: OOB certainty of view 0 -> OOB certainty of 0+i.
    let mut pairs = Vec::with_capacity(CANDIDATES * peppers.len());
    for votes in &oob {
        let v0 = votes[0];
        if v0[0] + v0[1] == 0 {
            continue;
        }
        let x = Classification::from_votes(v0).certainty;
        for v in &votes[1..1 + CANDIDATES] {
            let y = Classification::from_votes(*v).certainty;
            pairs.push((x, y));
        }
    }
    let regression = fit_regression(&pairs)?;
    let mut trained = Trained {
        pca,
        forest,
        regression,
        n_peppers: peppers.len(),
        n_rows: rows.len(),
        n_regression_pairs: pairs.len(),
        params,
        policy: None,
    };
    if let Some(opts) = policy {
        let mut recs = Vec::with_capacity(peppers.len());
        for ((p, votes), codes) in peppers.iter().zip(&oob).zip(&probes) {
            let set_votes: Option<[[u32; 2]; VIEW_SETS]> =
                votes.get(1 + CANDIDATES..).and_then(|v| v.try_into().ok());
            match trained.record_with(p, set_votes, codes[0]) {
                Some(r) => recs.push(r),
                None => bail!(
                    "pepper {} has no records of every view set: the learned policy needs them (extract features from images again)",
                    p.pepper_id
                ),
            }
        }
        trained.policy = Some(Arc::new(policy_fit::fit_policy(&recs, opts)?));
    }
    Ok(trained)
}

impl Trained {
    /// Codes of a feature vector (the agent's routine).
    pub fn codes(&self, x: &Features) -> Codes {
        self.pca.quantised.project(x)
    }
    /// The policy's record of a pepper: votes on every view set, out of bag
    /// for training pepper `oob` (its index in the training set), or of the
    /// whole forest for `None`. `None` without the pepper's view sets.
    pub fn record_votes(
        &self,
        p: &PepperFeatures,
        oob: Option<usize>,
    ) -> Option<PolicyRecordVotes> {
        let pr = p.policy.as_ref()?;
        let codes: [Codes; VIEW_SETS] = std::array::from_fn(|m| self.codes(&pr.features[m]));
        let votes = match oob {
            Some(g) => self.forest.oob_votes_many(g, &codes),
            None => codes.map(|c| self.forest.votes(&c)),
        };
        self.record_with(p, Some(votes), self.codes(&p.view0))
    }
    /// The policy's record of `p` from its view sets' `votes` (`None`, or no
    /// view sets: `None`) and view 0's codes.
    fn record_with(
        &self,
        p: &PepperFeatures,
        votes: Option<[[u32; 2]; VIEW_SETS]>,
        codes0: Codes,
    ) -> Option<PolicyRecordVotes> {
        let pr = p.policy.as_ref()?;
        Some(PolicyRecordVotes {
            votes: votes?,
            coloured: pr.coloured,
            codes0,
            entropies: p.entropies,
            colour0: pr.colour0,
            mature: p.mature,
        })
    }
    /// In-memory classification.
    pub fn classify(&self, x: &Features) -> Classification {
        self.forest.classify(&self.codes(x))
    }
    /// Classifications of a pepper's 7 combinations in [`Combination::ALL`] order.
    pub fn classify_all(&self, p: &PepperFeatures) -> [Classification; 7] {
        Combination::ALL.map(|c| self.classify(p.features(c)))
    }
    /// The exportable model file.
    pub fn model_file(
        &self,
        variety: Variety,
        conventions: &str,
        move_times: [f64; CANDIDATES],
    ) -> Result<ModelFile> {
        let (nodes, tree_starts) = self.forest.pack()?;
        let parts = ModelParts {
            variety,
            conventions: conventions.to_string(),
            pca: self.pca.quantised,
            forest: ForestTable::from_nodes(&nodes, &tree_starts)?,
            regression: self.regression,
            viewpoints: std::array::from_fn(|i| ViewpointTime {
                id: i as u8 + 1,
                t_av: move_times[i],
            }),
            training: TrainingInfo {
                seed: self.params.seed,
                m_try: self.params.m_try as u8,
                n_peppers: self.n_peppers as u32,
                n_rows: self.n_rows as u32,
                explained_variance: self.pca.explained(),
            },
            policy: self.policy.as_deref().cloned(),
        };
        Ok(ModelFile::new(parts)?)
    }
}
