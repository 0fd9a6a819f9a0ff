//! Move times the arm reports (issue 23 section 4): the agent and the
//! emulated arm as two processes on a pty, on the fixture's 36 peppers, with
//! robot time priced high enough that a view's move time decides.
//!
//! * An arm whose moves take the board's times (`--time-scale 0.05`, the
//!   agent told 0.05) is priced at exactly the board's times: every pepper
//!   takes the views `offline` (which has no arm and prices the board's
//!   times) takes, and each logged move was priced at its board time.
//! * An arm twice as slow (`--time-scale 0.1`, the agent told 0.05): the
//!   moves are logged as taking twice the board's times, later peppers are
//!   priced above the board's times, and the agent takes fewer extra views.
//!
//! Both rules: the learned policy (the fixture model's default) and the
//! paper's eq. 1.

use std::path::{Path, PathBuf};
use std::time::Duration;

use pepper_bench_tests::{
    RunResult, RunSpec, check_invariants, fixture, offline_verdicts_of, run_bench,
};
use serde_json::Value;

const PEPPERS: usize = 36;
/// The emulated arm's clock at the board's times: a 6.5 s move takes 325 ms,
/// so a millisecond of link latency reads as 20 ms, far inside the dead band.
const SCALE: f64 = 0.05;

/// The board's move times of viewpoints 1..=5 (boards/sim.toml).
const BOARD_S: [f64; 5] = [6.5, 11.29, 8.5, 11.29, 6.5];

/// The fixture's board with robot time at `c_robot` EUR/s and `policy`.
fn board(dir: &Path, c_robot: &str, policy: &str) -> PathBuf {
    let text = std::fs::read_to_string(&fixture().board).unwrap();
    assert!(text.contains("c_robot = 1.0e-6"));
    let text = text
        .replace("c_robot = 1.0e-6", &format!("c_robot = {c_robot}"))
        .replace(
            "[link]",
            &format!("[decision]\npolicy = \"{policy}\"\n\n[link]"),
        );
    let path = dir.join(format!("{policy}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

fn run(board: &Path, arm_scale: f64) -> RunResult {
    let r = run_bench(&RunSpec {
        peppers: PEPPERS,
        time_scale: arm_scale,
        agent_time_scale: Some(SCALE),
        arrival_timeout_s: 10.0,
        board: Some(board.to_path_buf()),
        timeout: Duration::from_secs(600),
        ..RunSpec::default()
    })
    .unwrap();
    check_invariants(&r, PEPPERS).unwrap();
    assert!(
        r.log.iter().all(|l| l["degraded"] == false),
        "{}",
        r.agent_stderr
    );
    r
}

fn extra_views(log: &[Value]) -> usize {
    log.iter()
        .map(|l| l["views"].as_array().unwrap().len() - 1)
        .sum()
}

/// Every move of the log: (viewpoint, priced_s, took_s).
fn moves(log: &[Value]) -> Vec<(usize, f64, f64)> {
    log.iter()
        .flat_map(|l| l["timings"]["later_views"].as_array().unwrap())
        .map(|v| {
            (
                v["viewpoint"].as_u64().unwrap() as usize,
                v["priced_s"].as_f64().unwrap(),
                v["took_s"].as_f64().unwrap(),
            )
        })
        .collect()
}

/// Runs one rule at the board's times and with an arm twice as slow;
/// returns the extra views of both.
fn matching_then_slow(policy: &str, c_robot: &str) -> (usize, usize) {
    let dir = tempfile::tempdir().unwrap();
    let board = board(dir.path(), c_robot, policy);
    let f = fixture();
    let want = offline_verdicts_of(&board, &f.model, Path::new(&f.dataset), PEPPERS).unwrap();

    // 1. Matching times: the views, certainties and prices of `offline`.
    let same = run(&board, SCALE);
    assert_eq!(same.log.len(), PEPPERS);
    for (l, w) in same.log.iter().zip(&want) {
        let id = &w["pepper_id"];
        assert_eq!(&l["pepper_id"], id);
        assert_eq!(l["policy"], policy, "{l}");
        assert_eq!(l["views"], w["viewpoints"], "pepper {id}");
        assert_eq!(l["verdict"]["certainty"], w["certainty"], "pepper {id}");
        assert_eq!(l["rule"], w["rule"], "pepper {id}");
        let priced: Vec<f64> = serde_json::from_value(l["move_times"]["priced_s"].clone()).unwrap();
        assert_eq!(priced, BOARD_S, "pepper {id}");
    }
    let moved = moves(&same.log);
    assert!(moved.len() >= 5, "{moved:?}");
    for &(j, priced, took) in &moved {
        assert_eq!(priced, BOARD_S[j - 1]);
        // The move's own time plus the link: within the 25 % dead band.
        assert!(
            took >= 0.9 * BOARD_S[j - 1] && took < 1.25 * BOARD_S[j - 1],
            "viewpoint {j}: {took} s"
        );
    }

    // 2. An arm twice as slow: the moves take 2x, the prices follow.
    let slow = run(&board, 2.0 * SCALE);
    let moved = moves(&slow.log);
    for &(j, _, took) in &moved {
        let b = BOARD_S[j - 1];
        assert!(took >= 1.9 * b && took < 2.5 * b, "viewpoint {j}: {took} s");
    }
    // The first move to each viewpoint is priced at the board's time; a
    // viewpoint's third move, after two at 2x (estimate (4 b + 4 b) / 6 =
    // 1.33 b, out of the band), above it.
    let mut seen = [0; 5];
    for &(j, priced, _) in &moved {
        let b = BOARD_S[j - 1];
        match seen[j - 1] {
            0 => assert_eq!(priced, b, "viewpoint {j}"),
            n if n >= 2 => assert!(priced > 1.3 * b, "viewpoint {j}, move {n}: {priced} s"),
            _ => {}
        }
        seen[j - 1] += 1;
    }
    assert!(seen.iter().any(|&n| n >= 3), "{seen:?}");
    // The decision log's eq. 1 is evaluated at the price of the chosen box.
    for l in &slow.log {
        let chosen = l["chosen_box"].as_u64().unwrap() as usize;
        assert_eq!(
            l["rule"]["t_av"],
            l["move_times"]["priced_s"][chosen - 1],
            "{l}"
        );
    }
    let (n_same, n_slow) = (extra_views(&same.log), extra_views(&slow.log));
    eprintln!(
        "{policy}, c_robot {c_robot}: extra views {n_same} at the board's times ({:?}), \
         {n_slow} with the arm 2x slower ({:?}); offline {}",
        same.elapsed,
        slow.elapsed,
        want.iter()
            .map(|w| w["viewpoints"].as_array().unwrap().len() - 1)
            .sum::<usize>()
    );
    (n_same, n_slow)
}

#[test]
fn the_learned_policy_prices_the_moves_the_arm_makes() {
    // Offline at 1e-3 EUR/s: 14 extra views at the board's times, 10 with
    // every move time doubled (the estimate's limit).
    let (same, slow) = matching_then_slow("learned", "1.0e-3");
    assert!(
        slow < same,
        "{slow} extra views with a 2x arm, {same} at 1x"
    );
}

#[test]
fn the_paper_rule_prices_the_moves_the_arm_makes() {
    // Offline at 3e-4 EUR/s: 10 extra views at the board's times, 8 with
    // every move time doubled.
    let (same, slow) = matching_then_slow("paper", "3.0e-4");
    assert!(
        slow <= same,
        "{slow} extra views with a 2x arm, {same} at 1x"
    );
}
