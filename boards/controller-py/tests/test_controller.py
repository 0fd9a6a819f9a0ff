"""The threaded controller against a scripted agent on an in-memory line."""

import threading
import time
import unittest

from pepper_link import (
    AgentBusy,
    AgentInternalError,
    AgentNotResponding,
    AgentRebooted,
    AgentUnavailable,
    BadRequest,
    CameraFailure,
    ClassifyRefused,
    Controller,
    ControllerClosed,
    DegradedVerdict,
    LinkReset,
    MoveRefused,
    NoPepperFound,
    NoVerdict,
    ProtocolError,
    TargetNotUnderstood,
)
from pepper_link.messages import Ack, Arrived, ErrorReport, Heartbeat, MoveTo, Pose, Verdict

from fakes import FakeAgent, pipe

# As they come off the wire (f32), so that they compare equal after a trip.
POSE0 = Pose((0.35, 0.0, 0.9), (0.5, -0.5, 0.5, -0.5)).rounded()
TARGET = Pose((0.5, 0.2, 0.9), (0.0, 0.0, 0.70710677, 0.70710677)).rounded()
REACHED = Pose((0.5, 0.2, 0.875), (0.0, 0.0, 0.70710677, 0.70710677)).rounded()


def verdict_for(c, viewpoints=(0,), degraded=False, pepper_id=None):
    return Verdict(c.seq, c.pepper_id if pepper_id is None else pepper_id, True, 0.75, viewpoints, 0.0125, 0.000952, degraded)


class Harness(unittest.TestCase):
    def start(self, behaviour, move_to=None, send_acks=True, revision=2, **kw):
        self.ctl_end, self.agent_end = pipe()
        self.agent = FakeAgent(self.agent_end, behaviour, send_acks=send_acks, revision=revision)
        self.moves = []

        def default_move(vp, target):
            self.moves.append((vp, target, threading.current_thread()))
            return REACHED

        kw.setdefault("ready_timeout", 3.0)
        self.ctl = Controller(self.ctl_end, move_to or default_move, **kw)
        self.addCleanup(self.agent.close)
        self.addCleanup(self.ctl.close)
        self.assertTrue(self.ctl.wait_ready(3.0), "no sync with the fake agent")
        return self.ctl

    def tearDown(self):
        if hasattr(self, "agent"):
            self.assertEqual(self.agent.errors, [])


class Verdicts(Harness):
    def test_a_verdict_without_a_move(self):
        ctl = self.start(lambda a, c: a.reply(verdict_for(c)))
        v = ctl.classify(300, POSE0)
        self.assertEqual(v, Verdict(1, 300, True, 0.75, (0,), v.expected_gain_eur, v.cost_eur, False))
        self.assertAlmostEqual(v.expected_gain_eur, 0.0125, places=6)
        self.assertEqual(self.agent.classifies[0].camera, POSE0)
        s = ctl.stats()
        self.assertEqual((s["classify_sent"], s["verdicts"], s["moves_executed"]), (1, 1, 0))
        # Numbers go on: the next classify is 2.
        self.assertEqual(ctl.classify(301, POSE0).seq, 2)

    def test_a_move_runs_in_the_classify_thread_and_its_pose_reaches_the_agent(self):
        got = {}

        def agent(a, c):
            got["move"] = a.move(3, TARGET)
            a.reply(verdict_for(c, (0, 3)))

        ctl = self.start(agent)
        v = ctl.classify(5, POSE0)
        self.assertEqual(v.viewpoints, (0, 3))
        self.assertEqual(len(self.moves), 1)
        vp, target, thread = self.moves[0]
        self.assertEqual((vp, target), (3, TARGET))
        self.assertIs(thread, threading.current_thread())
        seq, reply = got["move"]
        self.assertEqual(reply, Arrived(seq, REACHED))

    def test_copies_of_a_move_execute_once_and_get_the_cached_reply(self):
        got = {}

        def slow_move(vp, target):
            self.moves.append(vp)
            time.sleep(0.3)
            return REACHED

        def agent(a, c):
            with a.cond:
                seq, out = a.ep.request(lambda s: MoveTo(s, 1, TARGET), 5.0, time.monotonic())
                a._send(out)
            for _ in range(3):  # copies while moving: acknowledged only
                time.sleep(0.05)
                a.send(MoveTo(seq, 1, TARGET))
            with a.cond:
                a.cond.wait_for(lambda: seq in a.replies, 3.0)
            a.send(MoveTo(seq, 1, TARGET))  # a copy after the reply: the reply again
            time.sleep(0.2)
            got["seq"] = seq
            a.reply(verdict_for(c, (0, 1)))

        ctl = self.start(agent, move_to=slow_move)
        ctl.classify(9, POSE0)
        seq = got["seq"]
        self.assertEqual(self.moves, [1])
        arrived = [m for m in self.agent.received if m == Arrived(seq, REACHED)]
        self.assertEqual(len(arrived), 2)
        acks = [m for m in self.agent.received if m == Ack(seq)]
        self.assertEqual(len(acks), 5)
        s = ctl.stats()
        self.assertEqual((s["link_duplicates"], s["link_replies_resent"], s["moves_executed"]), (4, 1, 1))


