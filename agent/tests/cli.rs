//! The `cloud` and `features` subcommands on PLY files made here.

use pepper_core::voxel_grid::ColoredPoint;
use pepper_formats::ply;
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

/// A small valid model file (three one-split trees, the sim board's move
/// times): enough for `check` to run the whole pipeline.
fn write_small_model(path: &Path) {
    use pepper_core::Variety;
    use pepper_core::model::{
        Child, DEFAULT_CONVENTIONS, N_COMPONENTS, N_FEATURES, Node, Pca, Regression, ViewpointTime,
    };
    use pepper_formats::model_file::{ModelFile, ModelParts, TrainingInfo};
    let mut weights = [[0i32; N_FEATURES]; N_COMPONENTS];
    for (i, row) in weights.iter_mut().enumerate() {
        row[i] = 1024;
    }
    let nodes: Vec<Node> = (0..3)
        .map(|i| Node {
            feature: i,
            threshold: 0,
            left: Child::leaf(false),
            right: Child::leaf(true),
        })
        .collect();
    let times = [6.5, 11.29, 8.5, 11.29, 6.5];
    let model = ModelFile::new(ModelParts {
        variety: Variety::Red,
        conventions: DEFAULT_CONVENTIONS.to_string(),
        pca: Pca::new([0; N_FEATURES], weights, [10; N_COMPONENTS]).unwrap(),
        forest: pepper_formats::forest_table::ForestTable::from_nodes(&nodes, &[0, 1, 2]).unwrap(),
        regression: Regression {
            intercept: 0.47,
            slope: 0.46,
        },
        viewpoints: std::array::from_fn(|i| ViewpointTime {
            id: i as u8 + 1,
            t_av: times[i],
        }),
        training: TrainingInfo {
            seed: 1,
            m_try: 1,
            n_peppers: 12,
            n_rows: 12,
            explained_variance: [0.2; N_COMPONENTS],
        },
        policy: None,
    })
    .unwrap();
    model.write(path).unwrap();
}

fn sim_board() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../boards/sim.toml")
}

/// Runs `pepper-agent check ARGS`: exit success and stdout.
fn check(args: &[&str]) -> (bool, String, String) {
    let out = agent().arg("check").args(args).output().unwrap();
    let stdout = String::from_utf8(out.stdout).unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!stderr.contains("panicked"), "{stderr}");
    (out.status.success(), stdout, stderr)
}

/// The line of check `name` with `status`, or a failure showing all lines.
fn line<'a>(out: &'a str, status: &str, name: &str) -> &'a str {
    let prefix = format!("{status} {name:<8} ");
    out.lines()
        .find(|l| l.starts_with(&prefix))
        .unwrap_or_else(|| panic!("no `{prefix}` line in:\n{out}"))
}

#[test]
fn check_runs_a_synthetic_frame_and_fails_without_the_controller() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("small.pcm");
    write_small_model(&model);
    let board = sim_board();
    let port = dir.path().join("no-such-tty");
    let spool = dir.path().join("spool");
    let (ok, out, err) = check(&[
        "--board",
        s(&board),
        "--model",
        s(&model),
        "--synthetic",
        "--port",
        s(&port),
        "--spool",
        s(&spool),
    ]);
    assert!(!ok, "{out}");
    assert!(err.contains("1 of the checks failed"), "{err}");
    assert!(line(&out, "PASS", "board").contains("board `sim`, sim camera 640x480 at 30 fps"));
    assert!(line(&out, "PASS", "board").contains("of the 33.3 ms frame budget]"));
    assert!(line(&out, "WARN", "moves").contains("viewpoints 1, 2, 3, 4, 5:"));
    let m = line(&out, "PASS", "model");
    assert!(
        m.contains("format v3, red, 3 trees (3 nodes), trained on 12 peppers"),
        "{m}"
    );
    line(&out, "PASS", "camera");
    assert!(line(&out, "PASS", "frame").contains("a red pepper 215 mm away"));
    let p = line(&out, "PASS", "pipeline");
    // Three trees: the certainty is 2/3 or 1.
    assert!(
        p.contains("(certainty 0.667)") || p.contains("(certainty 1.000)"),
        "{p}"
    );
    let l = line(&out, "FAIL", "link");
    assert!(l.contains(s(&port)), "{l}");
    assert!(out.contains("check: 5 passed, 1 failed, "), "{out}");
}

