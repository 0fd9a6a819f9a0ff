"""The arm controller: :class:`Controller` speaks the protocol on a serial
port in a background thread and offers the integrator two things:

* ``move_to(viewpoint, target_pose) -> reached_pose``, a function the
  integrator writes: it moves the arm so that the camera is at ``target_pose``
  and returns the camera pose reached (forward kinematics). It runs in the
  thread that called :meth:`Controller.classify`, so the arm is commanded
  from one thread only. Raise :class:`~pepper_link.MoveRefused` when the arm
  cannot go there.
* :meth:`Controller.classify`, called in the integrator's loop once the
  camera is at a pepper's initial viewpoint: it returns the agent's
  :class:`~pepper_link.Verdict` or raises a typed
  :class:`~pepper_link.ClassifyError`.

Meanwhile the I/O thread sends heartbeats every 500 ms, acknowledges the
agent's requests (every copy), resends ours with the same number, answers
copies of answered moves from the reply cache, notices agent reboots and
reopens the port after a hang-up (docs/protocol.md sections 3 and 5).
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Deque, Dict, List, Optional, Tuple, Union

from .errors import (
    AgentNotResponding,
    AgentRebooted,
    AgentUnavailable,
    ClassifyError,
    TargetNotUnderstood,
    ControllerClosed,
    DegradedVerdict,
    LinkReset,
    MoveRefused,
    NoVerdict,
    PepperRecorded,
    ProtocolError,
    TransportError,
    refusal_for,
)
from .framing import FrameDecoder, FrameError, encode_frame
from .messages import (
    Arrived,
    Classify,
    ErrorCode,
    ErrorReport,
    Message,
    MoveTo,
    Pose,
    Verdict,
    _finite_f32,
    message_kind,
    request_seq,
)
from .reliability import (
    LINK_RESET,
    NO_ACK,
    NO_REPLY,
    PEER_REBOOTED,
    REFUSED,
    Endpoint,
    HeartbeatConfig,
    LateReply,
    NoticeReceived,
    PeerDown,
    PeerRebooted,
    PeerUp,
    ReplyReceived,
    RequestFailed,
    RequestReceived,
    RetryPolicy,
    fresh_nonce,
)
from .transport import SerialTransport, Transport

__all__ = ["Controller", "MoveFunction", "MAX_VIEWPOINT"]

log = logging.getLogger("pepper_link")

#: The integrator's move function: ``move_to(viewpoint, target) -> reached``.
MoveFunction = Callable[[int, Pose], Pose]

#: The paper's viewpoint ids are 0..=5.
MAX_VIEWPOINT = 5


@dataclass
class _Call:
    """One Classify in progress."""

    pepper_id: int
    seq: int
    agent_nonce: Optional[int]
    target: Optional[Tuple[float, float, float]] = None
    moves: Deque[Tuple[MoveTo, Optional[int]]] = field(default_factory=deque)
    moving: bool = False
    verdict: Optional[Verdict] = None
    failure: Optional[RequestFailed] = None
    reboot: Optional[PeerRebooted] = None
    move_error: Optional[BaseException] = None

    @property
    def over(self) -> bool:
        return self.verdict is not None or self.failure is not None


@dataclass
class ControllerStats:
    """What a controller did; see :meth:`Controller.stats`."""

    classify_sent: int = 0
    verdicts: int = 0
    degraded: int = 0
    moves_executed: int = 0
    moves_refused: int = 0
    move_requests_rejected: int = 0
    orphan_moves_refused: int = 0
    reconnects: int = 0
    agent_reboots: int = 0
    notices: int = 0


class Controller:
    """The controller side of the protocol on one serial port.

    ``port`` is a device path (opened with :class:`SerialTransport` at
    ``baudrate``) or a :class:`Transport`. ``move_to`` is the integrator's
    move function (see the module docs). Times are seconds:

    * ``classify_timeout`` (> 0; default 60): how long, in all, a Classify
      waits for its verdict after it was acknowledged; allow for
      classification plus the agent's arrival timeout of the longest move
      (``2 t_av + 5 s``: 27.6 s on the sim board). Meanwhile the Classify is
      resent with the same number every ``classify_timeout / max_sends``, so
      that a lost verdict comes back from the agent's reply cache without a
      long wait (as the agent does for MoveTo);
    * ``ready_timeout`` (>= 0; default 10): how long :meth:`classify` waits
      for the agent to be up and synchronised;
    * ``backoff_initial`` / ``backoff_max`` (> 0): delays between attempts to
      reopen a port that hung up (doubling; default 0.05 to 1);
    * ``retry`` and ``heartbeat``: the spec's defaults (250 ms ack timeout,
      4 sends; 500 ms heartbeats, down after 3 missed).

    ``nonce`` is the boot nonce (default: random). ``on_notice`` is called
    with each error notice the agent sends (``ErrorReport`` without seq),
    from the I/O thread: it must not block.

    The I/O thread starts at once unless ``start=False`` (then call
    :meth:`start`). Use it as a context manager, or call :meth:`close`.
    """

    def __init__(
        self,
        port: Union[str, Transport],
        move_to: MoveFunction,
        *,
        baudrate: int = 115_200,
        nonce: Optional[int] = None,
        retry: RetryPolicy = RetryPolicy(),
        heartbeat: HeartbeatConfig = HeartbeatConfig(),
        classify_timeout: float = 60.0,
        ready_timeout: float = 10.0,
        backoff_initial: float = 0.05,
        backoff_max: float = 1.0,
        on_notice: Optional[Callable[[ErrorReport], None]] = None,
        clock: Callable[[], float] = time.monotonic,
        start: bool = True,
    ):
        if not callable(move_to):
            raise TypeError("move_to must be a function move_to(viewpoint, target_pose) -> reached_pose")
        if not classify_timeout > 0:
            raise ValueError(f"classify_timeout {classify_timeout} s must be > 0")
        if not ready_timeout >= 0:
            raise ValueError(f"ready_timeout {ready_timeout} s must be >= 0")
        if not (0 < backoff_initial <= backoff_max):
            raise ValueError(
                f"backoff {backoff_initial}..{backoff_max} s: need 0 < initial <= max"
            )
        self._transport: Transport = (
            SerialTransport(port, baudrate=baudrate) if isinstance(port, str) else port
        )
        self._move_to = move_to
        self._clock = clock
        self.nonce = fresh_nonce() if nonce is None else nonce
        self._ep = Endpoint(self.nonce, clock(), retry=retry, heartbeat=heartbeat)
        self._decoder = FrameDecoder()
        self.classify_timeout = classify_timeout
        self.ready_timeout = ready_timeout
        self._backoff = (backoff_initial, backoff_max)
        self._on_notice = on_notice
        self._cond = threading.Condition()
        self._one_call = threading.Lock()
        self._current: Optional[_Call] = None
        # Classify numbers that failed here but that the agent may still be
        # working on (see _on_request), with when to stop assuming so.
        self._orphans: Dict[int, float] = {}
        # The order our recent classify numbers were sent in (numbers wrap).
        self._sent_order: Dict[int, int] = {}
        self._sent_count = 0
        # The agent boot (nonce) that has answered a Classify naming a
        # target: it speaks protocol revision 2.
        self._targets_understood_by: Optional[int] = None
        self._closing = False
        self._close_transport = True
        self._stop = threading.Event()
        self._link_broken = False
        self._stats = ControllerStats()
        self._thread: Optional[threading.Thread] = None
        if start:
            self.start()

    # ------------------------------------------------------------ lifecycle

    def start(self) -> None:
        """Starts the I/O thread (the first heartbeat goes out at once)."""
        if self._thread is not None:
            return
        self._thread = threading.Thread(
            target=self._run, name=f"pepper-link {self._transport.name}", daemon=True
        )
        self._thread.start()

    def close(self, close_transport: bool = True) -> None:
        """Stops the I/O thread; a pending :meth:`classify` raises
        :class:`ControllerClosed`. With ``close_transport=False`` the port
        stays open (e.g. for a new controller, as after a reboot)."""
        with self._cond:
            self._closing = True
            self._close_transport = close_transport
            self._cond.notify_all()
        self._stop.set()
        t = self._thread
        if t is not None and t is not threading.current_thread():
            t.join(timeout=5.0)
        if close_transport:
            self._transport.close()

    def __enter__(self) -> "Controller":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------ state

    @property
    def transport(self) -> Transport:
        """The byte transport (e.g. to hand to a new controller after
        ``close(close_transport=False)``)."""
        return self._transport

    @property
    def agent_nonce(self) -> Optional[int]:
        """The agent's boot nonce, once heard."""
        with self._cond:
            return self._ep.peer_nonce

    @property
    def ready(self) -> bool:
        """The agent is up and its heartbeats echo our nonce."""
        with self._cond:
            return self._ep.ready and not self._link_broken

    def wait_ready(self, timeout: Optional[float] = None) -> bool:
        """Waits until :attr:`ready` (at most ``timeout`` seconds, default
        the ready timeout); returns whether it is."""
        timeout = self.ready_timeout if timeout is None else timeout
        with self._cond:
            return self._cond.wait_for(
                lambda: self._closing or (self._ep.ready and not self._link_broken), timeout
            ) and not self._closing

    def stats(self) -> Dict[str, object]:
        """Counters: this controller's, its endpoint's (resends, duplicates,
        replies resent, stale, unsynced) and its frame decoder's (frames and
        drops by kind)."""
        with self._cond:
            out: Dict[str, object] = dict(vars(self._stats))
            out.update({f"link_{k}": v for k, v in vars(self._ep.stats).items()})
            out["frames"] = self._decoder.frames
            out["dropped"] = dict(self._decoder.dropped)
            return out

    # ------------------------------------------------------------ classify

    def classify(
        self,
        pepper_id: int,
        camera_pose: Pose,
        *,
        target: Optional[Tuple[float, float, float]] = None,
        allow_degraded: bool = False,
        ready_timeout: Optional[float] = None,
    ) -> Verdict:
        """Asks the agent to classify the pepper in view; the camera is at
        the pepper's viewpoint 0, at ``camera_pose`` (camera-to-base).

        ``target`` names the pepper when several are in view: your estimate
        of its centre ``(x, y, z)``, metres, robot base frame (a detector's,
        a few cm off is fine). It goes as tag 7 (protocol revision 2); the
        agent refuses one not in front of the camera within 0.01..2 m along
        its optical axis (:class:`BadRequest`), and a revision-1 agent never
        acknowledges it (:class:`TargetNotUnderstood`). Without it the agent
        takes the pepper nearest the optical axis.

        Blocks until the verdict. Meanwhile, if the agent wants an extra
        view, ``move_to`` is called in this thread and its result sent as
        Arrived. Returns the :class:`Verdict`; a degraded one raises
        :class:`DegradedVerdict` (which carries it) unless
        ``allow_degraded``. Other failures raise the
        :class:`ClassifyError` subclasses (:class:`AgentRebooted`,
        :class:`LinkReset`, :class:`NoPepperFound`, ...). Calls from several
        threads are served one at a time."""
        v, move_error = self._present(pepper_id, camera_pose, ready_timeout, target)
        if v.degraded and not allow_degraded:
            raise DegradedVerdict(v, move_error)
        return v

    def record(self, pepper_id: int, camera_pose: Pose, *, ready_timeout: Optional[float] = None) -> None:
        """Presents a pepper to ``pepper-agent record`` (which takes its six
        views through ``move_to`` and answers *recorded*). Returns when it
        is recorded; raises like :meth:`classify`, and
        :class:`ProtocolError` if the agent gave a verdict instead."""
        try:
            v, _ = self._present(pepper_id, camera_pose, ready_timeout)
        except PepperRecorded:
            return
        raise ProtocolError(
            f"pepper {pepper_id}: the agent answered a verdict, not `recorded`: is it `pepper-agent run`?",
            pepper_id,
            v.seq,
        )

    def _present(
        self,
        pepper_id: int,
        camera_pose: Pose,
        ready_timeout: Optional[float],
        target: Optional[Tuple[float, float, float]] = None,
    ) -> Tuple[Verdict, Optional[BaseException]]:
        if not (isinstance(pepper_id, int) and 0 <= pepper_id <= 0xFFFF_FFFF):
            raise ValueError(f"pepper_id {pepper_id!r} is not a u32")
        if not isinstance(camera_pose, Pose):
            raise TypeError(f"camera_pose must be a pepper_link.Pose, not {type(camera_pose).__name__}")
        problem = camera_pose.problem()
        if problem is not None:
            raise ValueError(f"camera_pose of pepper {pepper_id}: {problem}")
        if target is not None:
            # What cannot go on the wire; the agent judges the rest
            # (Classify.target_problem says how).
            target = Classify(0, pepper_id, camera_pose, target).target
            assert target is not None
            if not all(_finite_f32(v) for v in target):
                raise ValueError(f"target of pepper {pepper_id}: {target} is not finite as f32")
        with self._one_call:
            if not self.wait_ready(ready_timeout):
                with self._cond:
                    if self._closing:
                        raise ControllerClosed("the controller is closed", pepper_id, None)
                    why = self._why_not_ready()
                raise AgentUnavailable(
                    f"agent not ready on {self._transport.name} for pepper {pepper_id}: {why}",
                    pepper_id,
                    None,
                )
            with self._cond:
                now = self._clock()
                seq, out = self._ep.request(
                    lambda s: Classify(s, pepper_id, camera_pose, target),
                    self.classify_timeout / self._ep.retry.max_sends,
                    now,
                )
                call = _Call(pepper_id, seq, self._ep.peer_nonce, target)
                self._current = call
                self._sent_count += 1
                self._sent_order.pop(seq, None)
                self._sent_order[seq] = self._sent_count
                if len(self._sent_order) > 256:
                    del self._sent_order[next(iter(self._sent_order))]
                self._stats.classify_sent += 1
                self._send(out)
            try:
                return self._await(call), call.move_error
            finally:
                with self._cond:
                    self._current = None
                    for m, nonce in call.moves:
                        self._reject_move(m, nonce, ErrorCode.BAD_REQUEST, "pepper is over")
                    call.moves.clear()

    def _speaks_revision_1(self) -> bool:
        """The agent is up and in sync but this boot never answered a
        Classify naming a target (see :class:`TargetNotUnderstood`)."""
        with self._cond:
            nonce = self._ep.peer_nonce
            return self._ep.ready and nonce is not None and self._targets_understood_by != nonce

    def _why_not_ready(self) -> str:
        if self._link_broken:
            return "the port is being reopened"
        if self._ep.peer_nonce is None:
            return "no heartbeat heard from it"
        if not self._ep.peer_is_up:
            return "its heartbeats stopped"
        return "its heartbeats do not echo our nonce yet"

    def _await(self, call: _Call) -> Verdict:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._closing or call.over or bool(call.moves))
                if self._closing and not call.over:
                    raise ControllerClosed(
                        f"controller closed while pepper {call.pepper_id} was pending",
                        call.pepper_id,
                        call.seq,
                    )
                if call.over:
                    break
                m, nonce = call.moves.popleft()
                call.moving = True
            self._execute_move(call, m, nonce)
        return self._result(call)

    def _execute_move(self, call: _Call, m: MoveTo, nonce: Optional[int]) -> None:
        error: Optional[BaseException] = None
        try:
            reached = self._move_to(m.viewpoint, m.target)
            if not isinstance(reached, Pose):
                raise TypeError(f"move_to returned {type(reached).__name__}, not a pepper_link.Pose")
            problem = reached.problem()
            if problem is not None:
                raise ValueError(f"bad pose: {problem}")
            reply: Message = Arrived(m.seq, reached)
        except MoveRefused as e:
            error = e
            reply = ErrorReport.new(m.seq, e.code, e.text)
        except Exception as e:  # the integrator's code failed: tell the agent
            log.exception("move_to(%d, ...) raised", m.viewpoint)
            error = e
            reply = ErrorReport.new(m.seq, ErrorCode.INTERNAL, f"{type(e).__name__}: {e}")
        with self._cond:
            call.moving = False
            if error is None:
                self._stats.moves_executed += 1
            else:
                self._stats.moves_refused += 1
                call.move_error = error
            if self._closing:
                return
            if nonce is not None and self._ep.peer_nonce != nonce:
                log.warning(
                    "agent rebooted during move %d: its reply is not sent to the new boot", m.seq
                )
                return
            self._send(self._ep.reply(reply))

    def _result(self, call: _Call) -> Verdict:
        if call.verdict is not None:
            v = call.verdict
            if v.pepper_id != call.pepper_id:
                raise ProtocolError(
                    f"classify {call.seq} of pepper {call.pepper_id} got a verdict for pepper {v.pepper_id}",
                    call.pepper_id,
                    call.seq,
                )
            return v
        f = call.failure
        assert f is not None
        pid, seq = call.pepper_id, call.seq
        if f.reason == REFUSED and f.error is not None:
            raise refusal_for(pid, seq, f.error.code, f.error.text)
        if f.reason == PEER_REBOOTED:
            old = call.agent_nonce or 0
            new = call.reboot.new if call.reboot is not None else (self.agent_nonce or 0)
            raise AgentRebooted(
                f"agent rebooted ({old:016x} -> {new:016x}) while classifying pepper {pid} (classify {seq})",
                pid,
                seq,
                old,
                new,
            )
        if f.reason == LINK_RESET:
            raise LinkReset(
                f"port {self._transport.name} was reopened while classifying pepper {pid} (classify {seq})",
                pid,
                seq,
            )
        if f.reason == NO_ACK and call.target is not None and self._speaks_revision_1():
            raise TargetNotUnderstood(
                f"classify {seq} of pepper {pid} named a target (tag 7) and was not acknowledged "
                f"after {self._ep.retry.max_sends} sends, though the agent's heartbeats echo our "
                f"nonce and it has never answered a target: it most likely speaks protocol "
                f"revision 1 (docs/protocol.md 4.1); present the pepper without a target",
                pid,
                seq,
            )
        if f.reason == NO_ACK:
            raise AgentNotResponding(
                f"classify {seq} of pepper {pid} not acknowledged after "
                f"{self._ep.retry.max_sends} sends",
                pid,
                seq,
            )
        if f.reason == NO_REPLY:
            raise NoVerdict(
                f"classify {seq} of pepper {pid}: no verdict within {self.classify_timeout} s "
                f"({self._ep.retry.max_sends} sends)",
                pid,
                seq,
            )
        raise ClassifyError(f"classify {seq} of pepper {pid} failed: {f.reason}", pid, seq)

    # ------------------------------------------------------------ I/O thread

    def _send(self, msgs: List[Message]) -> None:
        """Writes frames (holding the lock); a failed write marks the port
        broken for the I/O thread to reopen."""
        for m in msgs:
            if self._link_broken:
                return
            try:
                self._transport.write(encode_frame(m))
            except TransportError as e:
                log.warning("write failed: %s", e)
                self._link_broken = True
                self._cond.notify_all()
                return

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                if self._link_broken:
                    self._reconnect()
                    continue
                with self._cond:
                    out, events = self._ep.poll(self._clock())
                    self._send(out)
                    self._dispatch(events)
                try:
                    data = self._transport.read()
                except TransportError as e:
                    if self._stop.is_set():
                        break
                    log.warning("read failed: %s", e)
                    with self._cond:
                        self._link_broken = True
                        self._cond.notify_all()
                    continue
                if not data:
                    continue
                with self._cond:
                    now = self._clock()
                    for item in self._decoder.feed(data):
                        if isinstance(item, FrameError):
                            log.debug("dropped frame (%s): %s", item.kind, item)
                            continue
                        out, events = self._ep.receive(item, now)
                        self._send(out)
                        self._dispatch(events)
                    # Readiness can change without an event (a heartbeat
                    # that starts echoing our nonce): wake the waiters.
                    self._cond.notify_all()
        except Exception:  # a bug: fail the pending call instead of hanging it
            log.exception("pepper_link I/O thread failed")
            with self._cond:
                self._closing = True
                self._cond.notify_all()

    def _reconnect(self) -> None:
        self._transport.close()
        delay, longest = self._backoff
        tries = 0
        while not self._stop.is_set():
            try:
                self._transport.reopen()
                break
            except TransportError as e:
                tries += 1
                if tries == 1 or tries & (tries - 1) == 0:
                    log.warning("%s (retrying every %.2f s at most)", e, longest)
            self._stop.wait(delay)
            delay = min(2 * delay, longest)
        else:
            return
        with self._cond:
            log.warning("link reopened: %s", self._transport.name)
            self._link_broken = False
            self._decoder.reset()
            self._stats.reconnects += 1
            out, events = self._ep.reconnected(self._clock())
            self._send(out)
            self._dispatch(events)
            self._cond.notify_all()

    def _dispatch(self, events) -> None:
        """Handles endpoint events (holding the lock)."""
        for ev in events:
            if isinstance(ev, RequestReceived):
                self._on_request(ev.request)
            elif isinstance(ev, ReplyReceived):
                call = self._current
                if isinstance(ev.request, Classify):
                    self._agent_answered(ev.request.seq)
                    if ev.request.target is not None:
                        self._targets_understood_by = self._ep.peer_nonce
                if isinstance(ev.request, Classify) and isinstance(ev.reply, Verdict):
                    if call is not None and call.seq == ev.request.seq and not call.over:
                        call.verdict = ev.reply
                        self._stats.verdicts += 1
                        self._stats.degraded += int(ev.reply.degraded)
                    else:
                        log.info("late verdict for classify %d ignored", ev.request.seq)
            elif isinstance(ev, RequestFailed):
                call = self._current
                seq = request_seq(ev.request)
                if ev.reason in (LINK_RESET, NO_ACK, NO_REPLY) and seq is not None:
                    # The agent may have it and still be working on it.
                    self._orphans[seq] = self._clock() + self.classify_timeout
                elif ev.reason == REFUSED and seq is not None:
                    self._agent_answered(seq)
                    if isinstance(ev.request, Classify) and ev.request.target is not None:
                        self._targets_understood_by = self._ep.peer_nonce
                if call is not None and call.seq == seq and not call.over:
                    call.failure = ev
                else:
                    log.info("request %s failed after its call ended: %s", seq, ev.reason)
            elif isinstance(ev, LateReply):
                if isinstance(ev.reply, (Verdict, ErrorReport)) and ev.reply.seq is not None:
                    self._agent_answered(ev.reply.seq)
            elif isinstance(ev, PeerRebooted):
                self._stats.agent_reboots += 1
                self._orphans.clear()  # the new boot knows none of them
                log.warning("agent rebooted (%016x -> %016x)", ev.old, ev.new)
                call = self._current
                if call is not None:
                    call.reboot = ev
            elif isinstance(ev, PeerUp):
                log.info("agent up (%016x)", ev.nonce)
            elif isinstance(ev, PeerDown):
                log.warning("agent silent: down")
            elif isinstance(ev, NoticeReceived):
                self._stats.notices += 1
                log.warning("agent notice: code %d %s", ev.error.code, ev.error.text)
                if self._on_notice is not None:
                    try:
                        self._on_notice(ev.error)
                    except Exception:
                        log.exception("on_notice raised")
        if events:
            self._cond.notify_all()

    def _agent_answered(self, seq: int) -> None:
        """The agent answered classify ``seq``: it serves one pepper at a
        time, oldest first, so it is done with ``seq`` and every classify
        sent before it; those abandoned here are orphans no longer."""
        order = self._sent_order.get(seq)
        if order is None:
            return
        done = [s for s in self._orphans if self._sent_order.get(s, -1) <= order]
        for s in done:
            del self._orphans[s]
        if done:
            log.info("the agent is done with abandoned classify %s", ", ".join(map(str, done)))

    def _on_request(self, msg: Message) -> None:
        nonce = self._ep.peer_nonce
        if not isinstance(msg, MoveTo):
            self._reject_move(msg, nonce, ErrorCode.BAD_REQUEST, "controller takes MoveTo only")
            return
        now = self._clock()
        for seq in [s for s, until in self._orphans.items() if until <= now]:
            del self._orphans[seq]
        call = self._current
        if self._orphans:
            # A MoveTo does not say which Classify it serves. The agent works
            # on one pepper at a time, oldest first: while a Classify that
            # failed here (link reset, no ack, no verdict) is unanswered, a
            # move is for that abandoned pepper, not the current one.
            oldest = next(iter(self._orphans))  # insertion order: the oldest
            self._stats.orphan_moves_refused += 1
            self._reject_move(msg, nonce, ErrorCode.BAD_REQUEST, f"classify {oldest} abandoned")
        elif call is None or call.over:
            self._reject_move(msg, nonce, ErrorCode.BAD_REQUEST, "no pepper in progress")
        elif call.moving or call.moves:
            self._reject_move(msg, nonce, ErrorCode.BUSY, "arm is moving")
        elif msg.viewpoint > MAX_VIEWPOINT:
            self._reject_move(msg, nonce, ErrorCode.BAD_REQUEST, f"unknown viewpoint {msg.viewpoint}")
        elif msg.target.problem() is not None:
            self._reject_move(msg, nonce, ErrorCode.BAD_REQUEST, f"bad target: {msg.target.problem()}")
        else:
            call.moves.append((msg, nonce))

    def _reject_move(self, msg: Message, nonce: Optional[int], code: int, text: str) -> None:
        seq = request_seq(msg)
        if seq is None or self._ep.peer_nonce != nonce:
            return
        self._stats.move_requests_rejected += 1
        log.info("refusing %s %d: %s", message_kind(msg), seq, text)
        self._send(self._ep.reply(ErrorReport.new(seq, code, text)))
