//! Registration on rendered lab views (issue 22 section 4): the merged
//! clouds' colour features of views merged at their reported poses, with and
//! without registration, against those of the same views merged at their true
//! poses; and the poses themselves.
//!
//! Two sets of reported poses per pepper of `sim:1` (the first [`PEPPERS`]
//! main-dataset shots):
//! * **lab**: the poses the simulated arm reports (its own error: 1 mm and
//!   0.5 degrees, `SimParams::physical`);
//! * **perturbed**: the true poses with a hand-eye error (2 mm and a degree
//!   in the camera frame, one per pepper, as a miscalibrated flange-camera
//!   transform gives) and plant sway (3 mm per later view, base frame).
//!
//! Registration runs through the agent's one merge path
//! ([`Perception::add_view`] after [`Perception::set_reference`]). Run with
//! `--nocapture` for the measurements; on 12 peppers (72 merged clouds per
//! condition) it printed: lab 0.0244 -> 0.0216 mean normalised |feature
//! diff|, view pose error 2.51 -> 0.62 mm RMS; perturbed 0.0338 -> 0.0227,
//! 3.95 -> 0.80 mm; 57 of 60 fits accepted in each.

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use pepper_core::camera::{DepthCamera, RgbdView};
use pepper_core::features::FEATURE_COUNT;
use pepper_core::perception::Perception;
use pepper_core::registration::{Registration, RegistrationParams};
use pepper_formats::buffers::PerceptionBuffers;
use pepper_formats::dataset::DatasetSource;
use pepper_sim::SimDataset;
use pepper_sim::rig::builtin_profile;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Peppers measured.
const PEPPERS: usize = 12;

/// The view sets compared: viewpoint 0 with each candidate, and all six.
const SETS: [&[usize]; 6] = [
    &[0, 1],
    &[0, 2],
    &[0, 3],
    &[0, 4],
    &[0, 5],
    &[0, 1, 2, 3, 4, 5],
];

type Feats = [f64; FEATURE_COUNT];

/// The features of `set` merged at `poses` (registration as `buffers` is set).
fn merged(
    buffers: &mut PerceptionBuffers,
    rendered: &[pepper_sim::render::Rendered],
    poses: &[Isometry3<f32>],
    set: &[usize],
    seg: &pepper_core::segment::SegmentParams,
    fits: &mut Vec<Registration>,
) -> Feats {
    let view = |j: usize| RgbdView {
        camera: DepthCamera {
            pose: poses[j],
            ..rendered[j].view.camera
        },
        rgb: &rendered[j].view.rgb,
        depth: &rendered[j].view.depth,
    };
    let mut p: Perception<'_, _> = buffers.perception();
    p.clear();
    p.add_view(&view(0), seg).unwrap();
    p.describe().unwrap();
    p.set_reference(&view(0).camera).unwrap();
    for &j in &set[1..] {
        let stats = p.add_view(&view(j), seg).unwrap();
        fits.extend(stats.registration);
    }
    p.describe().unwrap().features
}

