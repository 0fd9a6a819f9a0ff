//! The segmentation on rendered shots, against its specification and against
//! golden mask digests.
//!
//! * `pepper_core::segment::segment` gives the masks and statistics, bit for
//!   bit, of the naive specification `pepper_core::segment::spec::segment`
//!   (feature `segment-spec`): both varieties, every viewpoint, the
//!   thresholds of `boards/sim.toml`.
//! * The masks of a fixed set of rendered frames hash to the digests in
//!   `tests/golden/segment_masks.txt`, made once and reviewed (see
//!   [`mask_digests_match_the_golden_file`]), so that a change that moved the
//!   specification and the fast code together shows too.

use pepper_core::Variety;
use pepper_core::segment::{MASK_ON, SegmentParams, SegmentStats, segment, spec};
use pepper_formats::buffers::ScratchBuffers;
use pepper_formats::dataset::{DatasetSource, VIEWPOINTS, View, write_rgb8};
use pepper_sim::rig::builtin_profile;
use pepper_sim::{Rig, SimDataset, SimParams};
use std::fmt::Write as _;
use std::path::Path;

/// Shots per variety (each with all six viewpoints).
const SHOTS: usize = 6;

/// The fast segmentation with its buffers for the built-in board's camera.
struct Fast {
    buffers: ScratchBuffers,
    mask: Vec<u8>,
}

impl Fast {
    fn new() -> Self {
        let camera = builtin_profile().camera;
        Self {
            buffers: ScratchBuffers::new(camera.width, camera.height).expect("scratch"),
            mask: vec![0; (camera.width * camera.height) as usize],
        }
    }

    /// Segments `v` into `self.mask`.
    fn segment(&mut self, v: &View, params: &SegmentParams) -> SegmentStats {
        let mut scratch = self.buffers.scratch();
        segment(&v.rgbd(), params, &mut scratch, &mut self.mask).expect("segment")
    }
}

#[test]
fn masks_meet_the_spec_on_rendered_shots() {
    let board = builtin_profile();
    let mut fast = Fast::new();
    let mut frames = 0;
    let mut pepper_px = 0u64;
    for variety in Variety::ALL {
        let ds = SimDataset::new(5, Some(variety), SimParams::default(), Rig::builtin());
        let params = *board.segment.for_variety(variety);
        let shots: Vec<_> = ds.labels().iter().take(SHOTS).cloned().collect();
        for shot in &shots {
            for vp in 0..VIEWPOINTS {
                let v = ds.load_view(shot, vp).expect("render");
                let stats = fast.segment(&v, &params);
                let (want_mask, want) = spec::segment(&v.rgbd(), &params).expect("spec");
                let what = format!("{variety} pepper {} view {vp}", shot.pepper_id);
                assert_eq!(stats, want, "{what}: stats");
                assert!(fast.mask == want_mask, "{what}: masks differ");
                frames += 1;
                pepper_px += u64::from(stats.pixel_count);
            }
        }
    }
    assert_eq!(frames, 2 * SHOTS * usize::from(VIEWPOINTS));
    // Real peppers, not empty masks: tens of thousands of pixels a frame.
    assert!(pepper_px / frames as u64 > 10_000, "{pepper_px} pixels");
}

/// The paper datasets (`SimDataset::paper`) of the golden frames.
const GOLDEN_SEEDS: [u64; 2] = [11, 12];
/// Shots per variety and seed (the first, all six viewpoints each).
const GOLDEN_SHOTS: usize = 1;

/// FNV-1a, 64 bits, of `bytes`.
fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// Intersection over union of the mask with the renderer's truth.
fn iou(mask: &[u8], truth: &[u8]) -> f64 {
    let (mut inter, mut union) = (0u32, 0u32);
    for (&m, &t) in mask.iter().zip(truth) {
        let (m, t) = (m == MASK_ON, t == 255);
        inter += u32::from(m && t);
        union += u32::from(m || t);
    }
    f64::from(inter) / f64::from(union.max(1))
}

/// The golden line of one frame.
fn golden_line(
    seed: u64,
    v: &View,
    pepper: u32,
    variety: Variety,
    mask: &[u8],
    s: &SegmentStats,
) -> String {
    let b = s.bbox.map_or("-".to_string(), |b| {
        format!("{},{},{},{}", b.u_min, b.v_min, b.u_max, b.v_max)
    });
    let truth = v.truth_mask.as_deref().map_or(0.0, |t| iou(mask, t));
    format!(
        "{seed} {variety} {pepper} {} {} {} {b} {:.3} {:016x}",
        v.viewpoint,
        s.pixel_count,
        s.depth_pixel_count,
        truth,
        fnv1a64(mask)
    )
}

