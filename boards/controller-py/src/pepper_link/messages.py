"""The messages of the protocol and their postcard encoding
(docs/protocol.md, section 4): the seven of revision 1 (tags 0..=6) and, in
revision 2, tag 7 (``ClassifyTarget``), a :class:`Classify` that names its
target (section 4.1). A :class:`Classify` without a target is encoded as
tag 0, byte for byte as in revision 1.

postcard rules used here: ``u8``/``bool`` one byte (``bool`` only 0 or 1);
``u16``/``u32`` unsigned LEB128 varints (at most 3 and 5 bytes); the nonces
``u64`` fixint, 8 bytes little-endian; ``f32`` 4 bytes IEEE-754
little-endian; structs are their fields in order; the message tag is a
varint ``u32``; ``Option`` is ``00`` or ``01`` then the value; ``Vec`` and
``String`` are a length varint then the bytes.

Decoding follows postcard 1.x exactly (the agent's decoder): a varint may use
more bytes than needed (``80 00`` is 0) but not more than its type allows,
and its last byte may not carry bits beyond the type's width. Anything else
raises :class:`MessageDecodeError` naming the byte offset.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Optional, Tuple, Union

__all__ = [
    "Pose",
    "Classify",
    "MoveTo",
    "Ack",
    "Arrived",
    "Verdict",
    "ErrorReport",
    "Heartbeat",
    "Message",
    "ErrorCode",
    "MessageDecodeError",
    "CLASSIFY_TARGET_TAG",
    "TARGET_DEPTH_M",
    "MAX_VIEWPOINTS",
    "MAX_ERROR_TEXT",
    "UNIT_TOLERANCE",
    "encode_message",
    "decode_message",
    "message_kind",
    "request_seq",
    "reply_seq",
]

#: Capacity of :attr:`Verdict.viewpoints` (the paper's six viewpoints).
MAX_VIEWPOINTS = 6
#: Capacity of :attr:`ErrorReport.text`, in UTF-8 bytes.
MAX_ERROR_TEXT = 32
#: How far from 1 a pose quaternion's norm may be (section 4, "Pose").
UNIT_TOLERANCE = 1e-3

U8_MAX = 0xFF
U16_MAX = 0xFFFF
U32_MAX = 0xFFFF_FFFF
U64_MAX = 0xFFFF_FFFF_FFFF_FFFF


class ErrorCode:
    """The error codes of section 4 (``u16``; codes >= 256 are private)."""

    UNREACHABLE = 1
    """The arm cannot reach the pose (reply to MoveTo)."""
    BAD_REQUEST = 2
    """The request is malformed (bad pose, unknown viewpoint)."""
    BUSY = 3
    """The receiver is busy (the agent's queue is full; the arm is moving)."""
    CAMERA = 4
    """The agent's camera failed."""
    NO_PEPPER = 5
    """The agent found no pepper in the image."""
    INTERNAL = 6
    """Any other internal failure."""
    RECORDED = 7
    """``pepper-agent record``: the pepper's six views were saved (not a failure)."""
    ABANDONED = 8
    """The agent dropped the Classify after a link reset: present the pepper
    again (a new number)."""

    NAMES = {
        1: "unreachable",
        2: "bad request",
        3: "busy",
        4: "camera failure",
        5: "no pepper found",
        6: "internal",
        7: "recorded",
        8: "abandoned",
    }

    @classmethod
    def name(cls, code: int) -> str:
        """A readable name of ``code`` (``private 300`` for codes >= 256)."""
        if code in cls.NAMES:
            return cls.NAMES[code]
        return f"private {code}" if code >= 256 else f"unknown {code}"


def _f32(x: float) -> float:
    """``x`` rounded to the nearest f32 (what goes on the wire)."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


@dataclass(frozen=True)
class Pose:
    """A camera-to-base transform: translation ``xyz`` in metres (robot base
    frame) and a unit quaternion ``xyzw`` (vector part first, scalar last).
    The camera frame is RealSense's: x right, y down, z forward. 28 bytes on
    the wire (seven f32); values are rounded to f32 when encoded."""

    xyz: Tuple[float, float, float]
    xyzw: Tuple[float, float, float, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "xyz", tuple(float(v) for v in self.xyz))
        object.__setattr__(self, "xyzw", tuple(float(v) for v in self.xyzw))
        if len(self.xyz) != 3 or len(self.xyzw) != 4:
            raise ValueError(
                f"pose needs 3 translation and 4 quaternion components, got "
                f"{len(self.xyz)} and {len(self.xyzw)}"
            )

    @staticmethod
    def identity() -> "Pose":
        """The identity pose (origin, no rotation)."""
        return Pose((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))

    def rounded(self) -> "Pose":
        """This pose as it goes on the wire and comes back: every component
        rounded to f32 (what a receiver compares with)."""
        return Pose(tuple(_f32(v) for v in self.xyz), tuple(_f32(v) for v in self.xyzw))  # type: ignore[arg-type]

    def problem(self) -> Optional[str]:
        """Why a receiver would reject this pose, in a few words (a
        non-finite component; a quaternion norm more than 1e-3 from 1,
        checked at f32 precision as the agent does), or ``None`` when it is
        usable."""
        if not all(_finite_f32(v) for v in self.xyz):
            return "xyz not finite"
        if not all(_finite_f32(v) for v in self.xyzw):
            return "xyzw not finite"
        norm = math.sqrt(sum(_f32(v) ** 2 for v in self.xyzw))
        if abs(norm - 1.0) > UNIT_TOLERANCE:
            return f"quaternion norm {norm:.4g}, not 1"
        return None

    def rotate(self, v: Tuple[float, float, float]) -> Tuple[float, float, float]:
        """Rotates the vector ``v`` by this pose's (normalised) quaternion:
        a camera-frame direction in the base frame."""
        x, y, z, w = self.xyzw
        n = math.sqrt(x * x + y * y + z * z + w * w)
        x, y, z, w = x / n, y / n, z / n, w / n
        # v' = v + 2 w (q x v) + 2 q x (q x v)
        cx = y * v[2] - z * v[1]
        cy = z * v[0] - x * v[2]
        cz = x * v[1] - y * v[0]
        ccx = y * cz - z * cy
        ccy = z * cx - x * cz
        ccz = x * cy - y * cx
        return (
            v[0] + 2.0 * (w * cx + ccx),
            v[1] + 2.0 * (w * cy + ccy),
            v[2] + 2.0 * (w * cz + ccz),
        )

    def transform(self, p: Tuple[float, float, float]) -> Tuple[float, float, float]:
        """Maps the camera-frame point ``p`` to the base frame: ``R p + t``."""
        r = self.rotate(p)
        return (r[0] + self.xyz[0], r[1] + self.xyz[1], r[2] + self.xyz[2])

    def inverse_transform(self, p: Tuple[float, float, float]) -> Tuple[float, float, float]:
        """Maps the base-frame point ``p`` to the camera frame: ``R^T (p - t)``."""
        x, y, z, w = self.xyzw
        inverse = Pose((0.0, 0.0, 0.0), (-x, -y, -z, w))
        return inverse.rotate((p[0] - self.xyz[0], p[1] - self.xyz[1], p[2] - self.xyz[2]))


def _finite_f32(v: float) -> bool:
    """``v`` is finite and stays finite as an f32."""
    if not math.isfinite(v):
        return False
    try:
        return math.isfinite(_f32(v))
    except OverflowError:
        return False


#: The agent refuses (code 2, bad request) a target whose depth along the
#: optical axis of the camera at viewpoint 0 is outside this range, metres
#: (docs/protocol.md section 4.1).
TARGET_DEPTH_M = (0.01, 2.0)


@dataclass(frozen=True)
class Classify:
    """Controller to agent, request: the camera is at the pepper's
    viewpoint 0; classify it. Answered by :class:`Verdict` (or an error).

    ``target`` (revision 2) names the pepper: the controller's estimate of
    its centre ``(x, y, z)`` in metres, robot base frame. Without one
    (``None``) the message is tag 0, as in revision 1, and the agent takes
    the pepper nearest the optical axis; with one it is tag 7
    (``ClassifyTarget``), which a revision-1 agent does not understand: it
    drops the frame and never acknowledges it."""

    seq: int
    pepper_id: int
    camera: Pose
    target: Optional[Tuple[float, float, float]] = None

    def __post_init__(self) -> None:
        if self.target is not None:
            t = tuple(float(v) for v in self.target)
            if len(t) != 3:
                raise ValueError(f"classify.target needs 3 components, got {len(t)}")
            object.__setattr__(self, "target", t)

    def target_problem(self) -> Optional[str]:
        """Why the agent would refuse the target, in the words of its
        error text (a non-finite coordinate; not in front of the camera, or
        beyond 2 m, along its optical axis), or ``None``."""
        if self.target is None:
            return None
        if not all(_finite_f32(v) for v in self.target):
            return "target not finite"
        depth = self.camera.inverse_transform(self.target)[2]
        lo, hi = TARGET_DEPTH_M
        if not depth >= lo:
            return f"target not in front (z {depth:.2f} m)"
        if depth > hi:
            return f"target beyond 2 m (z {depth:.2f} m)"
        return None


@dataclass(frozen=True)
class MoveTo:
    """Tag 1, agent to controller, request: move the camera to ``target``
    (paper viewpoint ``viewpoint``, 0..=5). Answered by :class:`Arrived`, or
    an :class:`ErrorReport` when the arm cannot go there."""

    seq: int
    viewpoint: int
    target: Pose


@dataclass(frozen=True)
class Ack:
    """Tag 2, both directions: request ``seq`` (the receiver's own number)
    was received. Every copy of a request is acknowledged."""

    seq: int


@dataclass(frozen=True)
class Arrived:
    """Tag 3, controller to agent, reply to MoveTo ``seq``: the pose reached."""

    seq: int
    reached: Pose


@dataclass(frozen=True)
class Verdict:
    """Tag 4, agent to controller, reply to Classify ``seq``.

    ``certainty`` is p_class (0..1); ``viewpoints`` the views used, in order
    (``(0,)`` or ``(0, j)``); ``expected_gain_eur`` = (p_adv - p_class) *
    c_pepper and ``cost_eur`` = t_av * c_robot are both sides of the paper's
    eq. 1; ``degraded`` is true when a decided move did not complete."""

    seq: int
    pepper_id: int
    mature: bool
    certainty: float
    viewpoints: Tuple[int, ...]
    expected_gain_eur: float
    cost_eur: float
    degraded: bool

    def __post_init__(self) -> None:
        object.__setattr__(self, "viewpoints", tuple(self.viewpoints))


@dataclass(frozen=True)
class ErrorReport:
    """Tag 5, both directions: with ``seq`` set, the final reply refusing
    request ``seq``; with ``seq=None`` a notice. ``text`` is at most 32 bytes
    of UTF-8 (use :meth:`new` to cut a longer text)."""

    seq: Optional[int]
    code: int
    text: str

    @staticmethod
    def new(seq: Optional[int], code: int, text: str) -> "ErrorReport":
        """An error whose text is cut at a character boundary to fit 32
        UTF-8 bytes (as the agent's ``ErrorReport::new``)."""
        out = ""
        size = 0
        for ch in text:
            n = len(ch.encode("utf-8"))
            if size + n > MAX_ERROR_TEXT:
                break
            out += ch
            size += n
        return ErrorReport(seq, code, out)


@dataclass(frozen=True)
class Heartbeat:
    """Tag 6, both directions, every 500 ms: ``nonce`` is the sender's boot
    nonce, ``peer_nonce`` the last nonce it heard from the receiver (0 if
    none), ``count`` the heartbeats it sent since boot."""

    nonce: int
    peer_nonce: int
    count: int


Message = Union[Classify, MoveTo, Ack, Arrived, Verdict, ErrorReport, Heartbeat]

_TAGS = {Classify: 0, MoveTo: 1, Ack: 2, Arrived: 3, Verdict: 4, ErrorReport: 5, Heartbeat: 6}
#: Revision 2: a Classify with a target.
CLASSIFY_TARGET_TAG = 7
_KINDS = {
    Classify: "classify",
    MoveTo: "move",
    Ack: "ack",
    Arrived: "arrived",
    Verdict: "verdict",
    ErrorReport: "error",
    Heartbeat: "heartbeat",
}


def message_kind(msg: Message) -> str:
    """The message's name, as the agent logs it (``classify``, ``move``, ...)."""
    return _KINDS[type(msg)]


def request_seq(msg: Message) -> Optional[int]:
    """The sender's own number if ``msg`` is a request (Classify, MoveTo)."""
    if isinstance(msg, (Classify, MoveTo)):
        return msg.seq
    return None


def reply_seq(msg: Message) -> Optional[int]:
    """The number of the request ``msg`` answers, if it is a reply (Arrived,
    Verdict, or an ErrorReport with a ``seq``)."""
    if isinstance(msg, (Arrived, Verdict, ErrorReport)):
        return msg.seq
    return None


# ---------------------------------------------------------------- encoding


def _varint(value: int, max_value: int, what: str) -> bytes:
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value <= max_value:
        raise ValueError(f"{what} = {value!r} is not an integer in 0..={max_value}")
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def _u8(value: int, what: str) -> bytes:
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value <= U8_MAX:
        raise ValueError(f"{what} = {value!r} is not an integer in 0..=255")
    return bytes([value])


def _bool(value: bool, what: str) -> bytes:
    if not isinstance(value, bool):
        raise ValueError(f"{what} = {value!r} is not a bool")
    return b"\x01" if value else b"\x00"


def _f32_bytes(value: float, what: str) -> bytes:
    try:
        return struct.pack("<f", float(value))
    except (OverflowError, TypeError, ValueError) as e:
        raise ValueError(f"{what} = {value!r} is not representable as f32: {e}") from None


def _pose(p: Pose, what: str) -> bytes:
    if not isinstance(p, Pose):
        raise ValueError(f"{what} is not a Pose: {p!r}")
    return b"".join(_f32_bytes(v, f"{what}.xyz") for v in p.xyz) + b"".join(
        _f32_bytes(v, f"{what}.xyzw") for v in p.xyzw
    )


def _u64_fixint(value: int, what: str) -> bytes:
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value <= U64_MAX:
        raise ValueError(f"{what} = {value!r} is not an integer in 0..=2**64-1")
    return value.to_bytes(8, "little")


def encode_message(msg: Message) -> bytes:
    """The postcard encoding of ``msg`` (the ``message`` bytes of the spec's
    golden vectors). Raises :class:`ValueError` naming the field when a
    value is out of its type's range."""
    tag = _TAGS.get(type(msg))
    if tag is None:
        raise ValueError(f"not a protocol message: {msg!r}")
    if isinstance(msg, Classify) and msg.target is not None:
        tag = CLASSIFY_TARGET_TAG
    out = bytearray(_varint(tag, U32_MAX, "tag"))
    if isinstance(msg, Classify):
        out += _varint(msg.seq, U32_MAX, "classify.seq")
        out += _varint(msg.pepper_id, U32_MAX, "classify.pepper_id")
        out += _pose(msg.camera, "classify.camera")
        if msg.target is not None:
            out += b"".join(_f32_bytes(v, "classify.target") for v in msg.target)
    elif isinstance(msg, MoveTo):
        out += _varint(msg.seq, U32_MAX, "move.seq")
        out += _u8(msg.viewpoint, "move.viewpoint")
        out += _pose(msg.target, "move.target")
    elif isinstance(msg, Ack):
        out += _varint(msg.seq, U32_MAX, "ack.seq")
    elif isinstance(msg, Arrived):
        out += _varint(msg.seq, U32_MAX, "arrived.seq")
        out += _pose(msg.reached, "arrived.reached")
    elif isinstance(msg, Verdict):
        out += _varint(msg.seq, U32_MAX, "verdict.seq")
        out += _varint(msg.pepper_id, U32_MAX, "verdict.pepper_id")
        out += _bool(msg.mature, "verdict.mature")
        out += _f32_bytes(msg.certainty, "verdict.certainty")
        if len(msg.viewpoints) > MAX_VIEWPOINTS:
            raise ValueError(
                f"verdict.viewpoints has {len(msg.viewpoints)} entries, at most {MAX_VIEWPOINTS}"
            )
        out += _varint(len(msg.viewpoints), U64_MAX, "verdict.viewpoints length")
        for v in msg.viewpoints:
            out += _u8(v, "verdict.viewpoints[]")
        out += _f32_bytes(msg.expected_gain_eur, "verdict.expected_gain_eur")
        out += _f32_bytes(msg.cost_eur, "verdict.cost_eur")
        out += _bool(msg.degraded, "verdict.degraded")
    elif isinstance(msg, ErrorReport):
        if msg.seq is None:
            out += b"\x00"
        else:
            out += b"\x01" + _varint(msg.seq, U32_MAX, "error.seq")
        out += _varint(msg.code, U16_MAX, "error.code")
        text = msg.text.encode("utf-8")
        if len(text) > MAX_ERROR_TEXT:
            raise ValueError(
                f"error.text is {len(text)} UTF-8 bytes, at most {MAX_ERROR_TEXT} "
                f"(ErrorReport.new cuts it)"
            )
        out += _varint(len(text), U64_MAX, "error.text length") + text
    elif isinstance(msg, Heartbeat):
        out += _u64_fixint(msg.nonce, "heartbeat.nonce")
        out += _u64_fixint(msg.peer_nonce, "heartbeat.peer_nonce")
        out += _varint(msg.count, U32_MAX, "heartbeat.count")
    return bytes(out)


# ---------------------------------------------------------------- decoding


class MessageDecodeError(ValueError):
    """The bytes are not a message. ``offset`` is the byte where decoding
    stopped; ``reason`` says what was wrong there."""

    def __init__(self, reason: str, offset: int):
        super().__init__(f"{reason} at byte {offset}")
        self.reason = reason
        self.offset = offset


class _Reader:
    def __init__(self, data: bytes):
        self.data = data
        self.pos = 0

    def byte(self, what: str) -> int:
        if self.pos >= len(self.data):
            raise MessageDecodeError(f"unexpected end of message in {what}", self.pos)
        b = self.data[self.pos]
        self.pos += 1
        return b

    def take(self, n: int, what: str) -> bytes:
        if self.pos + n > len(self.data):
            raise MessageDecodeError(f"unexpected end of message in {what}", len(self.data))
        out = self.data[self.pos : self.pos + n]
        self.pos += n
        return bytes(out)

    def varint(self, bits: int, what: str) -> int:
        """postcard's varint: at most ceil(bits / 7) bytes; the last one may
        not carry bits beyond ``bits``; non-minimal encodings are accepted."""
        max_bytes = (bits + 6) // 7
        last_max = (1 << (bits - 7 * (max_bytes - 1))) - 1
        start = self.pos
        out = 0
        for i in range(max_bytes):
            b = self.byte(what)
            out |= (b & 0x7F) << (7 * i)
            if not b & 0x80:
                if i == max_bytes - 1 and b > last_max:
                    raise MessageDecodeError(f"bad varint in {what}", start)
                return out
        raise MessageDecodeError(f"bad varint in {what}", start)

    def u8(self, what: str) -> int:
        return self.byte(what)

    def boolean(self, what: str) -> bool:
        at = self.pos
        b = self.byte(what)
        if b > 1:
            raise MessageDecodeError(f"bad bool 0x{b:02x} in {what}", at)
        return b == 1

    def f32(self, what: str) -> float:
        return struct.unpack("<f", self.take(4, what))[0]

    def pose(self, what: str) -> Pose:
        vals = struct.unpack("<7f", self.take(28, what))
        return Pose(vals[:3], vals[3:])


def decode_message(data: bytes) -> Tuple[Message, bytes]:
    """Decodes one message from the start of ``data``; returns it and the
    bytes after it (a frame must have none: see
    :func:`pepper_link.framing.decode_frame`)."""
    r = _Reader(bytes(data))
    at = r.pos
    tag = r.varint(32, "message tag")
    msg: Message
    if tag == 0:
        msg = Classify(r.varint(32, "classify.seq"), r.varint(32, "classify.pepper_id"), r.pose("classify.camera"))
    elif tag == 1:
        msg = MoveTo(r.varint(32, "move.seq"), r.u8("move.viewpoint"), r.pose("move.target"))
    elif tag == 2:
        msg = Ack(r.varint(32, "ack.seq"))
    elif tag == 3:
        msg = Arrived(r.varint(32, "arrived.seq"), r.pose("arrived.reached"))
    elif tag == 4:
        seq = r.varint(32, "verdict.seq")
        pepper_id = r.varint(32, "verdict.pepper_id")
        mature = r.boolean("verdict.mature")
        certainty = r.f32("verdict.certainty")
        n_at = r.pos
        n = r.varint(64, "verdict.viewpoints length")
        if n > MAX_VIEWPOINTS:
            raise MessageDecodeError(
                f"verdict.viewpoints has length {n}, at most {MAX_VIEWPOINTS}", n_at
            )
        viewpoints = tuple(r.u8("verdict.viewpoints[]") for _ in range(n))
        gain = r.f32("verdict.expected_gain_eur")
        cost = r.f32("verdict.cost_eur")
        degraded = r.boolean("verdict.degraded")
        msg = Verdict(seq, pepper_id, mature, certainty, viewpoints, gain, cost, degraded)
    elif tag == 5:
        opt_at = r.pos
        opt = r.byte("error.seq")
        if opt == 0:
            seq: Optional[int] = None
        elif opt == 1:
            seq = r.varint(32, "error.seq")
        else:
            raise MessageDecodeError(f"bad option tag 0x{opt:02x} in error.seq", opt_at)
        code = r.varint(16, "error.code")
        n_at = r.pos
        n = r.varint(64, "error.text length")
        if n > MAX_ERROR_TEXT:
            raise MessageDecodeError(f"error.text has length {n}, at most {MAX_ERROR_TEXT}", n_at)
        raw = r.take(n, "error.text")
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            raise MessageDecodeError("error.text is not UTF-8", n_at) from None
        msg = ErrorReport(seq, code, text)
    elif tag == 6:
        nonce = int.from_bytes(r.take(8, "heartbeat.nonce"), "little")
        peer = int.from_bytes(r.take(8, "heartbeat.peer_nonce"), "little")
        msg = Heartbeat(nonce, peer, r.varint(32, "heartbeat.count"))
    elif tag == CLASSIFY_TARGET_TAG:
        seq = r.varint(32, "classify.seq")
        pepper_id = r.varint(32, "classify.pepper_id")
        camera = r.pose("classify.camera")
        target = struct.unpack("<3f", r.take(12, "classify.target"))
        msg = Classify(seq, pepper_id, camera, target)
    else:
        raise MessageDecodeError(f"unknown message tag {tag}", at)
    return msg, bytes(r.data[r.pos :])
