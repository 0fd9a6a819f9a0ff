//! Tests of the reveal estimate on shapes whose answers can be worked out by
//! hand.

use super::occupancy::{Occupancy, VOXEL_M};
use super::shape::{self, SEMI_AXIS_RANGE_M};
use super::surface::{self, CELLS};
use super::*;
use crate::camera::Intrinsics;
use crate::viewpoint::{PAPER_VIEWPOINTS, camera_pose};
use nalgebra::Vector3;
use proptest::prelude::*;
use std::vec::Vec;

/// The pepper's centre in the tests (base frame).
const CENTRE: [f32; 3] = [0.6, 0.1, 1.0];
/// The paper's camera distance.
const DISTANCE: f32 = 0.25;

/// A D435-like colour camera, 640 x 480, 69 x 42 degrees.
fn intrinsics() -> Intrinsics {
    Intrinsics::pinhole(640, 480, 615.0, 615.0, 320.0, 240.0)
}

/// The camera of paper viewpoint `id` aimed at `CENTRE`.
fn camera(id: usize) -> DepthCamera {
    let (_, a, t) = PAPER_VIEWPOINTS[id];
    DepthCamera {
        intrinsics: intrinsics(),
        depth_scale: 0.001,
        pose: camera_pose(Point3::from(CENTRE), a, t, DISTANCE),
    }
}

fn candidates() -> [DepthCamera; CANDIDATES] {
    core::array::from_fn(|i| camera(i + 1))
}

fn eye(id: usize) -> [f32; 3] {
    camera(id).pose.translation.vector.into()
}

/// Points of the spheroid (`h`, `v`) around `CENTRE` that face the camera of
/// viewpoint `id` (what that view sees of a convex fruit), about 5 mm apart
/// as the merged cloud's voxels (a Fibonacci lattice), pushed along the normal by a deterministic noise
/// of up to `noise` metres.
fn seen_points(h: f32, v: f32, id: usize, noise: f32) -> Vec<ColoredPoint> {
    let e = eye(id);
    // Points of a lattice over the unit sphere, 5 mm apart on the fruit.
    let area = 4.0 * core::f32::consts::PI * h * h.max(v);
    let n = (area / (0.005 * 0.005)) as usize;
    let golden = core::f32::consts::PI * (3.0 - libm::sqrtf(5.0));
    let mut out = Vec::new();
    let mut state = 12345u32;
    for i in 0..n {
        let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
        let r = libm::sqrtf(1.0 - z * z);
        let phi = golden * i as f32;
        let u = [r * libm::cosf(phi), r * libm::sinf(phi), z];
        let normal = Vector3::new(u[0] / h, u[1] / h, u[2] / v).normalize();
        let mut p = Vector3::new(
            CENTRE[0] + h * u[0],
            CENTRE[1] + h * u[1],
            CENTRE[2] + v * u[2],
        );
        let to_eye = Vector3::from(e) - p;
        if normal.dot(&to_eye) <= 0.0 {
            continue;
        }
        state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        let jitter = (state >> 8) as f32 / (1u32 << 24) as f32 * 2.0 - 1.0;
        p += normal * (jitter * noise);
        out.push(ColoredPoint {
            xyz: p.into(),
            rgb: [200, 20, 20],
        });
    }
    out
}

