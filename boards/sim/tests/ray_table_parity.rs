//! Back-projection through a per-pixel ray table (`pepper_core::camera::RayTable`,
//! built once per intrinsics) gives the same points, voxel clouds, features and
//! box entropies, bit for bit, as inverting the distortion per pixel: rendered
//! shots of both varieties, every viewpoint, the thresholds of `boards/sim.toml`.

use pepper_core::Variety;
use pepper_core::camera::{Distortion, RayTable};
use pepper_core::voxel_grid::ColoredPoint;
use pepper_formats::buffers::PerceptionBuffers;
use pepper_formats::dataset::{DatasetSource, VIEWPOINTS};
use pepper_sim::rig::builtin_profile;
use pepper_sim::{Rig, SimDataset, SimParams};

/// Shots per variety (each with all six viewpoints).
const SHOTS: usize = 3;

fn bits(points: &[ColoredPoint]) -> Vec<([u32; 3], [u8; 3])> {
    points
        .iter()
        .map(|p| (p.xyz.map(f32::to_bits), p.rgb))
        .collect()
}

/// Coefficients of an inverse Brown-Conrady lens (k1, k2, p1, p2, k3), strong
/// enough that every iteration of the inversion matters.
const LENS: [f32; 5] = [0.12, -0.25, 0.0012, -0.0008, 0.09];

#[test]
fn clouds_and_features_equal_the_per_pixel_path_on_rendered_shots() {
    // The simulator renders with a distortion-free camera: run the shots as
    // rendered and again through an inverse Brown-Conrady camera (the D435
    // colour stream's model, whose 10 iterations a pixel the table replaces).
    for lens in [None, Some(LENS)] {
        parity(lens);
    }
}

fn parity(lens: Option<[f32; 5]>) {
    let board = builtin_profile();
    let (w, h) = (board.camera.width, board.camera.height);
    let mut with = PerceptionBuffers::new(w, h).expect("buffers");
    let mut without = PerceptionBuffers::new(w, h).expect("buffers");
    let mut table = RayTable::new(vec![[0.0f32; 2]; (w * h) as usize]);
    let (mut frames, mut points, mut voxels) = (0usize, 0u64, 0usize);
    for variety in Variety::ALL {
        let ds = SimDataset::new(7, Some(variety), SimParams::default(), Rig::builtin());
        let params = *board.segment.for_variety(variety);
        let shots: Vec<_> = ds.labels().iter().take(SHOTS).cloned().collect();
        for shot in &shots {
            let mut views = ds.load_shot(shot).expect("render");
            assert_eq!(views.len(), usize::from(VIEWPOINTS));
            if let Some(coeffs) = lens {
                for v in &mut views {
                    v.camera.intrinsics.model = Distortion::InverseBrownConrady;
                    v.camera.intrinsics.coeffs = coeffs;
                }
            }
            // As the agent: once per camera, a comparison on later shots.
            with.prepare_rays(&views[0].camera.intrinsics)
                .expect("table");
            let (mut a, mut b) = (with.perception(), without.perception());
            a.clear();
            b.clear();
            for v in &views {
                let what = format!(
                    "{:?} {variety} pepper {} view {}",
                    v.camera.intrinsics.model, shot.pepper_id, v.viewpoint
                );
                table.prepare(&v.camera.intrinsics).expect("table");
                let rays = table.rays().expect("built");
                let ray = rays
                    .for_intrinsics(&v.camera.intrinsics)
                    .expect("same camera");
                // Every depth pixel's point, not only the mask's.
                for (i, (&d, &r)) in v.depth.iter().zip(ray).enumerate() {
                    let (u, y) = ((i % w as usize) as u32, (i / w as usize) as u32);
                    let old = v.camera.back_project(u, y, d).expect("deproject");
                    let new = v.camera.back_project_ray(r, d);
                    assert_eq!(
                        old.map(|p| p.coords.map(f32::to_bits)),
                        new.map(|p| p.coords.map(f32::to_bits)),
                        "{what}: pixel ({u}, {y})"
                    );
                }
                let sa = a.add_view(&v.rgbd(), &params).expect("with");
                let sb = b.add_view(&v.rgbd(), &params).expect("without");
                assert_eq!(sa, sb, "{what}: view stats");
                points += sa.points as u64;
                frames += 1;
            }
            let (da, db) = (a.describe().expect("with"), b.describe().expect("without"));
            assert_eq!(da, db, "{variety} pepper {}: description", shot.pepper_id);
            let (ea, eb) = (
                a.box_entropies(&views[0].camera),
                b.box_entropies(&views[0].camera),
            );
            assert_eq!(ea.map(f64::to_bits), eb.map(f64::to_bits));
            assert_eq!(bits(with.filtered()), bits(without.filtered()));
            voxels += with.filtered().len();
        }
    }
    assert_eq!(frames, 2 * SHOTS * usize::from(VIEWPOINTS));
    // Real peppers: thousands of points a view, hundreds of voxels a shot.
    assert!(points / frames as u64 > 10_000, "{points} points");
    assert!(voxels / (2 * SHOTS) > 300, "{voxels} voxels");
}
