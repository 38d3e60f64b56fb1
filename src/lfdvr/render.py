"""`render()`: one volume through one light-field rig, numpy in and out."""

from __future__ import annotations

import dataclasses
import math
import os
import time
from typing import Literal

import numpy as np

from ._validate import positive_float
from .camera import LightFieldCamera
from .transfer import TransferFunction
from .volume import Volume

Method = Literal["naive", "octree", "bricked"]
Backend = Literal["cpu", "cuda", "auto"]
METHODS = ("naive", "octree", "bricked")

#: Leaf size (cells) of the octree baseline.
OCTREE_LEAF = 8
#: Leaf size (cells) of the empty-space skipping inside bricks (bricked, leaf_skip=True).
BRICK_LEAF = 8


@dataclasses.dataclass(frozen=True)
class Shading:
    """Headlight Blinn-Phong coefficients (DESIGN.md defaults)."""

    ka: float = 0.25
    kd: float = 0.65
    ks: float = 0.35
    shininess: float = 24.0


@dataclasses.dataclass
class LightField:
    """A rendered light field: `images` is float32 (nv, nu, H, W, 4), premultiplied RGBA."""

    images: np.ndarray
    stats: dict

    def view(self, i: int, j: int) -> np.ndarray:
        """View of column i, row j: (H, W, 4)."""
        return self.images[j, i]


def _shading_params(shading) -> tuple[float, ...]:
    if shading is None or shading is False:
        return (0.0, 0.0, 0.0, 0.0, 0.0)
    if shading is True:
        shading = Shading()
    try:
        vals = tuple(float(getattr(shading, k)) for k in ("ka", "kd", "ks", "shininess"))
    except AttributeError:
        raise TypeError("shading must be None, True or an object with ka, kd, ks, shininess") from None
    if not all(math.isfinite(v) and v >= 0 for v in vals):
        raise ValueError(f"shading coefficients must be finite and non-negative, got {vals}")
    return (1.0,) + vals


def camera_numbers(cam: LightFieldCamera) -> list[float]:
    """The flat layout of kernels/shared.h's CameraParams that _core unpacks."""
    w, h = cam.half_window
    return [*cam.center, *cam.forward, *cam.right, *cam.true_up, cam.focus, w, h,
            *cam.baseline, *cam.views, *cam.view_size]


def default_brick_size(volume: Volume | None = None) -> int:
    """Largest power-of-two brick (16..128) whose voxels, apron included, fit in one core's
    L2 cache, and of which at least 4 fit along the volume's longest axis.

    The paper's argument: a brick that stays in the cache while every view
    samples it. The second bound keeps enough bricks for the front-to-back
    lists to bite (the empty space inside a brick is skipped leaf by leaf).
    Measured on a 2 MiB-L2 Xeon (docs/benchmarks.md): 64 at 256^3 and 512^3.
    The L2 size is read from sysfs; 2 MiB is assumed where it is not available.
    """
    l2 = _cache_bytes(level=2) or 2 * 1024 * 1024
    itemsize = volume.data.dtype.itemsize if volume is not None else 4
    longest = max(volume.dims) if volume is not None else 512
    size = 16
    while size < 128 and (2 * size + 2) ** 3 * itemsize <= l2 and 2 * size <= longest // 4:
        size *= 2
    return size


def _cache_bytes(level: int) -> int | None:
    base = "/sys/devices/system/cpu/cpu0/cache"
    try:
        for entry in sorted(os.listdir(base)):
            with open(os.path.join(base, entry, "level")) as f:
                if int(f.read()) != level:
                    continue
            with open(os.path.join(base, entry, "type")) as f:
                if f.read().strip() == "Instruction":
                    continue
            with open(os.path.join(base, entry, "size")) as f:
                text = f.read().strip()
            mult = {"K": 1024, "M": 1024**2, "G": 1024**3}.get(text[-1], 1)
            return int(text.rstrip("KMG")) * mult
    except (OSError, ValueError):
        return None
    return None


def _check_types(volume, camera, tf):
    if not isinstance(volume, Volume):
        raise TypeError(f"volume must be an lfdvr.Volume, got {type(volume).__name__}")
    if not isinstance(camera, LightFieldCamera):
        raise TypeError(f"camera must be an lfdvr.LightFieldCamera, got {type(camera).__name__}")
    if not isinstance(tf, TransferFunction):
        raise TypeError(f"tf must be an lfdvr.TransferFunction, got {type(tf).__name__}")


