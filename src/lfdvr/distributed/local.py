"""One rank's share of a sort-last render: its box of bricks, from its block of voxels.

The rank plans and renders against the *global* grid (the same sample
positions and brick ownership as a single process), with every brick outside
its box marked empty; its block of voxels (with its global offset) feeds the
brick pool. The result is, per view, the composite of the rank's own
sub-buffers: a premultiplied RGBA partial image.
"""

from __future__ import annotations

import dataclasses
import math
import types

import numpy as np

from .. import _core
from .._camera import LightFieldCamera
from .._params import BRICK_LEAF, camera_params, default_brick_size, march_params, tf_args
from .._transfer import TransferFunction
from .._volume import Volume, _orthonormal, _sample_array
from .boxes import BrickBox, brick_grid


@dataclasses.dataclass(frozen=True)
class GlobalGrid:
    """The geometry of the whole volume, which every rank knows while its voxels are spread
    over the ranks: `shape` (nz, ny, nx), `spacing` and `origin` (x, y, z), `direction`, and
    the sample `dtype`."""

    shape: tuple[int, int, int]
    spacing: np.ndarray
    origin: np.ndarray
    direction: np.ndarray
    dtype: np.dtype

    @classmethod
    def make(
        cls,
        shape,
        spacing=(1.0, 1.0, 1.0),
        origin=(0.0, 0.0, 0.0),
        direction=None,
        dtype=np.float32,
    ) -> GlobalGrid:
        shape = tuple(int(n) for n in shape)
        if len(shape) != 3 or min(shape) < 2:
            raise ValueError(
                f"shape must be (nz, ny, nx) with at least 2 voxels per axis, got {shape}"
            )
        spacing = np.asarray(spacing, np.float64)
        origin = np.asarray(origin, np.float64)
        if spacing.shape != (3,) or not np.all(np.isfinite(spacing)) or np.any(spacing <= 0):
            raise ValueError(f"spacing must be 3 positive finite numbers, got {spacing.tolist()}")
        if origin.shape != (3,) or not np.all(np.isfinite(origin)):
            raise ValueError(f"origin must be 3 finite numbers, got {origin.tolist()}")
        d = np.eye(3) if direction is None else _orthonormal(direction)
        dt = _sample_array(np.zeros(1, dtype)).dtype
        return cls(shape, spacing, origin, d, dt)

    @classmethod
    def of(cls, volume: Volume) -> GlobalGrid:
        return cls.make(
            volume.shape, volume.spacing, volume.origin, volume.direction, volume.data.dtype
        )

    @property
    def dims(self) -> tuple[int, int, int]:
        nz, ny, nx = self.shape
        return nx, ny, nz

    @property
    def extent(self) -> np.ndarray:
        return (np.array(self.dims, np.float64) - 1.0) * self.spacing

    def core_args(self) -> tuple:
        return list(self.dims), [float(v) for v in self.spacing], [float(v) for v in self.origin]

    def block_args(self, block: np.ndarray) -> _core.VolumeArgs:
        """A rank's block of voxels as the core takes it, with the whole volume's spacing
        and origin."""
        return _core.VolumeArgs(block, *self.core_args()[1:])


@dataclasses.dataclass(frozen=True)
class Settings:
    """A distributed render's parameters, the same on every rank."""

    grid: GlobalGrid
    tf: TransferFunction
    camera: _core.CameraParams
    march: _core.MarchParams
    brick_size: int
    leaf_size: int
    views: tuple[int, int]
    view_size: tuple[int, int]

    @property
    def ghost(self) -> int:
        """Voxel layers a block needs past its box's cells either way: 1 with shading."""
        return 1 if self.march.shading else 0


def make_settings(
    grid: GlobalGrid,
    camera: LightFieldCamera,
    tf: TransferFunction,
    *,
    step=None,
    ref_step=None,
    ert: float = 1.0,
    shading=None,
    brick_size: int | None = None,
    leaf_skip: bool = True,
    jitter: bool = False,
) -> Settings:
    """Validated settings, as `lfdvr.render` validates its arguments."""
    if not isinstance(camera, LightFieldCamera):
        raise TypeError(f"camera must be an lfdvr.LightFieldCamera, got {type(camera).__name__}")
    if not isinstance(tf, TransferFunction):
        raise TypeError(f"tf must be an lfdvr.TransferFunction, got {type(tf).__name__}")
    march = march_params(grid, step, ref_step, ert, shading, jitter)
    if brick_size is None:
        shim = types.SimpleNamespace(data=np.zeros(0, grid.dtype), dims=grid.dims)
        brick_size = default_brick_size(shim)
    if (
        isinstance(brick_size, bool)
        or not isinstance(brick_size, (int, np.integer))
        or brick_size < 1
    ):
        raise ValueError(f"brick_size must be a positive integer, got {brick_size!r}")
    leaf = BRICK_LEAF if leaf_skip else 0
    return Settings(
        grid,
        tf,
        camera_params(camera, grid),
        march,
        int(brick_size),
        leaf,
        tuple(camera.views),
        tuple(camera.view_size),
    )


