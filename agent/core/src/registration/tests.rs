//! Registration on synthetic clouds with known displacements: a lobed,
//! pepper-like ellipsoid seen from two viewpoints 60 degrees apart, planes
//! and spheres (degenerate), too few points, bounds, and random transforms
//! within the bounds (proptest).

use super::*;
use crate::camera::Intrinsics;
use crate::voxel_grid::{ColoredPoint, VoxelGrid};
use nalgebra::{Point3, Translation3, Unit};
use proptest::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::boxed::Box;
use std::vec;
use std::vec::Vec as StdVec;

/// The pepper's centre, where the simulator aims (base frame, metres).
const CENTRE: [f64; 3] = [0.6, 0.0, 0.9];

/// A point of the lobed ellipsoid at azimuth `t` and latitude `f`: half
/// axes 4 x 3.6 x 4.5 cm, four lobes of 8 %.
fn pepper(t: f64, f: f64) -> Vector3<f64> {
    let lobe = 1.0 + 0.08 * (4.0 * t).cos();
    Vector3::new(
        CENTRE[0] + 0.040 * lobe * f.cos() * t.cos(),
        CENTRE[1] + 0.036 * lobe * f.cos() * t.sin(),
        CENTRE[2] + 0.045 * f.sin(),
    )
}

/// The outward normal there (numerical partial derivatives).
fn pepper_normal(t: f64, f: f64) -> Vector3<f64> {
    let h = 1e-6;
    let dt = pepper(t + h, f) - pepper(t - h, f);
    let df = pepper(t, f + h) - pepper(t, f - h);
    let n = dt.cross(&df).normalize();
    let out = pepper(t, f) - v3(CENTRE.map(|c| c as f32));
    if n.dot(&out) < 0.0 { -n } else { n }
}

/// A camera 25 cm from the centre at azimuth `az` degrees (0: on -x).
fn eye(az: f64) -> Vector3<f64> {
    let a = az.to_radians();
    Vector3::new(
        CENTRE[0] - 0.25 * a.cos(),
        CENTRE[1] + 0.25 * a.sin(),
        CENTRE[2],
    )
}

/// Surface points sampled `steps` x `steps` in (azimuth, latitude) that face
/// `eye` at more than about 75 degrees of incidence.
fn visible(eye: &Vector3<f64>, steps: usize) -> StdVec<[f32; 3]> {
    let mut out = StdVec::new();
    for i in 0..steps {
        for j in 0..steps {
            let t = (i as f64 + 0.5) / steps as f64 * core::f64::consts::TAU;
            let f = ((j as f64 + 0.5) / steps as f64 - 0.5) * core::f64::consts::PI * 0.96;
            let p = pepper(t, f);
            let to_eye = (eye - p).normalize();
            if pepper_normal(t, f).dot(&to_eye) > 0.25 {
                out.push([p.x as f32, p.y as f32, p.z as f32]);
            }
        }
    }
    out
}

/// The 5 mm voxel means of `points`, as the pipeline's filtered cloud.
fn voxelised(points: &[[f32; 3]]) -> StdVec<[f32; 3]> {
    let mut g = Box::new(VoxelGrid::<8192>::new(0.005).unwrap());
    for &xyz in points {
        g.add(ColoredPoint { xyz, rgb: [0; 3] }).unwrap();
    }
    g.points().map(|p| p.xyz).collect()
}

fn apply(m: &Isometry3<f64>, p: [f32; 3]) -> [f32; 3] {
    let q = m * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
    [q.x as f32, q.y as f32, q.z as f32]
}

/// A registrar with the pepper's viewpoint-0 cloud as its reference.
fn registrar() -> Box<Registrar<8192>> {
    let mut r = Box::new(Registrar::<8192>::new());
    let e0 = eye(0.0);
    let cloud = voxelised(&visible(&e0, 400));
    r.set_reference(cloud, [e0.x as f32, e0.y as f32, e0.z as f32])
        .unwrap();
    r
}

