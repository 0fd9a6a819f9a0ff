"""pepper_link: the arm controller's side of the pepper-agent wire protocol
(docs/protocol.md of the pepper-agent repository), in pure Python over
pyserial.

The integrator writes ``move_to(viewpoint, target_pose) -> reached_pose`` and
a loop that presents peppers::

    from pepper_link import Controller, Pose, DegradedVerdict

    def move_to(viewpoint: int, target: Pose) -> Pose:
        ...  # command the arm; return the camera pose reached

    with Controller("/dev/ttyUSB0", move_to) as ctl:
        for pepper_id, camera_pose in peppers():   # camera at viewpoint 0
            verdict = ctl.classify(pepper_id, camera_pose)
            # or name the pepper (its centre, base frame, e.g. from your
            # detector): ctl.classify(pepper_id, camera_pose, target=(x, y, z))
            print(pepper_id, verdict.mature, verdict.certainty)

Modules: :mod:`~pepper_link.messages` (the messages, postcard
encoding), :mod:`~pepper_link.framing` (COBS, CRC-32, the receiver),
:mod:`~pepper_link.reliability` (sequence numbers, acks and resends, reply
cache, heartbeats and nonces; no I/O), :mod:`~pepper_link.controller` (the
threaded controller), :mod:`~pepper_link.transport` (pyserial),
:mod:`~pepper_link.errors`, :mod:`~pepper_link.sim` (a simulated arm).
"""

from .controller import Controller, MoveFunction
from .errors import (
    AgentBusy,
    AgentInternalError,
    AgentNotResponding,
    AgentRebooted,
    AgentUnavailable,
    BadRequest,
    CameraFailure,
    ClassifyError,
    ClassifyRefused,
    ControllerClosed,
    DegradedVerdict,
    LinkReset,
    MoveRefused,
    NoPepperFound,
    NoVerdict,
    PepperLinkError,
    PepperRecorded,
    PepperAbandoned,
    ProtocolError,
    TargetNotUnderstood,
    TransportError,
)
from .framing import FrameDecoder, FrameError, decode_frame, encode_frame
from .messages import (
    Ack,
    Arrived,
    Classify,
    ErrorCode,
    ErrorReport,
    Heartbeat,
    MoveTo,
    Pose,
    Verdict,
    decode_message,
    encode_message,
)
from .reliability import HeartbeatConfig, RetryPolicy
from .transport import SerialTransport, Transport

__version__ = "0.1.0"

__all__ = [
    "Controller",
    "MoveFunction",
    "Pose",
    "Verdict",
    "Classify",
    "MoveTo",
    "Ack",
    "Arrived",
    "ErrorReport",
    "Heartbeat",
    "ErrorCode",
    "encode_message",
    "decode_message",
    "encode_frame",
    "decode_frame",
    "FrameDecoder",
    "FrameError",
    "RetryPolicy",
    "HeartbeatConfig",
    "Transport",
    "SerialTransport",
    "PepperLinkError",
    "TransportError",
    "MoveRefused",
    "ClassifyError",
    "AgentUnavailable",
    "AgentNotResponding",
    "TargetNotUnderstood",
    "NoVerdict",
    "AgentRebooted",
    "LinkReset",
    "ControllerClosed",
    "ProtocolError",
    "DegradedVerdict",
    "ClassifyRefused",
    "BadRequest",
    "AgentBusy",
    "CameraFailure",
    "NoPepperFound",
    "AgentInternalError",
    "PepperRecorded",
    "PepperAbandoned",
]
