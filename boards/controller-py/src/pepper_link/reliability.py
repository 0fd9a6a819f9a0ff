"""Reliability without I/O (docs/protocol.md, sections 3 and 5): sequence
numbers, acknowledgements and resends, the reply cache, heartbeats, boot
nonces and reboots.

:class:`Endpoint` is a state machine driven with explicit times (seconds of
a monotonic clock): hand it what arrived (:meth:`Endpoint.receive`) and ask
it what is due (:meth:`Endpoint.poll`); it returns the messages to send and
the events for the application. :class:`pepper_link.Controller` drives one
over a serial port; the tests drive it on a fake clock.
"""

from __future__ import annotations

import os
from collections import deque
from dataclasses import dataclass
from typing import Deque, Dict, List, Optional, Tuple, Union

from .messages import (
    Ack,
    Arrived,
    Classify,
    ErrorReport,
    Heartbeat,
    Message,
    MoveTo,
    Verdict,
    request_seq,
    reply_seq,
)

__all__ = [
    "RetryPolicy",
    "HeartbeatConfig",
    "SeqAllocator",
    "Outbox",
    "DedupTable",
    "PeerMonitor",
    "HeartbeatSender",
    "Endpoint",
    "EndpointStats",
    "fresh_nonce",
    "RequestReceived",
    "ReplyReceived",
    "RequestFailed",
    "LateReply",
    "NoticeReceived",
    "PeerUp",
    "PeerDown",
    "PeerRebooted",
    "Event",
    "NO_ACK",
    "NO_REPLY",
    "REFUSED",
    "PEER_REBOOTED",
    "LINK_RESET",
]

U32_MAX = 0xFFFF_FFFF


def fresh_nonce() -> int:
    """A random non-zero 64-bit boot nonce (from the OS's random source)."""
    while True:
        n = int.from_bytes(os.urandom(8), "little")
        if n:
            return n


@dataclass(frozen=True)
class RetryPolicy:
    """When to resend a request of ours and when to give up (section 3)."""

    ack_timeout: float = 0.25
    """Seconds to wait for an Ack before resending (spec default 250 ms)."""
    max_sends: int = 4
    """Sends of one request at most, the first included (spec default 4)."""

    def __post_init__(self) -> None:
        if not (self.ack_timeout > 0):
            raise ValueError(f"ack_timeout {self.ack_timeout} s must be > 0")
        if self.max_sends < 1:
            raise ValueError(f"max_sends {self.max_sends} must be >= 1")


@dataclass(frozen=True)
class HeartbeatConfig:
    """Heartbeat timing (section 5)."""

    interval: float = 0.5
    """Seconds between heartbeats, ours and (expected) the peer's."""
    miss_limit: int = 3
    """The peer is down after this many intervals without a heartbeat."""

    def __post_init__(self) -> None:
        if not (self.interval > 0):
            raise ValueError(f"heartbeat interval {self.interval} s must be > 0")
        if self.miss_limit < 1:
            raise ValueError(f"miss_limit {self.miss_limit} must be >= 1")


class SeqAllocator:
    """Request numbers 1, 2, 3, ... wrapping from 2**32 - 1 to 1 (0 is never used)."""

    def __init__(self, first: int = 1):
        self.next = first if 1 <= first <= U32_MAX else 1

    def allocate(self) -> int:
        """The next number."""
        n = self.next
        self.next = 1 if n == U32_MAX else n + 1
        return n


# Why a request of ours failed.
NO_ACK = "no_ack"
"""No acknowledgement after ``max_sends`` sends."""
NO_REPLY = "no_reply"
"""Acknowledged, but no reply after ``max_sends`` sends."""
REFUSED = "refused"
"""The peer answered with an ErrorReport (in :attr:`RequestFailed.error`)."""
PEER_REBOOTED = "peer_rebooted"
"""The peer rebooted (new nonce); the request is not replayed."""
LINK_RESET = "link_reset"
"""The link was reconnected; the request is not replayed."""


@dataclass
class _Pending:
    seq: int
    request: Message
    sends: int
    acked: bool
    deadline: float
    reply_timeout: float
    first_sent: float