/// `truth` displaced about the pepper: rotation `deg` about `axis` through
/// a point 2 cm off the centre, then a translation `mm`.
fn motion(axis: [f64; 3], deg: f64, mm: [f64; 3]) -> Isometry3<f64> {
    let pivot = Vector3::new(CENTRE[0] + 0.02, CENTRE[1] - 0.01, CENTRE[2] + 0.015);
    let rot = UnitQuaternion::from_axis_angle(
        &Unit::new_normalize(Vector3::from(axis)),
        deg.to_radians(),
    );
    let about = Isometry3::from_parts(Translation3::from(pivot), rot)
        * Isometry3::from_parts(Translation3::from(-pivot), UnitQuaternion::identity());
    Isometry3::from_parts(
        Translation3::from(Vector3::from(mm) * 1e-3),
        UnitQuaternion::identity(),
    ) * about
}

/// Loads the view from azimuth `az`, displaced by the inverse of `truth`
/// (so the correction that undoes it is `truth`), with Gaussian noise of
/// `noise_m` per axis.
fn load_displaced(
    r: &mut Registrar<8192>,
    az: f64,
    truth: &Isometry3<f64>,
    noise_m: f64,
    seed: u64,
) -> StdVec<[f32; 3]> {
    let e = eye(az);
    let inv = truth.inverse();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut gauss = || {
        // Box-Muller.
        let u: f64 = rng.random_range(1e-12..1.0);
        let v: f64 = rng.random_range(0.0..1.0);
        (-2.0 * u.ln()).sqrt() * (core::f64::consts::TAU * v).cos()
    };
    let pts: StdVec<[f32; 3]> = visible(&e, 100)
        .into_iter()
        .map(|p| {
            let q = apply(&inv, p);
            [0, 1, 2].map(|a| q[a] + (noise_m * gauss()) as f32)
        })
        .collect();
    let eye_src = apply(&inv, [e.x as f32, e.y as f32, e.z as f32]);
    r.load_points(pts.iter().copied(), eye_src).unwrap();
    pts
}

/// The largest distance, over `points`, between the fitted correction and
/// the true one, metres.
fn worst_error(fit: &Registration, truth: &Isometry3<f64>, points: &[[f32; 3]]) -> f64 {
    let c: Isometry3<f64> = nalgebra::convert(fit.correction);
    points
        .iter()
        .map(|&p| {
            let a = apply(&c, p);
            let b = apply(truth, p);
            v3(a).metric_distance(&v3(b))
        })
        .fold(0.0, f64::max)
}

#[test]
fn closed_form_eigenvectors_match_nalgebra() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..200 {
        // A random symmetric matrix: the upper triangle drawn, mirrored.
        let upper: [f64; 6] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
        let m = [
            [upper[0], upper[1], upper[2]],
            [upper[1], upper[3], upper[4]],
            [upper[2], upper[4], upper[5]],
        ];
        let (values, v) = smallest_eigenvector(&m).unwrap();
        let nm = nalgebra::Matrix3::from_fn(|i, j| m[i][j]);
        let eig = nalgebra::SymmetricEigen::new(nm);
        let mut want = [eig.eigenvalues[0], eig.eigenvalues[1], eig.eigenvalues[2]];
        want.sort_by(f64::total_cmp);
        for k in 0..3 {
            assert!((values[k] - want[k]).abs() < 1e-9, "{values:?} {want:?}");
        }
        // m v = l_min v, |v| = 1.
        let vv = Vector3::from(v);
        assert!((vv.norm() - 1.0).abs() < 1e-12);
        assert!((nm * vv - vv * values[0]).norm() < 1e-8, "{m:?}");
    }
    // A multiple of the identity and a matrix with a double smallest
    // eigenvalue have no unique smallest eigenvector.
    assert!(smallest_eigenvector(&[[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 2.0]]).is_none());
    assert!(smallest_eigenvector(&[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 3.0]]).is_none());
    assert!(smallest_eigenvector(&[[0.0; 3]; 3]).is_none());
}

