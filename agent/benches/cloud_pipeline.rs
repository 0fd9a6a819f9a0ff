//! Voxel grid + outlier removal + features on two inputs:
//! * `cloud_30k`: 30,000 points shaped like one view of a pepper (the front half
//!   of an 8 cm wide, 9 cm tall lobed ellipsoid at 25 cm, sampled at the D435's
//!   pixel pitch, half red, half green), about 620 voxels;
//! * `cloud_6views`: the merged cloud of six such views taken every 60 degrees
//!   around the pepper's vertical axis (25,000 points each, 150,000 in all)
//!   plus 150 stray "flying pixel" points off the surface, about 1,700 voxels.
//!
//! The baseline, measured in the same run, is the same outlier rule computed by
//! brute force (all pairwise distances), so the report is a ratio that does not
//! depend on how loaded the machine is.
//!
//! `CLOUD_BENCH_LOOP=<iterations>` skips criterion and runs the whole pipeline
//! that many times per input (for `perf record` or `valgrind --tool=callgrind`,
//! without criterion's own code in the profile); `CLOUD_BENCH_INPUT=<group name>`
//! limits it to one input.

use criterion::{BenchmarkId, Criterion};
use pepper_core::cloud::{AGENT_VOXELS, PepperCloud};
use pepper_core::voxel_grid::ColoredPoint;
use std::hint::black_box;
use std::time::{Duration, Instant};

/// Side of the pixel lattice over a view's visible disc.
const LATTICE: usize = 173;

fn pepper_view() -> Vec<ColoredPoint> {
    let mut pts = Vec::with_capacity(30_000);
    // 30,000 points from a 173 x 173 lattice over the visible hemisphere.
    let n = LATTICE;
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
    pad(&mut pts, 30_000);
    pts
}

/// Pads a view to `len` points with a second pass of jittered points.
fn pad(pts: &mut Vec<ColoredPoint>, len: usize) {
    let mut k = 0;
    while pts.len() < len {
        let mut p = pts[k];
        p.xyz[0] += 0.0002;
        pts.push(p);
        k += 1;
    }
}

/// One view of the whole lobed pepper from `azimuth` radians around the
/// vertical (y) axis: the lattice over the visible disc, in pixel order.
fn view_from(azimuth: f32) -> Vec<ColoredPoint> {
    let n = LATTICE;
    let (s, c) = azimuth.sin_cos();
    let mut pts = Vec::with_capacity(25_000);
    for i in 0..n {
        for j in 0..n {
            let u = (i as f32 + 0.5) / n as f32 * 2.0 - 1.0;
            let v = (j as f32 + 0.5) / n as f32 * 2.0 - 1.0;
            if u * u + v * v > 1.0 {
                continue;
            }
            // Unit-sphere direction in the view frame, then in the world.
            let w = -(1.0 - u * u - v * v).max(0.0).sqrt();
            let (dx, dy, dz) = (c * u + s * w, v, -s * u + c * w);
            let lobes = 1.0 + 0.06 * (3.0 * dx.atan2(-dz)).cos();
            let rgb = if dx > 0.1 * (9.0 * dy).sin() {
                [190, 30, 25]
            } else {
                [60, 140, 40]
            };
            pts.push(ColoredPoint {
                xyz: [0.04 * lobes * dx, 0.045 * dy, 0.25 + 0.04 * lobes * dz],
                rgb,
            });
        }
    }
    pad(&mut pts, 25_000);
    pts
}