class Outbox:
    """Our requests awaiting acknowledgement or reply.

    A request is resent with the same number when no Ack came within
    ``ack_timeout``, and again when an Ack came but no reply within its
    ``reply_timeout``; after ``max_sends`` sends it fails (``NO_ACK`` if the
    last send was not acknowledged, else ``NO_REPLY``)."""

    def __init__(self, policy: RetryPolicy):
        self.policy = policy
        self.pending: List[_Pending] = []

    def track(self, request: Message, reply_timeout: float, now: float) -> None:
        """Tracks ``request``, just sent for the first time at ``now``."""
        seq = request_seq(request)
        if seq is None:
            raise ValueError(f"not a request: {request!r}")
        self.pending = [p for p in self.pending if p.seq != seq]
        self.pending.append(
            _Pending(seq, request, 1, False, now + self.policy.ack_timeout, reply_timeout, now)
        )

    def on_ack(self, seq: int, now: float) -> bool:
        """An Ack of ``seq`` arrived; ``False`` when it was not pending."""
        for p in self.pending:
            if p.seq == seq:
                if not p.acked:
                    p.acked = True
                    p.deadline = now + p.reply_timeout
                return True
        return False

    def find(self, seq: int) -> Optional[Message]:
        """The pending request numbered ``seq``."""
        for p in self.pending:
            if p.seq == seq:
                return p.request
        return None

    def on_reply(self, seq: int) -> Optional[Message]:
        """The reply to ``seq`` arrived: returns the request (now done), or
        ``None`` for a stale or repeated reply."""
        for i, p in enumerate(self.pending):
            if p.seq == seq:
                del self.pending[i]
                return p.request
        return None

    def poll(self, now: float) -> Tuple[List[Message], List[Tuple[Message, str]]]:
        """Requests to resend now, and requests that failed now (with why)."""
        resend: List[Message] = []
        failed: List[Tuple[Message, str]] = []
        keep: List[_Pending] = []
        for p in self.pending:
            if p.deadline > now:
                keep.append(p)
            elif p.sends >= self.policy.max_sends:
                failed.append((p.request, NO_REPLY if p.acked else NO_ACK))
            else:
                p.sends += 1
                p.acked = False
                p.deadline = now + self.policy.ack_timeout
                resend.append(p.request)
                keep.append(p)
        self.pending = keep
        return resend, failed

    def next_deadline(self) -> Optional[float]:
        """The earliest resend or give-up time."""
        return min((p.deadline for p in self.pending), default=None)

    def abandon_all(self) -> List[Message]:
        """Drops every pending request (not to be replayed), oldest first."""
        out = [p.request for p in sorted(self.pending, key=lambda p: p.first_sent)]
        self.pending = []
        return out

    def sends(self, seq: int) -> Optional[int]:
        """How often request ``seq`` was sent, if pending."""
        for p in self.pending:
            if p.seq == seq:
                return p.sends
        return None

    def __len__(self) -> int:
        return len(self.pending)


_IN_PROGRESS = object()


def behind(newest: int, seq: int) -> Optional[int]:
    """How far ``seq`` lies behind ``newest`` in serial arithmetic modulo 2**32
    (numbering wraps from 2**32 - 1 to 1, skipping 0): ``d >= 1`` when older,
    ``None`` when the same or newer."""
    d = (newest - seq) & 0xFFFFFFFF
    if seq > newest:
        d = (d - 1) & 0xFFFFFFFF
    return d if 0 < d < 1 << 31 else None


