//! Tests of the whole segmentation and of its steps on hand-made data.

use std::string::ToString;
use std::vec;
use std::vec::Vec;

use super::canny::{CannyThresholds, DepthRange, canny_depth};
use super::components::Chooser;
use super::test_scene::{Scene, SceneConfig, render};
use super::*;
use crate::camera::{DepthCamera, Intrinsics, RgbdView};
use proptest::prelude::*;

/// Heap scratch for one frame size (the std crate's owned twin is
/// `pepper_formats::buffers::ScratchBuffers`).
struct ScratchBuffers {
    grad: Vec<u16>,
    edges: Vec<u8>,
    queue: Vec<u32>,
}

impl ScratchBuffers {
    fn new(width: u32, height: u32) -> Result<Self, SegmentError> {
        let n = frame::pixel_count(width, height)?;
        Ok(Self {
            grad: vec![0; n],
            edges: vec![0; n],
            queue: vec![0; n],
        })
    }

    fn scratch(&mut self) -> Scratch<'_> {
        Scratch::from_buffers(&mut self.grad, &mut self.edges, &mut self.queue)
    }
}

fn run(scene: &Scene, params: &SegmentParams) -> (Vec<u8>, SegmentStats) {
    let frame = frame_of(scene.width, scene.height, &scene.rgb, &scene.depth, 0.001);
    let mut buffers = ScratchBuffers::new(scene.width, scene.height).unwrap();
    let mut mask = vec![7u8; scene.rgb.len() / 3];
    let stats = segment(&frame, params, &mut buffers.scratch(), &mut mask).unwrap();
    (mask, stats)
}

fn iou(mask: &[u8], truth: &[bool]) -> f64 {
    let (mut inter, mut union) = (0usize, 0usize);
    for (&m, &t) in mask.iter().zip(truth) {
        let m = m == MASK_ON;
        inter += usize::from(m && t);
        union += usize::from(m || t);
    }
    inter as f64 / union as f64
}

/// Fraction of the `of` pixels that are in the mask.
fn covered(mask: &[u8], of: &[bool]) -> f64 {
    let n = of.iter().filter(|&&t| t).count();
    let hit = mask
        .iter()
        .zip(of)
        .filter(|&(&m, &t)| t && m == MASK_ON)
        .count();
    hit as f64 / n as f64
}

#[test]
fn red_pepper_behind_a_leaf_is_segmented() {
    for seed in [1, 2, 3] {
        let scene = render(&SceneConfig::red(320, 240, seed));
        let (mask, stats) = run(&scene, &SegmentParams::DEFAULT);
        let score = iou(&mask, &scene.pepper);
        assert!(score > 0.9, "seed {seed}: IoU {score}, {stats:?}");
        let leaf = covered(&mask, &scene.leaf);
        assert!(leaf < 0.01, "seed {seed}: {leaf} of the leaves in the mask");
        assert!(mask.iter().all(|&m| m == 0 || m == MASK_ON));
        let count = mask.iter().filter(|&&m| m == MASK_ON).count() as u32;
        assert_eq!(stats.pixel_count, count);
        assert!(stats.edge_count > 50, "{stats:?}");
        let bb = stats.bbox.unwrap();
        let (cu, cv) = stats.centroid;
        assert!((bb.u_min as f32) < cu && cu < bb.u_max as f32);
        assert!((bb.v_min as f32) < cv && cv < bb.v_max as f32);
    }
}

#[test]
fn green_pepper_next_to_green_leaves_is_separated_by_depth() {
    // Same colour as the leaves: only the depth edges separate them.
    let cfg = SceneConfig {
        pepper_rgb: [60.0, 135.0, 45.0],
        ..SceneConfig::red(320, 240, 4)
    };
    let scene = render(&cfg);
    let (mask, _) = run(&scene, &SegmentParams::DEFAULT);
    let score = iou(&mask, &scene.pepper);
    assert!(score > 0.9, "IoU {score}");
    assert!(covered(&mask, &scene.leaf) < 0.01);

    // Without the Canny step the leaf in front merges into the pepper: the
    // edges are what excludes it.
    let no_edges = SegmentParams {
        canny_low_mm: 1.0e6,
        canny_high_mm: 1.0e6,
        ..SegmentParams::DEFAULT
    };
    let (mask, stats) = run(&scene, &no_edges);
    assert_eq!(stats.edge_count, 0);
    assert!(
        covered(&mask, &scene.leaf) > 0.3,
        "leaf coverage {}",
        covered(&mask, &scene.leaf)
    );
}

#[test]
fn yellow_pepper_without_background_depth() {
    let cfg = SceneConfig {
        pepper_rgb: [225.0, 185.0, 25.0],
        background_mm: 0,
        ..SceneConfig::red(320, 240, 5)
    };
    let scene = render(&cfg);
    let (mask, _) = run(&scene, &SegmentParams::DEFAULT);
    let score = iou(&mask, &scene.pepper);
    assert!(score > 0.9, "IoU {score}");
    assert!(covered(&mask, &scene.leaf) < 0.01);
}

