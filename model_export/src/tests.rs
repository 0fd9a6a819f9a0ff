//! Cross-module tests: bootstrap by pepper, export parity, determinism across
//! thread counts, the methods on hand-made predictions, sweeps, repeatability
//! and an end-to-end evaluation on synthetic records.

use crate::evaluate::{self, Method, PepperPrediction, loo_predictions, outcomes};
use crate::forest_train::{self, ForestParams, TrainSet, bootstrap_peppers, tree_rng};
use crate::records::{Combination, PepperFeatures};
use crate::sensitivity::{self, Sweep};
use crate::synth::{self, SynthSpec};
use crate::train::{self, TrainParams, fit_regression};
use crate::{repeatability, report};
use pepper_core::Variety;
use pepper_core::model::{Classification, DEFAULT_CONVENTIONS, Regression};
use pepper_core::policy::paper::Costs;
use pepper_formats::model_file::ModelFile;

fn pool(n: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build()
        .unwrap()
}

const COSTS: Costs = Costs {
    c_pepper: 0.196,
    c_robot: 4.76e-4,
};
const TIMES: [f64; 5] = [6.0, 9.0, 12.0, 9.5, 7.58];

#[test]
fn bootstrap_draws_whole_peppers() {
    // 10 peppers x 7 rows; every tree's weights are its pepper multiplicities.
    let n = 10;
    let group: Vec<u32> = (0..n as u32).flat_map(|g| [g; 7]).collect();
    let codes: Vec<[i16; 5]> = (0..70)
        .map(|r| [r as i16, (r * 7 % 13) as i16, 0, 0, 0])
        .collect();
    let labels: Vec<bool> = (0..70).map(|r| (r / 7) % 2 == 0).collect();
    let set = TrainSet {
        codes: &codes,
        labels: &labels,
        group: &group,
        n_groups: n,
    };
    let f = forest_train::train(
        &set,
        &ForestParams {
            n_trees: 400,
            m_try: 1,
            seed: 9,
            immature_weight: 1,
        },
        None,
    )
    .unwrap();
    let mut oob = 0usize;
    for (t, bag) in f.in_bag.iter().enumerate() {
        assert_eq!(
            bag.iter().map(|&c| usize::from(c)).sum::<usize>(),
            n,
            "tree {t}"
        );
        // The same draws again from the tree's generator.
        assert_eq!(*bag, bootstrap_peppers(n, &mut tree_rng(9, t)));
        oob += bag.iter().filter(|&&c| c == 0).count();
        // A fully grown tree reproduces its in-bag rows (codes are distinct)
        // and, since the labels follow the pepper, every in-bag pepper's rows.
        for r in 0..70 {
            if bag[group[r] as usize] > 0 {
                assert_eq!(f.trees[t].predict(&codes[r]), labels[r]);
            }
        }
    }
    // Share of out-of-bag peppers ~ (1 - 1/n)^n = 0.349 for n = 10.
    let share = oob as f64 / (400 * n) as f64;
    assert!((share - 0.3487).abs() < 0.03, "{share}");
}

#[test]
fn bootstrap_rows_of_a_pepper_are_in_or_out_together() {
    // Rows of one pepper differ in code and label; an out-of-bag pepper's rows
    // must all be unseen: a tree grown only on the other peppers is a single
    // leaf when all of those are one class.
    let group = [0u32, 0, 0, 1, 1, 1];
    let codes = [
        [0i16, 0, 0, 0, 0],
        [1, 0, 0, 0, 0],
        [2, 0, 0, 0, 0],
        [3, 0, 0, 0, 0],
        [4, 0, 0, 0, 0],
        [5, 0, 0, 0, 0],
    ];
    let labels = [true, true, true, false, false, false];
    let set = TrainSet {
        codes: &codes,
        labels: &labels,
        group: &group,
        n_groups: 2,
    };
    let f = forest_train::train(
        &set,
        &ForestParams {
            n_trees: 64,
            m_try: 1,
            seed: 3,
            immature_weight: 1,
        },
        None,
    )
    .unwrap();
    let mut single_pepper = 0;
    for (t, bag) in f.in_bag.iter().enumerate() {
        if bag.contains(&0) {
            single_pepper += 1;
            assert_eq!(f.trees[t].nodes.len(), 1, "tree {t} saw an out-of-bag row");
        } else {
            assert_eq!(f.trees[t].n_splits(), 1);
        }
    }
    // P(one pepper drawn twice) = 1/2: both kinds occur.
    assert!((16..=48).contains(&single_pepper), "{single_pepper}");
}

