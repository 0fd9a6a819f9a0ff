//! The feature cache: records read back equal the extracted ones exactly,
//! in the shots' order, and the key changes with the dataset's files and the
//! board profile.

use model_export::{extract, feature_cache};
use pepper_core::Variety;
use pepper_formats::board::BoardProfile;
use pepper_formats::dataset::{DatasetSource, DatasetSpec, FolderDataset, ShotLabel};
use pepper_sim::{Rig, SimDataset, SimParams, write_shots};
use std::path::Path;
use std::process::Command;

fn board() -> BoardProfile {
    BoardProfile::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../boards/sim.toml")).unwrap()
}

/// Two main-set shots and one repeatability shot (whose records count
/// repetitions from 1, the labels from 0).
fn shots(sim: &SimDataset) -> Vec<ShotLabel> {
    let mut labels: Vec<ShotLabel> = sim
        .labels()
        .iter()
        .filter(|l| l.repetition.is_none())
        .take(2)
        .cloned()
        .collect();
    labels.extend(sim.labels().iter().find(|l| l.repetition == Some(1)));
    assert_eq!(labels.len(), 3);
    labels
}

#[test]
fn entries_round_trip_and_keys_follow_the_content() {
    let board = board();
    let sim = SimDataset::new(
        12,
        Some(Variety::Yellow),
        SimParams::default(),
        Rig::from_profile(&board),
    );
    let labels = shots(&sim);
    let data = tempfile::tempdir().unwrap();
    let sim = SimDataset::new(
        12,
        Some(Variety::Yellow),
        SimParams::default(),
        Rig::from_profile(&board),
    );
    write_shots(&sim, &labels, data.path(), false).unwrap();
    let files = FolderDataset::open(data.path()).unwrap();
    let recs = extract::records(&files, &board, 2, &|| {}).unwrap();
    assert!(recs.iter().all(|r| r.policy.is_some()));

    let spec = DatasetSpec::Folder(data.path().to_path_buf());
    let key = feature_cache::key(&spec, &labels, &board).unwrap();
    assert_eq!(feature_cache::key(&spec, &labels, &board).unwrap(), key);
    let cache = tempfile::tempdir().unwrap();
    let entry = feature_cache::entry(&cache.path().join("sub"), key);
    feature_cache::write(&entry, &recs).unwrap();
    assert_eq!(feature_cache::read(&entry, &labels).unwrap(), recs);
    // Another order of the shots reads back in that order.
    let reversed: Vec<_> = labels.iter().rev().cloned().collect();
    let back = feature_cache::read(&entry, &reversed).unwrap();
    assert_eq!(back, recs.iter().rev().cloned().collect::<Vec<_>>());
    // An entry without exactly the shots asked for does not fit, by name.
    let err = feature_cache::read(&entry, &labels[..2]).unwrap_err();
    assert!(
        format!("{err:#}").contains(&entry.display().to_string())
            && format!("{err:#}").contains("holds 3 shots, 2 asked for"),
        "{err:#}"
    );
    let mut other = labels.clone();
    other[2].repetition = Some(2);
    let err = format!("{:#}", feature_cache::read(&entry, &other).unwrap_err());
    assert!(
        err.contains("holds 3 shots but not") && err.contains("repetition 3"),
        "{err}"
    );
    other[2].repetition = Some(1);
    other[0].class = if other[0].class == 2 { 3 } else { 2 };
    let err = format!("{:#}", feature_cache::read(&entry, &other).unwrap_err());
    assert!(err.contains("differs from its label"), "{err}");
    // A different order, a changed board or one changed byte: another key.
    assert_ne!(feature_cache::key(&spec, &reversed, &board).unwrap(), key);
    let mut b2 = board.clone();
    b2.segment.yellow.min_value += 1;
    assert_ne!(feature_cache::key(&spec, &labels, &b2).unwrap(), key);
    let view = data
        .path()
        .join(labels[1].shot_dir())
        .join("view3_depth.png");
    let mut bytes = std::fs::read(&view).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 1;
    std::fs::write(&view, bytes).unwrap();
    assert_ne!(feature_cache::key(&spec, &labels, &board).unwrap(), key);
}

#[test]
fn the_directory_follows_the_flags_and_the_environment() {
    let d = Path::new("/some/where");
    assert_eq!(feature_cache::directory(Some(d), false).as_deref(), Some(d));
    assert_eq!(feature_cache::directory(Some(d), true), None);
    if let Some(x) = std::env::var_os("XDG_CACHE_HOME").filter(|v| !v.is_empty()) {
        assert_eq!(
            feature_cache::directory(None, false),
            Some(Path::new(&x).join("pepper-train/features"))
        );
    }
}

