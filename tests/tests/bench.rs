//! The agent and the emulated arm as two processes on a pty: a clean run
//! matching an in-process run, and one run per fault.

use pepper_bench_tests::{RunSpec, check_invariants, injected, offline_verdicts, run_bench};

#[test]
fn clean_run_matches_the_in_process_run() {
    let n = 30;
    let r = run_bench(&RunSpec {
        peppers: n,
        ..RunSpec::default()
    })
    .unwrap();
    eprintln!("clean run of {n} peppers: {:?}", r.elapsed);
    check_invariants(&r, n).unwrap();
    let want = offline_verdicts(n).unwrap();
    assert_eq!(want.len(), n);
    let mut extra = 0;
    for (p, w) in r.peppers.iter().zip(&want) {
        let v = &p["verdict"];
        let id = &w["pepper_id"];
        assert_eq!(&p["pepper_id"], id);
        assert_eq!(v["mature"], w["mature"], "pepper {id}");
        let certainty = w["certainty"].as_f64().unwrap() as f32;
        assert_eq!(
            v["certainty"].as_f64().map(|c| c as f32),
            Some(certainty),
            "pepper {id}"
        );
        assert_eq!(v["viewpoints"], w["viewpoints"], "pepper {id}");
        assert_eq!(v["degraded"], false);
        extra += usize::from(w["viewpoints"].as_array().unwrap().len() > 1);
    }
    assert!(
        extra > 0,
        "no pepper took an extra view: the move path is untested"
    );
    assert_eq!(r.log.len(), n);
}

/// A fault run: invariants hold and the fault was injected.
fn fault_run(fault: &str, kind: &str, seed: u64) -> pepper_bench_tests::RunResult {
    let n = 6;
    let r = run_bench(&RunSpec {
        peppers: n,
        faults: vec![fault.to_string()],
        fault_seed: seed,
        ..RunSpec::default()
    })
    .unwrap();
    eprintln!("{fault}: {:?}, summary {}", r.elapsed, r.summary);
    check_invariants(&r, n).unwrap();
    assert!(
        injected(&r, kind) > 0,
        "no {kind} fault was injected: {}",
        r.summary
    );
    r
}

fn degraded(r: &pepper_bench_tests::RunResult) -> usize {
    r.peppers
        .iter()
        .filter(|p| p["verdict"]["degraded"] == true)
        .count()
}

/// The fixture's model carries a learned policy and its board prices robot
/// time low, so most peppers take two extra views (two `MoveTo` for one
/// `Classify`): under lost and duplicated frames every move still runs once,
/// and the verdicts that are not degraded equal the in-process run's.
#[test]
fn second_extra_views_survive_faults_and_match_the_in_process_run() {
    let n = 8;
    let r = run_bench(&RunSpec {
        peppers: n,
        faults: vec!["drop=0.1".into(), "duplicate=0.3".into()],
        fault_seed: 11,
        ..RunSpec::default()
    })
    .unwrap();
    eprintln!(
        "learned run with faults: {:?}, summary {}",
        r.elapsed, r.summary
    );
    check_invariants(&r, n).unwrap();
    assert!(
        injected(&r, "drop") + injected(&r, "duplicate") > 0,
        "{}",
        r.summary
    );
    let want = offline_verdicts(n).unwrap();
    let mut two_extra = 0;
    for (p, w) in r.peppers.iter().zip(&want) {
        let v = &p["verdict"];
        let id = &w["pepper_id"];
        assert_eq!(&p["pepper_id"], id);
        assert_eq!(w["policy"], "learned", "{w}");
        let views = w["viewpoints"].as_array().unwrap().len();
        // One learned step per view classified, the last one stopping.
        let steps = w["steps"].as_array().unwrap();
        assert_eq!(steps.len(), views, "pepper {id}: {w}");
        assert!(steps.last().unwrap()["next"].is_null(), "pepper {id}: {w}");
        two_extra += usize::from(views >= 3);
        if v["degraded"] == false {
            assert_eq!(v["viewpoints"], w["viewpoints"], "pepper {id}");
            assert_eq!(v["mature"], w["mature"], "pepper {id}");
            let certainty = w["certainty"].as_f64().unwrap() as f32;
            assert_eq!(v["certainty"].as_f64().map(|c| c as f32), Some(certainty));
        }
    }
    assert!(two_extra > 0, "no pepper took two extra views: {want:?}");
    for l in r.log.iter().filter(|l| l["outcome"] == "verdict") {
        assert_eq!(l["policy"], "learned");
        let views = l["views"].as_array().unwrap().len();
        assert_eq!(l["steps"].as_array().unwrap().len(), views, "{l}");
        assert_eq!(
            l["timings"]["later_views"].as_array().unwrap().len(),
            views - 1 + usize::from(l["degraded"] == true),
            "{l}"
        );
    }
}

