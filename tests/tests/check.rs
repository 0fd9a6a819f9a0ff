//! `pepper-agent check` against the emulated arm on a pty: every check
//! passes on the simulated board with a trained model and a synthetic frame,
//! the move times warn (the sim board's are chosen, not measured), and the
//! arm is never asked to move.

use std::process::Command;
use std::time::{Duration, Instant};

use pepper_bench_tests::{ArmProcess, RunSpec, binaries, fixture};

#[test]
fn check_passes_on_the_sim_board_against_the_emulated_arm() {
    let f = fixture();
    let dir = tempfile::tempdir().unwrap();
    let spec = RunSpec {
        peppers: 1,
        ..RunSpec::default()
    };
    let mut arm = ArmProcess::start(&spec, dir.path(), &f.dataset, &f.board).unwrap();
    let start = Instant::now();
    while !arm.tty.exists() {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "the arm published no pty"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = Command::new(&binaries().agent)
        .arg("check")
        .arg("--board")
        .arg(&f.board)
        .arg("--model")
        .arg(&f.model)
        .arg("--synthetic")
        .arg("--port")
        .arg(&arm.tty)
        .arg("--spool")
        .arg(&arm.spool)
        .arg("--link-wait-s")
        .arg("5")
        .output()
        .unwrap();
    let _ = arm.child.kill();
    let _ = arm.child.wait();
    let stdout = String::from_utf8(out.stdout).unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    eprintln!("{stdout}");
    assert!(out.status.success(), "{stdout}\n{stderr}");
    let line = |status: &str, name: &str| {
        let prefix = format!("{status} {name:<8} ");
        stdout
            .lines()
            .find(|l| l.starts_with(&prefix))
            .unwrap_or_else(|| panic!("no `{prefix}` line in:\n{stdout}"))
            .to_string()
    };
    line("PASS", "board");
    assert!(line("WARN", "moves").contains("viewpoints 1, 2, 3, 4, 5:"));
    assert!(line("PASS", "model").contains("red, 50 trees"));
    line("PASS", "camera");
    line("PASS", "frame");
    let p = line("PASS", "pipeline");
    assert!(
        p.contains("pepper pixels") && p.contains("frame budget]"),
        "{p}"
    );
    let l = line("PASS", "link");
    assert!(l.contains("controller heartbeat (boot nonce "), "{l}");
    assert!(stdout.contains("check: 6 passed, 0 failed, "), "{stdout}");
    // Nothing was asked of the arm: no frame was spooled (the arm's own
    // ownership marker, a dot file, is not a frame).
    let spooled = std::fs::read_dir(&arm.spool)
        .map(|d| {
            d.flatten()
                .filter(|e| !e.file_name().to_string_lossy().starts_with('.'))
                .count()
        })
        .unwrap_or(0);
    assert_eq!(spooled, 0, "the arm spooled frames during check");
}