class MoveFailures(Harness):
    def test_a_refused_move_gives_a_degraded_verdict(self):
        got = {}

        def refuse(vp, target):
            raise MoveRefused("joint 4 limit")

        def agent(a, c):
            got["move"] = a.move(2, TARGET)
            a.reply(verdict_for(c, (0,), degraded=True))

        ctl = self.start(agent, move_to=refuse)
        with self.assertRaises(DegradedVerdict) as e:
            ctl.classify(4, POSE0)
        self.assertTrue(e.exception.verdict.degraded)
        self.assertIsInstance(e.exception.move_error, MoveRefused)
        seq, reply = got["move"]
        self.assertEqual(reply, ErrorReport(seq, 1, "joint 4 limit"))
        # allow_degraded returns it.
        v = ctl.classify(4, POSE0, allow_degraded=True)
        self.assertTrue(v.degraded)
        self.assertEqual(ctl.stats()["moves_refused"], 2)

    def test_failures_inside_move_to_are_reported_as_internal_errors(self):
        got = []
        results = iter([ZeroDivisionError("oops"), Pose((0, 0, 0), (0, 0, 0, 2)), "not a pose"])

        def broken(vp, target):
            r = next(results)
            if isinstance(r, Exception):
                raise r
            return r

        def agent(a, c):
            got.append(a.move(1, TARGET)[1])
            a.reply(verdict_for(c, (0,), degraded=True))

        ctl = self.start(agent, move_to=broken)
        with self.assertLogs("pepper_link", "ERROR") as logs:
            for _ in range(3):
                with self.assertRaises(DegradedVerdict):
                    ctl.classify(4, POSE0)
        self.assertEqual(len(logs.records), 3)
        self.assertIn("move_to(1, ...) raised", logs.output[0])
        self.assertEqual([e.code for e in got], [6, 6, 6])
        self.assertEqual(got[0].text, "ZeroDivisionError: oops")
        self.assertEqual(got[1].text, "ValueError: bad pose: quaternion")
        self.assertIn("TypeError", got[2].text)
        for e in got:
            self.assertLessEqual(len(e.text.encode()), 32)

    def test_moves_outside_a_classify_or_malformed_are_refused(self):
        got = {}

        def agent(a, c):
            got["vp9"] = a.move(9, TARGET)[1]
            got["bad"] = a.move(1, Pose((0, 0, 0), (0, 0, 0, 2)))[1]
            a.reply(verdict_for(c))

        ctl = self.start(agent)
        _, idle = self.agent.move(1, TARGET)
        self.assertEqual((idle.code, idle.text), (2, "no pepper in progress"))
        ctl.classify(3, POSE0)
        self.assertEqual((got["vp9"].code, got["vp9"].text), (2, "unknown viewpoint 9"))
        self.assertEqual(got["bad"].code, 2)
        self.assertIn("norm", got["bad"].text)
        self.assertEqual(self.moves, [])

    def test_a_second_move_while_moving_is_busy(self):
        got = {}

        def slow(vp, target):
            time.sleep(0.4)
            return REACHED

        def agent(a, c):
            first = {}
            t = threading.Thread(target=lambda: first.update(r=a.move(1, TARGET)))
            t.start()
            time.sleep(0.1)
            got["second"] = a.move(2, TARGET)[1]
            t.join()
            got["first"] = first["r"][1]
            a.reply(verdict_for(c, (0, 1)))

        ctl = self.start(agent, move_to=slow)
        ctl.classify(3, POSE0)
        self.assertEqual((got["second"].code, got["second"].text), (3, "arm is moving"))
        self.assertIsInstance(got["first"], Arrived)