fn small(variety: Variety, seed: u64) -> Vec<PepperFeatures> {
    synth::dataset(variety, &SynthSpec::small(), seed)
}

fn params(trees: usize) -> TrainParams {
    TrainParams {
        n_trees: trees,
        m_try: 2,
        seed: 11,
        immature_weight: 1,
    }
}

#[test]
fn exported_model_gives_identical_votes_on_every_row() {
    let recs = small(Variety::Yellow, 5);
    let main: Vec<&PepperFeatures> = recs.iter().filter(|r| r.repetition.is_none()).collect();
    // Train without the first pepper, so it is an evaluation row.
    let trained = pool(2)
        .install(|| train::train(&main[1..], params(150), None))
        .unwrap();
    let file = trained
        .model_file(Variety::Yellow, DEFAULT_CONVENTIONS, TIMES)
        .unwrap();
    let bytes = file.to_bytes();
    let back = ModelFile::from_bytes(&bytes).unwrap();
    assert_eq!(back, file);
    let m = back.model();
    assert_eq!(m.forest().n_trees(), 150);
    // The node table of formats 1 and 2 (the trainer's packing) votes as the
    // 4-byte layout, tree by tree, and a version 2 file reads back the same.
    let (nodes, starts) = trained.forest.pack().unwrap();
    let old = pepper_core::model::NodeForest::new(&nodes, &starts).unwrap();
    assert_eq!(
        ModelFile::from_bytes(&file.to_legacy_bytes()).unwrap(),
        file
    );
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    for _ in 0..2000 {
        use rand::RngExt;
        let c: [i16; 5] = std::array::from_fn(|_| rng.random_range(-2000..2000));
        for t in 0..150 {
            assert_eq!(
                old.tree_vote(t, &c),
                m.forest().tree_vote(t, &c),
                "tree {t}"
            );
        }
    }
    assert_eq!(m.regression(), trained.regression);
    assert_eq!(m.move_times(), TIMES);
    let mut rows = 0;
    for r in &recs {
        for c in Combination::ALL {
            let x = r.features(c);
            assert_eq!(m.codes(x), trained.codes(x));
            let a = trained.classify(x);
            let b = m.classify(x);
            assert_eq!(a, b, "pepper {} {}", r.pepper_id, c.label());
            for t in 0..150 {
                assert_eq!(
                    trained.forest.trees[t].predict(&trained.codes(x)),
                    m.forest().tree_vote(t, &m.codes(x)).unwrap()
                );
                assert_eq!(
                    old.tree_vote(t, &m.codes(x)),
                    m.forest().tree_vote(t, &m.codes(x))
                );
            }
            rows += 1;
        }
    }
    assert_eq!(rows, 7 * recs.len());
    // The training rows are (nearly) all classified right by a grown forest.
    let right = main[1..]
        .iter()
        .filter(|p| m.classify(&p.view0).mature == p.mature)
        .count();
    assert!(right + 1 >= main.len() - 1, "{right}");
}

#[test]
fn training_is_deterministic_across_thread_counts() {
    let recs = small(Variety::Red, 8);
    let main: Vec<&PepperFeatures> = recs.iter().filter(|r| r.repetition.is_none()).collect();
    let a = pool(1)
        .install(|| train::train(&main, params(60), None))
        .unwrap();
    let b = pool(2)
        .install(|| train::train(&main, params(60), None))
        .unwrap();
    let c = pool(3)
        .install(|| train::train(&main, params(60), None))
        .unwrap();
    assert_eq!(a.forest, b.forest);
    assert_eq!(a.forest, c.forest);
    assert_eq!(a.regression, b.regression);
    let fa = a
        .model_file(Variety::Red, DEFAULT_CONVENTIONS, TIMES)
        .unwrap()
        .to_bytes();
    let fb = b
        .model_file(Variety::Red, DEFAULT_CONVENTIONS, TIMES)
        .unwrap()
        .to_bytes();
    assert_eq!(fa, fb);
    let main_owned: Vec<PepperFeatures> = main.iter().map(|r| (*r).clone()).collect();
    let la = pool(1)
        .install(|| loo_predictions(&main_owned, params(30), None))
        .unwrap();
    let lb = pool(2)
        .install(|| loo_predictions(&main_owned, params(30), None))
        .unwrap();
    assert_eq!(la, lb);
    // A different seed gives a different forest.
    let d = pool(2)
        .install(|| {
            train::train(
                &main,
                TrainParams {
                    seed: 12,
                    ..params(60)
                },
                None,
            )
        })
        .unwrap();
    assert_ne!(a.forest, d.forest);
}

