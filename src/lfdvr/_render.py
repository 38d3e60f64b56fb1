"""`render()`: one volume through one light-field rig, numpy in and out."""

from __future__ import annotations

import dataclasses
import threading
import time
from typing import Literal

import numpy as np

from . import _core
from ._camera import LightFieldCamera
from ._params import BRICK_LEAF, OCTREE_LEAF, camera_params, march_params
from ._transfer import TransferFunction
from ._volume import Volume, as_volume
from .backends import Backend, select

Method = Literal["naive", "octree", "bricked"]
BackendName = Literal["cpu", "cuda", "webgpu", "auto"]
METHODS = ("naive", "octree", "bricked")


@dataclasses.dataclass
class LightField:
    """A rendered light field: `images` is float32 (nv, nu, H, W, 4), premultiplied RGBA."""

    images: np.ndarray
    stats: dict

    def view(self, i: int, j: int) -> np.ndarray:
        """View of column i, row j: (H, W, 4)."""
        return self.images[j, i]


@dataclasses.dataclass(frozen=True)
class RenderJob:
    """One volume's validated render: what a backend needs, with the kernels' parameters."""

    volume: Volume
    tf: TransferFunction
    method: str
    backend: Backend
    camera: _core.CameraParams
    march: _core.MarchParams
    brick_size: int = 0  # bricked: cells per brick edge
    leaf_size: int = (
        0  # bricked: cells per leaf of the in-brick skipping (0: none, the paper's renderer)
    )
    octree_leaf: int = OCTREE_LEAF  # octree: cells per leaf
    sampling: str = "software"  # "software" (the CPU's trilinear) or "hardware" (CUDA textures)


def _check_types(volume, camera, tf):
    if not isinstance(volume, Volume):
        raise TypeError(f"volume must be an lfdvr.Volume, got {type(volume).__name__}")
    if not isinstance(camera, LightFieldCamera):
        raise TypeError(f"camera must be an lfdvr.LightFieldCamera, got {type(camera).__name__}")
    if not isinstance(tf, TransferFunction):
        raise TypeError(f"tf must be an lfdvr.TransferFunction, got {type(tf).__name__}")


def _brick_size(value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"brick_size must be an integer, got {value!r}")
    if not 1 <= value < 2**31:
        raise ValueError(f"brick_size must be at least 1 and below 2**31, got {value}")
    return int(value)


def make_job(
    volume: Volume,
    camera: LightFieldCamera,
    tf: TransferFunction,
    method: Method = "bricked",
    backend: BackendName = "cpu",
    step=None,
    ref_step=None,
    ert: float = 1.0,
    shading=None,
    brick_size: int | None = None,
    leaf_skip: bool = True,
    sampling: str | None = None,
    jitter: bool = False,
) -> RenderJob:
    """Validates the arguments of `render` (see there) into a RenderJob."""
    volume = as_volume(volume)  # a numpy array is a volume of spacing 1
    _check_types(volume, camera, tf)
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    march = march_params(volume, step, ref_step, ert, shading, jitter)
    camera.check_reach(volume, march.step)  # float32 sample positions along the longest ray
    nu, nv = camera.views
    W, H = camera.view_size
    image_bytes = nu * nv * W * H * 16
    if image_bytes > 16 * 1024**3:
        raise MemoryError(
            f"camera asks for a {image_bytes / 1024**3:.1f} GiB light field (more than the "
            "16 GiB one render may return); reduce views or view_size"
        )
    if not isinstance(leaf_skip, (bool, np.bool_)):
        raise TypeError(f"leaf_skip must be True or False, got {leaf_skip!r}")
    chosen = select(backend)
    bricks = 0
    if method == "bricked":
        bricks = (
            chosen.default_brick_size(volume) if brick_size is None else _brick_size(brick_size)
        )
    leaf = BRICK_LEAF if (method == "bricked" and leaf_skip) else 0
    return RenderJob(
        volume,
        tf,
        method,
        chosen,
        camera_params(camera, volume),
        march,
        bricks,
        leaf,
        OCTREE_LEAF,
        chosen.sampling_mode(sampling),
    )


