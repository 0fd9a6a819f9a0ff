//! Leave-one-out evaluation (paper section 2.3.2) and the comparison methods.
//!
//! Each fold leaves out one non-validation pepper, refits PCA, forest and
//! regression on all other peppers of the variety (validation peppers always
//! included) and classifies the left-out pepper's view 0, each 0+i and all six
//! once ([`PepperPrediction`]). The methods and cost sweeps are then cheap
//! functions of those predictions ([`outcomes`], [`summarise`]).
//!
//! Methods (the core's decision layer, [`pepper_core::policy::Rule`], decides
//! for `dynamic` and `learned`; the others fire where `dynamic`'s eq. 1 does):
//! * single: view 0;
//! * dynamic: if eq. 1 fires for `j = next_best(entropies)`, classify 0+j;
//! * random: for exactly the peppers where dynamic fired, add a uniformly
//!   drawn viewpoint 1..=5 (generator seeded by seed and pepper id);
//! * all: all six viewpoints for every pepper (all five move times);
//! * upper bound: for exactly the peppers where dynamic fired, the cheapest
//!   viewpoint (by `t_av`, ties to the lower id) whose 0+i classification is
//!   correct; if none is correct, the cheapest viewpoint is still added (its
//!   time is paid) and the pepper counts as misclassified;
//! * reveal (issue 23 §1): for exactly the peppers where dynamic fired, the
//!   viewpoint that would reveal most of the target's unseen surface from
//!   viewpoint 0 ([`crate::reveal`]; ties to the cheaper by `t_av`), listed
//!   after the others when every test pepper has reveal shares.

use crate::metrics::{Confusion, sensing_time};
use crate::policy_fit::{PolicyOptions, PolicyRecordVotes};
use crate::records::PepperFeatures;
use crate::train::{self, TrainParams, Trained};
use anyhow::{Result, bail};
use indicatif::ProgressBar;
use pepper_core::model::{Classification, Regression};
use pepper_core::policy::learned::{DecisionCosts, Policy};
use pepper_core::policy::{
    Costs, Episode, LearnedRule, Observation, PaperRule, Rule, ViewSet, ViewZeroSeen,
};
use pepper_core::viewpoint::CANDIDATES;
use pepper_formats::policy_section::PolicySection;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::Arc;

/// Everything a method needs about one test pepper.
#[derive(Debug, Clone, PartialEq)]
pub struct PepperPrediction {
    /// Pepper id.
    pub pepper_id: u32,
    /// Repetition (repeatability set) or `None`.
    pub repetition: Option<u8>,
    /// Class 2..=4.
    pub class: u8,
    /// Ground truth.
    pub mature: bool,
    /// Box entropies of view 0.
    pub entropies: [f64; CANDIDATES],
    /// View 0.
    pub view0: Classification,
    /// View 0 + view `i + 1`.
    pub pairs: [Classification; CANDIDATES],
    /// All six.
    pub all: Classification,
    /// The regression of the model that classified it.
    pub regression: Regression,
    /// What the learned method needs (with view-set records and a policy).
    pub policy: Option<LearnedInput>,
    /// Visible fraction of the target in viewpoint 0 by the dataset's truth
    /// (for the occlusion bands, [`crate::occlusion`]); `None` without truth.
    pub visible_fraction: Option<f32>,
    /// What each candidate would reveal from viewpoint 0 (the `reveal`
    /// method's input); `None` when the records have no reveal columns.
    pub reveal: Option<[f32; CANDIDATES]>,
}

/// The `learned` method's costs: overrides of the paper's `c_pepper` for the
/// two errors (`None`: `c_pepper`, also in a sweep) and the view limit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LearnedSettings {
    /// `[costs] c_false_mature`, EUR.
    pub c_false_mature: Option<f64>,
    /// `[costs] c_false_immature`, EUR.
    pub c_false_immature: Option<f64>,
    /// `[decision] max_extra_views`, 0..=5.
    pub max_extra_views: u8,
}