#[test]
fn depth_holes_inside_the_pepper_are_filled_not_edged() {
    let scene = render(&SceneConfig::red(320, 240, 6));
    assert!(scene.hole.iter().filter(|&&h| h).count() > 20);
    let (mask, stats) = run(&scene, &SegmentParams::DEFAULT);
    assert!(
        covered(&mask, &scene.hole) > 0.99,
        "hole coverage {}",
        covered(&mask, &scene.hole)
    );
    assert!(stats.filled_count > 0);
    assert!(stats.depth_pixel_count < stats.pixel_count);

    // Without filling, the hole stays open but the pepper around it stays
    // whole: no edge ring eats into it.
    let params = SegmentParams {
        max_hole_px: 0,
        ..SegmentParams::DEFAULT
    };
    let (open, _) = run(&scene, &params);
    assert_eq!(covered(&open, &scene.hole), 0.0);
    let ring: Vec<bool> = (0..scene.hole.len())
        .map(|i| {
            let w = scene.width as usize;
            let near =
                |j: Option<usize>| j.and_then(|j| scene.hole.get(j)).copied().unwrap_or(false);
            !scene.hole[i]
                && (near(Some(i + 1))
                    || near(i.checked_sub(1))
                    || near(Some(i + w))
                    || near(i.checked_sub(w)))
        })
        .collect();
    assert!(ring.iter().any(|&r| r));
    assert_eq!(covered(&open, &ring), 1.0);
}

/// A flat-colour test frame: `depth_at(u, v)` in mm, colour red wherever the
/// depth is non-zero, grey elsewhere.
fn flat_frame(w: u32, h: u32, depth_at: impl Fn(u32, u32) -> u16) -> (Vec<u8>, Vec<u16>) {
    let mut rgb = Vec::new();
    let mut depth = Vec::new();
    for v in 0..h {
        for u in 0..w {
            let d = depth_at(u, v);
            depth.push(d);
            rgb.extend_from_slice(if d > 0 && d < 500 {
                &[200, 30, 20]
            } else {
                &[100, 100, 100]
            });
        }
    }
    (rgb, depth)
}

fn segment_flat(
    w: u32,
    h: u32,
    params: &SegmentParams,
    depth_at: impl Fn(u32, u32) -> u16,
) -> (Vec<u8>, SegmentStats) {
    let (rgb, depth) = flat_frame(w, h, depth_at);
    segment_rgbd(w, h, &rgb, &depth, params)
}

/// Segments a `w x h` frame (depth in mm) with fresh buffers.
fn segment_rgbd(
    w: u32,
    h: u32,
    rgb: &[u8],
    depth: &[u16],
    params: &SegmentParams,
) -> (Vec<u8>, SegmentStats) {
    let frame = frame_of(w, h, rgb, depth, 0.001);
    let mut buffers = ScratchBuffers::new(w, h).unwrap();
    // Not 0: the segmentation must write every pixel.
    let mut mask = vec![7; (w * h) as usize];
    let stats = segment(&frame, params, &mut buffers.scratch(), &mut mask).unwrap();
    (mask, stats)
}

/// Paints the pixels of a `w x h` RGB frame where `region(u, v)` in `colour`.
fn paint(rgb: &mut [u8], w: u32, h: u32, region: impl Fn(u32, u32) -> bool, colour: [u8; 3]) {
    for v in 0..h {
        for u in 0..w {
            if region(u, v) {
                let i = 3 * (v * w + u) as usize;
                rgb[i..i + 3].copy_from_slice(&colour);
            }
        }
    }
}

fn in_rect(u: u32, v: u32, u0: u32, v0: u32, size: u32) -> bool {
    (u0..u0 + size).contains(&u) && (v0..v0 + size).contains(&v)
}

#[test]
fn the_centre_weighted_rule_picks_the_component() {
    // 64x48, aim (31.5, 23.5), sigma 0.3 * 48 = 14.4. A: 10x10 centred on the
    // aim, score ~100. B: 14x14 with centroid (10.5, 10.5), d^2 = 21^2 + 13^2
    // = 610, score 196 / (1 + 610 / 207.36) = 49.7.
    let params = SegmentParams {
        min_component_px: 50,
        ..SegmentParams::DEFAULT
    };
    let scene = |u, v| {
        if in_rect(u, v, 27, 19, 10) || in_rect(u, v, 4, 4, 14) {
            250
        } else {
            0
        }
    };
    let (mask, stats) = segment_flat(64, 48, &params, scene);
    assert_eq!(stats.component_count, 2);
    assert_eq!(stats.pixel_count, 100);
    assert_eq!(
        stats.bbox,
        Some(BoundingBox {
            u_min: 27,
            v_min: 19,
            u_max: 36,
            v_max: 28
        })
    );
    assert_eq!(mask[(23 * 64 + 31) as usize], MASK_ON);
    // With a very wide sigma, size wins.
    let wide = SegmentParams {
        center_sigma_frac: 100.0,
        ..params
    };
    let (_, stats) = segment_flat(64, 48, &wide, scene);
    assert_eq!(stats.pixel_count, 196);
    // Too small to be a pepper: nothing is chosen and the mask is empty.
    let strict = SegmentParams {
        min_component_px: 200,
        ..params
    };
    let (mask, stats) = segment_flat(64, 48, &strict, scene);
    assert_eq!(
        (stats.pixel_count, stats.bbox, stats.component_count),
        (0, None, 2)
    );
    assert!(mask.iter().all(|&m| m == 0));

    let rule = Chooser {
        min_area: 1,
        aim: (31.5, 23.5),
        inv_sigma2: 1.0 / (14.4 * 14.4),
    };
    // Centroid of B: sums 196 * 10.5.
    let s = rule.score(196, 196 * 21 / 2, 196 * 21 / 2);
    assert!((s - 196.0 / (1.0 + 610.0 / 207.36)).abs() < 1e-3, "{s}");
}