/// The share of a sphere's surface that a camera at distance `d` from its
/// centre sees and one at the same distance, `gamma` radians away, has
/// seen: the cap of half-angle `alpha = acos(r / d)` minus its overlap
/// with the other, integrated over the circles of the cap (midpoint rule):
/// the circle at angle `theta` from the new camera's axis lies outside the
/// old cap where `cos(phi) <= k`, a share `1 - acos(k) / pi` of it.
fn analytic_reveal(r: f64, d: f64, gamma: f64) -> f64 {
    let alpha = libm::acos(r / d);
    let n = 20_000;
    let mut area = 0.0;
    for i in 0..n {
        let th = (i as f64 + 0.5) / n as f64 * alpha;
        let k = (libm::cos(alpha) - libm::cos(th) * libm::cos(gamma))
            / (libm::sin(th) * libm::sin(gamma));
        let outside = if k >= 1.0 {
            1.0
        } else if k <= -1.0 {
            0.0
        } else {
            1.0 - libm::acos(k) / core::f64::consts::PI
        };
        area += 2.0 * core::f64::consts::PI * libm::sin(th) * outside * alpha / n as f64;
    }
    area / (4.0 * core::f64::consts::PI)
}

/// The angle between the directions of viewpoints 0 and `id` from the centre.
fn angle_to_view0(id: usize) -> f64 {
    let (_, a, t) = PAPER_VIEWPOINTS[id];
    let (a, t) = (f64::from(a).to_radians(), f64::from(t).to_radians());
    // e(a, t) = (-cos t cos a, -cos t sin a, sin t); e(0, 0) = (-1, 0, 0).
    libm::acos(libm::cos(t) * libm::cos(a))
}

fn fitted(points: &[ColoredPoint]) -> RevealEstimator {
    let mut r = RevealEstimator::new();
    r.fit(points, &camera(0).pose).unwrap();
    r
}

#[test]
fn a_sphere_seen_from_viewpoint_0_is_recovered() {
    for radius in [0.035f32, 0.04, 0.05] {
        let pts = seen_points(radius, radius, 0, 0.001);
        let (s, q) = shape::fit(&pts, &camera(0).pose).unwrap();
        for (c, want) in s.centre.iter().zip(CENTRE) {
            assert!(
                (c - f64::from(want)).abs() < 0.002,
                "r {radius}: centre {:?}",
                s.centre
            );
        }
        assert!((s.horizontal - f64::from(radius)).abs() < 0.002, "{s:?}");
        assert!((s.vertical - f64::from(radius)).abs() < 0.002, "{s:?}");
        // Uniform noise of +-1 mm has an RMS of 1/sqrt(3) mm.
        assert!(q.rms_mm > 0.4 && q.rms_mm < 0.8, "{q:?}");
        assert_eq!(q.within_share, 1.0);
        assert_eq!(q.points as usize, pts.len());
    }
}

#[test]
fn a_tall_pepper_is_fitted_as_a_tall_spheroid() {
    let pts = seen_points(0.04, 0.055, 0, 0.0);
    let (s, q) = shape::fit(&pts, &camera(0).pose).unwrap();
    assert!((s.horizontal - 0.04).abs() < 0.003, "{s:?}");
    assert!((s.vertical - 0.055).abs() < 0.003, "{s:?}");
    assert!(q.rms_mm < 1.0, "{q:?}");
}

#[test]
fn a_neighbour_in_the_mask_is_not_fitted_but_hides() {
    // The target on the optical axis and a neighbour of the same size 9 cm
    // to its right (base -y), both seen from viewpoint 0, all in one cloud.
    let r = 0.04;
    let target = seen_points(r, r, 0, 0.0);
    let shift = Vector3::new(0.0, -0.09, 0.0);
    let mut cloud = target.clone();
    cloud.extend(seen_points(r, r, 0, 0.0).into_iter().map(|p| ColoredPoint {
        xyz: (Vector3::from(p.xyz) + shift).into(),
        ..p
    }));
    let (s, q) = shape::fit(&cloud, &camera(0).pose).unwrap();
    for (c, want) in s.centre.iter().zip(CENTRE) {
        assert!((c - f64::from(want)).abs() < 0.002, "{s:?}");
    }
    assert!((s.horizontal - 0.04).abs() < 0.002, "{s:?}");
    // Half the points are the neighbour's: the quality says so.
    assert!((q.within_share - 0.5).abs() < 0.05, "{q:?}");
    // The neighbour's points are occluders: viewpoint 1 (60 degrees to the
    // right) looks at the target past it and loses part of its reveal.
    let alone = fitted(&target);
    let both = fitted(&cloud);
    assert_eq!(alone.occupancy().occupied(), 0);
    assert!(both.occupancy().occupied() > 50);
    let (a, b) = (alone.reveal(&camera(1)), both.reveal(&camera(1)));
    assert!(b.blocked > 0 && b.share < a.share, "{a:?} {b:?}");
    // Viewpoint 5 (to the left) does not look past it; the two fits differ
    // in the last digits only.
    let (a, b) = (alone.reveal(&camera(5)), both.reveal(&camera(5)));
    assert_eq!((a.cells, a.blocked), (b.cells, b.blocked));
    assert!((a.share - b.share).abs() < 1e-4, "{a:?} {b:?}");
}