impl LearnedSettings {
    /// The decision costs at the paper's `costs`.
    pub fn resolve(&self, costs: Costs) -> DecisionCosts {
        DecisionCosts {
            c_false_mature: self.c_false_mature.unwrap_or(costs.c_pepper),
            c_false_immature: self.c_false_immature.unwrap_or(costs.c_pepper),
            c_robot: costs.c_robot,
        }
    }
}

/// A test pepper's record for the learned method: votes of the fold's whole
/// forest on every view set, and the fold's fitted policy.
#[derive(Debug, Clone, PartialEq)]
pub struct LearnedInput {
    /// Votes, coloured shares and view-0 inputs.
    pub record: PolicyRecordVotes,
    /// The fold's policy.
    pub fitted: Arc<PolicySection>,
    /// Costs and view limit.
    pub settings: LearnedSettings,
}

impl LearnedInput {
    /// The fold's policy as the decision rule, beside the paper's rule
    /// `paper` at the evaluation's costs.
    pub fn rule<'a>(&self, policy: &'a Policy<'a>, paper: PaperRule) -> Rule<'a> {
        Rule::Learned(LearnedRule {
            policy,
            costs: self.settings.resolve(paper.costs),
            max_extra_views: self.settings.max_extra_views,
            paper,
        })
    }

    /// Runs the core's rule on the record (the agent's code), `paper` at the
    /// evaluation's costs and move times.
    pub fn episode(&self, paper: PaperRule) -> Episode {
        let policy = self.fitted.policy();
        let r = &self.record;
        let seen = |m: ViewSet| Observation {
            votes: r.votes[usize::from(m)],
            coloured_share: r.coloured[usize::from(m)],
        };
        let view0 = ViewZeroSeen {
            codes: r.codes0,
            entropies: r.entropies,
            colour: r.colour0,
        };
        let run: Result<Episode, core::convert::Infallible> =
            self.rule(&policy, paper)
                .run(&seen(0), &view0, |m| Ok(seen(m)));
        match run {
            Ok(e) => e,
            Err(never) => match never {},
        }
    }
}

/// Classifies one pepper's combinations with a trained model (no learned
/// method).
pub fn predict(model: &Trained, p: &PepperFeatures) -> PepperPrediction {
    predict_with(model, p, None)
}

/// [`predict`], with the learned method's input when `learned` is given and
/// the model has a policy and the pepper its view sets.
pub fn predict_with(
    model: &Trained,
    p: &PepperFeatures,
    learned: Option<LearnedSettings>,
) -> PepperPrediction {
    let c = model.classify_all(p);
    let policy = match (learned, &model.policy) {
        (Some(settings), Some(fitted)) => model.record_votes(p, None).map(|record| LearnedInput {
            record,
            fitted: fitted.clone(),
            settings,
        }),
        _ => None,
    };
    PepperPrediction {
        pepper_id: p.pepper_id,
        repetition: p.repetition,
        class: p.class,
        mature: p.mature,
        entropies: p.entropies,
        view0: c[0],
        pairs: [c[1], c[2], c[3], c[4], c[5]],
        all: c[6],
        regression: model.regression,
        policy,
        visible_fraction: p.visible_fraction,
        reveal: p.reveal,
    }
}

