//! `pepper-sim` refuses bad numbers with the flag or key named.

use std::process::{Command, Output};

fn sim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pepper-sim"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn bad_flags_and_params_are_refused() {
    let o = sim(&["iou", "--per-class", "0"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("--per-class"), "{err}");
    let o = sim(&[
        "arm",
        "--port",
        "p",
        "--dataset",
        "sim:1",
        "--spool",
        "s",
        "--time-scale",
        "1e300",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("--time-scale"), "{err}");
    let arm = ["arm", "--port", "p", "--dataset", "sim:1", "--spool", "s"];
    for sigma in ["0.11", "-0.01", "nan", "2cm"] {
        let flag = format!("--target-sigma-m={sigma}");
        let o = sim(&[&arm[..], &[flag.as_str()]].concat());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains("--target-sigma-m"),
            "{sigma}: {err}"
        );
    }
    let o = sim(&[&arm[..], &["--no-target", "--target-sigma-m", "0.01"]].concat());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("--no-target") && err.contains("--target-sigma-m"),
        "{err}"
    );
    let d = tempfile::tempdir().unwrap();
    let params = d.path().join("p.toml");
    std::fs::write(&params, "[physical]\ndepth_sigma_at_25cm_m = nan\n").unwrap();
    let o = sim(&[
        "preview",
        "--params",
        params.to_str().unwrap(),
        "--out",
        d.path().join("x.png").to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("p.toml") && err.contains("depth_sigma_at_25cm_m"),
        "{err}"
    );
    assert!(!d.path().join("x.png").exists());
    // The greenhouse's keys are named with their table, its scene by name.
    std::fs::write(&params, "[greenhouse]\nocclusion_max = 0.99\n").unwrap();
    let o = sim(&[
        "preview",
        "--params",
        params.to_str().unwrap(),
        "--out",
        d.path().join("x.png").to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("greenhouse.occlusion_max") && err.contains("0.95"),
        "{err}"
    );
    let o = sim(&["dataset", "--out", "x", "--scene", "forest"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("--scene") && err.contains("greenhouse"),
        "{err}"
    );
    let o = sim(&[
        "arm",
        "--port",
        "p",
        "--dataset",
        "sim-greenhouse:two",
        "--spool",
        "s",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("sim-greenhouse:SEED"),
        "{err}"
    );
    assert!(!d.path().join("x.png").exists());
    // A profile the agent refuses is refused here too.
    let board = d.path().join("b.toml");
    let text = include_str!("../../../sim.toml").replace("height = 480", "height = 2");
    std::fs::write(&board, text).unwrap();
    let o = sim(&[
        "preview",
        "--board",
        board.to_str().unwrap(),
        "--out",
        d.path().join("x.png").to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("camera.height"),
        "{err}"
    );
    // An output over an input is refused.
    std::fs::write(&board, include_str!("../../../sim.toml")).unwrap();
    let o = sim(&[
        "preview",
        "--board",
        board.to_str().unwrap(),
        "--out",
        board.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("this is the input"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(&board).unwrap(),
        include_str!("../../../sim.toml")
    );
}
