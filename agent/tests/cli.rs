//! The `cloud` and `features` subcommands on PLY files made here.

use pepper_agent::ply;
use pepper_core::voxel_grid::ColoredPoint;
use std::path::Path;
use std::process::Command;

fn agent() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pepper-agent"))
}

/// A sphere cap 4 cm in radius at 25 cm seen from the camera (z forward),
/// sampled every millimetre: red on the camera's right (x > 0), green on its
/// left, plus three far stray points.
fn pepper_cloud() -> Vec<ColoredPoint> {
    let mut pts = Vec::new();
    for i in -40..=40 {
        for j in -40..=40 {
            let (x, y) = (i as f32 * 0.001, j as f32 * 0.001);
            let r2 = 0.04f32 * 0.04 - x * x - y * y;
            if r2 < 0.0 {
                continue;
            }
            let rgb = if x > 0.0 {
                [200, 20, 20]
            } else {
                [40, 160, 40]
            };
            pts.push(ColoredPoint {
                xyz: [x, y, 0.25 - r2.sqrt()],
                rgb,
            });
        }
    }
    for xyz in [[0.3, 0.3, 0.9], [-0.3, 0.2, 0.8], [0.0, -0.4, 1.0]] {
        pts.push(ColoredPoint {
            xyz,
            rgb: [0, 0, 255],
        });
    }
    pts
}

fn run_ok(args: &[&str]) -> String {
    let out = agent().args(args).output().unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn cloud_then_features() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.ply");
    let filtered = dir.path().join("filtered.ply");
    ply::write(&input, &pepper_cloud(), true).unwrap();
    run_ok(&["cloud", "--in", s(&input), "--out", s(&filtered)]);
    let kept = ply::read(&filtered).unwrap();
    // The far blue points are gone; the cap is voxelised to 5 mm.
    assert!(kept.iter().all(|p| p.rgb[2] != 255));
    // A 4 cm hemisphere has 100 cm^2 of surface: at least 400 cells of 25 mm^2,
    // up to sqrt(3) times more where the surface cuts cells obliquely.
    assert!(kept.len() > 400 && kept.len() < 700, "{}", kept.len());

    let json: serde_json::Value =
        serde_json::from_str(&run_ok(&["features", "--in", s(&filtered), "--no-filter"])).unwrap();
    assert_eq!(json["points"], kept.len());
    // Red is (200, 20, 20) or green (40, 160, 40), and voxels on the x = 0
    // boundary mix them; the median red is one of the two pure values.
    let red_median = json["red_median"].as_f64().unwrap();
    assert!(red_median == 200.0 || red_median == 40.0, "{red_median}");
    let e: Vec<f64> = serde_json::from_value(json["box_entropies"].clone()).unwrap();
    assert_eq!(e.len(), 5);
    // Left and right boxes are one colour each: zero entropy except where
    // boundary voxels mix (none of boxes 1, 2, 4, 5 touch x = 0).
    for i in [0, 1, 3, 4] {
        assert_eq!(e[i], 0.0, "box {} {e:?}", i + 1);
    }
    // The centre-top box straddles the colour boundary: the most mixed.
    assert!(e[2] > 0.5, "{e:?}");
    assert_eq!(json["next_viewpoint"], 3);

    // Filtering inside `features` gives the same as the two-step path.
    let direct: serde_json::Value =
        serde_json::from_str(&run_ok(&["features", "--in", s(&input)])).unwrap();
    assert_eq!(direct, json);
}

#[test]
fn bad_files_name_the_file_and_fail() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.ply");
    std::fs::write(
        &bad,
        "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n",
    )
    .unwrap();
    for args in [
        vec!["features", "--in", s(&bad)],
        vec!["cloud", "--in", s(&bad), "--out", "/dev/null"],
        vec!["features", "--in", "/nonexistent/x.ply"],
    ] {
        let out = agent().args(&args).output().unwrap();
        assert!(!out.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(args[2]), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    let out = agent()
        .args(["cloud", "--in", s(&bad), "--out", "x", "--voxel", "0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn cloud_refuses_to_overwrite_its_input() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.ply");
    ply::write(&input, &pepper_cloud(), true).unwrap();
    let before = std::fs::read(&input).unwrap();
    let same = dir.path().join(".").join("in.ply");
    for out in [input.as_path(), same.as_path()] {
        let o = agent()
            .args(["cloud", "--in", s(&input), "--out", s(out)])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains("this is the input"),
            "{err}"
        );
    }
    assert_eq!(std::fs::read(&input).unwrap(), before);
}

#[test]
fn bad_numbers_are_refused_with_their_flag() {
    for args in [
        &[
            "offline",
            "--board",
            "b",
            "--model",
            "m",
            "--dataset",
            "d",
            "--peppers",
            "0",
        ][..],
        &[
            "run",
            "--board",
            "b",
            "--model",
            "m",
            "--arrival-timeout-s",
            "1e300",
        ],
        &[
            "run",
            "--board",
            "b",
            "--model",
            "m",
            "--arrival-timeout-s",
            "nan",
        ],
        &["demo", "--time-scale", "inf"],
        &["demo", "--peppers", "0"],
    ] {
        let o = agent().args(args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        let flag = args[args.len() - 2];
        assert!(!o.status.success() && err.contains(flag), "{args:?}: {err}");
    }
    // sim:SEED+1 would wrap to sim:0.
    let o = agent()
        .args(["demo", "--seed", "18446744073709551615"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("--seed"), "{err}");
}

#[test]
fn a_cause_is_printed_once() {
    let dir = tempfile::tempdir().unwrap();
    let o = agent()
        .args(["cloud", "--in", s(dir.path()), "--out", "x.ply"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert_eq!(err.matches("os error 21").count(), 1, "{err}");
    assert!(
        !err.contains('\u{1b}'),
        "no colour codes into a pipe: {err}"
    );
}