class AgentAnswers(Harness):
    def test_error_replies_are_typed(self):
        codes = iter([2, 3, 4, 5, 6, 300, 7])
        ctl = self.start(lambda a, c: a.reply(ErrorReport(c.seq, next(codes), "why")))
        for cls in (BadRequest, AgentBusy, CameraFailure, NoPepperFound, AgentInternalError, ClassifyRefused):
            with self.assertRaises(cls) as e:
                ctl.classify(8, POSE0)
            self.assertEqual(type(e.exception), cls)
            self.assertEqual((e.exception.pepper_id, e.exception.text), (8, "why"))
        self.assertIsNone(ctl.record(8, POSE0))  # code 7: recorded

    def test_record_refuses_a_verdict(self):
        ctl = self.start(lambda a, c: a.reply(verdict_for(c)))
        with self.assertRaises(ProtocolError):
            ctl.record(8, POSE0)

    def test_a_verdict_for_another_pepper_is_a_protocol_error(self):
        ctl = self.start(lambda a, c: a.reply(verdict_for(c, pepper_id=c.pepper_id + 1)))
        with self.assertRaises(ProtocolError):
            ctl.classify(8, POSE0)

    def test_no_verdict_after_every_resend(self):
        ctl = self.start(lambda a, c: None, classify_timeout=0.4)
        t = time.monotonic()
        with self.assertRaises(NoVerdict) as e:
            ctl.classify(8, POSE0)
        self.assertEqual(e.exception.seq, 1)
        self.assertTrue(0.4 < time.monotonic() - t < 2.0)
        self.assertEqual(len(self.agent.classifies), 1)  # resent, executed once
        self.assertEqual(ctl.stats()["link_resends"], 3)

    def test_no_ack_after_every_resend(self):
        ctl = self.start(lambda a, c: None, send_acks=False)
        with self.assertRaises(AgentNotResponding):
            ctl.classify(8, POSE0)
        classifies = [m for m in self.agent.received if type(m).__name__ == "Classify"]
        self.assertEqual(len(classifies), 4)
        self.assertEqual({m.seq for m in classifies}, {1})


class Targets(Harness):
    # 25 cm in front of POSE0 (which looks along base +x), 1 cm to the left.
    NAMED = (0.625, 0.0078125, 0.875)

    def test_a_named_target_goes_as_tag_7_and_none_as_tag_0(self):
        ctl = self.start(lambda a, c: a.reply(verdict_for(c)))
        ctl.classify(5, POSE0, target=self.NAMED)
        ctl.classify(6, POSE0)
        named, plain = self.agent.classifies
        self.assertEqual((named.target, plain.target), (self.NAMED, None))
        self.assertEqual((named.seq, plain.seq), (1, 2))

    def test_a_revision_1_agent_is_recognised_and_still_serves_plain_classify(self):
        ctl = self.start(lambda a, c: a.reply(verdict_for(c)), revision=1)
        with self.assertRaises(TargetNotUnderstood) as e:
            ctl.classify(5, POSE0, target=self.NAMED)
        self.assertIsInstance(e.exception, AgentNotResponding)
        self.assertIn("revision 1", str(e.exception))
        self.assertEqual(self.agent.dropped, 4)  # every send, unanswered
        # Without a target the same agent answers.
        self.assertEqual(ctl.classify(5, POSE0).seq, 2)

    def test_an_agent_that_answered_a_target_is_not_taken_for_revision_1(self):
        def agent(a, c):
            if c.seq == 1:
                a.reply(verdict_for(c))
                a.send_acks = False  # then the line goes deaf

        ctl = self.start(agent)
        ctl.classify(5, POSE0, target=self.NAMED)
        with self.assertRaises(AgentNotResponding) as e:
            ctl.classify(6, POSE0, target=self.NAMED)
        self.assertNotIsInstance(e.exception, TargetNotUnderstood)

    def test_a_target_that_cannot_be_encoded_is_refused_before_sending(self):
        ctl = self.start(lambda a, c: a.reply(verdict_for(c)))
        for bad in ((0.6, float("nan"), 0.9), (0.6, 1e39, 0.9)):
            with self.assertRaises(ValueError):
                ctl.classify(5, POSE0, target=bad)
        with self.assertRaises(ValueError):
            ctl.classify(5, POSE0, target=(0.6, 0.0))
        self.assertEqual(self.agent.classifies, [])


