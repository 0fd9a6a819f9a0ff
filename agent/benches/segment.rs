//! Segmentation of one synthetic 640x480 RGB-D frame (target: under 2 ms on
//! one core). The frame is the unit tests' scene: a red pepper 25 cm away,
//! a leaf 30 mm in front of it, another over its rim, a stem, a background at
//! 800 mm, 1 mm depth noise, depth holes and a specular highlight. Once with
//! the default thresholds, once with the board profiles' morphology (opening
//! and closing).

use criterion::{Criterion, criterion_group, criterion_main};
use pepper_core::camera::{DepthCamera, Intrinsics, RgbdView};
use pepper_core::segment::{SegmentParams, segment};
use pepper_formats::buffers::ScratchBuffers;
use std::hint::black_box;

#[allow(dead_code)]
#[path = "../core/src/segment/test_scene.rs"]
mod test_scene;

fn bench(c: &mut Criterion) {
    let scene = test_scene::render(&test_scene::SceneConfig::red(640, 480, 1));
    let frame = frame_of(640, 480, &scene.rgb, &scene.depth, 0.001);
    let profile = SegmentParams {
        min_value: 20,
        open_radius_px: 14,
        close_radius_px: 2,
        ..SegmentParams::DEFAULT
    };
    let mut buffers = ScratchBuffers::new(640, 480).expect("scratch");
    let mut mask = vec![0u8; 640 * 480];
    for (name, params) in [
        ("segment_640x480", SegmentParams::DEFAULT),
        ("segment_640x480_morphology", profile),
    ] {
        let stats = segment(&frame, &params, &mut buffers.scratch(), &mut mask).expect("segment");
        assert!(stats.pixel_count > 20_000, "{name}: {stats:?}");
        c.bench_function(name, |b| {
            b.iter(|| {
                segment(
                    black_box(&frame),
                    &params,
                    &mut buffers.scratch(),
                    black_box(&mut mask),
                )
                .expect("segment")
            })
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);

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
