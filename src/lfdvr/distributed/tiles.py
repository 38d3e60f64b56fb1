"""Direct-send compositing of screen tiles with `Alltoallv` (docs/distributed.md).

The screen of every view is cut into square tiles; tile `t` (numbered view by
view, row by row) belongs to rank `t mod P`. Each rank sends each of its
non-transparent partial tiles to the tile's owner (a transparent tile adds
nothing and is never sent; only tiles inside the rank's projected bounds are
looked at), the owners composite the pieces they receive front to back in the
view's rank order, and the composited tiles are gathered on the root.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np


@dataclasses.dataclass
class TileGrid:
    views: int
    height: int
    width: int
    tile: int

    @property
    def ty(self) -> int:
        return -(-self.height // self.tile)

    @property
    def tx(self) -> int:
        return -(-self.width // self.tile)

    @property
    def per_view(self) -> int:
        return self.ty * self.tx

    @property
    def count(self) -> int:
        return self.views * self.per_view

    @property
    def floats(self) -> int:
        return self.tile * self.tile * 4

    def tiled(self, images: np.ndarray) -> np.ndarray:
        """(views, ty, T, tx, T, 4) view of the images, zero-padded to whole tiles."""
        T = self.tile
        img = images.reshape(self.views, self.height, self.width, 4)
        if self.height % T or self.width % T:
            padded = np.zeros((self.views, self.ty * T, self.tx * T, 4), np.float32)
            padded[:, : self.height, : self.width] = img
            img = padded
        return img.reshape(self.views, self.ty, T, self.tx, T, 4)

    def in_bounds(self, bounds: np.ndarray) -> np.ndarray:
        """(views, ty, tx) bool: the tiles that meet each view's pixel bounds (x0, y0, x1, y1)."""
        T = self.tile
        ys = np.arange(self.ty) * T
        xs = np.arange(self.tx) * T
        b = np.asarray(bounds).reshape(self.views, 4)
        rows = (ys[None, :] < b[:, 3:4]) & (ys[None, :] + T > b[:, 1:2])
        cols = (xs[None, :] < b[:, 2:3]) & (xs[None, :] + T > b[:, 0:1])
        return rows[:, :, None] & cols[:, None, :]

    def split(self, ids: np.ndarray):
        v, rem = np.divmod(ids, self.per_view)
        r, c = np.divmod(rem, self.tx)
        return v, r, c


def _alltoallv(comm, send, send_counts, recv_counts, mpi_type, per_item: int):
    """Alltoallv of items of `per_item` elements, counts in items."""
    sc = (send_counts * per_item).astype(np.int64)
    rc = (recv_counts * per_item).astype(np.int64)
    sd = np.concatenate([[0], np.cumsum(sc)[:-1]])
    rd = np.concatenate([[0], np.cumsum(rc)[:-1]])
    recv = np.empty((int(rc.sum()),), send.dtype)
    comm.Alltoallv([send.reshape(-1), (sc, sd), mpi_type], [recv, (rc, rd), mpi_type])
    return recv


def exchange(
    comm, images: np.ndarray, bounds: np.ndarray, orders: list[list[int]], tile: int, root: int = 0
):
    """Composites every rank's partial light field `images` (nv, nu, H, W, 4) across the ranks
    of `comm`, per view in `orders[view]` (front to back). Returns (light field on `root`, else
    None; this rank's stats: t_exchange, t_composite, t_gather, bytes_sent, tiles_sent,
    tiles_skipped)."""
    from mpi4py import MPI

    size, rank = comm.Get_size(), comm.Get_rank()
    nv, nu, H, W, _ = images.shape
    grid = TileGrid(nv * nu, H, W, tile)
    t0 = time.perf_counter()
    tiles = grid.tiled(images)
    visible = grid.in_bounds(bounds)
    visible[visible] = tiles[..., 3].max(axis=(2, 4))[visible] > 0  # transparent tiles are not sent
    ids = np.flatnonzero(visible)
    owners = ids % size
    by_owner = np.argsort(owners, kind="stable")
    ids, owners = ids[by_owner], owners[by_owner]
    send_counts = np.bincount(owners, minlength=size).astype(np.int64)
    v, r, c = grid.split(ids)
    send = np.ascontiguousarray(tiles.transpose(0, 1, 3, 2, 4, 5)[v, r, c], np.float32)
    recv_counts = np.empty(size, np.int64)
    comm.Alltoall(send_counts, recv_counts)
    recv_ids = _alltoallv(comm, ids.astype(np.int64), send_counts, recv_counts, MPI.INT64_T, 1)
    recv = _alltoallv(comm, send, send_counts, recv_counts, MPI.FLOAT, grid.floats)
    recv = recv.reshape(-1, tile, tile, 4)
    t1 = time.perf_counter()

    # Front to back per owned tile: sort the pieces by (tile, the source's place in the view's
    # order).
    source = np.repeat(np.arange(size), recv_counts)
    place = np.full((grid.views, size), size, np.int64)
    for view, order in enumerate(orders):
        place[view, order] = np.arange(len(order))
    pos = place[recv_ids // grid.per_view, source]
    key = np.lexsort((pos, recv_ids))
    recv_ids, recv = recv_ids[key], recv[key]
    owned, first, inverse = np.unique(recv_ids, return_index=True, return_inverse=True)
    nth = np.arange(len(recv_ids)) - first[inverse]
    acc = np.zeros((len(owned), tile, tile, 4), np.float32)
    for j in range(int(nth.max()) + 1 if len(nth) else 0):
        sel = nth == j
        u = inverse[sel]
        a = acc[u]
        a += (1.0 - a[..., 3:4]) * recv[sel]
        acc[u] = a
    t2 = time.perf_counter()

    # The composited tiles to the root.
    counts = np.array(comm.gather(len(owned), root=root) or [], np.int64)
    out = None
    if rank == root:
        all_ids = np.empty(int(counts.sum()), np.int64)
        all_tiles = np.empty((int(counts.sum()), tile, tile, 4), np.float32)
        comm.Gatherv(owned.astype(np.int64), [all_ids, counts, MPI.INT64_T], root=root)
        comm.Gatherv(acc, [all_tiles, counts * grid.floats, MPI.FLOAT], root=root)
        full = np.zeros((grid.views, grid.ty, grid.tx, tile, tile, 4), np.float32)
        gv, gr, gc = grid.split(all_ids)
        full[gv, gr, gc] = all_tiles
        img = full.transpose(0, 1, 3, 2, 4, 5).reshape(
            grid.views, grid.ty * tile, grid.tx * tile, 4
        )
        out = np.ascontiguousarray(img[:, :H, :W].reshape(nv, nu, H, W, 4))
    else:
        comm.Gatherv(owned.astype(np.int64), None, root=root)
        comm.Gatherv(acc, None, root=root)
    t3 = time.perf_counter()
    to_others = int(send_counts.sum() - send_counts[rank])
    stats = {
        "t_exchange": t1 - t0,
        "t_composite": t2 - t1,
        "t_gather": t3 - t2,
        "bytes_sent": to_others * (grid.floats * 4 + 8),
        "bytes_gathered": 0 if rank == root else int(len(owned)) * (grid.floats * 4 + 8),
        "tiles_sent": int(len(ids)),
        "tiles_skipped": int(grid.count - len(ids)),
    }
    return out, stats
