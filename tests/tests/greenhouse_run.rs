//! The agent against the emulated arm in the greenhouse scene
//! (`sim-greenhouse:SEED`, rendered by the arm as the agent asks for views):
//! every pepper answered, and the decision log carries each used view's
//! visible fraction by the frame's truth (issue 22 section 5), the same
//! number the simulator's truth holds for that view. A lab run logs none.

use pepper_bench_tests::{RunSpec, check_invariants, run_bench};
use pepper_formats::dataset::{DatasetSource, SimScene};

#[test]
fn the_log_carries_the_truths_visible_fraction_of_every_view_used() {
    let (n, seed) = (3, 2);
    let r = run_bench(&RunSpec {
        peppers: n,
        dataset: Some(format!("sim-greenhouse:{seed}")),
        ..RunSpec::default()
    })
    .unwrap();
    check_invariants(&r, n).unwrap();
    let sim = pepper_sim::SimDataset::paper_in(SimScene::Greenhouse, seed);
    let mut views_checked = 0;
    for line in r.log.iter().filter(|l| l["verdict"].is_object()) {
        let id = line["pepper_id"].as_u64().unwrap();
        let shot = sim
            .labels()
            .iter()
            .find(|l| u64::from(l.pepper_id) == id && l.repetition.is_none())
            .unwrap_or_else(|| panic!("pepper {id} is not in sim-greenhouse:{seed}"));
        let views: Vec<u8> = line["views"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as u8)
            .collect();
        let logged = line["visible_fractions"]
            .as_array()
            .unwrap_or_else(|| panic!("no visible_fractions in {line}"));
        assert_eq!(logged.len(), views.len(), "{line}");
        for (&v, f) in views.iter().zip(logged) {
            let truth = sim.load_view(shot, v).unwrap().truth.unwrap();
            let f = f
                .as_f64()
                .unwrap_or_else(|| panic!("view {v}: {f} in {line}"));
            assert!((0.0..=1.0).contains(&f), "{f}");
            // Logged as f32 through JSON: equal to the truth's f32.
            assert_eq!(f as f32, truth.visible_fraction, "pepper {id} view {v}");
            views_checked += 1;
        }
    }
    assert!(views_checked >= n, "{views_checked} views checked");
}

#[test]
fn a_lab_run_logs_no_visible_fraction() {
    let r = run_bench(&RunSpec {
        peppers: 2,
        dataset: Some("sim:2".into()),
        ..RunSpec::default()
    })
    .unwrap();
    check_invariants(&r, 2).unwrap();
    assert!(!r.log.is_empty());
    assert!(
        r.log.iter().all(|l| l.get("visible_fractions").is_none()),
        "{:?}",
        r.log
    );
}