class DedupTable:
    """The reply cache: the last ``capacity`` requests received from the peer
    and their replies, keyed by request kind (``"Classify"``, ``"MoveTo"``)
    and number (section 3.1). A number ``capacity`` or more below the newest
    of its kind that is no longer remembered is *too old*: acknowledged,
    never executed again."""

    def __init__(self, capacity: int = 32):
        self.capacity = max(1, capacity)
        self.entries: Deque[List[object]] = deque()
        self.newest: Dict[str, int] = {}

    def check(self, kind: str, seq: int) -> Union[str, Message]:
        """``"new"`` (execute it; now recorded as in progress), ``"in_progress"``
        (acknowledge only), ``"too_old"`` (acknowledge only), or the cached
        reply (acknowledge and send it again)."""
        for e in self.entries:
            if e[0] == kind and e[1] == seq:
                return "in_progress" if e[2] is _IN_PROGRESS else e[2]  # type: ignore[return-value]
        newest = self.newest.get(kind)
        d = behind(newest, seq) if newest is not None else None
        if d is not None and d >= self.capacity:
            return "too_old"
        if d is None:
            self.newest[kind] = seq
        self._remember(kind, seq, _IN_PROGRESS)
        return "new"

    def complete(self, kind: str, seq: int, reply: Message) -> None:
        """Records the reply to request (``kind``, ``seq``) (recording it if it
        was forgotten)."""
        for e in self.entries:
            if e[0] == kind and e[1] == seq:
                e[2] = reply
                return
        self._remember(kind, seq, reply)

    def in_progress_kind(self, seq: int) -> Optional[str]:
        """The kind of the newest unanswered request numbered ``seq``."""
        for e in reversed(self.entries):
            if e[1] == seq and e[2] is _IN_PROGRESS:
                return e[0]  # type: ignore[return-value]
        return None

    def clear(self) -> None:
        """Forgets everything (the peer rebooted: its numbers restart at 1)."""
        self.entries.clear()
        self.newest.clear()

    def _remember(self, kind: str, seq: int, reply: object) -> None:
        if len(self.entries) == self.capacity:
            self.entries.popleft()
        self.entries.append([kind, seq, reply])

    def __len__(self) -> int:
        return len(self.entries)


class PeerMonitor:
    """Tracks the peer's heartbeats: up, down after ``miss_limit`` silent
    intervals, rebooted when its nonce changes."""

    def __init__(self, cfg: HeartbeatConfig):
        self.cfg = cfg
        self.nonce: Optional[int] = None
        self.last: Optional[float] = None
        self.up = False

    def on_heartbeat(self, hb: Heartbeat, now: float) -> Optional[Tuple[str, int, int]]:
        """``("up", nonce, nonce)``, ``("rebooted", old, new)`` or ``None``."""
        self.last = now
        was_up, self.up = self.up, True
        old, self.nonce = self.nonce, hb.nonce
        if old is not None and old != hb.nonce:
            return ("rebooted", old, hb.nonce)
        if not was_up:
            return ("up", hb.nonce, hb.nonce)
        return None

    def deadline(self) -> Optional[float]:
        """When the peer will be declared down if silent (while it is up)."""
        if self.up and self.last is not None:
            return self.last + self.cfg.interval * self.cfg.miss_limit
        return None

    def poll(self, now: float) -> bool:
        """``True`` once, when the peer has just been silent too long."""
        d = self.deadline()
        if d is not None and now >= d:
            self.up = False
            return True
        return False

    def restart_clock(self, now: float) -> None:
        """Restarts the silence clock (after a reconnect), keeping the nonce."""
        if self.up:
            self.last = now


class HeartbeatSender:
    """Our heartbeats: the first at once, then every ``interval``."""

    def __init__(self, nonce: int, interval: float, now: float):
        self.nonce = nonce
        self.count = 0
        self.interval = interval
        self.next = now

    def due(self, now: float, peer_nonce: Optional[int]) -> Optional[Heartbeat]:
        """The heartbeat to send now, if one is due."""
        if now < self.next:
            return None
        self.next = now + self.interval
        hb = Heartbeat(self.nonce, peer_nonce or 0, self.count)
        self.count = (self.count + 1) & U32_MAX
        return hb

    def send_now(self, now: float) -> None:
        """Makes the next heartbeat due at once."""
        self.next = now


# ---------------------------------------------------------------- events


@dataclass(frozen=True)
class RequestReceived:
    """A new request from the peer, already acknowledged: answer it with
    :meth:`Endpoint.reply`. Copies of it are handled by the endpoint."""

    request: Message


@dataclass(frozen=True)
class ReplyReceived:
    """The reply (Verdict or Arrived) to a request of ours."""

    request: Message
    reply: Message


@dataclass(frozen=True)
class RequestFailed:
    """A request of ours failed and will not be sent again. ``reason`` is
    one of ``NO_ACK``, ``NO_REPLY``, ``REFUSED`` (``error`` is the peer's
    ErrorReport), ``PEER_REBOOTED``, ``LINK_RESET``."""

    request: Message
    reason: str
    error: Optional[ErrorReport] = None


@dataclass(frozen=True)
class LateReply:
    """A reply to a request that is not pending (it already failed, or was
    answered): not for the application's waiting call, but it tells that the
    peer has finished with that request."""

    reply: Message


@dataclass(frozen=True)
class NoticeReceived:
    """An ErrorReport with no ``seq``: a notice from the peer."""

    error: ErrorReport


