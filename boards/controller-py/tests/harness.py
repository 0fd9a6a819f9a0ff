"""The bench for test_agent.py: the real ``pepper-agent run`` and a
pepper_link controller on two ptys joined like a null-modem cable, with the
fault kinds of the Rust bench tests (tests/tests/bench.rs).

* :class:`NullModem` makes two ptys, publishes their slaves as symlinks (the
  controller's port and the agent's ``--port``), holds each slave open (raw)
  so that either side can close and reopen its port without hanging up the
  other, and copies frames between the masters. It injects the wire faults
  as ``pepper-sim arm`` does on its own frames: on frames from the
  controller, ``drop``, ``corrupt`` (one bit), ``duplicate``, ``garbage``
  (1..24 random bytes before the frame) and ``no-arrival`` (every Arrived
  lost); on frames to the controller, ``drop``. :meth:`NullModem.unplug`
  closes both ptys (both sides see a hang-up) and makes new ones at the same
  paths after a gap, as the emulated arm's ``disconnect`` does.
* :class:`Fixture` writes a small dataset with the tests crate's
  ``bench-dataset`` (36 synthetic peppers, seed 7, as the Rust bench), a
  board profile whose camera plays that folder back (``kind = "folder"``),
  trains a 50-tree model and takes ``pepper-agent offline``'s verdicts.
* :func:`run_bench` runs one session: presents peppers, retries a pepper
  whose request failed (up to 10 attempts, as the emulated arm), injects the
  per-move and per-pepper faults (``delay``, ``reboot`` of the controller,
  ``disconnect``, ``agent-restart``), and returns what both sides recorded.

The programs come from ``PEPPER_BIN_DIR`` (a directory with
``pepper-agent``, ``pepper-train`` and ``bench-dataset``); the
scripts/test-controller-py.sh runner builds them.
"""

import fcntl
import json
import logging
import os
import pathlib
import random
import select
import signal
import struct
import subprocess
import tempfile
import termios
import threading
import time
import tty

from pepper_link import (
    AgentBusy,
    AgentNotResponding,
    AgentRebooted,
    AgentUnavailable,
    ClassifyRefused,
    Controller,
    ControllerClosed,
    DegradedVerdict,
    LinkReset,
    NoVerdict,
)
from pepper_link.framing import FrameError, decode_frame
from pepper_link.messages import Arrived
from pepper_link.sim import DatasetPeppers, SimulatedArm

import spec

BIN_NAMES = ("pepper-agent", "pepper-train", "bench-dataset")


def bin_dir():
    """``PEPPER_BIN_DIR`` if it holds the programs, else None."""
    d = os.environ.get("PEPPER_BIN_DIR")
    if d and all((pathlib.Path(d) / n).is_file() for n in BIN_NAMES):
        return pathlib.Path(d)
    return None


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def run_ok(args, **kw):
    r = subprocess.run([str(a) for a in args], capture_output=True, text=True, **kw)
    if r.returncode != 0:
        raise RuntimeError(f"{args[0]} failed ({r.returncode}):\n{r.stderr}")
    return r.stdout


class Fixture:
    """The dataset, board and model shared by the tests (see the module docs)."""

    PEPPERS = 36

    def __init__(self, bins):
        self.bins = bins
        self.tmp = tempfile.TemporaryDirectory(prefix="pepper-link-")
        root = pathlib.Path(self.tmp.name)
        self.dataset = root / "dataset"
        t = time.monotonic()
        run_ok([bins / "bench-dataset", self.dataset, self.PEPPERS, 7])
        text = (spec.repo_root() / "boards" / "sim.toml").read_text()
        # Cheap robot time, as the Rust bench: eq. 1 fires whenever a gain is predicted.
        assert "c_robot = 4.76e-4" in text and 'kind = "sim"' in text
        text = text.replace("c_robot = 4.76e-4", "c_robot = 1.0e-6")
        text = text.replace('kind = "sim"', f'kind = "folder"\nfolder = {json.dumps(str(self.dataset))}')
        # These tests check the library against the paper's rule (eq. 1, one
        # move at most); the Rust bench tests run the learned policy's
        # second moves.
        assert "\n[decision]" not in text
        text = text.replace("[link]", '[decision]\npolicy = "paper"\n\n[link]', 1)
        self.board = root / "board.toml"
        self.board.write_text(text)
        self.model = root / "model.pcm"
        run_ok(
            [bins / "pepper-train", "train", "--dataset", self.dataset, "--variety", "red",
             "--trees", 50, "--board", self.board, "--out", self.model]
        )
        out = run_ok(
            [bins / "pepper-agent", "offline", "--board", self.board, "--model", self.model,
             "--dataset", self.dataset, "--peppers", 30]
        )
        self.offline = [json.loads(line) for line in out.splitlines()]
        self.peppers = DatasetPeppers(str(self.dataset))
        self.seconds = time.monotonic() - t

    def close(self):
        self.tmp.cleanup()