#[test]
fn dropped_frames_are_resent() {
    let r = fault_run("drop=0.2", "drop", 1);
    assert!(r.summary["resends"].as_u64().unwrap() > 0 || r.agent_stderr.contains("resend"));
}

#[test]
fn corrupted_frames_are_dropped_and_resent() {
    fault_run("corrupt=0.25", "corrupt", 2);
}

#[test]
fn duplicated_frames_execute_once() {
    let r = fault_run("duplicate=0.5", "duplicate", 3);
    assert_eq!(degraded(&r), 0);
}

#[test]
fn garbage_between_frames_is_skipped() {
    let r = fault_run("garbage=0.5", "garbage", 4);
    assert_eq!(degraded(&r), 0);
}

#[test]
fn a_late_arrival_gives_a_degraded_verdict() {
    let r = fault_run("delay=1", "delay", 5);
    let moved = r.summary["moves"].as_array().unwrap().len();
    assert!(moved > 0);
    // Every move arrives too late: every pepper that moved is degraded, on
    // its first view only.
    assert_eq!(degraded(&r), moved);
    for p in r
        .peppers
        .iter()
        .filter(|p| p["verdict"]["degraded"] == true)
    {
        assert_eq!(p["verdict"]["viewpoints"], serde_json::json!([0]));
    }
}

#[test]
fn no_arrival_gives_a_degraded_verdict() {
    let r = fault_run("no-arrival=1", "no-arrival", 6);
    let moved = r.summary["moves"].as_array().unwrap().len();
    assert!(moved > 0);
    assert_eq!(degraded(&r), moved);
}

#[test]
fn a_controller_reboot_abandons_the_pepper_and_replays_nothing() {
    let r = fault_run("reboot=1", "reboot", 7);
    assert!(r.summary["reboots"].as_u64().unwrap() > 0);
    assert!(r.peppers.iter().any(|p| p["attempts"].as_u64() > Some(1)));
}

#[test]
fn a_disconnect_is_recovered() {
    let r = fault_run("disconnect=1", "disconnect", 8);
    assert!(r.summary["disconnects"].as_u64().unwrap() > 0);
    assert!(
        r.agent_stderr.contains("link reopened"),
        "the agent never reopened its port:\n{}",
        r.agent_stderr
    );
}

#[test]
fn the_arm_renders_simulated_peppers_on_demand() {
    // The simulator's scenes (sim:SEED, rendered by the arm as the agent asks
    // for views), with the bench model: every pepper answered, moves once.
    let n = 4;
    let r = run_bench(&RunSpec {
        peppers: n,
        dataset: Some("sim:3".into()),
        ..RunSpec::default()
    })
    .unwrap();
    eprintln!("sim:3, {n} peppers: {:?}", r.elapsed);
    check_invariants(&r, n).unwrap();
    assert!(
        r.peppers
            .iter()
            .all(|p| p["variety"] == "red" || p["variety"] == "yellow")
    );
}
