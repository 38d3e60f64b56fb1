"""The server's half of client rendering: the page draws the light field with WebGPU.

`render="client"` or `"auto"` (the default of `lfdvr.view`): each page says in a
``{"type": "render", "side": "client" | "server"}`` message whether it renders
itself (it found a WebGPU adapter, compiled the kernels the server hands it and
holds the volume) or wants server frames (with the reason). A page that renders
gets each step's volume once (volume_wire.py), with the same flow control as
frames: at most 2 unacknowledged per client, the newest replacing one not yet
sent. Camera and TF changes still reach the server (other clients and server-side
pages stay in step), but a page that renders needs no frame for them.

The server renders only while a page wants frames: a page that has not yet said
which side it renders counts as one (it sees a frame at once, as today), and with
no page at all `render="auto"` renders (a page that joins sees a frame at once)
while `render="client"` only reads the steps. Two regimes, switched as pages come,
go and change sides:

- frames: the stream of lfdvr.Renderer as in server mode, its source tapped so
  that pages that render get each step's volume when it leaves the source;
- volumes only: the steps go out as volumes, paced by the pages' acknowledgements
  (the source is never read faster than the fastest page renders).

The kernels the page runs are the WebGPU backend's (webgpu_compile.module_source),
served at ``kernels/<dtype>/<plain|shaded>.wgsl``; the records they read are laid
out from the core's layout table, which the info message carries.
"""

from __future__ import annotations

import base64
import itertools
import logging
import threading
import time

import numpy as np
from aiohttp import web

from .. import _core
from .._params import OCTREE_LEAF, shading_values
from .._stream import StepError
from .._transfer import preset_table
from ..backends import webgpu_compile
from . import volume_wire
from .hub import MAX_IN_FLIGHT

log = logging.getLogger("lfdvr.viewer")

MODES = ("auto", "client", "server")
SIDES = ("client", "server")
#: Volume ids: a range of their own (frame ids count from 1), so that an acknowledgement of
#: one never stands for the other.
VOLUME_IDS_FROM = 1 << 40
PACE_POLL = 0.005  # s: how often the volumes-only regime looks for room at the pages
RECORDS = ("LaunchParams", "OctreeParams")


def check_mode(render) -> str:
    if render not in MODES:
        raise ValueError(f"render must be one of {MODES}, got {render!r}")
    return render


def side_of(client) -> str | None:
    """The side that renders the page ("client", "server"), None before it has said."""
    return getattr(client, "side", None)