# ------------------------------------------------------------ the cable


class _Pty:
    def __init__(self, link):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # no echo, no line discipline, before anyone opens it
        fl = fcntl.fcntl(self.master, fcntl.F_GETFL)
        fcntl.fcntl(self.master, fcntl.F_SETFL, fl | os.O_NONBLOCK)
        self.link = link
        tmp = link.with_name(link.name + ".tmp-link")
        if tmp.is_symlink():
            tmp.unlink()
        os.symlink(os.ttyname(self.slave), tmp)
        os.replace(tmp, link)

    def clear_exclusive(self):
        """Lets a restarted agent open the slave (the old one set TIOCEXCL)."""
        fcntl.ioctl(self.slave, termios.TIOCNXCL)

    def close(self):
        if self.link.is_symlink():
            self.link.unlink()
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


class NullModem:
    """Two ptys joined frame by frame; see the module docs."""

    WIRE_FAULTS = ("drop", "corrupt", "duplicate", "garbage", "no-arrival")

    def __init__(self, directory, faults=None, seed=1):
        self.dir = pathlib.Path(directory)
        self.controller_port = self.dir / "controller.tty"
        self.agent_port = self.dir / "agent.tty"
        self.faults = dict(faults or {})
        self.rng = random.Random(seed)
        self.injected = {k: 0 for k in self.WIRE_FAULTS}
        self.unplugs = 0
        self.frames = {"to_agent": 0, "to_controller": 0}
        self._lock = threading.Lock()
        self._unplug_gap = None
        self._stop = threading.Event()
        self._open()
        self._thread = threading.Thread(target=self._pump, name="null-modem", daemon=True)
        self._thread.start()

    def _open(self):
        self.a = _Pty(self.controller_port)
        self.b = _Pty(self.agent_port)
        self.buf = {self.a.master: bytearray(), self.b.master: bytearray()}

    def roll(self, kind):
        rate = self.faults.get(kind, 0.0)
        fire = rate > 0 and self.rng.random() < rate
        if fire:
            self.injected[kind] += 1
        return fire

    def _mangle_to_agent(self, frame):
        if self.faults.get("no-arrival"):
            try:
                if isinstance(decode_frame(frame[:-1]), Arrived) and self.roll("no-arrival"):
                    return b""
            except FrameError:
                pass
        if self.roll("drop"):
            return b""
        out = bytearray()
        if self.roll("garbage"):
            out += bytes(self.rng.randrange(256) for _ in range(1 + self.rng.randrange(24)))
        start = len(out)
        out += frame
        if self.roll("corrupt"):
            i = start + self.rng.randrange(len(frame))
            out[i] ^= 1 << self.rng.randrange(8)
        if self.roll("duplicate"):
            out += frame
        return bytes(out)

    def _pump(self):
        while not self._stop.is_set():
            gap = self._unplug_gap
            if gap is not None:
                self._unplug_gap = None
                with self._lock:
                    self.a.close()
                    self.b.close()
                time.sleep(gap)
                with self._lock:
                    self._open()
                continue
            a, b = self.a.master, self.b.master
            try:
                ready, _, _ = select.select([a, b], [], [], 0.02)
            except (OSError, ValueError):
                continue
            for fd in ready:
                try:
                    data = os.read(fd, 4096)
                except OSError:
                    continue
                buf = self.buf[fd]
                buf += data
                while True:
                    i = buf.find(0)
                    if i < 0:
                        break
                    frame = bytes(buf[: i + 1])
                    del buf[: i + 1]
                    if fd == a:
                        self.frames["to_agent"] += 1
                        self._write(b, self._mangle_to_agent(frame))
                    else:
                        self.frames["to_controller"] += 1
                        if not self.roll("drop"):
                            self._write(a, frame)

    @staticmethod
    def _write(fd, data):
        try:
            os.write(fd, data)
        except OSError:  # the other side's input is full (or gone): lost, as on a UART
            pass

    def unplug(self, gap_s):
        """Both ptys vanish for ``gap_s`` seconds and come back at the same paths."""
        self.unplugs += 1
        self._unplug_gap = gap_s

    def clear_agent_exclusive(self):
        with self._lock:
            self.b.clear_exclusive()

    def close(self):
        self._stop.set()
        self._thread.join(timeout=2)
        self.a.close()
        self.b.close()


