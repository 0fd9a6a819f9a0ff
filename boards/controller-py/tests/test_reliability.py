"""Sections 3 and 5 of the spec on a fake clock: sequence numbers, acks and
resends, the reply cache, heartbeats, nonces, reboots and reconnects."""

import unittest

from pepper_link.messages import Ack, Arrived, Classify, ErrorReport, Heartbeat, MoveTo, Pose, Verdict
from pepper_link.reliability import (
    LINK_RESET,
    NO_ACK,
    NO_REPLY,
    PEER_REBOOTED,
    REFUSED,
    DedupTable,
    Endpoint,
    HeartbeatSender,
    LateReply,
    NoticeReceived,
    Outbox,
    PeerDown,
    PeerRebooted,
    PeerUp,
    ReplyReceived,
    RequestFailed,
    RequestReceived,
    RetryPolicy,
    SeqAllocator,
    fresh_nonce,
)

P = Pose.identity()
CTL, AGENT = 0x1111, 0x2222


def classify(pid=7):
    return lambda s: Classify(s, pid, P)


def move(vp=2):
    return lambda s: MoveTo(s, vp, P)


def verdict(seq, pid=7):
    return Verdict(seq, pid, True, 0.75, (0,), 0.01, 0.001, False)


class Pieces(unittest.TestCase):
    def test_sequence_numbers_skip_zero(self):
        s = SeqAllocator()
        self.assertEqual((s.allocate(), s.allocate()), (1, 2))
        s = SeqAllocator(2**32 - 1)
        self.assertEqual((s.allocate(), s.allocate()), (2**32 - 1, 1))
        self.assertEqual(SeqAllocator(0).allocate(), 1)

    def test_outbox_resends_the_same_request_then_gives_up(self):
        o = Outbox(RetryPolicy(ack_timeout=0.125, max_sends=3))
        m = MoveTo(9, 1, P)
        o.track(m, 5.0, 0.0)
        self.assertEqual(o.poll(0.0625), ([], []))
        self.assertEqual(o.poll(0.125), ([m], []))
        self.assertEqual(o.poll(0.25), ([m], []))
        self.assertEqual(o.sends(9), 3)
        self.assertEqual(o.poll(0.375), ([], [(m, NO_ACK)]))
        self.assertEqual(len(o), 0)
        with self.assertRaises(ValueError):
            o.track(Ack(1), 1.0, 0.0)

    def test_outbox_waits_for_the_reply_after_the_ack(self):
        o = Outbox(RetryPolicy(ack_timeout=0.125, max_sends=2))
        m = MoveTo(4, 1, P)
        o.track(m, 2.0, 0.0)
        self.assertTrue(o.on_ack(4, 0.0625))
        self.assertFalse(o.on_ack(5, 0.0625))
        self.assertEqual(o.next_deadline(), 2.0625)
        self.assertEqual(o.poll(0.5), ([], []))  # acked: no resend at the ack timeout
        self.assertEqual(o.poll(2.0625), ([m], []))  # the reply is late: 2nd send
        self.assertTrue(o.on_ack(4, 2.125))
        self.assertEqual(o.poll(4.0), ([], []))
        self.assertEqual(o.poll(4.125), ([], [(m, NO_REPLY)]))
        o.track(m, 2.0, 0.0)
        self.assertEqual(o.on_reply(4), m)
        self.assertIsNone(o.on_reply(4))

    def test_reply_cache(self):
        d = DedupTable(2)
        a = Arrived(1, P)
        self.assertEqual(d.check("MoveTo", 1), "new")
        self.assertEqual(d.check("MoveTo", 1), "in_progress")
        d.complete("MoveTo", 1, a)
        self.assertEqual(d.check("MoveTo", 1), a)
        # Another kind with the same number is a new request.
        self.assertEqual(d.check("Classify", 1), "new")
        self.assertEqual(d.check("MoveTo", 2), "new")
        self.assertEqual(d.check("MoveTo", 3), "new")  # forgets 1 and Classify 1
        # 1 is 2 behind the newest MoveTo, 3: outside a window of 2.
        self.assertEqual(d.check("MoveTo", 1), "too_old")
        d.clear()
        self.assertEqual(d.check("MoveTo", 3), "new")

    def test_the_cache_remembers_32_by_default(self):
        d = DedupTable()
        for s in range(1, 33):
            self.assertEqual(d.check("MoveTo", s), "new")
            d.complete("MoveTo", s, Arrived(s, P))
        self.assertEqual(d.check("MoveTo", 1), Arrived(1, P))
        self.assertEqual(d.check("MoveTo", 33), "new")  # forgets 1 (a look-up does not refresh it)
        self.assertEqual(d.check("MoveTo", 2), Arrived(2, P))
        self.assertEqual(d.check("MoveTo", 1), "too_old")
        # Out of order inside the window is new; the wrap skips 0.
        d = DedupTable(4)
        self.assertEqual(d.check("MoveTo", 6), "new")
        self.assertEqual(d.check("MoveTo", 5), "new")
        d = DedupTable(4)
        for s in (0xFFFFFFFF, 1, 2):
            self.assertEqual(d.check("MoveTo", s), "new")
        self.assertEqual(d.check("MoveTo", 0xFFFFFFFF - 5), "too_old")

    def test_heartbeat_schedule_and_count(self):
        h = HeartbeatSender(5, 0.5, 0.0)
        self.assertEqual(h.due(0.0, None), Heartbeat(5, 0, 0))
        self.assertIsNone(h.due(0.49, 9))
        self.assertEqual(h.due(0.5, 9), Heartbeat(5, 9, 1))
        h.count = 2**32 - 1
        h.due(1.0, 9)
        self.assertEqual(h.count, 0)

    def test_nonces_are_non_zero_and_differ(self):
        n = {fresh_nonce() for _ in range(100)}
        self.assertEqual(len(n), 100)
        self.assertNotIn(0, n)
        self.assertTrue(all(0 < x < 2**64 for x in n))