class ClientFeed:
    """The volumes of a ViewerServer in client or auto mode, and the loop that feeds them."""

    def __init__(self, server, mode: str):
        self.server = server
        self.mode = check_mode(mode)
        self._ids = itertools.count(VOLUME_IDS_FROM)
        self._lock = threading.Lock()
        self._current = None  # (step, volume, stamp) of the newest step that left the source
        self._packed = None  # (key, id, bytes) of the newest packed step
        self.volumes_packed = 0
        self.bytes_packed = 0
        self.t_pack = 0.0  # s, the last step's
        self.switches = 0
        self.regime = None  # "frames" or "volumes" while serve() runs

    # -- which pages want what (any thread) ------------------------------------------
    def _clients(self) -> list:
        return [c for c in list(self.server.hub.clients) if not c.closed]

    def wants_frames(self) -> bool:
        clients = self._clients()
        if not clients:
            return self.mode == "auto"
        return any(side_of(c) != "client" for c in clients)

    def _renderers(self) -> list:
        return [c for c in self._clients() if side_of(c) == "client"]

    # -- the info message's part ---------------------------------------------------------
    def info(self) -> dict:
        """What a page needs to render the server's picture itself (the "render" field of
        the info message)."""
        s = self.server
        if self.mode == "server":
            return {"mode": "server"}
        options = s.renderer.options
        layouts = _core.record_layouts()
        shade = shading_values(options.get("shading"))
        method = "naive" if options.get("method") == "naive" else "octree"
        tables, ranges = {}, {}
        for preset in s.tf_edit.presets:
            ranges[preset] = None if preset == "custom" else _own_range(preset)
            edit = type(s.tf_edit)(
                preset, s.tf_edit.value_range, custom=s.tf_edit.custom
            )  # the preset's own table (the page applies the opacity points)
            table = np.ascontiguousarray(edit.transfer_function().table, np.float32)
            tables[preset] = base64.b64encode(table.astype("<f4").tobytes()).decode()
        return {
            "mode": self.mode,
            "method": method,
            "octree_leaf": OCTREE_LEAF,
            "kernels": "kernels/{dtype}/{shading}.wgsl",
            "records": {
                name: [layouts[name][0], [list(f[:3]) for f in layouts[name][1]]]
                for name in RECORDS
            },
            "rig": s.orbit.rig(),
            "march": {
                "step": _opt_float(options.get("step")),
                "ref_step": _opt_float(options.get("ref_step")),
                "ert": float(options.get("ert", 1.0)),
                "jitter": bool(options.get("jitter", False)),
                "shading": None
                if shade is None
                else {k: float(getattr(shade, k)) for k in ("ka", "kd", "ks", "shininess")},
            },
            "tf_tables": tables,
            "tf_ranges": ranges,  # a preset's own value range (CT presets), taken when chosen
            "dtypes": list(volume_wire.DTYPES),
        }

    # -- a page's choice (the event loop) ----------------------------------------------
    def joined(self, client):
        """A page connected: until it says which side renders it counts as wanting frames,
        so a paused player renders the current step if only volumes were going out."""
        if self.mode != "server" and self.regime == "volumes":
            self.server.player.rerender()

    def set_side(self, client, msg: dict):
        side = msg["side"]
        was_volumes = side_of(client) == "client"
        client.side = side
        client.render_reason = msg.get("reason", "")
        client.adapter = msg.get("adapter", "")
        if (side == "client") == was_volumes:
            return  # a page that had not said yet already gets frames
        self.switches += 1
        log.info(
            "viewer: a page renders on the %s side%s",
            side,
            f" ({client.render_reason})" if client.render_reason else "",
        )
        # What is in flight was of the other kind: it is no longer awaited.
        client.in_flight.clear()
        client.mailbox = None
        client.sent_key = None
        if side == "client":
            self._offer_current(client)
        else:
            latest = self.server.hub.latest
            if latest is not None:
                client.offer(latest[0], latest[1], time.time())
            if self.regime != "frames":
                self.server.player.rerender()  # a paused player: the frames regime takes it
        client.wake.set()

    def _offer_current(self, client):
        """The newest step to a page that starts rendering (packed off the event loop)."""
        current = self._current
        if current is None:
            return
        step, volume, stamp = current
        packed = self._packed
        if packed is not None and packed[0] == (step, id(volume)):
            self._deliver([client], packed[0], packed[1], packed[2])
            return
        loop = self.server._loop

        def pack():
            key, vid, data = self._pack(step, volume, stamp, 0.0)
            self.server._call_soon(self._deliver, [client], key, vid, data)

        loop.run_in_executor(None, pack)

    # -- volumes (the source's thread) -------------------------------------------------
    def offer(self, step: int, volume, ingest: float = 0.0):
        """A step that left the source: to every page that renders and lacks it."""
        stamp = time.time()
        self._current = (step, volume, stamp)
        key = (step, id(volume))
        targets = [c for c in self._renderers() if getattr(c, "sent_key", None) != key]
        if not targets:
            return
        key, vid, data = self._pack(step, volume, stamp, ingest)
        self.server._call_soon(self._deliver, targets, key, vid, data)

    def _pack(self, step: int, volume, stamp: float, ingest: float):
        key = (step, id(volume))
        with self._lock:
            packed = self._packed
            if packed is not None and packed[0] == key:
                return packed
            s = self.server
            t0 = time.perf_counter()
            vid = next(self._ids)
            data = volume_wire.pack_volume(
                volume,
                volume=vid,
                step=step,
                steps=s.steps.count(),
                first=s.steps.first(),
                time=s.steps.time_of(step),
                stamp=stamp,
                done=time.time(),
                playing=s.player.playing,
                histogram=s._histogram(step),
                timings={"ingest": round(1000 * ingest, 2)},
            )
            self.t_pack = time.perf_counter() - t0
            self.volumes_packed += 1
            self.bytes_packed += len(data)
            self._packed = (key, vid, data)
            return self._packed

    def _deliver(self, clients, key, vid: int, data: bytes):
        """(The event loop.) Offers a packed volume to pages that still render."""
        for c in clients:
            if not c.closed and side_of(c) == "client":
                c.sent_key = key
                c.offer(vid, data, time.time())

    def _room(self) -> bool:
        """Whether some page that renders could take another volume now."""
        return any(
            c.mailbox is None and len(c.in_flight) < MAX_IN_FLIGHT for c in self._renderers()
        )

    # -- the loop (the server's render thread) -----------------------------------------
    def serve(self):
        """Runs until the server closes: frames while a page wants them, else volumes only."""
        s = self.server
        render_current, closing = True, s._closing
        while not closing.is_set():
            try:
                if self.wants_frames():
                    self.regime = "frames"
                    ended = self._frames(render_current)
                else:
                    self.regime = "volumes"
                    ended = self._volumes_only(render_current)
                if ended:
                    return
                render_current = True  # the new regime takes the current step again
            except Exception as exc:  # noqa: BLE001 - one bad step: say so and go on
                message = str(exc) if isinstance(exc, StepError) else f"{type(exc).__name__}: {exc}"
                log.warning("viewer render: %s", message)
                s._call_soon(s.hub.say_all, {"type": "error", "message": message})
                render_current = False
                closing.wait(0.5)

    def _step_of_last_yield(self) -> int:
        p = self.server.player
        with p._cond:
            return p.yielded[-1][0] if p.yielded else p.current

    def _frames(self, render_current: bool) -> bool:
        """Server frames (the stream as in server mode), volumes to pages that render; returns
        True when the source ended, False when no page wants frames any more."""
        s = self.server
        switch = []

        def tapped(volumes):
            for volume in volumes:
                self.offer(self._step_of_last_yield(), volume)
                if not self.wants_frames():
                    switch.append(True)
                    return
                yield volume

        for frame in s.renderer.stream(tapped(s.player.volumes(render_current)), mode=s.mode):
            step, ingest = s.player.delivered(frame.index)
            frame.timings["ingest"] = ingest
            s._publish(frame, step)
            if s._closing.is_set():
                return True
        return not switch

    def _volumes_only(self, render_current: bool) -> bool:
        """Volumes to the pages that render, no server render; returns True when the source
        ended, False once a page wants frames."""
        s = self.server
        for seq, volume in enumerate(s.player.volumes(render_current)):
            step, ingest = s.player.delivered(seq)
            self.offer(step, volume, ingest)
            # Paced by the pages: the next step once one of them has room for it.
            while not s._closing.is_set() and not self.wants_frames() and not self._room():
                s._closing.wait(PACE_POLL)
            if s._closing.is_set():
                return True
            if self.wants_frames():
                return False
        return True

    def stats(self) -> dict:
        return {
            "volumes_packed": self.volumes_packed,
            "bytes_packed": self.bytes_packed,
            "t_pack_ms": round(1000 * self.t_pack, 2),
            "switches": self.switches,
        }


def _opt_float(v):
    return None if v is None else float(v)


def _own_range(preset: str):
    try:
        own = preset_table(preset)[1]
    except (ValueError, TypeError):
        return None
    return None if own is None else [float(own[0]), float(own[1])]


def kernel_route(server):
    """GET kernels/{dtype}/{plain|shaded}.wgsl: the WGSL module of one variant, as the
    WebGPU backend compiles it (access-checked like the page)."""

    async def handler(request: web.Request):
        server._check_access(request)
        dtype, shading = request.match_info["dtype"], request.match_info["shading"]
        if dtype not in volume_wire.DTYPES or shading not in ("plain", "shaded"):
            raise web.HTTPNotFound()
        text = webgpu_compile.module_source(dtype, shading == "shaded")
        return web.Response(text=text, content_type="text/plain", charset="utf-8")

    return handler
