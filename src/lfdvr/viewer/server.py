"""The viewer's server: a render thread feeding a Hub, and the aiohttp app in front of it.

The render stream (lfdvr.Renderer.stream) runs in its own threads; the thread
that consumes its frames also encodes them, so the event loop only moves bytes.
"""

from __future__ import annotations

import asyncio
import ipaddress
import json
import logging
import secrets
import threading
import time
from importlib import resources

from aiohttp import WSMsgType, web

from .._stream import Renderer, StepError
from . import encode
from .hub import Hub
from .protocol import MessageError, pack_frame, parse_message
from .rig import Orbit, TFEdit
from .timeline import Player, Steps

log = logging.getLogger("lfdvr.viewer")

REDUCED_SCALE = 0.5  # view size while the user drags
REFINE_AFTER = 0.3  # seconds without input before the full-size render
MAX_WS_BYTES = 1 << 20  # aiohttp closes above this; parse_message answers above 16 KiB


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class ViewerServer:
    """Renders `steps` with an orbiting rig and serves them; start() returns at once."""

    def __init__(
        self,
        steps: Steps,
        orbit: Orbit,
        tf: TFEdit,
        *,
        quilt=None,
        mode="latest",
        host="127.0.0.1",
        port=0,
        token=None,
        calibration=None,
        playing=True,
        send_timeout=10.0,
        ack_timeout=30.0,
        **render_options,
    ):
        self.steps, self.orbit, self.tf_edit = steps, orbit, tf
        self.quilt, self.mode, self.calibration = quilt, mode, calibration
        self.host, self.port = host, port
        self.token = (
            token
            if token is not None
            else (None if is_loopback(host) else secrets.token_urlsafe(16))
        )
        self.reference = steps.get(0)  # its extent places the rig
        self.scale = 1.0
        self._last_input = 0.0
        self.renderer = Renderer(
            orbit.camera(self.reference), tf.transfer_function(), **render_options
        )
        self.player = Player(steps, playing=playing)
        self.hub = Hub(send_timeout=send_timeout, ack_timeout=ack_timeout)
        self.frame_id = 0
        self.pipeline_dropped = 0
        self._hist_cache: dict[int, dict] = {}
        self._loop: asyncio.AbstractEventLoop | None = None
        self._runner: web.AppRunner | None = None
        self._closing = threading.Event()
        self._render_thread = threading.Thread(
            target=self._render_loop, daemon=True, name="lfdvr-viewer-render"
        )

    # -- the render side (its own thread) ---------------------------------------
    def _render_loop(self):
        retry = False
        while not self._closing.is_set():
            try:
                volumes = self.player.volumes(render_current=not retry)
                for frame in self.renderer.stream(volumes, mode=self.mode):
                    step, ingest = self.player.delivered(frame.index)
                    frame.timings["ingest"] = ingest
                    self._publish(frame, step)
                    if self._closing.is_set():
                        break
                return
            except Exception as exc:  # noqa: BLE001 - one bad step: say so and go on
                message = str(exc) if isinstance(exc, StepError) else f"{type(exc).__name__}: {exc}"
                log.warning("viewer render: %s", message)
                self._call_soon(self.hub.say_all, {"type": "error", "message": message})
                retry = True
                self._closing.wait(0.5)

    def _publish(self, frame, step: int):
        done, t0 = time.time(), time.perf_counter()  # the render is done
        images = frame.images
        nv, nu, H, W, _ = images.shape
        lay = encode.layout((nu, nv), self.quilt)
        rgb = encode.atlas(images, lay)
        full = (W, H) == tuple(self.orbit.view_size)
        quality = encode.quality_for(rgb.shape[0] * rgb.shape[1], full)
        payload = encode.encode_jpeg(rgb, quality)
        t_encode = time.perf_counter() - t0
        self.pipeline_dropped += frame.dropped
        self.frame_id += 1
        header = {
            "frame": self.frame_id,
            "step": step,
            "steps": self.steps.count(),
            "first": self.steps.first(),
            "time": self.steps.time_of(step),
            "stamp": frame.timestamp,
            "done": done,
            "views": [nu, nv],
            "view_size": [W, H],
            "layout": lay,
            "codec": "jpeg",
            "quality": quality,
            "full": full,
            "playing": self.player.playing,
            "dropped": self.pipeline_dropped,
            "timings": {
                k: round(1000 * v, 2) for k, v in {**frame.timings, "encode": t_encode}.items()
            },
            "histogram": self._histogram(step),
        }
        self._call_soon(self.hub.publish, self.frame_id, pack_frame(header, payload), done)

    def _histogram(self, step: int) -> dict:
        if step not in self._hist_cache:
            if len(self._hist_cache) > 256:
                self._hist_cache.clear()
            counts, rng = encode.histogram(self.steps.get(step).data)
            self._hist_cache[step] = {"counts": counts, "range": list(rng)}
        return self._hist_cache[step]

    def _call_soon(self, fn, *args):
        loop = self._loop
        if loop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(fn, *args)
            except RuntimeError:  # the loop closed meanwhile
                pass

    # -- steering (the event loop) ----------------------------------------------
    def _apply_settings(self, interacting: bool):
        if interacting:
            self._last_input = time.monotonic()
            self._loop.call_later(REFINE_AFTER + 0.02, self._refine)
        self.scale = REDUCED_SCALE if interacting else 1.0
        self.renderer.camera = self.orbit.camera(self.reference, self.scale)
        self.renderer.tf = self.tf_edit.transfer_function()
        self.player.rerender()

    def _refine(self):
        """Progressive refinement: the current step again at full size once input stops."""
        if self.scale < 1.0 and time.monotonic() - self._last_input >= REFINE_AFTER:
            self._apply_settings(False)

    def state(self) -> dict:
        p = self.player
        return {
            "type": "state",
            "playing": p.playing,
            "step": p.current,
            "steps": self.steps.count(),
            "first": self.steps.first(),
            "fps": p.fps,
            "camera": self.orbit.state(),
            "tf": self.tf_edit.state(),
        }

    def info(self) -> dict:
        lo, hi = self.reference.finite_range()
        return {
            **self.state(),
            "type": "info",
            "views": list(self.orbit.views),
            "view_size": list(self.orbit.view_size),
            "layout": encode.layout(self.orbit.views, self.quilt),
            "presets": list(self.tf_edit.presets),
            "data_range": [lo, hi],
            "calibration": self.calibration,
        }

    def handle(self, client, msg: dict):
        """Apply one validated client message; raises MessageError for a bad value."""
        kind = msg["type"]
        if kind == "ack":
            if not client.ack(msg["frame"]):
                raise MessageError(f"frame {msg['frame']} is not awaiting acknowledgement")
            return
        if kind == "play":
            self.player.play()
        elif kind == "pause":
            self.player.pause()
        elif kind in ("seek", "step"):
            target = msg["step"] if kind == "seek" else self.player.current + msg["delta"]
            if kind == "step":
                first, count = self.steps.first(), max(self.steps.count(), 1)
                target = first + (target - first) % (count - first)
            try:
                self.player.seek(target)
            except ValueError as exc:
                raise MessageError(str(exc)) from None
        elif kind == "fps":
            self.player.set_fps(msg["fps"])
        elif kind == "camera":
            for key in ("azimuth", "elevation", "zoom", "cone"):
                if key in msg:
                    setattr(self.orbit, key, msg[key])
            self.orbit.azimuth %= 360.0
            self._apply_settings(msg.get("interacting", False))
        elif kind == "tf":
            edit = self.tf_edit
            if "preset" in msg:
                if msg["preset"] not in edit.presets:
                    raise MessageError(
                        f"unknown preset {msg['preset']!r}; known: {', '.join(edit.presets)}"
                    )
                if msg["preset"] != edit.preset and "points" not in msg:
                    edit.points = []  # a new preset brings its own opacity curve
                edit.preset = msg["preset"]
            if "points" in msg:
                edit.points = msg["points"]
            if "range" in msg:
                edit.value_range = msg["range"]
            self._apply_settings(msg.get("interacting", False))
        self.hub.say_all(self.state())

    # -- HTTP -----------------------------------------------------------------------
    def _check_access(self, request: web.Request):
        if self.token is not None and not secrets.compare_digest(
            request.query.get("token", ""), self.token
        ):
            raise web.HTTPForbidden(text="missing or wrong token: use the URL the server printed")
        host = request.host
        if self.token is None and host.rsplit(":", 1)[0].strip("[]") not in (
            "127.0.0.1",
            "localhost",
            "::1",
        ):
            raise web.HTTPForbidden(text="unexpected Host header")  # DNS rebinding
        origin = request.headers.get("Origin")
        if origin is not None and origin not in (f"http://{host}", f"https://{host}"):
            raise web.HTTPForbidden(text=f"cross-origin request from {origin} refused")

    async def _page(self, request):
        self._check_access(request)
        html = _asset("index.html")
        return web.Response(text=html, content_type="text/html")

    async def _static(self, request):
        name = request.match_info["name"]
        types = {"js": "text/javascript", "css": "text/css"}
        ext = name.rsplit(".", 1)[-1]
        if ext not in types or "/" in name:
            raise web.HTTPNotFound()
        try:
            return web.Response(text=_asset(name), content_type=types[ext])
        except FileNotFoundError:
            raise web.HTTPNotFound() from None

    async def _ws(self, request):
        self._check_access(request)
        ws = web.WebSocketResponse(heartbeat=20.0, compress=False, max_msg_size=MAX_WS_BYTES)
        await ws.prepare(request)
        client = self.hub.add(ws)
        client.say(self.info())
        try:
            async for msg in ws:
                if msg.type in (WSMsgType.TEXT, WSMsgType.BINARY):
                    request_type = None
                    try:
                        parsed = parse_message(msg.data)
                        request_type = parsed["type"]
                        self.handle(client, parsed)
                    except MessageError as exc:
                        if request_type is None and isinstance(msg.data, str):
                            request_type = _type_of(msg.data)
                        client.say({"type": "error", "message": str(exc), "request": request_type})
                elif msg.type == WSMsgType.ERROR:
                    break
        finally:
            self.hub.remove(client)
        return ws

    def app(self) -> web.Application:
        app = web.Application()
        app.router.add_get("/", self._page)
        app.router.add_get("/ws", self._ws)
        app.router.add_get("/static/{name}", self._static)
        app.router.add_get("/favicon.ico", _no_content)
        return app

    async def start_async(self):
        self._loop = asyncio.get_running_loop()
        self._runner = web.AppRunner(self.app(), access_log=None)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        await site.start()
        self.port = self._runner.addresses[0][1]
        self._render_thread.start()

    async def close_async(self):
        self._closing.set()
        self.player.close()
        for client in list(self.hub.clients):
            self.hub.remove(client)
            if not client.ws.closed:
                await client.ws.close()
        if self._runner is not None:
            await self._runner.cleanup()
        await asyncio.get_running_loop().run_in_executor(None, self._render_thread.join, 10)

    @property
    def url(self) -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "::") else self.host
        host = f"[{host}]" if ":" in host else host
        query = f"/?token={self.token}" if self.token else "/"
        return f"http://{host}:{self.port}{query}"


async def _no_content(request):
    return web.Response(status=204)


def _type_of(text: str):
    try:
        value = json.loads(text)
    except (ValueError, RecursionError):
        return None
    kind = value.get("type") if isinstance(value, dict) else None
    return kind if isinstance(kind, str) and len(kind) <= 64 else None


def _asset(name: str) -> str:
    return resources.files("lfdvr.viewer").joinpath("static", name).read_text("utf-8")