#[test]
fn holes_are_filled_but_a_leaf_tip_in_front_is_not() {
    // A 30x30 pepper at 250 mm; a 4x4 no-depth hole and a 6x6 leaf tip at
    // 220 mm inside it.
    let params = SegmentParams {
        min_component_px: 10,
        ..SegmentParams::DEFAULT
    };
    let (mask, stats) = segment_flat(64, 48, &params, |u, v| {
        if in_rect(u, v, 20, 10, 4) {
            0
        } else if in_rect(u, v, 34, 20, 6) {
            220
        } else if in_rect(u, v, 17, 9, 30) {
            250
        } else {
            0
        }
    });
    let at = |u: u32, v: u32| mask[(v * 64 + u) as usize] == MASK_ON;
    for (u, v) in (20..24).flat_map(|u| (10..14).map(move |v| (u, v))) {
        assert!(at(u, v), "hole pixel {u},{v} not filled");
    }
    for (u, v) in (34..40).flat_map(|u| (20..26).map(move |v| (u, v))) {
        assert!(!at(u, v), "leaf pixel {u},{v} in the mask");
    }
    // Everything else of the pepper is kept, including the band the dilated
    // leaf edges cut (regrown): only the leaf's own edge line may be lost.
    // The only pepper pixels lost are the leaf's edge line on the pepper
    // side: NMS keeps the upper / left pixel of a step, i.e. row 19 (columns
    // 33..=39, its corner included) and column 33 (rows 20..=25). The cut band
    // around them is regrown.
    for v in 9..39 {
        for u in 17..47 {
            let leaf = in_rect(u, v, 34, 20, 6);
            let edge = (v == 19 && (33..40).contains(&u)) || (u == 33 && (20..26).contains(&v));
            assert_eq!(at(u, v), !leaf && !edge, "pixel {u},{v}");
        }
    }
    assert_eq!(stats.pixel_count, 900 - 36 - 13);
    assert_eq!(stats.filled_count, 16);
    assert_eq!(stats.depth_pixel_count, stats.pixel_count - 16);
}

fn run_canny(w: u32, h: u32, depth: &[u16], low_mm: u32, high_mm: u32) -> (Vec<u8>, Vec<u16>, u32) {
    let n = (w * h) as usize;
    let (mut grad, mut edges, mut queue) = (vec![0u16; n], vec![0u8; n], vec![0u32; n]);
    let roi = BoundingBox {
        u_min: 0,
        v_min: 0,
        u_max: w - 1,
        v_max: h - 1,
    };
    let range = DepthRange { min: 100, max: 500 };
    let t = CannyThresholds {
        low: 4 * low_mm,
        high: 4 * high_mm,
    };
    let count = canny_depth(
        depth, w, h, roi, range, t, &mut grad, &mut edges, &mut queue,
    )
    .unwrap();
    (edges, grad, count)
}

/// The edge map restricted to the image interior, as a set of (x, y).
fn edge_set(w: u32, h: u32, edges: &[u8]) -> Vec<(u32, u32)> {
    let mut out = Vec::new();
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            if edges[(y * w + x) as usize] == super::canny::EDGE {
                out.push((x, y));
            }
        }
    }
    out
}

#[test]
fn canny_on_a_vertical_step_marks_the_near_column() {
    // 8x6, columns 0..=3 at 250 mm, 4..=7 at 220 mm. Sobel Gx at columns 3
    // and 4 is 4 * (220 - 250) = -120; elsewhere 0. Non-maximum suppression
    // keeps column 3 (greater than its left, equal to its right).
    let (w, h) = (8, 6);
    let depth: Vec<u16> = (0..w * h)
        .map(|i| if i % w <= 3 { 250 } else { 220 })
        .collect();
    let (edges, grad, count) = run_canny(w, h, &depth, 6, 15);
    assert_eq!(grad[(2 * w + 3) as usize], 120);
    assert_eq!(grad[(2 * w + 4) as usize], 120);
    assert_eq!(grad[(2 * w + 2) as usize], 0);
    assert_eq!(grad[(2 * w + 5) as usize], 0);
    let want: Vec<(u32, u32)> = (1..5).map(|y| (3, y)).collect();
    assert_eq!(edge_set(w, h, &edges), want);
    assert_eq!(count, 4);
}

#[test]
fn canny_on_a_horizontal_step_marks_the_upper_row() {
    let (w, h) = (7, 6);
    let depth: Vec<u16> = (0..w * h)
        .map(|i| if i / w <= 2 { 300 } else { 340 })
        .collect();
    let (edges, grad, _) = run_canny(w, h, &depth, 6, 15);
    assert_eq!(grad[(2 * w + 3) as usize], 160);
    let want: Vec<(u32, u32)> = (1..6).map(|x| (x, 2)).collect();
    assert_eq!(edge_set(w, h, &edges), want);
}

#[test]
fn canny_on_a_diagonal_step_gives_the_two_pixel_line() {
    // 8x8, 250 mm where x + y <= 6, else 220 mm. On both sides of the step
    // Gx = Gy = -90 (|G| = 180, sector 45 deg); one pixel further Gx = Gy =
    // -30 (|G| = 60). The 45-degree neighbours of a step pixel are one 180
    // and one 60 away... so both x + y = 6 and x + y = 7 survive.
    let (w, h) = (8, 8);
    let depth: Vec<u16> = (0..w * h)
        .map(|i| if i % w + i / w <= 6 { 250 } else { 220 })
        .collect();
    let (edges, grad, _) = run_canny(w, h, &depth, 6, 15);
    assert_eq!(grad[(3 * w + 3) as usize], 180);
    assert_eq!(grad[(3 * w + 4) as usize], 180);
    assert_eq!(grad[(3 * w + 2) as usize], 60);
    assert_eq!(grad[(4 * w + 4) as usize], 60);
    let got = edge_set(w, h, &edges);
    let want: Vec<(u32, u32)> = (1..7)
        .flat_map(|y| (1..7).map(move |x| (x, y)))
        .filter(|&(x, y)| x + y == 6 || x + y == 7)
        .collect();
    let mut got_sorted = got.clone();
    got_sorted.sort_by_key(|&(x, y)| (y, x));
    assert_eq!(got_sorted, want);
}

