use std::path::Path;

use super::*;
use nalgebra::Point3;
use pepper_core::Variety;
use pepper_core::camera::Intrinsics;
use pepper_core::viewpoint::camera_pose;

fn label(id: u32, repetition: Option<u8>) -> ShotLabel {
    ShotLabel {
        pepper_id: id,
        variety: Variety::Yellow,
        class: 3,
        mature: true,
        coloured_fraction: 0.625,
        split: if repetition.is_some() {
            Split::Repeatability
        } else {
            Split::Train
        },
        repetition,
    }
}

fn small_view(viewpoint: u8) -> View {
    let (w, h) = (8u32, 6u32);
    let n = (w * h) as usize;
    View {
        viewpoint,
        camera: DepthCamera {
            intrinsics: Intrinsics::pinhole(w, h, 7.7, 7.6, 3.9, 2.8),
            depth_scale: 0.001,
            pose: camera_pose(Point3::new(0.6, 0.01, 0.4), 60.0, 45.0, 0.25),
        },
        width: w,
        height: h,
        rgb: (0..n * 3).map(|i| (i * 7 % 256) as u8).collect(),
        depth: (0..n).map(|i| (i as u16) * 1000 + 3).collect(),
        truth_mask: Some((0..n).map(|i| if i % 3 == 0 { 255 } else { 0 }).collect()),
        truth: None,
    }
}

/// A dataset folder with one shot (pepper 7) and all six views.
fn make_dataset(root: &Path) -> (ShotLabel, Vec<View>) {
    let l = label(7, None);
    write_labels(&root.join("labels.csv"), &[l]).unwrap();
    let dir = root.join(l.shot_dir());
    std::fs::create_dir_all(&dir).unwrap();
    let views: Vec<View> = (0..VIEWPOINTS).map(small_view).collect();
    for v in &views {
        write_view(&dir, v).unwrap();
    }
    (l, views)
}

#[test]
fn labels_round_trip_and_shot_dirs() {
    let labels = vec![label(1, None), label(2, Some(0)), label(2, Some(2))];
    let text = format_labels(&labels);
    assert!(text.starts_with(LABELS_HEADER));
    assert_eq!(
        text.lines().nth(2).unwrap(),
        "2,yellow,3,true,0.625,repeatability,0"
    );
    assert_eq!(parse_labels(&text, Path::new("l.csv")).unwrap(), labels);
    assert_eq!(labels[0].shot_dir(), Path::new("peppers/1"));
    assert_eq!(labels[2].shot_dir(), Path::new("repeatability/2_r2"));
}

#[test]
fn folder_round_trip_is_exact() {
    let tmp = tempfile::tempdir().unwrap();
    let (l, views) = make_dataset(tmp.path());
    let ds = FolderDataset::open(tmp.path()).unwrap();
    assert_eq!(ds.labels(), &[l]);
    let loaded = ds.load_shot(&l).unwrap();
    for (a, b) in views.iter().zip(&loaded) {
        assert_eq!(a.rgb, b.rgb);
        assert_eq!(a.depth, b.depth);
        assert_eq!(a.truth_mask, b.truth_mask);
        assert_eq!(a.meta(), b.meta());
        // The pose survives the JSON to float precision.
        let d = (a.camera.pose.translation.vector - b.camera.pose.translation.vector).norm();
        assert!(d < 1e-6);
    }
    // Reading what was read gives the identical camera (idempotent).
    assert_eq!(loaded[2].meta().camera(), loaded[2].camera);
}

#[test]
fn the_target_centre_is_read_from_view0_when_present() {
    let tmp = tempfile::tempdir().unwrap();
    let (l, _) = make_dataset(tmp.path());
    let ds = FolderDataset::open(tmp.path()).unwrap();
    // Lab datasets have none.
    assert_eq!(ds.target_centre(&l).unwrap(), None);
    let file = tmp.path().join(l.shot_dir()).join("view0.json");
    let plain = std::fs::read_to_string(&file).unwrap();
    let with = |value: &str| {
        let text = plain.replacen('{', &format!("{{\n  \"target_centre_m\": {value},"), 1);
        std::fs::write(&file, text).unwrap();
    };
    with("[0.61, -0.02, 0.905]");
    assert_eq!(ds.target_centre(&l).unwrap(), Some([0.61, -0.02, 0.905]));
    // The view itself reads as before, the field ignored.
    assert_eq!(ds.load_view(&l, 0).unwrap().meta(), small_view(0).meta());
    with("null");
    assert_eq!(ds.target_centre(&l).unwrap(), None);
    for bad in ["[0.6, 0.0]", "[0.6, \"x\", 0.9]", "0.6"] {
        with(bad);
        let e = ds.target_centre(&l).unwrap_err().to_string();
        assert!(
            e.contains("view0.json") && e.contains("target_centre_m"),
            "{bad}: {e}"
        );
    }
}