#[test]
fn least_squares_by_hand() {
    // y = 0.2 + 0.7 x exactly.
    let pts: Vec<(f64, f64)> = [0.5, 0.6, 0.9, 1.0]
        .iter()
        .map(|&x| (x, 0.2 + 0.7 * x))
        .collect();
    let r = fit_regression(&pts).unwrap();
    assert!((r.intercept - 0.2).abs() < 1e-12 && (r.slope - 0.7).abs() < 1e-12);
    // (0,0), (1,1), (1,0), (0,1): slope 0, intercept 0.5.
    let r = fit_regression(&[(0.0, 0.0), (1.0, 1.0), (1.0, 0.0), (0.0, 1.0)]).unwrap();
    assert!((r.slope).abs() < 1e-12 && (r.intercept - 0.5).abs() < 1e-12);
    let r = fit_regression(&[(0.7, 0.6), (0.7, 0.8)]).unwrap();
    assert_eq!((r.slope, r.intercept), (0.0, 0.7));
    assert!(fit_regression(&[]).is_err());
}

fn cls(mature_votes: u32) -> Classification {
    Classification::from_votes([100 - mature_votes, mature_votes])
}

/// A mature pepper, uncertain from view 0 (55% mature), box entropy highest
/// for viewpoint 3; pairs: 1 wrong, 2 right, 3 wrong, 4 right, 5 right.
fn hand_pred(id: u32) -> PepperPrediction {
    PepperPrediction {
        pepper_id: id,
        repetition: None,
        class: 3,
        mature: true,
        entropies: [1.0, 2.0, 5.0, 3.0, 0.5],
        view0: cls(55),
        pairs: [cls(40), cls(70), cls(30), cls(90), cls(80)],
        all: cls(95),
        regression: Regression {
            intercept: 0.3,
            slope: 0.6,
        },
        policy: None,
        visible_fraction: None,
        reveal: Some([0.1, 0.2, 0.1, 0.3, 0.3]),
    }
}

