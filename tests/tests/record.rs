//! `pepper-agent record` against the emulated arm on a pty: the recorded
//! dataset holds exactly the frames the arm's camera took, at the poses it
//! reported; failed moves leave no half shot, and a second run completes
//! the dataset.

use std::path::Path;
use std::process::Command;

use pepper_bench_tests::{RecordRun, RunSpec, binaries, run_record};
use pepper_formats::dataset::{DatasetSource, FolderDataset, read_labels};
use serde_json::Value;

/// A dataset of `n` synthetic peppers written by the release `bench-dataset`.
fn source_dataset(dir: &Path, n: u32) -> FolderDataset {
    let out = Command::new(&binaries().dataset)
        .arg(dir)
        .arg(n.to_string())
        .arg("11")
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    FolderDataset::open(dir).unwrap()
}

/// Every shot recorded in `out` equals the source's: same labels row, and
/// per view the same colour, depth, intrinsics, depth scale and pose.
fn assert_same_shots(source: &FolderDataset, out: &Path) -> usize {
    let recorded = FolderDataset::open(out).unwrap();
    for shot in recorded.labels() {
        let want = source
            .labels()
            .iter()
            .find(|l| l.pepper_id == shot.pepper_id)
            .expect("a recorded shot is a labelled one");
        assert_eq!(shot, want);
        let a = source.load_shot(want).unwrap();
        let b = recorded.load_shot(shot).unwrap();
        assert_eq!(a.len(), 6);
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x, y, "pepper {} view {}", shot.pepper_id, x.viewpoint);
        }
    }
    recorded.labels().len()
}

fn outcomes(r: &RecordRun) -> Vec<String> {
    r.peppers
        .iter()
        .map(|p| p["outcome"].as_str().unwrap_or("?").to_string())
        .collect()
}

fn moves_executed_once(r: &RecordRun) -> usize {
    let moves = r.summary["moves"].as_array().expect("moves").clone();
    for m in &moves {
        assert_eq!(m["executions"], 1, "a move ran twice: {m}");
    }
    moves.len()
}