/// The frame with its mask tinted blue, the mask's outline cyan and the
/// renderer's truth outline yellow (for reviewing the golden masks).
fn overlay(v: &View, mask: &[u8]) -> Vec<u8> {
    let (w, h) = (v.width as usize, v.height as usize);
    let outline = |m: &[u8], on: u8, x: usize, y: usize| {
        let at = |x: usize, y: usize| m[y * w + x] == on;
        at(x, y)
            && (x == 0
                || y == 0
                || x == w - 1
                || y == h - 1
                || !at(x - 1, y)
                || !at(x + 1, y)
                || !at(x, y - 1)
                || !at(x, y + 1))
    };
    let mut out = v.rgb.clone();
    for y in 0..h {
        for x in 0..w {
            let p = &mut out[3 * (y * w + x)..3 * (y * w + x) + 3];
            if v.truth_mask
                .as_deref()
                .is_some_and(|t| outline(t, 255, x, y))
            {
                p.copy_from_slice(&[255, 255, 0]);
            } else if outline(mask, MASK_ON, x, y) {
                p.copy_from_slice(&[0, 255, 255]);
            } else if mask[y * w + x] == MASK_ON {
                p[0] /= 2;
                p[1] /= 2;
                p[2] = p[2] / 2 + 128;
            }
        }
    }
    out
}

/// The golden file holds, per frame: dataset seed, variety, pepper id,
/// viewpoint, pixel count, depth pixel count, bounding box, IoU against the
/// renderer's truth, and the FNV-1a-64 digest of the mask bytes.
///
/// Made once, with the fast segmentation after the test above had held it
/// to the specification, by
/// `UPDATE_GOLDEN=1 cargo test -p pepper-sim --test segment_spec golden`;
/// reviewed by looking at the overlays that
/// `SEGMENT_OVERLAYS=/tmp/overlays cargo test -p pepper-sim --test segment_spec golden`
/// writes (one PNG per frame: mask tinted blue, its outline cyan, the
/// truth's outline yellow). At review, 22 of the 24 masks covered the pepper
/// (IoU 0.84-0.98 against the truth; what is lost is behind thin leaves, at
/// the peduncle and along depth edges); on two viewpoint-0 frames (seed 11
/// red pepper 6, seed 12 yellow pepper 2) a large leaf in front of the pepper
/// is the component the centre-weighted rule prefers (IoU 0), recorded as
/// the segmentation does it.
#[test]
fn mask_digests_match_the_golden_file() {
    let board = builtin_profile();
    let mut fast = Fast::new();
    let overlays = std::env::var_os("SEGMENT_OVERLAYS");
    let mut text = String::from(
        "# Segmentation masks of rendered frames (boards/sim/tests/segment_spec.rs), made by\n\
         # UPDATE_GOLDEN=1 cargo test -p pepper-sim --test segment_spec golden\n\
         # seed variety pepper viewpoint pixels depth_pixels bbox(u_min,v_min,u_max,v_max) iou_truth fnv1a64(mask)\n",
    );
    for seed in GOLDEN_SEEDS {
        let ds = SimDataset::paper(seed);
        for variety in Variety::ALL {
            let params: SegmentParams = *board.segment.for_variety(variety);
            let shots = ds
                .labels()
                .iter()
                .filter(|l| l.variety == variety && l.repetition.is_none())
                .take(GOLDEN_SHOTS);
            for shot in shots {
                for vp in 0..VIEWPOINTS {
                    let v = ds.load_view(shot, vp).expect("render");
                    let s = fast.segment(&v, &params);
                    let line = golden_line(seed, &v, shot.pepper_id, variety, &fast.mask, &s);
                    writeln!(text, "{line}").expect("string");
                    if let Some(dir) = &overlays {
                        let name = format!("{seed}_{variety}_{}_{vp}.png", shot.pepper_id);
                        let path = Path::new(dir).join(name);
                        write_rgb8(&path, v.width, v.height, &overlay(&v, &fast.mask))
                            .expect("png");
                    }
                }
            }
        }
    }
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/segment_masks.txt");
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        std::fs::write(&path, &text).expect("write the golden file");
    }
    let want = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "{}: {e} (run with UPDATE_GOLDEN=1 to create it)",
            path.display()
        )
    });
    let lines = want.lines().filter(|l| !l.starts_with('#')).count();
    assert_eq!(
        lines,
        GOLDEN_SEEDS.len() * 2 * GOLDEN_SHOTS * usize::from(VIEWPOINTS)
    );
    for (got, want) in text.lines().zip(want.lines()) {
        assert_eq!(got, want);
    }
    assert_eq!(text, want);
}