#[test]
fn normals_of_the_reference_face_the_camera_and_the_surface() {
    let r = registrar();
    let (n, with) = r.reference_points();
    assert!(n > 300, "{n} points");
    // Points on the cloud's rim (about an eighth here) get no normal.
    assert!(with as f64 > 0.8 * n as f64, "{with} of {n} with normals");
    assert!(with < n, "the rim has no normals");
    let e0 = eye(0.0);
    for i in 0..n {
        let nv = r.reference.normal[i];
        if nv == [0.0; 3] {
            continue;
        }
        let p = v3(r.reference.xyz[i]);
        // Outward (away from the centre) and towards the camera.
        let out = (p - v3(CENTRE.map(|c| c as f32))).normalize();
        assert!(v3(nv).dot(&out) > 0.6, "normal {nv:?} at {p:?}");
        assert!(v3(nv).dot(&(e0 - p)) > 0.0);
    }
}

#[test]
fn a_known_displacement_is_recovered() {
    let mut r = registrar();
    let truth = motion([0.3, -0.5, 0.8], 1.2, [2.5, -1.5, 3.0]);
    let pts = load_displaced(&mut r, 60.0, &truth, 0.0, 1);
    let fit = r.register(&RegistrationParams::DEFAULT).unwrap();
    assert!(fit.accepted(), "{fit:?}");
    let err = worst_error(&fit, &truth, &pts);
    assert!(err < 0.4e-3, "worst point error {err} m: {fit:?}");
    assert!(fit.converged && fit.iterations < 20, "{fit:?}");
    assert!(fit.rms_m < 0.5e-3 && fit.rms_before_m > 1.0e-3, "{fit:?}");
    assert!(fit.overlap > 0.3, "{fit:?}");
    // The reported rotation is the fit's.
    let angle = UnitQuaternion::from(fit.correction.rotation)
        .angle()
        .to_degrees();
    assert!((fit.rotation_deg - angle).abs() < 1e-4);
    assert!((fit.rotation_deg - 1.2).abs() < 0.15, "{fit:?}");
}

#[test]
fn depth_noise_of_a_millimetre_costs_little_accuracy() {
    let mut r = registrar();
    let truth = motion([-0.7, 0.2, 0.4], 0.8, [-2.0, 3.0, 1.0]);
    let pts = load_displaced(&mut r, -60.0, &truth, 0.001, 2);
    let fit = r.register(&RegistrationParams::DEFAULT).unwrap();
    assert!(fit.accepted(), "{fit:?}");
    let err = worst_error(&fit, &truth, &pts);
    assert!(err < 0.8e-3, "worst point error {err} m: {fit:?}");
    assert!(fit.rms_m > 0.5e-3 && fit.rms_m < 1.5e-3, "{fit:?}");
}

#[test]
fn registration_is_deterministic() {
    let truth = motion([1.0, 1.0, 0.0], 1.0, [1.0, 2.0, -1.0]);
    let run = || {
        let mut r = registrar();
        load_displaced(&mut r, 60.0, &truth, 0.001, 3);
        r.register(&RegistrationParams::DEFAULT).unwrap()
    };
    let (a, b) = (run(), run());
    assert_eq!(a, b);
    let bits = |i: &Isometry3<f32>| {
        let q = i.rotation.quaternion();
        let t = i.translation.vector;
        [q.i, q.j, q.k, q.w, t.x, t.y, t.z].map(f32::to_bits)
    };
    assert_eq!(bits(&a.correction), bits(&b.correction));
}

