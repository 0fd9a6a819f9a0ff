//! The segmentation after issue 13's speed work gives the same masks and
//! statistics, bit for bit, as before it (`pepper_core::segment::reference`,
//! the old code kept for this test) on rendered shots: both varieties, every
//! viewpoint, the thresholds of `boards/sim.toml`.

use pepper_core::Variety;
use pepper_core::segment::{RgbdFrame, reference, segment};
use pepper_formats::buffers::ScratchBuffers;
use pepper_formats::dataset::{DatasetSource, VIEWPOINTS};
use pepper_sim::rig::builtin_profile;
use pepper_sim::{Rig, SimDataset, SimParams};

/// Shots per variety (each with all six viewpoints).
const SHOTS: usize = 6;

#[test]
fn masks_equal_the_reference_on_rendered_shots() {
    let board = builtin_profile();
    let (w, h) = (board.camera.width, board.camera.height);
    let (mut a, mut b) = (
        ScratchBuffers::new(w, h).expect("scratch"),
        ScratchBuffers::new(w, h).expect("scratch"),
    );
    let n = (w * h) as usize;
    let (mut ma, mut mb) = (vec![0u8; n], vec![0u8; n]);
    let mut frames = 0;
    let mut pepper_px = 0u64;
    for variety in Variety::ALL {
        let ds = SimDataset::new(5, Some(variety), SimParams::default(), Rig::builtin());
        let params = *board.segment.for_variety(variety);
        let shots: Vec<_> = ds.labels().iter().take(SHOTS).cloned().collect();
        for shot in &shots {
            for vp in 0..VIEWPOINTS {
                let v = ds.load_view(shot, vp).expect("render");
                let f = RgbdFrame {
                    width: v.width,
                    height: v.height,
                    rgb: &v.rgb,
                    depth: &v.depth,
                    depth_scale: v.camera.depth_scale,
                };
                let sa = segment(&f, &params, &mut a.scratch(), &mut ma).expect("segment");
                let sb =
                    reference::segment(&f, &params, &mut b.scratch(), &mut mb).expect("reference");
                let what = format!("{variety} pepper {} view {vp}", shot.pepper_id);
                assert_eq!(sa, sb, "{what}: stats");
                assert!(ma == mb, "{what}: masks differ");
                frames += 1;
                pepper_px += u64::from(sa.pixel_count);
            }
        }
    }
    assert_eq!(frames, 2 * SHOTS * usize::from(VIEWPOINTS));
    // Real peppers, not empty masks: tens of thousands of pixels a frame.
    assert!(pepper_px / frames as u64 > 10_000, "{pepper_px} pixels");
}