#[test]
fn canny_thresholds_and_hysteresis() {
    // A 10 mm step is weak (40 > 4 * 6 but not > 4 * 15): alone it is dropped.
    let (w, h) = (8, 6);
    let step = |s: u16| -> Vec<u16> {
        (0..w * h)
            .map(|i| if i % w <= 3 { 250 } else { 250 + s })
            .collect()
    };
    assert_eq!(run_canny(w, h, &step(10), 6, 15).2, 0);
    // A 5 mm step is below the low threshold (20 <= 24).
    assert_eq!(run_canny(w, h, &step(5), 6, 15).2, 0);
    // Same 10 mm step with a high threshold it exceeds: kept.
    assert_eq!(run_canny(w, h, &step(10), 6, 9).2, 4);

    // A weak line is kept when it is 8-connected to a strong edge. Line A: a
    // step at columns 2|3 of 30 mm in rows 0..=3 (strong: |G| = 120) and 10
    // mm below (weak: |G| = 40); the 30 mm part is a 3-column plateau so its
    // own strong edges stay away from line B, a lone 10 mm step at columns
    // 8|9.
    let (w, h) = (12, 12);
    let lines = |strong: bool| -> Vec<u16> {
        (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                let a = if strong && (3..6).contains(&x) && y <= 3 {
                    30
                } else if x >= 3 {
                    10
                } else {
                    0
                };
                let b = if x >= 9 { 10 } else { 0 };
                250 + a + b
            })
            .collect()
    };
    let (edges, grad, _) = run_canny(w, h, &lines(true), 6, 15);
    assert_eq!(grad[(w + 2) as usize], 120, "strong part of line A");
    assert_eq!(grad[(7 * w + 2) as usize], 40, "weak part of line A");
    assert_eq!(grad[(7 * w + 8) as usize], 40, "line B");
    let got = edge_set(w, h, &edges);
    // Rows 1..=2 strong, 5..=10 weak; around the plateau's corner the line
    // runs through (3, 3) and (3, 4) (|G| = 120 there, hand-computed).
    for y in [1, 2, 5, 6, 7, 8, 9, 10] {
        assert!(got.contains(&(2, y)), "line A row {y}: {got:?}");
    }
    assert!(got.contains(&(3, 4)) && got.contains(&(3, 3)), "{got:?}");
    assert!(
        got.iter().all(|&(x, _)| x <= 6),
        "line B must vanish: {got:?}"
    );
    // Without the strong part nothing survives.
    assert_eq!(run_canny(w, h, &lines(false), 6, 15).2, 0);
}

#[test]
fn holes_and_background_make_no_edges() {
    // A flat surface at 250 mm with a 3x3 hole, a no-depth band on the left
    // and far background (900 mm, outside the range) on the right.
    let (w, h) = (14, 10);
    let depth: Vec<u16> = (0..w * h)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            if (5..8).contains(&x) && (4..7).contains(&y) || x < 2 {
                0
            } else if x >= 11 {
                900
            } else {
                250
            }
        })
        .collect();
    let (_, grad, count) = run_canny(w, h, &depth, 1, 2);
    assert_eq!(count, 0);
    assert!(grad.iter().all(|&g| g == 0));
    // The same hole filled with a real surface 30 mm nearer does make edges.
    let bump: Vec<u16> = depth
        .iter()
        .map(|&d| if d == 0 { 220 } else { d.min(250) })
        .collect();
    assert!(run_canny(w, h, &bump, 6, 15).2 > 0);
}

