"""pepper_link against the real ``pepper-agent run`` over ptys: a clean run
whose verdicts equal ``pepper-agent offline``, and one run per fault kind of
the Rust bench tests (tests/tests/bench.rs), plus an agent crash and a
refusing arm. Needs the programs (``PEPPER_BIN_DIR``; run through
scripts/test-controller-py.sh). Without them the tests are skipped, unless
``PEPPER_LINK_REQUIRE_AGENT=1``, which makes that a failure."""

import json
import os
import subprocess
import sys
import tempfile
import unittest

import harness
from harness import check_invariants, f32, looks_at, run_bench
from pepper_link.messages import Classify

FX = None


def setUpModule():
    global FX
    bins = harness.bin_dir()
    if bins is None:
        msg = "PEPPER_BIN_DIR with pepper-agent, pepper-train, bench-dataset is not set"
        if os.environ.get("PEPPER_LINK_REQUIRE_AGENT") == "1":
            raise RuntimeError(msg)
        raise unittest.SkipTest(msg)
    FX = harness.Fixture(bins)
    print(f"\nfixture: {FX.PEPPERS} peppers, 50-tree model, offline verdicts: {FX.seconds:.1f} s", file=sys.stderr)


def tearDownModule():
    if FX is not None:
        FX.close()


def degraded(b):
    return [att for _, att in b.peppers if att.verdict.degraded]


class Clean(unittest.TestCase):
    def test_clean_run_matches_offline(self):
        n = 30
        b = run_bench(FX, peppers=n)
        print(f"\nclean run of {n} peppers: {b.elapsed:.1f} s", file=sys.stderr)
        check_invariants(self, b, n)
        self.assertEqual(len(b.log), n)
        self.assertEqual(len(b.attempts), n)
        extra = 0
        pose0 = {p.pepper_id: p.camera_pose for p in FX.peppers.first(n)}
        for (pid, att), want in zip(b.peppers, FX.offline):
            v = att.verdict
            self.assertEqual(pid, want["pepper_id"])
            self.assertEqual(v.mature, want["mature"], pid)
            self.assertEqual(v.certainty, f32(want["certainty"]), pid)
            self.assertEqual(list(v.viewpoints), want["viewpoints"], pid)
            self.assertFalse(v.degraded)
            self.assertEqual(v.expected_gain_eur, f32(want["rule"]["expected_gain"]), pid)
            self.assertEqual(v.cost_eur, f32(want["rule"]["move_cost"]), pid)
            if len(want["viewpoints"]) > 1:
                extra += 1
                vp, target = att.moves[0]
                self.assertEqual(vp, want["viewpoints"][1])
                # The target looks at the pepper centre from 25 cm (sim board).
                self.assertLess(looks_at(pose0[pid], target), 1e-4, (pid, target))
                self.assertIsNone(target.problem())
        self.assertGreater(extra, 0, "no pepper took an extra view: the move path is untested")
        s = b.stats[0]
        self.assertEqual(s["moves_executed"], extra)
        self.assertEqual(s["dropped"], {k: 0 for k in s["dropped"]})

    def test_the_example_script(self):
        with tempfile.TemporaryDirectory() as d:
            modem = harness.NullModem(d)
            agent = harness.AgentProcess(FX, d, modem.agent_port)
            try:
                example = os.path.join(os.path.dirname(__file__), "..", "examples", "simulated_arm.py")
                r = subprocess.run(
                    [sys.executable, example, "--port", str(modem.controller_port), "--dataset",
                     str(FX.dataset), "--peppers", "5", "--time-scale", "0.01"],
                    capture_output=True, text=True, timeout=60,
                )
            finally:
                stderr = agent.stop()
                modem.close()
        self.assertEqual(r.returncode, 0, r.stderr + stderr[-2000:])
        lines = [json.loads(l) for l in r.stdout.splitlines()]
        self.assertEqual(len(lines), 5)
        for line, want in zip(lines, FX.offline):
            self.assertEqual((line["pepper_id"], line["outcome"]), (want["pepper_id"], "verdict"))
            self.assertEqual((line["mature"], line["viewpoints"]), (want["mature"], want["viewpoints"]))
            self.assertEqual(f32(line["certainty"]), f32(want["certainty"]))
        self.assertIn("5 of 5 peppers answered", r.stderr)


