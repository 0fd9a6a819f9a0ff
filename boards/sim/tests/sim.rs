//! Tests of the simulated board: determinism, class fractions, geometry,
//! dataset counts, and the file round trip.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use nalgebra::{Point3, Vector3};
use pepper_core::Variety;
use pepper_formats::dataset::{DatasetSource, FolderDataset, ShotLabel, Split};
use pepper_sim::colour::hue_deg;
use pepper_sim::dataset::{REPEATABILITY, TABLE1, TWIST_DEG, VALIDATION_PER_CLASS};
use pepper_sim::pepper::class_fraction_range;
use pepper_sim::rng::{Purpose, stream};
use pepper_sim::scene::sample_pepper;
use pepper_sim::{Rig, SimDataset, SimParams, plan, write_shots};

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

fn pick(ds: &SimDataset, n: usize, split: Split) -> Vec<ShotLabel> {
    ds.labels()
        .iter()
        .filter(|l| l.split == split)
        .take(n)
        .copied()
        .collect()
}

#[test]
fn same_seed_same_bytes_different_seed_different() {
    let a = SimDataset::paper(11);
    let b = SimDataset::paper(11);
    let c = SimDataset::paper(12);
    let shots: Vec<ShotLabel> = pick(&a, 1, Split::Train)
        .into_iter()
        .chain(pick(&a, 1, Split::Repeatability))
        .collect();
    let dirs: Vec<_> = (0..3).map(|_| tempfile::tempdir().unwrap()).collect();
    write_shots(&a, &shots, dirs[0].path(), false).unwrap();
    write_shots(&b, &shots, dirs[1].path(), false).unwrap();
    let fa = files_under(dirs[0].path());
    let fb = files_under(dirs[1].path());
    assert_eq!(
        fa.len(),
        1 + 2 * 6 * 4,
        "labels + 2 shots x 6 views x 4 files"
    );
    assert!(fa == fb, "same seed must give byte-identical files");
    // Another seed (a different plan): the same selection rule.
    let c_shots: Vec<ShotLabel> = pick(&c, 1, Split::Train)
        .into_iter()
        .chain(pick(&c, 1, Split::Repeatability))
        .collect();
    write_shots(&c, &c_shots, dirs[2].path(), false).unwrap();
    let fc = files_under(dirs[2].path());
    let colour_a: Vec<_> = fa
        .iter()
        .filter(|(n, _)| n.ends_with("_color.png"))
        .collect();
    let colour_c: Vec<_> = fc
        .iter()
        .filter(|(n, _)| n.ends_with("_color.png"))
        .collect();
    assert_eq!(colour_a.len(), colour_c.len());
    for (x, y) in colour_a.iter().zip(&colour_c) {
        assert_ne!(x.1, y.1, "{} must differ between seeds", x.0);
    }
}

#[test]
fn rendering_order_does_not_matter() {
    let ds = SimDataset::paper(5);
    let l = ds.labels()[3];
    let all = ds.load_shot(&l).unwrap();
    // Render view 4 alone, after another pepper: identical.
    let _ = ds.load_view(&ds.labels()[7], 2).unwrap();
    assert_eq!(ds.load_view(&l, 4).unwrap(), all[4]);
}

#[test]
fn class_fractions_hold_on_the_rendered_surface() {
    let params = SimParams::default();
    for variety in Variety::ALL {
        for class in 2..=4u8 {
            let (lo, hi) = class_fraction_range(class);
            for k in 0..6u32 {
                let id = 1000 + 10 * class as u32 + k;
                let p = sample_pepper(3, id, variety, class, &params);
                let mut rng = stream(99, id, Purpose::Pepper, 7);
                let measured = p.measured_fraction(&mut rng, 100_000);
                assert!(
                    (p.coloured_fraction - measured).abs() < 0.01,
                    "{variety} class {class}: label {} measured {measured}",
                    p.coloured_fraction
                );
                assert!(
                    measured > lo - 0.006 && measured < hi + 0.006,
                    "{variety} class {class}: measured {measured} outside {lo}..{hi}"
                );
            }
        }
    }
}

/// Share of pepper pixels (truth mask) with a ripe hue in viewpoint 0.
fn ripe_pixel_share(view: &pepper_formats::dataset::View, variety: Variety) -> f64 {
    let mask = view.truth_mask.as_ref().unwrap();
    let (mut ripe, mut all) = (0usize, 0usize);
    for (i, &m) in mask.iter().enumerate() {
        if m == 0 {
            continue;
        }
        let px = [view.rgb[3 * i], view.rgb[3 * i + 1], view.rgb[3 * i + 2]];
        if let Some(h) = hue_deg(px) {
            all += 1;
            let is_ripe = match variety {
                Variety::Red => !(30.0..=330.0).contains(&h),
                Variety::Yellow => (30.0..70.0).contains(&h),
            };
            ripe += is_ripe as usize;
        }
    }
    ripe as f64 / all.max(1) as f64
}