fn err_of(root: &Path, l: &ShotLabel, vp: u8) -> String {
    let ds = FolderDataset::open(root).unwrap();
    ds.load_view(l, vp).unwrap_err().to_string()
}

#[test]
fn missing_view_names_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let (l, _) = make_dataset(tmp.path());
    let dir = tmp.path().join(l.shot_dir());
    std::fs::remove_file(dir.join("view3.json")).unwrap();
    let e = err_of(tmp.path(), &l, 3);
    assert!(
        e.contains("missing view 3") && e.contains("view3.json"),
        "{e}"
    );
    std::fs::remove_file(dir.join("view4_depth.png")).unwrap();
    let e = err_of(tmp.path(), &l, 4);
    assert!(e.contains("view4_depth.png"), "{e}");
    let other = label(99, None);
    let e = err_of(tmp.path(), &other, 0);
    assert!(e.contains("peppers/99/view0.json"), "{e}");
}

#[test]
fn size_mismatch_names_both_files() {
    let tmp = tempfile::tempdir().unwrap();
    let (l, _) = make_dataset(tmp.path());
    let dir = tmp.path().join(l.shot_dir());
    write_gray16(&dir.join("view1_depth.png"), 4, 6, &[1u16; 24]).unwrap();
    let e = err_of(tmp.path(), &l, 1);
    assert!(
        e.contains("view1_depth.png")
            && e.contains("4x6")
            && e.contains("view1.json")
            && e.contains("8x6"),
        "{e}"
    );
}

#[test]
fn bad_json_names_the_field() {
    let tmp = tempfile::tempdir().unwrap();
    let (l, _) = make_dataset(tmp.path());
    let json = tmp.path().join(l.shot_dir()).join("view0.json");
    let good = std::fs::read_to_string(&json).unwrap();
    let cases = [
        (
            good.replace("\"depth_scale\"", "\"depth_scal\""),
            "`depth_scale`: is missing",
        ),
        (
            good.replace("\"none\"", "\"fisheye\""),
            "`intrinsics.distortion_model`",
        ),
        (
            good.replacen("\"viewpoint\": 0", "\"viewpoint\": 2", 1),
            "`viewpoint`: is 2",
        ),
        (
            good.replace("\"width\": 8", "\"width\": -8"),
            "`intrinsics.width`",
        ),
        (good.replace("{", "["), "not valid JSON"),
    ];
    for (text, want) in cases {
        std::fs::write(&json, text).unwrap();
        let e = err_of(tmp.path(), &l, 0);
        assert!(e.contains(want) && e.contains("view0.json"), "{want}: {e}");
    }
}

#[test]
fn bad_csv_names_line_and_column() {
    let p = Path::new("labels.csv");
    let row = |r: &str| format!("{LABELS_HEADER}\n1,red,2,false,0.3,train,\n{r}\n");
    let cases = [
        ("2,green,2,false,0.3,train,", "line 3, column variety"),
        ("2,red,5,false,0.3,train,", "line 3, column class"),
        ("2,red,3,false,0.6,train,", "line 3, column mature"),
        (
            "2,red,2,false,1.3,train,",
            "line 3, column coloured_fraction",
        ),
        ("2,red,2,false,0.3,test,", "line 3, column split"),
        (
            "2,red,2,false,0.3,repeatability,",
            "line 3, column repetition",
        ),
        ("2,red,2,false,0.3,train,1", "line 3, column repetition"),
        ("x,red,2,false,0.3,train,", "line 3, column pepper_id"),
        ("1,red,2,false,0.3,train,", "line 3, column pepper_id"),
        ("2,red,2,false", "line 3, column row"),
    ];
    for (r, want) in cases {
        let e = parse_labels(&row(r), p).unwrap_err().to_string();
        assert!(e.contains(want) && e.contains("labels.csv"), "{r}: {e}");
    }
    let e = parse_labels("id,class\n", p).unwrap_err().to_string();
    assert!(e.contains("bad header"), "{e}");
}

