//! Tests of the greenhouse scene: determinism, the written files read back,
//! the truth's consistency, the occlusion distribution, the plan, the true
//! poses and the sway (what the ICP registration will be measured against).

use std::path::Path;

use nalgebra::{Isometry3, Point3, Vector3};
use pepper_formats::dataset::{
    DatasetSource, FolderDataset, MAX_NEIGHBOURS, ShotLabel, SimScene, Split, View, label,
};
use pepper_sim::{Rig, SimDataset, SimParams, write_shots};

fn greenhouse(seed: u64) -> SimDataset {
    SimDataset::paper_in(SimScene::Greenhouse, seed)
}

fn files_under(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().display().to_string();
                out.push((rel, std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

fn first(ds: &SimDataset, split: Split) -> ShotLabel {
    *ds.labels().iter().find(|l| l.split == split).unwrap()
}

#[test]
fn same_seed_same_bytes_and_files_read_back_equal_the_views() {
    let a = greenhouse(7);
    let b = greenhouse(7);
    let shots = [first(&a, Split::Train), first(&a, Split::Repeatability)];
    let dirs: Vec<_> = (0..2).map(|_| tempfile::tempdir().unwrap()).collect();
    write_shots(&a, &shots, dirs[0].path(), false).unwrap();
    write_shots(&b, &shots, dirs[1].path(), false).unwrap();
    let fa = files_under(dirs[0].path());
    assert_eq!(
        fa.len(),
        1 + 2 * 6 * 5,
        "labels + 2 shots x 6 views x (json, colour, depth, mask, labels)"
    );
    assert!(fa == files_under(dirs[1].path()), "same seed, same bytes");
    let json = String::from_utf8(
        fa.iter()
            .find(|(n, _)| n.ends_with("view0.json"))
            .unwrap()
            .1
            .clone(),
    )
    .unwrap();
    assert!(
        json.contains("\"truth\"") && json.contains("visible_fraction"),
        "{json}"
    );
    // The files read back are the in-memory views, truth and labels included.
    let folder = FolderDataset::open(dirs[0].path()).unwrap();
    for shot in &shots {
        let from_files = folder.load_shot(shot).unwrap();
        let in_memory = a.load_shot(shot).unwrap();
        for (f, m) in from_files.iter().zip(&in_memory) {
            assert!(
                f.truth.is_some() && f.truth == m.truth,
                "view {}",
                f.viewpoint
            );
            assert!(f == m, "view {}", f.viewpoint);
        }
        // The target the emulated arm names: view 0's centre, the same from
        // memory and from the files.
        let centre = in_memory[0].truth.as_ref().unwrap().target_centre;
        assert_eq!(a.target_centre(shot).unwrap(), Some(centre));
        assert_eq!(folder.target_centre(shot).unwrap(), Some(centre));
        // One view alone renders the same as in the shot.
        assert_eq!(a.load_view(shot, 4).unwrap(), in_memory[4]);
    }
    // Another seed differs.
    let c = greenhouse(8);
    assert_ne!(
        c.load_view(&first(&c, Split::Train), 0).unwrap().rgb,
        a.load_view(&shots[0], 0).unwrap().rgb
    );
}

/// Checks one view's truth against its own pixels.
fn check_truth(v: &View, what: &str) {
    let t = v.truth.as_ref().expect("greenhouse views have truth");
    let labels = t.labels.as_ref().expect("and labels");
    let mask = v.truth_mask.as_ref().unwrap();
    let n = t.neighbour_classes.len();
    assert!(n <= MAX_NEIGHBOURS, "{what}");
    assert!(
        t.neighbour_classes.iter().all(|c| (1..=4).contains(c)),
        "{what}: {:?}",
        t.neighbour_classes
    );
    let (mut target, mut silhouette) = (0u32, 0u32);
    for (i, &l) in labels.iter().enumerate() {
        let code = l & !label::SILHOUETTE;
        assert!(code <= label::MAX_CODE, "{what}: code {code}");
        assert!(
            !(label::NEIGHBOUR + n as u8..label::NEIGHBOUR + 4).contains(&code),
            "{what}: neighbour code {code} with {n} neighbours"
        );
        // The mask is exactly the target's pixels, inside its silhouette.
        assert_eq!(mask[i] != 0, code == label::TARGET, "{what}: pixel {i}");
        if code == label::TARGET {
            assert!(
                l & label::SILHOUETTE != 0,
                "{what}: target outside silhouette"
            );
        }
        target += u32::from(code == label::TARGET);
        silhouette += u32::from(l & label::SILHOUETTE != 0);
    }
    assert_eq!(
        (target, silhouette),
        (t.target_pixels, t.silhouette_pixels),
        "{what}"
    );
    assert!((0.0..=1.0).contains(&t.visible_fraction), "{what}");
    assert!(
        (t.visible_fraction as f64 - target as f64 / silhouette.max(1) as f64).abs() < 1e-6,
        "{what}"
    );
    assert!(
        silhouette > 5000,
        "{what}: the target fills part of the frame"
    );
    assert!((0.0..=1.0).contains(&t.occlusion_drawn), "{what}");
}

#[test]
fn truth_is_consistent_in_every_view() {
    let ds = greenhouse(3);
    let mut neighbours_seen = 0;
    for shot in ds
        .labels()
        .iter()
        .filter(|l| l.repetition.is_none())
        .take(4)
    {
        for v in ds.load_shot(shot).unwrap() {
            check_truth(
                &v,
                &format!("pepper {} view {}", shot.pepper_id, v.viewpoint),
            );
            neighbours_seen += v.truth.as_ref().unwrap().neighbour_classes.len();
        }
    }
    assert!(neighbours_seen > 0, "some shots have neighbours");
}

/// Beta(a, b) CDF by numerical integration (midpoint rule).
fn beta_cdf(x: f64, a: f64, b: f64) -> f64 {
    let pdf = |t: f64| t.powf(a - 1.0) * (1.0 - t).powf(b - 1.0);
    let n = 20_000;
    let integral = |hi: f64| {
        (0..n)
            .map(|i| pdf((i as f64 + 0.5) / n as f64 * hi))
            .sum::<f64>()
            * hi
            / n as f64
    };
    integral(x) / integral(1.0)
}

#[test]
fn occlusion_from_viewpoint_0_follows_the_documented_distribution() {
    let ds = greenhouse(1);
    let g = &SimParams::default().greenhouse;
    let shots: Vec<ShotLabel> = ds
        .labels()
        .iter()
        .filter(|l| l.repetition.is_none())
        .take(48)
        .copied()
        .collect();
    let (mut drawn, mut measured) = (Vec::new(), Vec::new());
    for shot in &shots {
        let v = ds.load_view(shot, 0).unwrap();
        let t = v.truth.unwrap();
        drawn.push(t.occlusion_drawn as f64);
        measured.push(1.0 - t.visible_fraction as f64);
    }
    // The placement reaches the drawn occlusion (within the arm's, the
    // hand-eye and the sway's shifts) for most shots.
    let close = drawn
        .iter()
        .zip(&measured)
        .filter(|(d, m)| (*d - *m).abs() < 0.08)
        .count();
    assert!(
        close as f64 >= 0.8 * shots.len() as f64,
        "{close} of {}: {drawn:?} vs {measured:?}",
        shots.len()
    );
    // Spread over 0-80 %: every 20 % band holds shots (Beta(1.5, 1.5) on
    // 0..0.8 puts 16 % of them in each outer band and 34 % in each inner
    // one, so 3 of 48 is far below the expected 7.8 and 16.3).
    let mut bands = [0usize; 4];
    for &m in &measured {
        bands[((m / 0.2).floor().max(0.0) as usize).min(3)] += 1;
    }
    assert!(
        bands.iter().all(|&n| n >= 3),
        "bands {bands:?}: {measured:?}"
    );
    // Empirical CDFs near Beta(a, b) scaled to occlusion_max (Kolmogorov-
    // Smirnov distance; 0.24 is the 1 % critical value for 48 samples).
    let [a, b] = g.occlusion_beta;
    for (name, xs) in [("drawn", &drawn), ("measured", &measured)] {
        let mut s = xs.clone();
        s.sort_by(f64::total_cmp);
        let ks = s
            .iter()
            .enumerate()
            .map(|(i, &x)| {
                let f = beta_cdf((x / g.occlusion_max).clamp(0.0, 1.0), a, b);
                (f - i as f64 / s.len() as f64)
                    .abs()
                    .max((f - (i + 1) as f64 / s.len() as f64).abs())
            })
            .fold(0.0, f64::max);
        assert!(ks < 0.24, "{name}: KS distance {ks}: {s:?}");
        assert!(
            s.iter().all(|&x| x <= g.occlusion_max + 0.1),
            "{name}: {s:?}"
        );
    }
}

#[test]
fn greenhouse_targets_are_the_lab_plan() {
    let gh = greenhouse(8);
    let lab = SimDataset::paper(8);
    assert_eq!(gh.labels(), lab.labels(), "Table 1 counts and splits");
    assert_eq!(gh.describe(), "sim-greenhouse:8");
    let ds = pepper_sim::open_dataset("sim-greenhouse:8").unwrap();
    assert_eq!(ds.describe(), "sim-greenhouse:8");
    assert_eq!(ds.labels(), lab.labels());
}

/// Nearest distance from `p` to any of `points`.
fn nearest(points: &[Vector3<f64>], p: &Vector3<f64>) -> f64 {
    points
        .iter()
        .map(|q| (q - p).norm())
        .fold(f64::INFINITY, f64::min)
}

/// Median distance of the target's visible depth points, placed with
/// `pose_of(view)` and moved back by `back_of(view)`, to its rest surface.
fn surface_error(
    ds: &SimDataset,
    shot: &ShotLabel,
    pose_of: &dyn Fn(&View) -> Isometry3<f32>,
    back_of: &dyn Fn(&View) -> Isometry3<f64>,
) -> Vec<f64> {
    let scene = ds.greenhouse_scene(shot).unwrap();
    let body: Vec<Vector3<f64>> = scene
        .pepper
        .body_mesh()
        .pos
        .iter()
        .map(|p| (scene.pepper_pose * Point3::from(*p)).coords)
        .collect();
    let mut medians = Vec::new();
    for v in ds.load_shot(shot).unwrap() {
        let mut cam = v.camera;
        cam.pose = pose_of(&v);
        let mask = v.truth_mask.as_ref().unwrap();
        let back = back_of(&v);
        let mut errs: Vec<f64> = (0..v.depth.len())
            .step_by(37)
            .filter(|&i| mask[i] != 0 && v.depth[i] != 0)
            .filter_map(|i| {
                let (u, w) = ((i % v.width as usize) as u32, (i / v.width as usize) as u32);
                let p = cam.back_project(u, w, v.depth[i]).ok()??;
                let p = back * Point3::new(p.x as f64, p.y as f64, p.z as f64);
                Some(nearest(&body, &p.coords))
            })
            .collect();
        if errs.len() < 30 {
            continue;
        }
        errs.sort_by(f64::total_cmp);
        medians.push(errs[errs.len() / 2]);
    }
    medians
}

#[test]
fn true_poses_and_sway_put_the_points_back_on_the_target() {
    // No arm, hand-eye or sway error, no depth noise: the reported pose is
    // the true one and the points lie on the target (within 2 mm).
    let ideal = SimDataset::new_in(
        SimScene::Greenhouse,
        2,
        None,
        SimParams::ideal(),
        Rig::builtin(),
    );
    let shot = ideal.labels()[0];
    let reported = |v: &View| v.camera.pose;
    let none = |_: &View| Isometry3::identity();
    let e = surface_error(&ideal, &shot, &reported, &none);
    assert!(!e.is_empty() && e.iter().all(|&m| m < 0.002), "{e:?}");
    // With the errors, the recorded true pose and the plant's motion put
    // the points back (depth noise remains); the reported pose alone does
    // not.
    let ds = greenhouse(2);
    let shot = ds.labels()[0];
    let truth = |v: &View| v.truth.as_ref().unwrap().camera_pose_true.isometry();
    let unsway = |v: &View| {
        nalgebra::convert::<_, Isometry3<f64>>(v.truth.as_ref().unwrap().plant_motion.isometry())
            .inverse()
    };
    let good = surface_error(&ds, &shot, &truth, &unsway);
    let bad = surface_error(&ds, &shot, &reported, &none);
    assert!(good.iter().all(|&m| m < 0.003), "{good:?}");
    let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len() as f64;
    assert!(mean(&bad) > 2.0 * mean(&good), "{bad:?} vs {good:?}");
    // The truth says what was perturbed: a few millimetres and about a
    // degree.
    for v in ds.load_shot(&shot).unwrap() {
        let t = v.truth.unwrap();
        let err = v.camera.pose.inverse() * t.camera_pose_true.isometry();
        assert!(err.translation.vector.norm() < 0.02, "{err:?}");
        assert!(err.rotation.angle().to_degrees() < 5.0, "{err:?}");
        let m = t.plant_motion.isometry();
        assert!(m.rotation.angle().to_degrees() < 5.0, "{m:?}");
    }
}

#[test]
fn greenhouse_parameters_are_validated_with_their_key() {
    for (text, key) in [
        (
            "[greenhouse]\nocclusion_max = 1.5",
            "greenhouse.occlusion_max",
        ),
        (
            "[greenhouse]\nocclusion_beta = [0.0, 1.0]",
            "greenhouse.occlusion_beta",
        ),
        (
            "[greenhouse]\nsolar_hour = [16.0, 8.0]",
            "greenhouse.solar_hour",
        ),
        (
            "[greenhouse]\nlatitude_deg = nan",
            "greenhouse.latitude_deg",
        ),
        (
            "[greenhouse]\nneighbour_count_weights = [0.0, 0.0, 0.0, 0.0, 0.0]",
            "greenhouse.neighbour_count_weights",
        ),
        (
            "[greenhouse]\nneighbour_gap_m = [0.0, 0.5]",
            "greenhouse.neighbour_gap_m",
        ),
        (
            "[greenhouse]\nthin_width_px = 0",
            "greenhouse.thin_width_px",
        ),
        ("[greenhouse]\ngutter_m = [4.0, 3.0]", "greenhouse.gutter_m"),
        (
            "[greenhouse]\nroof_height_m = 3.0",
            "greenhouse.roof_height_m",
        ),
        (
            "[greenhouse]\nsway_rotation_sigma_deg = -1.0",
            "greenhouse.sway_rotation_sigma_deg",
        ),
    ] {
        let e = SimParams::from_toml(text).unwrap_err().to_string();
        assert!(e.contains(key), "{text}: {e}");
    }
    let p = SimParams::from_toml("[greenhouse]\nsun_probability = 1.0").unwrap();
    assert_eq!(p.greenhouse.sun_probability, 1.0);
    assert!(SimParams::from_toml("[greenhouse]\nsunshine = 1.0").is_err());
}