#[test]
fn sizes_outside_a_peppers_are_clamped() {
    // A 2 cm ball (a cherry, a blob of leaf) is fitted at the smallest
    // pepper size, and fits badly: its quality says so.
    let pts = seen_points(0.02, 0.02, 0, 0.0);
    let (s, q) = shape::fit(&pts, &camera(0).pose).unwrap();
    assert_eq!(s.horizontal, SEMI_AXIS_RANGE_M[0]);
    assert_eq!(s.vertical, SEMI_AXIS_RANGE_M[0]);
    assert!(q.rms_mm > 1.0, "{q:?}");
    // A flat sheet: the prior holds it at a pepper's size.
    let sheet: Vec<ColoredPoint> = (0..400)
        .map(|i| ColoredPoint {
            xyz: [
                CENTRE[0] - 0.03,
                CENTRE[1] + (i % 20) as f32 * 0.004 - 0.04,
                CENTRE[2] + (i / 20) as f32 * 0.004 - 0.04,
            ],
            rgb: [0; 3],
        })
        .collect();
    let (s, q) = shape::fit(&sheet, &camera(0).pose).unwrap();
    assert!(s.horizontal <= SEMI_AXIS_RANGE_M[1] && s.vertical <= SEMI_AXIS_RANGE_M[1]);
    assert!(q.within_share < 0.9, "{q:?}");
}

#[test]
fn cells_cover_the_sphere_once() {
    let mut omega = 0.0;
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for c in 0..CELLS {
        let (u, w) = surface::cell_direction(c);
        assert!((shape::norm(u) - 1.0).abs() < 1e-12);
        assert_eq!(surface::cell_of(u), Some(c));
        omega += w;
        lo = lo.min(w);
        hi = hi.max(w);
    }
    assert!(
        (omega - 4.0 * core::f64::consts::PI).abs() < 1e-9,
        "{omega}"
    );
    // Equi-angular cells: solid angles within a factor 1.5 of each other.
    assert!(hi / lo < 1.5, "{lo} {hi}");
    // The sampled area of a sphere and of a spheroid (Knud Thomsen's
    // formula is within 1.1 %).
    let mut s = Surface::default();
    s.sample(&Spheroid::sphere([0.0; 3], 0.04));
    assert!((s.area() - 4.0 * core::f64::consts::PI * 0.0016).abs() < 1e-3 * s.area());
    let (a, c) = (0.04f64, 0.055f64);
    s.sample(&Spheroid {
        centre: [0.0; 3],
        horizontal: a,
        vertical: c,
    });
    let p = 1.6075;
    let thomsen = 4.0
        * core::f64::consts::PI
        * libm::pow(
            (libm::pow(a * a, p) + 2.0 * libm::pow(a * c, p)) / 3.0,
            1.0 / p,
        );
    assert!(
        (s.area() - thomsen).abs() < 0.015 * thomsen,
        "{} {thomsen}",
        s.area()
    );
    assert_eq!(surface::cell_of([0.0; 3]), None);
    assert_eq!(surface::cell_of([f64::NAN, 0.0, 0.0]), None);
}