# ------------------------------------------------------------ the agent


class AgentProcess:
    """``pepper-agent run`` on the cable's agent port, the folder camera."""

    def __init__(self, fx, directory, port, arrival_timeout_s=1.0, program=None,
                 arm_time_scale=0.01):
        """``arm_time_scale``: the simulated arm's clock (``run_bench``'s
        ``time_scale``), told to the agent so that it prices the moves it
        times at real-time seconds; None for an agent without the flag."""
        self.stderr_path = pathlib.Path(directory) / f"agent-{time.monotonic_ns()}.stderr"
        self.log = pathlib.Path(directory) / "decisions.jsonl"
        program = program or fx.bins / "pepper-agent"
        scale = [] if arm_time_scale is None else ["--arm-time-scale", str(arm_time_scale)]
        with open(self.stderr_path, "w") as err:
            self.proc = subprocess.Popen(
                [str(program), "run", "--board", str(fx.board), "--model", str(fx.model),
                 "--log", str(self.log), "--port", str(port),
                 "--arrival-timeout-s", str(arrival_timeout_s)] + scale,
                stdout=subprocess.DEVNULL,
                stderr=err,
                env=dict(os.environ, RUST_LOG="info"),
            )

    def stop(self):
        """SIGTERM (the agent finishes the pepper in progress); returns its stderr."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.stderr_path.read_text()

    def kill(self):
        """SIGKILL: a crash or power loss."""
        self.proc.kill()
        self.proc.wait()


# ------------------------------------------------------------ a session


class Attempt:
    """One presentation of a pepper (one Classify number)."""

    def __init__(self, pepper_id, nonce):
        self.pepper_id = pepper_id
        self.nonce = nonce
        self.seq = None
        self.moves = []
        self.outcome = None
        self.verdict = None
        self.error = None


class Bench:
    """What one :func:`run_bench` left behind."""

    def __init__(self):
        self.attempts = []
        self.peppers = []  # (pepper_id, accepted Attempt or None)
        self.log = []
        self.agent_stderr = ""
        self.modem = None
        self.stats = []  # one stats dict per controller boot
        self.controller_reboots = 0
        self.agent_restarts = 0
        self.elapsed = 0.0
        self.controller_log = []
        self.orphan_refusals = 0

    def total(self, key):
        return sum(s.get(key, 0) for s in self.stats)


class _Collect(logging.Handler):
    """Keeps pepper_link's log lines of one bench run (shown on failure)."""

    def __init__(self):
        super().__init__(logging.INFO)
        self.lines = []

    def emit(self, record):
        self.lines.append(f"{record.levelname} {record.getMessage()}")