/// The reported poses of the perturbed condition: `true * hand_eye` and a
/// sway of the plant for the later views.
fn perturbed(truth: &[Isometry3<f32>], rng: &mut ChaCha8Rng) -> Vec<Isometry3<f32>> {
    let mut unit = || {
        let v = Vector3::new(
            rng.random_range(-1.0f32..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        v.try_normalize(1e-3).unwrap_or(Vector3::x())
    };
    let hand_eye = Isometry3::from_parts(
        Translation3::from(unit() * 0.002),
        UnitQuaternion::from_axis_angle(&Unit::new_normalize(unit()), 1f32.to_radians()),
    );
    truth
        .iter()
        .enumerate()
        .map(|(j, t)| {
            let sway = if j == 0 {
                Vector3::zeros()
            } else {
                unit() * 0.003
            };
            Translation3::from(sway) * t * hand_eye
        })
        .collect()
}

/// RMS distance, over `view`'s masked points, between where `pose` and
/// where `ideal` put them, metres.
fn pose_error(
    view: &RgbdView<'_>,
    mask: &[u8],
    pose: &Isometry3<f32>,
    ideal: &Isometry3<f64>,
) -> f64 {
    let (w, h) = (view.width() as usize, view.height() as usize);
    let cam = DepthCamera {
        pose: Isometry3::identity(),
        ..view.camera
    };
    let (mut sum, mut n) = (0.0, 0usize);
    for v in (0..h).step_by(4) {
        for u in (0..w).step_by(4) {
            let i = v * w + u;
            if mask[i] == 0 {
                continue;
            }
            let Some(p) = cam.back_project(u as u32, v as u32, view.depth[i]).unwrap() else {
                continue;
            };
            let p: Point3<f64> = nalgebra::convert(p);
            let a: Isometry3<f64> = nalgebra::convert(*pose);
            sum += (a * p - ideal * p).norm_squared();
            n += 1;
        }
    }
    (sum / n.max(1) as f64).sqrt()
}

/// What one condition measured.
#[derive(Default)]
struct Measured {
    /// Normalised |feature - perfect| without registration, per sample.
    before: Vec<f64>,
    /// The same with registration.
    after: Vec<f64>,
    /// RMS point error of the later views against their ideal pose, mm.
    pose_before: Vec<f64>,
    /// The same at the corrected pose.
    pose_after: Vec<f64>,
    fits: Vec<Registration>,
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len().max(1) as f64
}

#[test]
fn registration_brings_merged_features_closer_to_perfect_poses() {
    let ds = SimDataset::paper(1);
    let board = builtin_profile();
    let mut off = PerceptionBuffers::new(640, 480).unwrap();
    let mut on = PerceptionBuffers::new(640, 480).unwrap();
    on.set_registration(RegistrationParams::ENABLED);
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    // Per condition: samples of (perfect, before, after) features.
    let mut perfect_all: Vec<Feats> = Vec::new();
    let mut rows: [Vec<(Feats, Feats, Feats)>; 2] = [Vec::new(), Vec::new()];
    let mut m: [Measured; 2] = Default::default();
    let shots: Vec<_> = ds
        .labels()
        .iter()
        .filter(|l| l.repetition.is_none())
        .take(PEPPERS)
        .cloned()
        .collect();
    for shot in &shots {
        let rendered = ds.render(shot, &[0, 1, 2, 3, 4, 5]).unwrap();
        let seg = *board.segment.for_variety(shot.variety);
        let truth: Vec<Isometry3<f32>> = rendered
            .iter()
            .map(|r| nalgebra::convert(r.true_pose))
            .collect();
        let lab: Vec<Isometry3<f32>> = rendered
            .iter()
            .map(|r| r.view.as_recorded().camera.pose)
            .collect();
        let shaken = perturbed(&truth, &mut rng);
        for (c, reported) in [lab, shaken].iter().enumerate() {
            for set in SETS {
                let mut fits = Vec::new();
                let perfect = merged(&mut off, &rendered, &truth, set, &seg, &mut fits);
                let before = merged(&mut off, &rendered, reported, set, &seg, &mut fits);
                assert!(fits.is_empty(), "registration ran while off");
                let after = merged(&mut on, &rendered, reported, set, &seg, &mut fits);
                assert_eq!(fits.len(), set.len() - 1);
                if c == 0 {
                    perfect_all.push(perfect);
                }
                rows[c].push((perfect, before, after));
                if set.len() == 2 {
                    // The fit's pose against the ideal: the view's true pose
                    // carried into viewpoint 0's reported frame.
                    let j = set[1];
                    let fit = fits[0];
                    let frame: Isometry3<f64> = nalgebra::convert(reported[0] * truth[0].inverse());
                    let ideal_pose = frame * nalgebra::convert::<_, Isometry3<f64>>(truth[j]);
                    let v = rendered[j].view.rgbd();
                    let mut b = PerceptionBuffers::new(640, 480).unwrap();
                    let mask = {
                        let mut p = b.perception();
                        p.segment(&v, &seg).unwrap();
                        p.last_mask().to_vec()
                    };
                    let corrected = fit.correction * reported[j];
                    m[c].pose_before
                        .push(pose_error(&v, &mask, &reported[j], &ideal_pose) * 1e3);
                    m[c].pose_after
                        .push(pose_error(&v, &mask, &corrected, &ideal_pose) * 1e3);
                    m[c].fits.push(fit);
                }
            }
        }
    }
    // Each feature's spread over the perfect clouds, to compare features of
    // different units.
    let scale: Feats = std::array::from_fn(|k| {
        let xs: Vec<f64> = perfect_all.iter().map(|f| f[k]).collect();
        let mu = mean(&xs);
        (xs.iter().map(|x| (x - mu) * (x - mu)).sum::<f64>() / xs.len() as f64)
            .sqrt()
            .max(1e-9)
    });
    let diff = |a: &Feats, b: &Feats| {
        (0..FEATURE_COUNT)
            .map(|k| (a[k] - b[k]).abs() / scale[k])
            .sum::<f64>()
            / FEATURE_COUNT as f64
    };
    for (c, name) in ["lab", "perturbed"].iter().enumerate() {
        for (perfect, before, after) in &rows[c] {
            m[c].before.push(diff(perfect, before));
            m[c].after.push(diff(perfect, after));
        }
        let fits = &m[c].fits;
        let accepted: Vec<_> = fits.iter().filter(|f| f.accepted()).collect();
        let closer = m[c]
            .before
            .iter()
            .zip(&m[c].after)
            .filter(|(b, a)| a < b)
            .count();
        println!(
            "{name}: {} merged clouds of {} peppers: mean |feature - perfect| / feature spread {:.4} without registration, {:.4} with ({closer} closer); \
             view pose RMS error {:.2} mm -> {:.2} mm; {} of {} fits accepted, mean correction {:.2} mm {:.2} deg, {:.1} iterations",
            m[c].before.len(),
            shots.len(),
            mean(&m[c].before),
            mean(&m[c].after),
            mean(&m[c].pose_before),
            mean(&m[c].pose_after),
            accepted.len(),
            fits.len(),
            mean(
                &accepted
                    .iter()
                    .map(|f| f.translation_norm_m() as f64 * 1e3)
                    .collect::<Vec<_>>()
            ),
            mean(
                &accepted
                    .iter()
                    .map(|f| f.rotation_deg as f64)
                    .collect::<Vec<_>>()
            ),
            mean(
                &accepted
                    .iter()
                    .map(|f| f.iterations as f64)
                    .collect::<Vec<_>>()
            ),
        );
        let fallbacks: Vec<_> = fits
            .iter()
            .filter_map(|f| f.fallback)
            .map(|f| f.name())
            .collect();
        println!("{name}: fallbacks {fallbacks:?}");
    }
    let [lab, shaken] = &m;
    // The perturbed poses: registration brings the views and the features
    // back towards the true poses.
    assert!(mean(&shaken.pose_after) < 0.3 * mean(&shaken.pose_before));
    assert!(mean(&shaken.after) < 0.8 * mean(&shaken.before));
    // The lab's own arm error is smaller: registration must not make it worse.
    assert!(mean(&lab.pose_after) < 0.5 * mean(&lab.pose_before));
    assert!(mean(&lab.after) < mean(&lab.before));
    // Most fits are accepted on the lab's clean surfaces.
    for c in &m {
        let accepted = c.fits.iter().filter(|f| f.accepted()).count();
        assert!(
            accepted * 4 >= c.fits.len() * 3,
            "{accepted} of {}",
            c.fits.len()
        );
    }
}
