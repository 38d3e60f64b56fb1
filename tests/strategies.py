"""Hypothesis strategies for random and adversarial volumes, transfer functions and rigs."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

import lfdvr

DTYPES = [np.float32, np.uint8, np.uint16, np.int8, np.int16, np.float16]
BRICK_SIZES = [2, 3, 5, 8, 13, 16, 40]


@st.composite
def volumes(draw, max_side=20):
    shape = tuple(draw(st.integers(2, max_side)) for _ in range(3))
    dtype = draw(st.sampled_from(DTYPES))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    field = rng.random(shape)
    # Sparse blobs make empty bricks and octree nodes; noise alone rarely does.
    if draw(st.booleans()):
        mask = np.zeros(shape, bool)
        for _ in range(draw(st.integers(1, 3))):
            lo = [rng.integers(0, s) for s in shape]
            hi = [min(s, l + rng.integers(1, max(2, s // 2) + 1)) for l, s in zip(lo, shape)]
            mask[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]] = True
        field = np.where(mask, field, 0.0)
    # Signed types span negative values too (CT's Hounsfield units are int16).
    scale = {np.uint8: 255, np.uint16: 4000, np.int8: 120, np.int16: 3000}.get(dtype, 1.0)
    shift = {np.int8: -60, np.int16: -1000}.get(dtype, 0)
    data = (field * scale + shift).astype(dtype)
    # Non-finite voxels (float dtypes): transparent wherever they reach.
    if dtype in (np.float32, np.float16) and draw(st.integers(0, 4)) == 0:
        flat = data.reshape(-1)
        picks = rng.integers(0, flat.size, size=draw(st.integers(1, 5)))
        flat[picks] = rng.choice([np.nan, np.inf, -np.inf], size=picks.size)
    spacing = tuple(draw(st.floats(0.3, 2.0)) for _ in range(3))
    origin = tuple(draw(st.floats(-5.0, 5.0)) for _ in range(3))
    return lfdvr.Volume(data, spacing=spacing, origin=origin), scale


@st.composite
def transfer_functions(draw, scale=1.0):
    n = draw(st.integers(2, 12))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    table = rng.random((n, 4))
    table[:, 3] *= draw(st.sampled_from([0.05, 0.3, 1.0]))
    zeros = rng.random(n) < draw(st.floats(0.0, 0.7))
    table[zeros, 3] = 0.0
    lo = draw(st.floats(-0.2, 0.5)) * scale
    hi = lo + draw(st.floats(0.1, 1.2)) * scale
    return lfdvr.TransferFunction(table, (lo, hi))


def _unit(v):
    return v / np.linalg.norm(v)


@st.composite
def rigs(draw, volume, max_views=16, max_pixels=700):
    """Random rigs: far, close and inside cameras, strong baselines, grazing and in-plane rays."""
    c = volume.center
    radius = 0.5 * float(np.linalg.norm(volume.extent))
    kind = draw(st.sampled_from(["orbit", "close", "inside", "grazing", "on_plane"]))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    direction = _unit(rng.normal(size=3))
    up = _unit(rng.normal(size=3))
    look_at = c + rng.normal(size=3) * 0.2 * radius
    lo, hi = volume.bounds
    if kind == "orbit":
        center = c + direction * radius * draw(st.floats(1.3, 4.0))
    elif kind == "close":
        center = c + direction * radius * draw(st.floats(0.9, 1.2))
    elif kind == "inside":
        center = lo + rng.random(3) * (hi - lo)
        look_at = center + direction
    elif kind == "grazing":
        # Rays skimming a face of the domain: axis-aligned view along a face.
        axis = int(rng.integers(3))
        center = c.copy()
        center[axis] = lo[axis] if rng.random() < 0.5 else hi[axis]
        other = (axis + 1) % 3
        center[other] = lo[other] - radius
        look_at = center.copy()
        look_at[other] = hi[other]
        up = np.zeros(3)
        up[axis] = 1.0
    else:
        # The camera exactly on a voxel plane, looking along it.
        axis = int(rng.integers(3))
        center = c.copy()
        center[axis] = volume.origin[axis] + volume.spacing[axis] * int(
            rng.integers(volume.dims[axis])
        )
        other = (axis + 2) % 3
        center[other] = lo[other] - 0.7 * radius
        look_at = center.copy()
        look_at[other] = hi[other]
        up = np.zeros(3)
        up[(axis + 1) % 3] = 1.0
    f = look_at - center
    if np.linalg.norm(np.cross(_unit(f), up)) < 1e-3:
        up = _unit(np.cross(f, [0.3, 0.9, 0.1]))
    nu = draw(st.integers(1, max_views))
    nv = draw(st.integers(1, max_views))
    budget = max(1, max_pixels // (nu * nv))
    W = draw(st.integers(1, max(1, min(12, budget))))
    H = draw(st.integers(1, max(1, min(12, budget // W))))
    baseline = (draw(st.floats(0.0, 0.6)) * radius, draw(st.floats(0.0, 0.6)) * radius)
    return lfdvr.LightFieldCamera(
        center,
        look_at,
        up=up,
        views=(nu, nv),
        view_size=(W, H),
        fov_y=draw(st.floats(10.0, 120.0)),
        baseline=baseline,
    )


#: The renderers every comparison covers, as lfdvr.render keywords: "bricked"
#: skips the empty leaves inside bricks; "bricked-paper" samples whole bricks.
RENDERERS = {
    "naive": dict(method="naive"),
    "octree": dict(method="octree"),
    "bricked": dict(method="bricked"),
    "bricked-paper": dict(method="bricked", leaf_skip=False),
}


def smooth_volume(dtype, shape=(20, 18, 16)):
    nz, ny, nx = shape
    z, y, x = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    f = 0.5 + 0.4 * np.sin(0.2 * x + 0.4) * np.sin(0.17 * y + 0.2) * np.cos(0.14 * z + 0.3)
    if np.dtype(dtype).kind == "u":
        f = f * np.iinfo(dtype).max
    return lfdvr.Volume(f.astype(dtype), spacing=(1.0, 0.9, 1.2), origin=(-3.0, 1.0, 0.5))