def run_bench(
    fx,
    peppers=6,
    skip=0,
    wire=None,
    seed=1,
    time_scale=0.01,
    delay_rate=0.0,
    delay_s=1.5,
    reboot_rate=0.0,
    disconnect_rate=0.0,
    disconnect_s=0.3,
    agent_restart_rate=0.0,
    refuse_moves=False,
    timeout_s=90.0,
    max_attempts=10,
    target_at=None,
):
    """Runs the agent and a controller until every pepper is answered; see
    the module docs. Rates are per move (delay) or per pepper (reboot,
    disconnect, agent restart, first attempt only). With ``target_at`` (m)
    each Classify names the point that far along the view-0 optical axis
    (the aim point) as its target."""
    t0 = time.monotonic()
    rng = random.Random(seed ^ 0x5EED)
    bench = Bench()
    records = _Collect()
    logger = logging.getLogger("pepper_link")
    logger.addHandler(records)
    logger.propagate = False
    tmp = tempfile.TemporaryDirectory(prefix="pepper-link-run-")
    d = pathlib.Path(tmp.name)
    modem = NullModem(d, wire, seed)
    bench.modem = modem
    agents = [AgentProcess(fx, d, modem.agent_port, arm_time_scale=time_scale)]
    arm = SimulatedArm(time_scale=time_scale, seed=seed)
    state = {"attempt": None, "ctl": None, "armed": None}
    timers = []  # armed per-pepper faults; joined before the counters are read
    # Held while a fault is performed: the session waits for a reboot to
    # finish before it presents the pepper again.
    lock = threading.RLock()

    def session_fault():
        """Performs the armed per-pepper fault, once."""
        with lock:
            kind, state["armed"] = state["armed"], None
            perform(kind)

    def perform(kind):
        if kind == "reboot":
            # A new boot on the same port: new nonce, numbering from 1,
            # nothing remembered. The old boot's pending call ends.
            old = state["ctl"]
            bench.stats.append(old.stats())
            old.close(close_transport=False)
            state["ctl"] = Controller(old.transport, move_to, classify_timeout=8.0, ready_timeout=10.0)
            bench.controller_reboots += 1
        elif kind == "disconnect":
            modem.unplug(disconnect_s)
        elif kind == "agent-restart":
            ctl = state["ctl"]
            old = ctl.agent_nonce
            agents[-1].kill()
            modem.clear_agent_exclusive()
            agents.append(AgentProcess(fx, d, modem.agent_port, arm_time_scale=time_scale))
            bench.agent_restarts += 1
            # One crash at a time: the next may strike only once the
            # controller has heard the new boot (its hello), else two
            # restarts would look like one. Bounded (an agent's start-up
            # took over 10 s on a 2-core machine at load 10); the test
            # then fails.
            until = time.monotonic() + 30.0
            while ctl.agent_nonce == old and time.monotonic() < until:
                time.sleep(0.01)

    def move_to(viewpoint, target):
        att = state["attempt"]
        if att is not None:
            att.moves.append((viewpoint, target))
        if state["armed"] is not None:
            session_fault()  # at once when a move comes, as the emulated arm
        if refuse_moves:
            from pepper_link import MoveRefused

            raise MoveRefused("joint 4 limit")
        reached = arm.move_to(viewpoint, target)
        if delay_rate and rng.random() < delay_rate:
            modem.injected.setdefault("delay", 0)
            modem.injected["delay"] += 1
            time.sleep(delay_s)
        return reached

    try:
        state["ctl"] = Controller(str(modem.controller_port), move_to, classify_timeout=8.0, ready_timeout=10.0)
        for pepper in fx.peppers.first(skip + peppers)[skip:]:
            accepted = None
            for n in range(1, max_attempts + 1):
                if time.monotonic() - t0 > timeout_s:
                    raise RuntimeError(f"bench did not finish within {timeout_s} s")
                with lock:
                    ctl = state["ctl"]
                att = Attempt(pepper.pepper_id, ctl.nonce)
                bench.attempts.append(att)
                state["attempt"] = att
                if n == 1:
                    for kind, rate in (("reboot", reboot_rate), ("disconnect", disconnect_rate),
                                       ("agent-restart", agent_restart_rate)):
                        if rate and rng.random() < rate:
                            state["armed"] = kind
                            break
                if state["armed"] is not None:
                    # The fault strikes while the agent works on the pepper
                    # (about 20 ms without a move, with the folder camera):
                    # 1..10 ms after the Classify (10 ms for an agent crash, so
                    # that it has acknowledged), or at once when a move comes.
                    # A pepper answered sooner escapes it.
                    delay = 0.01 if state["armed"] == "agent-restart" else rng.uniform(0.001, 0.01)
                    timer = threading.Timer(delay, session_fault)
                    timers.append(timer)
                    timer.start()
                target = None
                if target_at is not None:
                    target = pepper.camera_pose.transform((0.0, 0.0, target_at))
                try:
                    v = ctl.classify(pepper.pepper_id, pepper.camera_pose, target=target)
                    att.outcome, att.verdict = "verdict", v
                except DegradedVerdict as e:
                    att.outcome, att.verdict, att.error = "degraded", e.verdict, e
                except (ControllerClosed, AgentRebooted, LinkReset, AgentBusy, AgentNotResponding,
                        NoVerdict, AgentUnavailable) as e:
                    att.outcome, att.error = type(e).__name__, e
                    att.seq = e.seq
                    continue
                except ClassifyRefused as e:
                    att.outcome, att.error, att.seq = "refused", e, e.seq
                    break
                att.seq = att.verdict.seq
                accepted = att
                break
            state["attempt"] = None
            state["armed"] = None
            bench.peppers.append((pepper.pepper_id, accepted))
        for timer in timers:  # a fault may strike just after the last verdict
            timer.join()
        with lock:
            bench.stats.append(state["ctl"].stats())
            state["ctl"].close()
    finally:
        if state["ctl"] is not None:
            state["ctl"].close()
        bench.agent_stderr = "".join(a.stop() for a in agents)
        modem.close()
        log = d / "decisions.jsonl"
        if log.exists():
            bench.log = [json.loads(line) for line in log.read_text().splitlines() if line]
        bench.elapsed = time.monotonic() - t0
        bench.arm = arm
        logger.removeHandler(records)
        logger.propagate = True
        bench.controller_log = records.lines
        tmp.cleanup()
    return bench