#[test]
fn rendered_colour_follows_the_class() {
    let ds = SimDataset::paper(21);
    for variety in Variety::ALL {
        let mut mean = HashMap::new();
        for class in [2u8, 4] {
            let shots: Vec<_> = ds
                .labels()
                .iter()
                .filter(|l| l.variety == variety && l.class == class && l.repetition.is_none())
                .take(4)
                .copied()
                .collect();
            let shares: Vec<f64> = shots
                .iter()
                .map(|l| ripe_pixel_share(&ds.load_view(l, 0).unwrap(), variety))
                .collect();
            mean.insert(class, shares.iter().sum::<f64>() / shares.len() as f64);
        }
        assert!(mean[&4] > 0.85, "{variety} class 4 ripe share {}", mean[&4]);
        assert!(mean[&2] < 0.6, "{variety} class 2 ripe share {}", mean[&2]);
    }
}

/// Back-projection error (m) of visible pepper-body vertices at each viewpoint.
fn back_projection_errors(ds: &SimDataset, shot: &ShotLabel) -> Vec<Vec<f64>> {
    let scene = ds.scene(shot).unwrap();
    let body = scene.pepper.body_mesh();
    let rendered = ds.render(shot, &[0, 1, 2, 3, 4, 5]).unwrap();
    let mut per_view = Vec::new();
    for r in &rendered {
        let v = &r.view;
        let to_cam = r.true_pose.inverse();
        let mut errs = Vec::new();
        for p in &body.pos {
            let world = scene.pepper_pose * Point3::from(*p);
            let c = to_cam * world;
            let Some((u, w)) = v
                .camera
                .intrinsics
                .project(&Point3::new(c.x as f32, c.y as f32, c.z as f32))
            else {
                continue;
            };
            let (ui, vi) = (u.round() as i64, w.round() as i64);
            if ui < 0 || vi < 0 || ui >= v.width as i64 || vi >= v.height as i64 {
                continue;
            }
            let i = vi as usize * v.width as usize + ui as usize;
            let d = v.depth[i];
            let mask = v.truth_mask.as_ref().unwrap()[i];
            // Visible: on the mask and the pixel's depth agrees with the vertex
            // (within 1 mm, so the pixel centre sees the vertex's neighbourhood).
            if mask == 0 || d == 0 || (d as f64 * 0.001 - c.z).abs() > 0.001 {
                continue;
            }
            let back = v
                .camera
                .back_project(ui as u32, vi as u32, d)
                .unwrap()
                .unwrap();
            let back = Vector3::new(back.x as f64, back.y as f64, back.z as f64);
            errs.push((back - world.coords).norm());
        }
        per_view.push(errs);
    }
    per_view
}

#[test]
fn rendered_points_back_project_to_where_they_were() {
    // Without arm error and depth noise: within 2 mm at every viewpoint.
    let ds = SimDataset::new(2, None, SimParams::ideal(), Rig::builtin());
    let shot = ds.labels()[0];
    for (vp, errs) in back_projection_errors(&ds, &shot).iter().enumerate() {
        assert!(
            errs.len() > 200,
            "viewpoint {vp}: only {} visible vertices",
            errs.len()
        );
        let worst = errs.iter().cloned().fold(0.0, f64::max);
        assert!(worst < 0.002, "viewpoint {vp}: worst error {worst} m");
    }
    // With the arm's repeatability error and depth noise the JSON pose is the
    // reported one, so errors grow to about the arm error (~1 mm, 0.5 deg).
    let ds = SimDataset::paper(2);
    let shot = ds.labels()[0];
    let mut medians = Vec::new();
    for errs in back_projection_errors(&ds, &shot) {
        let mut e = errs.clone();
        e.sort_by(f64::total_cmp);
        medians.push(e[e.len() / 2]);
    }
    assert!(medians.iter().all(|&m| m < 0.005), "{medians:?}");
    assert!(
        medians.iter().any(|&m| m > 0.0005),
        "arm error missing: {medians:?}"
    );
}