#[test]
fn wrong_sizes_and_parameters_are_errors() {
    let (w, h) = (16u32, 12u32);
    let n = (w * h) as usize;
    let (rgb, depth) = flat_frame(w, h, |_, _| 250);
    let frame = frame_of(w, h, &rgb, &depth, 0.001);
    let p = SegmentParams::DEFAULT;
    let mut buffers = ScratchBuffers::new(w, h).unwrap();
    let mut mask = vec![0u8; n];

    let short = RgbdView {
        rgb: &rgb[1..],
        ..frame
    };
    assert_eq!(
        segment(&short, &p, &mut buffers.scratch(), &mut mask),
        Err(SegmentError::BufferSize {
            buffer: "rgb",
            expected: n * 3,
            actual: n * 3 - 1
        })
    );
    let short = RgbdView {
        depth: &depth[..n - 1],
        ..frame
    };
    assert!(matches!(
        segment(&short, &p, &mut buffers.scratch(), &mut mask),
        Err(SegmentError::BufferSize {
            buffer: "depth",
            ..
        })
    ));
    let mut long_mask = vec![0u8; n + 1];
    assert!(matches!(
        segment(&frame, &p, &mut buffers.scratch(), &mut long_mask),
        Err(SegmentError::BufferSize { buffer: "mask", expected, actual }) if expected == n && actual == n + 1
    ));
    let tiny = frame_of(2, 2, &rgb[..12], &depth[..4], 0.001);
    assert_eq!(
        segment(&tiny, &p, &mut buffers.scratch(), &mut mask[..4]),
        Err(SegmentError::BadFrameSize {
            width: 2,
            height: 2
        })
    );
    let mut bad_scale = frame;
    bad_scale.camera.depth_scale = 0.0;
    assert_eq!(
        segment(&bad_scale, &p, &mut buffers.scratch(), &mut mask),
        Err(SegmentError::BadDepthScale(0.0))
    );

    // Scratch for a smaller frame.
    let mut small = ScratchBuffers::new(w, h - 1).unwrap();
    assert!(matches!(
        segment(&frame, &p, &mut small.scratch(), &mut mask),
        Err(SegmentError::BufferSize {
            buffer: "scratch.grad",
            ..
        })
    ));
    let (mut g, mut e, mut q) = (vec![0u16; n], vec![0u8; n], vec![0u32; n - 1]);
    assert_eq!(
        Scratch::new(w, h, &mut g, &mut e, &mut q).unwrap_err(),
        SegmentError::BufferSize {
            buffer: "scratch.queue",
            expected: n,
            actual: n - 1
        }
    );
    let mut q = vec![0u32; n];
    let mut scratch = Scratch::new(w, h, &mut g, &mut e, &mut q).unwrap();
    assert_eq!(scratch.capacity(), n);
    assert!(segment(&frame, &p, &mut scratch, &mut mask).is_ok());

    // Parameters name the bad field.
    for (params, field) in [
        (
            SegmentParams {
                depth_max_m: 0.1,
                ..p
            },
            "depth_max_m",
        ),
        (
            SegmentParams {
                depth_min_m: f32::NAN,
                ..p
            },
            "depth_min_m",
        ),
        (SegmentParams { hue_max: 180, ..p }, "hue_max"),
        (
            SegmentParams {
                canny_high_mm: 1.0,
                ..p
            },
            "canny_high_mm",
        ),
        (
            SegmentParams {
                edge_dilation_px: 9,
                ..p
            },
            "edge_dilation_px",
        ),
        (
            SegmentParams {
                center_sigma_frac: 0.0,
                ..p
            },
            "center_sigma_frac",
        ),
        (SegmentParams { aim_v: 1.5, ..p }, "aim_v"),
    ] {
        assert!(matches!(
            segment(&frame, &params, &mut buffers.scratch(), &mut mask),
            Err(SegmentError::BadParam { field: f, .. }) if f == field
        ));
    }
    // Errors leave the mask untouched.
    let mut mask = vec![9u8; n];
    let _ = segment(&bad_scale, &p, &mut buffers.scratch(), &mut mask);
    assert!(mask.iter().all(|&m| m == 9));
}

#[test]
fn params_round_trip_through_a_profile_table() {
    let text = r#"
        depth_max_m = 0.45
        min_saturation = 80
        hue_min = 150
        hue_max = 40
        canny_high_mm = 20.0
    "#;
    let p: SegmentParams = toml::from_str(text).unwrap();
    assert_eq!(
        p,
        SegmentParams {
            depth_max_m: 0.45,
            min_saturation: 80,
            hue_min: 150,
            hue_max: 40,
            canny_high_mm: 20.0,
            ..SegmentParams::DEFAULT
        }
    );
    let back: SegmentParams = toml::from_str(&toml::to_string(&p).unwrap()).unwrap();
    assert_eq!(back, p);
    let err = toml::from_str::<SegmentParams>("canny_hi_mm = 3.0").unwrap_err();
    assert!(err.to_string().contains("canny_hi_mm"), "{err}");
    assert_eq!(SegmentParams::default(), SegmentParams::DEFAULT);
    SegmentParams::DEFAULT.validate().unwrap();
}

#[test]
fn resolved_thresholds_are_in_raw_units() {
    let t = SegmentParams::DEFAULT.resolve(0.001).unwrap();
    assert_eq!(
        (t.depth_min, t.depth_max, t.canny_low, t.canny_high),
        (120, 500, 24, 60)
    );
    // 0.1 mm units (D435 high-accuracy presets).
    let t = SegmentParams::DEFAULT.resolve(0.0001).unwrap();
    assert_eq!(
        (t.depth_min, t.depth_max, t.canny_low, t.canny_high),
        (1200, 5000, 240, 600)
    );
}

/// The board profiles' morphology on the default thresholds.
fn with_morphology(open: u8, close: u8) -> SegmentParams {
    SegmentParams {
        open_radius_px: open,
        close_radius_px: close,
        min_component_px: 50,
        ..SegmentParams::DEFAULT
    }
}

fn in_disc(u: u32, v: u32, cu: f32, cv: f32, r: f32) -> bool {
    let (du, dv) = (u as f32 - cu, v as f32 - cv);
    du * du + dv * dv <= r * r
}

/// Seen from above: a pepper disc (radius 40 px at 250 mm) with a peduncle
/// 10 px wide rising from its top to a stem running across the image, all at
/// the same depth, and a leaf (a 50 px square) hanging off the stem.
fn pepper_on_a_stem(u: u32, v: u32) -> u16 {
    let pepper = in_disc(u, v, 80.0, 70.0, 40.0);
    let peduncle = (75..85).contains(&u) && (10..40).contains(&v);
    let stem = (10..20).contains(&v);
    let leaf = (130..180).contains(&u) && (20..70).contains(&v);
    if pepper || peduncle || stem || leaf {
        250
    } else {
        0
    }
}