class Targets(unittest.TestCase):
    def test_named_targets_reach_the_decision_log(self):
        n = 6
        b = run_bench(FX, peppers=n, target_at=0.25)
        check_invariants(self, b, n)
        pose0 = {p.pepper_id: p.camera_pose for p in FX.peppers.first(n)}
        for pid, att in b.peppers:
            line = [l for l in b.log if l["classify_seq"] == att.verdict.seq][0]
            t = line["target"]
            want = pose0[pid].transform((0.0, 0.0, 0.25))
            self.assertEqual([f32(v) for v in t["base_m"]], [f32(v) for v in want], pid)
            # 25 cm along the optical axis of the camera at viewpoint 0.
            for got, w in zip(t["camera_m"], (0.0, 0.0, 0.25)):
                self.assertAlmostEqual(got, w, places=5)
            self.assertGreater(t["cloud_offset_m"], 0.0)

    def test_a_target_not_in_front_of_the_camera_is_refused(self):
        # The aim point in camera coordinates, sent as if in the base frame:
        # the agent refuses it (code 2) and logs it.
        from pepper_link import BadRequest, Controller

        pepper = FX.peppers.first(1)[0]
        with tempfile.TemporaryDirectory() as d:
            modem = harness.NullModem(d)
            agent = harness.AgentProcess(FX, d, modem.agent_port)
            try:
                with Controller(str(modem.controller_port), lambda vp, t: t) as ctl:
                    with self.assertRaises(BadRequest) as e:
                        ctl.classify(pepper.pepper_id, pepper.camera_pose, target=(0.0, 0.0, 0.25))
                    v = ctl.classify(pepper.pepper_id, pepper.camera_pose)
            finally:
                agent.stop()
                modem.close()
            log = [json.loads(l) for l in agent.log.read_text().splitlines()]
        want = pepper.camera_pose.inverse_transform((0.0, 0.0, 0.25))[2]
        self.assertTrue(e.exception.text.startswith("target not in front (z "), e.exception.text)
        self.assertAlmostEqual(float(e.exception.text.split()[5]), want, places=2)
        self.assertEqual(e.exception.text, Classify(1, 1, pepper.camera_pose, (0.0, 0.0, 0.25)).target_problem())
        self.assertEqual([l["outcome"] for l in log], ["error", "verdict"])
        self.assertEqual(log[0]["reason"], e.exception.text)
        self.assertEqual(log[0]["target"]["base_m"], [0.0, 0.0, 0.25])
        self.assertIsNone(log[0]["target"]["camera_m"])
        self.assertIsNone(log[1]["target"])
        self.assertEqual(v.mature, FX.offline[0]["mature"])

    @unittest.skipUnless(os.environ.get("PEPPER_OLD_AGENT"), "PEPPER_OLD_AGENT: a pepper-agent from before targets")
    def test_a_revision_1_agent_is_recognised(self):
        from pepper_link import Controller, TargetNotUnderstood

        pepper = FX.peppers.first(1)[0]
        target = pepper.camera_pose.transform((0.0, 0.0, 0.25))
        with tempfile.TemporaryDirectory() as d:
            modem = harness.NullModem(d)
            agent = harness.AgentProcess(FX, d, modem.agent_port, program=os.environ["PEPPER_OLD_AGENT"],
                                           arm_time_scale=None)
            try:
                with Controller(str(modem.controller_port), lambda vp, t: t) as ctl:
                    with self.assertRaises(TargetNotUnderstood):
                        ctl.classify(pepper.pepper_id, pepper.camera_pose, target=target)
                    v = ctl.classify(pepper.pepper_id, pepper.camera_pose, allow_degraded=True)
            finally:
                agent.stop()
                modem.close()
        self.assertEqual(v.mature, FX.offline[0]["mature"])


