//! The agent and the emulated arm as two processes on a pty: a clean run
//! matching an in-process run, and one run per fault.

use std::sync::Arc;

use pepper_agent::board::BoardProfile;
use pepper_agent::dataset::{DatasetSource, FolderDataset};
use pepper_agent::runtime::classifier::{ClassifierConfig, PepperClassifier, classify_offline};
use pepper_agent::runtime::setup::Setup;
use pepper_bench_tests::{RunSpec, check_invariants, fixture, injected, run_bench};

/// The in-process verdicts of the first `n` peppers: (id, mature, certainty, views).
fn offline(n: usize) -> Vec<(u64, bool, f64, Vec<u8>)> {
    let f = fixture();
    let setup = Setup::load(&f.board, &f.model).unwrap();
    let source = FolderDataset::open(&f.dataset).unwrap();
    let board: BoardProfile = setup.board.clone();
    std::thread::Builder::new()
        .stack_size(64 << 20)
        .spawn(move || {
            let mut c = PepperClassifier::new(
                Arc::new(setup.model.clone()),
                ClassifierConfig::from_setup(&setup),
                board.camera.width,
                board.camera.height,
            )
            .unwrap();
            source.labels()[..n]
                .iter()
                .map(|l| {
                    let v = classify_offline(&mut c, &source, l).unwrap();
                    (u64::from(v.pepper_id), v.mature, v.certainty, v.viewpoints)
                })
                .collect()
        })
        .unwrap()
        .join()
        .unwrap()
}

#[test]
fn clean_run_matches_the_in_process_run() {
    let n = 30;
    let r = run_bench(&RunSpec {
        peppers: n,
        ..RunSpec::default()
    })
    .unwrap();
    eprintln!("clean run of {n} peppers: {:?}", r.elapsed);
    check_invariants(&r, n).unwrap();
    let want = offline(n);
    let mut extra = 0;
    for (p, (id, mature, certainty, views)) in r.peppers.iter().zip(&want) {
        let v = &p["verdict"];
        assert_eq!(p["pepper_id"].as_u64(), Some(*id));
        assert_eq!(v["mature"].as_bool(), Some(*mature), "pepper {id}");
        assert_eq!(v["certainty"].as_f64(), Some(*certainty as f32 as f64), "pepper {id}");
        let got: Vec<u8> = v["viewpoints"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_u64().unwrap() as u8)
            .collect();
        assert_eq!(&got, views, "pepper {id}");
        assert_eq!(v["degraded"], false);
        extra += usize::from(views.len() > 1);
    }
    assert!(extra > 0, "no pepper took an extra view: the move path is untested");
    assert_eq!(r.log.len(), n);
}
