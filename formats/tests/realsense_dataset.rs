//! Dataset folders whose views are RealSense recordings (`view<i>.bag`) read the
//! same as the PNG folders they were recorded from: identical images, camera and
//! features. A small synthetic scene (an ellipsoid pepper with a leaf, seen from
//! the paper's six viewpoints) is written as a PNG dataset here, recorded with
//! `scripts/make-recording.sh` (pyrealsense2 software_device + recorder), and
//! played back through the `realsense` backend by `FolderDataset`.
//! Needs the SDK: run through `scripts/test-realsense.sh`.
#![cfg(feature = "realsense")]

use nalgebra::{Point3, Vector3};
use pepper_core::Variety;
use pepper_core::camera::{DepthCamera, Intrinsics};
use pepper_core::features::Features;
use pepper_core::segment::SegmentParams;
use pepper_core::viewpoint::{PAPER_VIEWPOINTS, camera_pose};
use pepper_formats::buffers::PerceptionBuffers;
use pepper_formats::dataset::{
    DatasetError, DatasetSource, FolderDataset, ShotLabel, Split, View, write_labels, write_view,
};
use pepper_formats::realsense::RealsenseError;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

/// Centre of the pepper in the robot base frame (metres).
const PEPPER: [f32; 3] = [0.6, 0.0, 0.4];
/// Camera distance from the pepper's centre (metres), as in the lab.
const DISTANCE: f32 = 0.25;

/// A pepper to draw: its shot label and its two surface colours.
struct Pepper {
    label: ShotLabel,
    /// Colour of the matured part of the wall.
    ripe: [f32; 3],
    /// Colour of the immature part.
    green: [f32; 3],
    /// The wall is ripe where `(p - centre) . ripe_dir > ripe_from` (metres).
    ripe_dir: Vector3<f32>,
    ripe_from: f32,
}

fn peppers() -> Vec<Pepper> {
    let label = |pepper_id, variety, class: u8, coloured_fraction| ShotLabel {
        pepper_id,
        variety,
        class,
        mature: class >= 3,
        coloured_fraction,
        split: Split::Train,
        repetition: None,
    };
    vec![
        Pepper {
            label: label(1, Variety::Red, 4, 0.8),
            ripe: [190.0, 25.0, 20.0],
            green: [50.0, 115.0, 30.0],
            // Green towards +y (seen by the -60 degree viewpoints) and below.
            ripe_dir: Vector3::new(0.0, -0.6, 0.8),
            ripe_from: -0.02,
        },
        Pepper {
            label: label(2, Variety::Yellow, 2, 0.3),
            ripe: [215.0, 175.0, 25.0],
            green: [60.0, 120.0, 35.0],
            // Yellow at the top and towards -y (the +60 degree viewpoints).
            ripe_dir: Vector3::new(0.0, -0.5, 0.85),
            ripe_from: 0.01,
        },
    ]
}

/// A deterministic value in `-1..1` for integer coordinates (splitmix64).
fn noise(a: u64, b: u64, c: u64) -> f32 {
    let mut z = a
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(b.wrapping_mul(0xBF58_476D_1CE4_E5B9))
        .wrapping_add(c.wrapping_mul(0x94D0_49BB_1331_11EB));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 40) as f32 / (1u64 << 23) as f32 - 1.0
}

/// Ray parameter of the nearest hit of `o + s d` on the ellipsoid with centre
/// `c` and semi-axes `axes`, and the outward normal there.
fn hit_ellipsoid(
    o: &Point3<f32>,
    d: &Vector3<f32>,
    c: &Point3<f32>,
    axes: &Vector3<f32>,
) -> Option<(f32, Vector3<f32>)> {
    let oc = (o - c).component_div(axes);
    let dd = d.component_div(axes);
    let (qa, qb, qc) = (dd.dot(&dd), 2.0 * oc.dot(&dd), oc.dot(&oc) - 1.0);
    let disc = qb * qb - 4.0 * qa * qc;
    if disc < 0.0 {
        return None;
    }
    let s = (-qb - disc.sqrt()) / (2.0 * qa);
    if s <= 0.0 {
        return None;
    }
    let p = o + d * s;
    let n = (p - c).component_div(&axes.component_mul(axes)).normalize();
    Some((s, n))
}

