"""Client messages are validated field by field; frames round-trip."""

import json

import pytest

from lfdvr.viewer.protocol import (
    MAX_MESSAGE_BYTES,
    MessageError,
    pack_frame,
    parse_message,
    unpack_frame,
)

GOOD = [
    {"type": "ack", "frame": 3},
    {"type": "play"},
    {"type": "seek", "step": 0},
    {"type": "step", "delta": -1},
    {
        "type": "camera",
        "azimuth": 30,
        "elevation": -10.5,
        "zoom": 1.2,
        "cone": 40,
        "interacting": True,
    },
    {"type": "tf", "preset": "bone", "points": [[0, 0], [0.5, 0.2], [1, 1]], "range": [-1, 2.5]},
    {"type": "fps", "fps": 10},
]

BAD = [
    ("{", "not valid JSON"),
    ("[1, 2]", "JSON object"),
    ('{"type": "launch"}', "unknown message type"),
    ('{"frame": 1}', "unknown message type"),
    ('{"type": "ack"}', "missing field"),
    ('{"type": "ack", "frame": -1}', "must lie in"),
    ('{"type": "ack", "frame": 1.5}', "integer"),
    ('{"type": "ack", "frame": true}', "integer"),
    ('{"type": "camera", "elevation": 100}', "must lie in"),
    ('{"type": "camera", "zoom": "near"}', "finite number"),
    ('{"type": "camera", "zoom": NaN}', "finite number"),
    ('{"type": "camera", "roll": 3}', "unknown field"),
    ('{"type": "tf", "points": [[0, 0]]}', "list of 2 to"),
    ('{"type": "tf", "points": [[0.5, 0], [0.2, 1]]}', "sorted"),
    ('{"type": "tf", "points": [[0, 0], [1, 2]]}', "must lie in"),
    ('{"type": "tf", "range": [2, 1]}', "lo < hi"),
    ('{"type": "tf", "preset": ""}', "short string"),
    ('{"type": "camera", "interacting": 1}', "true or false"),
    (b"\x00\x01", "binary"),
    (json.dumps({"type": "play", "pad": "x" * MAX_MESSAGE_BYTES}), "larger than"),
    ("[" * 100000 + "]" * 100000, "larger than"),
]


@pytest.mark.parametrize("msg", GOOD, ids=lambda m: m["type"])
def test_valid_messages_parse(msg):
    parsed = parse_message(json.dumps(msg))
    assert parsed["type"] == msg["type"]
    assert set(parsed) == set(msg)


@pytest.mark.parametrize("text, reason", BAD, ids=[r for _, r in BAD])
def test_invalid_messages_are_refused_with_a_reason(text, reason):
    with pytest.raises(MessageError, match=reason):
        parse_message(text)


def test_deeply_nested_json_is_refused():
    with pytest.raises(MessageError):
        parse_message("[" * 5000 + "]" * 5000)


def test_frames_round_trip():
    header = {"frame": 7, "step": 2, "views": [8, 1], "codec": "jpeg"}
    data = pack_frame(header, b"\xff\xd8payload")
    assert data[:4] == b"LFV1"
    assert unpack_frame(data) == (header, b"\xff\xd8payload")