class LinkEvents(Harness):
    def test_an_agent_reboot_mid_classify(self):
        state = {"n": 0}

        def agent(a, c):
            state["n"] += 1
            if state["n"] == 1:
                a.reboot(0xB007)
            else:
                a.reply(verdict_for(c))

        ctl = self.start(agent)
        old = ctl.agent_nonce
        with self.assertLogs("pepper_link", "WARNING") as logs:
            with self.assertRaises(AgentRebooted) as e:
                ctl.classify(8, POSE0)
        self.assertIn(f"agent rebooted ({old:016x} -> 000000000000b007)", logs.output[0])
        self.assertEqual((e.exception.old_nonce, e.exception.new_nonce), (old, 0xB007))
        v = ctl.classify(8, POSE0)
        self.assertEqual(v.seq, 2)  # our numbering goes on
        self.assertEqual(ctl.stats()["agent_reboots"], 1)

    def test_a_hang_up_raises_link_reset_and_the_port_is_reopened(self):
        state = {"n": 0}

        def agent(a, c):
            state["n"] += 1
            if state["n"] == 1:
                self.ctl_end.hang_up(0.3)
            else:
                a.reply(verdict_for(c))

        ctl = self.start(agent)
        with self.assertLogs("pepper_link", "WARNING") as logs:
            with self.assertRaises(LinkReset):
                ctl.classify(8, POSE0)
        self.assertTrue(any("link reopened: controller-end" in line for line in logs.output), logs.output)
        v = ctl.classify(8, POSE0)
        self.assertEqual(v.seq, 2)
        s = ctl.stats()
        self.assertEqual(s["reconnects"], 1)
        self.assertGreaterEqual(self.ctl_end.opens, 1)

    def test_a_move_for_a_classify_abandoned_by_a_reset_is_refused(self):
        # The agent goes on with classify 1 after the link reset that failed
        # it here; its MoveTo comes while the controller presents the pepper
        # again (classify 2). It must not move the arm for classify 2.
        got = {}

        def agent(a, c):
            if c.seq == 1:
                self.ctl_end.hang_up(0.2)
                time.sleep(0.5)  # the controller has reopened and sent classify 2
                got["orphan"] = a.move(4, TARGET)[1]
                a.reply(verdict_for(c, (0,), degraded=True))
            else:
                got["current"] = a.move(4, TARGET)[1]
                a.reply(verdict_for(c, (0, 4)))

        ctl = self.start(agent)
        with self.assertLogs("pepper_link", "WARNING"):
            with self.assertRaises(LinkReset):
                ctl.classify(8, POSE0)
        v = ctl.classify(8, POSE0)
        self.assertEqual((v.seq, v.viewpoints), (2, (0, 4)))
        self.assertEqual((got["orphan"].code, got["orphan"].text), (2, "classify 1 abandoned"))
        self.assertIsInstance(got["current"], Arrived)
        self.assertEqual(len(self.moves), 1)
        self.assertEqual(ctl.stats()["orphan_moves_refused"], 1)

    def test_no_agent_is_unavailable(self):
        ctl_end, _ = pipe()
        ctl = Controller(ctl_end, lambda vp, t: t, ready_timeout=0.3)
        self.addCleanup(ctl.close)
        with self.assertRaises(AgentUnavailable) as e:
            ctl.classify(1, POSE0)
        self.assertIsNone(e.exception.seq)
        self.assertIn("no heartbeat", str(e.exception))

    def test_heartbeats_every_half_second_echo_the_agent(self):
        t0 = time.monotonic()
        self.start(lambda a, c: None)
        time.sleep(1.2)
        elapsed = time.monotonic() - t0
        hbs = [m for m in self.agent.received if isinstance(m, Heartbeat)]
        self.assertEqual({h.nonce for h in hbs}, {self.ctl.nonce})
        self.assertTrue(all(h.peer_nonce == self.agent.ep.nonce for h in hbs[1:]))
        counts = [h.count for h in hbs]
        self.assertEqual(counts, list(range(len(counts))))
        # The first at once, one echoing the agent at once, then one per 500 ms.
        periodic = int(elapsed / 0.5)
        self.assertTrue(1 + periodic <= len(hbs) <= 2 + periodic, (counts, elapsed))
        self.assertIsInstance(self.agent.received[0], Heartbeat)

    def test_closing_fails_the_pending_classify(self):
        ctl = self.start(lambda a, c: None)
        threading.Timer(0.2, ctl.close).start()
        with self.assertRaises(ControllerClosed):
            ctl.classify(1, POSE0)

    def test_bad_arguments_are_refused_before_sending(self):
        ctl = self.start(lambda a, c: None)
        with self.assertRaises(ValueError):
            ctl.classify(1, Pose((0, 0, 0), (0, 0, 0, 0)))
        with self.assertRaises(ValueError):
            ctl.classify(-1, POSE0)
        with self.assertRaises(TypeError):
            ctl.classify(1, (0, 0, 0))
        self.assertEqual(self.agent.classifies, [])


if __name__ == "__main__":
    unittest.main()