/// Renders viewpoint `vp` of `pepper` at `w x h`: colour, depth in mm along the
/// optical axis, and the truth mask of visible pepper wall.
fn render(pepper: &Pepper, vp: u8, w: u32, h: u32) -> View {
    let (_, az, tilt) = PAPER_VIEWPOINTS[vp as usize];
    let centre = Point3::from(PEPPER);
    let pose = camera_pose(centre, az, tilt, DISTANCE);
    let f = 615.0 * w as f32 / 640.0;
    let k = Intrinsics::pinhole(w, h, f, f, (w as f32 - 1.0) / 2.0, (h as f32 - 1.0) / 2.0);
    let axes = Vector3::new(0.035, 0.035, 0.045);
    // A leaf in front of the pepper's lower left as viewpoint 0 sees it.
    let leaf_c = centre + Vector3::new(-0.045, 0.022, -0.022);
    let leaf_n = Vector3::new(-1.0, 0.2, 0.3).normalize();
    let leaf_u = leaf_n.cross(&Vector3::z()).normalize();
    let leaf_v = leaf_n.cross(&leaf_u);
    let n = (w * h) as usize;
    let (mut rgb, mut depth, mut mask) = (vec![0u8; 3 * n], vec![0u16; n], vec![0u8; n]);
    let origin = Point3::from(pose.translation.vector);
    let id = u64::from(pepper.label.pepper_id) * 8 + u64::from(vp);
    for v in 0..h {
        for u in 0..w {
            let i = (v * w + u) as usize;
            // Camera-frame direction with z = 1, so the ray parameter is z.
            let dc = Vector3::new((u as f32 - k.ppx) / k.fx, (v as f32 - k.ppy) / k.fy, 1.0);
            let d = pose.rotation * dc;
            let mut best: Option<(f32, [f32; 3], bool)> = None;
            if let Some((s, normal)) = hit_ellipsoid(&origin, &d, &centre, &axes) {
                let p = origin + d * s;
                let ripe = (p - centre).dot(&pepper.ripe_dir) > pepper.ripe_from;
                let base = if ripe { pepper.ripe } else { pepper.green };
                let shade = 0.35 + 0.65 * (-normal.dot(&d.normalize())).max(0.0);
                best = Some((s, base.map(|c| c * shade), true));
            }
            let denom = leaf_n.dot(&d);
            if denom.abs() > 1e-6 {
                let s = leaf_n.dot(&(leaf_c - origin)) / denom;
                let r = origin + d * s - leaf_c;
                let (a, b) = (r.dot(&leaf_u) / 0.03, r.dot(&leaf_v) / 0.013);
                if s > 0.0 && a * a + b * b <= 1.0 && best.is_none_or(|(bs, _, _)| s < bs) {
                    best = Some((s, [45.0, 125.0, 40.0].map(|c| c * (0.85 + 0.15 * a)), false));
                }
            }
            let (col, z) = match best {
                Some((s, col, is_pepper)) => {
                    mask[i] = if is_pepper { 255 } else { 0 };
                    let mm = s * 1000.0 + noise(id, u64::from(u), u64::from(v) + 7919);
                    (col, mm.round().clamp(0.0, 65535.0) as u16)
                }
                // Grey background without depth (out of range).
                None => ([125.0, 122.0, 118.0], 0),
            };
            for (c, (out, value)) in rgb[3 * i..3 * i + 3].iter_mut().zip(col).enumerate() {
                let jitter = 4.0 * noise(id, u64::from(u) * 3 + c as u64, u64::from(v));
                *out = (value + jitter).round().clamp(0.0, 255.0) as u8;
            }
            depth[i] = z;
        }
    }
    View {
        viewpoint: vp,
        camera: DepthCamera {
            intrinsics: k,
            depth_scale: 0.001,
            pose,
        },
        width: w,
        height: h,
        rgb,
        depth,
        truth_mask: Some(mask),
    }
}

/// Starts scripts/make-recording.sh on `views` of shot folder `shot`, writing
/// the recordings into `out`.
fn start_recording(shot: &Path, out: &Path, views: &[u8], extra: &[&str]) -> Child {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/make-recording.sh");
    let mut cmd = Command::new("bash");
    cmd.arg(&script)
        .arg(shot)
        .arg("--out")
        .arg(out)
        .arg("--views");
    cmd.args(views.iter().map(|v| v.to_string()));
    // Two pairs: playback never delivers the first depth frame of a recording.
    cmd.args(["--frames", "2"]).args(extra);
    cmd.stdout(Stdio::piped()).stderr(Stdio::piped());
    cmd.spawn().unwrap()
}