#[test]
fn check_fails_on_a_bad_model_or_a_missing_camera() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.pcm");
    std::fs::write(&bad, b"not a model file at all").unwrap();
    let board = sim_board();
    let (ok, out, _) = check(&["--board", s(&board), "--model", s(&bad), "--synthetic"]);
    assert!(!ok);
    assert!(line(&out, "FAIL", "model").contains(s(&bad)), "{out}");
    line(&out, "SKIP", "pipeline");
    // The link needs only the board: its port is still tried.
    assert!(line(&out, "FAIL", "link").contains("/dev/ttyUSB0"), "{out}");

    // The sim camera without a spool directory, and without --synthetic.
    let model = dir.path().join("small.pcm");
    write_small_model(&model);
    let (ok, out, _) = check(&["--board", s(&board), "--model", s(&model)]);
    assert!(!ok);
    assert!(
        line(&out, "FAIL", "camera").contains("camera.spool"),
        "{out}"
    );
    line(&out, "SKIP", "pipeline");

    // A sim camera with a spool nobody writes: no frame without --synthetic.
    let spool = dir.path().join("spool");
    std::fs::create_dir(&spool).unwrap();
    let (ok, out, _) = check(&[
        "--board",
        s(&board),
        "--model",
        s(&model),
        "--spool",
        s(&spool),
        "--port",
        "/nonexistent/tty",
    ]);
    assert!(!ok);
    assert!(
        line(&out, "FAIL", "camera").contains("use --synthetic"),
        "{out}"
    );

    // The D435 board: this build has no realsense feature, or no camera is
    // plugged in. The synthetic frame needs no camera: the pipeline runs
    // (issue 24), the camera has its own line.
    let d435 = Path::new(env!("CARGO_MANIFEST_DIR")).join("../boards/sawyer-d435.toml");
    let (ok, out, _) = check(&["--board", s(&d435), "--model", s(&model), "--synthetic"]);
    assert!(!ok);
    line(&out, "FAIL", "camera");
    line(&out, "WARN", "moves");
    line(&out, "PASS", "frame");
    line(&out, "PASS", "pipeline");
    assert!(!out.contains("SKIP pipeline"), "{out}");
    // So does a sim camera without its spool directory.
    let (ok, out, _) = check(&["--board", s(&board), "--model", s(&model), "--synthetic"]);
    assert!(!ok);
    assert!(
        line(&out, "FAIL", "camera").contains("camera.spool"),
        "{out}"
    );
    line(&out, "PASS", "pipeline");

    // A bad --link-wait-s is refused before anything runs.
    let (ok, out, err) = check(&[
        "--board",
        s(&board),
        "--model",
        s(&model),
        "--link-wait-s",
        "0",
    ]);
    assert!(!ok && out.is_empty());
    assert!(err.contains("--link-wait-s 0: must be 0.1..=60 s"), "{err}");
}

