//! A one-float-step change of `depth_scale` (0.001 to 0.0010000002, about
//! 50 nm at 25 cm) leaves the segmentation mask bit for bit the same (its
//! thresholds are resolved to whole depth units with slack) and moves only the
//! few points that lie within ~0.1 um of a 5 mm voxel boundary: of ~700
//! filtered voxels per pepper, ~0-9 appear or vanish and ~10-30 get another
//! mean colour. Any partition of space into cells has boundaries, so this
//! cannot be zero; the features then move by up to ~0.5 (a median stepping
//! to a neighbouring voxel's value), which flips the votes of trees whose
//! thresholds lie in between. This test holds the sensitivity to that level.

use pepper_core::segment::SegmentParams;
use pepper_core::voxel_grid::ColoredPoint;
use pepper_formats::buffers::PerceptionBuffers;
use pepper_formats::dataset::DatasetSource;
use pepper_sim::SimDataset;
use std::collections::HashMap;

fn cloud(views: &[pepper_formats::dataset::View], scale: f32) -> (Vec<u8>, Vec<ColoredPoint>) {
    let params = SegmentParams::default();
    let mut b = PerceptionBuffers::new(views[0].width, views[0].height).unwrap();
    let mut p = b.perception();
    let mut masks = Vec::new();
    for v in views {
        let mut view = v.rgbd();
        view.camera.depth_scale = scale;
        p.add_view(&view, &params).unwrap();
        masks.extend_from_slice(p.last_mask());
    }
    p.describe().unwrap();
    (masks, p.filtered().to_vec())
}

#[test]
fn a_sub_micron_depth_scale_change_moves_only_boundary_points() {
    let ds = SimDataset::paper(1);
    let (mut voxels, mut changed, mut recoloured) = (0, 0, 0);
    for shot in ds.labels().iter().take(5) {
        let views = ds.load_shot(shot).unwrap();
        let (ma, ca) = cloud(&views[..2], 0.001);
        let (mb, cb) = cloud(&views[..2], 0.001_000_000_2);
        assert!(ma == mb, "pepper {}: the masks differ", shot.pepper_id);
        let cell = |q: &ColoredPoint| q.xyz.map(|c| (c / 0.005).floor() as i32);
        let a: HashMap<_, _> = ca.iter().map(|q| (cell(q), q.rgb)).collect();
        let b: HashMap<_, _> = cb.iter().map(|q| (cell(q), q.rgb)).collect();
        voxels += a.len();
        changed += a.keys().filter(|k| !b.contains_key(*k)).count()
            + b.keys().filter(|k| !a.contains_key(*k)).count();
        recoloured += a
            .iter()
            .filter(|(k, c)| b.get(*k).is_some_and(|d| d != *c))
            .count();
    }
    assert!(voxels > 1000, "{voxels}");
    assert!(
        changed * 200 < voxels,
        "{changed} of {voxels} voxels appear or vanish"
    );
    assert!(
        recoloured * 20 < voxels,
        "{recoloured} of {voxels} voxels recoloured"
    );
}
