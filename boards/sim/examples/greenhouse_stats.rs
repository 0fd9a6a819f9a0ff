//! The greenhouse's occlusion distribution and render times, measured.
//!
//! For the first `N` main shots of `sim-greenhouse:SEED` (default seed 1,
//! N = 100): the drawn occlusion from viewpoint 0 and the one measured in
//! the rendered view 0 (1 − its visible fraction), their quantiles and
//! occlusion bands (0-20, 20-40, 40-60, 60-80, ≥ 80 %), the neighbour
//! counts, and how long a scene takes to build and a view to render, with
//! the lab's view 0 of the same peppers timed in the same run as the
//! baseline (one thread; the machine is shared, so read the ratio):
//!
//! ```text
//! cargo run --release -p pepper-sim --example greenhouse_stats -- [SEED] [N]
//! ```

use std::time::{Duration, Instant};

use pepper_formats::dataset::{DatasetSource, SimScene};
use pepper_sim::greenhouse::{self, GreenhouseScene};
use pepper_sim::render::ShadowMap;
use pepper_sim::{SimDataset, SimParams};

fn quantiles(xs: &[f64]) -> String {
    let mut s = xs.to_vec();
    s.sort_by(f64::total_cmp);
    [0.1, 0.25, 0.5, 0.75, 0.9]
        .iter()
        .map(|q| format!("{:.3}", s[((s.len() - 1) as f64 * q).round() as usize]))
        .collect::<Vec<_>>()
        .join("/")
}

fn bands(xs: &[f64]) -> String {
    let mut n = [0usize; 5];
    for &x in xs {
        n[((x / 0.2).floor() as usize).min(4)] += 1;
    }
    format!(
        "0-20 % {}, 20-40 % {}, 40-60 % {}, 60-80 % {}, >= 80 % {}",
        n[0], n[1], n[2], n[3], n[4]
    )
}

fn ms(d: Duration, n: usize) -> f64 {
    d.as_secs_f64() * 1e3 / n as f64
}

fn main() {
    let mut args = std::env::args().skip(1);
    let seed: u64 = args
        .next()
        .map_or(1, |a| a.parse().expect("SEED: an integer"));
    let n: usize = args
        .next()
        .map_or(100, |a| a.parse().expect("N: an integer"));
    let gh = SimDataset::paper_in(SimScene::Greenhouse, seed);
    let lab = SimDataset::paper(seed);
    let params = SimParams::default();
    let rig = pepper_sim::Rig::builtin();
    let shots: Vec<_> = gh
        .labels()
        .iter()
        .filter(|l| l.repetition.is_none())
        .take(n)
        .copied()
        .collect();
    let (mut drawn, mut measured, mut neighbours) = (Vec::new(), Vec::new(), [0usize; 5]);
    let (mut build, mut render, mut lab_render) = (Duration::ZERO, Duration::ZERO, Duration::ZERO);
    for shot in &shots {
        let t = Instant::now();
        let scene: GreenhouseScene = gh.greenhouse_scene(shot).expect("scene");
        let maps = greenhouse::light_maps(&scene);
        build += t.elapsed();
        let t = Instant::now();
        let r = greenhouse::render_view(&scene, &maps, &rig, 0, seed, 0, &params);
        render += t.elapsed();
        let truth = r.view.truth.expect("greenhouse truth");
        drawn.push(f64::from(truth.occlusion_drawn));
        measured.push(1.0 - f64::from(truth.visible_fraction));
        neighbours[truth.neighbour_classes.len()] += 1;

        let scene = lab.scene(shot).expect("lab scene");
        let t = Instant::now();
        let shadow = ShadowMap::new(&scene);
        let r = pepper_sim::render::render_view(&scene, &shadow, &rig, 0, seed, 0, &params);
        lab_render += t.elapsed();
        std::hint::black_box(r);
    }
    let k = shots.len();
    let within = drawn
        .iter()
        .zip(&measured)
        .filter(|(d, m)| (*d - *m).abs() < 0.05)
        .count();
    println!("sim-greenhouse:{seed}, {k} main shots, viewpoint 0");
    println!(
        "drawn occlusion    quantiles 10/25/50/75/90 % {}",
        quantiles(&drawn)
    );
    println!(
        "measured occlusion quantiles 10/25/50/75/90 % {}",
        quantiles(&measured)
    );
    println!("drawn bands:    {}", bands(&drawn));
    println!("measured bands: {}", bands(&measured));
    println!("measured within 0.05 of drawn: {within} of {k}");
    println!("neighbours 0/1/2/3/4: {neighbours:?}");
    println!(
        "scene build + light maps {:.0} ms, greenhouse view {:.0} ms, lab view (shadow map + render) {:.1} ms: greenhouse view / lab view {:.1} x",
        ms(build, k),
        ms(render, k),
        ms(lab_render, k),
        render.as_secs_f64() / lab_render.as_secs_f64()
    );
}