#[test]
fn bad_png_format_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let (l, _) = make_dataset(tmp.path());
    let dir = tmp.path().join(l.shot_dir());
    // Depth written as 8-bit, colour written as grayscale.
    write_gray8(&dir.join("view2_depth.png"), 8, 6, &[0u8; 48]).unwrap();
    let e = err_of(tmp.path(), &l, 2);
    assert!(
        e.contains("view2_depth.png")
            && e.contains("expected 16-bit Grayscale")
            && e.contains("8-bit Grayscale"),
        "{e}"
    );
    write_gray16(&dir.join("view5_color.png"), 8, 6, &[0u16; 48]).unwrap();
    let e = err_of(tmp.path(), &l, 5);
    assert!(
        e.contains("expected 8-bit RGB") && e.contains("16-bit Grayscale"),
        "{e}"
    );
    std::fs::write(dir.join("view0_color.png"), b"not a png").unwrap();
    let e = err_of(tmp.path(), &l, 0);
    assert!(e.contains("view0_color.png: PNG error"), "{e}");
}

#[test]
fn bag_views_need_the_realsense_feature() {
    let tmp = tempfile::tempdir().unwrap();
    let (l, _) = make_dataset(tmp.path());
    let dir = tmp.path().join(l.shot_dir());
    std::fs::remove_file(dir.join("view1_color.png")).unwrap();
    std::fs::write(dir.join("view1.bag"), b"#ROSBAG V2.0\n").unwrap();
    let e = err_of(tmp.path(), &l, 1);
    // With the feature the recording is read, and this one is not readable.
    let why = if cfg!(feature = "realsense") {
        "not a readable RealSense recording"
    } else {
        "needs a build with `--features realsense`"
    };
    assert!(e.contains("view1.bag") && e.contains(why), "{e}");
    // Neither PNGs nor a recording: both names are in the message.
    std::fs::remove_file(dir.join("view1.bag")).unwrap();
    std::fs::remove_file(dir.join("view1_depth.png")).unwrap();
    let e = err_of(tmp.path(), &l, 1);
    assert!(
        e.contains("missing view 1") && e.contains("view1_color.png") && e.contains("view1.bag"),
        "{e}"
    );
}

/// A rosbag2 recording `view<i>.db3` (RealSense SDK 2.57 and later) in place of
/// the images is named with its format and what is read instead, not reported
/// as a missing view; a `.bag` beside it wins.
#[test]
fn rosbag2_views_are_named_with_what_is_supported() {
    let tmp = tempfile::tempdir().unwrap();
    let (l, _) = make_dataset(tmp.path());
    let dir = tmp.path().join(l.shot_dir());
    std::fs::remove_file(dir.join("view3_color.png")).unwrap();
    std::fs::remove_file(dir.join("view3_depth.png")).unwrap();
    std::fs::write(dir.join("view3.db3"), b"SQLite format 3\0").unwrap();
    let e = err_of(tmp.path(), &l, 3);
    let db3 = dir.join("view3.db3").display().to_string();
    assert!(
        e.starts_with(&format!(
            "view 3: {db3} is a rosbag2 recording (SQLite `.db3`)"
        )),
        "{e}"
    );
    assert!(
        e.contains("RealSense SDK 2.57 and later")
            && e.contains("view3_color.png + view3_depth.png")
            && e.contains(&dir.join("view3.bag").display().to_string())
            && e.contains("SDK 2.56 and earlier"),
        "{e}"
    );
    assert!(!e.contains("missing view"), "{e}");
    let files = view_files(&dir, 3);
    assert!(matches!(
        files.images(3),
        Err(DatasetError::UnsupportedRecording { viewpoint: 3, .. })
    ));
    std::fs::write(dir.join("view3.bag"), b"#ROSBAG V2.0\n").unwrap();
    assert_eq!(files.images(3).unwrap(), ViewImages::Bag);
}

