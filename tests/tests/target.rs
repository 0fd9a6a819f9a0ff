//! The pepper the arm names (protocol revision 2, `docs/protocol.md` section
//! 4.1): the emulated arm sends each pepper's centre with its detector error
//! in `Classify` (tag 7), the agent logs it; without a target (`--no-target`,
//! tag 0) the agent answers as before. And the compatibility matrix with the
//! programs of a build from before targets (`PEPPER_OLD_BIN`, opt-in).

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion};
use pepper_bench_tests::{
    RunResult, RunSpec, check_invariants, fixture, offline_verdicts_of, run_bench,
    write_sim_dataset,
};
use pepper_formats::dataset::{DatasetSource, ShotLabel, Split};
use pepper_sim_cli::arm::target::Detector;
use serde_json::Value;

fn f32s(v: &Value) -> Vec<f32> {
    v.as_array()
        .unwrap_or_else(|| panic!("{v} is not an array"))
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect()
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap_or_else(|| panic!("{v} is not an array"))
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// The decision log's line of the verdict the arm accepted for pepper `p`.
fn log_line<'a>(r: &'a RunResult, p: &Value) -> &'a Value {
    r.log
        .iter()
        .find(|l| l["pepper_id"] == p["pepper_id"] && l["classify_seq"] == p["verdict"]["seq"])
        .unwrap_or_else(|| panic!("no log line for {p}"))
}

/// The main-set shot of `pepper_id` in `source`.
fn shot_of(source: &dyn DatasetSource, pepper_id: &Value) -> ShotLabel {
    *source
        .labels()
        .iter()
        .find(|l| Some(u64::from(l.pepper_id)) == pepper_id.as_u64() && l.repetition.is_none())
        .unwrap()
}

/// The camera-to-base pose of a shot's view 0, as its JSON has it.
fn view0_pose(dataset: &Path, shot: &ShotLabel) -> Isometry3<f32> {
    let json: Value = serde_json::from_str(
        &std::fs::read_to_string(dataset.join(shot.shot_dir()).join("view0.json")).unwrap(),
    )
    .unwrap();
    let t = f32s(&json["camera_pose"]["translation"]);
    let q = f32s(&json["camera_pose"]["rotation_xyzw"]);
    Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::new_normalize(Quaternion::new(q[3], q[0], q[1], q[2])),
    )
}

/// The agent logged what the arm sent, and its camera-frame copy is that
/// point seen from the view-0 camera `camera`.
fn check_logged(line: &Value, sent: &[f32], camera: Option<&Isometry3<f32>>) {
    let t = &line["target"];
    assert_eq!(f32s(&t["base_m"]), sent, "{line}");
    let local = f32s(&t["camera_m"]);
    if let Some(camera) = camera {
        let want = camera.inverse_transform_point(&Point3::new(sent[0], sent[1], sent[2]));
        for (a, b) in local.iter().zip(want.coords.iter()) {
            assert!((a - b).abs() < 1e-5, "camera_m {local:?} != {want}");
        }
    }
    assert!(t["cloud_offset_m"].as_f64().is_some(), "{line}");
}

/// Six red training peppers of `sim:1` (three immature, three mature),
/// written as a folder (no `target_centre_m`), and a 20-tree model on them
/// with the fixture's board.
struct Folder {
    _dir: tempfile::TempDir,
    path: PathBuf,
    model: PathBuf,
}

/// Peppers in [`folder`].
const PEPPERS: usize = 6;

fn folder() -> Folder {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sim1");
    write_sim_dataset(&path, 1, 3).unwrap();
    let model = dir.path().join("model.pcm");
    pepper_bench_tests::train_model(&path, &fixture().board, 20, &model).unwrap();
    Folder {
        _dir: dir,
        path,
        model,
    }
}

fn spec(dataset: &Path, model: &Path, arm_args: &[&str]) -> RunSpec {
    RunSpec {
        peppers: PEPPERS,
        dataset: Some(dataset.display().to_string()),
        model: Some(model.to_path_buf()),
        arm_args: arm_args.iter().map(|s| s.to_string()).collect(),
        ..RunSpec::default()
    }
}

