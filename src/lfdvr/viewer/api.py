"""lfdvr.view(): the viewer from Python, its event loop in a background thread."""

from __future__ import annotations

import asyncio
import threading

from .calibration import load_calibration, parse_calibration
from .client_render import check_mode
from .rig import Orbit, TFEdit
from .server import ViewerServer
from .timeline import Steps


class ViewerHandle:
    """A running viewer: `url`, `close()`; shows itself inline in a notebook."""

    def __init__(self, server: ViewerServer):
        self.server = server
        self._loop = asyncio.new_event_loop()
        self._started = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, daemon=True, name="lfdvr-viewer-loop")
        self._thread.start()
        self._started.wait()
        if self._error is not None:
            raise self._error

    def _run(self):
        asyncio.set_event_loop(self._loop)
        try:
            self._loop.run_until_complete(self.server.start_async())
        except BaseException as exc:  # noqa: BLE001 - re-raised in the caller's thread
            self._error = exc
            self._started.set()
            return
        self._started.set()
        self._loop.run_forever()
        self._loop.run_until_complete(self.server.close_async())
        self._loop.close()

    @property
    def url(self) -> str:
        return self.server.url

    def close(self):
        if self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(timeout=20)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _repr_html_(self):
        return (
            f'<iframe src="{self.url}" width="100%" height="640" style="border:0"></iframe>'
            f'<p><a href="{self.url}" target="_blank">{self.url}</a></p>'
        )

    def __repr__(self):
        return f"ViewerHandle({self.url})"


def view(
    source,
    camera=None,
    tf=None,
    *,
    quilt=None,
    mode="latest",
    host="127.0.0.1",
    port=0,
    calibration=None,
    playing=True,
    open_browser=False,
    render="auto",
    **render_options,
) -> ViewerHandle:
    """Serve a live view of `source` (a Volume, a 3D/4D array, a list of Volumes, a path,
    or any iterable of steps) and return its handle.

    `camera` (a LightFieldCamera) gives the views, view size, and the starting
    orbit; default 8x6 views of 128^2. `tf` (a TransferFunction or a preset
    name) the starting colours. `quilt=(cols, rows)` sends a horizontal rig as a
    Looking Glass quilt. `calibration` is a visual.json path or dict.
    `render` is where the light field is drawn: "server" (frames from this process),
    "client" (the page renders it with WebGPU from the volume, falling back to server
    frames where it cannot) or "auto" (the default: as "client", but a page with only a
    software WebGPU adapter takes server frames); see docs/viewer.md.
    `render_options` go to lfdvr.Renderer (backend, method, shading, ...).
    """
    from .._transfer import TransferFunction

    steps = source if isinstance(source, Steps) else Steps.from_source(source)
    first = steps.get(0)
    orbit = (
        Orbit(views=(8, 6), view_size=(128, 128))
        if camera is None
        else Orbit.from_camera(camera, first)
    )
    lo, hi = first.finite_range()
    if hi <= lo:
        hi = lo + 1.0
    if tf is None or isinstance(tf, str):
        edit = TFEdit(tf or "fire", TFEdit.own_range(tf or "fire") or (lo, hi))
    elif isinstance(tf, TransferFunction):
        edit = TFEdit.from_transfer_function(tf)
    else:
        raise TypeError(f"tf must be a TransferFunction or a preset name, got {type(tf).__name__}")
    if quilt is not None:
        cols, rows = quilt
        if orbit.views[1] != 1 or orbit.views[0] > cols * rows:
            raise ValueError(
                f"a {cols}x{rows} quilt needs a horizontal rig of at most "
                f"{cols * rows} views, got {orbit.views[0]}x{orbit.views[1]}"
            )
    if isinstance(calibration, str) or hasattr(calibration, "__fspath__"):
        calibration = load_calibration(calibration)
    elif calibration is not None:
        calibration = parse_calibration(calibration)
    server = ViewerServer(
        steps,
        orbit,
        edit,
        quilt=quilt,
        mode=mode,
        host=host,
        port=port,
        calibration=calibration,
        playing=playing,
        render=check_mode(render),
        **render_options,
    )
    handle = ViewerHandle(server)
    if open_browser:
        import webbrowser

        webbrowser.open(handle.url)
    return handle
