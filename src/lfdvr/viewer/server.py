"""The viewer's server: a render thread feeding a Hub, and the aiohttp app in front of it.

The render stream (lfdvr.Renderer.stream) runs in its own threads; the thread
that consumes its frames also encodes them, so the event loop only moves bytes.
"""

from __future__ import annotations

import asyncio
import dataclasses
import ipaddress
import logging
import re
import secrets
import threading
import time
from importlib import resources

from aiohttp import WSMsgType, web

from .._render import make_job
from .._stream import Renderer, StepError
from . import client_render, encode
from .cast import Caster
from .hub import Hub
from .protocol import MessageError, load_json, pack_frame, parse_message
from .rig import Orbit, TFEdit
from .timeline import Player, Steps

log = logging.getLogger("lfdvr.viewer")

REDUCED_SCALE = 0.5  # view size while the user drags
REFINE_AFTER = 0.3  # seconds without input before the full-size render
MAX_WS_BYTES = 1 << 20  # aiohttp closes above this; parse_message answers above 16 KiB
APPLY_INTERVAL = 0.02  # s: steering changes are applied at most 50 times a second
ASSET_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9_.-]{0,63}")
ORBIT_FIELDS = ("azimuth", "elevation", "zoom", "cone")
SETTING_ERRORS = (ValueError, TypeError, MemoryError, RuntimeError, OverflowError)


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def host_name(header: str) -> str:
    """The host of a Host header without its port: "127.0.0.2:8080" -> "127.0.0.2",
    "[::1]:8080" -> "::1"."""
    if header.startswith("["):
        return header[1:].split("]", 1)[0]
    return header.rsplit(":", 1)[0] if header.count(":") == 1 else header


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
        render="auto",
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
        self.reference = steps.get(0)  # the step the settings are checked against
        self.scale = 1.0
        self._last_input = 0.0
        self.renderer = Renderer(orbit.camera(), tf.transfer_function(), **render_options)
        self.player = Player(steps, playing=playing)
        self.hub = Hub(send_timeout=send_timeout, ack_timeout=ack_timeout)
        self.feed = client_render.ClientFeed(self, render)  # pages that render themselves
        self.caster = Caster(self)  # the page's "show on Looking Glass" button
        self.frame_id = 0
        self.pipeline_dropped = 0
        self._dirty: dict = {}  # clients with pending changes, in order of arrival
        self.received = self.coalesced = self.applied = self.refused = 0  # steering messages
        self._apply_wake: asyncio.Event | None = None
        self._applier: asyncio.Task | None = None
        self._refine_timer: asyncio.TimerHandle | None = None
        self._hist_cache: dict[int, dict] = {}
        self._loop: asyncio.AbstractEventLoop | None = None
        self._runner: web.AppRunner | None = None
        self._closing = threading.Event()
        self._render_thread = threading.Thread(
            target=self._render_loop, daemon=True, name="lfdvr-viewer-render"
        )

    # -- the render side (its own thread) ---------------------------------------
    def _render_loop(self):
        if self.feed.mode != "server":
            return self.feed.serve()  # client_render.py: frames only while a page wants them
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
    def _commit(self, orbit: Orbit, edit: TFEdit, interacting: bool):
        """Makes `orbit` and `edit` current once the rig and TF they produce are valid
        for the reference volume and the render options; raises MessageError and
        changes nothing otherwise."""
        scale = REDUCED_SCALE if interacting else 1.0
        try:
            camera = orbit.camera(scale)
            full = camera if scale == 1.0 else orbit.camera()
            tf = edit.transfer_function()
            edit.state()  # what every state and info message will carry
            options = self.renderer.options
            for cam in {id(camera): camera, id(full): full}.values():
                make_job(self.reference, cam, tf, **options)
            self.renderer._update(camera=camera, tf=tf)
        except SETTING_ERRORS as exc:
            raise MessageError(f"refused, the view would be invalid: {exc}") from None
        self.orbit, self.tf_edit, self.scale = orbit, edit, scale
        if interacting:
            self._last_input = time.monotonic()
            if self._refine_timer is None and self._loop is not None:  # one timer at a time
                self._refine_timer = self._loop.call_later(REFINE_AFTER + 0.02, self._refine)
        self.player.rerender()

    def _refine(self):
        """Progressive refinement: the current step again at full size once input stops."""
        self._refine_timer = None
        if self.scale < 1.0:
            wait = REFINE_AFTER - (time.monotonic() - self._last_input)
            if wait > 0 and self._loop is not None:
                self._refine_timer = self._loop.call_later(wait + 0.02, self._refine)
                return
            try:
                self._commit(self.orbit, self.tf_edit, False)
            except MessageError as exc:  # the same settings were valid a moment ago
                log.warning("viewer refine: %s", exc)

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
            "render": self.feed.info(),
        }

    def receive(self, client, data):
        """One message from `client`: an ack is applied at once, a steering message
        waits in the client's inbox for the applier; a bad one is an error reply."""
        request_type = None
        try:
            msg = parse_message(data)
            request_type = msg["type"]
            if request_type == "render":  # which side renders this page's light field
                self.feed.set_side(client, msg)
                return
            if request_type == "cast":
                self.caster.check()
                self._loop.create_task(self._cast(client))
                return
            if request_type == "ack":
                if not client.ack(msg["frame"]):
                    raise MessageError(f"frame {msg['frame']} is not awaiting acknowledgement")
                return
            self.received += 1
            self.coalesced += client.inbox.merge(msg, self.tf_edit.preset)
            self._dirty[client] = None
            if self._apply_wake is not None:
                self._apply_wake.set()
        except MessageError as exc:
            if request_type is None and isinstance(data, str):
                request_type = _type_of(data)
            client.say({"type": "error", "message": str(exc), "request": request_type})

    async def _cast(self, client):
        try:
            said = await self._loop.run_in_executor(None, self.caster.cast)
            client.say({"type": "cast", "message": said})
        except MessageError as exc:
            client.say({"type": "error", "message": str(exc), "request": "cast"})
        except Exception as exc:  # a render or a write that failed: the page says why
            client.say({"type": "error", "message": f"cast failed: {exc}", "request": "cast"})

    def apply(self, kind: str, change: dict) -> bool:
        """Apply one client's pending change of `kind` ("camera", "tf", "playback");
        raises MessageError, leaving the state as it was, for a change that is refused."""
        if kind == "camera":
            orbit = dataclasses.replace(
                self.orbit, **{k: change[k] for k in ORBIT_FIELDS if k in change}
            )
            orbit.azimuth %= 360.0
            self._commit(orbit, self.tf_edit, change.get("interacting", False))
        elif kind == "tf":
            edit = dataclasses.replace(self.tf_edit)
            if "preset" in change:
                if change["preset"] not in edit.presets:
                    raise MessageError(
                        f"unknown preset {change['preset']!r}; known: {', '.join(edit.presets)}"
                    )
                if change["preset"] != edit.preset and "points" not in change:
                    edit.points = []  # a new preset brings its own opacity curve
                own = TFEdit.own_range(change["preset"])
                if change["preset"] != edit.preset and own is not None:
                    edit.value_range = own  # a CT preset's Hounsfield units, as lfdvr render
                edit.preset = change["preset"]
            if "points" in change:
                edit.points = list(change["points"])
            if "range" in change:
                edit.value_range = tuple(change["range"])
            self._commit(self.orbit, edit, change.get("interacting", False))
        elif kind == "playback":
            player = self.player
            if "playing" in change:
                player.play() if change["playing"] else player.pause()
            if "base" in change or change.get("delta"):
                target = change.get("base", player.current)
                if change.get("delta"):
                    first, count = self.steps.first(), max(self.steps.count(), 1)
                    if count <= first:
                        raise MessageError("no steps are held to step through")
                    target = first + (target + change["delta"] - first) % (count - first)
                try:
                    player.seek(target)
                except ValueError as exc:
                    raise MessageError(str(exc)) from None
            if "fps" in change:
                player.set_fps(change["fps"])
        return True

    def _apply_one(self, client, kind: str, change: dict) -> bool:
        """One client's change; a refusal is said to that client alone."""
        request = change.pop("request", None) or kind
        try:
            changed = self.apply(kind, change)
            self.applied += 1
            return changed
        except MessageError as exc:
            self.refused += 1
            client.say({"type": "error", "message": str(exc), "request": request})
        except Exception as exc:  # noqa: BLE001 - one change, not the viewer
            self.refused += 1
            log.warning("viewer: %s change failed: %r", kind, exc)
            client.say(
                {"type": "error", "message": f"{type(exc).__name__}: {exc}", "request": request}
            )
        return False

    def _apply_cameras(self, cameras: list) -> bool:
        """Every client's camera change in one commit; where the merged change is
        refused, each is applied in turn so that the refusal reaches its sender."""
        merged: dict = {}
        for _, _, change in cameras:
            merged.update({k: v for k, v in change.items() if k != "request"})
        merged["interacting"] = cameras[-1][2].get("interacting", False)  # the last commit's
        try:
            changed = self.apply("camera", merged)
        except Exception:  # noqa: BLE001 - found again, and said, one by one below
            return any([self._apply_one(*item) for item in cameras])
        self.applied += len(cameras)
        return changed

    async def _apply_loop(self):
        """Applies the clients' pending changes at most every APPLY_INTERVAL, then sends
        one state to everyone. The camera changes of every client are merged into one
        commit (later fields override earlier ones, as applying them in turn would), so
        a crowd steering at once costs one re-plan, not one each; TF and playback
        changes are applied in turn, with the event loop free in between."""
        while not self._closing.is_set():
            await self._apply_wake.wait()
            self._apply_wake.clear()
            pending = []
            while self._dirty:
                client = next(iter(self._dirty))
                del self._dirty[client]
                pending += [(client, kind, change) for kind, change in client.inbox.take().items()]
            cameras = [item for item in pending if item[1] == "camera"]
            changed = self._apply_cameras(cameras) if cameras else False
            for client, kind, change in pending:
                if kind != "camera":
                    changed |= self._apply_one(client, kind, change)
                    await asyncio.sleep(0)
            if changed:
                try:
                    self.hub.say_all(self.state())
                except Exception as exc:  # noqa: BLE001 - the next change says it again
                    log.warning("viewer state: %r", exc)
            await asyncio.sleep(APPLY_INTERVAL)

    # -- HTTP -----------------------------------------------------------------------
    def _check_access(self, request: web.Request):
        if self.token is not None:
            given = request.query.get("token", "").encode("utf-8", "surrogateescape")
            if not secrets.compare_digest(given, self.token.encode()):
                raise web.HTTPForbidden(
                    text="missing or wrong token: use the URL the server printed"
                )
        host = request.host
        # Without a token only a loopback name or address may be asked for: a page of a
        # name that resolves to loopback (DNS rebinding) sends its own name.
        if self.token is None and not is_loopback(host_name(host)):
            raise web.HTTPForbidden(text="unexpected Host header")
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
        if ext not in types or not ASSET_NAME.fullmatch(name):
            raise web.HTTPNotFound()
        try:
            return web.Response(text=_asset(name), content_type=types[ext])
        except (OSError, ValueError):
            raise web.HTTPNotFound() from None

    async def _ws(self, request):
        self._check_access(request)
        ws = web.WebSocketResponse(heartbeat=20.0, compress=False, max_msg_size=MAX_WS_BYTES)
        await ws.prepare(request)
        client = self.hub.add(ws)
        self.feed.joined(client)
        client.say(self.info())
        try:
            async for msg in ws:
                if msg.type in (WSMsgType.TEXT, WSMsgType.BINARY):
                    await client.inbox.admit()  # the rate limit; yields to the others
                    self.receive(client, msg.data)
                elif msg.type == WSMsgType.ERROR:
                    break
        finally:
            self.hub.remove(client)  # what it sent before it left is still applied
        return ws

    def app(self) -> web.Application:
        app = web.Application(middlewares=[_bad_requests])
        app.router.add_get("/", self._page)
        app.router.add_get("/ws", self._ws)
        app.router.add_get("/static/{name}", self._static)
        app.router.add_get("/kernels/{dtype}/{shading}.wgsl", client_render.kernel_route(self))
        app.router.add_get("/favicon.ico", _no_content)
        return app

    async def start_async(self):
        self._loop = asyncio.get_running_loop()
        self._apply_wake = asyncio.Event()
        self._applier = self._loop.create_task(self._apply_loop())
        self._runner = web.AppRunner(self.app(), access_log=None)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        await site.start()
        self.port = self._runner.addresses[0][1]
        self._render_thread.start()

    async def close_async(self):
        self._closing.set()
        self.player.close()
        if self._applier is not None:
            self._applier.cancel()
        if self._refine_timer is not None:
            self._refine_timer.cancel()
        for client in list(self.hub.clients):
            self.hub.remove(client)
            if not client.ws.closed:
                await client.ws.close()
        if self._runner is not None:
            await self._runner.cleanup()
        await asyncio.get_running_loop().run_in_executor(None, self._render_thread.join, 10)
        self.caster.close()

    @property
    def url(self) -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "::") else self.host
        host = f"[{host}]" if ":" in host else host
        query = f"/?token={self.token}" if self.token else "/"
        return f"http://{host}:{self.port}{query}"


async def _no_content(request):
    return web.Response(status=204)


@web.middleware
async def _bad_requests(request, handler):
    """A request the handlers cannot decode (a path or query that is not valid text) is
    a 400, not a server error."""
    try:
        return await handler(request)
    except (UnicodeError, ValueError) as exc:
        log.info("viewer: bad request %r: %s", request.raw_path[:200], exc)
        raise web.HTTPBadRequest(text="bad request") from None


def _type_of(text: str):
    try:
        value = load_json(text)
    except MessageError:
        return None
    kind = value.get("type") if isinstance(value, dict) else None
    return kind if isinstance(kind, str) and len(kind) <= 64 else None


def _asset(name: str) -> str:
    return resources.files("lfdvr.viewer").joinpath("static", name).read_text("utf-8")