#[test]
fn the_opening_cuts_the_peduncle_and_what_it_joins() {
    let (w, h) = (200, 130);
    let truth = |u, v| in_disc(u, v, 80.0, 70.0, 40.0);
    // Without the opening, stem and leaf are one component with the pepper.
    let (mask, _) = segment_flat(w, h, &with_morphology(0, 0), pepper_on_a_stem);
    let at = |m: &[u8], u: u32, v: u32| m[(v * w + u) as usize] == MASK_ON;
    assert!(
        at(&mask, 150, 40) && at(&mask, 20, 15),
        "leaf and stem joined"
    );
    let (mask, stats) = segment_flat(w, h, &with_morphology(14, 2), pepper_on_a_stem);
    let (mut extra, mut missed) = (0, 0);
    for v in 0..h {
        for u in 0..w {
            let (m, t) = (at(&mask, u, v), truth(u, v));
            missed += u32::from(t && !m);
            if m && !t {
                extra += 1;
                // Only a stub of the peduncle just above the pepper is left.
                assert!((75..85).contains(&u) && v >= 24, "pixel {u},{v} kept");
            }
        }
    }
    assert_eq!(missed, 0);
    assert!(extra <= 10 * 6, "{extra} peduncle pixels kept");
    assert_eq!(
        stats.pixel_count,
        mask.iter().filter(|&&m| m == MASK_ON).count() as u32
    );
    let bb = stats.bbox.unwrap();
    assert_eq!((bb.u_min, bb.u_max, bb.v_max), (40, 120, 110));
}

#[test]
fn the_opening_works_on_the_surface_not_on_the_colour_mask() {
    // A pepper disc cut by the left image border, with a white highlight band
    // (valid depth, fails saturation) 6 px high from the border to u = 40:
    // the cap above it joins the body only through a 19 px strip, too thin
    // for the opening's disc, but its surface is whole, so the opening keeps
    // the cap. It does not erode the pepper from the image border either.
    let (w, h) = (120u32, 100u32);
    let band = |u: u32, v: u32| (22..28).contains(&v) && u <= 40;
    let (mut rgb, depth) = flat_frame(w, h, |u, v| {
        if in_disc(u, v, 20.0, 50.0, 40.0) {
            250
        } else {
            0
        }
    });
    paint(&mut rgb, w, h, band, [250, 250, 250]);
    let params = SegmentParams {
        max_hole_px: 0,
        ..with_morphology(14, 2)
    };
    let (mask, _) = segment_rgbd(w, h, &rgb, &depth, &params);
    for v in 0..h {
        for u in 0..w {
            let want = in_disc(u, v, 20.0, 50.0, 40.0) && !band(u, v);
            assert_eq!(mask[(v * w + u) as usize] == MASK_ON, want, "pixel {u},{v}");
        }
    }
}

#[test]
fn closing_restores_bites_of_lost_depth_along_the_outline() {
    // A 40x40 pepper whose outline lost depth in 3 px wide notches, 2 px deep:
    // a 5x5 square cannot enter them, so the closing fills them.
    let (w, h) = (80, 60);
    let notch = |u: u32, v: u32| {
        let top = (10..12).contains(&v) && (12..46).contains(&u) && u % 8 < 3;
        let right = (48..50).contains(&u) && (12..46).contains(&v) && v % 8 < 3;
        top || right
    };
    let scene = |u, v| {
        if in_rect(u, v, 10, 10, 40) && !notch(u, v) {
            250
        } else {
            0
        }
    };
    let count = |m: &[u8]| m.iter().filter(|&&m| m == MASK_ON).count();
    let (open, _) = segment_flat(w, h, &with_morphology(0, 0), scene);
    let notched = 1600
        - (0..h)
            .flat_map(|v| (0..w).map(move |u| (u, v)))
            .filter(|&(u, v)| in_rect(u, v, 10, 10, 40) && notch(u, v))
            .count();
    assert_eq!(count(&open), notched);
    let (closed, stats) = segment_flat(w, h, &with_morphology(0, 2), scene);
    assert_eq!(count(&closed), 1600);
    assert_eq!(stats.filled_count as usize, 1600 - notched);
    // The opening with its closing keeps the whole square too, notches
    // included, but for the tips of its corners (a disc cannot reach them).
    let (opened, _) = segment_flat(w, h, &with_morphology(8, 2), scene);
    let near_corner = |u: u32, v: u32| !(13..=46).contains(&u) && !(13..=46).contains(&v);
    for v in 0..h {
        for u in 0..w {
            let want = in_rect(u, v, 10, 10, 40);
            let got = opened[(v * w + u) as usize] == MASK_ON;
            assert!(got == want || (want && near_corner(u, v)), "pixel {u},{v}");
        }
    }
    assert!(count(&opened) >= 1600 - 4 * 3, "{}", count(&opened));
}

#[test]
fn a_component_without_a_core_is_kept_whole() {
    // A red frame 8 px wide, too thin for the opening, around a grey square
    // at the same depth: the surface's only core blob lies in the grey and
    // holds no pixel of the frame, so the opening leaves the frame as it was.
    let (w, h) = (100u32, 80u32);
    let outer = |u: u32, v: u32| in_rect(u, v, 20, 10, 60);
    let grey = |u: u32, v: u32| in_rect(u, v, 28, 18, 44);
    let (mut rgb, depth) = flat_frame(w, h, |u, v| if outer(u, v) { 250 } else { 0 });
    paint(&mut rgb, w, h, grey, [120, 120, 120]);
    let p = |open| SegmentParams {
        max_hole_px: 0,
        ..with_morphology(open, 2)
    };
    let (plain, s0) = segment_rgbd(w, h, &rgb, &depth, &p(0));
    let (opened, s1) = segment_rgbd(w, h, &rgb, &depth, &p(14));
    assert_eq!(s0.pixel_count, 60 * 60 - 44 * 44);
    assert_eq!(plain, opened);
    assert_eq!(s0, s1);
}