#[test]
fn view_0_sees_its_cap_and_each_candidate_reveals_the_analytic_share() {
    let r = 0.04;
    let est = fitted(&seen_points(r, r, 0, 0.0));
    // The cap a camera at 25 cm sees of a 4 cm sphere: (1 - r / d) / 2.
    let cap = (1.0 - f64::from(r) / f64::from(DISTANCE)) / 2.0;
    let seen = f64::from(est.seen_share());
    // Measured 0.428: the reach widens the patch by a third of a voxel.
    assert!(seen > cap && seen < cap + 0.02, "seen {seen}, cap {cap}");
    let got = est.reveal_all(&candidates());
    for (i, g) in got.iter().enumerate() {
        let want = analytic_reveal(f64::from(r), f64::from(DISTANCE), angle_to_view0(i + 1));
        assert!(
            // Measured within 0.013 (the cells' layout).
            (f64::from(g.share) - want).abs() < 0.02,
            "viewpoint {}: {} against {want}",
            i + 1,
            g.share
        );
        assert_eq!(g.blocked, 0);
        assert!(g.cells > 0);
    }
    // The mirror pairs (1, 5) and (2, 4) reveal the same up to the cells'
    // layout; the tilted side views (2, 4) more than the level ones, the
    // straight-up tilt (3) least.
    assert!((got[0].share - got[4].share).abs() < 0.01, "{got:?}");
    assert!((got[1].share - got[3].share).abs() < 0.01, "{got:?}");
    assert!(got[2].share < got[0].share && got[0].share < got[1].share);
    // Viewpoint 0 itself reveals nothing new.
    assert_eq!(est.reveal(&camera(0)).cells, 0);
}

/// Points of a square sheet facing viewpoint `id`, `from_centre` metres
/// from the centre towards its camera, `half` metres wide each way, 3 mm
/// apart.
fn wall_towards(id: usize, from_centre: f32, half: f32) -> Vec<[f32; 3]> {
    let pose = camera(id).pose;
    let fwd = pose.rotation * Vector3::z();
    let (right, down) = (pose.rotation * Vector3::x(), pose.rotation * Vector3::y());
    let mid = Vector3::from(CENTRE) - fwd * from_centre;
    let n = (2.0 * half / 0.003) as i32;
    let mut out = Vec::new();
    for i in 0..=n {
        for j in 0..=n {
            let (a, b) = (i as f32 * 0.003 - half, j as f32 * 0.003 - half);
            out.push((mid + right * a + down * b).into());
        }
    }
    out
}

#[test]
fn a_wall_in_front_of_candidate_1_hides_what_it_would_reveal() {
    let r = 0.04;
    let mut est = fitted(&seen_points(r, r, 0, 0.0));
    let free = est.reveal_all(&candidates());
    let added = wall_towards(1, 0.12, 0.07)
        .into_iter()
        .filter(|&p| est.add_occluder(p))
        .count();
    assert!(added > 1000, "{added}");
    let walled = est.reveal_all(&candidates());
    assert_eq!(walled[0].cells, 0, "{walled:?}");
    assert_eq!(walled[0].share, 0.0);
    assert_eq!(walled[0].blocked, free[0].cells);
    // The other side's views do not look through the wall.
    for i in [3, 4] {
        assert_eq!(walled[i], free[i], "viewpoint {}", i + 1);
    }
    // Viewpoint 2 (60/45) looks past the wall's top edge for most of it.
    assert!(walled[1].share > 0.5 * free[1].share, "{walled:?} {free:?}");
}

