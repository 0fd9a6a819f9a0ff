//! A cross-built agent (aarch64 under qemu-user) against the x86 emulated
//! arm over a pty: its decision log equals the x86 agent's on the same
//! peppers. Needs the cross build, so it is ignored by default;
//! `scripts/cross-arm.sh` runs it with
//! `PEPPER_CROSS_AGENT="qemu-aarch64 -L /usr/aarch64-linux-gnu .../pepper-agent"`.

use std::time::Duration;

use pepper_bench_tests::{RunSpec, check_invariants, run_bench};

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
#[ignore = "needs a cross-built agent: run by scripts/cross-arm.sh"]
fn the_cross_built_agent_logs_the_x86_verdicts() {
    let cmd = std::env::var("PEPPER_CROSS_AGENT").expect(
        "PEPPER_CROSS_AGENT: the cross-built agent's command (scripts/cross-arm.sh sets it)",
    );
    let command: Vec<String> = cmd.split_whitespace().map(String::from).collect();
    assert!(!command.is_empty(), "PEPPER_CROSS_AGENT is empty");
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
