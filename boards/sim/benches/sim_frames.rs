//! Segmentation and perception on frames the simulator renders at bench time
//! (issue 13: the segmentation bench's synthetic scene is not what the
//! agent sees; these are the simulated board's viewpoint-0 frames, red and
//! yellow). The report also prints segmentation to features per frame as a
//! ratio to segmentation alone, measured in the same run.
//!
//! There is no in-tree baseline of the segmentation's speed: its oracle is a
//! naive specification (`segment::spec`), which is no fair baseline. To
//! compare with earlier code, run this bench (or `pepper-agent bench`,
//! interleaved) on both trees in one session and take the ratio of the
//! per-frame times; the ratio against the code before issue 13 (0.29-0.32 x,
//! measured against the copy of that code the tree then kept) is recorded in
//! `docs/performance.md`.

use criterion::{Criterion, criterion_group, criterion_main};
use pepper_core::Variety;
use pepper_core::segment::segment;
use pepper_formats::buffers::{PerceptionBuffers, ScratchBuffers};
use pepper_formats::dataset::DatasetSource;
use pepper_sim::rig::profile_or_default;
use pepper_sim::{Rig, SimDataset, SimParams};
use std::hint::black_box;
use std::time::Instant;

/// Frames per variety.
const FRAMES: usize = 6;

fn bench(c: &mut Criterion) {
    let board = profile_or_default(None).expect("the built-in sim board");
    let rig = Rig::from_profile(&board);
    let mut views = Vec::new();
    for variety in Variety::ALL {
        let ds = SimDataset::new(1, Some(variety), SimParams::default(), rig.clone());
        let params = *board.segment.for_variety(variety);
        for shot in ds
            .labels()
            .iter()
            .filter(|l| l.repetition.is_none())
            .take(FRAMES)
        {
            let v = ds.load_view(shot, 0).expect("render");
            views.push((v, params));
        }
    }
    let (w, h) = (views[0].0.width, views[0].0.height);
    let mut scratch = ScratchBuffers::new(w, h).expect("scratch");
    let mut mask = vec![0u8; (w * h) as usize];
    // The frames as segmentation sees them, with their parameters.
    let frames: Vec<_> = views
        .iter()
        .map(|(v, params)| {
            let f = v.rgbd();
            (f, params)
        })
        .collect();
    let mut segment_all = || {
        for (f, params) in &frames {
            black_box(
                segment(black_box(f), params, &mut scratch.scratch(), &mut mask).expect("segment"),
            );
        }
    };
    let mut buffers = PerceptionBuffers::new(w, h).expect("buffers");
    let mut perceive_all = || {
        for (v, params) in &views {
            let mut p = buffers.perception();
            p.clear();
            p.add_view(&v.rgbd(), params).expect("view");
            black_box(p.describe().ok());
        }
    };
    let n = views.len();
    let mut g = c.benchmark_group("sim_frames");
    g.bench_function(format!("segmentation_{n}_frames"), |b| {
        b.iter(&mut segment_all)
    });
    g.bench_function(format!("segmentation_to_features_{n}_frames"), |b| {
        b.iter(&mut perceive_all)
    });
    g.finish();
    let per_frame = |f: &mut dyn FnMut()| {
        let mut t: Vec<f64> = (0..31)
            .map(|_| {
                let s = Instant::now();
                f();
                s.elapsed().as_secs_f64() * 1e3 / n as f64
            })
            .collect();
        t.sort_by(f64::total_cmp);
        t[15]
    };
    let seg = per_frame(&mut segment_all);
    let all = per_frame(&mut perceive_all);
    eprintln!(
        "sim_frames: {n} simulated viewpoint-0 frames, per frame: segmentation {seg:.3} ms, segmentation to features {all:.3} ms (ratio {:.2})",
        all / seg
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
