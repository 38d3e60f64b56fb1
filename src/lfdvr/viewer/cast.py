"""The page's "show on Looking Glass" button: the light field the page shows, rendered at full
size as a quilt file and handed to the display through Looking Glass Bridge (which takes
files, not live frames), one cast at a time."""

from __future__ import annotations

import os
import shutil
import tempfile
import threading

from .._stream import Renderer
from ..bridge import Bridge, BridgeError
from ..io.writers import write_quilt
from .protocol import MessageError

KEEP = 2  # quilt files kept: the one shown, and the one before while Bridge switches


class Caster:
    def __init__(self, server):
        self.server = server
        self._busy = threading.Lock()
        self._folder: str | None = None
        self._written: list[str] = []
        self._count = 0  # quilts written
        self.casts = 0  # handed to Bridge

    def check(self):
        """Raises MessageError when this viewer cannot cast now (no quilt, one in flight)."""
        if self.server.quilt is None:
            raise MessageError(
                "showing on a Looking Glass needs a quilt: a horizontal rig "
                "(lfdvr view --quilt or --device)"
            )
        if self._busy.locked():
            raise MessageError("a cast to the Looking Glass is in progress")

    def cast(self) -> str:
        """Renders the current step with the current rig and TF, writes its quilt and has
        Bridge play it; returns what the page shows. Blocking: run it off the event loop.
        Raises MessageError with Bridge's reason where it is not running or refuses."""
        self.check()
        if not self._busy.acquire(blocking=False):
            raise MessageError("a cast to the Looking Glass is in progress")
        try:
            bridge = Bridge()
            try:
                bridge.orchestration  # noqa: B018 - no Bridge: say so before rendering
            except BridgeError as exc:
                raise MessageError(str(exc)) from None
            path = self._write_quilt()
            camera = self.server.orbit.camera()
            cols, rows = self.server.quilt
            W, H = camera.view_size
            try:
                bridge.cast(path, cols, rows, W / H, camera.views[0])
            except BridgeError as exc:
                raise MessageError(str(exc)) from None
            self.casts += 1
            return f"shown on the Looking Glass: {os.path.basename(path)}"
        finally:
            self._busy.release()

    def _write_quilt(self) -> str:
        s = self.server
        volume = s.steps.get(s.player.current)
        renderer = Renderer(s.orbit.camera(), s.tf_edit.transfer_function(), **s.renderer.options)
        light_field = renderer.render(volume)
        if self._folder is None:
            self._folder = tempfile.mkdtemp(prefix="lfdvr-cast-")
        cols, rows = s.quilt
        self._count += 1
        stem = os.path.join(self._folder, f"cast{self._count:04d}")
        path = write_quilt(
            light_field.images, stem, columns=cols, rows=rows, background=(0.0, 0.0, 0.0)
        )
        self._written.append(path)
        while len(self._written) > KEEP:
            os.unlink(self._written.pop(0))
        return path

    def close(self):
        if self._folder is not None:
            shutil.rmtree(self._folder, ignore_errors=True)