/// Runs `pepper-train features` on `dataset` with the cache `cache`,
/// writing `csv`; returns its stderr (panics if it fails).
fn features(dataset: &Path, cache: &Path, csv: &Path) -> String {
    let out = features_command(dataset, cache, csv).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{err}");
    err
}

fn features_command(dataset: &Path, cache: &Path, csv: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_pepper-train"));
    c.arg("features")
        .arg("--dataset")
        .arg(dataset)
        .arg("--feature-cache")
        .arg(cache)
        .arg("--csv")
        .arg(csv);
    c
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), target).unwrap();
        }
    }
}

fn cache_entries(cache: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(cache)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

/// Issue 24: the cache never stands in the way. A copied or renamed dataset
/// (with repeatability shots) reads the entry of the original; two processes
/// filling one entry at once both succeed; an entry that does not fit is
/// replaced with a warning.
#[test]
fn copies_renames_concurrent_runs_and_bad_entries() {
    let board = board();
    let sim = || {
        SimDataset::new(
            5,
            Some(Variety::Red),
            SimParams::default(),
            Rig::from_profile(&board),
        )
    };
    let labels = shots(&sim());
    let work = tempfile::tempdir().unwrap();
    let w = work.path();
    let original = w.join("original");
    write_shots(&sim(), &labels, &original, false).unwrap();
    let cache = w.join("cache");

    let err = features(&original, &cache, &w.join("a.csv"));
    assert!(!err.contains("from the cache"), "{err}");
    let entries = cache_entries(&cache);
    assert_eq!(entries.len(), 1, "{entries:?}");
    let expected = std::fs::read(w.join("a.csv")).unwrap();
    // The repeatability shot is in the CSV (repetition 2 = label 1).
    let text = String::from_utf8_lossy(&expected).into_owned();
    let reps: std::collections::BTreeSet<_> = text
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(5))
        .collect();
    assert_eq!(reps, ["", "2"].into_iter().collect(), "{text}");

    // The same dataset again, a copy, the original renamed: cache hits,
    // the same bytes, no new entry.
    let copy = w.join("copy");
    copy_dir(&original, &copy);
    let renamed = w.join("renamed");
    std::fs::rename(&original, &renamed).unwrap();
    for (n, ds) in [&copy, &renamed].into_iter().enumerate() {
        let csv = w.join(format!("hit{n}.csv"));
        let err = features(ds, &cache, &csv);
        assert!(err.contains("features of 3 shots from the cache"), "{err}");
        assert!(!err.contains("ignored"), "{err}");
        assert_eq!(std::fs::read(&csv).unwrap(), expected);
    }
    assert_eq!(cache_entries(&cache), entries);

    // An entry that does not fit (truncated; other shots) is ignored with a
    // warning naming it, and replaced by the fresh features.
    let entry = cache.join(&entries[0]);
    let good = std::fs::read(&entry).unwrap();
    for bad in [
        good[..good.len() / 2].to_vec(),
        String::from_utf8_lossy(&good)
            .lines()
            .filter(|l| l.split(',').nth(5) != Some("2"))
            .map(|l| format!("{l}\n"))
            .collect::<String>()
            .into_bytes(),
    ] {
        std::fs::write(&entry, &bad).unwrap();
        let csv = w.join("bad.csv");
        let err = features(&copy, &cache, &csv);
        assert!(
            err.contains("feature cache entry ignored") && err.contains(&entries[0]),
            "{err}"
        );
        assert_eq!(std::fs::read(&csv).unwrap(), expected);
        assert_eq!(
            std::fs::read(&entry).unwrap(),
            good,
            "the entry is replaced"
        );
    }

    // Two processes extracting the same dataset into an empty cache at once.
    let cache2 = w.join("cache2");
    let mut children: Vec<_> = (0..2)
        .map(|n| {
            let csv = w.join(format!("both{n}.csv"));
            let child = features_command(&renamed, &cache2, &csv)
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap();
            (child, csv)
        })
        .collect();
    for (child, csv) in children.drain(..) {
        let out = child.wait_with_output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert_eq!(std::fs::read(&csv).unwrap(), expected);
    }
    // One complete entry, no temporary file left.
    assert_eq!(cache_entries(&cache2), entries);
    assert_eq!(std::fs::read(cache2.join(&entries[0])).unwrap(), good);
}