#[test]
fn dataset_counts_follow_table_1() {
    let seed = 8;
    let peppers = plan(seed);
    assert_eq!(peppers.len(), 139);
    let ids: HashSet<u32> = peppers.iter().map(|p| p.id).collect();
    assert_eq!(ids.len(), 139, "ids are unique");
    for (variety, counts) in TABLE1 {
        for class in 2..=4u8 {
            let of = |f: &dyn Fn(&pepper_sim::dataset::PlannedPepper) -> bool| {
                peppers
                    .iter()
                    .filter(|p| p.variety == variety && p.class == class && f(p))
                    .count()
            };
            assert_eq!(of(&|_| true), counts[class as usize - 2]);
            assert_eq!(of(&|p| p.validation), VALIDATION_PER_CLASS);
            assert_eq!(of(&|p| p.repeatability), REPEATABILITY[class as usize - 2]);
        }
    }
    let ds = SimDataset::paper(seed);
    let labels = ds.labels();
    assert_eq!(labels.len(), 139 + 2 * 35 * 3);
    let count = |split: Split| labels.iter().filter(|l| l.split == split).count();
    assert_eq!(count(Split::Validation), 30);
    assert_eq!(count(Split::Train), 109);
    assert_eq!(count(Split::Repeatability), 210);
    for l in labels {
        let (lo, hi) = class_fraction_range(l.class);
        assert!(
            (lo as f32..=hi as f32).contains(&l.coloured_fraction),
            "{l:?}"
        );
        assert_eq!(l.mature, l.class >= 3);
    }
    // One variety only: exactly that variety's shots of the full dataset.
    let red = SimDataset::new(
        seed,
        Some(Variety::Red),
        SimParams::default(),
        Rig::builtin(),
    );
    let want: Vec<ShotLabel> = labels
        .iter()
        .filter(|l| l.variety == Variety::Red)
        .copied()
        .collect();
    assert_eq!(red.labels(), &want[..]);
    assert_eq!(want.iter().filter(|l| l.repetition.is_none()).count(), 69);
}

#[test]
fn repetitions_twist_the_pepper_by_120_degrees() {
    let ds = SimDataset::paper(4);
    let reps: Vec<ShotLabel> = ds
        .labels()
        .iter()
        .filter(|l| l.split == Split::Repeatability)
        .take(3)
        .copied()
        .collect();
    assert!(reps.iter().all(|l| l.pepper_id == reps[0].pepper_id));
    let s0 = ds.scene(&reps[0]).unwrap();
    for (k, rep) in reps.iter().enumerate() {
        let s = ds.scene(rep).unwrap();
        let rel = s.pepper_pose.rotation * s0.pepper_pose.rotation.inverse();
        let (axis, angle) = rel.axis_angle().map_or((Vector3::z_axis(), 0.0), |a| a);
        let want = (TWIST_DEG * k as f64).to_radians();
        let angle = if axis.z < 0.0 {
            std::f64::consts::TAU - angle
        } else {
            angle
        };
        assert!(
            (angle - want).abs() < 1e-9 || k == 0 && angle.abs() < 1e-9,
            "rep {k}: {angle}"
        );
        assert_eq!(s.pepper_pose.translation, s0.pepper_pose.translation);
    }
    let v0 = ds.load_view(&reps[0], 0).unwrap();
    let v1 = ds.load_view(&reps[1], 0).unwrap();
    assert_ne!(v0.rgb, v1.rgb);
}

#[test]
fn files_read_back_equal_the_in_memory_views() {
    let ds = SimDataset::paper(31);
    let shots: Vec<ShotLabel> = pick(&ds, 1, Split::Validation)
        .into_iter()
        .chain(pick(&ds, 1, Split::Repeatability))
        .collect();
    let dir = tempfile::tempdir().unwrap();
    write_shots(&ds, &shots, dir.path(), false).unwrap();
    let folder = FolderDataset::open(dir.path()).unwrap();
    assert_eq!(folder.labels(), &shots[..]);
    for shot in &shots {
        let from_files = folder.load_shot(shot).unwrap();
        let in_memory = ds.load_shot(shot).unwrap();
        for (f, m) in from_files.iter().zip(&in_memory) {
            let what = format!(
                "pepper {} rep {:?} view {}",
                shot.pepper_id, shot.repetition, f.viewpoint
            );
            assert_eq!(f.camera, m.camera, "{what}: camera");
            assert_eq!((f.width, f.height), (m.width, m.height), "{what}: size");
            assert!(f.rgb == m.rgb, "{what}: colour differs");
            assert!(f.depth == m.depth, "{what}: depth differs");
            assert!(f.truth_mask == m.truth_mask, "{what}: mask differs");
            assert!(f == m, "{what}");
        }
    }
}

#[test]
fn builtin_rig_is_the_board_profile() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../sim.toml");
    let rig = Rig::load(&path).unwrap();
    assert_eq!(rig, Rig::builtin());
    assert_eq!(rig.intrinsics.width, 640);
    assert_eq!(rig.viewpoints[2].azimuth_deg, 60.0);
    assert_eq!(rig.viewpoints[2].tilt_deg, 45.0);
    assert_eq!(rig.viewpoints[4].azimuth_deg, -60.0);
}

#[test]
fn open_dataset_understands_sim_specs() {
    let ds = pepper_sim::open_dataset("sim:3").unwrap();
    assert_eq!(ds.describe(), "sim:3");
    assert_eq!(ds.labels().len(), 349);
    assert!(pepper_sim::open_dataset("sim:three").is_err());
    let e = pepper_sim::open_dataset("/nonexistent/dataset")
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("labels.csv"), "{e}");
}
