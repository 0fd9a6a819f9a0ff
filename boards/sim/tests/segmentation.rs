//! Regression test of the agent's segmentation on rendered shots: IoU against
//! the renderer's ground-truth masks, with the thresholds of `boards/sim.toml`.
//! Tilted viewpoints (camera above, looking down 45 degrees) used to fail
//! systematically, the peduncle and stem joining the pepper to the plant.

use pepper_formats::dataset::{DatasetSource, Subset};
use pepper_sim::quality::{ViewIou, quantile, segmentation_iou};
use pepper_sim::rig::builtin_profile;
use pepper_sim::{Rig, SimDataset, SimParams};

fn median(ious: &[ViewIou]) -> f64 {
    quantile(ious, 0.5)
}

#[test]
fn segmentation_matches_the_ground_truth_from_every_viewpoint() {
    // Seed 3 was not used to choose the thresholds (seed 1 was).
    let ds = SimDataset::new(3, None, SimParams::default(), Rig::builtin());
    let shots = Subset::first_per_class(ds, 1);
    let board = builtin_profile();
    let ious = segmentation_iou(&shots, &board, shots.labels()).expect("segmentation");
    assert!(ious.len() >= 60, "{} views", ious.len());
    let all = median(&ious);
    let per_view: Vec<f64> = (0..6u8)
        .map(|v| {
            let of: Vec<ViewIou> = ious.iter().filter(|x| x.viewpoint == v).copied().collect();
            median(&of)
        })
        .collect();
    let report = format!("median {all:.3}, per viewpoint {per_view:.3?}");
    assert!(all > 0.9, "{report}");
    for (v, m) in per_view.iter().enumerate() {
        assert!(*m > 0.8, "viewpoint {v}: {report}");
    }
}
