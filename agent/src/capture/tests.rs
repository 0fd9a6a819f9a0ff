//! The folder camera: PNG views, `view<i>.bag` in their place, and the errors
//! of missing or unreadable images (each names the file).

use std::path::Path;

use nalgebra::{Isometry3, Point3};

use super::*;
use pepper_core::Variety;
use pepper_core::camera::Intrinsics;
use pepper_core::viewpoint::camera_pose;
use pepper_formats::dataset::{Split, View, write_labels, write_view};
use pepper_formats::spool::FrameRequest;

const W: u32 = 8;
const H: u32 = 6;

fn label(id: u32, repetition: Option<u8>) -> ShotLabel {
    ShotLabel {
        pepper_id: id,
        variety: Variety::Red,
        class: 2,
        mature: false,
        coloured_fraction: 0.25,
        split: if repetition.is_some() {
            Split::Repeatability
        } else {
            Split::Train
        },
        repetition,
    }
}

/// A view whose pixels depend on `salt`, so that shots can be told apart.
fn view(viewpoint: u8, salt: usize) -> View {
    let n = (W * H) as usize;
    View {
        viewpoint,
        camera: DepthCamera {
            intrinsics: Intrinsics::pinhole(W, H, 7.5, 7.25, 3.5, 2.5),
            depth_scale: 0.001,
            pose: camera_pose(Point3::new(0.6, 0.0, 0.4), 60.0, 45.0, 0.25),
        },
        width: W,
        height: H,
        rgb: (0..3 * n).map(|i| ((i * 11 + salt) % 256) as u8).collect(),
        depth: (0..n).map(|i| (i * 997 + salt) as u16).collect(),
        truth_mask: None,
        truth: None,
    }
}

/// Pepper 4 (main shot and one repetition) with view 0 as PNGs; returns the
/// main shot's folder.
fn dataset(root: &Path) -> PathBuf {
    let (main, rep) = (label(4, None), label(4, Some(0)));
    write_labels(&root.join("labels.csv"), &[rep, main]).unwrap();
    for (l, salt) in [(main, 0), (rep, 5)] {
        let dir = root.join(l.shot_dir());
        std::fs::create_dir_all(&dir).unwrap();
        write_view(&dir, &view(0, salt)).unwrap();
    }
    root.join(main.shot_dir())
}

fn request(pepper_id: u32, viewpoint: u8) -> CaptureRequest {
    CaptureRequest {
        key: FrameKey {
            request: FrameRequest::MoveTo,
            nonce: 1,
            seq: 1,
            pepper_id,
            viewpoint,
        },
        // Not the view's pose: the folder camera uses its JSON's.
        reported_pose: Isometry3::identity(),
        target: None,
    }
}

#[test]
fn folder_camera_reads_the_main_shot_with_its_json_camera() {
    let tmp = tempfile::tempdir().unwrap();
    let shot = dataset(tmp.path());
    // A junk recording beside the PNGs: the PNGs win.
    std::fs::write(shot.join("view0.bag"), b"not a recording").unwrap();
    let mut cam = FolderCamera::open(tmp.path(), W, H).unwrap();
    let want = view(0, 0);
    let f = cam.capture(&request(4, 0)).unwrap();
    assert_eq!(f.camera, want.camera);
    assert_eq!(f.rgb, &want.rgb[..]);
    assert_eq!(f.depth, &want.depth[..]);

    let e = cam.capture(&request(9, 0)).unwrap_err();
    assert!(
        matches!(e, CaptureError::UnknownPepper { pepper_id: 9, .. }),
        "{e:?}"
    );
    let mut small = FolderCamera::open(tmp.path(), W, H - 1).unwrap();
    let e = small.capture(&request(4, 0)).unwrap_err();
    assert!(
        e.to_string().ends_with(
            "frame is 8x6 (48 pixels), but the board profile has a 8x5 camera (40 pixels): give the board profile the frames were taken with"
        ),
        "{e}"
    );
    let mut named = FolderCamera::open(tmp.path(), W, H - 1)
        .unwrap()
        .board_file(Path::new("boards/small.toml"));
    let e = named.capture(&request(4, 0)).unwrap_err().to_string();
    assert!(
        e.contains("view0.json: frame is 8x6 (48 pixels), but the board profile boards/small.toml has a 8x5 camera"),
        "{e}"
    );
}

