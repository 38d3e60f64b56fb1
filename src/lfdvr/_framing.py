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


def visible_blocks(volume, tf, block: int):
    """Flags (bz, by, bx) of the blocks of `block`^3 voxels whose value range the transfer
    function gives some opacity: conservative (a block counts if any value between its
    min and max could be opaque), non-finite voxels ignored, one slab of blocks at a
    time."""
    data = volume.data
    nz, ny, nx = data.shape
    by, bx = -(-ny // block), -(-nx // block)
    flags = np.zeros((-(-nz // block), by, bx), bool)
    table = np.asarray(tf.table, np.float64)
    opaque = table[:, 3] > 0
    if not opaque.any():
        return flags
    n = len(table)
    lo_v, hi_v = (float(v) for v in tf.value_range)
    scale = (n - 1) / (hi_v - lo_v)
    # A range [a, b] of table positions is visible where an opaque entry lies in it.
    opaque_upto = np.concatenate([[0], np.cumsum(opaque)])
    pad = ((0, 0), (0, by * block - ny), (0, bx * block - nx))
    for z in range(flags.shape[0]):
        slab = np.asarray(data[z * block : (z + 1) * block], np.float32)
        if data.dtype.kind == "f":
            finite = np.isfinite(slab)
            mins, maxs = np.where(finite, slab, np.inf), np.where(finite, slab, -np.inf)
        else:
            mins = maxs = slab
        bmin = np.pad(mins, pad, mode="edge").reshape(-1, by, block, bx, block).min(axis=(0, 2, 4))
        bmax = np.pad(maxs, pad, mode="edge").reshape(-1, by, block, bx, block).max(axis=(0, 2, 4))
        ok = bmin <= bmax  # a block of non-finite voxels only has min > max
        i0 = np.floor(np.clip((np.where(ok, bmin, lo_v) - lo_v) * scale, 0, n - 1)).astype(int)
        i1 = np.ceil(np.clip((np.where(ok, bmax, lo_v) - lo_v) * scale, 0, n - 1)).astype(int)
        flags[z] = ok & (opaque_upto[i1 + 1] - opaque_upto[i0] > 0)
    return flags


def visible_points(volume, tf) -> np.ndarray | None:
    """World positions of the corners of the visible blocks (their hull holds everything
    the transfer function shows), or None where it shows nothing."""
    block = block_size(volume)
    flags = visible_blocks(volume, tf, block)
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
    dims = np.array(volume.dims, np.float64) - 1.0
    q = np.minimum(np.stack([i, j, k], axis=1) * float(block), dims)
    m = volume.index_to_world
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