/// Waits for a recording started by [`start_recording`]; panics with its
/// output if it failed.
fn finish_recording(child: Child) {
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "make-recording.sh failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Copies `view<i><suffix>` of the given views from shot folder `from` to `to`.
fn copy_files(from: &Path, to: &Path, views: &[u8], suffix: &str) {
    for v in views {
        let name = format!("view{v}{suffix}");
        std::fs::copy(from.join(&name), to.join(&name)).unwrap();
    }
}

/// A PNG dataset of `peppers` and a second folder with their views as
/// recordings plus the JSONs (and the masks of the first pepper only).
fn make_datasets(root: &Path, peppers: &[Pepper], w: u32, h: u32) -> (PathBuf, PathBuf) {
    let (png, bag) = (root.join("png"), root.join("bag"));
    let labels: Vec<ShotLabel> = peppers.iter().map(|p| p.label).collect();
    let all: Vec<u8> = (0..6).collect();
    for dataset in [&png, &bag] {
        std::fs::create_dir_all(dataset).unwrap();
        write_labels(&dataset.join("labels.csv"), &labels).unwrap();
    }
    // One recording process per pepper, in parallel: they mostly wait on the
    // frame pacing.
    let mut children = Vec::new();
    for p in peppers {
        let (from, to) = (png.join(p.label.shot_dir()), bag.join(p.label.shot_dir()));
        std::fs::create_dir_all(&from).unwrap();
        std::fs::create_dir_all(&to).unwrap();
        for vp in 0..6 {
            write_view(&from, &render(p, vp, w, h)).unwrap();
        }
        children.push(start_recording(&from, &to, &all, &[]));
        copy_files(&from, &to, &all, ".json");
    }
    children.into_iter().for_each(finish_recording);
    // The masks of the first pepper only, to check both cases.
    let shot = peppers[0].label.shot_dir();
    copy_files(&png.join(&shot), &bag.join(&shot), &all, "_mask.png");
    (png, bag)
}

/// Features of view 0 alone, of 0 with each other view, and of all six, as the
/// trainer extracts them; and each view's segmentation mask.
fn features_of(views: &[View]) -> (Vec<Features>, Vec<Vec<u8>>) {
    let (w, h) = (views[0].width, views[0].height);
    let mut buffers = PerceptionBuffers::new(w, h).unwrap();
    let mut p = buffers.perception();
    let params = SegmentParams::DEFAULT;
    let mut masks = Vec::new();
    for v in views {
        p.clear();
        p.add_view(&v.rgbd(), &params).unwrap();
        masks.push(p.last_mask()[..v.depth.len()].to_vec());
    }
    let mut sets: Vec<Vec<usize>> = vec![vec![0]];
    sets.extend((1..6).map(|i| vec![0, i]));
    sets.push((0..6).collect());
    let features = sets
        .iter()
        .map(|set| {
            p.clear();
            for &i in set {
                let v = &views[i];
                p.add_masked_view(&v.rgbd(), &masks[i]).unwrap();
            }
            p.describe().unwrap().features
        })
        .collect();
    (features, masks)
}

#[test]
fn realsense_recordings_read_like_the_png_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let peppers = peppers();
    let (png, bag) = make_datasets(tmp.path(), &peppers, 160, 120);
    let png = FolderDataset::open(&png).unwrap();
    let bag = FolderDataset::open(&bag).unwrap();
    assert_eq!(png.labels(), bag.labels());
    // The shots in parallel (opening a recording mostly waits on the SDK).
    std::thread::scope(|scope| {
        let checks: Vec<_> = png
            .labels()
            .iter()
            .enumerate()
            .map(|(n, shot)| {
                let (png, bag) = (&png, &bag);
                std::thread::Builder::new()
                    // The cloud pipeline needs a large stack in debug builds.
                    .stack_size(64 << 20)
                    .spawn_scoped(scope, move || check_shot(png, bag, shot, n))
                    .unwrap()
            })
            .collect();
        for c in checks {
            c.join()
                .expect("a shot check failed (its message is above)");
        }
    });
}

/// Shot `shot` (number `n`) of the PNG and the recorded folder: identical
/// views, and identical features for view 0, 0 + i and all six.
fn check_shot(png: &FolderDataset, bag: &FolderDataset, shot: &ShotLabel, n: usize) {
    let a = png.load_shot(shot).unwrap();
    let b = bag.load_shot(shot).unwrap();
    for (x, y) in a.iter().zip(&b) {
        let what = format!("pepper {} view {}", shot.pepper_id, x.viewpoint);
        assert_eq!((y.viewpoint, y.width, y.height), (x.viewpoint, 160, 120));
        assert!(x.rgb == y.rgb, "{what}: colour differs");
        let diff = x.depth.iter().zip(&y.depth).filter(|(p, q)| p != q).count();
        assert_eq!(diff, 0, "{what}: depth differs at {diff} pixels");
        assert_eq!(y.camera.intrinsics, x.camera.intrinsics, "{what}");
        assert_eq!(y.camera.depth_scale, 0.001f32, "{what}");
        assert_eq!(y.camera.pose, x.camera.pose, "{what}");
        // Masks were copied for the first pepper only.
        assert_eq!(y.truth_mask.is_some(), n == 0, "{what}");
        if n == 0 {
            assert_eq!(y, x, "{what}");
        }
    }
    let truth: Vec<Vec<u8>> = a.iter().map(|v| v.truth_mask.clone().unwrap()).collect();
    let ((fa, masks), (fb, _)) = (features_of(&a), features_of(&b));
    // The scene is a real test of perception: every view segments the
    // pepper (IoU with the truth mask), and further views change the features.
    for (vp, (m, t)) in masks.iter().zip(&truth).enumerate() {
        let both = m
            .iter()
            .zip(t)
            .filter(|(m, t)| **m != 0 && **t != 0)
            .count();
        let either = m
            .iter()
            .zip(t)
            .filter(|(m, t)| **m != 0 || **t != 0)
            .count();
        let iou = both as f64 / either.max(1) as f64;
        eprintln!(
            "pepper {} view {vp}: IoU {iou:.3} of {either} pixels",
            shot.pepper_id
        );
        assert!(iou > 0.8, "pepper {} view {vp}: IoU {iou}", shot.pepper_id);
    }
    assert!(fa.iter().flatten().all(|x| x.is_finite()), "{fa:?}");
    assert_ne!(fa[0], fa[6], "all views must describe more than view 0");
    for (i, (x, y)) in fa.iter().zip(&fb).enumerate() {
        assert_eq!(x, y, "pepper {} feature set {i}", shot.pepper_id);
    }
}