#[test]
fn run_notifies_systemd_ready_watchdog_and_stopping() {
    use std::os::unix::net::UnixDatagram;
    use std::time::{Duration, Instant};
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("small.pcm");
    write_small_model(&model);
    let sock = dir.path().join("notify");
    let rx = UnixDatagram::bind(&sock).unwrap();
    rx.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    let board = sim_board();
    // No controller: the agent is ready, then waits for the port.
    let mut child = agent()
        .arg("run")
        .arg("--board")
        .arg(&board)
        .arg("--model")
        .arg(&model)
        .arg("--log")
        .arg(dir.path().join("decisions.jsonl"))
        .arg("--port")
        .arg(dir.path().join("no-such-tty"))
        .arg("--spool")
        .arg(dir.path().join("spool"))
        .env("NOTIFY_SOCKET", &sock)
        .env("WATCHDOG_USEC", "200000")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut buf = [0u8; 64];
    let mut next = || {
        let n = rx.recv(&mut buf).expect("a notification within 60 s");
        String::from_utf8_lossy(&buf[..n]).into_owned()
    };
    assert_eq!(next(), "READY=1");
    let t = Instant::now();
    assert_eq!(next(), "WATCHDOG=1");
    assert_eq!(next(), "WATCHDOG=1");
    // Pings every 100 ms (half of WATCHDOG_USEC): two take 100..1000 ms.
    assert!(t.elapsed() < Duration::from_secs(1), "{:?}", t.elapsed());
    let status = std::process::Command::new("kill")
        .arg("-TERM")
        .arg(child.id().to_string())
        .status()
        .unwrap();
    assert!(status.success());
    let mut last = next();
    while last == "WATCHDOG=1" {
        last = next();
    }
    assert_eq!(last, "STOPPING=1");
    let status = child.wait().unwrap();
    assert!(status.success(), "{status}");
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

/// Issue 24 §3: `cloud --out`, `run --log` and `bench --json` refuse a path
/// holding a file of another kind (a model, a PNG, a PLY), naming it and
/// leaving it as it was, unless `--force`; a previous output of the same
/// kind is replaced.
#[test]
fn outputs_over_files_of_another_kind_are_refused_unless_forced() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let input = d.join("in.ply");
    ply::write(&input, &pepper_cloud(), true).unwrap();
    let model = d.join("m.pcm");
    write_small_model(&model);
    let model_bytes = std::fs::read(&model).unwrap();
    let png = d.join("photo.png");
    std::fs::write(&png, b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR").unwrap();
    let fail = |args: &[&str]| {
        let o = agent().args(args).output().unwrap();
        assert!(!o.status.success(), "{args:?} succeeded");
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    for (over, what) in [
        (&model, "a model file (.pcm, magic `PEPM`)"),
        (&png, "a PNG image"),
    ] {
        let err = fail(&["cloud", "--in", s(&input), "--out", s(over)]);
        assert!(
            err.contains(&format!(
                "{}: holds {what}, but this command writes a PLY point cloud there; give another output path, or --force to replace it",
                over.display()
            )),
            "{err}"
        );
    }
    assert_eq!(std::fs::read(&model).unwrap(), model_bytes);
    // Its own previous output is replaced; --force replaces the PNG.
    let out = d.join("out.ply");
    run_ok(&["cloud", "--in", s(&input), "--out", s(&out)]);
    run_ok(&["cloud", "--in", s(&input), "--out", s(&out)]);
    run_ok(&["cloud", "--in", s(&input), "--out", s(&png), "--force"]);
    assert_eq!(std::fs::read(&png).unwrap(), std::fs::read(&out).unwrap());

    // The decision log is appended to: a model there is refused before the
    // board is even read.
    let board = sim_board();
    let err = fail(&[
        "run",
        "--board",
        s(&board),
        "--model",
        s(&model),
        "--log",
        s(&out),
    ]);
    assert!(
        err.contains("holds a PLY point cloud, but this command writes a decision log"),
        "{err}"
    );
    // So does the demo's, before it trains or starts the arm.
    let err = fail(&["demo", "--log", s(&model)]);
    assert!(
        err.contains(
            "holds a model file (.pcm, magic `PEPM`), but this command writes a decision log"
        ),
        "{err}"
    );
    // bench --json over a PLY, before any frame is processed.
    let err = fail(&[
        "bench",
        "--board",
        s(&board),
        "--model",
        s(&model),
        "--dataset",
        "sim:1",
        "--json",
        s(&out),
    ]);
    assert!(
        err.contains("holds a PLY point cloud, but this command writes a JSON document"),
        "{err}"
    );
    assert_eq!(std::fs::read(&model).unwrap(), model_bytes);
}