#[test]
fn folder_camera_missing_images_name_the_files() {
    let tmp = tempfile::tempdir().unwrap();
    let shot = dataset(tmp.path());
    let v = view(0, 0);
    for vp in 1..4 {
        std::fs::write(
            shot.join(format!("view{vp}.json")),
            ViewMeta::from_camera(vp, &v.camera).to_json(),
        )
        .unwrap();
    }
    // 1: the JSON only; 2: depth without colour; 3: colour without depth.
    std::fs::copy(shot.join("view0_depth.png"), shot.join("view2_depth.png")).unwrap();
    std::fs::copy(shot.join("view0_color.png"), shot.join("view3_color.png")).unwrap();
    let mut cam = FolderCamera::open(tmp.path(), W, H).unwrap();
    let name = |f: &str| shot.join(f).display().to_string();

    let e = cam.capture(&request(4, 1)).unwrap_err();
    assert!(
        matches!(
            &e,
            CaptureError::View(DatasetError::MissingImages { viewpoint: 1, .. })
        ),
        "{e:?}"
    );
    assert_eq!(
        e.to_string(),
        format!(
            "missing view 1: neither {} nor {} exists",
            name("view1_color.png"),
            name("view1.bag")
        )
    );
    // A rosbag2 recording in place of view 1's images: its format and what is read.
    std::fs::write(shot.join("view1.db3"), b"SQLite format 3\0").unwrap();
    let e = cam.capture(&request(4, 1)).unwrap_err();
    assert!(
        matches!(
            &e,
            CaptureError::View(DatasetError::UnsupportedRecording { viewpoint: 1, .. })
        ),
        "{e:?}"
    );
    assert!(
        e.to_string().contains(&format!(
            "view 1: {} is a rosbag2 recording (SQLite `.db3`)",
            name("view1.db3")
        )) && e.to_string().contains(&name("view1.bag")),
        "{e}"
    );
    let e = cam.capture(&request(4, 2)).unwrap_err();
    assert_eq!(
        e.to_string(),
        format!("missing view 2: {} does not exist", name("view2_color.png"))
    );
    let e = cam.capture(&request(4, 3)).unwrap_err();
    assert_eq!(
        e.to_string(),
        format!("missing view 3: {} does not exist", name("view3_depth.png"))
    );
    let e = cam.capture(&request(4, 5)).unwrap_err();
    assert!(e.to_string().starts_with(&name("view5.json")), "{e}");
}

/// A `view<i>.bag` in place of the PNGs is read through the SDK; this one is
/// not a recording, and a build without the feature says it needs it.
#[test]
fn folder_camera_reads_realsense_bag_views_or_says_why_not() {
    let tmp = tempfile::tempdir().unwrap();
    let shot = dataset(tmp.path());
    let json = ViewMeta::from_camera(1, &view(1, 0).camera).to_json();
    std::fs::write(shot.join("view1.json"), json).unwrap();
    std::fs::write(shot.join("view1.bag"), b"#ROSBAG V2.0\nnot really\n").unwrap();
    let mut cam = FolderCamera::open(tmp.path(), W, H).unwrap();
    let e = cam.capture(&request(4, 1)).unwrap_err();
    let bag = shot.join("view1.bag");
    let msg = e.to_string();
    assert!(msg.contains(&bag.display().to_string()), "{msg}");
    #[cfg(not(feature = "realsense"))]
    {
        assert!(
            matches!(&e, CaptureError::View(DatasetError::NeedsRealsense { path }) if *path == bag),
            "{e:?}"
        );
        assert!(
            msg.ends_with("needs a build with `--features realsense`"),
            "{msg}"
        );
    }
    #[cfg(feature = "realsense")]
    assert!(
        matches!(
            &e,
            CaptureError::View(DatasetError::Realsense {
                path,
                source: pepper_formats::realsense::RealsenseError::BadRecording { .. },
            }) if *path == bag
        ),
        "{e:?}"
    );
}