def march_numbers(volume: Volume, step=None, ref_step=None, ert=1.0, shading=None) -> list[float]:
    """step, opacity exponent, ert and shading as kernels/shared.h's MarchParams."""
    smallest = float(volume.spacing.min())
    step = 0.5 * smallest if step is None else positive_float("step", step)
    ref_step = smallest if ref_step is None else positive_float("ref_step", ref_step)
    if isinstance(ert, bool) or not isinstance(ert, (int, float)) or not (0.0 < ert <= 1.0):
        raise ValueError(f"ert must be a number in (0, 1], got {ert!r}")
    samples = float(np.linalg.norm(volume.extent)) / step
    if samples > 1e7:
        raise ValueError(f"step {step} is absurdly small for this volume ({samples:.3g} samples per ray)")
    return [step, step / ref_step, float(ert), *_shading_params(shading)]


@dataclasses.dataclass(frozen=True)
class RenderJob:
    """One volume's validated render: what a backend needs, in the kernels' layout."""

    volume: Volume
    tf: TransferFunction
    method: str
    backend: object  # the backend module's `run`
    camera: list
    march: list
    region: int  # brick size (bricked) or octree leaf size
    leaf: int = 0  # bricked: leaf size of the in-brick skipping (0: none, the paper's renderer)
    sampling: str = "software"  # "software" (the CPU's trilinear) or "hardware" (CUDA textures)


def make_job(volume: Volume, camera: LightFieldCamera, tf: TransferFunction,
             method: Method = "bricked", backend: Backend = "cpu", step=None, ref_step=None,
             ert: float = 1.0, shading=None, brick_size: int | None = None,
             leaf_skip: bool = True, sampling: str | None = None) -> RenderJob:
    """Validates the arguments of `render` (see there) into a RenderJob."""
    _check_types(volume, camera, tf)
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    march = march_numbers(volume, step, ref_step, ert, shading)
    nu, nv = camera.views
    W, H = camera.view_size
    image_bytes = nu * nv * W * H * 16
    if image_bytes > 16 * 1024**3:
        raise ValueError(f"camera asks for a {image_bytes / 1024**3:.1f} GiB light field; "
                         "reduce views or view_size")
    if method == "bricked":
        region = default_brick_size(volume) if brick_size is None else _brick_size(brick_size)
    else:
        region = OCTREE_LEAF
    if not isinstance(leaf_skip, (bool, np.bool_)):
        raise TypeError(f"leaf_skip must be True or False, got {leaf_skip!r}")
    leaf = BRICK_LEAF if (method == "bricked" and leaf_skip) else 0
    from .backends import select

    run = select(backend)
    sampling = run.sampling_mode(sampling)  # each backend says which modes it has
    return RenderJob(volume, tf, method, run, camera_numbers(camera), march, region, leaf, sampling)


def prepare_job(job: RenderJob):
    """The CPU planning half of the brick pipeline (ESS, order, lists, sub-buffers), or None.

    Runs without the GIL, so a stream plans step t + 1 while step t renders.
    """
    prepare = getattr(job.backend, "prepare", None)
    if job.method != "bricked" or prepare is None:
        return None
    return prepare(job.volume, job.tf, job.camera, job.region, leaf=job.leaf)


def run_job(job: RenderJob, prepared=None) -> LightField:
    t0 = time.perf_counter()
    images, stats = job.backend(job.method, job.volume, job.tf, job.camera, job.march, job.region,
                                prepared=prepared, leaf=job.leaf, sampling=job.sampling)
    stats["t_total"] = time.perf_counter() - t0
    stats["method"] = job.method
    stats["backend"] = job.backend.name
    stats["sampling"] = job.sampling
    if job.method == "bricked":
        stats["brick_size"] = job.region
        stats["leaf_skip"] = job.leaf
    return LightField(images, stats)


def render(volume: Volume, camera: LightFieldCamera, tf: TransferFunction,
           method: Method = "bricked", backend: Backend = "cpu", step=None, ref_step=None,
           ert: float = 1.0, shading=None, brick_size: int | None = None,
           leaf_skip: bool = True, sampling: str | None = None) -> LightField:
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
    """
    return run_job(make_job(volume, camera, tf, method, backend, step, ref_step, ert, shading,
                            brick_size, leaf_skip, sampling))


def _brick_size(value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"brick_size must be an integer, got {value!r}")
    if value < 1:
        raise ValueError(f"brick_size must be at least 1, got {value}")
    return int(value)
