"""`lfdvr demo`: the built-in time-varying supernova as a newcomer's first light field.

Writes to the output folder: a Looking Glass quilt video (one 8x6 quilt of
48 horizontal views per time step, the rig turning around the volume while
it expands), a still quilt and a 5x5 light-field grid image.
"""

from __future__ import annotations

import os
import time

from .. import io, outputs, scenes
from .._camera import LightFieldCamera
from .._stream import Renderer
from .._transfer import TransferFunction
from .progress import Progress

QUILT_VIEWS = (48, 1)  # Looking Glass Portrait: 8 x 6 tiles, horizontal parallax only
QUILT_VIEW_SIZE = (96, 128)  # aspect 0.75, as the Portrait's views
BACKGROUND = (0.0, 0.0, 0.0)  # displays show light on black
# The supernova's shell stays within 0.65 of the volume's bounding sphere: a zoom of 1.4 on
# the default framing (the whole sphere in every view) fills the views without cropping it.
# What the demo writes in its folder.
VIDEO = "supernova_quilt_qs8x6a0.75.mp4"
STILL = "supernova"  # + _qs8x6a0.75.png
GRID = "supernova_grid_5x5.png"


def _quilt_camera(volume, step, view_size, tf, framing="step"):
    # Views differ only horizontally: an off-axis row of cameras over a 40 degree view cone;
    # the visible supernova fills the view ("orbit": one distance for the whole video).
    return LightFieldCamera.orbit(
        volume,
        step=step,
        steps=200,
        views=QUILT_VIEWS,
        view_size=view_size,
        elevation=10.0,
        tf=tf,
        framing=framing,
    )


def demo_outputs(out="out") -> list[str]:
    """The files the demo writes in `out`."""
    still = io.quilt_filename(os.path.join(out, STILL), 8, 6, 0.75)
    return [os.path.join(out, VIDEO), still, os.path.join(out, GRID)]


def run_demo(out="out", size=128, steps=12, backend="auto", log=print, overwrite=False):
    """Writes the demo's files in `out`; files of an earlier demo there are replaced only
    with `overwrite` (else a FileExistsError naming one, before anything is rendered)."""
    if not overwrite:
        problem = outputs.refusal(demo_outputs(out), elsewhere="--out")
        if problem:
            raise FileExistsError(problem)
    os.makedirs(out, exist_ok=True)
    tf = TransferFunction.preset("fire")
    first = scenes.supernova(size, t=0.0)
    renderer = Renderer(
        _quilt_camera(first, 0, QUILT_VIEW_SIZE, tf, "orbit"),
        tf,
        backend=backend,
        shading=True,
        jitter=True,
    )
    t0 = time.perf_counter()
    times = [0.2 + 0.8 * k / max(steps - 1, 1) for k in range(steps)]
    bar = Progress(steps, "supernova quilt video")
    stats = {}

    def quilts():
        source = (scenes.supernova(size, t=t) for t in times)
        for frame in renderer.stream(source):
            # The rig turns a little each step: a change of camera applies from the next step.
            renderer.camera = _quilt_camera(first, frame.index + 1, QUILT_VIEW_SIZE, tf, "orbit")
            stats.update(frame.light_field.stats)
            bar.update(1)
            yield frame.images

    W, H = QUILT_VIEW_SIZE  # the encoder starts before the stream (see write_quilt_video)
    video = io.write_quilt_video(
        quilts(),
        os.path.join(out, VIDEO),
        fps=8,
        columns=8,
        rows=6,
        size=(8 * W, 6 * H),
    )
    bar.close()
    log(
        f"wrote {video} ({steps} quilts, {time.perf_counter() - t0:.1f} s, "
        f"{stats.get('backend')} backend)"
    )

    still_volume = scenes.supernova(size, t=0.7)
    still = Renderer(
        _quilt_camera(still_volume, 0, (192, 256), tf),
        tf,
        backend=backend,
        shading=True,
        jitter=True,
    )
    path = io.write_quilt(
        still.render(still_volume).images,
        os.path.join(out, STILL),
        columns=8,
        rows=6,
        background=BACKGROUND,
    )
    log(f"wrote {path}")

    grid_cam = LightFieldCamera.orbit(
        still_volume, step=6, views=(5, 5), view_size=(160, 160), tf=tf
    )
    grid = Renderer(grid_cam, tf, backend=backend, shading=True, jitter=True).render(still_volume)
    path = io.write_grid(grid.images, os.path.join(out, GRID), background=BACKGROUND)
    log(f"wrote {path}")
    log(f"demo done in {time.perf_counter() - t0:.1f} s")