#[test]
fn the_bounds_refuse_a_larger_correction() {
    let truth = motion([0.0, 0.0, 1.0], 0.3, [5.0, 0.0, 0.0]);
    let mut r = registrar();
    load_displaced(&mut r, 60.0, &truth, 0.0, 4);
    let tight = RegistrationParams {
        max_translation_m: 0.002,
        ..RegistrationParams::DEFAULT
    };
    let fit = r.register(&tight).unwrap();
    assert_eq!(fit.fallback, Some(Fallback::OutOfBounds), "{fit:?}");
    assert_eq!(fit.correction, Isometry3::identity());
    // What it found is reported: beyond the bound.
    assert!(fit.translation_norm_m() > 0.002, "{fit:?}");
    // The same view within the default bounds is accepted.
    let fit = r.register(&RegistrationParams::DEFAULT).unwrap();
    assert!(fit.accepted(), "{fit:?}");

    let truth = motion([0.2, 1.0, 0.1], 2.0, [0.0; 3]);
    load_displaced(&mut r, 60.0, &truth, 0.0, 5);
    let tight = RegistrationParams {
        max_rotation_deg: 1.0,
        ..RegistrationParams::DEFAULT
    };
    let fit = r.register(&tight).unwrap();
    assert_eq!(fit.fallback, Some(Fallback::OutOfBounds), "{fit:?}");
    assert!(fit.rotation_deg > 1.0);
}

/// Points of a square patch (side `side` m, spacing `step` m) of the plane
/// z = 0.9 + `dz`.
fn plane(side: f32, step: f32, dz: f32) -> StdVec<[f32; 3]> {
    let n = (side / step) as usize;
    let mut out = StdVec::new();
    for i in 0..n {
        for j in 0..n {
            out.push([0.55 + i as f32 * step, -0.05 + j as f32 * step, 0.9 + dz]);
        }
    }
    out
}

#[test]
fn a_plane_is_degenerate() {
    let mut r = Box::new(Registrar::<8192>::new());
    let above = [0.6, 0.0, 1.2];
    r.set_reference(voxelised(&plane(0.1, 0.001, 0.0)), above)
        .unwrap();
    r.load_points(plane(0.08, 0.0025, 0.001), above).unwrap();
    let fit = r.register(&RegistrationParams::DEFAULT).unwrap();
    assert_eq!(fit.fallback, Some(Fallback::Degenerate), "{fit:?}");
    assert!(fit.conditioning < 1e-6, "{fit:?}");
    assert_eq!(fit.correction, Isometry3::identity());
}

#[test]
fn a_sphere_keeps_its_reported_rotation_and_recovers_its_shift() {
    // A sphere turns freely about its centre: the system is poorly
    // conditioned and the prior keeps the reported rotation, while the
    // shift, which the two caps constrain, is recovered.
    let sphere = |t: f64, f: f64| {
        [
            (CENTRE[0] + 0.04 * f.cos() * t.cos()) as f32,
            (CENTRE[1] + 0.04 * f.cos() * t.sin()) as f32,
            (CENTRE[2] + 0.04 * f.sin()) as f32,
        ]
    };
    let cap = |az: f64, steps: usize| {
        let e = eye(az);
        let mut out = StdVec::new();
        for i in 0..steps {
            for j in 0..steps {
                let t = (i as f64 + 0.5) / steps as f64 * core::f64::consts::TAU;
                let f = ((j as f64 + 0.5) / steps as f64 - 0.5) * core::f64::consts::PI * 0.96;
                let p = sphere(t, f);
                let n = (v3(p) - v3(CENTRE.map(|c| c as f32))).normalize();
                if n.dot(&(e - v3(p)).normalize()) > 0.25 {
                    out.push(p);
                }
            }
        }
        (out, [e.x as f32, e.y as f32, e.z as f32])
    };
    let mut r = Box::new(Registrar::<8192>::new());
    let (reference, e0) = cap(0.0, 400);
    r.set_reference(voxelised(&reference), e0).unwrap();
    let (source, e1) = cap(60.0, 140);
    let shifted: StdVec<_> = source.iter().map(|p| [p[0] + 0.002, p[1], p[2]]).collect();
    r.load_points(shifted, e1).unwrap();
    let fit = r.register(&RegistrationParams::DEFAULT).unwrap();
    assert!(fit.accepted(), "{fit:?}");
    assert!(fit.conditioning < 1e-3, "{fit:?}");
    assert!(fit.rotation_deg < 0.2, "{fit:?}");
    let t = fit.translation_m;
    assert!((t[0] + 0.002).abs() < 0.2e-3, "{fit:?}");
    assert!(t[1].abs() < 0.2e-3 && t[2].abs() < 0.2e-3, "{fit:?}");
}

