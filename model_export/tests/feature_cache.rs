//! The feature cache: records read back equal the extracted ones exactly,
//! in the shots' order, and the key changes with the dataset's files and the
//! board profile.

use model_export::{extract, feature_cache};
use pepper_core::Variety;
use pepper_formats::board::BoardProfile;
use pepper_formats::dataset::{DatasetSource, DatasetSpec, FolderDataset, Subset};
use pepper_sim::{Rig, SimDataset, SimParams, write_shots};
use std::path::Path;

fn board() -> BoardProfile {
    BoardProfile::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../boards/sim.toml")).unwrap()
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
    let labels: Vec<_> = Subset::first_per_class(sim, 1)
        .labels()
        .iter()
        .filter(|l| l.repetition.is_none())
        .take(3)
        .cloned()
        .collect();
    assert_eq!(labels.len(), 3);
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
    // An entry without exactly the shots asked for is refused, by name.
    let err = feature_cache::read(&entry, &labels[..2]).unwrap_err();
    assert!(
        format!("{err:#}").contains(&entry.display().to_string()),
        "{err:#}"
    );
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