@dataclass(frozen=True)
class PeerUp:
    """The peer's first heartbeat, or heartbeats again after :class:`PeerDown`."""

    nonce: int


@dataclass(frozen=True)
class PeerDown:
    """The peer missed ``miss_limit`` heartbeats (its state is kept)."""


@dataclass(frozen=True)
class PeerRebooted:
    """The peer's nonce changed: it restarted. Its pending requests were
    failed (``PEER_REBOOTED``) just before this event and the reply cache
    for its numbers was cleared."""

    old: int
    new: int


Event = Union[
    RequestReceived, ReplyReceived, RequestFailed, LateReply, NoticeReceived, PeerUp, PeerDown, PeerRebooted
]


@dataclass
class EndpointStats:
    """Counters of an :class:`Endpoint`."""

    resends: int = 0
    """Resends of our requests."""
    duplicates: int = 0
    """Copies of peer requests acknowledged again, not executed."""
    replies_resent: int = 0
    """Cached replies sent again for such copies."""
    stale: int = 0
    """Acks and replies for requests that were not pending (late or repeated)."""
    mismatched: int = 0
    """Replies of the wrong kind for the pending request (ignored)."""
    unsynced: int = 0
    """Requests ignored, unacknowledged, because the peer had not echoed our nonce."""
    refused_numbers: int = 0
    """Requests never executed for their number: 0 (not acknowledged), or too
    old for the reply cache's window (acknowledged)."""
    peer_reboots: int = 0
    """Peer nonce changes seen."""


def _answers(reply: Message, request: Message) -> bool:
    """Whether ``reply`` is a reply of the right kind for ``request``."""
    if isinstance(reply, ErrorReport):
        return True
    if isinstance(request, Classify):
        return isinstance(reply, Verdict)
    if isinstance(request, MoveTo):
        return isinstance(reply, Arrived)
    return False


