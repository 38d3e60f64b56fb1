"""`render`: one time step of a data-parallel, sort-last light-field render on MPI.

Every rank calls it together (a collective). A rank either holds the whole
volume (a file every rank can read; the ranks then split the non-empty bricks
into balanced boxes), or its own block of a simulation's volume with the
block's global offset and the cells it owns (its box). The light field lands
on the root rank as a `LightField`; the other ranks get None.
"""

from __future__ import annotations

import math
import time

import numpy as np

from .._camera import LightFieldCamera
from .._params import tf_args
from .._render import LightField
from .._transfer import TransferFunction
from .._volume import Volume
from .agreement import agree, data_checksum, data_summary, extra_fields, settings_fields
from .boxes import BrickBox, brick_grid, kd_from_boxes, kd_split
from .guard import Guard, _mpi
from .local import GlobalGrid, block_of, brick_work, make_settings, render_local, view_eyes
from .tiles import exchange

#: Screen tile edge (pixels) of the exchange.
TILE = 32


def _world():
    return _mpi().COMM_WORLD


def _work_shared(volume: Volume, settings, comm) -> np.ndarray:
    """Each brick's work (local.brick_work) for a volume every rank holds, zero for the
    TF-empty bricks: each rank weighs a slab of brick layers, and the slabs are summed.
    The split balances it, so that ranks get about as many samples, not as many bricks."""
    MPI = _mpi()
    nb = brick_grid(settings.grid.dims, settings.brick_size)
    size, rank = comm.Get_size(), comm.Get_rank()
    z0, z1 = nb[2] * rank // size, nb[2] * (rank + 1) // size
    mine = brick_work(volume.data, settings, (z0, z1))
    total = np.empty_like(mine)
    comm.Allreduce(mine, total, op=MPI.SUM)
    return total * _nonempty_shared(volume, settings, comm)


def _nonempty_shared(volume: Volume, settings, comm) -> np.ndarray:
    """The non-empty bricks of a volume every rank holds: each rank classifies a slab of
    brick layers, and the flags are combined (1 = empty; outside a slab every flag is 1)."""
    from .local import _core

    MPI = _mpi()
    nb = brick_grid(settings.grid.dims, settings.brick_size)
    size, rank = comm.Get_size(), comm.Get_rank()
    z0, z1 = nb[2] * rank // size, nb[2] * (rank + 1) // size
    flags = _core.rank_brick_empty(
        settings.grid.block_args(volume.data),
        [0, 0, 0],
        list(settings.grid.dims),
        tf_args(settings.tf),
        settings.brick_size,
        [0, 0, z0],
        [nb[0], nb[1], z1],
    )
    combined = np.empty_like(flags)
    comm.Allreduce(flags, combined, op=MPI.MIN)
    return ~combined.astype(bool).reshape(nb[2], nb[1], nb[0])