/// On `sim:SEED` the arm knows the scene: the truth is the pepper's true
/// centre, and the error is the documented draw.
#[test]
fn the_arm_names_the_true_centre_plus_its_seeded_error() {
    let n = 3;
    let r = run_bench(&RunSpec {
        peppers: n,
        dataset: Some("sim:1".into()),
        arm_args: ["--target-sigma-m", "0.02", "--target-seed", "5"]
            .map(String::from)
            .to_vec(),
        ..RunSpec::default()
    })
    .unwrap();
    check_invariants(&r, n).unwrap();
    let sim = pepper_sim::SimDataset::paper(1);
    let detector = Detector {
        sigma_m: 0.02,
        seed: 5,
    };
    for p in &r.peppers {
        let shot = shot_of(&sim, &p["pepper_id"]);
        let t = &p["target"];
        assert_eq!(t["truth_from"], "dataset", "{p}");
        let centre = sim.scene(&shot).unwrap().pepper_pose.translation.vector;
        let truth = f64s(&t["truth_m"]);
        // The simulator's centre, to f32 (what the dataset trait gives).
        for (a, b) in truth.iter().zip(centre.iter()) {
            assert_eq!(*a as f32, *b as f32, "{p}");
        }
        let error = detector.error(&shot);
        // serde_json reads f64 to within an ulp.
        for (a, b) in f64s(&t["error_m"]).iter().zip(&error) {
            assert!((a - b).abs() < 1e-15, "{p}");
        }
        assert!(error.iter().any(|e| e.abs() > 1e-4), "{error:?}");
        let sent = f32s(&t["sent_m"]);
        for i in 0..3 {
            assert_eq!(sent[i], (truth[i] + error[i]) as f32);
        }
        let line = log_line(&r, p);
        check_logged(line, &sent, None);
        eprintln!(
            "pepper {}: error {:.1} mm, target {:.1} mm from the cloud centroid",
            p["pepper_id"],
            1e3 * error.iter().map(|e| e * e).sum::<f64>().sqrt(),
            1e3 * line["target"]["cloud_offset_m"].as_f64().unwrap()
        );
    }
}

/// A folder without truth: the arm names its aim point (exactly, with
/// sigma 0); with `target_centre_m` in the views' JSON it names that; and
/// without a target the agent logs none and answers as `pepper-agent
/// offline` does (as before targets).
#[test]
fn a_folder_gives_the_aim_point_or_its_json_truth_and_no_target_changes_nothing() {
    let f = folder();
    let source = pepper_formats::dataset::FolderDataset::open(&f.path).unwrap();
    let board = pepper_formats::board::BoardProfile::load(&fixture().board).unwrap();

    // 1. No truth in the folder: the aim point, sent as it is.
    let r = run_bench(&spec(&f.path, &f.model, &["--target-sigma-m", "0"])).unwrap();
    check_invariants(&r, PEPPERS).unwrap();
    let mut offsets = Vec::new();
    for p in &r.peppers {
        let shot = shot_of(&source, &p["pepper_id"]);
        let t = &p["target"];
        assert_eq!(t["truth_from"], "aim_point", "{p}");
        assert_eq!(f64s(&t["error_m"]), [0.0; 3]);
        let camera = view0_pose(&f.path, &shot);
        let aim = pepper_sim_cli::arm::target::aim_point(&board, &camera).unwrap();
        let sent = f32s(&t["sent_m"]);
        assert_eq!(sent, aim.map(|v| v as f32), "{p}");
        let line = log_line(&r, p);
        check_logged(line, &sent, Some(&camera));
        // The aim point is 0.25 m along the optical axis.
        let z = f32s(&line["target"]["camera_m"])[2];
        assert!((z - 0.25).abs() < 1e-5, "{line}");
        let offset = line["target"]["cloud_offset_m"].as_f64().unwrap();
        offsets.push((p["pepper_id"].as_u64().unwrap(), offset));
    }
    eprintln!("aim point to cloud centroid (pepper, m): {offsets:?}");
    // The aim point is the pepper's centre within the placement error (4 mm
    // per axis) and the segmented skin's centroid lies in front of the
    // centre, by less than a pepper radius (3-5 cm), when the segmentation
    // holds the pepper alone; it is farther when it took in a leaf of the
    // same green (pepper 15 of sim:1: 8.6 cm).
    let mut d: Vec<f64> = offsets.iter().map(|&(_, d)| d).collect();
    d.sort_by(f64::total_cmp);
    assert!(d[0] > 0.0 && d[d.len() / 2] < 0.04, "{offsets:?}");

    // 2. The views' JSON gives the true centre: that is sent.
    let sim = pepper_sim::SimDataset::paper(1);
    let mut truths = Vec::new();
    for shot in source.labels() {
        let c = sim.scene(shot).unwrap().pepper_pose.translation.vector;
        let c = [c.x as f32, c.y as f32, c.z as f32];
        let file = f.path.join(shot.shot_dir()).join("view0.json");
        let mut json: Value =
            serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
        json["target_centre_m"] = serde_json::json!(c);
        std::fs::write(&file, serde_json::to_string_pretty(&json).unwrap()).unwrap();
        truths.push((shot.pepper_id, c));
    }
    let r = run_bench(&spec(&f.path, &f.model, &["--target-sigma-m", "0"])).unwrap();
    check_invariants(&r, PEPPERS).unwrap();
    for p in &r.peppers {
        let (_, c) = truths
            .iter()
            .find(|(id, _)| Some(u64::from(*id)) == p["pepper_id"].as_u64())
            .unwrap();
        assert_eq!(p["target"]["truth_from"], "dataset", "{p}");
        assert_eq!(f32s(&p["target"]["sent_m"]), c, "{p}");
        check_logged(log_line(&r, p), c, None);
    }

    // 3. No target: tag 0, nothing logged, the verdicts of the in-process run.
    let r = run_bench(&spec(&f.path, &f.model, &["--no-target"])).unwrap();
    check_invariants(&r, PEPPERS).unwrap();
    let want = offline_verdicts_of(&fixture().board, &f.model, &f.path, PEPPERS).unwrap();
    for (p, w) in r.peppers.iter().zip(&want) {
        assert_eq!(p["target"], Value::Null, "{p}");
        assert_eq!(log_line(&r, p)["target"], Value::Null);
        let v = &p["verdict"];
        assert_eq!(
            (&p["pepper_id"], &v["mature"]),
            (&w["pepper_id"], &w["mature"])
        );
        assert_eq!(v["viewpoints"], w["viewpoints"]);
        assert_eq!(
            v["certainty"].as_f64().map(|c| c as f32),
            w["certainty"].as_f64().map(|c| c as f32)
        );
    }
    assert!(source.labels().iter().all(|l| l.split == Split::Train));
}