#[test]
fn realsense_dataset_errors_name_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let p = &peppers()[0];
    let (png_root, bag_root) = (tmp.path().join("png"), tmp.path().join("bag"));
    let (from, to) = (
        png_root.join(p.label.shot_dir()),
        bag_root.join(p.label.shot_dir()),
    );
    std::fs::create_dir_all(&from).unwrap();
    std::fs::create_dir_all(&to).unwrap();
    write_labels(&bag_root.join("labels.csv"), &[p.label]).unwrap();
    for vp in 0..6 {
        write_view(&from, &render(p, vp, 32, 24)).unwrap();
    }
    let good = start_recording(&from, &to, &[0], &[]);
    let depth_only = start_recording(&from, &to, &[2], &["--depth-only"]);
    finish_recording(good);
    finish_recording(depth_only);
    copy_files(&from, &to, &[0, 1, 2, 3, 4, 5], ".json");
    let good = std::fs::read(to.join("view0.bag")).unwrap();
    // 1: truncated; 4: the recording of another size than its JSON; 5: not a bag.
    std::fs::write(to.join("view1.bag"), &good[..good.len() / 2]).unwrap();
    std::fs::copy(to.join("view0.bag"), to.join("view4.bag")).unwrap();
    let json4 = std::fs::read_to_string(to.join("view4.json")).unwrap();
    let json4 = json4.replace("\"width\": 32", "\"width\": 48");
    std::fs::write(to.join("view4.json"), json4).unwrap();
    std::fs::write(to.join("view5.bag"), b"#ROSBAG V2.0\nnot really\n").unwrap();

    let ds = FolderDataset::open(&bag_root).unwrap();
    let err = |vp: u8| ds.load_view(&p.label, vp).unwrap_err();
    let name = |vp: u8| to.join(format!("view{vp}.bag")).display().to_string();

    let v0 = ds.load_view(&p.label, 0).unwrap();
    assert_eq!((v0.width, v0.height, v0.truth_mask), (32, 24, None));

    let e = err(1);
    eprintln!("truncated: {e}");
    assert!(
        matches!(
            &e,
            DatasetError::Realsense { path, source: RealsenseError::BadRecording { .. } }
                if path.ends_with("view1.bag")
        ),
        "{e:?}"
    );
    assert!(e.to_string().contains(&name(1)), "{e}");

    let e = err(2);
    eprintln!("depth only: {e}");
    assert!(
        matches!(
            &e,
            DatasetError::Realsense {
                source: RealsenseError::MissingStream { .. },
                ..
            }
        ),
        "{e:?}"
    );
    let msg = e.to_string();
    assert!(
        msg.contains(&name(2)) && msg.contains("colour rgb8"),
        "{msg}"
    );
    assert!(msg.contains("depth z16 32x24@30"), "{msg}");

    let e = err(3);
    eprintln!("missing: {e}");
    assert!(
        matches!(&e, DatasetError::MissingImages { viewpoint: 3, .. }),
        "{e:?}"
    );
    let msg = e.to_string();
    assert!(
        msg.contains(&name(3)) && msg.contains("view3_color.png"),
        "{msg}"
    );

    let e = err(4);
    eprintln!("size: {e}");
    assert!(matches!(&e, DatasetError::SizeMismatch { .. }), "{e:?}");
    let msg = e.to_string();
    assert!(
        msg.contains(&name(4)) && msg.contains("32x24") && msg.contains("says 48x24"),
        "{msg}"
    );

    let e = err(5);
    eprintln!("junk: {e}");
    assert!(
        matches!(
            &e,
            DatasetError::Realsense {
                source: RealsenseError::BadRecording { .. },
                ..
            }
        ),
        "{e:?}"
    );
    assert!(e.to_string().contains(&name(5)), "{e}");
}
