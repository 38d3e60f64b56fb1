"""The viewer's wire protocol: client messages (validated) and server frames (packed).

Client -> server: JSON text messages, each an object with a "type" (see SCHEMA).
Server -> client: JSON text messages ("info", "state", "stats", "error") and
binary frames: b"LFV1", a little-endian uint32 header length, the JSON header,
then the encoded atlas of views (docs/viewer.md).
"""

from __future__ import annotations

import json
import math
import struct

import numpy as np

MAGIC = b"LFV1"
MAX_MESSAGE_BYTES = 16 * 1024  # a client message above this is answered with an error
MAX_TF_POINTS = 64
MAX_INT_DIGITS = 40  # a JSON integer longer than this is refused before it is converted


class MessageError(ValueError):
    """A client message that is not valid; the text is sent back in an error reply."""


def _number(lo, hi):
    def check(name, v):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise MessageError(f"{name} must be a finite number, got {v!r}")
        if not lo <= v <= hi:
            raise MessageError(f"{name} must lie in [{lo}, {hi}], got {v!r}")
        return float(v)

    return check


def _integer(lo, hi):
    def check(name, v):
        if isinstance(v, bool) or not isinstance(v, int):
            raise MessageError(f"{name} must be an integer, got {v!r}")
        if not lo <= v <= hi:
            raise MessageError(f"{name} must lie in [{lo}, {hi}], got {v!r}")
        return v

    return check


def _boolean(name, v):
    if not isinstance(v, bool):
        raise MessageError(f"{name} must be true or false, got {v!r}")
    return v


def _text(name, v):
    if not isinstance(v, str) or not 0 < len(v) <= 64:
        raise MessageError(f"{name} must be a short string, got {v!r}")
    return v


def _points(name, v):
    if not isinstance(v, list) or not 2 <= len(v) <= MAX_TF_POINTS:
        raise MessageError(f"{name} must be a list of 2 to {MAX_TF_POINTS} [x, opacity] pairs")
    unit = _number(0.0, 1.0)
    out = []
    for k, p in enumerate(v):
        if not isinstance(p, list) or len(p) != 2:
            raise MessageError(f"{name}[{k}] must be an [x, opacity] pair, got {p!r}")
        out.append((unit(f"{name}[{k}][0]", p[0]), unit(f"{name}[{k}][1]", p[1])))
    xs = [x for x, _ in out]
    if xs != sorted(xs):
        raise MessageError(f"{name} must be sorted by x")
    return out


def _range(name, v):
    if not isinstance(v, list) or len(v) != 2:
        raise MessageError(f"{name} must be a [lo, hi] pair, got {v!r}")
    lo, hi = (_number(-1e30, 1e30)(f"{name}[{k}]", x) for k, x in enumerate(v))
    if not lo < hi:
        raise MessageError(f"{name} must have lo < hi, got {v!r}")
    # The renderer divides by hi - lo in float32: the pair must stay an interval there.
    lo32, hi32 = np.float32(lo), np.float32(hi)
    if not hi32 > lo32:
        raise MessageError(f"{name} {[lo, hi]} is too narrow: lo and hi are equal in float32")
    return (lo, hi)


def _choice(*values):
    def check(name, v):
        if v not in values:
            raise MessageError(f"{name} must be one of {', '.join(values)}, got {v!r}")
        return v

    return check


def _note(name, v):
    if not isinstance(v, str) or len(v) > 300:
        raise MessageError(f"{name} must be a string of at most 300 characters")
    return v


# type -> {field: (checker, required)}
SCHEMA = {
    "ack": {"frame": (_integer(0, 2**53), True)},
    "play": {},
    "pause": {},
    "step": {"delta": (_integer(-10_000, 10_000), True)},
    "seek": {"step": (_integer(0, 2**31), True)},
    "fps": {"fps": (_number(0.0, 240.0), True)},
    "camera": {
        "azimuth": (_number(-1e6, 1e6), False),
        "elevation": (_number(-85.0, 85.0), False),
        "zoom": (_number(0.1, 10.0), False),
        "cone": (_number(0.0, 90.0), False),
        "interacting": (_boolean, False),
    },
    "cast": {},  # show the current light field on a Looking Glass, through Bridge (cast.py)
    "tf": {
        "preset": (_text, False),
        "points": (_points, False),
        "range": (_range, False),
        "interacting": (_boolean, False),
    },
    # Which side renders this page's light field (client_render.py), and why.
    "render": {
        "side": (_choice("client", "server"), True),
        "reason": (_note, False),
        "adapter": (_note, False),
    },
}


def _bounded_int(text: str) -> int:
    digits = len(text) - text.startswith("-")
    if digits > MAX_INT_DIGITS:
        raise MessageError(f"an integer of {digits} digits is out of range")
    return int(text)


def _no_constant(text: str):
    raise MessageError(f"{text} is not a finite number")


def load_json(text: str):
    """JSON as a client may send it: integers bounded before conversion, no NaN or
    Infinity; raises MessageError (never another exception) for anything else."""
    try:
        return json.loads(text, parse_int=_bounded_int, parse_constant=_no_constant)
    except (ValueError, RecursionError) as exc:  # JSONDecodeError is a ValueError
        if isinstance(exc, MessageError):
            raise
        raise MessageError(f"not valid JSON: {exc}") from None


def parse_message(text) -> dict:
    """A validated client message as a dict with "type"; raises MessageError."""
    if isinstance(text, (bytes, bytearray)):
        raise MessageError("binary messages are not accepted; send JSON text")
    if not isinstance(text, str):
        raise MessageError("a message must be JSON text")
    # A character is at least one byte: a long text is refused before it is encoded.
    size = len(text)
    if size <= MAX_MESSAGE_BYTES:
        size = len(text.encode("utf-8", "surrogatepass"))
    if size > MAX_MESSAGE_BYTES:
        raise MessageError(f"message larger than {MAX_MESSAGE_BYTES} bytes")
    msg = load_json(text)
    if not isinstance(msg, dict):
        raise MessageError("a message must be a JSON object")
    kind = msg.get("type")
    if not isinstance(kind, str) or kind not in SCHEMA:
        raise MessageError(f"unknown message type {kind!r}; known: {', '.join(sorted(SCHEMA))}")
    fields = SCHEMA[kind]
    extra = set(msg) - set(fields) - {"type"}
    if extra:
        raise MessageError(f"{kind}: unknown field(s) {', '.join(sorted(extra))}")
    out = {"type": kind}
    for name, (check, required) in fields.items():
        if name in msg:
            out[name] = check(name, msg[name])
        elif required:
            raise MessageError(f"{kind}: missing field {name!r}")
    return out


def pack_frame(header: dict, payload: bytes) -> bytes:
    """One binary frame: magic, header length, JSON header, encoded image."""
    head = json.dumps(header, separators=(",", ":")).encode()
    return MAGIC + struct.pack("<I", len(head)) + head + payload


def unpack_frame(data: bytes) -> tuple[dict, bytes]:
    """The inverse of pack_frame (for tests and Python clients)."""
    if data[:4] != MAGIC:
        raise ValueError("not a viewer frame (bad magic)")
    (n,) = struct.unpack_from("<I", data, 4)
    return json.loads(data[8 : 8 + n]), data[8 + n :]