/// SplitMix64: decorrelated seeds per fold and pepper.
pub fn mix_seed(seed: u64, k: u64) -> u64 {
    let mut z = seed ^ k.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Leave-one-out predictions over the non-validation main-dataset peppers of
/// `records` (one variety; repeatability records are ignored). Fold `k`
/// trains with seed `mix_seed(params.seed, pepper_id)`. Folds and trees run on
/// the current rayon pool; `progress` advances per fold.
pub fn loo_predictions(
    records: &[PepperFeatures],
    params: TrainParams,
    progress: Option<&ProgressBar>,
) -> Result<Vec<PepperPrediction>> {
    loo_predictions_with(records, params, None, progress)
}

/// [`loo_predictions`] with the learned policy fitted inside every fold on
/// that fold's training peppers (`learned`: fitting options and settings).
pub fn loo_predictions_with(
    records: &[PepperFeatures],
    params: TrainParams,
    learned: Option<(PolicyOptions, LearnedSettings)>,
    progress: Option<&ProgressBar>,
) -> Result<Vec<PepperPrediction>> {
    let main = crate::records::main_set(records);
    if let Some(v) = main.first().map(|r| r.variety)
        && main.iter().any(|r| r.variety != v)
    {
        bail!("leave-one-out needs records of one variety");
    }
    let tests: Vec<usize> = (0..main.len()).filter(|&i| !main[i].validation).collect();
    if tests.is_empty() {
        bail!("no non-validation peppers to leave out");
    }
    tests
        .par_iter()
        .map(|&k| {
            let train_set: Vec<&PepperFeatures> = main
                .iter()
                .enumerate()
                .filter(|&(i, _)| i != k)
                .map(|(_, r)| *r)
                .collect();
            let p = TrainParams {
                seed: mix_seed(params.seed, u64::from(main[k].pepper_id)),
                ..params
            };
            let model =
                train::train_with_policy(&train_set, p, learned.as_ref().map(|l| &l.0), None)?;
            let pred = predict_with(&model, main[k], learned.map(|l| l.1));
            if let Some(pb) = progress {
                pb.inc(1);
            }
            Ok(pred)
        })
        .collect()
}

/// The compared methods.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// View 0 only.
    Single,
    /// The paper's dynamic viewpoint selection.
    Dynamic,
    /// A random additional viewpoint where dynamic fired.
    Random,
    /// All six viewpoints.
    All,
    /// The cheapest correct additional viewpoint where dynamic fired.
    UpperBound,
    /// The learned, calibrated value-of-information policy (issue 10).
    Learned,
    /// The most revealing additional viewpoint where dynamic fired (issue 23).
    Reveal,
}

impl Method {
    /// All methods in table order.
    pub const ALL: [Method; 5] = [
        Method::Single,
        Method::Dynamic,
        Method::Random,
        Method::All,
        Method::UpperBound,
    ];
    /// The paper's name.
    pub fn title(self) -> &'static str {
        match self {
            Method::Single => "Single viewpoint",
            Method::Dynamic => "Dynamic viewpoint selection",
            Method::Random => "Random viewpoint",
            Method::All => "All viewpoints",
            Method::UpperBound => "Upper bound",
            Method::Learned => "Learned value of information",
            Method::Reveal => "Most revealing viewpoint",
        }
    }
    /// The name in the narrow columns of the text tables.
    pub fn short(self) -> &'static str {
        match self {
            Method::Single => "Single",
            Method::Dynamic => "Dynamic",
            Method::Random => "Random",
            Method::All => "All",
            Method::UpperBound => "Upper bound",
            Method::Learned => "Learned",
            Method::Reveal => "Reveal",
        }
    }
}

/// What a method did with one pepper.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Outcome {
    /// Predicted mature.
    pub predicted_mature: bool,
    /// The additional viewpoint (1..=5) if one was added.
    pub added: Option<u8>,
    /// All five additional viewpoints were taken.
    pub all_views: bool,
    /// The learned method's additional views in the order taken (0-padded).
    pub learned: [u8; CANDIDATES],
    /// The learned method's calibrated `P(mature)` at its verdict.
    pub p_mature: Option<f64>,
}

impl Outcome {
    /// The learned method's additional views, in order.
    pub fn learned_added(&self) -> Vec<u8> {
        self.learned.iter().copied().filter(|&i| i != 0).collect()
    }
}

/// No learned views.
const NONE_LEARNED: [u8; CANDIDATES] = [0; CANDIDATES];

/// Viewpoint ids 1..=5 sorted by move time, ties to the lower id.
pub fn by_move_time(move_times: &[f64; CANDIDATES]) -> [u8; CANDIDATES] {
    let mut ids = [1u8, 2, 3, 4, 5];
    ids.sort_by(|&a, &b| {
        move_times[usize::from(a) - 1]
            .total_cmp(&move_times[usize::from(b) - 1])
            .then(a.cmp(&b))
    });
    ids
}

