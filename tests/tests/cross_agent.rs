//! A cross-built agent (aarch64 under qemu-user) against the x86 build:
//!
//! * `pepper-agent offline` on the same dataset and model prints the same
//!   lines (verdicts, certainties, eq. 1's inputs, entropies);
//! * `pepper-agent run` against the x86 emulated arm over a pty logs the
//!   same decisions. qemu-user does not emulate the `termios2` ioctls of the
//!   serialport crate; the agent's link falls back to POSIX `termios` there
//!   (`agent/src/link/termios.rs`). `scripts/cross-arm.sh` runs it unless
//!   `PEPPER_CROSS_SERIAL=0`.
//!
//! Both need the cross build, so they are ignored by default;
//! `scripts/cross-arm.sh` runs them with
//! `PEPPER_CROSS_AGENT="qemu-aarch64 -L /usr/aarch64-linux-gnu .../pepper-agent"`.

use std::time::Duration;

use std::process::Command;

use pepper_bench_tests::{RunSpec, binaries, check_invariants, fixture, run_bench, run_ok};

/// The cross-built agent's command from `PEPPER_CROSS_AGENT`.
fn cross_command() -> Vec<String> {
    let cmd = std::env::var("PEPPER_CROSS_AGENT").expect(
        "PEPPER_CROSS_AGENT: the cross-built agent's command (scripts/cross-arm.sh sets it)",
    );
    let command: Vec<String> = cmd.split_whitespace().map(String::from).collect();
    assert!(!command.is_empty(), "PEPPER_CROSS_AGENT is empty");
    command
}

#[test]
#[ignore = "needs a cross-built agent: run by scripts/cross-arm.sh"]
fn the_cross_built_agent_classifies_offline_as_x86() {
    let f = fixture();
    let n = f.peppers.to_string();
    let args = |c: &mut Command| {
        c.arg("offline")
            .arg("--board")
            .arg(&f.board)
            .arg("--model")
            .arg(&f.model)
            .arg("--dataset")
            .arg(&f.dataset)
            .arg("--peppers")
            .arg(&n);
    };
    let mut x86 = Command::new(&binaries().agent);
    args(&mut x86);
    let x86 = run_ok(&mut x86).unwrap();
    let command = cross_command();
    let mut cross = Command::new(&command[0]);
    cross.args(&command[1..]);
    args(&mut cross);
    let cross = run_ok(&mut cross).unwrap();
    assert_eq!(x86.lines().count(), f.peppers, "{x86}");
    for (i, (a, b)) in x86.lines().zip(cross.lines()).enumerate() {
        assert_eq!(a, b, "line {i} differs");
    }
    assert_eq!(x86, cross, "the outputs differ");
    let extra = x86
        .lines()
        .filter(|l| l.contains("\"viewpoints\":[0,"))
        .count();
    assert!(extra > 0, "no pepper took an extra view:\n{x86}");
    eprintln!(
        "{} peppers: byte-identical offline lines ({extra} with an extra view)",
        f.peppers
    );
}

/// The fields of a decision-log line that the verdict and the decision
/// depend on (not the times, nonces or sequence numbers).
const SAME: [&str; 9] = [
    "pepper_id",
    "outcome",
    "views",
    "certainties",
    "rule",
    "chosen_box",
    "entropies",
    "verdict",
    "degraded",
];

#[test]
#[ignore = "needs a cross-built agent under qemu-user: scripts/cross-arm.sh"]
fn the_cross_built_agent_logs_the_x86_verdicts() {
    let command = cross_command();
    let n = 8;
    // The emulated agent is slow: a generous arrival timeout keeps the moves
    // from being degraded by emulation rather than by the protocol.
    let spec = RunSpec {
        peppers: n,
        arrival_timeout_s: 20.0,
        timeout: Duration::from_secs(600),
        ..RunSpec::default()
    };
    let x86 = run_bench(&spec).unwrap();
    check_invariants(&x86, n).unwrap();
    let cross = run_bench(&RunSpec {
        agent_command: Some(command),
        ..spec
    })
    .unwrap();
    check_invariants(&cross, n).unwrap();
    eprintln!(
        "{n} peppers: x86 agent {:?}, cross-built agent under emulation {:?} (emulation: not a timing)",
        x86.elapsed, cross.elapsed
    );
    assert_eq!(x86.log.len(), n);
    assert_eq!(cross.log.len(), n);
    let mut extra = 0;
    for (a, b) in x86.log.iter().zip(&cross.log) {
        for key in SAME {
            assert_eq!(a[key], b[key], "pepper {}: `{key}` differs", a["pepper_id"]);
        }
        assert_eq!(a["outcome"], "verdict");
        assert_eq!(a["degraded"], false);
        extra += usize::from(a["views"].as_array().map_or(0, Vec::len) > 1);
    }
    assert!(
        extra > 0,
        "no pepper took an extra view: the move path is untested"
    );
}
