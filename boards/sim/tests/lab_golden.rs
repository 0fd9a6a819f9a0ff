//! The lab scene stays byte-identical (issue 22): digests of a few lab frames,
//! made once from the files that commit 8d0bd33's release binary wrote
//! (`pepper-sim dataset --seed 1`, read back through `FolderDataset`; the
//! in-memory views of this code give the same digests, and `diff -r` of the
//! whole dataset against that binary's is empty). A change to any lab
//! draw, shading or sensor step changes them.

use pepper_formats::dataset::{DatasetSource, View};
use pepper_sim::SimDataset;

/// FNV-1a over a view's colour, depth (little-endian), mask and JSON.
fn digest(v: &View) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for &b in bytes {
            h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
    };
    eat(&v.rgb);
    for d in &v.depth {
        eat(&d.to_le_bytes());
    }
    eat(v.truth_mask.as_deref().unwrap_or(&[]));
    eat(v.meta().to_json().as_bytes());
    h
}

#[test]
fn lab_frames_are_unchanged() {
    let ds = SimDataset::paper(1);
    // The first main shot and the second repetition of the first
    // repeatability pepper, at viewpoints 0, 2 and 5.
    let main = ds.labels()[0];
    let rep = *ds
        .labels()
        .iter()
        .find(|l| l.repetition == Some(1))
        .expect("a repetition");
    let got: Vec<u64> = [(main, 0u8), (main, 2), (rep, 5)]
        .iter()
        .map(|(shot, vp)| digest(&ds.load_view(shot, *vp).unwrap()))
        .collect();
    let want: [u64; 3] = [
        0x967d_b9af_0b94_14c2,
        0xb288_5291_3fd6_2aef,
        0x70be_1fb8_3bc9_21c4,
    ];
    assert_eq!(got, want, "lab frames changed: {got:#018x?}");
}