/// The programs of a build from before targets, from `PEPPER_OLD_BIN` (a
/// `target/release` folder holding `pepper-agent` and `pepper-sim`).
fn old_bin() -> PathBuf {
    PathBuf::from(
        std::env::var_os("PEPPER_OLD_BIN").expect(
            "PEPPER_OLD_BIN: the target/release folder of a build before protocol revision 2",
        ),
    )
}

/// New arm, old agent: a `Classify` naming a target is dropped unanswered
/// by the old agent, and the arm stops saying so; with `--no-target` they
/// work together. Old arm, new agent: as before, nothing logged as target.
#[test]
#[ignore = "needs a build from before targets: PEPPER_OLD_BIN=/work/base/target/release"]
fn the_compatibility_matrix_with_a_revision_1_build() {
    let f = fixture();
    let old = old_bin();
    let old_agent = vec![old.join("pepper-agent").display().to_string()];
    let dataset = Path::new(&f.dataset);

    let e = run_bench(&RunSpec {
        peppers: 2,
        agent_command: Some(old_agent.clone()),
        agent_knows_time_scale: false,
        ..RunSpec::default()
    })
    .unwrap_err()
    .to_string();
    eprintln!(
        "new arm, old agent: {}",
        e.lines().find(|l| l.contains("revision")).unwrap_or(&e)
    );
    assert!(e.contains("protocol revision 1"), "{e}");
    assert!(e.contains("--no-target"), "{e}");

    let want = offline_verdicts_of(&f.board, &f.model, dataset, 3).unwrap();
    let same = |r: &RunResult| {
        check_invariants(r, 3).unwrap();
        for (p, w) in r.peppers.iter().zip(&want) {
            assert_eq!(p["verdict"]["mature"], w["mature"]);
            assert_eq!(p["verdict"]["viewpoints"], w["viewpoints"]);
        }
    };
    let r = run_bench(&RunSpec {
        peppers: 3,
        agent_command: Some(old_agent),
        agent_knows_time_scale: false,
        arm_args: vec!["--no-target".into()],
        ..RunSpec::default()
    })
    .unwrap();
    same(&r);
    assert!(r.log.iter().all(|l| l.get("target").is_none()));

    let r = run_bench(&RunSpec {
        peppers: 3,
        arm_program: Some(old.join("pepper-sim")),
        ..RunSpec::default()
    })
    .unwrap();
    same(&r);
    assert!(r.log.iter().all(|l| l["target"].is_null()), "{:?}", r.log);
}