class Faults(unittest.TestCase):
    def fault_run(self, kind, seed, **kw):
        n = 6
        b = run_bench(FX, peppers=n, seed=seed, **kw)
        print(f"\n{kind}: {b.elapsed:.1f} s, injected {b.modem.injected}, "
              f"outcomes {[a.outcome for a in b.attempts]}", file=sys.stderr)
        check_invariants(self, b, n)
        return b

    def test_dropped_frames_are_resent(self):
        b = self.fault_run("drop", 1, wire={"drop": 0.2})
        self.assertGreater(b.modem.injected["drop"], 0)
        self.assertGreater(b.total("link_resends") + b.total("link_duplicates"), 0)

    def test_corrupted_frames_are_dropped_and_resent(self):
        b = self.fault_run("corrupt", 2, wire={"corrupt": 0.25})
        self.assertGreater(b.modem.injected["corrupt"], 0)

    def test_duplicated_frames_execute_once(self):
        b = self.fault_run("duplicate", 3, wire={"duplicate": 0.5})
        self.assertGreater(b.modem.injected["duplicate"], 0)
        self.assertEqual(degraded(b), [])

    def test_garbage_between_frames_is_skipped(self):
        b = self.fault_run("garbage", 4, wire={"garbage": 0.5})
        self.assertGreater(b.modem.injected["garbage"], 0)
        self.assertEqual(degraded(b), [])

    def test_a_late_arrival_gives_a_degraded_verdict(self):
        b = self.fault_run("delay", 5, delay_rate=1.0)
        moved = [att for _, att in b.peppers if att.moves]
        self.assertGreater(len(moved), 0)
        # Every move arrives too late: every pepper that moved is degraded, on
        # its first view only, and came as a DegradedVerdict.
        self.assertEqual(degraded(b), moved)
        for att in moved:
            self.assertEqual(att.verdict.viewpoints, (0,))
            self.assertEqual(att.outcome, "degraded")
        reasons = {l["reason"] for l in b.log if l["degraded"]}
        self.assertEqual(reasons, {"arrival timeout"})

    def test_no_arrival_gives_a_degraded_verdict(self):
        b = self.fault_run("no-arrival", 6, wire={"no-arrival": 1.0})
        moved = [att for _, att in b.peppers if att.moves]
        self.assertGreater(len(moved), 0)
        self.assertEqual(degraded(b), moved)
        self.assertGreater(b.modem.injected["no-arrival"], 0)

    def test_a_controller_reboot_abandons_the_pepper_and_replays_nothing(self):
        b = self.fault_run("reboot", 7, reboot_rate=1.0)
        self.assertGreater(b.controller_reboots, 0)
        self.assertTrue(any(len([a for a in b.attempts if a.pepper_id == pid]) > 1 for pid, _ in b.peppers))
        nonces = {a.nonce for a in b.attempts}
        self.assertEqual(len(nonces), 1 + b.controller_reboots)
        # Each boot numbers its requests from 1.
        first = {}
        for a in b.attempts:
            if a.seq is not None:
                first.setdefault(a.nonce, a.seq)
        self.assertEqual(set(first.values()), {1})
        # The agent abandoned what the old boots asked (no reply).
        abandoned = [l for l in b.log if l["outcome"] == "abandoned"]
        self.assertGreater(len(abandoned), 0)
        for l in abandoned:
            self.assertTrue(l["reason"].startswith("controller rebooted"), l)
            self.assertIn(int(l["controller_nonce"], 16), nonces)

    def test_a_disconnect_is_recovered(self):
        b = self.fault_run("disconnect", 8, disconnect_rate=1.0)
        self.assertGreater(b.modem.unplugs, 0)
        self.assertGreater(b.total("reconnects"), 0)
        self.assertIn("link reopened", b.agent_stderr)
        self.assertTrue(any(a.outcome == "LinkReset" for a in b.attempts), [a.outcome for a in b.attempts])

    def test_an_agent_crash_raises_agent_rebooted(self):
        b = self.fault_run("agent-restart", 9, agent_restart_rate=1.0)
        self.assertGreater(b.agent_restarts, 0)
        rebooted = [a for a in b.attempts if a.outcome == "AgentRebooted"]
        self.assertGreater(len(rebooted), 0, [a.outcome for a in b.attempts])
        for a in rebooted:
            self.assertNotEqual(a.error.old_nonce, a.error.new_nonce)
        self.assertEqual(b.total("agent_reboots"), b.agent_restarts)

    def test_a_refusing_arm_gives_degraded_verdicts(self):
        b = self.fault_run("refused move", 10, refuse_moves=True)
        moved = [att for _, att in b.peppers if att.moves]
        self.assertGreater(len(moved), 0)
        self.assertEqual(degraded(b), moved)
        for att in moved:
            self.assertEqual(att.outcome, "degraded")
            self.assertEqual(str(att.error.move_error.text), "joint 4 limit")
        reasons = {l["reason"] for l in b.log if l["degraded"]}
        self.assertEqual(reasons, {"move refused: code 1 joint 4 limit"})


if __name__ == "__main__":
    unittest.main()