#: Outcomes after which the agent may still be working on the classify.
ORPHANING = ("LinkReset", "AgentNotResponding", "NoVerdict")


def check_invariants(test, b, peppers):
    """What holds in every run, faults or not (as the Rust bench's
    ``check_invariants``): every pepper answered by a verdict; one decision
    log line per executed Classify, matching the verdict accepted; every move
    executed at most once per Classify, and exactly once when the agent
    decided on one for the accepted verdict, unless the controller refused it
    as possibly meant for a classify it had abandoned (then the verdict is
    degraded; counted in ``b.orphan_refusals``)."""
    ctx = (
        "\ncontroller log (tail):\n" + "\n".join(b.controller_log[-30:])
        + f"\nagent stderr (tail):\n{b.agent_stderr[-3000:]}"
    )
    test.assertEqual(len(b.peppers), peppers, ctx)
    for pid, att in b.peppers:
        test.assertIsNotNone(att, f"pepper {pid} got no verdict: " + repr(
            [(a.outcome, a.error) for a in b.attempts if a.pepper_id == pid]) + ctx)
    keys = [(l["controller_nonce"], l["classify_seq"]) for l in b.log]
    test.assertEqual(len(keys), len(set(keys)), "two log lines for one classify")
    for att in b.attempts:
        test.assertLessEqual(len(att.moves), 1, f"classify {att.seq} of pepper {att.pepper_id} moved twice")
    for pid, att in b.peppers:
        v = att.verdict
        lines = [l for l in b.log if l["controller_nonce"] == f"{att.nonce:016x}" and l["classify_seq"] == v.seq]
        test.assertEqual(len(lines), 1, f"pepper {pid}: log lines for classify {v.seq}: {lines}" + ctx)
        line = lines[0]
        test.assertEqual(line["outcome"], "verdict")
        test.assertEqual(line["pepper_id"], pid)
        test.assertEqual(line["verdict"]["mature"], v.mature)
        test.assertEqual(tuple(line["verdict"]["viewpoints"]), v.viewpoints)
        test.assertEqual(f32(line["verdict"]["certainty"]), v.certainty)
        test.assertEqual(line["degraded"], v.degraded)
        decided = bool(line["rule"] and line["rule"]["add_view"])
        reason = line["reason"] or ""
        if decided and not att.moves and reason.startswith("move refused: code 2 classify "):
            # The controller refused the move as possibly for a classify it
            # had abandoned (link reset, no ack, no verdict) and the agent had
            # not answered yet: the verdict is degraded, the arm stayed.
            orphan = int(reason.split()[5])
            failed = [a.seq for a in b.attempts if a.nonce == att.nonce and a.outcome in ORPHANING]
            test.assertIn(orphan, failed, f"pepper {pid}: {reason}")
            test.assertTrue(v.degraded)
            b.orphan_refusals += 1
        else:
            test.assertEqual(len(att.moves), int(decided), f"pepper {pid}: moves {att.moves}, rule {line['rule']}")
        if att.moves:
            test.assertEqual(att.moves[0][0], line["chosen_box"])
        per_pepper = [l for l in b.log if l["pepper_id"] == pid]
        tries = len([a for a in b.attempts if a.pepper_id == pid])
        test.assertTrue(1 <= len(per_pepper) <= tries, f"pepper {pid}: {len(per_pepper)} lines, {tries} attempts")


def looks_at(pose0, target, distance0=0.25, distance=0.25):
    """How far (m) the target camera's optical axis, ``distance`` ahead,
    misses the pepper centre seen from ``pose0`` (``distance0`` along its
    axis): the geometry the agent's MoveTo targets must have."""
    c = pose0.transform((0.0, 0.0, distance0))
    p = target.transform((0.0, 0.0, distance))
    return sum((a - b) ** 2 for a, b in zip(c, p)) ** 0.5

