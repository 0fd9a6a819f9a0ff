//! `pepper-sim` never replaces a user's files: dataset outputs go only into
//! new, empty or its own unfinished folders, and labels are written last.

use pepper_formats::dataset::{DatasetSource, ShotLabel, Split};
use pepper_sim::dataset::DATASET_MARKER;
use pepper_sim::{SimDataset, write_shots};
use std::process::Command;

fn two_shots(ds: &SimDataset) -> Vec<ShotLabel> {
    ds.labels()
        .iter()
        .filter(|l| l.split == Split::Train)
        .take(2)
        .copied()
        .collect()
}

#[test]
fn a_non_empty_folder_that_is_not_ours_is_refused() {
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("labels.csv"), "the user's").unwrap();
    let ds = SimDataset::paper(3);
    let e = write_shots(&ds, &two_shots(&ds), d.path(), false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("not empty") && e.contains(DATASET_MARKER), "{e}");
    assert_eq!(
        std::fs::read(d.path().join("labels.csv")).unwrap(),
        b"the user's"
    );
    // The program too, before rendering anything.
    let o = Command::new(env!("CARGO_BIN_EXE_pepper-sim"))
        .args(["dataset", "--out", d.path().to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("not empty"), "{err}");
}

fn shots_in(out: &std::path::Path) -> usize {
    std::fs::read_dir(out.join("peppers")).map_or(0, |d| d.count())
}

/// Starts `pepper-sim dataset` on `out`, waits until it has more than
/// `after` shots in place, and kills it.
fn run_and_stop(out: &std::path::Path, after: usize) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_pepper-sim"))
        .args([
            "dataset",
            "--variety",
            "red",
            "--out",
            out.to_str().unwrap(),
        ])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while shots_in(out) <= after && t0.elapsed().as_secs() < 120 {
        assert!(
            child.try_wait().unwrap().is_none(),
            "pepper-sim exited early"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(shots_in(out) > after, "no new shot in 120 s");
}

#[test]
fn a_stopped_run_leaves_no_labels_and_a_rerun_continues_it() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("data");
    run_and_stop(&out, 0);
    assert!(
        !out.join("labels.csv").exists(),
        "a stopped run must not leave labels naming missing shots"
    );
    assert!(out.join(DATASET_MARKER).is_file());
    // The same settings take the folder again and keep its shots.
    let before = shots_in(&out);
    run_and_stop(&out, before);
    assert!(!out.join("labels.csv").exists());
    // Other settings do not.
    let o = Command::new(env!("CARGO_BIN_EXE_pepper-sim"))
        .args(["dataset", "--seed", "9", "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("other settings"),
        "{err}"
    );
}

#[test]
fn a_complete_output_is_the_users() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("data");
    let ds = SimDataset::paper(3);
    let shots = two_shots(&ds);
    write_shots(&ds, &shots, &out, false).unwrap();
    assert!(out.join("labels.csv").is_file() && !out.join(DATASET_MARKER).exists());
    assert!(!out.join(".staging").exists());
    assert_eq!(
        pepper_formats::dataset::FolderDataset::open(&out)
            .unwrap()
            .labels(),
        &shots[..]
    );
    let e = write_shots(&ds, &shots, &out, false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("not empty"), "{e}");
}

/// Issue 24 §3: `preview --out`, the pictures of `frames --out` and `arm
/// --report` refuse a path holding a file of another kind (a model, a
/// dataset's labels, a decision log), naming it, before rendering or opening
/// a port, and leave it as it was, unless `--force`.
#[test]
fn outputs_over_files_of_another_kind_are_refused_unless_forced() {
    let d = tempfile::tempdir().unwrap();
    let sim = |args: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_pepper-sim"))
            .args(args)
            .output()
            .unwrap();
        (
            o.status.success(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let model = d.path().join("m.pcm");
    std::fs::write(&model, b"PEPM\x03\x00rest of a model").unwrap();
    let labels = d.path().join("labels.csv");
    std::fs::write(
        &labels,
        "pepper_id,variety,class,mature,coloured_fraction,split,repetition\n",
    )
    .unwrap();
    for (over, what) in [
        (&model, "a model file (.pcm, magic `PEPM`)"),
        (&labels, "a dataset's labels.csv"),
    ] {
        let (ok, err) = sim(&["preview", "--out", over.to_str().unwrap()]);
        assert!(
            !ok && err.contains(&format!(
                "{}: holds {what}, but this command writes a PNG image there",
                over.display()
            )),
            "{err}"
        );
    }
    assert_eq!(
        std::fs::read(&model).unwrap(),
        b"PEPM\x03\x00rest of a model"
    );

    let frames = d.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    let report = frames.join("p1_view3_mask.png");
    std::fs::write(&report, "{\"pepper_id\": 1}").unwrap();
    let (ok, err) = sim(&["frames", "--out", frames.to_str().unwrap(), "--pepper", "1"]);
    assert!(
        !ok && err.contains(
            "p1_view3_mask.png: holds a JSON document, but this command writes a PNG image"
        ),
        "{err}"
    );
    assert!(
        !frames.join("p1_view0_color.png").exists(),
        "nothing rendered"
    );

    let log = d.path().join("pepper-decisions.jsonl");
    let line = "{\"time_unix_ms\":1,\"controller_nonce\":\"0000000000000005\"}\n";
    std::fs::write(&log, line).unwrap();
    let (ok, err) = sim(&[
        "arm",
        "--port",
        d.path().join("no-such-port").to_str().unwrap(),
        "--spool",
        d.path().join("spool").to_str().unwrap(),
        "--dataset",
        "sim:1",
        "--report",
        log.to_str().unwrap(),
    ]);
    assert!(
        !ok && err.contains("--report")
            && err.contains("holds a decision log (JSON lines with controller_nonce), but this command writes a JSON-lines file"),
        "{err}"
    );
    assert_eq!(std::fs::read_to_string(&log).unwrap(), line);

    // --force replaces the labels with the contact sheet.
    let (ok, err) = sim(&["preview", "--out", labels.to_str().unwrap(), "--force"]);
    assert!(ok, "{err}");
    assert!(
        std::fs::read(&labels)
            .unwrap()
            .starts_with(b"\x89PNG\r\n\x1a\n")
    );
}