/// Issue 24: a recording is told by its first bytes, not its name: a ROS1
/// bag named `view<i>.db3` is not called rosbag2, a rosbag2 file named
/// `view<i>.bag` is, and a file that is no recording says so.
#[test]
fn recordings_are_told_by_their_content() {
    let tmp = tempfile::tempdir().unwrap();
    let (l, _) = make_dataset(tmp.path());
    let dir = tmp.path().join(l.shot_dir());
    std::fs::remove_file(dir.join("view2_color.png")).unwrap();
    std::fs::remove_file(dir.join("view2_depth.png")).unwrap();
    let files = view_files(&dir, 2);
    let db3 = dir.join("view2.db3");
    let bag = dir.join("view2.bag");
    // A ROS1 bag saved as view2.db3.
    std::fs::write(&db3, b"#ROSBAG V2.0\nE\0\0\0").unwrap();
    let e = err_of(tmp.path(), &l, 2);
    assert_eq!(
        e,
        format!(
            "view 2: {} holds a ROS1 recording (it starts with `#ROSBAG V2.0`), not the rosbag2 its name says; rename it {} to read it",
            db3.display(),
            bag.display()
        )
    );
    assert!(!e.contains("SQLite"), "{e}");
    // MCAP content under the .db3 name: MCAP.
    std::fs::write(&db3, b"\x89MCAP0\r\n\x01").unwrap();
    assert!(
        err_of(tmp.path(), &l, 2).contains("is a rosbag2 recording (MCAP)"),
        "{}",
        err_of(tmp.path(), &l, 2)
    );
    std::fs::remove_file(&db3).unwrap();
    // A rosbag2 (SQLite) file saved as view2.bag: never handed to the SDK.
    std::fs::write(&bag, b"SQLite format 3\0\x10\0").unwrap();
    let e = err_of(tmp.path(), &l, 2);
    assert!(
        e.starts_with(&format!(
            "view 2: {} is a rosbag2 recording (SQLite `.db3`)",
            bag.display()
        )),
        "{e}"
    );
    assert_eq!(
        RecordingKind::of_file(&bag).unwrap().0,
        RecordingKind::Rosbag2Sqlite
    );
    // Neither: a PNG renamed.
    std::fs::write(&bag, b"\x89PNG\r\n\x1a\n").unwrap();
    let e = err_of(tmp.path(), &l, 2);
    assert!(
        e.contains(&format!("{} is not a recording", bag.display()))
            && e.contains("it starts with \"\u{fffd}PNG"),
        "{e}"
    );
    std::fs::write(&bag, b"#ROSBAG V2.0\n").unwrap();
    assert_eq!(files.images(2).unwrap(), ViewImages::Bag);
}

/// Issue 24: a view of another size than the board's camera is refused
/// naming the view, the board file and both sizes, before any decoding.
#[test]
fn views_that_do_not_fit_the_board_name_both_sizes() {
    let tmp = tempfile::tempdir().unwrap();
    let (l, views) = make_dataset(tmp.path());
    let sim =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../boards/sim.toml"))
            .unwrap();
    let board_file = tmp.path().join("small.toml");
    let small = sim
        .replace("width = 640", "width = 320")
        .replace("height = 480", "height = 240")
        .replace("ppx = 320.0", "ppx = 160.0")
        .replace("ppy = 240.0", "ppy = 120.0");
    std::fs::write(&board_file, small).unwrap();
    let board = crate::board::BoardProfile::load(&board_file).unwrap();
    assert_eq!(board.origin(), board_file);
    let ds = FolderDataset::open(tmp.path()).unwrap().for_board(&board);
    let e = ds.load_view(&l, 2).unwrap_err().to_string();
    let json = tmp.path().join(l.shot_dir()).join("view2.json");
    assert_eq!(
        e,
        format!(
            "{}: frame is 8x6 (48 pixels), but the board profile {} has a 320x240 camera (76800 pixels): give the board profile the frames were taken with",
            json.display(),
            board_file.display()
        )
    );
    // Without a board, or with one of the views' size, the views load.
    assert_eq!(
        FolderDataset::open(tmp.path())
            .unwrap()
            .load_view(&l, 2)
            .unwrap(),
        views[2]
    );
}

#[test]
fn specs_parse() {
    assert_eq!(
        DatasetSpec::parse("sim:42").unwrap(),
        DatasetSpec::Sim {
            seed: 42,
            scene: SimScene::Lab
        }
    );
    assert_eq!(
        DatasetSpec::parse("sim-greenhouse:7").unwrap(),
        DatasetSpec::Sim {
            seed: 7,
            scene: SimScene::Greenhouse
        }
    );
    for scene in SimScene::ALL {
        assert_eq!(
            DatasetSpec::parse(&scene.spec(9)).unwrap(),
            DatasetSpec::Sim { seed: 9, scene }
        );
        assert_eq!(scene.name().parse::<SimScene>(), Ok(scene));
    }
    let e = DatasetSpec::parse("sim-greenhouse:x")
        .unwrap_err()
        .to_string();
    assert!(e.contains("sim-greenhouse:SEED"), "{e}");
    // Not a simulator prefix: a folder.
    assert_eq!(
        DatasetSpec::parse("sim-greenhouse").unwrap(),
        DatasetSpec::Folder("sim-greenhouse".into())
    );
    assert_eq!(
        DatasetSpec::parse("data/red").unwrap(),
        DatasetSpec::Folder("data/red".into())
    );
    assert!(DatasetSpec::parse("sim:x").is_err());
}
