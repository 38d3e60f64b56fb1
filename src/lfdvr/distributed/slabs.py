"""A stream read in slabs: under `lfdvr render --distributed`, a source that can read a
box of each step (ADIOS2) gives every rank only its own slab of brick layers, and the
ranks together find what one process finds from the whole first step: its value range
(the transfer function's default) and its visible part (the camera's framing).

A rank's slab is a range of brick layers along z (the slowest axis of the stored
array, so a selection of it is contiguous); the slabs split the layers as evenly as
they can. Empty space is not balanced: a rank whose slab holds nothing visible
renders nothing.
"""

from __future__ import annotations

import numpy as np

from .. import _framing
from .._params import default_brick_size
from .._transfer import percentile_range
from .._volume import Volume
from .boxes import brick_grid
from .guard import _mpi
from .local import GlobalGrid

#: The percentile subsample's size, as `percentile_range` takes it from a whole volume.
MAX_SAMPLES = 1 << 22


def slab_brick(shape, brick_size: int | None) -> int:
    """The brick size whose planes the slabs fall on: `brick_size`, else the default
    brick of a float32 volume of `shape` (nz, ny, nx)."""
    if brick_size is not None:
        return int(brick_size)
    nz, ny, nx = shape
    return default_brick_size(_Shape((nx, ny, nz)))


def slab_cells(shape, rank: int, size: int, brick: int) -> tuple:
    """Rank `rank`'s cells of `size` slabs, ((x0, x1), (y0, y1), (z0, z1)) half-open (the
    last slab closed at n - 1), on planes of `brick`-cell bricks."""
    nz, ny, nx = shape
    layers = brick_grid((nx, ny, nz), brick)[2]
    z0 = min(layers * rank // size * brick, nz - 1)
    z1 = min(layers * (rank + 1) // size * brick, nz - 1)
    return ((0, nx - 1), (0, ny - 1), (z0, z1))


def slab_box(shape, rank: int, size: int, brick: int, ghost: int) -> tuple:
    """The voxels rank `rank` reads, ((x0, x1), (y0, y1), (z0, z1)) half-open: its cells,
    the layer past their upper face and `ghost` layers either way (1 for gradients),
    within the volume; at least 2 layers, as a Volume needs."""
    nz = shape[0]
    (x0, x1), (y0, y1), (z0, z1) = slab_cells(shape, rank, size, brick)
    lo, hi = max(z0 - ghost, 0), min(z1 + 1 + ghost, nz)
    if hi - lo < 2:
        lo, hi = max(min(lo, nz - 2), 0), max(hi, 2)
    return ((x0, x1 + 1), (y0, y1 + 1), (lo, hi))


class Slab:
    """One step of a slab stream on this rank: its `block` (a Volume placed at its first
    voxel), the block's global voxel index `lo` (x, y, z), the `cells` it owns and the
    whole step's `grid`."""

    def __init__(self, block: Volume, lo, cells, grid: GlobalGrid):
        self.block, self.lo, self.cells, self.grid = block, lo, cells, grid


def value_range(slab: Slab, comm) -> tuple[float, float]:
    """`percentile_range` of the whole step from the ranks' slabs: each rank gives the
    voxels of its own layers that the whole volume's fixed-stride subsample holds, and
    rank 0's percentiles go to every rank (a collective)."""
    nz, ny, nx = slab.grid.shape
    z_lo = slab.lo[2]
    (_, _), (_, _), (c0, c1) = slab.cells
    end = nz if c1 == nz - 1 else c1  # the voxel layers this rank owns
    owned = np.asarray(slab.block.data[c0 - z_lo : end - z_lo]).reshape(-1)
    total = nz * ny * nx
    stride = -(-total // MAX_SAMPLES) if total > MAX_SAMPLES else 1
    first = (-c0 * ny * nx) % stride  # the first owned voxel the subsample takes
    parts = comm.gather(owned[first::stride], root=0)
    rng = None
    if comm.Get_rank() == 0:
        rng = percentile_range(np.concatenate(parts), max_samples=max(total, 1))
    return comm.bcast(rng, root=0)


def visible_points(slab: Slab, tf, comm) -> np.ndarray | None:
    """What `_framing.visible_points` finds in the whole step, from the ranks' slabs:
    each slab's per-block value ranges, combined by min and max over the ranks (a
    collective)."""
    MPI = _mpi()
    grid = slab.grid
    dims = grid.dims
    block_edge = _framing.block_size(_Shape(dims))
    blocks = tuple(-(-n // block_edge) for n in dims)
    bmin, bmax = _framing.block_ranges(slab.block.data, block_edge, slab.lo, blocks)
    all_min, all_max = np.empty_like(bmin), np.empty_like(bmax)
    comm.Allreduce(bmin, all_min, op=MPI.MIN)
    comm.Allreduce(bmax, all_max, op=MPI.MAX)
    flags = _framing.opaque_blocks(all_min, all_max, tf)
    m = np.eye(4)
    m[:3, :3] = grid.direction * grid.spacing
    m[:3, 3] = grid.origin
    return _framing.corner_points(flags, block_edge, dims, m)


def outline(slab: Slab) -> Volume:
    """A Volume of 2 voxels a side spanning the whole step's box: the geometry a camera
    is framed in (its corners, orientation and up), without the voxels."""
    grid, oriented = slab.grid, slab.block.oriented
    spacing = grid.spacing * (np.array(grid.dims, np.float64) - 1.0)
    return Volume(
        np.zeros((2, 2, 2), np.float32), spacing, grid.origin, grid.direction, oriented=oriented
    )


class _Shape:
    """The dims of a volume for the helpers that need no voxels (brick and block sizes)."""

    def __init__(self, dims):
        self.dims = tuple(int(n) for n in dims)
        self.data = np.zeros(0, np.float32)


class SlabStream:
    """The steps of a source that reads boxes, each rank's slab of each (Slab objects).

    `open_source(box)` opens the source with `box`, a callable from a step's shape
    (nz, ny, nx) to the voxels to read; the source's `grid` gives the whole step's
    geometry. `brick_size` (None: the default) sets the slabs' planes, `ghost` the layers
    of gradients (1 with shading)."""

    def __init__(self, open_source, comm, brick_size: int | None, ghost: int):
        self.comm, self.brick_size, self.ghost = comm, brick_size, int(ghost)
        self.rank, self.size = comm.Get_rank(), comm.Get_size()
        self.source = open_source(self._box)

    def _box(self, shape):
        brick = slab_brick(shape, self.brick_size)
        return slab_box(shape, self.rank, self.size, brick, self.ghost)

    def __iter__(self):
        for block in self.source:
            g = self.source.grid
            shape = tuple(g["shape"])
            grid = GlobalGrid.make(
                shape, g["spacing"], g["origin"], block.direction, block.data.dtype
            )
            brick = slab_brick(shape, self.brick_size)
            lo = tuple(axis[0] for axis in slab_box(shape, self.rank, self.size, brick, self.ghost))
            yield Slab(block, lo, slab_cells(shape, self.rank, self.size, brick), grid)
