//! Dataset folders of RealSense recordings give the verdicts of the PNG
//! folders they were recorded from, through every program that reads them:
//! `pepper-agent offline`, `pepper-train evaluate`, and `pepper-agent run`
//! with a `kind = "folder"` camera against the emulated arm; and
//! `pepper-agent record` with that camera records the PNG folder's views.
//!
//! A PNG dataset of six red peppers of the simulated board
//! (`pepper_sim::SimDataset`, seed [`SEED`], three immature and three mature,
//! 640x480) is written by the release `bench-dataset sim` (rendering and PNG
//! coding are slow in debug); each view is recorded into `view<i>.bag` with
//! `scripts/make-recording.sh` (pyrealsense2 software device, two frame
//! pairs) in a twin folder beside the same JSONs; a 50-tree model is trained
//! on the PNG folder. The programs are built in release with the
//! `realsense` feature. Needs the SDK: run through `scripts/test-realsense.sh`.
#![cfg(feature = "realsense")]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Instant;

use pepper_bench_tests::{
    RunResult, RunSpec, binaries, check_invariants, offline_verdicts_of, repo_root, run_bench,
    run_ok, run_record, sim_board, train_model,
};
use pepper_formats::dataset::{
    DatasetSource, FolderDataset, ShotLabel, View, read_labels, write_labels,
};
use serde_json::Value;

/// Seed of the simulated dataset.
const SEED: u64 = 11;
/// Peppers of each maturity.
const PER_CLASS: usize = 3;
/// Trees of the model.
const TREES: usize = 50;