#[test]
fn too_few_points_fall_back_and_no_reference_is_an_error() {
    let mut r = Box::new(Registrar::<8192>::new());
    r.load_points(plane(0.02, 0.0025, 0.0), [0.6, 0.0, 1.2])
        .unwrap();
    assert_eq!(
        r.register(&RegistrationParams::DEFAULT),
        Err(RegistrationError::NoReference)
    );
    let mut r = registrar();
    // 6 x 6 points: fewer than MIN_POINTS.
    r.load_points(plane(0.015, 0.0025, 0.0), [0.6, 0.0, 1.2])
        .unwrap();
    let fit = r.register(&RegistrationParams::DEFAULT).unwrap();
    assert_eq!(fit.fallback, Some(Fallback::TooFewPoints));
    assert_eq!((fit.iterations, fit.source_points), (0, 36));
    // A reference of a few points refuses every view.
    r.set_reference(plane(0.01, 0.0025, 0.0), [0.6, 0.0, 1.2])
        .unwrap();
    load_displaced(&mut r, 60.0, &Isometry3::identity(), 0.0, 6);
    let fit = r.register(&RegistrationParams::DEFAULT).unwrap();
    assert_eq!(fit.fallback, Some(Fallback::TooFewPoints));
    r.clear();
    assert!(!r.has_reference());
}

#[test]
fn a_view_that_misses_the_reference_has_too_few_pairs() {
    let mut r = registrar();
    // The far side of the pepper (azimuth 180) never meets viewpoint 0.
    load_displaced(&mut r, 180.0, &Isometry3::identity(), 0.0, 7);
    let fit = r.register(&RegistrationParams::DEFAULT).unwrap();
    assert!(
        matches!(
            fit.fallback,
            Some(Fallback::TooFewPairs | Fallback::LowOverlap)
        ),
        "{fit:?}"
    );
    assert_eq!(fit.correction, Isometry3::identity());
}

#[test]
fn parameters_out_of_range_are_named() {
    RegistrationParams::DEFAULT.validate().unwrap();
    RegistrationParams::ENABLED.validate().unwrap();
    for (p, field) in [
        (
            RegistrationParams {
                max_iterations: 0,
                ..RegistrationParams::DEFAULT
            },
            "max_iterations",
        ),
        (
            RegistrationParams {
                max_pair_distance_m: f32::NAN,
                ..RegistrationParams::DEFAULT
            },
            "max_pair_distance_m",
        ),
        (
            RegistrationParams {
                max_rotation_deg: 45.0,
                ..RegistrationParams::DEFAULT
            },
            "max_rotation_deg",
        ),
        (
            RegistrationParams {
                min_overlap: 1.5,
                ..RegistrationParams::DEFAULT
            },
            "min_overlap",
        ),
        (
            RegistrationParams {
                source_points: 10,
                ..RegistrationParams::DEFAULT
            },
            "source_points",
        ),
    ] {
        assert_eq!(p.validate().unwrap_err().field, field);
    }
}