class Pair:
    """Two endpoints and a wire between them, on a fake clock."""

    def __init__(self):
        self.t = 0.0
        self.ctl = Endpoint(CTL, 0.0)
        self.agent = Endpoint(AGENT, 0.0)
        self.events = {CTL: [], AGENT: []}
        self.wire = []  # (to, msg)
        self.drop = lambda to, msg: False

    def _out(self, src, msgs):
        dst = AGENT if src is self.ctl else CTL
        for m in msgs:
            if not self.drop(dst, m):
                self.wire.append((dst, m))

    def deliver(self):
        while self.wire:
            dst, m = self.wire.pop(0)
            ep = self.agent if dst == AGENT else self.ctl
            out, ev = ep.receive(m, self.t)
            self.events[dst] += ev
            self._out(ep, out)

    def step(self, dt):
        self.t += dt
        for ep in (self.ctl, self.agent):
            out, ev = ep.poll(self.t)
            self.events[ep.nonce] += ev
            self._out(ep, out)
        self.deliver()

    def run(self, seconds, dt=0.01):
        for _ in range(int(round(seconds / dt))):
            self.step(dt)

    def request(self, ep, make, timeout=5.0):
        seq, out = ep.request(make, timeout, self.t)
        self._out(ep, out)
        self.deliver()
        return seq

    def reply(self, ep, msg):
        self._out(ep, ep.reply(msg))
        self.deliver()

    def take(self, nonce, kind):
        got = [e for e in self.events[nonce] if isinstance(e, kind)]
        self.events[nonce] = [e for e in self.events[nonce] if not isinstance(e, kind)]
        return got


