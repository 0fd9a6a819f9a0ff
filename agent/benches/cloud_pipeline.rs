//! Voxel grid + outlier removal + features on a 30,000-point cloud shaped like
//! one view of a pepper (the front half of an 8 cm wide, 9 cm tall lobed
//! ellipsoid at 25 cm, sampled at the D435's pixel pitch, half red, half green).
//!
//! The baseline, measured in the same run, is the same outlier rule computed by
//! brute force (all pairwise distances), so the report is a ratio that does not
//! depend on how loaded the machine is.

use criterion::{Criterion, criterion_group, criterion_main};
use pepper_agent::cloud::ColoredPoint;
use pepper_agent::pipeline::{AGENT_VOXELS, CloudPipeline};
use std::hint::black_box;

fn pepper_view() -> Vec<ColoredPoint> {
    let mut pts = Vec::with_capacity(30_000);
    // 30,000 points from a 173 x 173 lattice over the visible hemisphere.
    let n = 173;
    for i in 0..n {
        for j in 0..n {
            let u = (i as f32 + 0.5) / n as f32 * 2.0 - 1.0;
            let v = (j as f32 + 0.5) / n as f32 * 2.0 - 1.0;
            if u * u + v * v > 1.0 || pts.len() == 30_000 {
                continue;
            }
            let theta = u.asin();
            let lobes = 1.0 + 0.06 * (3.0 * theta).cos();
            let x = 0.04 * u * lobes;
            let y = 0.045 * v;
            let z = 0.25 - 0.04 * (1.0 - u * u - v * v).max(0.0).sqrt() * lobes;
            let rgb = if x > 0.005 * (9.0 * v).sin() {
                [190, 30, 25]
            } else {
                [60, 140, 40]
            };
            pts.push(ColoredPoint {
                xyz: [x, y, z],
                rgb,
            });
        }
    }
    // Pad to exactly 30,000 with a second pass of jittered points.
    let mut k = 0;
    while pts.len() < 30_000 {
        let mut p = pts[k];
        p.xyz[0] += 0.0002;
        pts.push(p);
        k += 1;
    }
    pts
}

fn brute_sor(points: &[[f32; 3]], k: usize) -> usize {
    let vals: Vec<f64> = points
        .iter()
        .map(|p| {
            let mut d: Vec<f64> = points
                .iter()
                .map(|q| {
                    let s: f64 = (0..3).map(|a| (p[a] as f64 - q[a] as f64).powi(2)).sum();
                    s.sqrt()
                })
                .collect();
            d.select_nth_unstable_by(k - 1, f64::total_cmp);
            d[..k].iter().sum::<f64>() / k as f64
        })
        .collect();
    let n = vals.len() as f64;
    let mean = vals.iter().sum::<f64>() / n;
    let std = (vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    vals.iter().filter(|&&v| v < mean + std).count()
}

fn bench(c: &mut Criterion) {
    let view = pepper_view();
    assert_eq!(view.len(), 30_000);
    let mut pipe = Box::new(CloudPipeline::<AGENT_VOXELS>::paper());
    let mut group = c.benchmark_group("cloud_30k");
    group.bench_function("voxel+sor+features", |b| {
        b.iter(|| {
            pipe.clear();
            for p in &view {
                pipe.add_point(*p).unwrap();
            }
            let s = pipe.filter().unwrap();
            black_box((s, pipe.features().unwrap()))
        })
    });
    group.bench_function("voxel grid only", |b| {
        b.iter(|| {
            pipe.clear();
            for p in &view {
                pipe.add_point(*p).unwrap();
            }
        })
    });
    pipe.clear();
    for p in &view {
        pipe.add_point(*p).unwrap();
    }
    let s = pipe.filter().unwrap();
    eprintln!("cloud_30k: {} voxels, {} kept", s.voxels, s.outliers.kept);
    let voxels: Vec<[f32; 3]> = pipe.voxels().iter().map(|p| p.xyz).collect();
    group.bench_function("baseline: brute-force sor on the voxels", |b| {
        b.iter(|| black_box(brute_sor(&voxels, 50)))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