/// Runs [`segment`] and its specification [`spec::segment`] on one frame and
/// asserts that masks, statistics and result agree bit for bit.
fn assert_meets_spec(
    w: u32,
    h: u32,
    rgb: &[u8],
    depth: &[u16],
    params: &SegmentParams,
    what: &str,
) -> SegmentStats {
    let (mask, stats) = segment_rgbd(w, h, rgb, depth, params);
    let frame = frame_of(w, h, rgb, depth, 0.001);
    let (want_mask, want) = spec::segment(&frame, params).unwrap();
    assert_eq!(stats, want, "{what}: stats");
    assert!(mask == want_mask, "{what}: masks differ");
    stats
}

#[test]
fn masks_meet_the_spec_on_rendered_scenes() {
    let mut checked_nonempty = 0;
    for seed in 0..12u64 {
        for (k, params) in [
            SegmentParams::DEFAULT,
            with_morphology(14, 2),
            with_morphology(6, 0),
            SegmentParams {
                hue_min: 170,
                hue_max: 20,
                open_radius_px: 10,
                close_radius_px: 1,
                edge_dilation_px: 3,
                regrow_px: 3,
                ..SegmentParams::DEFAULT
            },
            // A depth range over 4095 raw units: the 32-bit Sobel lanes.
            SegmentParams {
                depth_max_m: 6.0,
                open_radius_px: 8,
                close_radius_px: 2,
                ..SegmentParams::DEFAULT
            },
            SegmentParams {
                min_saturation: 0,
                min_value: 0,
                max_hole_px: 0,
                edge_dilation_px: 0,
                regrow_px: 0,
                ..SegmentParams::DEFAULT
            },
        ]
        .iter()
        .enumerate()
        {
            let mut c = SceneConfig::red(160 + 8 * seed as u32, 120 + 5 * seed as u32, seed);
            c.leaves = seed % 3 != 1;
            c.holes = seed % 2 == 0;
            c.highlight = seed % 4 != 3;
            c.background_mm = if seed % 5 == 2 { 0 } else { 800 };
            c.noise_mm = 0.5 + (seed % 4) as f32;
            if seed % 2 == 1 {
                c.pepper_rgb = [200.0, 170.0, 20.0];
            }
            let s = render(&c);
            let stats = assert_meets_spec(
                s.width,
                s.height,
                &s.rgb,
                &s.depth,
                params,
                &std::format!("seed {seed} params {k}"),
            );
            checked_nonempty += usize::from(stats.pixel_count > 0);
        }
    }
    assert!(checked_nonempty >= 40, "{checked_nonempty} non-empty masks");
}

/// Segmentation parameters over their useful ranges: the morphology on and
/// off, wrapping and plain hue bands, any aim point and centre weighting.
fn any_params() -> impl Strategy<Value = SegmentParams> {
    (
        (1u32..30, 0u8..6, 0u8..3, 0u32..50),
        (0u8..120, 0u8..60, 0u8..180, 0u8..180),
        (0u8..4, 0u8..4, 1.0f32..10.0, 0.0f32..20.0),
        (0.0f32..=1.0, 0.0f32..=1.0, 0.05f32..2.0),
    )
        .prop_map(|(morph, colour, edges, aim)| SegmentParams {
            min_component_px: morph.0,
            open_radius_px: morph.1,
            close_radius_px: morph.2,
            max_hole_px: morph.3,
            min_saturation: colour.0,
            min_value: colour.1,
            hue_min: colour.2,
            hue_max: colour.3,
            edge_dilation_px: edges.0,
            regrow_px: edges.1,
            canny_low_mm: edges.2,
            canny_high_mm: edges.2 + edges.3,
            aim_u: aim.0,
            aim_v: aim.1,
            center_sigma_frac: aim.2,
            ..SegmentParams::DEFAULT
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// Blocky random depth and colour (many components, edges, holes, parts
    /// on the image border), with random parameters.
    #[test]
    fn masks_meet_the_spec_on_random_frames(
        w in 3u32..90,
        h in 3u32..70,
        block in 1u32..8,
        cells in proptest::collection::vec((0u8..6, 150u16..400, any::<[u8; 3]>()), 1..400),
        noise in proptest::collection::vec(0u16..3, 1..97),
        params in any_params(),
    ) {
        let n = (w * h) as usize;
        let bw = w.div_ceil(block);
        let (mut rgb, mut depth) = (vec![0u8; 3 * n], vec![0u16; n]);
        for v in 0..h {
            for u in 0..w {
                let (kind, d, colour) = cells[((v / block) * bw + u / block) as usize % cells.len()];
                let i = (v * w + u) as usize;
                depth[i] = match kind {
                    0 => 0,
                    1 => 900,
                    _ => d + noise[i % noise.len()],
                };
                rgb[3 * i..3 * i + 3].copy_from_slice(&colour);
            }
        }
        assert_meets_spec(w, h, &rgb, &depth, &params, "random frame");
    }
}

/// A view of `width x height` pixels from a D435-like pinhole camera at the
/// base frame's origin (segmentation reads only its size and depth unit).
fn frame_of<'a>(
    width: u32,
    height: u32,
    rgb: &'a [u8],
    depth: &'a [u16],
    depth_scale: f32,
) -> RgbdView<'a> {
    let f = 615.0 * width as f32 / 640.0;
    let (cx, cy) = ((width as f32 - 1.0) / 2.0, (height as f32 - 1.0) / 2.0);
    RgbdView {
        camera: DepthCamera {
            intrinsics: Intrinsics::pinhole(width, height, f, f, cx, cy),
            depth_scale,
            pose: nalgebra::Isometry3::identity(),
        },
        rgb,
        depth,
    }
}