fn six_views() -> Vec<ColoredPoint> {
    let mut pts = Vec::with_capacity(150_150);
    for k in 0..6 {
        pts.extend(view_from(k as f32 * core::f32::consts::FRAC_PI_3));
    }
    // Flying pixels: 150 points 1-6 cm off the surface (a fixed LCG, so the
    // input is the same on every run).
    let mut state: u32 = 12_345;
    let mut next = || {
        state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        (state >> 8) as f32 / (1u32 << 24) as f32
    };
    for _ in 0..150 {
        let (a, b, r) = (next(), next(), next());
        let phi = a * core::f32::consts::TAU;
        let dy = b * 1.6 - 0.8;
        let h = (1.0 - dy * dy).sqrt();
        let grow = 1.25 + 1.2 * r;
        pts.push(ColoredPoint {
            xyz: [
                0.04 * grow * h * phi.sin(),
                0.045 * grow * dy,
                0.25 + 0.04 * grow * h * phi.cos(),
            ],
            rgb: [120, 120, 120],
        });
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

#[inline(never)]
fn run_pipeline(pipe: &mut PepperCloud<AGENT_VOXELS>, cloud: &[ColoredPoint]) -> usize {
    pipe.clear();
    for p in cloud {
        pipe.add_point(*p).unwrap();
    }
    let s = pipe.filter().unwrap();
    black_box(pipe.features().unwrap());
    s.outliers.kept
}

fn inputs() -> [(&'static str, Vec<ColoredPoint>); 2] {
    let view = pepper_view();
    assert_eq!(view.len(), 30_000);
    let merged = six_views();
    assert_eq!(merged.len(), 150_150);
    [("cloud_30k", view), ("cloud_6views", merged)]
}

fn bench(c: &mut Criterion) {
    let mut pipe = Box::new(PepperCloud::<AGENT_VOXELS>::paper());
    for (name, cloud) in inputs() {
        pipe.clear();
        for p in &cloud {
            pipe.add_point(*p).unwrap();
        }
        let s = pipe.filter().unwrap();
        eprintln!(
            "{name}: {} points, {} voxels, {} kept",
            cloud.len(),
            s.voxels,
            s.outliers.kept
        );
        let voxels: Vec<[f32; 3]> = pipe.voxels().iter().map(|p| p.xyz).collect();
        let mut group = c.benchmark_group(name);
        group.sample_size(20);
        group.warm_up_time(Duration::from_millis(500));
        group.measurement_time(Duration::from_secs(3));
        group.bench_function("voxel+sor+features", |b| {
            b.iter(|| black_box(run_pipeline(&mut pipe, &cloud)))
        });
        group.bench_function("voxel grid only", |b| {
            b.iter(|| {
                pipe.clear();
                for p in &cloud {
                    pipe.add_point(*p).unwrap();
                }
            })
        });
        // Fills the grid once; `filter` only reads it.
        pipe.clear();
        for p in &cloud {
            pipe.add_point(*p).unwrap();
        }
        group.bench_function("sor only (filter)", |b| {
            b.iter(|| black_box(pipe.filter().unwrap()))
        });
        group.bench_function(
            BenchmarkId::new("baseline: brute-force sor on the voxels", voxels.len()),
            |b| b.iter(|| black_box(brute_sor(&voxels, 50))),
        );
        group.finish();
    }
}

/// Times `iterations` runs of the pipeline per input, without criterion.
fn loop_mode(iterations: usize) {
    let only = std::env::var("CLOUD_BENCH_INPUT").ok();
    let mut pipe = Box::new(PepperCloud::<AGENT_VOXELS>::paper());
    for (name, cloud) in inputs() {
        if only.as_deref().is_some_and(|o| o != name) {
            continue;
        }
        let start = Instant::now();
        let mut kept = 0;
        for _ in 0..iterations {
            kept = run_pipeline(&mut pipe, &cloud);
        }
        let per = start.elapsed().as_secs_f64() * 1e3 / iterations.max(1) as f64;
        eprintln!("{name}: {per:.3} ms per run, {kept} kept");
    }
}

fn main() {
    if let Some(n) = std::env::var("CLOUD_BENCH_LOOP")
        .ok()
        .and_then(|s| s.parse().ok())
    {
        loop_mode(n);
        return;
    }
    let mut c = Criterion::default().configure_from_args();
    bench(&mut c);
    c.final_summary();
}
