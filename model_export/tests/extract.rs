//! Features from the simulated board through the agent's perception: in
//! memory (`sim:SEED`) and from the written files give the same records, and
//! the records separate the classes the way colour should.

use model_export::extract;
use pepper_core::Variety;
use pepper_formats::board::BoardProfile;
use pepper_formats::dataset::{DatasetSource, FolderDataset, Split, Subset};
use pepper_sim::{Rig, SimDataset, SimParams, write_shots};
use std::path::Path;

fn board() -> BoardProfile {
    BoardProfile::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../boards/sim.toml")).unwrap()
}

#[test]
fn in_memory_and_written_files_give_identical_records() {
    let board = board();
    let sim = SimDataset::new(
        11,
        Some(Variety::Red),
        SimParams::default(),
        Rig::from_profile(&board),
    );
    let train = Subset::new(sim, "train split", |s| s.split == Split::Train);
    let shots = Subset::first_per_class(train, 1);
    assert_eq!(shots.labels().len(), 3);
    let mem = extract::records(&shots, &board, 2, &|| {}).unwrap();

    let dir = tempfile::tempdir().unwrap();
    let sim = SimDataset::new(
        11,
        Some(Variety::Red),
        SimParams::default(),
        Rig::from_profile(&board),
    );
    write_shots(&sim, shots.labels(), dir.path(), false).unwrap();
    let files = FolderDataset::open(dir.path()).unwrap();
    let disk = extract::records(&files, &board, 2, &|| {}).unwrap();
    assert_eq!(mem, disk);

    for r in &mem {
        assert!(
            r.view0.iter().chain(r.all.iter()).all(|f| f.is_finite()),
            "{r:?}"
        );
        assert!(
            r.entropies.iter().all(|e| (0.0..=256f64.ln()).contains(e)),
            "{r:?}"
        );
        // What each candidate would reveal: a share of the surface; one
        // view sees a little under half of a fruit, and the best candidate
        // shows a good part of the rest (lab seeds: 0.17-0.37).
        let reveal = r.reveal.expect("extracted records have reveal shares");
        assert!(reveal.iter().all(|x| (0.0..=1.0).contains(x)), "{reveal:?}");
        let best = reveal.iter().copied().fold(0.0f32, f32::max);
        assert!((0.1..=0.6).contains(&best), "{reveal:?}");
    }
    // Rotated hue: red ~43, green ~128. A fully red pepper (class 4) has a
    // lower mean hue over all six views than a mostly green one (class 2).
    let mean_hue = |class: u8| {
        let v: Vec<f64> = mem
            .iter()
            .filter(|r| r.class == class)
            .map(|r| r.all[0])
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    assert!(
        mean_hue(4) + 15.0 < mean_hue(2),
        "class 4 {} vs class 2 {}",
        mean_hue(4),
        mean_hue(2)
    );
}
