//! One 640x480 view from frame to decision, as the agent runs it for a
//! pepper's initial view (target: under 5 ms on one core): segmentation,
//! back-projection into the voxel grid, outlier removal, the 12 features,
//! PCA + a 1000-tree forest of depth 8 (the paper's forest size), the box
//! entropies and eq. 1 (`PepperClassifier::first_view`).
//!
//! The frame is the segmentation tests' scene (a red pepper 25 cm away,
//! leaves, a stem, depth noise and holes). The baseline, measured in the same
//! run, is segmentation alone; the report prints both medians and their ratio.

use criterion::{Criterion, criterion_group, criterion_main};
use pepper_agent::classifier::{ClassifierConfig, PepperClassifier};
use pepper_agent::setup::DecisionRule;
use pepper_core::Variety;
use pepper_core::camera::{DepthCamera, Intrinsics, RgbdView};
use pepper_core::model::{
    Child, DEFAULT_CONVENTIONS, N_COMPONENTS, N_FEATURES, Node, Pca, Regression, ViewpointTime,
};
use pepper_core::policy::paper::Costs;
use pepper_core::segment::{SegmentParams, segment};
use pepper_core::viewpoint::camera_pose;
use pepper_formats::buffers::ScratchBuffers;
use pepper_formats::forest_table::ForestTable;
use pepper_formats::model_file::{ModelFile, ModelParts, TrainingInfo};
use rand::{RngExt, SeedableRng};
use std::hint::black_box;
use std::sync::Arc;
use std::time::Instant;

#[allow(dead_code)]
#[path = "../core/src/segment/test_scene.rs"]
mod test_scene;

const TREES: usize = 1000;
const DEPTH: u32 = 8;

/// A paper-sized forest of random full trees (the vote's cost depends on
/// the depth, not on what the splits mean).
fn model() -> ModelFile {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let inner = (1usize << DEPTH) - 1;
    let mut nodes = Vec::with_capacity(TREES * inner);
    let mut starts = Vec::with_capacity(TREES);
    for _ in 0..TREES {
        starts.push(nodes.len() as u32);
        for i in 0..inner {
            let child = |k: usize, rng: &mut rand_chacha::ChaCha8Rng| {
                if k < inner {
                    Child::node(k as u16).expect("small tree")
                } else {
                    Child::leaf(rng.random())
                }
            };
            nodes.push(Node {
                feature: rng.random_range(0..N_COMPONENTS as u8),
                threshold: rng.random_range(-200..200),
                left: child(2 * i + 1, &mut rng),
                right: child(2 * i + 2, &mut rng),
            });
        }
    }
    let mut weights = [[0i32; N_FEATURES]; N_COMPONENTS];
    for row in &mut weights {
        for w in row.iter_mut() {
            *w = rng.random_range(-1024..1024);
        }
    }
    ModelFile::new(ModelParts {
        variety: Variety::Red,
        conventions: DEFAULT_CONVENTIONS.to_string(),
        pca: Pca::new([0; N_FEATURES], weights, [30; N_COMPONENTS]).expect("pca"),
        forest: ForestTable::from_nodes(&nodes, &starts).expect("forest"),
        regression: Regression {
            intercept: 0.47,
            slope: 0.46,
        },
        viewpoints: std::array::from_fn(|i| ViewpointTime {
            id: i as u8 + 1,
            t_av: 8.0,
        }),
        training: TrainingInfo {
            seed: 1,
            m_try: 1,
            n_peppers: 0,
            n_rows: 0,
            explained_variance: [0.2; N_COMPONENTS],
        },
        policy: None,
    })
    .expect("model")
}

fn median_ms(mut f: impl FnMut(), n: usize) -> f64 {
    let mut t: Vec<f64> = (0..n)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[n / 2]
}

fn bench(c: &mut Criterion) {
    let scene = test_scene::render(&test_scene::SceneConfig::red(640, 480, 1));
    let camera = DepthCamera {
        intrinsics: Intrinsics::pinhole(640, 480, 615.0, 615.0, 320.0, 240.0),
        depth_scale: 0.001,
        pose: camera_pose(nalgebra::Point3::new(0.6, 0.0, 1.0), 0.0, 0.0, 0.285),
    };
    let frame = RgbdView {
        camera,
        rgb: &scene.rgb,
        depth: &scene.depth,
    };
    let config = ClassifierConfig {
        segment: SegmentParams::DEFAULT,
        costs: Costs {
            c_pepper: 0.196,
            c_robot: 4.76e-4,
        },
        move_times: [6.5, 11.29, 8.5, 11.29, 6.5],
        // The model built here has no policy: the paper's eq. 1 decides.
        rule: DecisionRule::Paper,
        registration: pepper_core::registration::RegistrationParams::DEFAULT,
    };
    let mut classifier =
        PepperClassifier::new(Arc::new(model()), config, 640, 480).expect("classifier");
    let first = classifier.first_view(&frame, None).expect("first view");
    assert!(first.look.view.segment.pixel_count > 20_000, "{first:?}");

    let rgbd = frame;
    let mut scratch = ScratchBuffers::new(640, 480).expect("scratch");
    let mut mask = vec![0u8; 640 * 480];
    let mut segment_only = || {
        segment(
            black_box(&rgbd),
            &SegmentParams::DEFAULT,
            &mut scratch.scratch(),
            &mut mask,
        )
        .expect("segment")
    };

    let mut g = c.benchmark_group("frame_to_verdict");
    g.bench_function("baseline_segmentation_640x480", |b| {
        b.iter(&mut segment_only)
    });
    g.bench_function("first_view_640x480", |b| {
        b.iter(|| {
            classifier
                .first_view(black_box(&frame), None)
                .expect("first view")
        })
    });
    g.finish();

    let base = median_ms(
        || {
            black_box(segment_only());
        },
        101,
    );
    let full = median_ms(
        || {
            black_box(classifier.first_view(&frame, None).expect("first view"));
        },
        101,
    );
    eprintln!(
        "frame_to_verdict: median {full:.3} ms (target < 5 ms), segmentation alone {base:.3} ms, ratio {:.2}",
        full / base
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
