//! The learned method end to end on synthetic records (NOT data): the core
//! inference read back from a version 2 model file makes exactly the trainer's
//! decisions, the paper's methods are unchanged by the learned method, and the
//! records' CSV round-trips with every view set.

use crate::evaluate::{
    self, LearnedSettings, Method, loo_predictions, loo_predictions_with, predict_with,
};
use crate::policy_fit::{CalibrationKind, PolicyOptions};
use crate::records;
use crate::synth::{self, SynthSpec};
use crate::train::{self, TrainParams};
use pepper_core::Variety;
use pepper_core::model::DEFAULT_CONVENTIONS;
use pepper_core::policy::learned::DecisionCosts;
use pepper_core::policy::paper::Costs;
use pepper_core::policy::{Observation, PaperRule, ViewZeroSeen};
use pepper_formats::model_file::ModelFile;
use pepper_formats::policy_section::CostSemantics;

const COSTS: Costs = Costs {
    c_pepper: 0.196,
    c_robot: 4.76e-4,
};
const TIMES: [f64; 5] = [6.5, 11.29, 8.5, 11.29, 6.5];

/// The paper's rule at the tests' costs and move times.
fn paper(regression: pepper_core::model::Regression) -> PaperRule {
    PaperRule {
        regression,
        costs: COSTS,
        move_times: TIMES,
    }
}

fn recs(seed: u64) -> Vec<records::PepperFeatures> {
    synth::with_view_sets(synth::dataset(Variety::Red, &SynthSpec::small(), seed))
}

fn settings() -> LearnedSettings {
    LearnedSettings {
        c_false_mature: None,
        c_false_immature: None,
        max_extra_views: 2,
    }
}

fn options(kind: CalibrationKind) -> PolicyOptions {
    PolicyOptions {
        calibration: kind,
        semantics: CostSemantics {
            costs: DecisionCosts::symmetric(COSTS),
            max_extra_views: 2,
        },
    }
}

fn params() -> TrainParams {
    TrainParams {
        n_trees: 60,
        m_try: 2,
        seed: 5,
        immature_weight: 1,
    }
}

#[test]
fn core_inference_from_the_model_file_matches_the_trainer() {
    for kind in [CalibrationKind::Platt, CalibrationKind::Isotonic] {
        let rs = recs(21);
        let refs: Vec<_> = rs.iter().collect();
        let trained =
            train::train_with_policy(&refs, params(), Some(&options(kind)), None).unwrap();
        let file = trained
            .model_file(Variety::Red, DEFAULT_CONVENTIONS, TIMES)
            .unwrap();
        let back = ModelFile::from_bytes(&file.to_bytes()).unwrap();
        assert_eq!(back.version(), 3);
        assert!(back.policy().is_some());
        assert_eq!(
            ModelFile::from_bytes(&file.to_legacy_bytes())
                .unwrap()
                .read_version(),
            2
        );
        let policy = back.policy().unwrap();
        let model = back.model();
        let mut extra = 0;
        for r in &rs {
            // Trainer side.
            let prediction = predict_with(&trained, r, Some(settings()));
            let paper = paper(prediction.regression);
            let learned = prediction.policy.unwrap();
            let want = learned.episode(paper);
            // Core side: only the model file and the pepper's clouds.
            assert_eq!(model.regression(), prediction.regression);
            let pr = r.policy.as_ref().unwrap();
            let seen = |m: usize| Observation {
                votes: model.classify(&pr.features[m]).votes,
                coloured_share: pr.coloured[m],
            };
            let view0 = ViewZeroSeen {
                codes: model.codes(&r.view0),
                entropies: r.entropies,
                colour: pr.colour0,
            };
            let got: Result<_, ()> = learned
                .rule(&policy, paper)
                .run(&seen(0), &view0, |m| Ok(seen(usize::from(m))));
            assert_eq!(got.unwrap(), want, "pepper {}", r.pepper_id);
            extra += want.added.len();
        }
        // The policy did take views on this data (the test is not vacuous).
        assert!(extra > 0, "{kind:?}");
    }
}

