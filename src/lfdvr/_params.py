"""The kernels' parameters from the user's objects, by name.

Each function fills one struct of kernels/shared.h that the compiled core
binds (`_core.CameraParams`, `_core.MarchParams`); both backends hand those
to the core, which alone lays out the records the kernels read. This
module imports only the data types and the core, so any module may import it.
"""

from __future__ import annotations

import dataclasses
import math
import numbers

import numpy as np

from . import _core
from ._camera import LightFieldCamera
from ._machine import cache_bytes
from ._validate import positive_float
from ._volume import Volume

#: Leaf size (cells) of the octree baseline.
OCTREE_LEAF = 8
#: Leaf size (cells) of the empty-space skipping inside bricks (bricked, leaf_skip=True).
BRICK_LEAF = 8
#: The most samples one ray may take (a guard against absurdly small steps).
MAX_SAMPLES_PER_RAY = 1e7
#: The smallest step, as a fraction of the smallest spacing: trilinear samples
#: closer than a thousandth of a voxel add nothing but time.
MIN_STEP_FRACTION = 1e-3


@dataclasses.dataclass(frozen=True)
class Shading:
    """Headlight Blinn-Phong coefficients (docs/conventions.md defaults)."""

    ka: float = 0.25
    kd: float = 0.65
    ks: float = 0.35
    shininess: float = 24.0


def shading_values(shading) -> Shading | None:
    """`shading` (None, False, True or an object with ka, kd, ks, shininess) as a Shading or
    None."""
    if shading is None or shading is False:
        return None
    if shading is True:
        return Shading()
    try:
        vals = tuple(float(getattr(shading, k)) for k in ("ka", "kd", "ks", "shininess"))
    except (AttributeError, TypeError, ValueError):
        raise TypeError(
            "shading must be None, True or an object with ka, kd, ks, shininess"
        ) from None
    if not all(math.isfinite(v) and v >= 0 for v in vals):
        raise ValueError(f"shading coefficients must be finite and non-negative, got {vals}")
    return Shading(*vals)


def camera_params(cam: LightFieldCamera, volume: Volume | None = None) -> _core.CameraParams:
    """The rig as kernels/shared.h's CameraParams, in the frame where the
    volume's index axes are the world axes (the kernels sample in index
    space): a volume with a `direction` other than the identity moves the
    camera, not its voxels."""
    center, forward, right, up = cam.center, cam.forward, cam.right, cam.true_up
    direction = getattr(volume, "direction", None)
    if direction is not None and not np.array_equal(direction, np.eye(3)):
        # World p = origin + D q' for the axis-aligned position q'; D is
        # orthonormal, so q' = D^T (p - origin). The right vector is carried,
        # not recomputed, so that a mirrored storage renders mirrored back.
        rot = np.asarray(direction, np.float64).T
        origin = np.asarray(volume.origin, np.float64)
        center = origin + rot @ (center - origin)
        forward, right, up = rot @ forward, rot @ right, rot @ up
    p = _core.CameraParams()
    p.center, p.forward, p.right, p.up = (
        tuple(float(v) for v in vec) for vec in (center, forward, right, up)
    )
    p.focus = cam.focus
    p.half_w, p.half_h = cam.half_window
    p.bx, p.by = (float(b) for b in cam.baseline)
    p.nu, p.nv = cam.views
    p.width, p.height = cam.view_size
    return p


def march_params(
    volume: Volume, step=None, ref_step=None, ert=1.0, shading=None, jitter=False
) -> _core.MarchParams:
    """Step, opacity exponent, early ray termination, jitter and shading as kernels/shared.h's
    MarchParams."""
    smallest = float(volume.spacing.min())
    step = 0.5 * smallest if step is None else positive_float("step", step)
    ref_step = smallest if ref_step is None else positive_float("ref_step", ref_step)
    if (
        isinstance(ert, (bool, np.bool_))
        or not isinstance(ert, numbers.Real)
        or not (0.0 < float(ert) <= 1.0)
    ):
        raise ValueError(f"ert must be a number in (0, 1], got {ert!r}")
    if step < MIN_STEP_FRACTION * smallest:
        raise ValueError(
            f"step {step:g} is below {MIN_STEP_FRACTION:g} of the smallest voxel spacing "
            f"({smallest:g}): samples that close add nothing to the picture but time; "
            f"use a step of at least {MIN_STEP_FRACTION * smallest:g}"
        )
    samples = float(np.linalg.norm(volume.extent)) / step
    if samples > MAX_SAMPLES_PER_RAY:
        raise ValueError(
            f"step {step} is absurdly small for this volume ({samples:.3g} samples per ray)"
        )
    p = _core.MarchParams()
    if not isinstance(jitter, (bool, np.bool_)):
        raise TypeError(f"jitter must be True or False, got {jitter!r}")
    p.step, p.opacity_exponent, p.ert, p.jitter = step, step / ref_step, float(ert), bool(jitter)
    s = shading_values(shading)
    p.shading = s is not None
    if s is not None:
        p.ka, p.kd, p.ks, p.shininess = s.ka, s.kd, s.ks, s.shininess
    else:
        p.ka = p.kd = p.ks = p.shininess = 0.0
    return p


def brick_grid(dims, brick_size: int) -> tuple[int, int, int]:
    """Bricks (or leaves) per axis (x, y, z) over a volume of `dims` voxels, as the core
    counts them: brick i owns cells [i * size, (i + 1) * size), the last one closed."""
    return tuple(max(1, -(-(n - 1) // brick_size)) for n in dims)


def volume_args(volume: Volume) -> _core.VolumeArgs:
    """The volume as the core's functions take it: its voxels, spacing and origin."""
    return _core.VolumeArgs(
        volume.data, [float(v) for v in volume.spacing], [float(v) for v in volume.origin]
    )


def tf_args(tf) -> _core.TFArgs:
    """The transfer function as the core's functions take it: its table and value range."""
    lo, hi = tf.value_range
    return _core.TFArgs(tf.table, float(lo), float(hi))


def default_brick_size(volume: Volume | None = None) -> int:
    """Largest power-of-two brick (16..128) whose voxels, apron included, fit in four times
    one core's L2 cache, and of which at least 4 fit along the volume's longest axis.

    The paper's argument: a brick that stays in the cache while every view
    samples it; the rays of a brick touch its non-empty part, a fraction of
    the whole, so a few times the L2 still holds what they read. The second
    bound keeps enough bricks for the front-to-back lists to bite (the empty
    space inside a brick is skipped leaf by leaf). Four times the L2, not one
    or two: 64 is the fastest brick at 256^3 and 512^3 on CPUs with 2 MiB,
    1 MiB and 512 KiB of L2 alike (docs/benchmarks.md), and one or two L2s
    would give the smaller caches 32.
    The L2 size is read from sysfs; 2 MiB is assumed where it is not available.
    """
    l2 = cache_bytes(level=2) or 2 * 1024 * 1024
    itemsize = volume.data.dtype.itemsize if volume is not None else 4
    longest = max(volume.dims) if volume is not None else 512
    size = 16
    while size < 128 and (2 * size + 2) ** 3 * itemsize <= 4 * l2 and 2 * size <= longest // 4:
        size *= 2
    return size