def _box_of_cells(cells, brick_size: int, dims) -> BrickBox:
    """The brick box of a rank's owned cells ((c0, c1) per axis x, y, z), which must fall on
    brick planes (or end at the volume's last voxel)."""
    nb = brick_grid(dims, brick_size)
    lo, hi = [], []
    for a, (c0, c1) in enumerate(cells):
        n = dims[a] - 1
        if not (0 <= c0 <= c1 <= n):
            raise ValueError(
                f"owned cells {tuple(cells)} lie outside the volume's {n} cells along {'xyz'[a]}"
            )
        if c0 % brick_size or (c1 % brick_size and c1 != n):
            raise ValueError(
                f"owned cells {c0}..{c1} along {'xyz'[a]} do not fall on planes of bricks "
                f"of {brick_size} cells: choose a brick_size that divides the decomposition"
            )
        lo.append(c0 // brick_size)
        hi.append(nb[a] if c1 == n else c1 // brick_size)
    return BrickBox(tuple(lo), tuple(hi))


def _brick_size_for(all_cells, dims, default: int) -> int:
    """The largest brick size up to `default` whose planes hold every rank's owned cells."""
    g = 0
    for cells in all_cells:
        for a, (c0, c1) in enumerate(cells):
            for c in (c0, c1):
                if c != dims[a] - 1:
                    g = math.gcd(g, c)
    if g == 0:
        return default
    return max(d for d in range(1, min(g, default) + 1) if g % d == 0)


def render(
    camera: LightFieldCamera,
    tf: TransferFunction,
    *,
    volume: Volume | None = None,
    block: np.ndarray | None = None,
    block_lo=None,
    cells=None,
    grid: GlobalGrid | None = None,
    comm=None,
    root: int = 0,
    tile: int = TILE,
    timeout: float = 300.0,
    brick_size: int | None = None,
    agree_on: dict | None = None,
    **kw,
) -> LightField | None:
    """Renders one step across the ranks of `comm` (default MPI.COMM_WORLD); a collective.

    Either `volume` (the whole Volume, on every rank: the ranks split its non-empty bricks
    into balanced boxes), or, for a simulation's decomposed data, `block` (this rank's voxels,
    ghost layers included), `block_lo` (the global voxel index (x, y, z) of block[0, 0, 0]),
    `cells` (the cells this rank owns, ((x0, x1), (y0, y1), (z0, z1)) half-open, the last
    closed at n - 1; they must tile the volume over the ranks) and `grid` (the whole volume's
    GlobalGrid). The block holds the owned cells' voxels and the layer past their upper
    faces, plus one ghost layer either way with shading. The other keywords are those of
    `lfdvr.render` (step, ref_step, ert, shading, leaf_skip, jitter; method is bricked).

    Before rendering, the ranks agree (one collective) on the volume's geometry and dtype, a
    crc32 of the voxels (with `volume=`), the transfer function, the rig, these options and
    `agree_on` (a dict of a caller's own values, such as a run's number of steps); any
    difference is a DistributedError on every rank naming the fields and ranks.

    Returns the LightField on `root` (stats: the slowest rank's stage times, per-rank
    stats under "ranks"), None on the other ranks. Any rank's error is raised on every
    rank as a DistributedError; a rank that stalls for `timeout` s aborts the job.
    """
    comm = _world() if comm is None else comm
    guard = Guard(comm, timeout)
    size, rank = comm.Get_size(), comm.Get_rank()
    if not 0 <= root < size:
        raise ValueError(f"root must be a rank of the communicator (0..{size - 1}), got {root}")
    t_start = time.perf_counter()
    with guard.stage("setup"):
        if not isinstance(tile, int) or tile < 1:
            raise ValueError(f"tile must be a positive integer, got {tile!r}")
        if (volume is None) == (block is None):
            raise ValueError("give either volume= (every rank) or block=, block_lo=, cells=, grid=")
        if volume is not None:
            grid = GlobalGrid.of(volume)
        elif grid is None or block_lo is None or cells is None:
            raise ValueError(
                "a block needs block_lo=, cells= and grid= (the whole volume's geometry)"
            )
        settings = make_settings(grid, camera, tf, brick_size=brick_size, **kw)
        if block is not None:
            my_cells = tuple(tuple(int(c) for c in axis) for axis in cells)
            if len(my_cells) != 3 or any(len(axis) != 2 for axis in my_cells):
                raise ValueError(f"cells must be ((x0, x1), (y0, y1), (z0, z1)), got {cells!r}")
        fields = {
            "mode": "every rank holds the volume" if volume is not None else "blocks",
            **settings_fields(settings),
            "data": "each rank's own block" if volume is None else data_checksum(volume.data),
            "brick size": repr(brick_size),
            "tile": repr(tile),
            "root": repr(root),
            **extra_fields(agree_on),
        }
    agree(
        comm,
        fields,
        guard,
        notes=None if volume is None else lambda: {"data": data_summary(volume.data)},
    )
    if volume is not None:
        with guard.stage("split"):
            tree = kd_split(_work_shared(volume, settings, comm), size, settings.brick_size)
            box = tree.boxes[rank]
            block, block_lo = block_of(volume.data, box, settings)
    else:
        all_cells = comm.allgather(my_cells)  # every rank passed setup
        with guard.stage("split"):
            if brick_size is None:
                b = _brick_size_for(all_cells, grid.dims, settings.brick_size)
                settings = make_settings(grid, camera, tf, brick_size=b, **kw)
            boxes = [_box_of_cells(c, settings.brick_size, grid.dims) for c in all_cells]
            tree = kd_from_boxes(
                boxes, brick_grid(grid.dims, settings.brick_size), settings.brick_size
            )
            box = boxes[rank]
    t_split, cpu0 = time.perf_counter(), time.process_time()
    with guard.stage("render"):
        if box.empty:
            nu, nv = settings.views
            W, H = settings.view_size
            partial_images = np.zeros((nv, nu, H, W, 4), np.float32)
            bounds = np.zeros((nu * nv, 4), np.int32)
            core = {"samples": 0, "nonempty_bricks": 0, "t_ess": 0.0, "t_render": 0.0}
        else:
            p = render_local(settings, block, block_lo, box)
            partial_images, bounds, core = p.images, p.bounds, p.stats
        orders = tree.orders(view_eyes(settings))
    t_render, cpu_render = time.perf_counter(), time.process_time() - cpu0
    with guard.stage("exchange"):
        images, xstats = exchange(comm, partial_images, bounds, orders, tile, root)
    mine = {
        "rank": rank,
        "box": (box.lo, box.hi),
        "block_voxels": int((volume.data if volume is not None else block).size),  # held
        "t_split": t_split - t_start,
        "t_render": t_render - t_split,
        "cpu_render": cpu_render,
        "samples": int(core["samples"]),
        "nonempty_bricks": int(core["nonempty_bricks"]),
        "t_core_ess": core["t_ess"],
        "t_core_render": core["t_render"],
        **xstats,
    }
    ranks = comm.gather(mine, root=root)
    if rank != root:
        return None
    stats = {
        key: max(r[key] for r in ranks)
        for key in ("t_split", "t_render", "t_exchange", "t_composite", "t_gather")
    }
    stats.update(
        samples=sum(r["samples"] for r in ranks),
        nonempty_bricks=sum(r["nonempty_bricks"] for r in ranks),
        bytes_sent=sum(r["bytes_sent"] for r in ranks),
        tiles_sent=sum(r["tiles_sent"] for r in ranks),
        tiles_skipped=sum(r["tiles_skipped"] for r in ranks),
        t_total=time.perf_counter() - t_start,
        method="bricked",
        backend="cpu",
        distributed={"ranks": size, "tile": tile, "voxels": math.prod(grid.shape)},
        brick_size=settings.brick_size,
        leaf_skip=settings.leaf_size > 0,
        leaf_size=settings.leaf_size,
        ranks=ranks,
    )
    return LightField(images, stats)