#[test]
fn what_lies_behind_or_on_the_target_is_not_an_occluder() {
    let r = 0.04;
    let pts = seen_points(r, r, 0, 0.0);
    let mut est = fitted(&pts);
    let free = est.reveal_all(&candidates());
    // A wall 10 cm behind the centre, seen past the pepper (the lab's).
    let behind: Vec<[f32; 3]> = (0..40 * 40)
        .map(|i| {
            [
                CENTRE[0] + 0.10,
                CENTRE[1] + (i % 40) as f32 * 0.005 - 0.1,
                CENTRE[2] + (i / 40) as f32 * 0.005 - 0.1,
            ]
        })
        .collect();
    assert!(behind.iter().all(|&p| !est.add_occluder(p)));
    // The target's own points (depth the mask left out), and points inside.
    assert!(pts.iter().all(|p| !est.add_occluder(p.xyz)));
    assert!(!est.add_occluder(CENTRE));
    assert!(!est.add_occluder([f32::NAN, 0.0, 0.0]));
    // Far away: outside the grid.
    assert!(!est.add_occluder([CENTRE[0] - 1.0, CENTRE[1], CENTRE[2]]));
    assert_eq!(est.occupancy().occupied(), 0);
    assert_eq!(est.reveal_all(&candidates()), free);
}

#[test]
fn occluders_come_from_the_depth_outside_the_mask() {
    // A frame of viewpoint 0 where every pixel sees a plane 5 cm in front
    // of the centre (a leaf just in front of the fruit, filling the view)
    // and the mask covers the right half: only the left half's plane is
    // an occluder.
    let est0 = fitted(&seen_points(0.04, 0.04, 0, 0.0));
    let cam = camera(0);
    let (w, h) = (640usize, 480usize);
    let depth = std::vec![((DISTANCE - 0.05) * 1000.0) as u16; w * h];
    let rgb = std::vec![0u8; 3 * w * h];
    let mut mask = std::vec![0u8; w * h];
    for v in 0..h {
        for u in w / 2..w {
            mask[v * w + u] = 255;
        }
    }
    let view = RgbdView {
        camera: cam,
        rgb: &rgb,
        depth: &depth,
    };
    let mut est = est0.clone();
    let added = est.add_occluders(&view, &mask, None).unwrap();
    assert!(added > 1000, "{added}");
    // Every occupied voxel is on the plane (x = centre - 0.05 in the base
    // frame, viewpoint 0 looks along +x) and on the image's left, which is
    // base +y.
    let mut checked = 0;
    let cx = CENTRE[0] - 0.05;
    for i in -30..30 {
        for j in -30..30 {
            let p = [cx, CENTRE[1] + i as f32 * 0.01, CENTRE[2] + j as f32 * 0.01];
            if est.occupancy().contains(p) {
                assert!(p[1] > CENTRE[1] - 0.011, "{p:?}");
                checked += 1;
            }
        }
    }
    assert!(checked > 100, "{checked}");
    assert_eq!(est.occupancy().occupied(), checked);
    // The plane's left half hides part of what viewpoint 5 (-60/0, towards
    // base +y) would reveal, and nothing of what viewpoint 1 (towards -y,
    // where the mask cut the plane away) would.
    let (free, r) = (
        est0.reveal_all(&candidates()),
        est.reveal_all(&candidates()),
    );
    assert!(r[4].share < 0.75 * free[4].share, "{r:?} {free:?}");
    assert!(r[4].blocked > 10, "{r:?}");
    assert_eq!(r[0], free[0]);
    // Each unseen cell facing a camera is revealed or blocked.
    for (a, b) in r.iter().zip(&free) {
        assert_eq!(a.cells + a.blocked, b.cells, "{r:?} {free:?}");
    }
    // Wrong sizes are errors, not panics.
    let e = est.add_occluders(&view, &mask[..10], None).unwrap_err();
    assert!(
        matches!(e, RevealError::FrameSize { what: "mask", .. }),
        "{e}"
    );
    let mut none = RevealEstimator::new();
    assert_eq!(
        none.add_occluders(&view, &mask, None),
        Err(RevealError::NoShape)
    );
}

