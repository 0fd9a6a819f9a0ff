"""Reads the golden vectors of docs/protocol.md (section 7) and the Rust
``Debug`` text of their ``value`` lines, to build the messages they describe
independently of the byte columns."""

import os
import pathlib
import re
import struct

from pepper_link.messages import Ack, Arrived, Classify, ErrorReport, Heartbeat, MoveTo, Pose, Verdict


def repo_root() -> pathlib.Path:
    """The pepper-agent checkout (``PEPPER_REPO``, or three levels up)."""
    env = os.environ.get("PEPPER_REPO")
    if env:
        return pathlib.Path(env)
    return pathlib.Path(__file__).resolve().parents[3]


def spec_text() -> str:
    return (repo_root() / "docs" / "protocol.md").read_text(encoding="utf-8")


def vector_block(text: str) -> str:
    """The fenced block of section 7 of the spec."""
    i = text.index("## 7. Golden vectors")
    start = text.index("```\n", i) + 4
    end = text.index("```", start)
    return text[start:end]


ENTRY = re.compile(r"\[(\w+)\]\nvalue   (.*)\nmessage (.*)\ncrc32   (\w+)\nframe   (.*)")


def vectors(block: str):
    """``(name, value_text, message, crc, frame)`` per entry."""
    out = []
    for name, value, msg, crc, frame in ENTRY.findall(block):
        out.append(
            (
                name,
                value,
                bytes.fromhex(msg.replace(" ", "")),
                int(crc, 16),
                bytes.fromhex(frame.replace(" ", "")),
            )
        )
    return out


# ------------------------------------------------------------ Debug parser

TOKEN = re.compile(
    r"\s*(?:(?P<num>-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?)|(?P<str>\"(?:[^\"\\]|\\.)*\")|(?P<id>[A-Za-z_]\w*)|(?P<p>[(){}\[\],:]))"
)


def _tokens(text):
    pos = 0
    out = []
    while pos < len(text):
        m = TOKEN.match(text, pos)
        if not m or m.end() == pos:
            if text[pos:].strip() == "":
                break
            raise ValueError(f"cannot parse {text[pos:pos + 20]!r}")
        pos = m.end()
        kind = m.lastgroup
        out.append((kind, m.group(kind)))
    return out


def parse_debug(text):
    """Rust ``Debug`` output as nested Python: a struct is
    ``(name, {field: value})``, a tuple struct ``(name, [values])``."""
    toks = _tokens(text)
    pos = 0

    def peek():
        return toks[pos] if pos < len(toks) else (None, None)

    def expect(p):
        nonlocal pos
        if toks[pos] != ("p", p):
            raise ValueError(f"expected {p!r}, got {toks[pos]!r}")
        pos += 1

    def value():
        nonlocal pos
        kind, tok = toks[pos]
        pos += 1
        if kind == "num":
            return float(tok) if any(c in tok for c in ".eE") else int(tok)
        if kind == "str":
            return bytes(tok[1:-1], "utf-8").decode("unicode_escape")
        if kind == "p" and tok == "[":
            items = []
            while peek() != ("p", "]"):
                items.append(value())
                if peek() == ("p", ","):
                    pos += 1
            expect("]")
            return items
        if kind == "id":
            if tok in ("true", "false"):
                return tok == "true"
            if tok == "None":
                return None
            if peek() == ("p", "("):
                pos += 1
                items = []
                while peek() != ("p", ")"):
                    items.append(value())
                    if peek() == ("p", ","):
                        pos += 1
                expect(")")
                if tok == "Some":
                    return items[0]
                return (tok, items)
            if peek() == ("p", "{"):
                pos += 1
                fields = {}
                while peek() != ("p", "}"):
                    _, name = toks[pos]
                    pos += 1
                    expect(":")
                    fields[name] = value()
                    if peek() == ("p", ","):
                        pos += 1
                expect("}")
                return (tok, fields)
            return (tok, None)
        raise ValueError(f"unexpected token {tok!r}")

    v = value()
    if pos != len(toks):
        raise ValueError(f"trailing tokens {toks[pos:]!r}")
    return v


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def _pose(v):
    name, fields = v
    assert name == "Pose", v
    return Pose([f32(x) for x in fields["xyz"]], [f32(x) for x in fields["xyzw"]])


def message_from_debug(text):
    """The message a golden vector's ``value`` line describes."""
    variant, (inner,) = parse_debug(text)
    _, f = inner
    if variant == "Classify":
        target = f.get("target")
        if target is not None:
            target = tuple(f32(x) for x in target)
        return Classify(f["seq"], f["pepper_id"], _pose(f["camera"]), target)
    if variant == "MoveTo":
        return MoveTo(f["seq"], f["viewpoint"], _pose(f["target"]))
    if variant == "Ack":
        return Ack(f["seq"])
    if variant == "Arrived":
        return Arrived(f["seq"], _pose(f["reached"]))
    if variant == "Verdict":
        return Verdict(
            f["seq"],
            f["pepper_id"],
            f["mature"],
            f32(f["certainty"]),
            tuple(f["viewpoints"]),
            f32(f["expected_gain_eur"]),
            f32(f["cost_eur"]),
            f["degraded"],
        )
    if variant == "Error":
        code_name, (code,) = f["code"]
        assert code_name == "ErrorCode"
        return ErrorReport(f["seq"], code, f["text"])
    if variant == "Heartbeat":
        return Heartbeat(f["nonce"], f["peer_nonce"], f["count"])
    raise ValueError(f"unknown variant {variant}")