#[test]
fn record_saves_the_six_views_the_arm_took() {
    let tmp = tempfile::tempdir().unwrap();
    let n = 4;
    let source = source_dataset(&tmp.path().join("source"), n);
    let labels = tmp.path().join("source/labels.csv");
    let out = tmp.path().join("recorded");
    let spec = RunSpec {
        peppers: n as usize,
        // Every frame twice: still one execution per move.
        faults: vec!["duplicate=0.3".into()],
        ..RunSpec::default()
    };
    let r = run_record(&spec, &tmp.path().join("source"), &labels, &out, &[]).unwrap();
    let ctx = format!("{}\n{}", r.arm_stderr, r.recorder_stderr);
    assert_eq!(outcomes(&r), vec!["recorded"; n as usize], "{ctx}");
    assert!(
        r.recorder_exit.is_some_and(|s| s.success()),
        "the recorder must stop by itself once complete: {ctx}"
    );
    assert!(
        r.recorder_stderr.contains("4 shots recorded (4 in"),
        "{ctx}"
    );
    assert_eq!(moves_executed_once(&r), 5 * n as usize);
    // Each move went to viewpoints 1..=5 in order, per pepper.
    let moves = r.summary["moves"].as_array().unwrap();
    for id in 1..=n {
        let vps: Vec<u64> = moves
            .iter()
            .filter(|m| m["pepper_id"] == id)
            .map(|m| m["viewpoint"].as_u64().unwrap())
            .collect();
        assert_eq!(vps, vec![1, 2, 3, 4, 5], "pepper {id}");
    }
    assert_eq!(assert_same_shots(&source, &out), n as usize);
    assert_eq!(
        read_labels(&out.join("labels.csv")).unwrap(),
        source.labels()
    );
    assert!(!out.join(".partial").exists());
    let recorded: Vec<&Value> = r
        .log
        .iter()
        .filter(|l| l["outcome"] == "recorded")
        .collect();
    assert_eq!(recorded.len(), n as usize, "{:?}", r.log);
    for l in &recorded {
        let vps: Vec<u64> = l["views"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v["viewpoint"].as_u64().unwrap())
            .collect();
        assert_eq!(vps, vec![0, 1, 2, 3, 4, 5]);
        assert_eq!(l["shot_dir"], format!("peppers/{}", l["pepper_id"]));
    }

    // A complete dataset: a second run has nothing to do.
    let again = Command::new(&binaries().agent)
        .args(["record", "--board"])
        .arg(pepper_bench_tests::sim_board())
        .arg("--out")
        .arg(&out)
        .arg("--labels")
        .arg(&labels)
        .arg("--port")
        .arg(tmp.path().join("no-such-port"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(again.status.success(), "{stderr}");
    assert!(
        stderr.contains("0 shots recorded (4 in") && stderr.contains("0 labelled shots missing"),
        "{stderr}"
    );
}

#[test]
fn failed_moves_leave_no_half_shot_and_a_second_run_completes() {
    let tmp = tempfile::tempdir().unwrap();
    let n = 4;
    let source = source_dataset(&tmp.path().join("source"), n);
    let labels = tmp.path().join("source/labels.csv");
    let out = tmp.path().join("recorded");
    let dataset = tmp.path().join("source");
    let spec = RunSpec {
        peppers: n as usize,
        faults: vec!["no-arrival=0.15".into()],
        fault_seed: 3,
        arrival_timeout_s: 0.5,
        ..RunSpec::default()
    };
    let first = run_record(&spec, &dataset, &labels, &out, &[]).unwrap();
    let ctx = format!("{}\n{}", first.arm_stderr, first.recorder_stderr);
    let got = outcomes(&first);
    let failed = got.iter().filter(|o| *o == "error").count();
    assert!(failed > 0, "no move was lost: {got:?} {}", first.summary);
    assert_eq!(
        failed + got.iter().filter(|o| *o == "recorded").count(),
        n as usize
    );
    assert!(
        first.recorder_exit.is_none(),
        "incomplete: it keeps serving. {ctx}"
    );
    let errors: Vec<&Value> = first
        .log
        .iter()
        .filter(|l| l["outcome"] == "error")
        .collect();
    assert_eq!(errors.len(), failed);
    for e in &errors {
        assert!(
            e["reason"].as_str().unwrap().contains("arrival timeout"),
            "{e}"
        );
    }
    assert_eq!(assert_same_shots(&source, &out), n as usize - failed);
    // Only whole shots: the failed peppers have no folder, and nothing is staged.
    for p in first.peppers.iter().filter(|p| p["outcome"] == "error") {
        let dir = out.join(format!("peppers/{}", p["pepper_id"]));
        assert!(!dir.exists(), "{} exists", dir.display());
    }
    assert!(
        !out.join(".partial").exists(),
        "unfinished shots left behind"
    );

    // The second run without faults, presenting every pepper again (so the
    // recorder keeps serving): recorded peppers are refused, the rest recorded.
    let spec = RunSpec {
        peppers: n as usize,
        ..RunSpec::default()
    };
    let second = run_record(&spec, &dataset, &labels, &out, &["--keep-serving"]).unwrap();
    let ctx = format!("{}\n{}", second.arm_stderr, second.recorder_stderr);
    let got = outcomes(&second);
    assert_eq!(
        got.iter().filter(|o| *o == "recorded").count(),
        failed,
        "{got:?} {ctx}"
    );
    assert_eq!(
        got.iter().filter(|o| *o == "error").count(),
        n as usize - failed
    );
    let refused = second.log.iter().filter(|l| {
        l["outcome"] == "error"
            && l["reason"]
                .as_str()
                .is_some_and(|r| r.contains("every labelled shot is recorded"))
    });
    assert_eq!(refused.count(), n as usize - failed, "{:?}", second.log);
    assert_eq!(assert_same_shots(&source, &out), n as usize);
    assert_eq!(moves_executed_once(&second), 5 * failed);
}
