"""Looking Glass Bridge, when it runs on this machine: the displays' calibrations from its
local service, and quilts (images or videos) handed to a display through its playlists.

Bridge answers JSON requests (HTTP PUT, one endpoint each) on localhost:33334. A session
with it is an *orchestration*: `enter_orchestration` gives its token, which every later
request names. Values in its answers are wrapped as ``{"name", "type", "value"}``. The
requests used here are the documented ones: `enter_orchestration`,
`available_output_devices`, `instance_playlist`, `insert_playlist_entry`,
`play_playlist`. Bridge takes no live frames: what is cast is a file.
"""

from __future__ import annotations

import json
import os
import urllib.error
import urllib.request

DEFAULT_URL = "http://localhost:33334"
URL_ENV = "LFDVR_BRIDGE_URL"  # another address (a stand-in server in tests)
TIMEOUT = 3.0  # seconds per request: Bridge answers at once or is not there
PLAYLIST = "lfdvr"


class BridgeError(RuntimeError):
    """Bridge is not running, or refused a request (the message says which)."""


def _value(node, *path):
    """The value at `path` of Bridge's wrapped answer ({"value": ...} at every level)."""
    for key in path:
        if not isinstance(node, dict):
            return None
        node = node.get(key)
        if isinstance(node, dict) and "value" in node and key != "value":
            node = node["value"]
    return node


class Bridge:
    """A session with Looking Glass Bridge at `url` (default $LFDVR_BRIDGE_URL or
    localhost:33334)."""

    def __init__(self, url: str | None = None, timeout: float = TIMEOUT):
        self.url = (url or os.environ.get(URL_ENV) or DEFAULT_URL).rstrip("/")
        self.timeout = timeout
        self._orchestration: str | None = None

    def request(self, endpoint: str, body: dict) -> dict:
        data = json.dumps(body).encode()
        req = urllib.request.Request(
            f"{self.url}/{endpoint}",
            data=data,
            method="PUT",
            headers={"Content-Type": "application/json"},
        )
        try:
            with urllib.request.urlopen(req, timeout=self.timeout) as resp:
                raw = resp.read(1 << 22)
        except urllib.error.HTTPError as exc:
            raise BridgeError(f"Looking Glass Bridge refused {endpoint}: HTTP {exc.code}") from None
        except (urllib.error.URLError, OSError) as exc:
            reason = getattr(exc, "reason", exc)
            raise BridgeError(
                f"Looking Glass Bridge is not running at {self.url} ({reason}); start it, or "
                "use the written quilt with Looking Glass Studio"
            ) from None
        try:
            answer = json.loads(raw)
        except ValueError:
            raise BridgeError(f"Looking Glass Bridge answered {endpoint} with no JSON") from None
        if not isinstance(answer, dict):
            raise BridgeError(
                f"Looking Glass Bridge answered {endpoint} with {type(answer).__name__}"
            )
        status = _value(answer, "status")
        if isinstance(status, str) and status.lower() not in ("completion", "success", "ok"):
            raise BridgeError(f"Looking Glass Bridge: {endpoint} failed ({status})")
        return answer

    @property
    def orchestration(self) -> str:
        if self._orchestration is None:
            answer = self.request("enter_orchestration", {"name": "default"})
            token = _value(answer, "payload")
            if not isinstance(token, str) or not token:
                raise BridgeError("Looking Glass Bridge gave no orchestration")
            self._orchestration = token
        return self._orchestration

    def displays(self) -> list[dict]:
        """Every display Bridge drives: index, hardware id, state, its calibration (the
        visual.json document) and its default quilt (columns, rows, size), where given."""
        answer = self.request("available_output_devices", {"orchestration": self.orchestration})
        found = _value(answer, "payload") or {}
        out = []
        for item in found.values() if isinstance(found, dict) else []:
            item = item.get("value", item) if isinstance(item, dict) else {}
            d = {k: _value(item, k) for k in ("index", "hwid", "state", "hardwareVersion")}
            for key, name in (("calibration", "calibration"), ("defaultQuilt", "default_quilt")):
                text = _value(item, key)
                try:
                    d[name] = json.loads(text) if isinstance(text, str) and text else None
                except ValueError:
                    d[name] = None
            out.append(d)
        return sorted(out, key=lambda d: d.get("index") or 0)

    def calibration(self, index: int = 0) -> dict:
        """The calibration document of display `index` (a BridgeError if there is none)."""
        for d in self.displays():
            if (d.get("index") or 0) == index and d.get("calibration"):
                return d["calibration"]
        raise BridgeError(f"Looking Glass Bridge reports no calibrated display {index}")

    def cast(
        self,
        path,
        columns: int,
        rows: int,
        aspect: float,
        views: int | None = None,
        focus: float = 0.0,
        head: int = -1,
    ) -> None:
        """Shows the quilt file `path` (an image or a video) on the display: a one-entry
        playlist, played on display `head` (-1: every display)."""
        uri = os.path.abspath(os.fspath(path))
        if not os.path.isfile(uri):
            raise BridgeError(f"no quilt to cast at {uri}")
        orch = self.orchestration
        self.request("instance_playlist", {"orchestration": orch, "name": PLAYLIST, "loop": True})
        entry = {
            "orchestration": orch,
            "name": PLAYLIST,
            "id": 0,
            "index": 0,
            "uri": uri,
            "rows": int(rows),
            "cols": int(columns),
            "aspect": float(aspect),
            "view_count": int(views or columns * rows),
            "focus": float(focus),
            "crop_pos_x": 0,
            "crop_pos_y": 0,
            "isRGBD": 0,
            "tag": "lfdvr",
        }
        self.request("insert_playlist_entry", entry)
        self.request("play_playlist", {"orchestration": orch, "name": PLAYLIST, "head_index": head})