/// A small camera looking along +x at a plane 25 cm away, every pixel
/// masked and with depth.
fn flat_view() -> (DepthCamera, StdVec<u16>, StdVec<u8>) {
    let k = Intrinsics::pinhole(64, 48, 60.0, 60.0, 31.5, 23.5);
    let rot = UnitQuaternion::from_basis_unchecked(&[
        Vector3::new(0.0, -1.0, 0.0),
        Vector3::new(0.0, 0.0, -1.0),
        Vector3::new(1.0, 0.0, 0.0),
    ]);
    let cam = DepthCamera {
        intrinsics: k,
        depth_scale: 0.001,
        pose: Isometry3::from_parts(Translation3::new(0.35, 0.0, 0.9), rot),
    };
    (cam, vec![250; 64 * 48], vec![255; 64 * 48])
}

#[test]
fn a_view_is_sampled_on_a_lattice_of_at_most_the_target() {
    let (cam, depth, mut mask) = flat_view();
    let mut r = Box::new(Registrar::<8192>::new());
    // 3072 pixels, target 600: step 3 gives 22 x 16 = 352.
    assert_eq!(r.load_view(&cam, None, &depth, &mask, 600).unwrap(), 352);
    for p in &r.source.xyz[..r.source.len] {
        assert!((p[0] - 0.6).abs() < 1e-6, "{p:?}");
    }
    // The plane's normals face the camera (-x).
    assert!(
        r.source.normal[..r.source.len]
            .iter()
            .all(|n| (n[0] + 1.0).abs() < 1e-5)
    );
    // Every pixel when the target allows it; none without mask or depth.
    assert_eq!(r.load_view(&cam, None, &depth, &mask, 5000).unwrap(), 3072);
    mask[..64 * 24].fill(0);
    assert_eq!(r.load_view(&cam, None, &depth, &mask, 5000).unwrap(), 1536);
    // The ray table gives the same points.
    let mut t = crate::camera::RayTable::new(vec![[0.0f32; 2]; 64 * 48]);
    t.prepare(&cam.intrinsics).unwrap();
    let without: StdVec<_> = r.source.xyz[..r.source.len].to_vec();
    r.load_view(&cam, t.rays(), &depth, &mask, 5000).unwrap();
    assert_eq!(&r.source.xyz[..r.source.len], &without[..]);
    assert_eq!(
        r.load_view(&cam, None, &depth[1..], &mask, 600),
        Err(RegistrationError::FrameSize {
            what: "depth",
            len: 3071,
            expected: 3072
        })
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    /// Any motion within a degree and a half and 5 mm of each axis is
    /// recovered to a millimetre on the pepper, at most a third of the
    /// error at the reported pose (or 0.3 mm) (the prior of a degree holds back part
    /// of the rotation the lobes constrain weakly).
    #[test]
    fn random_motions_within_the_bounds_are_recovered(
        axis in proptest::array::uniform3(-1.0f64..1.0),
        deg in 0.0f64..1.5,
        mm in proptest::array::uniform3(-5.0f64..5.0),
        az in prop_oneof![Just(60.0f64), Just(-60.0), Just(45.0)],
    ) {
        prop_assume!(Vector3::from(axis).norm() > 0.1);
        let truth = motion(axis, deg, mm);
        let mut r = registrar();
        let pts = load_displaced(&mut r, az, &truth, 0.0, 8);
        let fit = r.register(&RegistrationParams::DEFAULT).unwrap();
        prop_assert!(fit.accepted(), "{:?}", fit);
        let err = worst_error(&fit, &truth, &pts);
        let reported = Registration { correction: Isometry3::identity(), ..fit };
        let before = worst_error(&reported, &truth, &pts);
        prop_assert!(err < 1.0e-3, "worst point error {} m: {:?}", err, fit);
        prop_assert!(
            err < (before / 3.0).max(0.3e-3),
            "{} m, {} m before: {:?}", err, before, fit
        );
        prop_assert!(fit.iterations <= RegistrationParams::DEFAULT.max_iterations);
    }
}