/// Depth (mm) along the ray of pixel `(u, v)` of [`frame_of`]'s camera to
/// the nearest of `spheres` (centre, radius; metres, camera frame), 0 when
/// it meets none.
fn sphere_depth(w: u32, h: u32, u: u32, v: u32, spheres: &[([f64; 3], f64)]) -> u16 {
    let f = 615.0 * f64::from(w) / 640.0;
    let (cx, cy) = ((f64::from(w) - 1.0) / 2.0, (f64::from(h) - 1.0) / 2.0);
    let d = [(f64::from(u) - cx) / f, (f64::from(v) - cy) / f, 1.0];
    let dd: f64 = d.iter().map(|x| x * x).sum();
    let mut best = f64::INFINITY;
    for &(c, r) in spheres {
        let dc: f64 = d.iter().zip(&c).map(|(a, b)| a * b).sum();
        let cc: f64 = c.iter().map(|x| x * x).sum();
        let disc = dc * dc - dd * (cc - r * r);
        if disc >= 0.0 {
            best = best.min((dc - disc.sqrt()) / dd);
        }
    }
    if best.is_finite() {
        (best * 1000.0).round() as u16
    } else {
        0
    }
}

/// Segments with a named target (camera frame = base frame).
fn segment_named(
    w: u32,
    h: u32,
    depth_at: impl Fn(u32, u32) -> u16,
    target: Option<[f32; 3]>,
) -> Vec<u8> {
    let (rgb, depth) = flat_frame(w, h, depth_at);
    let frame = frame_of(w, h, &rgb, &depth, 0.001);
    let mut buffers = ScratchBuffers::new(w, h).unwrap();
    let mut mask = vec![7; (w * h) as usize];
    segment_target(
        &frame,
        &SegmentParams::default(),
        target,
        &mut buffers.scratch(),
        &mut mask,
    )
    .unwrap();
    mask
}

#[test]
fn the_named_pepper_is_chosen_over_the_one_nearer_the_axis() {
    // 320x240 (f = 307.5 px). A 3 cm pepper 6 cm left of the axis and one
    // 2 cm right of it, both 25 cm away: without a target the one nearer the
    // axis is the pepper; named (2 cm off, as a detector would), the left one.
    let (w, h) = (320, 240);
    let (a, b) = (([-0.06, 0.0, 0.25], 0.03), ([0.02, 0.0, 0.25], 0.03));
    let depth = |u, v| sphere_depth(w, h, u, v, &[a, b]);
    let on = |s: ([f64; 3], f64)| -> Vec<bool> {
        (0..h)
            .flat_map(|v| (0..w).map(move |u| (u, v)))
            .map(|(u, v)| sphere_depth(w, h, u, v, &[s]) > 0)
            .collect()
    };
    let (on_a, on_b) = (on(a), on(b));
    let plain = segment_named(w, h, depth, None);
    assert!(covered(&plain, &on_b) > 0.9);
    assert_eq!(covered(&plain, &on_a), 0.0);
    // Masks without a target are segment()'s, bit for bit.
    assert_eq!(
        plain,
        segment_flat(w, h, &SegmentParams::default(), depth).0
    );
    let named = segment_named(w, h, depth, Some([-0.05, 0.015, 0.26]));
    assert!(covered(&named, &on_a) > 0.9, "{}", covered(&named, &on_a));
    assert_eq!(covered(&named, &on_b), 0.0);
    // A target that projects behind the camera is no target.
    assert_eq!(segment_named(w, h, depth, Some([0.0, 0.0, -0.3])), plain);
}

#[test]
fn a_leaf_across_the_named_pepper_leaves_one_pepper_and_no_leaf() {
    // A 3.5 cm pepper on the axis at 25 cm behind a flat 2.4 cm wide leaf
    // strip at 19 cm across the whole view: two halves of pepper, one target.
    let (w, h) = (320, 240);
    let pepper = ([0.0, 0.0, 0.25], 0.035);
    let in_leaf = |v: u32| (108..132).contains(&v);
    let depth = |u, v| {
        if in_leaf(v) {
            190
        } else {
            sphere_depth(w, h, u, v, &[pepper])
        }
    };
    let pixels = || (0..h).flat_map(|v| (0..w).map(move |u| (u, v)));
    let half = |upper: bool| -> Vec<bool> {
        pixels()
            .map(|(u, v)| {
                !in_leaf(v) && (v < 120) == upper && sphere_depth(w, h, u, v, &[pepper]) > 0
            })
            .collect()
    };
    let leaf: Vec<bool> = pixels().map(|(_, v)| in_leaf(v)).collect();
    let named = segment_named(w, h, depth, Some([0.01, -0.01, 0.24]));
    // Each half loses the rows along the leaf's depth edge (as segment()
    // does for a lone pepper's border with a leaf).
    let (upper, lower) = (covered(&named, &half(true)), covered(&named, &half(false)));
    assert!(upper > 0.85 && lower > 0.85, "upper {upper}, lower {lower}");
    assert_eq!(covered(&named, &leaf), 0.0);
    // Without the target one half (or the leaf) is all there is.
    let plain = segment_named(w, h, depth, None);
    let (upper, lower) = (covered(&plain, &half(true)), covered(&plain, &half(false)));
    assert!(upper < 0.05 || lower < 0.05, "upper {upper}, lower {lower}");
}