/// Starts scripts/make-recording.sh on all six views of shot folder `shot`.
fn start_recording(shot: &Path, out: &Path) -> Child {
    Command::new("bash")
        .arg(repo_root().join("scripts/make-recording.sh"))
        .arg(shot)
        .arg("--out")
        .arg(out)
        .args(["--views", "0", "1", "2", "3", "4", "5"])
        // Two pairs: playback never delivers the first depth frame.
        .args(["--frames", "2"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting make-recording.sh")
}

/// The PNG dataset and its recorded twin (`view<i>.bag` and `view<i>.json`
/// only) under `root`.
fn make_datasets(root: &Path) -> (PathBuf, PathBuf, Vec<ShotLabel>) {
    let (png, bag) = (root.join("png"), root.join("bag"));
    let t = Instant::now();
    run_ok(
        Command::new(&binaries().dataset)
            .arg("sim")
            .arg(&png)
            .arg(SEED.to_string())
            .arg(PER_CLASS.to_string()),
    )
    .unwrap();
    let shots = read_labels(&png.join("labels.csv")).unwrap();
    assert_eq!(shots.len(), 2 * PER_CLASS);
    let mature = shots.iter().filter(|s| s.mature).count();
    assert_eq!(mature, PER_CLASS, "{shots:?}");
    eprintln!("PNG dataset of {} peppers: {:?}", shots.len(), t.elapsed());
    let t = Instant::now();
    std::fs::create_dir_all(&bag).unwrap();
    write_labels(&bag.join("labels.csv"), &shots).unwrap();
    // One recording process per pepper, in parallel: they mostly wait on
    // the SDK and the frame pacing.
    let children: Vec<(Child, PathBuf)> = shots
        .iter()
        .map(|s| {
            let (from, to) = (png.join(s.shot_dir()), bag.join(s.shot_dir()));
            std::fs::create_dir_all(&to).unwrap();
            for vp in 0..6 {
                let name = format!("view{vp}.json");
                std::fs::copy(from.join(&name), to.join(&name)).unwrap();
            }
            (start_recording(&from, &to), to)
        })
        .collect();
    for (child, to) in children {
        let out = child.wait_with_output().unwrap();
        assert!(
            out.status.success(),
            "make-recording.sh into {} failed: {}\n{}",
            to.display(),
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        for vp in 0..6 {
            assert!(to.join(format!("view{vp}.bag")).is_file());
            assert!(!to.join(format!("view{vp}_color.png")).exists());
        }
    }
    eprintln!("recordings: {:?}", t.elapsed());
    (png, bag, shots)
}

/// `boards/sim.toml` with the paper's rule and cheap robot time (eq. 1 fires
/// whenever the regression predicts a gain, so that extra views are taken;
/// the learned policy may take none on six peppers) and, for `folder`, a
/// `kind = "folder"` camera on that folder.
fn board(dir: &Path, name: &str, folder: Option<&Path>) -> PathBuf {
    let text = std::fs::read_to_string(sim_board()).unwrap();
    let mut text = text.replace("c_robot = 4.76e-4", "c_robot = 1.0e-6");
    assert!(
        !text.contains("\n[decision]"),
        "the sim board has no [decision] yet"
    );
    text = text.replacen("\n[link]", "\n[decision]\npolicy = \"paper\"\n\n[link]", 1);
    if let Some(folder) = folder {
        let camera = format!(
            "kind = \"folder\"\nfolder = {}",
            Value::from(folder.display().to_string())
        );
        text = text.replace("kind = \"sim\"", &camera);
    }
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    pepper_formats::board::BoardProfile::load(&path).unwrap();
    path
}

/// Removes every `seconds` field (wall times) from a JSON value.
fn without_wall_times(v: &mut Value) {
    match v {
        Value::Object(m) => {
            m.remove("seconds");
            m.values_mut().for_each(without_wall_times);
        }
        Value::Array(a) => a.iter_mut().for_each(without_wall_times),
        _ => {}
    }
}

/// `pepper-train evaluate` (leave-one-out, red) on `dataset`: its tables
/// without the wall-time line, and its JSON report without wall times.
fn evaluate(dataset: &Path, board: &Path, json: &Path) -> (String, Value) {
    let t = Instant::now();
    let out = run_ok(
        Command::new(&binaries().train)
            .arg("evaluate")
            .arg("--dataset")
            .arg(dataset)
            .args(["--variety", "red", "--trees", &TREES.to_string()])
            .arg("--board")
            .arg(board)
            .arg("--json")
            .arg(json),
    )
    .unwrap();
    eprintln!("evaluate {}: {:?}", dataset.display(), t.elapsed());
    // Without wall times ("... in 0.01 s", "total evaluation time") and the
    // report's path ("wrote ...").
    let tables: String = out
        .lines()
        .filter(|l| !l.starts_with("total evaluation time") && !l.starts_with("wrote "))
        .map(|l| match l.rsplit_once(" in ") {
            Some((head, tail)) if tail.ends_with(" s") => format!("{head}\n"),
            _ => format!("{l}\n"),
        })
        .collect();
    let mut report: Value = serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    without_wall_times(&mut report);
    (tables, report)
}

/// The bench run of all peppers with a folder camera (board `board`).
fn run(board: &Path, model: &Path, png: &Path, peppers: usize) -> RunResult {
    let t = Instant::now();
    let r = run_bench(&RunSpec {
        peppers,
        // The arm presents the peppers of the PNG folder; the agent's
        // camera reads the folder its board names.
        dataset: Some(png.display().to_string()),
        board: Some(board.to_path_buf()),
        model: Some(model.to_path_buf()),
        timeout: std::time::Duration::from_secs(180),
        ..RunSpec::default()
    })
    .unwrap();
    eprintln!("run with {}: {:?}", board.display(), t.elapsed());
    check_invariants(&r, peppers).unwrap();
    r
}

#[test]
fn realsense_recordings_give_the_verdicts_of_the_png_folder() {
    let t0 = Instant::now();
    binaries();
    eprintln!("release build: {:?}", t0.elapsed());
    let tmp = tempfile::tempdir().unwrap();
    let (png, bag, shots) = make_datasets(tmp.path());
    let n = shots.len();
    let bench = board(tmp.path(), "bench.toml", None);
    let model = tmp.path().join("model.pcm");
    let t = Instant::now();
    train_model(&png, &bench, TREES, &model).unwrap();
    eprintln!("training: {:?}", t.elapsed());

    // pepper-agent offline: identical lines (verdict, certainty, views,
    // rule, entropies).
    let t = Instant::now();
    let want = offline_verdicts_of(&bench, &model, &png, n).unwrap();
    let got = offline_verdicts_of(&bench, &model, &bag, n).unwrap();
    eprintln!("offline, both folders: {:?}", t.elapsed());
    assert_eq!(want.len(), n);
    for (w, s) in want.iter().zip(&shots) {
        assert_eq!(w["pepper_id"], s.pepper_id);
        eprintln!("offline {w}");
    }
    assert_eq!(got, want, "offline verdicts of the recordings");
    let extra = want
        .iter()
        .filter(|w| w["viewpoints"].as_array().unwrap().len() > 1)
        .count();
    eprintln!("{extra} of {n} peppers took an extra view");
    assert!(
        extra > 0,
        "no extra view: recordings of views 1-5 are untested"
    );

    // pepper-train evaluate: identical tables and report.
    let (tables_png, report_png) = evaluate(&png, &bench, &tmp.path().join("png.json"));
    let (tables_bag, report_bag) = evaluate(&bag, &bench, &tmp.path().join("bag.json"));
    eprintln!("{tables_png}");
    assert!(
        tables_png.contains("Table 3") && tables_png.contains("Table 4"),
        "{tables_png}"
    );
    assert_eq!(tables_bag, tables_png);
    assert_eq!(report_bag, report_png);

    // pepper-agent run, folder camera on the recordings and on the PNGs,
    // against the emulated arm: the same verdicts, which are the offline ones.
    let board_bag = board(tmp.path(), "folder-bag.toml", Some(&bag));
    let board_png = board(tmp.path(), "folder-png.toml", Some(&png));
    let on_bag = run(&board_bag, &model, &png, n);
    let on_png = run(&board_png, &model, &png, n);
    for ((a, b), w) in on_bag.peppers.iter().zip(&on_png.peppers).zip(&want) {
        let id = &w["pepper_id"];
        assert_eq!(&a["pepper_id"], id);
        assert_eq!(&b["pepper_id"], id);
        let (va, vb) = (&a["verdict"], &b["verdict"]);
        for key in ["mature", "certainty", "viewpoints", "degraded"] {
            assert_eq!(va[key], vb[key], "pepper {id}: {key}, recordings vs PNGs");
        }
        assert_eq!(va["degraded"], false, "pepper {id}");
        assert_eq!(va["mature"], w["mature"], "pepper {id}");
        assert_eq!(va["viewpoints"], w["viewpoints"], "pepper {id}");
        assert_eq!(
            va["certainty"].as_f64().map(|c| c as f32),
            w["certainty"].as_f64().map(|c| c as f32),
            "pepper {id}"
        );
    }
    assert_eq!(on_bag.log.len(), n);

    // pepper-agent record with the camera playing the recordings: the
    // recorded dataset holds the PNG folder's views (without its truth
    // masks), so it gives the same verdicts again.
    let t = Instant::now();
    let recorded = tmp.path().join("recorded");
    let r = run_record(
        &RunSpec {
            peppers: n,
            board: Some(board_bag.clone()),
            timeout: std::time::Duration::from_secs(180),
            ..RunSpec::default()
        },
        &png,
        &png.join("labels.csv"),
        &recorded,
        &[],
    )
    .unwrap();
    eprintln!("record from the recordings: {:?}", t.elapsed());
    let ctx = format!("{}\n{}", r.arm_stderr, r.recorder_stderr);
    assert!(r.recorder_exit.is_some_and(|s| s.success()), "{ctx}");
    assert!(
        r.peppers.iter().all(|p| p["outcome"] == "recorded"),
        "{ctx}"
    );
    let (src, out) = (
        FolderDataset::open(&png).unwrap(),
        FolderDataset::open(&recorded).unwrap(),
    );
    assert_eq!(out.labels(), src.labels());
    for shot in src.labels() {
        for (a, b) in src
            .load_shot(shot)
            .unwrap()
            .into_iter()
            .zip(out.load_shot(shot).unwrap())
        {
            let what = format!("pepper {} view {}", shot.pepper_id, a.viewpoint);
            assert!(b.truth_mask.is_none(), "{what}");
            assert_eq!(
                View {
                    truth_mask: None,
                    ..a
                },
                b,
                "{what}"
            );
        }
    }
    let again = offline_verdicts_of(&bench, &model, &recorded, n).unwrap();
    assert_eq!(again, want, "offline verdicts of the recorded dataset");
    eprintln!("total: {:?}", t0.elapsed());
}