/// Applies `method` to every prediction.
pub fn outcomes(
    method: Method,
    preds: &[PepperPrediction],
    costs: Costs,
    move_times: &[f64; CANDIDATES],
    seed: u64,
) -> Vec<Outcome> {
    let order = by_move_time(move_times);
    preds
        .iter()
        .map(|p| {
            let paper = PaperRule {
                regression: p.regression,
                costs,
                move_times: *move_times,
            };
            // The paper's rule on the pepper's table: view 0, then the pair
            // 0 + j it asks for (the learned method's record has more sets).
            let dynamic = Rule::Paper(paper).run(
                &Observation {
                    votes: p.view0.votes,
                    coloured_share: 0.0,
                },
                &ViewZeroSeen {
                    entropies: p.entropies,
                    ..ViewZeroSeen::default()
                },
                |m: ViewSet| -> Result<Observation, core::convert::Infallible> {
                    Ok(Observation {
                        votes: p.pairs[m.trailing_zeros() as usize].votes,
                        coloured_share: 0.0,
                    })
                },
            );
            let dynamic = match dynamic {
                Ok(e) => e,
                Err(never) => match never {},
            };
            let single = Outcome {
                predicted_mature: p.view0.mature,
                added: None,
                all_views: false,
                learned: NONE_LEARNED,
                p_mature: None,
            };
            let with = |i: u8| Outcome {
                predicted_mature: p.pairs[usize::from(i) - 1].mature,
                added: Some(i),
                all_views: false,
                learned: NONE_LEARNED,
                p_mature: None,
            };
            match method {
                Method::Single => single,
                Method::All => Outcome {
                    predicted_mature: p.all.mature,
                    all_views: true,
                    ..single
                },
                Method::Learned => match &p.policy {
                    Some(l) => {
                        let e = l.episode(paper);
                        let mut learned = [0; CANDIDATES];
                        learned[..e.added.len()].copy_from_slice(&e.added);
                        Outcome {
                            predicted_mature: e.last.mature,
                            learned,
                            p_mature: e.last.learned.map(|s| s.p_mature),
                            ..single
                        }
                    }
                    None => single,
                },
                Method::Dynamic => match dynamic.added.first() {
                    Some(&j) => Outcome {
                        predicted_mature: dynamic.last.mature,
                        ..with(j)
                    },
                    None => single,
                },
                _ if dynamic.added.is_empty() => single,
                Method::Random => {
                    let k = (u64::from(p.pepper_id) << 8) | u64::from(p.repetition.unwrap_or(0));
                    let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(seed, k));
                    with(rng.random_range(1..=CANDIDATES as u8))
                }
                Method::Reveal => with(crate::reveal::most_revealing(
                    &p.reveal.unwrap_or_default(),
                    move_times,
                )),
                Method::UpperBound => {
                    let i = order
                        .into_iter()
                        .find(|&i| p.pairs[usize::from(i) - 1].mature == p.mature)
                        .unwrap_or(order[0]);
                    with(i)
                }
            }
        })
        .collect()
}

/// Correct / total of one maturity class.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct ClassCount {
    /// Peppers.
    pub n: u32,
    /// Correctly classified.
    pub correct: u32,
}

/// Table 3 and Table 4 figures of one method.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MethodResult {
    /// Method.
    pub method: Method,
    /// Confusion counts.
    pub confusion: Confusion,
    /// Classification accuracy.
    pub ca: f64,
    /// Sensitivity TP/(TP+FN).
    pub sensitivity: f64,
    /// Specificity TN/(TN+FP).
    pub specificity: f64,
    /// Per maturity class (keys "2", "3", "4").
    pub per_class: BTreeMap<u8, ClassCount>,
    /// Uses of each additional viewpoint 1..=5 (`n_i` of eq. 7).
    pub uses: [u32; CANDIDATES],
    /// Share of peppers with at least one additional viewpoint.
    pub share_additional: f64,
    /// Average additional cycle time over all peppers, s.
    pub mean_additional_time_s: f64,
    /// `(FN + FP) * c_pepper`, EUR.
    pub misclassification_cost: f64,
    /// `sum n_i t_i c_robot`, EUR.
    pub sensing_cost: f64,
    /// Sum of both, EUR (eq. 7).
    pub total_cost: f64,
    /// Total per pepper, EUR.
    pub cost_per_pepper: f64,
}

