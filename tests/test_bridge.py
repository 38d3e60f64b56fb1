"""lfdvr.bridge and `lfdvr bridge` against a stand-in for Looking Glass Bridge on loopback
that speaks its documented requests (JSON over HTTP PUT, wrapped values)."""

from __future__ import annotations

import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from lfdvr.bridge import Bridge, BridgeError
from lfdvr.cli import main

CALIBRATION = {
    "configVersion": "3.0",
    "serial": {"value": "LKG-P12345"},
    "pitch": {"value": 52.58},
    "slope": {"value": -7.2},
    "center": {"value": 0.56},
    "DPI": {"value": 324.0},
    "screenW": {"value": 1536.0},
    "screenH": {"value": 2048.0},
    "viewCone": {"value": 40.0},
}


def wrapped(value, kind="WSTRING"):
    return {"name": "x", "type": kind, "value": value}


class StandIn(BaseHTTPRequestHandler):
    """Answers the requests lfdvr makes as Bridge does; records what it was sent."""

    log: list = []
    orchestration = "orch-1"

    def do_PUT(self):  # noqa: N802 - http.server's name
        body = json.loads(self.rfile.read(int(self.headers["Content-Length"])) or b"{}")
        endpoint = self.path.strip("/")
        self.log.append((endpoint, body))
        if endpoint != "enter_orchestration" and body.get("orchestration") != self.orchestration:
            answer = {"name": endpoint, "status": wrapped("UNKNOWN_ORCHESTRATION")}
        elif endpoint == "enter_orchestration":
            answer = {
                "name": endpoint,
                "payload": wrapped(self.orchestration),
                "status": wrapped("Completion"),
            }
        elif endpoint == "available_output_devices":
            display = {
                "calibration": wrapped(json.dumps(CALIBRATION)),
                "defaultQuilt": wrapped(
                    json.dumps({"quiltX": 3360, "quiltY": 3360, "tileX": 8, "tileY": 6})
                ),
                "hardwareVersion": wrapped("portrait"),
                "hwid": wrapped("LKG-P12345"),
                "index": wrapped(0, "UNSIGNED_INT"),
                "state": wrapped("ok"),
            }
            answer = {
                "name": endpoint,
                "orchestration": wrapped(self.orchestration),
                "payload": wrapped({"0": wrapped(display, "VARIANT_MAP")}, "VARIANT_MAP"),
                "status": wrapped("Completion"),
            }
        else:
            answer = {
                "name": endpoint,
                "orchestration": wrapped(self.orchestration),
                "payload": wrapped({}, "VARIANT_MAP"),
                "status": wrapped("Completion"),
            }
        data = json.dumps(answer).encode()
        self.send_response(200)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(data)))
        self.end_headers()
        self.wfile.write(data)

    def log_message(self, *args):
        pass


def serve_stand_in():
    """Starts the stand-in on a free loopback port: (its URL, a function that stops it)."""
    StandIn.log = []
    server = ThreadingHTTPServer(("127.0.0.1", 0), StandIn)
    threading.Thread(target=server.serve_forever, daemon=True).start()

    def stop():
        server.shutdown()
        server.server_close()

    return f"http://127.0.0.1:{server.server_address[1]}", stop


def test_calibration_comes_from_bridge(bridge_url, tmp_path, capsys):
    b = Bridge()
    (d,) = b.displays()
    assert d["index"] == 0 and d["default_quilt"]["tileX"] == 8
    assert b.calibration(0)["serial"]["value"] == "LKG-P12345"
    out = tmp_path / "visual.json"
    assert main(["bridge", "calibration", "-o", str(out)]) == 0
    assert json.loads(out.read_text()) == CALIBRATION
    assert main(["bridge", "displays"]) == 0
    assert "LKG-P12345" in capsys.readouterr().out
    from lfdvr.lenticular import Calibration

    assert Calibration.load(out).screen_w == 1536  # a calibration the interleave takes


def test_cast_sends_a_playlist_with_the_quilts_layout(bridge_url, tmp_path):
    quilt = tmp_path / "scan_qs8x6a0.75.png"
    quilt.write_bytes(b"\x89PNG")
    assert main(["bridge", "cast", str(quilt)]) == 0
    calls = dict(StandIn.log)
    assert [c for c, _ in StandIn.log] == [
        "enter_orchestration",
        "instance_playlist",
        "insert_playlist_entry",
        "play_playlist",
    ]
    entry = calls["insert_playlist_entry"]
    assert entry["uri"] == str(quilt) and (entry["cols"], entry["rows"]) == (8, 6)
    assert entry["aspect"] == 0.75 and entry["view_count"] == 48
    assert entry["orchestration"] == "orch-1" and calls["play_playlist"]["head_index"] == -1


def test_without_bridge_one_clear_line(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("LFDVR_BRIDGE_URL", "http://127.0.0.1:9")  # nothing listens there
    assert main(["bridge", "displays"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Looking Glass Bridge is not running" in err[0]
    with pytest.raises(BridgeError, match="not running"):
        Bridge().calibration()


def test_a_quilt_without_a_layout_is_refused(bridge_url, tmp_path, capsys):
    f = tmp_path / "plain.png"
    f.write_bytes(b"x")
    assert main(["bridge", "cast", str(f)]) == 2
    assert "give --columns" in capsys.readouterr().err
    assert StandIn.log == []  # nothing was sent


def test_render_cast_shows_the_written_quilt(bridge_url, tmp_path):
    out = tmp_path / "out"
    args = ["render", "--scene", "supernova", "--size", "16", "--quilt", "4x3"]
    args += ["--view-size", "12x16", "--formats", "quilt", "--out", str(out), "--cast"]
    assert main(args) == 0
    (png,) = out.glob("*_qs4x3a*.png")
    entry = dict(StandIn.log)["insert_playlist_entry"]
    assert entry["uri"] == str(png.resolve()) and (entry["cols"], entry["rows"]) == (4, 3)


def test_render_cast_without_bridge_fails_before_rendering(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("LFDVR_BRIDGE_URL", "http://127.0.0.1:9")
    out = tmp_path / "out"
    args = ["render", "--scene", "supernova", "--size", "16", "--quilt", "4x3"]
    assert main([*args, "--formats", "quilt", "--out", str(out), "--cast"]) == 2
    assert "Looking Glass Bridge is not running" in capsys.readouterr().err
    assert not out.exists() or not any(out.iterdir())
    assert main([*args, "--formats", "grid", "--out", str(out), "--cast"]) == 2
    assert "--cast shows a quilt" in capsys.readouterr().err
