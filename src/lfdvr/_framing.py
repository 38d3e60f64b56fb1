"""What the default camera frames: the volume's visible content (the blocks of voxels the
transfer function does not make transparent), and the distance or field of view at which
it fills a given share of the view.

The share is measured at the focal plane, seen from the rig's centre: every view of a
light-field rig shares that window, so content on the focal plane sits at the same place
in every view (content in front of it or behind it shifts between views: the parallax).
"""

from __future__ import annotations

import math

import numpy as np

#: The share of the view's binding side (the one the content fills first) that the
#: framed content fills by default.
DEFAULT_FILL = 0.9
MAX_BLOCKS = 64  # blocks per axis of the visibility test, at most (the hull's detail)


def block_size(volume) -> int:
    """Voxels per block side: as small as keeps the blocks per axis at MAX_BLOCKS."""
    return max(1, -(-max(volume.dims) // MAX_BLOCKS))


def block_ranges(data, block: int, lo=(0, 0, 0), blocks=None):
    """(bmin, bmax) per block of `block`^3 voxels, shape (bz, by, bx): the finite values'
    min and max. `data` are the voxels at global index `lo` (x, y, z) of a larger volume
    whose block grid has `blocks` (bx, by, bz) blocks (default: `data`'s own, lo = 0);
    blocks `data` does not reach hold (+inf, -inf), so ranges from parts of one volume
    combine by min and max into the whole volume's. One slab of blocks at a time."""
    nz, ny, nx = data.shape
    x0, y0, z0 = (int(v) for v in lo)
    if blocks is None:
        blocks = (-(-nx // block), -(-ny // block), -(-nz // block))
    bx, by, bz = (int(v) for v in blocks)
    bmin = np.full((bz, by, bx), np.inf, np.float32)
    bmax = np.full((bz, by, bx), -np.inf, np.float32)
    # Edge padding aligns the part with the global blocks without changing a min or max.
    fx, fy = x0 % block, y0 % block
    cx, cy = -(-(fx + nx) // block), -(-(fy + ny) // block)
    pad = ((0, 0), (fy, cy * block - fy - ny), (fx, cx * block - fx - nx))
    kx, ky = x0 // block, y0 // block
    for kz in range(z0 // block, -(-(z0 + nz) // block)):
        a, b = max(kz * block - z0, 0), min((kz + 1) * block - z0, nz)
        slab = np.asarray(data[a:b], np.float32)
        if data.dtype.kind == "f":
            finite = np.isfinite(slab)
            mins, maxs = np.where(finite, slab, np.inf), np.where(finite, slab, -np.inf)
        else:
            mins = maxs = slab
        rows = (-1, cy, block, cx, block)
        bmin[kz, ky : ky + cy, kx : kx + cx] = (
            np.pad(mins, pad, mode="edge").reshape(rows).min(axis=(0, 2, 4))
        )
        bmax[kz, ky : ky + cy, kx : kx + cx] = (
            np.pad(maxs, pad, mode="edge").reshape(rows).max(axis=(0, 2, 4))
        )
    return bmin, bmax


def opaque_blocks(bmin, bmax, tf):
    """Flags of the blocks whose value range [bmin, bmax] the transfer function gives some
    opacity: conservative (a block counts if any value between its min and max could be
    opaque); a block without a finite voxel (min > max) counts as transparent."""
    table = np.asarray(tf.table, np.float64)
    opaque = table[:, 3] > 0
    if not opaque.any():
        return np.zeros(bmin.shape, bool)
    n = len(table)
    lo_v, hi_v = (float(v) for v in tf.value_range)
    scale = (n - 1) / (hi_v - lo_v)
    # A range [a, b] of table positions is visible where an opaque entry lies in it.
    opaque_upto = np.concatenate([[0], np.cumsum(opaque)])
    ok = bmin <= bmax
    i0 = np.floor(np.clip((np.where(ok, bmin, lo_v) - lo_v) * scale, 0, n - 1)).astype(int)
    i1 = np.ceil(np.clip((np.where(ok, bmax, lo_v) - lo_v) * scale, 0, n - 1)).astype(int)
    return ok & (opaque_upto[i1 + 1] - opaque_upto[i0] > 0)


def visible_blocks(volume, tf, block: int):
    """Flags (bz, by, bx) of the blocks of `block`^3 voxels the transfer function gives
    some opacity (opaque_blocks of block_ranges); non-finite voxels are ignored."""
    return opaque_blocks(*block_ranges(volume.data, block), tf)


def visible_points(volume, tf) -> np.ndarray | None:
    """World positions of the corners of the visible blocks (their hull holds everything
    the transfer function shows), or None where it shows nothing."""
    block = block_size(volume)
    flags = visible_blocks(volume, tf, block)
    return corner_points(flags, block, volume.dims, volume.index_to_world)


def corner_points(flags, block: int, dims, index_to_world) -> np.ndarray | None:
    """World positions of the corners of the flagged blocks of `block`^3 voxels of a
    volume of `dims` voxels (x, y, z) placed by `index_to_world` (4 x 4), or None where
    none is flagged."""
    if not flags.any():
        return None
    # A lattice corner is used where any of the (up to) 8 blocks around it is visible.
    f = np.pad(flags, 1)
    corner = np.zeros(tuple(s + 1 for s in flags.shape), bool)
    for dz in (0, 1):
        for dy in (0, 1):
            for dx in (0, 1):
                corner |= f[
                    dz : dz + corner.shape[0], dy : dy + corner.shape[1], dx : dx + corner.shape[2]
                ]
    k, j, i = np.nonzero(corner)
    last = np.array(dims, np.float64) - 1.0
    q = np.minimum(np.stack([i, j, k], axis=1) * float(block), last)
    m = index_to_world
    return q @ m[:3, :3].T + m[:3, 3]


def box_corners(volume, lo=None, hi=None) -> np.ndarray:
    """World positions (8, 3) of the corners of index box [lo, hi] (default: the domain)."""
    dims = np.array(volume.dims, np.float64) - 1.0
    lo = np.zeros(3) if lo is None else np.asarray(lo, np.float64)
    hi = dims if hi is None else np.asarray(hi, np.float64)
    q = np.array(
        [[x, y, z] for z in (lo[2], hi[2]) for y in (lo[1], hi[1]) for x in (lo[0], hi[0])]
    )
    m = volume.index_to_world
    return q @ m[:3, :3].T + m[:3, 3]


def _frame(points, target, direction, up):
    """The points relative to `target` in the rig's frame: (across, upward, towards the
    camera) components, for a rig looking along -`direction`."""
    forward = -direction
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    true_up = np.cross(right, forward)
    rel = np.asarray(points, np.float64) - target
    return rel @ right, rel @ true_up, rel @ forward


EDGE = 0.98  # no point of the content nearer the window's edge than this (half-window units)


def _share(points, target, direction, up, distance, tan_x, tan_y, fill):
    """How far the content, seen from `distance`, is from the framing's bounds: 1 where
    its span along the binding axis is `fill` of the window (or a point reaches EDGE of
    the half-window), below 1 when it is smaller; inf where the camera is inside it."""
    x, y, z = _frame(points, target, direction, up)
    depth = distance + z
    if not (depth > 0).all():
        return math.inf
    u, v = x / depth / tan_x, y / depth / tan_y  # half-window units
    span = max(float(np.ptp(u)), float(np.ptp(v))) / (2.0 * fill)
    edge = max(float(np.abs(u).max()), float(np.abs(v).max())) / EDGE
    return max(span, edge)


def fill_distance(points, target, direction, up, fov_y, aspect, fill=DEFAULT_FILL) -> float:
    """The distance from `target` (along `direction`) at which `points`, seen from there,
    span `fill` of the view's binding side with field of view `fov_y` (degrees) and aspect
    W / H (and stay inside EDGE of the window): the nearest distance that frames them."""
    tan_y = math.tan(math.radians(fov_y) / 2.0)
    tan_x = tan_y * aspect
    reach = float(np.linalg.norm(np.asarray(points, np.float64) - target, axis=1).max())
    lo, hi = reach, 2.0 * reach + 1e-12
    while _share(points, target, direction, up, hi, tan_x, tan_y, fill) > 1.0:
        lo, hi = hi, 2.0 * hi
        if not hi < 1e15 * (reach + 1e-12):
            raise ValueError(f"no distance frames the content with fov_y={fov_y}")
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (
            (lo, mid)
            if _share(points, target, direction, up, mid, tan_x, tan_y, fill) <= 1.0
            else (mid, hi)
        )
    return hi


def fill_fov(points, target, direction, up, distance, aspect, fill=DEFAULT_FILL) -> float:
    """The field of view (degrees) at which `points`, seen from `distance` along
    `direction` from `target`, span `fill` of the view's binding side (and stay inside
    EDGE of the window); a ValueError where the camera is inside them."""
    x, y, z = _frame(points, target, direction, up)
    depth = distance + z
    if not (depth > 0).all():
        raise ValueError(
            f"distance {distance:g} puts the camera inside the framed content; give a larger "
            "distance"
        )
    u, v = x / depth / aspect, y / depth  # in units of tan(fov_y / 2)
    span = max(float(np.ptp(u)), float(np.ptp(v))) / (2.0 * fill)
    edge = max(float(np.abs(u).max()), float(np.abs(v).max())) / EDGE
    return math.degrees(2.0 * math.atan(max(span, edge)))