class Endpoint:
    """One side of the conversation, without I/O.

    Every method that can produce traffic returns ``(messages, events)``:
    send the messages in order, then handle the events. Call :meth:`poll`
    at :meth:`next_deadline` at the latest, and :meth:`receive` for each
    decoded message."""

    def __init__(
        self,
        nonce: int,
        now: float,
        retry: RetryPolicy = RetryPolicy(),
        heartbeat: HeartbeatConfig = HeartbeatConfig(),
        dedup_capacity: int = 32,
    ):
        if not 1 <= nonce <= 0xFFFF_FFFF_FFFF_FFFF:
            raise ValueError(f"boot nonce {nonce} must be a non-zero 64-bit number")
        self.nonce = nonce
        self.retry = retry
        self.heartbeat_cfg = heartbeat
        self.seq = SeqAllocator()
        self.outbox = Outbox(retry)
        self.dedup = DedupTable(dedup_capacity)
        self.peer = PeerMonitor(heartbeat)
        self.heartbeat = HeartbeatSender(nonce, heartbeat.interval, now)
        self.synced = False
        self.stats = EndpointStats()

    # -- what the application calls

    def request(self, make, reply_timeout: float, now: float) -> Tuple[int, List[Message]]:
        """Numbers and sends a request: ``make(seq)`` builds the message.
        Returns its number and what to send (a due heartbeat first)."""
        out: List[Message] = []
        self._due_heartbeat(now, out)
        seq = self.seq.allocate()
        msg = make(seq)
        if request_seq(msg) != seq:
            raise ValueError(f"make({seq}) must build a request numbered {seq}: {msg!r}")
        self.outbox.track(msg, reply_timeout, now)
        out.append(msg)
        return seq, out

    def reply(self, reply: Message) -> List[Message]:
        """The reply to a peer's request (cached for its copies) to send."""
        seq = reply_seq(reply)
        if seq is None:
            raise ValueError(f"not a reply to a request: {reply!r}")
        if isinstance(reply, Arrived):
            kind = "MoveTo"
        elif isinstance(reply, Verdict):
            kind = "Classify"
        else:
            kind = self.dedup.in_progress_kind(seq) or "MoveTo"
        self.dedup.complete(kind, seq, reply)
        return [reply]

    def reconnected(self, now: float) -> Tuple[List[Message], List[Event]]:
        """After the link was reopened: pending requests fail (``LINK_RESET``,
        not replayed), a heartbeat goes out at once, the peer's silence clock
        restarts; numbering continues."""
        events: List[Event] = [RequestFailed(r, LINK_RESET) for r in self.outbox.abandon_all()]
        self.heartbeat.send_now(now)
        self.peer.restart_clock(now)
        out: List[Message] = []
        self._due_heartbeat(now, out)
        return out, events

    def poll(self, now: float) -> Tuple[List[Message], List[Event]]:
        """Heartbeats, resends and failures due at ``now``."""
        out: List[Message] = []
        events: List[Event] = []
        self._due_heartbeat(now, out)
        resend, failed = self.outbox.poll(now)
        self.stats.resends += len(resend)
        out.extend(resend)
        events.extend(RequestFailed(r, why) for r, why in failed)
        if self.peer.poll(now):
            events.append(PeerDown())
        return out, events

    def next_deadline(self) -> float:
        """When :meth:`poll` has something to do next."""
        d = self.heartbeat.next
        for other in (self.outbox.next_deadline(), self.peer.deadline()):
            if other is not None and other < d:
                d = other
        return d

    def receive(self, msg: Message, now: float) -> Tuple[List[Message], List[Event]]:
        """Handles one decoded message from the peer."""
        out: List[Message] = []
        events: List[Event] = []
        seq = request_seq(msg)
        if seq is not None:
            if seq == 0:
                # Never a number (section 3.1): not acknowledged, not executed.
                self.stats.refused_numbers += 1
                return out, events
            if not self.synced:
                # Possibly meant for an earlier boot of ours: not acknowledged;
                # the peer resends it once it has echoed our nonce.
                self.stats.unsynced += 1
                return out, events
            out.append(Ack(seq))
            seen = self.dedup.check(type(msg).__name__, seq)
            if seen == "new":
                events.append(RequestReceived(msg))
            elif seen == "too_old":
                self.stats.refused_numbers += 1
            elif seen == "in_progress":
                self.stats.duplicates += 1
            else:
                self.stats.duplicates += 1
                self.stats.replies_resent += 1
                out.append(seen)  # type: ignore[arg-type]
            return out, events
        if isinstance(msg, Ack):
            if not self.outbox.on_ack(msg.seq, now):
                self.stats.stale += 1
        elif isinstance(msg, Heartbeat):
            change = self.peer.on_heartbeat(msg, now)
            self.synced = msg.peer_nonce != 0 and msg.peer_nonce == self.nonce
            if change is not None:
                kind, old, new = change
                if kind == "rebooted":
                    self.stats.peer_reboots += 1
                    events.extend(
                        RequestFailed(r, PEER_REBOOTED) for r in self.outbox.abandon_all()
                    )
                    self.dedup.clear()
                    events.append(PeerRebooted(old, new))
                else:
                    events.append(PeerUp(new))
                # Echo the (new) nonce at once so that the peer may execute requests.
                self.heartbeat.send_now(now)
                self._due_heartbeat(now, out)
        elif isinstance(msg, ErrorReport) and msg.seq is None:
            events.append(NoticeReceived(msg))
        else:
            rseq = reply_seq(msg)
            request = self.outbox.find(rseq) if rseq is not None else None
            if request is None:
                self.stats.stale += 1
                events.append(LateReply(msg))
            elif not _answers(msg, request):
                self.stats.mismatched += 1
            else:
                self.outbox.on_reply(rseq)  # type: ignore[arg-type]
                if isinstance(msg, ErrorReport):
                    events.append(RequestFailed(request, REFUSED, msg))
                else:
                    events.append(ReplyReceived(request, msg))
        return out, events

    # -- state

    @property
    def peer_nonce(self) -> Optional[int]:
        """The peer's boot nonce, once heard."""
        return self.peer.nonce

    @property
    def peer_is_up(self) -> bool:
        """``True`` while the peer's heartbeats arrive in time."""
        return self.peer.up

    @property
    def ready(self) -> bool:
        """The peer is up and its heartbeats echo our nonce (it has heard
        this boot of ours). It executes our requests once our heartbeat
        echoing its nonce has reached it too; until then a request is
        ignored and resent (section 5)."""
        return self.synced and self.peer.up

    def _due_heartbeat(self, now: float, out: List[Message]) -> None:
        hb = self.heartbeat.due(now, self.peer.nonce)
        if hb is not None:
            out.append(hb)