/// Sums outcomes into a [`MethodResult`].
pub fn summarise(
    method: Method,
    preds: &[PepperPrediction],
    outs: &[Outcome],
    costs: Costs,
    move_times: &[f64; CANDIDATES],
) -> MethodResult {
    let mut confusion = Confusion::default();
    let mut per_class: BTreeMap<u8, ClassCount> = BTreeMap::new();
    let mut uses = [0u32; CANDIDATES];
    let mut with_extra = 0u32;
    for (p, o) in preds.iter().zip(outs) {
        confusion.add(p.mature, o.predicted_mature);
        let c = per_class.entry(p.class).or_default();
        c.n += 1;
        c.correct += u32::from(p.mature == o.predicted_mature);
        if o.all_views {
            uses.iter_mut().for_each(|u| *u += 1);
            with_extra += 1;
        } else if let Some(i) = o.added {
            uses[usize::from(i) - 1] += 1;
            with_extra += 1;
        } else if o.learned[0] != 0 {
            for &i in o.learned.iter().filter(|&&i| i != 0) {
                uses[usize::from(i) - 1] += 1;
            }
            with_extra += 1;
        }
    }
    let n = preds.len().max(1) as f64;
    let time = sensing_time(&uses, move_times);
    // Eq. 7 with the two errors' costs; equal costs keep the paper's
    // (FN + FP) c_pepper exactly.
    let decision = preds
        .iter()
        .find_map(|p| p.policy.as_ref())
        .map(|l| l.settings.resolve(costs));
    let misclassification_cost = match decision {
        Some(d) if d.c_false_mature != d.c_false_immature || d.c_false_mature != costs.c_pepper => {
            f64::from(confusion.fp) * d.c_false_mature
                + f64::from(confusion.fn_) * d.c_false_immature
        }
        _ => confusion.misclassification_cost(costs.c_pepper),
    };
    let sensing = time * costs.c_robot;
    let total = misclassification_cost + sensing;
    MethodResult {
        method,
        confusion,
        ca: confusion.ca(),
        sensitivity: confusion.sensitivity(),
        specificity: confusion.specificity(),
        per_class,
        uses,
        share_additional: f64::from(with_extra) / n,
        mean_additional_time_s: time / n,
        misclassification_cost,
        sensing_cost: sensing,
        total_cost: total,
        cost_per_pepper: total / n,
    }
}

/// The methods evaluated on `preds`, in table order: [`Method::ALL`], then
/// learned when every pepper has its input, then reveal when every pepper
/// has reveal shares.
pub fn methods_of(preds: &[PepperPrediction]) -> Vec<Method> {
    let learned = !preds.is_empty() && preds.iter().all(|p| p.policy.is_some());
    let reveal = !preds.is_empty() && preds.iter().all(|p| p.reveal.is_some());
    Method::ALL
        .iter()
        .copied()
        .chain(learned.then_some(Method::Learned))
        .chain(reveal.then_some(Method::Reveal))
        .collect()
}

/// All methods at one cost setting.
pub fn all_methods(
    preds: &[PepperPrediction],
    costs: Costs,
    move_times: &[f64; CANDIDATES],
    seed: u64,
) -> Vec<MethodResult> {
    methods_of(preds)
        .into_iter()
        .map(|m| {
            summarise(
                m,
                preds,
                &outcomes(m, preds, costs, move_times, seed),
                costs,
                move_times,
            )
        })
        .collect()
}

/// Share of the peppers where dynamic fired whose dynamic viewpoint is the
/// upper bound's viewpoint (paper: 29% red, 18% yellow).
pub fn dynamic_matches_upper_bound(
    preds: &[PepperPrediction],
    costs: Costs,
    move_times: &[f64; CANDIDATES],
) -> f64 {
    let d = outcomes(Method::Dynamic, preds, costs, move_times, 0);
    let u = outcomes(Method::UpperBound, preds, costs, move_times, 0);
    let fired = d.iter().filter(|o| o.added.is_some()).count();
    let same = d
        .iter()
        .zip(&u)
        .filter(|(a, b)| a.added.is_some() && a.added == b.added)
        .count();
    if fired == 0 {
        f64::NAN
    } else {
        same as f64 / fired as f64
    }
}