#[test]
fn methods_on_a_hand_made_pepper() {
    // p_adv = 0.3 + 0.6 * 0.55 = 0.63; gain 0.08 * 0.196 = 0.01568 EUR;
    // viewpoint 3 costs 12 s * 4.76e-4 = 0.005712 EUR -> fires.
    let p = [hand_pred(1)];
    let o = |m| outcomes(m, &p, COSTS, &TIMES, 1)[0];
    assert_eq!(o(Method::Single).added, None);
    assert!(o(Method::Single).predicted_mature);
    assert_eq!(o(Method::Dynamic).added, Some(3));
    assert!(!o(Method::Dynamic).predicted_mature);
    // Cheapest correct: times sorted 1 (6 s, wrong), 5 (7.58 s, right).
    assert_eq!(o(Method::UpperBound).added, Some(5));
    assert!(o(Method::UpperBound).predicted_mature);
    assert!(o(Method::All).all_views && o(Method::All).predicted_mature);
    assert!(o(Method::Random).added.is_some());
    // Most revealing: 4 and 5 tie at 0.3, 5 is the cheaper (7.58 s) and right.
    assert_eq!(o(Method::Reveal).added, Some(5));
    assert!(o(Method::Reveal).predicted_mature);
    // None correct: the cheapest (1) is added and the pepper is wrong.
    let mut q = hand_pred(2);
    q.pairs = [cls(10); 5];
    let u = outcomes(Method::UpperBound, &[q], COSTS, &TIMES, 1)[0];
    assert_eq!((u.added, u.predicted_mature), (Some(1), false));
    // At 10x the robot cost the rule does not fire (0.0571 > 0.01568): no
    // method but "all" adds a view.
    let dear = Costs {
        c_robot: 4.76e-3,
        ..COSTS
    };
    for m in [
        Method::Dynamic,
        Method::Random,
        Method::UpperBound,
        Method::Reveal,
    ] {
        assert_eq!(outcomes(m, &p, dear, &TIMES, 1)[0].added, None);
    }
    // Costs of the methods on this pepper.
    let r = evaluate::all_methods(&p, COSTS, &TIMES, 1);
    assert_eq!(r[1].method, Method::Dynamic);
    assert_eq!(r[1].uses, [0, 0, 1, 0, 0]);
    assert!((r[1].sensing_cost - 12.0 * 4.76e-4).abs() < 1e-15);
    assert!((r[1].misclassification_cost - 0.196).abs() < 1e-15);
    assert_eq!(r[3].uses, [1; 5]);
    assert!((r[3].mean_additional_time_s - 44.08).abs() < 1e-12);
    assert!((r[4].sensing_cost - 7.58 * 4.76e-4).abs() < 1e-15);
    assert_eq!(r[4].misclassification_cost, 0.0);
    // The reveal method comes after the paper's five (every pepper has
    // reveal shares), with viewpoint 5's time.
    assert_eq!(r.len(), 6);
    assert_eq!(r[5].method, Method::Reveal);
    assert_eq!(r[5].uses, [0, 0, 0, 0, 1]);
    assert!((r[5].sensing_cost - 7.58 * 4.76e-4).abs() < 1e-15);
    let mut without = hand_pred(3);
    without.reveal = None;
    assert_eq!(evaluate::all_methods(&[without], COSTS, &TIMES, 1).len(), 5);
}

#[test]
fn random_viewpoints_are_uniform_and_seeded() {
    let preds: Vec<PepperPrediction> = (0..2000).map(hand_pred).collect();
    let a = outcomes(Method::Random, &preds, COSTS, &TIMES, 5);
    let b = outcomes(Method::Random, &preds, COSTS, &TIMES, 5);
    let c = outcomes(Method::Random, &preds, COSTS, &TIMES, 6);
    assert_eq!(a, b);
    assert_ne!(a, c);
    let mut n = [0; 5];
    for o in &a {
        n[usize::from(o.added.unwrap()) - 1] += 1;
    }
    assert!(n.iter().all(|&k| (330..=470).contains(&k)), "{n:?}");
}

#[test]
fn repeatability_ccf_and_mca_by_hand() {
    // Two immature peppers, three repetitions each. Pepper 1: immature from
    // view 0 every time (consistent, majority right). Pepper 2: mature,
    // immature, mature (inconsistent, majority wrong).
    let mut preds = Vec::new();
    for (id, votes) in [(1, [20, 30, 10]), (2, [80, 30, 90])] {
        for (r, v) in votes.into_iter().enumerate() {
            let mut p = hand_pred(id);
            p.class = 2;
            p.mature = false;
            p.repetition = Some(r as u8 + 1);
            p.view0 = cls(v);
            preds.push(p);
        }
    }
    let rows = repeatability::table(&preds, COSTS, &TIMES, 1);
    assert_eq!(rows.len(), 16);
    let single2 = rows
        .iter()
        .find(|r| r.method == Method::Single && r.class == Some(2))
        .unwrap();
    assert_eq!(
        (
            single2.n_peppers,
            single2.consistent,
            single2.majority_correct
        ),
        (2, 1, 1)
    );
    assert_eq!((single2.ccf, single2.mca), (0.5, 0.5));
    let all_all = rows
        .iter()
        .find(|r| r.method == Method::All && r.class.is_none())
        .unwrap();
    // "All" predicts cls(95) = mature every time: consistent, wrong.
    assert_eq!((all_all.ccf, all_all.mca), (1.0, 0.0));
    assert!(
        rows.iter()
            .find(|r| r.class == Some(4))
            .unwrap()
            .ccf
            .is_nan()
    );
}

