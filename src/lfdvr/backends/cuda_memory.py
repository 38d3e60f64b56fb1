"""Host logic of the CUDA backend that needs no GPU: numpy views of the
kernels' launch records (kernels/cuda_launch.h), launch waves, the texture
atlas, and device-memory sizing.

The compiled core writes every record (`_core.launch_params`,
`PreparedBricks.launch_arrays`, `_core.pack_pool`, `_core.octree`) with the
same code the CPU backend renders from; the dtypes here are built from the
compiler's own layout table (`_core.record_layouts()`), so no layout is
written twice. Everything is numpy only, so tests run it on any machine;
lfdvr/backends/cuda.py uploads what these functions return.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .._records import RECORDS, records

# ------------------------------------------------------------ record layouts
LAUNCH_PARAMS, BRICK_LAUNCH, ENTRY_LAUNCH = (
    RECORDS["LaunchParams"],
    RECORDS["BrickLaunch"],
    RECORDS["EntryLaunch"],
)
SUB_BUFFER, OCTREE_PARAMS = RECORDS["SubBuffer"], RECORDS["OctreeParams"]


def octree_record(octree: dict, empty_ptr: int = 0) -> np.ndarray:
    """OctreeParams from `_core.octree(...)`, its flags at device address `empty_ptr`."""
    r = records(octree["record"], OCTREE_PARAMS)[0].copy()  # a copy: the flags' address goes in
    r["empty"] = empty_ptr
    return r


# -------------------------------------------------------- plan -> launches
@dataclasses.dataclass
class Launch:
    """Device arrays of one bricked render (before upload)."""

    bricks: np.ndarray  # BRICK_LAUNCH, by render position
    entries: np.ndarray  # ENTRY_LAUNCH, grouped by render position (entry order kept)
    entry_index: np.ndarray  # plan entry row of each launch entry
    pixel_start: np.ndarray  # int64, len(entries) + 1: prefix of rectangle areas
    brick_entry_offset: np.ndarray  # int64, bricks + 1: entries of render position k
    buffers: np.ndarray  # SUB_BUFFER, plan order, offsets in floats
    view_buffer_offset: np.ndarray  # int64, views + 1
    pool_voxels: int  # voxels of the software brick pool
    sub_buffer_floats: int

    @property
    def pixels(self) -> int:
        return int(self.pixel_start[-1])


def launch_arrays(prepared, apron: int) -> Launch:
    """The prepared plan as the brick-major kernel reads it (`PreparedBricks.launch_arrays`):
    the CPU's brick pass grouping (a brick's entries in plan order, bricks in render
    order) and its pool layout."""
    d = prepared.launch_arrays(int(apron))
    return Launch(
        records(d["bricks"], BRICK_LAUNCH),
        records(d["entries"], ENTRY_LAUNCH),
        d["entry_index"],
        d["pixel_start"],
        d["brick_entry_offset"],
        records(d["buffers"], SUB_BUFFER),
        d["view_buffer_offset"],
        int(d["pool_voxels"]),
        int(d["sub_buffer_floats"]),
    )


def make_waves(launch: Launch, mode: str = "overlap") -> list[tuple[int, int, int]]:
    """Launches of the brick-major kernel as (entry begin, entry end, pixels).

    "brick": one launch per brick, in render order. "overlap": consecutive
    bricks share a launch while none of their rectangles in a common
    sub-buffer overlap (checked against the union box of the launch's
    rectangles per sub-buffer, which is conservative), so no pixel is written
    by two threads of one launch and every pixel still sees its bricks in
    render order.
    """
    if mode not in ("brick", "overlap"):
        raise ValueError(f"wave mode must be 'brick' or 'overlap', got {mode!r}")
    off, ps, en = launch.brick_entry_offset, launch.pixel_start, launch.entries
    waves: list[list[int]] = []
    nbuf = len(launch.buffers)
    box = np.zeros((nbuf, 4), np.int64)
    used = np.zeros(nbuf, bool)
    touched: list[np.ndarray] = []
    for k in range(len(off) - 1):
        e0, e1 = int(off[k]), int(off[k + 1])
        if e0 == e1 or ps[e1] == ps[e0]:
            continue  # nothing to render: no launch
        sl = en[e0:e1]
        sl = sl[(sl["x1"] > sl["x0"]) & (sl["y1"] > sl["y0"])]
        b = sl["buffer"].astype(np.int64)
        conflict = True
        if mode == "overlap" and waves:
            u = used[b]
            bb = box[b[u]]
            s = sl[u]
            hit = (
                (s["x0"] < bb[:, 2])
                & (bb[:, 0] < s["x1"])
                & (s["y0"] < bb[:, 3])
                & (bb[:, 1] < s["y1"])
            )
            conflict = bool(hit.any())
        if conflict:
            for t in touched:
                used[t] = False
            touched = []
            waves.append([e0, e1])
            box[b] = np.stack([sl["x0"], sl["y0"], sl["x1"], sl["y1"]], axis=1)
        else:
            waves[-1][1] = e1
            u = used[b]
            nb_ = np.stack([sl["x0"], sl["y0"], sl["x1"], sl["y1"]], axis=1).astype(np.int64)
            old = box[b]
            merged = np.concatenate(
                [np.minimum(old[:, :2], nb_[:, :2]), np.maximum(old[:, 2:], nb_[:, 2:])], 1
            )
            box[b] = np.where(u[:, None], merged, nb_)
        used[b] = True
        touched.append(b)
    return [(e0, e1, int(ps[e1] - ps[e0])) for e0, e1 in waves]


def wave_conflicts(launch: Launch, waves) -> int:
    """Pixels written by two bricks of one launch (must be 0): an exact check for tests."""
    bad = 0
    for e0, e1, _ in waves:
        seen: dict[int, set] = {}
        for e in launch.entries[e0:e1]:
            px = seen.setdefault(int(e["buffer"]), set())
            for y in range(e["y0"], e["y1"]):
                for x in range(e["x0"], e["x1"]):
                    if (x, y) in px:
                        bad += 1
                    px.add((x, y))
    return bad


# ------------------------------------------------------------ texture atlas
def atlas_layout(launch: Launch, max_dim: int = 2048) -> tuple[int, int, int]:
    """Place each brick block in a slot of a 3D atlas (fills ax, ay, az); returns its
    shape (depth, height, width). Slots are one voxel larger than the largest block
    per axis: the guard voxel, a copy of the block's edge, keeps the texture's
    weight-0 neighbour at q = n - 1 a copy rather than the next brick."""
    n = len(launch.bricks)
    if n == 0:
        return (2, 2, 2)
    slot = [int(launch.bricks[s].max()) + 1 for s in ("sx", "sy", "sz")]
    per = [max(1, max_dim // s) for s in slot]
    cx = min(per[0], n)
    cy = min(per[1], -(-n // cx))
    cz = -(-n // (cx * cy))
    if cz > per[2]:
        raise MemoryError(
            f"{n} bricks of {slot} voxels do not fit a {max_dim}^3 texture atlas; "
            "use a larger brick size or sampling='software'"
        )
    k = np.arange(n)
    launch.bricks["ax"] = (k % cx) * slot[0]
    launch.bricks["ay"] = ((k // cx) % cy) * slot[1]
    launch.bricks["az"] = (k // (cx * cy)) * slot[2]
    return (cz * slot[2], cy * slot[1], cx * slot[0])


def pack_atlas(data: np.ndarray, launch: Launch, shape, dtype) -> np.ndarray:
    atlas = np.zeros(shape, dtype)
    for b in launch.bricks:
        x0, y0, z0, sx, sy, sz, ax, ay, az = (
            int(b[n]) for n in ("x0", "y0", "z0", "sx", "sy", "sz", "ax", "ay", "az")
        )
        block = data[z0 : z0 + sz, y0 : y0 + sy, x0 : x0 + sx].astype(dtype)
        atlas[az : az + sz + 1, ay : ay + sy + 1, ax : ax + sx + 1] = np.pad(
            block, ((0, 1), (0, 1), (0, 1)), mode="edge"
        )
    return atlas


def texture_dtype(dtype) -> np.dtype:
    """What a 3D texture holds for a volume dtype: u8 / u16 as is (read as normalised
    floats, scaled back in the kernel); float16, int8 and int16 widened to float32
    (exact; a signed normalised read cannot give back -128 or -32768)."""
    d = np.dtype(dtype)
    return d if d.kind == "u" else np.dtype(np.float32)


# -------------------------------------------------------------- memory sizing
HEADROOM = 64 * 1024 * 1024  # context, modules, launch records, allocator slack


def memory_needs(
    method: str,
    dims_xyz,
    dtype,
    views: int,
    width: int,
    height: int,
    sampling: str = "software",
    launch: Launch | None = None,
    atlas_shape=None,
    octree_nodes: int = 0,
    tf_entries: int = 256,
    leaf_flags: int = 0,
) -> dict[str, int]:
    """Bytes of every device allocation of one render, by name."""
    itemsize = (texture_dtype(dtype) if sampling == "hardware" else np.dtype(dtype)).itemsize
    nx, ny, nz = (int(d) for d in dims_xyz)
    needs = {"images": views * width * height * 16, "transfer function": 16 * tf_entries}
    if method in ("naive", "octree"):
        needs["volume" + (" texture" if sampling == "hardware" else "")] = nx * ny * nz * itemsize
        if method == "octree":
            needs["octree flags"] = int(octree_nodes)
    elif method == "bricked":
        if launch is None:
            raise ValueError("bricked sizing needs the launch arrays")
        if sampling == "hardware":
            d, h, w = atlas_shape
            needs["brick atlas texture"] = d * h * w * itemsize
        else:
            needs["brick pool"] = launch.pool_voxels * itemsize
        needs["sub-buffers"] = launch.sub_buffer_floats * 4
        if leaf_flags:
            needs["leaf flags"] = int(leaf_flags)
        needs["launch records"] = (
            launch.bricks.nbytes
            + launch.entries.nbytes
            + launch.pixel_start.nbytes
            + launch.buffers.nbytes
            + launch.view_buffer_offset.nbytes
        )
    else:
        raise ValueError(f"unknown method {method!r}")
    return needs


def _gib(n: int) -> str:
    return f"{n / 1024**3:.2f} GiB" if n >= 1024**3 / 10 else f"{n / 1024**2:.1f} MiB"


def check_fits(needs: dict[str, int], free: int, method: str = "", headroom: int = HEADROOM):
    """Raise MemoryError naming what does not fit, before anything is allocated."""
    total = sum(needs.values()) + headroom
    if total <= free:
        return
    parts = sorted(needs.items(), key=lambda kv: -kv[1])
    too_big = [k for k, v in parts if v + headroom > free]
    detail = ", ".join(f"{k} {_gib(v)}" for k, v in parts)
    what = (
        f"{' and '.join(too_big)} alone exceed{'s' if len(too_big) == 1 else ''} it"
        if too_big
        else f"together with {_gib(headroom)} headroom they exceed it"
    )
    raise MemoryError(
        f"CUDA {method + ' ' if method else ''}render needs {_gib(total)} of device memory "
        f"but {_gib(free)} is free ({detail}); {what}. Use fewer views or pixels, "
        "a larger brick size, or backend='cpu'."
    )