#[test]
fn paper_methods_are_unchanged_by_the_learned_method() {
    let rs = recs(22);
    let plain = loo_predictions(&rs, params(), None).unwrap();
    let with = loo_predictions_with(
        &rs,
        params(),
        Some((options(CalibrationKind::Platt), settings())),
        None,
    )
    .unwrap();
    let a = evaluate::all_methods(&plain, COSTS, &TIMES, 5);
    let b = evaluate::all_methods(&with, COSTS, &TIMES, 5);
    assert_eq!(a.len(), 5);
    assert_eq!(b.len(), 6);
    assert_eq!(&b[..5], &a[..]);
    let l = &b[5];
    assert_eq!(l.method, Method::Learned);
    // Every extra view is counted: the uses add up to the episodes' views.
    let views: usize = with
        .iter()
        .map(|p| {
            p.policy
                .as_ref()
                .unwrap()
                .episode(paper(p.regression))
                .added
                .len()
        })
        .sum();
    assert_eq!(l.uses.iter().sum::<u32>() as usize, views);
    // The report carries the per-pepper views and the ECE rows.
    let settings = crate::report::Settings {
        trees: 60,
        m_try: 2,
        seed: 5,
        costs: COSTS,
        move_times_s: TIMES,
        learned: Some(settings()),
    };
    let e = crate::report::variety_evaluation(Variety::Red, &with, settings, 0.0);
    let json = serde_json::to_value(&e).unwrap();
    let p0 = &json["predictions"][0];
    assert!(p0["learned_added"].is_array());
    assert_eq!(p0["set_votes"].as_array().unwrap().len(), 32);
    assert_eq!(json["calibration"].as_array().unwrap().len(), 6);
    let plain_json = serde_json::to_value(crate::report::variety_evaluation(
        Variety::Red,
        &plain,
        crate::report::Settings {
            learned: None,
            ..settings
        },
        0.0,
    ))
    .unwrap();
    assert_eq!(plain_json["methods"], {
        let mut m = json["methods"].clone();
        m.as_array_mut().unwrap().pop();
        m
    });
    assert!(plain_json["predictions"][0].get("learned_added").is_none());
}

#[test]
fn asymmetric_costs_price_eq_7_and_move_the_verdict() {
    let rs = recs(23);
    let asym = LearnedSettings {
        c_false_mature: Some(0.6),
        c_false_immature: Some(0.1),
        max_extra_views: 2,
    };
    let mut opts = options(CalibrationKind::Platt);
    opts.semantics.costs = asym.resolve(COSTS);
    let preds = loo_predictions_with(&rs, params(), Some((opts, asym)), None).unwrap();
    let m = evaluate::all_methods(&preds, COSTS, &TIMES, 5);
    for r in &m {
        let want = f64::from(r.confusion.fp) * 0.6 + f64::from(r.confusion.fn_) * 0.1;
        assert!(
            (r.misclassification_cost - want).abs() < 1e-12,
            "{:?}",
            r.method
        );
    }
    // Costlier false matures: the learned method calls mature no more often
    // than with symmetric costs.
    let sym = loo_predictions_with(
        &rs,
        params(),
        Some((options(CalibrationKind::Platt), settings())),
        None,
    )
    .unwrap();
    let called = |ps: &[evaluate::PepperPrediction]| {
        evaluate::outcomes(Method::Learned, ps, COSTS, &TIMES, 5)
            .iter()
            .filter(|o| o.predicted_mature)
            .count()
    };
    assert!(called(&preds) <= called(&sym));
}

#[test]
fn csv_round_trips_every_view_set() {
    let rs = recs(24);
    let mut buf = Vec::new();
    records::write_csv(&mut buf, &rs).unwrap();
    let text = String::from_utf8(buf.clone()).unwrap();
    assert_eq!(text.lines().count(), 1 + 32 * rs.len());
    assert!(
        text.lines()
            .next()
            .unwrap()
            .ends_with("box_share_5,visible_fraction")
    );
    let mut back = records::read_csv(&buf[..], "mem").unwrap();
    let mut want = rs.clone();
    let key = |r: &records::PepperFeatures| (r.variety, r.pepper_id, r.repetition);
    back.sort_by_key(key);
    want.sort_by_key(key);
    assert_eq!(back, want);
    // A missing view set is named.
    let cut: Vec<&str> = text.lines().filter(|l| !l.contains(",0+2+4,")).collect();
    let e = records::read_csv(cut.join("\n").as_bytes(), "c.csv")
        .unwrap_err()
        .to_string();
    assert!(e.contains("no row for viewpoints 0+2+4"), "{e}");
    // Mixed records refuse to be written.
    let mut mixed = rs.clone();
    mixed[0].policy = None;
    assert!(records::write_csv(&mut Vec::new(), &mixed).is_err());
}
