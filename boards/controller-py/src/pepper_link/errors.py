"""The exceptions of pepper_link.

What :meth:`pepper_link.Controller.classify` raises is a
:class:`ClassifyError` (every one has the ``pepper_id`` and, once the request
was sent, its ``seq``); the integrator's ``move_to`` raises
:class:`MoveRefused` when the arm cannot go where the agent asks.
"""

from __future__ import annotations

from typing import Optional

from .messages import ErrorCode, Verdict

__all__ = [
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
    "refusal_for",
]


class PepperLinkError(Exception):
    """Base of every pepper_link exception."""


class TransportError(PepperLinkError):
    """The serial port failed (unplugged, hung up, cannot be opened). The
    controller handles it itself by reopening the port with backoff; it is
    raised to the caller only when the port cannot be opened at start."""


class MoveRefused(PepperLinkError):
    """Raise this from ``move_to`` when the arm cannot reach the pose: the
    agent gets ``Error{seq, code, text}`` (default code 1, *unreachable*)
    instead of Arrived and answers with a degraded verdict from the views it
    has. ``text`` is cut to 32 UTF-8 bytes on the wire."""

    def __init__(self, text: str = "unreachable", code: int = ErrorCode.UNREACHABLE):
        super().__init__(f"move refused (code {code}, {ErrorCode.name(code)}): {text}")
        if not 1 <= code <= 0xFFFF:
            raise ValueError(f"error code {code} is not in 1..=65535")
        self.code = code
        self.text = text


class ClassifyError(PepperLinkError):
    """A Classify request gave no (usable) verdict."""

    def __init__(self, message: str, pepper_id: int, seq: Optional[int]):
        super().__init__(message)
        self.pepper_id = pepper_id
        self.seq = seq


class AgentUnavailable(ClassifyError):
    """The agent was not up and synchronised (its heartbeats echoing our
    nonce) within the ready timeout; nothing was sent (``seq`` is None)."""


class AgentNotResponding(ClassifyError):
    """No acknowledgement after every resend (``max_sends``)."""


class TargetNotUnderstood(AgentNotResponding):
    """A Classify naming a target (tag 7, protocol revision 2) got no
    acknowledgement after every resend although the agent's heartbeats
    echoed our nonce, and this agent boot has never answered one: it is
    most likely a revision-1 agent, which drops tag 7 unanswered
    (docs/protocol.md section 4.1). Present the pepper without a target
    (the agent then takes the one nearest the optical axis) or update the
    agent. A subclass of :class:`AgentNotResponding`: on a very lossy line it
    can also be that."""


class NoVerdict(ClassifyError):
    """Acknowledged, but no verdict within the classify timeout (every
    resend included)."""


class AgentRebooted(ClassifyError):
    """The agent restarted (new boot nonce) while the request was pending:
    it no longer knows the pepper. The request is not replayed; present the
    pepper again."""

    def __init__(self, message: str, pepper_id: int, seq: Optional[int], old_nonce: int, new_nonce: int):
        super().__init__(message, pepper_id, seq)
        self.old_nonce = old_nonce
        self.new_nonce = new_nonce


class LinkReset(ClassifyError):
    """The serial port was reopened while the request was pending; it is not
    replayed (the agent may have answered into the dead link). Present the
    pepper again (a new number)."""


class ControllerClosed(ClassifyError):
    """The controller was closed while the request was pending."""


class ProtocolError(ClassifyError):
    """The agent's answer breaks the protocol (e.g. a verdict for another pepper)."""


class DegradedVerdict(ClassifyError):
    """The agent answered, but a move it decided on did not complete
    (refused, not acknowledged, timed out) or its frame was unusable: the verdict
    rests on fewer views than the agent wanted. ``verdict`` is the verdict
    (``verdict.degraded`` is true); ``move_error`` is the exception
    ``move_to`` raised for it, if it did. Pass ``allow_degraded=True`` to
    :meth:`~pepper_link.Controller.classify` to get such verdicts returned."""

    def __init__(self, verdict: Verdict, move_error: Optional[BaseException] = None):
        why = f" (move_to raised {move_error!r})" if move_error is not None else ""
        super().__init__(
            f"degraded verdict for pepper {verdict.pepper_id}: mature={verdict.mature}, "
            f"certainty {verdict.certainty:.3f}, views {list(verdict.viewpoints)}{why}",
            verdict.pepper_id,
            verdict.seq,
        )
        self.verdict = verdict
        self.move_error = move_error


class ClassifyRefused(ClassifyError):
    """The agent answered the Classify with an error report (``code``, ``text``)."""

    def __init__(self, pepper_id: int, seq: Optional[int], code: int, text: str):
        super().__init__(
            f"agent refused pepper {pepper_id} (classify {seq}): code {code} "
            f"({ErrorCode.name(code)}): {text}",
            pepper_id,
            seq,
        )
        self.code = code
        self.text = text


class BadRequest(ClassifyRefused):
    """Code 2: the agent found the request malformed (e.g. a bad pose)."""


class AgentBusy(ClassifyRefused):
    """Code 3: the agent's queue is full; try again shortly."""


class CameraFailure(ClassifyRefused):
    """Code 4: the agent's camera gave no usable frame."""


class NoPepperFound(ClassifyRefused):
    """Code 5: the agent found no pepper in the image."""


class AgentInternalError(ClassifyRefused):
    """Code 6: another failure inside the agent."""


class PepperRecorded(ClassifyRefused):
    """Code 7: the agent is ``pepper-agent record``; the pepper's six views
    were saved to its dataset. Not a failure (see
    :meth:`~pepper_link.Controller.record`)."""


class PepperAbandoned(ClassifyRefused):
    """Code 8: the agent dropped the Classify after a link reset (section
    3.1 of the spec); present the pepper again."""


_BY_CODE = {
    ErrorCode.BAD_REQUEST: BadRequest,
    ErrorCode.BUSY: AgentBusy,
    ErrorCode.CAMERA: CameraFailure,
    ErrorCode.NO_PEPPER: NoPepperFound,
    ErrorCode.INTERNAL: AgentInternalError,
    ErrorCode.RECORDED: PepperRecorded,
    ErrorCode.ABANDONED: PepperAbandoned,
}


def refusal_for(pepper_id: int, seq: Optional[int], code: int, text: str) -> ClassifyRefused:
    """The :class:`ClassifyRefused` subclass for an error code."""
    return _BY_CODE.get(code, ClassifyRefused)(pepper_id, seq, code, text)