#[test]
fn end_to_end_on_synthetic_records() {
    let recs = synth::dataset(Variety::Red, &SynthSpec::paper(Variety::Red), 21);
    let main: Vec<PepperFeatures> = recs
        .iter()
        .filter(|r| r.repetition.is_none())
        .cloned()
        .collect();
    let preds = pool(2)
        .install(|| {
            loo_predictions(
                &main,
                TrainParams {
                    n_trees: 100,
                    m_try: 1,
                    seed: 3,
                    immature_weight: 1,
                },
                None,
            )
        })
        .unwrap();
    assert_eq!(preds.len(), 69 - 15);
    let settings = report::Settings {
        trees: 100,
        m_try: 1,
        seed: 3,
        costs: COSTS,
        move_times_s: TIMES,
        learned: None,
    };
    let e = report::variety_evaluation(Variety::Red, &preds, settings, 0.0);
    let by = |m: Method| e.methods.iter().find(|r| r.method == m).unwrap();
    for r in &e.methods {
        assert_eq!(r.confusion.n(), 54);
        assert_eq!(r.confusion.tp + r.confusion.fn_, 36);
        assert!(r.ca > 0.6 && r.ca <= 1.0, "{:?} {}", r.method, r.ca);
        assert!((0.0..=1.0).contains(&r.share_additional));
        assert!((r.total_cost - r.misclassification_cost - r.sensing_cost).abs() < 1e-12);
    }
    assert!(by(Method::Single).ca > 0.7);
    assert!(by(Method::UpperBound).ca >= by(Method::Dynamic).ca);
    assert!(by(Method::UpperBound).ca >= by(Method::Random).ca);
    assert_eq!(
        by(Method::Random).share_additional,
        by(Method::Dynamic).share_additional
    );
    assert_eq!(
        by(Method::UpperBound).share_additional,
        by(Method::Dynamic).share_additional
    );
    assert!((by(Method::All).sensing_cost - 54.0 * 44.08 * 4.76e-4).abs() < 1e-9);
    // Regressions predict a gain for uncertain first views.
    assert!(e.mean_regression.slope < 1.0 && e.mean_regression.intercept > 0.0);
    // Sweeps: no pepper price, no extra view; the share grows with c_pepper
    // and shrinks with c_robot.
    let cp = sensitivity::sweep(
        &preds,
        Sweep::CPepper,
        &sensitivity::grid(Sweep::CPepper),
        COSTS,
        &TIMES,
    );
    assert_eq!(cp.len(), 101);
    assert_eq!(cp[0].avg_viewpoints, 1.0);
    assert_eq!(cp[0].dynamic, by(Method::Single).confusion);
    assert!(
        cp.windows(2)
            .all(|w| w[1].share_additional >= w[0].share_additional)
    );
    let cr = sensitivity::sweep(
        &preds,
        Sweep::CRobot,
        &sensitivity::grid(Sweep::CRobot),
        COSTS,
        &TIMES,
    );
    assert_eq!(cr.len(), 91);
    assert!(
        cr.windows(2)
            .all(|w| w[1].share_additional <= w[0].share_additional)
    );
    assert!(
        cp.iter()
            .chain(&cr)
            .all(|p| p.ca_upper_bound >= p.ca_dynamic)
    );
    let dir = tempfile::tempdir().unwrap();
    let stem = dir.path().join("fig");
    sensitivity::plot(&stem, Variety::Red, Sweep::CPepper, &cp).unwrap();
    assert!(std::fs::metadata(stem.with_extension("png")).unwrap().len() > 10_000);
    assert!(
        std::fs::read_to_string(stem.with_extension("svg"))
            .unwrap()
            .contains("<svg")
    );
    // The JSON carries the confusion counts.
    let json = serde_json::to_value(report::EvaluationReport {
        schema: report::EVALUATION_SCHEMA,
        varieties: vec![e],
    })
    .unwrap();
    assert_eq!(
        json["varieties"][0]["methods"][0]["confusion"]["fn"]
            .as_u64()
            .unwrap() as u32,
        by_fn(&json)
    );
}

fn by_fn(json: &serde_json::Value) -> u32 {
    let c = &json["varieties"][0]["methods"][0]["confusion"];
    54 - ["tp", "tn", "fp"]
        .iter()
        .map(|k| c[k].as_u64().unwrap() as u32)
        .sum::<u32>()
}