def prepare_job(job: RenderJob):
    """The CPU planning half of the brick pipeline (ESS, order, lists, sub-buffers), or None.

    Runs without the GIL, so a stream plans step t + 1 while step t renders.
    """
    return job.backend.prepare(job) if job.method == "bricked" else None


class _ProgressPoller:
    """Calls `report(fraction)` about every `interval` s from its own thread while a render
    advances a _core.Progress (the core never calls into Python), and 1.0 at the end."""

    def __init__(self, report, interval: float = 0.2):
        self.report, self.interval = report, interval
        self.counter = _core.Progress()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, name="lfdvr-progress", daemon=True)

    def _poll(self):
        while not self._stop.wait(self.interval):
            total = self.counter.total
            if total:
                self.report(min(self.counter.done / total, 1.0))

    def __enter__(self):
        self._thread.start()
        return self.counter

    def __exit__(self, exc_type, *_):
        self._stop.set()
        self._thread.join()
        if exc_type is None:
            self.report(1.0)


def run_job(job: RenderJob, prepared=None, progress=None) -> LightField:
    """Runs the job on its backend; `progress`, if given, is called with the fraction done
    (0..1) a few times a second from another thread, and with 1.0 at the end."""
    t0 = time.perf_counter()
    if progress is None:
        images, stats = job.backend.run(job, prepared)
    else:
        with _ProgressPoller(progress) as counter:
            images, stats = job.backend.run(job, prepared, counter)
    stats["t_total"] = time.perf_counter() - t0
    stats["method"] = job.method
    stats["backend"] = job.backend.name
    stats["sampling"] = job.sampling
    if job.method == "bricked":
        stats["brick_size"] = job.brick_size
        stats["leaf_skip"] = job.leaf_size > 0
        stats["leaf_size"] = job.leaf_size
    return LightField(images, stats)


def render(
    volume: Volume,
    camera: LightFieldCamera,
    tf: TransferFunction,
    method: Method = "bricked",
    backend: BackendName = "cpu",
    step=None,
    ref_step=None,
    ert: float = 1.0,
    shading=None,
    brick_size: int | None = None,
    leaf_skip: bool = True,
    sampling: str | None = None,
    jitter: bool = False,
    progress=None,
) -> LightField:
    """Render `volume` through every view of `camera` with transfer function `tf`.

    `method` is "bricked" (the paper's brick-major pipeline), "octree"
    (octree empty-space skipping) or "naive" (one full march per ray); all
    take the same samples. `backend` is "cpu", "cuda" or "auto" (CUDA when a
    device works). `step` is the sample distance in world units (default
    half the smallest spacing), `ref_step` the step the TF's opacities are
    given for (default the smallest spacing), `ert` the early ray
    termination threshold (1 turns it off), `shading` None, True or a
    `Shading`. `brick_size` (cells per brick edge) defaults to
    `default_brick_size`. `leaf_skip` (bricked only) also skips the
    TF-empty leaves of BRICK_LEAF cells inside non-empty bricks; False is
    the paper's renderer, which samples every cell of a non-empty brick.
    The images are the same either way. `sampling` is None or "software"
    (trilinear from voxels, the CPU's formula) or "hardware" (CUDA only: 3D
    texture filtering, 9-bit weights, a looser tolerance; docs/cuda.md).
    `jitter=True` starts each ray's samples at its own fraction of a step
    (fixed per pixel, the same for every renderer and backend), which turns
    the wood-grain rings of view-aligned sampling into fine noise; off, the
    samples sit at multiples of the step from each camera (docs/conventions.md).
    `progress`, a callable, receives the fraction done (0..1) while the
    render runs (from another thread; image rows or bricks counted by the core).
    """
    return run_job(
        make_job(
            volume,
            camera,
            tf,
            method,
            backend,
            step,
            ref_step,
            ert,
            shading,
            brick_size,
            leaf_skip,
            sampling,
            jitter,
        ),
        progress=progress,
    )
