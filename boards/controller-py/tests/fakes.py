"""An in-memory serial line and a scripted agent built from pepper_link's
own sans-IO endpoint, for testing the threaded controller without the real
agent (the real one is in test_agent.py)."""

import queue
import threading
import time

from pepper_link.errors import TransportError
from pepper_link.framing import FrameDecoder, FrameError, encode_frame
from pepper_link.messages import Ack, Classify, MoveTo
from pepper_link.reliability import Endpoint, ReplyReceived, RequestFailed, RequestReceived
from pepper_link.transport import Transport


class PipeEnd(Transport):
    """One end of an in-memory line. ``hang_up(seconds)`` makes reads fail
    (as a pty whose other side closed) and reopening fail for that long."""

    def __init__(self, name):
        self.name = name
        self.inbox = queue.Queue()
        self.peer = None
        self.closed = False
        self.broken = False
        self.unplugged_until = 0.0
        self.opens = 0

    def read(self):
        if self.broken or self.closed:
            time.sleep(0.005)
            raise TransportError(f"{self.name}: hung up")
        try:
            return self.inbox.get(timeout=0.01)
        except queue.Empty:
            return b""

    def write(self, data):
        if self.broken or self.closed:
            raise TransportError(f"{self.name}: hung up")
        self.peer.inbox.put(bytes(data))

    def reopen(self):
        if time.monotonic() < self.unplugged_until:
            raise TransportError(f"{self.name}: no such device")
        self.broken = False
        self.closed = False
        self.opens += 1
        while not self.inbox.empty():  # what was in flight is lost
            self.inbox.get()

    def close(self):
        self.closed = True

    def hang_up(self, seconds):
        self.unplugged_until = time.monotonic() + seconds
        self.broken = True


def pipe():
    a, b = PipeEnd("controller-end"), PipeEnd("agent-end")
    a.peer, b.peer = b, a
    return a, b


class FakeAgent:
    """An agent on ``transport``: its endpoint acknowledges and heartbeats;
    each new Classify runs ``behaviour(agent, classify)`` on a worker thread,
    one at a time in arrival order (as pepper-agent serves peppers); the
    behaviour may call :meth:`move` and :meth:`reply`. With ``revision=1``
    it is an agent from before targets: a Classify naming a target (tag 7)
    is not a message to it, dropped unanswered."""

    def __init__(self, transport, behaviour, nonce=0xA6E7_0000_0000_0001, send_acks=True, revision=2):
        self.t = transport
        self.behaviour = behaviour
        self.cond = threading.Condition()
        self.ep = Endpoint(nonce, time.monotonic())
        self.dec = FrameDecoder()
        self.replies = {}
        self.received = []
        self.sent = []
        self.classifies = []
        self.errors = []
        self.send_acks = send_acks
        self.revision = revision
        self.dropped = 0
        self._stop = threading.Event()
        self._jobs = queue.Queue()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()
        threading.Thread(target=self._work, daemon=True).start()

    def _send(self, msgs):
        for m in msgs:
            if isinstance(m, Ack) and not self.send_acks:
                continue
            self.sent.append(m)
            try:
                self.t.write(encode_frame(m))
            except TransportError:
                pass

    def _loop(self):
        while not self._stop.is_set():
            with self.cond:
                out, ev = self.ep.poll(time.monotonic())
                self._send(out)
                self._handle(ev)
            try:
                data = self.t.read()
            except TransportError:
                continue
            with self.cond:
                for m in self.dec.feed(data):
                    if isinstance(m, FrameError):
                        continue
                    if self.revision < 2 and isinstance(m, Classify) and m.target is not None:
                        self.dropped += 1  # tag 7: "not a message" to revision 1
                        continue
                    self.received.append(m)
                    out, ev = self.ep.receive(m, time.monotonic())
                    self._send(out)
                    self._handle(ev)

    def _handle(self, events):
        for e in events:
            if isinstance(e, RequestReceived) and isinstance(e.request, Classify):
                self.classifies.append(e.request)
                self._jobs.put(e.request)
            elif isinstance(e, ReplyReceived) and isinstance(e.request, MoveTo):
                self.replies[e.request.seq] = e.reply
            elif isinstance(e, RequestFailed) and isinstance(e.request, MoveTo):
                self.replies[e.request.seq] = e.error if e.error is not None else e.reason
        if events:
            self.cond.notify_all()

    def _work(self):
        while not self._stop.is_set():
            try:
                c = self._jobs.get(timeout=0.05)
            except queue.Empty:
                continue
            try:
                self.behaviour(self, c)
            except Exception as e:  # seen by the test
                self.errors.append(e)

    def move(self, viewpoint, target, timeout=3.0, reply_timeout=1.0):
        """Sends MoveTo; returns its number and the reply (Arrived,
        ErrorReport, a failure reason, or None on timeout)."""
        with self.cond:
            seq, out = self.ep.request(lambda s: MoveTo(s, viewpoint, target), reply_timeout, time.monotonic())
            self._send(out)
            self.cond.wait_for(lambda: seq in self.replies, timeout)
            return seq, self.replies.get(seq)

    def send(self, msg):
        """Sends a message as is (no tracking)."""
        with self.cond:
            self._send([msg])

    def reply(self, msg):
        with self.cond:
            self._send(self.ep.reply(msg))

    def reboot(self, nonce):
        """A new boot of the agent on the same line."""
        with self.cond:
            self.ep = Endpoint(nonce, time.monotonic())
            self.replies = {}

    def close(self):
        self._stop.set()
        self._thread.join(timeout=2)