class Conversation(unittest.TestCase):
    def synced(self):
        p = Pair()
        p.step(0.0)
        p.run(0.1)
        self.assertTrue(p.ctl.ready and p.agent.ready)
        self.assertEqual(p.take(CTL, PeerUp), [PeerUp(AGENT)])
        return p

    def test_heartbeats_synchronise_within_one_round_trip(self):
        p = Pair()
        p.step(0.0)  # both send their first heartbeat (peer nonce 0) ...
        self.assertEqual(p.ctl.peer_nonce, AGENT)
        # ... and, learning the peer's nonce, at once one that echoes it.
        self.assertTrue(p.ctl.synced and p.agent.synced)
        self.assertEqual(p.ctl.heartbeat.count, 2)

    def test_a_request_before_synchronisation_is_ignored_then_resent(self):
        p = Pair()
        # The agent has not heard the controller yet: the classify is ignored.
        p.drop = lambda to, m: to == AGENT and isinstance(m, Heartbeat)
        p.step(0.0)
        seq = p.request(p.ctl, classify())
        self.assertEqual(p.agent.stats.unsynced, 1)
        self.assertEqual(p.take(AGENT, RequestReceived), [])
        p.drop = lambda to, m: False
        p.run(0.3)  # the resend at 250 ms is ignored too: no heartbeat got through
        self.assertEqual(p.take(AGENT, RequestReceived), [])
        self.assertEqual(p.agent.stats.unsynced, 2)
        # The heartbeat at 500 ms goes out before the resend due then: executed.
        p.run(0.25)
        self.assertEqual(p.take(AGENT, RequestReceived), [RequestReceived(Classify(seq, 7, P))])
        self.assertEqual(p.ctl.stats.resends, 2)
        self.assertEqual(p.ctl.outbox.pending[0].acked, True)

    def test_classify_with_one_move(self):
        p = self.synced()
        c = p.request(p.ctl, classify())
        self.assertEqual(p.ctl.outbox.pending[0].acked, True)
        m = p.request(p.agent, move(3), timeout=2.0)
        self.assertEqual(p.take(CTL, RequestReceived), [RequestReceived(MoveTo(m, 3, P))])
        p.reply(p.ctl, Arrived(m, P))
        self.assertEqual(p.take(AGENT, ReplyReceived), [ReplyReceived(MoveTo(m, 3, P), Arrived(m, P))])
        p.reply(p.agent, verdict(c))
        self.assertEqual(p.take(CTL, ReplyReceived), [ReplyReceived(Classify(c, 7, P), verdict(c))])
        self.assertEqual(len(p.ctl.outbox), 0)
        # Numbering is per side: both started at 1.
        self.assertEqual((c, m), (1, 1))

    def test_copies_are_acked_and_answered_from_the_cache(self):
        p = self.synced()
        m = p.request(p.agent, move())
        self.assertEqual(len(p.take(CTL, RequestReceived)), 1)
        # Copies while the move is in progress: acknowledged only.
        for _ in range(3):
            p._out(p.agent, [MoveTo(m, 2, P)])
            p.deliver()
        self.assertEqual(p.take(CTL, RequestReceived), [])
        self.assertEqual(p.ctl.stats.duplicates, 3)
        p.reply(p.ctl, Arrived(m, P))
        # The Arrived is lost; the agent resends its MoveTo and gets it back.
        sent = []
        p.drop = lambda to, msg: sent.append(msg) and False  # records, drops nothing
        p._out(p.agent, [MoveTo(m, 2, P)])
        p.deliver()
        self.assertIn(Ack(m), sent)
        self.assertIn(Arrived(m, P), sent)
        self.assertEqual(p.ctl.stats.replies_resent, 1)
        self.assertEqual(p.take(CTL, RequestReceived), [])

    def test_lost_acks_cause_resends_with_the_same_number(self):
        p = self.synced()
        p.drop = lambda to, m: isinstance(m, Ack)
        c = p.request(p.ctl, classify(), timeout=5.0)
        p.run(0.8)
        self.assertEqual(p.ctl.outbox.sends(c), 4)
        self.assertEqual(len(p.take(AGENT, RequestReceived)), 1)  # executed once
        p.run(0.3)
        self.assertEqual(p.take(CTL, RequestFailed), [RequestFailed(Classify(c, 7, P), NO_ACK)])

    def test_no_reply_after_max_sends(self):
        p = self.synced()
        c = p.request(p.ctl, classify(), timeout=1.0)
        p.run(3.9)
        self.assertEqual(p.take(CTL, RequestFailed), [])
        p.run(0.2)
        self.assertEqual(p.take(CTL, RequestFailed), [RequestFailed(Classify(c, 7, P), NO_REPLY)])
        self.assertEqual(p.ctl.stats.resends, 3)

    def test_an_error_reply_refuses_the_request(self):
        p = self.synced()
        c = p.request(p.ctl, classify())
        e = ErrorReport(c, 5, "no pepper")
        p.reply(p.agent, e)
        self.assertEqual(p.take(CTL, RequestFailed), [RequestFailed(Classify(c, 7, P), REFUSED, e)])
        # A notice (no seq) is an event of its own.
        p._out(p.agent, [ErrorReport(None, 4, "no depth")])
        p.deliver()
        self.assertEqual(p.take(CTL, NoticeReceived), [NoticeReceived(ErrorReport(None, 4, "no depth"))])

    def test_replies_of_the_wrong_kind_or_number_are_ignored(self):
        p = self.synced()
        c = p.request(p.ctl, classify())
        p._out(p.agent, [Arrived(c, P), Verdict(c + 5, 7, True, 1.0, (0,), 0, 0, False), Ack(99)])
        p.deliver()
        self.assertEqual(p.take(CTL, ReplyReceived), [])
        self.assertEqual((p.ctl.stats.mismatched, p.ctl.stats.stale), (1, 2))
        # The reply to a request that is not pending is reported as late.
        self.assertEqual(p.take(CTL, LateReply), [LateReply(Verdict(c + 5, 7, True, 1.0, (0,), 0, 0, False))])
        self.assertEqual(len(p.ctl.outbox), 1)

    def test_peer_down_after_three_silent_intervals_and_up_again(self):
        p = self.synced()
        # The last agent heartbeat came at t = 0; silence from t = 0.1 on.
        p.drop = lambda to, m: to == CTL
        p.run(1.35)
        self.assertEqual(p.take(CTL, PeerDown), [])
        p.run(0.1)
        self.assertEqual(p.take(CTL, PeerDown), [PeerDown()])
        self.assertFalse(p.ctl.ready)
        p.drop = lambda to, m: False
        p.run(0.6)
        self.assertEqual(p.take(CTL, PeerUp), [PeerUp(AGENT)])
        self.assertEqual(p.take(CTL, PeerRebooted), [])
        self.assertTrue(p.ctl.ready)

    def test_an_agent_reboot_fails_pending_requests_and_clears_the_cache(self):
        p = self.synced()
        c = p.request(p.ctl, classify())
        m = p.request(p.agent, move())
        self.assertEqual(len(p.take(CTL, RequestReceived)), 1)
        p.reply(p.ctl, Arrived(m, P))
        self.assertEqual(len(p.ctl.dedup), 1)
        # The agent restarts with a new nonce: its numbering restarts at 1.
        p.agent = Endpoint(0x3333, p.t)
        p.events[0x3333] = []
        p.step(0.0)
        failed = p.take(CTL, RequestFailed)
        self.assertEqual(failed, [RequestFailed(Classify(c, 7, P), PEER_REBOOTED)])
        self.assertEqual(p.take(CTL, PeerRebooted), [PeerRebooted(AGENT, 0x3333)])
        self.assertEqual(len(p.ctl.dedup), 0)
        self.assertEqual(p.ctl.stats.peer_reboots, 1)
        # The new boot's move 1 is a new request, executed.
        p.run(0.05)
        m2 = p.request(p.agent, move(4))
        self.assertEqual(m2, 1)
        self.assertEqual(p.take(CTL, RequestReceived), [RequestReceived(MoveTo(1, 4, P))])

    def test_a_reconnect_fails_pending_requests_and_numbering_continues(self):
        p = self.synced()
        c = p.request(p.ctl, classify())
        out, ev = p.ctl.reconnected(p.t)
        self.assertEqual(ev, [RequestFailed(Classify(c, 7, P), LINK_RESET)])
        self.assertTrue(any(isinstance(m, Heartbeat) for m in out))
        self.assertEqual(p.request(p.ctl, classify()), c + 1)

    def test_a_request_of_an_earlier_boot_is_never_executed(self):
        # The agent sent MoveTo 1 to the controller's old boot; the controller
        # reboots and receives a copy before the agent echoes its new nonce.
        p = self.synced()
        p.ctl = Endpoint(0x4444, p.t)
        p.events[0x4444] = []
        out, ev = p.ctl.receive(MoveTo(1, 2, P), p.t)
        self.assertEqual((out, ev), ([], []))
        self.assertEqual(p.ctl.stats.unsynced, 1)
        # An agent heartbeat that still echoes the old nonce does not sync it.
        out, ev = p.ctl.receive(Heartbeat(AGENT, CTL, 9), p.t)
        self.assertFalse(p.ctl.synced)
        self.assertEqual(p.ctl.receive(MoveTo(1, 2, P), p.t), ([], []))


if __name__ == "__main__":
    unittest.main()