#[test]
fn too_few_points_or_no_viewing_ray_give_an_error_and_no_reveal() {
    let mut est = RevealEstimator::new();
    assert_eq!(
        est.fit(&[], &camera(0).pose),
        Err(RevealError::Fit(FitError::TooFewPoints {
            points: 0,
            needed: shape::MIN_POINTS
        }))
    );
    let one = [ColoredPoint {
        xyz: CENTRE,
        rgb: [0; 3],
    }];
    assert!(matches!(
        est.fit(&one, &camera(0).pose),
        Err(RevealError::Fit(FitError::TooFewPoints { points: 1, .. }))
    ));
    assert_eq!(est.reveal(&camera(1)), CandidateReveal::default());
    assert_eq!(est.seen_share(), 0.0);
    assert!(est.shape().is_none());
    assert!(!est.add_occluder(CENTRE));
    // Many copies of one point: a pepper-sized ball behind it, no panic.
    let same = [one[0]; 50];
    let q = est.fit(&same, &camera(0).pose).unwrap();
    assert!(q.rms_mm.is_finite());
    let (s, _) = est.shape().unwrap();
    assert!(
        s.centre[0] > f64::from(CENTRE[0]),
        "behind the point: {s:?}"
    );
    // The camera at the points.
    assert_eq!(
        est.fit(
            &same,
            &nalgebra::Isometry3::translation(CENTRE[0], CENTRE[1], CENTRE[2])
        ),
        Err(RevealError::Fit(FitError::NoViewingRay))
    );
    assert!(est.shape().is_none());
}

#[test]
fn a_later_views_points_are_seen_too() {
    let r = 0.04;
    let mut est = fitted(&seen_points(r, r, 0, 0.0));
    let before = est.reveal(&camera(1));
    est.add_seen(&seen_points(r, r, 1, 0.0));
    // Everything viewpoint 1 shows is now seen.
    assert_eq!(est.reveal(&camera(1)).cells, 0, "{before:?}");
    assert!(est.seen_share() > 0.55);
}