@dataclasses.dataclass
class Partial:
    """One rank's partial light field: `images` (nv, nu, H, W, 4) premultiplied RGBA,
    `bounds` (views, 4) the pixel box (x0, y0, x1, y1) each view's sub-buffers cover, and the
    core's stats."""

    images: np.ndarray
    bounds: np.ndarray
    stats: dict


def render_local(settings: Settings, block: np.ndarray, block_lo, box: BrickBox) -> Partial:
    """Renders the bricks of `box` from `block`, the voxels at global index `block_lo` (x, y, z)
    onward. The block must hold `box.voxels(brick_size, dims, settings.ghost)`; more is fine."""
    block = np.ascontiguousarray(_sample_array(np.asarray(block)))
    if block.ndim != 3:
        raise ValueError(f"block must be a 3D array (nz, ny, nx), got shape {block.shape}")
    if block.dtype != settings.grid.dtype:
        raise TypeError(
            f"block dtype {block.dtype} differs from the volume's {settings.grid.dtype}"
        )
    lo = [int(v) for v in block_lo]
    images, stats, bounds = _core.render_rank(
        settings.grid.block_args(block),
        lo,
        list(settings.grid.dims),
        tf_args(settings.tf),
        settings.camera,
        settings.march,
        settings.brick_size,
        settings.leaf_size,
        list(box.lo),
        list(box.hi),
    )
    return Partial(images, bounds, stats)


def block_of(volume: np.ndarray, box: BrickBox, settings: Settings) -> tuple[np.ndarray, tuple]:
    """The block a rank needs for `box`, cut from the whole volume's array, and its offset."""
    rng = box.voxels(settings.brick_size, settings.grid.dims, settings.ghost)
    if box.empty:
        rng = tuple((0, 2) for _ in range(3))  # any valid block: nothing is read
    (x0, x1), (y0, y1), (z0, z1) = rng
    return volume[z0:z1, y0:y1, x0:x1], (x0, y0, z0)


def view_eyes(settings: Settings) -> np.ndarray:
    """Every view's camera in index space (views x 3, float32), as the kernels compute it."""
    return _core.view_eyes(*settings.grid.core_args(), settings.camera)


def nonempty_bricks(volume: np.ndarray, settings: Settings) -> np.ndarray:
    """(nbz, nby, nbx) bool: the bricks of the whole volume that are not TF-empty."""
    nb = brick_grid(settings.grid.dims, settings.brick_size)
    flags = _core.rank_brick_empty(
        settings.grid.block_args(np.ascontiguousarray(volume)),
        [0, 0, 0],
        list(settings.grid.dims),
        tf_args(settings.tf),
        settings.brick_size,
        [0, 0, 0],
        list(nb),
    )
    return ~flags.astype(bool).reshape(nb[2], nb[1], nb[0])


def brick_work(volume: np.ndarray, settings: Settings, z_layers=None) -> np.ndarray:
    """(nbz, nby, nbx) float: an estimate of each brick's share of the render, the number of
    its voxels the transfer function does not make transparent (plus 1 where there is any),
    for the brick layers `z_layers` = (z0, z1) (default all; 0 elsewhere). Only the balance
    of the split depends on it, never the picture."""
    nb = brick_grid(settings.grid.dims, settings.brick_size)
    B = settings.brick_size
    z0, z1 = (0, nb[2]) if z_layers is None else z_layers
    out = np.zeros((nb[2], nb[1], nb[0]), np.float64)
    if z1 <= z0:
        return out
    table = settings.tf.table
    lo, hi = settings.tf.value_range
    nz, ny, nx = volume.shape
    for bz in range(z0, z1):  # one layer of bricks at a time: bounded temporaries
        zs = slice(bz * B, (bz + 1) * B if bz < nb[2] - 1 else nz)
        v = np.asarray(volume[zs], np.float32)
        u = np.clip((v - lo) / (hi - lo), 0.0, 1.0) * (len(table) - 1)
        opaque = (
            np.interp(np.nan_to_num(u, nan=0.0).ravel(), np.arange(len(table)), table[:, 3]) > 0
        )
        opaque = opaque.reshape(v.shape)
        py, px = -ny % B, -nx % B
        padded = np.pad(opaque, ((0, 0), (0, py), (0, px)))
        per = padded.reshape(padded.shape[0], (ny + py) // B, B, (nx + px) // B, B).sum(
            axis=(0, 2, 4)
        )
        out[bz] = _fold_last(_fold_last(per, nb[1], 0), nb[0], 1)
    return out + (out > 0)


def _fold_last(a: np.ndarray, n: int, axis: int) -> np.ndarray:
    """`a` with the entries past index n - 1 along `axis` added into the last (the last
    brick owns the domain's closing voxel layer)."""
    if a.shape[axis] <= n:
        return a
    a = np.moveaxis(a, axis, 0)
    head = a[:n].copy()
    head[n - 1] += a[n:].sum(axis=0)
    return np.moveaxis(head, 0, axis)


def pixels(settings: Settings) -> int:
    nu, nv = settings.views
    return math.prod((nu, nv, *settings.view_size))
