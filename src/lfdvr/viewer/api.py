"""lfdvr.view(): the viewer from Python, its event loop in a background thread."""

from __future__ import annotations

import asyncio
import math
import threading

from .._camera import LightFieldCamera
from .._transfer import TransferFunction, percentile_range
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
    value_range=None,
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

    `camera` (a LightFieldCamera) gives the views, view size, and the starting orbit: the
    user then turns the rig about its look-at point and its up; default
    LightFieldCamera.orbit's rig of 8x6 views of 128^2, framing what the transfer function
    shows (the view lfdvr render gives: an oriented scan from the front, head up). `tf` (a
    TransferFunction or a preset name, over its own range or the data's 0.5-99.5
    percentiles, or over `value_range` (lo, hi)) the starting colours. `quilt=(cols,
    rows)` sends a horizontal rig as a Looking Glass quilt. `calibration` is a
    visual.json path or dict.
    `render` is where the light field is drawn: "server" (frames from this process),
    "client" (the page renders it with WebGPU from the volume, falling back to server
    frames where it cannot) or "auto" (the default: as "client", but a page with only a
    software WebGPU adapter takes server frames); see docs/viewer.md.
    `render_options` go to lfdvr.Renderer (backend, method, shading, ...).
    """
    steps = source if isinstance(source, Steps) else Steps.from_source(source)
    first = steps.get(0)
    edit = starting_edit(tf, first, value_range)
    if camera is None:  # lfdvr render's default rig, framing what the TF shows
        camera = LightFieldCamera.orbit(
            first, views=(8, 6), view_size=(128, 128), tf=edit.transfer_function()
        )
    orbit = Orbit.from_camera(camera)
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


def starting_edit(tf, volume, value_range=None) -> TFEdit:
    """The viewer's starting transfer function: `tf` (a TransferFunction, a preset name, or
    None for "fire") over `value_range`, else the preset's own range, else the 0.5-99.5
    percentiles of `volume`, as lfdvr render takes them."""
    if value_range is not None:
        lo, hi = (float(v) for v in value_range)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"value_range needs finite lo < hi, got {value_range!r}")
    if tf is None or isinstance(tf, str):
        preset = tf or "fire"
        rng = value_range or TFEdit.own_range(preset) or percentile_range(volume.data)
        return TFEdit(preset, tuple(float(v) for v in rng))
    if value_range is not None:
        raise ValueError("value_range is for a preset name; a TransferFunction has its own")
    if isinstance(tf, TransferFunction):
        return TFEdit.from_transfer_function(tf)
    raise TypeError(f"tf must be a TransferFunction or a preset name, got {type(tf).__name__}")