#[test]
fn the_ray_walk_finds_every_voxel_a_fine_march_finds() {
    let mut occ = Occupancy::default();
    occ.reset([0.0; 3]);
    assert!(!occ.blocked([-0.25, 0.0, 0.0], [0.0, 0.0, 0.0]));
    assert!(occ.insert([-0.1, 0.001, 0.001]));
    assert!(occ.insert([-0.1, 0.001, 0.001]));
    assert_eq!(occ.occupied(), 1);
    assert!(occ.blocked([-0.25, 0.0, 0.0], [0.0, 0.0, 0.0]));
    // Reversed: the end margin is at the other end, the voxel is still hit.
    assert!(occ.blocked([0.0, 0.0, 0.0], [-0.25, 0.0, 0.0]));
    // The voxel spans x in [-0.1, -0.09]: a segment ending 5 mm past its
    // near face is walked only to 1 cm before it; one ending 2 cm past is
    // walked into it.
    assert!(!occ.blocked([-0.25, 0.005, 0.005], [-0.095, 0.005, 0.005]));
    assert!(occ.blocked([-0.25, 0.005, 0.005], [-0.080, 0.005, 0.005]));
    // A camera outside the grid (more than 32 cm away) still finds it.
    assert!(occ.blocked([-0.6, 0.005, 0.005], [0.0, 0.005, 0.005]));
    // Passing beside it.
    assert!(!occ.blocked([-0.25, 0.02, 0.0], [0.0, 0.02, 0.0]));
    assert!(!occ.contains([5.0, 0.0, 0.0]));
    assert!(!occ.insert([5.0, 0.0, 0.0]));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Whatever the cloud, nothing panics and every figure stays in range.
    #[test]
    fn random_clouds_give_values_in_range(
        pts in proptest::collection::vec(
            (-0.3f32..0.3, -0.3f32..0.3, -0.3f32..0.3), 0..200),
        occluders in proptest::collection::vec(
            (-0.3f32..0.3, -0.3f32..0.3, -0.3f32..0.3), 0..200),
        bad in any::<bool>(),
    ) {
        let mut cloud: Vec<ColoredPoint> = pts
            .iter()
            .map(|&(x, y, z)| ColoredPoint {
                xyz: [CENTRE[0] + x, CENTRE[1] + y, CENTRE[2] + z],
                rgb: [0; 3],
            })
            .collect();
        if bad {
            cloud.push(ColoredPoint { xyz: [f32::NAN, f32::INFINITY, 0.0], rgb: [0; 3] });
        }
        let mut est = RevealEstimator::new();
        if let Ok(q) = est.fit(&cloud, &camera(0).pose) {
            prop_assert!(q.rms_mm.is_finite() && q.rms_mm >= 0.0);
            prop_assert!((0.0..=1.0).contains(&q.within_share));
            let (s, _) = est.shape().unwrap();
            prop_assert!((SEMI_AXIS_RANGE_M[0]..=SEMI_AXIS_RANGE_M[1]).contains(&s.horizontal));
            prop_assert!((SEMI_AXIS_RANGE_M[0]..=SEMI_AXIS_RANGE_M[1]).contains(&s.vertical));
        }
        for &(x, y, z) in &occluders {
            est.add_occluder([CENTRE[0] + x, CENTRE[1] + y, CENTRE[2] + z]);
        }
        prop_assert!((0.0..=1.0).contains(&est.seen_share()));
        let mut unseen_total = 0.0;
        for r in est.reveal_all(&candidates()) {
            prop_assert!((0.0..=1.0).contains(&r.share));
            prop_assert!(usize::from(r.cells) + usize::from(r.blocked) <= CELLS);
            unseen_total = r.share.max(unseen_total);
        }
        prop_assert!(unseen_total <= 1.0 - est.seen_share() + 1e-4);
    }

    /// A segment the voxel walk calls free passes no occupied voxel at any
    /// point of a fine march along it (short of the end margin).
    #[test]
    fn the_walk_misses_nothing(
        v in (-20i32..20, -20i32..20, -20i32..20),
        a in (-0.3f32..0.3, -0.3f32..0.3, -0.3f32..0.3),
        b in (-0.3f32..0.3, -0.3f32..0.3, -0.3f32..0.3),
    ) {
        let mut occ = Occupancy::default();
        occ.reset([0.0; 3]);
        let voxel = [v.0, v.1, v.2].map(|k| (k as f32 + 0.5) * VOXEL_M);
        occ.insert(voxel);
        let (a, b) = ([a.0, a.1, a.2], [b.0, b.1, b.2]);
        let d: [f32; 3] = core::array::from_fn(|k| b[k] - a[k]);
        let len = libm::sqrtf(d.iter().map(|x| x * x).sum());
        if len > occupancy::END_MARGIN_M && !occ.blocked(a, b) {
            let stop = 1.0 - occupancy::END_MARGIN_M / len;
            for i in 0..=2000 {
                let t = i as f32 / 2000.0 * stop;
                // Away from voxel faces, where rounding may go either way.
                let p: [f32; 3] = core::array::from_fn(|k| a[k] + t * d[k]);
                let g = p.map(|x| x / VOXEL_M);
                let near_face = g.iter().any(|x| (x - libm::roundf(*x)).abs() < 1e-3);
                prop_assert!(near_face || !occ.contains(p), "{p:?} t {t}");
            }
        }
    }
}

#[test]
fn the_estimator_fits_in_44_kib() {
    // The module docs' figure: 32 KiB of occupancy bits, 384 samples.
    let size = core::mem::size_of::<RevealEstimator>();
    assert!(size <= 44 * 1024, "{size} bytes");
    assert!(size >= 32 * 1024 + CELLS * 28, "{size} bytes");
}
