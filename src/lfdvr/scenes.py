"""Procedural, deterministic test volumes shared by tests, demos and benchmarks.

Every scene is a pure function of its arguments (no global random state), so the
same call gives the same voxels on every machine.

Geometry. Sizes are an int ``n`` (an ``n x n x n`` cube) or ``(nx, ny, nz)``.
The time-varying scenes (:func:`supernova`, :func:`heart`, :func:`vortex`) use
isotropic spacing ``h = 2 / (max(nx, ny, nz) - 1)`` and an origin that centres
the volume at 0, so the longest axis spans exactly ``[-1, 1]`` world units and
shorter axes span less (the same physical object is cropped, not squashed).
:func:`marschner_lobb` is defined on ``[-1, 1]^3`` on every axis (spacing
``2 / (n_i - 1)`` per axis, anisotropic for non-cubic sizes).

Time. ``supernova`` and ``vortex`` are meant for ``t`` in ``[0, 1]`` (any float
works; they extrapolate smoothly); ``heart`` is periodic with period 1.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable

import numpy as np

from . import _memory
from ._volume import Volume

#: Peak bytes per voxel while a scene is generated (its voxels and temporaries).
BYTES_PER_VOXEL = 32

__all__ = [
    "SCENES",
    "get",
    "heart",
    "marschner_lobb",
    "names",
    "supernova",
    "supernova_sequence",
    "vortex",
]


# ----------------------------------------------------------------------------- geometry


def _dims(size) -> tuple[int, int, int]:
    """(nx, ny, nz) from an int or a 3-sequence; every axis needs at least 2 voxels."""
    dims: tuple[int, ...]
    if isinstance(size, numbers.Integral) and not isinstance(size, bool):
        dims = (int(size),) * 3
    else:
        try:
            dims = tuple(int(s) for s in size)
        except TypeError:
            raise TypeError(f"size must be an int or (nx, ny, nz), got {size!r}") from None
        if len(dims) != 3 or any(
            isinstance(s, bool) or not isinstance(s, numbers.Integral) for s in size
        ):
            raise TypeError(f"size must be an int or (nx, ny, nz), got {size!r}")
    if min(dims) < 2:
        raise ValueError(f"size must be at least 2 on every axis, got {size!r}")
    # A scene's float32 voxels and its generator's float32/float64 temporaries, asked of
    # the memory guard before any of them is allocated.
    _memory.check(
        {"voxels and temporaries": math.prod(dims) * BYTES_PER_VOXEL},
        f"a {dims[0]}x{dims[1]}x{dims[2]} scene",
        "use a smaller size",
    )
    return dims[0], dims[1], dims[2]


def _centred_grid(size):
    """Isotropic, centred grid: (dims, spacing, origin, (x, y, z) 1D float32 coordinates)."""
    dims = _dims(size)
    h = 2.0 / (max(dims) - 1)
    origin = tuple(-0.5 * (n - 1) * h for n in dims)
    axes = tuple((o + h * np.arange(n)).astype(np.float32) for o, n in zip(origin, dims))
    return dims, (h, h, h), origin, axes


def _mesh(axes):
    """Broadcastable (z, y, x)-shaped views of 1D x, y, z coordinates: x[None,None,:] etc."""
    x, y, z = axes
    return x[None, None, :], y[None, :, None], z[:, None, None]


# ----------------------------------------------------------------------------- noise


def _hash01(ix, iy, iz, seed: int) -> np.ndarray:
    """Deterministic lattice values in [0, 1) from integer coordinates (uint64 arithmetic)."""
    with np.errstate(over="ignore"):
        h = (
            ix.astype(np.uint64) * np.uint64(0x9E3779B185EBCA87)
            ^ iy.astype(np.uint64) * np.uint64(0xC2B2AE3D27D4EB4F)
            ^ iz.astype(np.uint64) * np.uint64(0x165667B19E3779F9)
            ^ np.uint64((seed * 0x27D4EB2F165667C5) & 0xFFFFFFFFFFFFFFFF)
        )
        # splitmix64 finaliser
        h ^= h >> np.uint64(30)
        h *= np.uint64(0xBF58476D1CE4E5B9)
        h ^= h >> np.uint64(27)
        h *= np.uint64(0x94D049BB133111EB)
        h ^= h >> np.uint64(31)
    return ((h >> np.uint64(40)).astype(np.float64) / float(1 << 24)).astype(np.float32)


def _interp_matrix(coord: np.ndarray):
    """Smoothstep interpolation weights of lattice coordinates: (W (n, L), first lattice index)."""
    c = coord.astype(np.float64)
    lo = int(np.floor(c.min()))
    hi = int(np.floor(c.max())) + 1
    cell = np.floor(c).astype(np.int64)
    f = c - cell
    f = f * f * (3.0 - 2.0 * f)
    W = np.zeros((c.size, hi - lo + 1), dtype=np.float32)
    rows = np.arange(c.size)
    W[rows, cell - lo] = 1.0 - f
    W[rows, cell - lo + 1] += f
    return W, lo


def value_noise(x, y, z, *, seed: int = 0) -> np.ndarray:
    """Smooth value noise in [0, 1] on the tensor grid of 1D lattice coordinates x, y, z.

    Returns shape (len(z), len(y), len(x)). Trilinear (smoothstep) interpolation of
    hashed lattice values is separable, so the grid is built with three small matrix
    products instead of per-voxel gathers: 256^3 costs a few tens of milliseconds.
    """
    Wx, x0 = _interp_matrix(np.asarray(x))
    Wy, y0 = _interp_matrix(np.asarray(y))
    Wz, z0 = _interp_matrix(np.asarray(z))
    iz = np.arange(z0, z0 + Wz.shape[1])[:, None, None]
    iy = np.arange(y0, y0 + Wy.shape[1])[None, :, None]
    ix = np.arange(x0, x0 + Wx.shape[1])[None, None, :]
    bx, by, bz = np.broadcast_arrays(ix, iy, iz)
    lattice = _hash01(bx, by, bz, seed=seed)  # (Lz, Ly, Lx)
    a = lattice @ Wx.T  # (Lz, Ly, nx)
    a = np.einsum("yj,zjx->zyx", Wy, a, optimize=True)  # (Lz, ny, nx)
    a = (Wz @ a.reshape(a.shape[0], -1)).reshape(Wz.shape[0], a.shape[1], a.shape[2])
    return a


def fbm(
    axes,
    *,
    frequency=2.0,
    octaves=4,
    offset=(0.0, 0.0, 0.0),
    drift=(0.0, 0.0, 0.0),
    t=0.0,
    scale=1.0,
    seed=0,
) -> np.ndarray:
    """Fractal (fBm) value noise in [0, 1] on world axes (x, y, z).

    Octave ``o`` samples ``value_noise`` at ``(p / scale) * frequency * 2^o + offset + t *
    drift_o`` where each octave drifts in its own direction, so the turbulence advects
    (and, through ``scale``, can expand) with time.
    """
    x, y, z = (np.asarray(a, dtype=np.float64) for a in axes)
    total = None
    norm = 0.0
    amp = 1.0
    for o in range(octaves):
        f = frequency * 2.0**o / scale
        # a different, fixed drift direction per octave
        ang = 2.399963 * o
        d = np.array(drift, dtype=np.float64) * (1.0 + 0.5 * o)
        d = np.array(
            [d[0] * np.cos(ang) - d[2] * np.sin(ang), d[1], d[0] * np.sin(ang) + d[2] * np.cos(ang)]
        )
        sh = np.asarray(offset, dtype=np.float64) + t * d + 17.31 * o
        n = value_noise(x * f + sh[0], y * f + sh[1], z * f + sh[2], seed=seed + 101 * o)
        if total is None:
            total = amp * n
        else:
            total += amp * n
        norm += amp
        amp *= 0.5
    return total / np.float32(norm)


# ----------------------------------------------------------------------------- scenes


def supernova(size=128, t=0.0, dtype=np.float32) -> Volume:
    """A turbulent, expanding supernova shell; float values in [0, 1].

    The shell radius grows from 0.3 (t = 0) to 0.8 (t = 1) world units; fBm
    turbulence displaces and modulates the shell and advects (drifts and
    expands with the shell) as t grows; a faint turbulent core glows inside.
    ``dtype`` float32 (default), float16, or uint8/uint16 (scaled to the full range).
    """
    dims, spacing, origin, axes = _centred_grid(size)
    t = float(t)
    x, y, z = axes
    # r = |p| built in place: full-size float32 temporaries dominate the cost at 256^3
    r = np.empty((dims[2], dims[1], dims[0]), dtype=np.float32)
    np.add((z * z)[:, None, None], (y * y)[None, :, None], out=r)
    r += (x * x)[None, None, :]
    np.sqrt(r, out=r)

    R = 0.3 + 0.5 * t
    width = 0.06 + 0.05 * t
    # noise in coordinates that expand with the shell, plus a drift: advects with t
    scale = R / 0.3
    n1 = fbm(axes, frequency=2.5, octaves=4, drift=(0.35, 0.2, -0.25), t=t, scale=scale, seed=7)
    n2 = fbm(axes, frequency=5.0, octaves=2, drift=(-0.5, 0.3, 0.4), t=t, scale=scale, seed=13)
    # shell = exp(-((r - R (1 + 1.0 (n1 - 0.5))) / width)^2) * clip(0.5 + 2.5 (n2 - 0.5), 0.1, 1)
    d = n1 * np.float32(-1.0 * R)
    d += r
    d -= np.float32(R * (1.0 - 0.5))
    d *= np.float32(1.0 / width)
    np.square(d, out=d)
    np.negative(d, out=d)
    np.exp(d, out=d)
    n2 *= np.float32(2.5)
    n2 -= np.float32(0.75)
    np.clip(n2, np.float32(0.1), np.float32(1.0), out=n2)
    d *= n2
    # faint turbulent core: 0.35 exp(-(r / rc)^2) n1, only where it is not negligible
    rc = 0.18 + 0.1 * t
    inner = r < np.float32(4.0 * rc)
    rin = r[inner] * np.float32(1.0 / rc)
    d[inner] += np.float32(0.35) * np.exp(-(rin * rin)) * n1[inner]
    np.minimum(d, np.float32(1.0), out=d)  # every term is >= 0
    v = d
    return Volume(_to_dtype(v, dtype), spacing=spacing, origin=origin)


def supernova_sequence(size=128, steps=10, *, t0=0.0, t1=1.0, dtype=np.float32):
    """Yield ``steps`` supernova volumes at evenly spaced times from t0 to t1 (inclusive)."""
    steps = int(steps)
    if steps < 1:
        raise ValueError(f"steps must be at least 1, got {steps}")
    for k in range(steps):
        t = t0 if steps == 1 else t0 + (t1 - t0) * k / (steps - 1)
        yield supernova(size, t=t, dtype=dtype)


def heart(size=96, t=0.0) -> Volume:
    """A beating heart as 4D echocardiography sees it: uint8 0..255.

    Two ventricles and two atria are ellipsoidal blood pools (dark) inside a
    bright myocardium; the ventricles contract and the atria expand in antiphase
    with period 1 in t. Tissue carries multiplicative Rayleigh speckle (fixed
    per voxel, so it moves with nothing but is deterministic), brightness falls
    off with depth from a probe at the top (+y), and voxels outside the probe's
    60-degree cone are 0.
    """
    _, spacing, origin, axes = _centred_grid(size)
    X, Y, Z = _mesh(axes)
    phase = 2.0 * np.pi * (float(t) % 1.0)
    beat = 0.5 - 0.5 * np.cos(phase)  # 0 at end-diastole, 1 at end-systole
    kv = np.float32(1.0 - 0.28 * beat)  # ventricle scale
    ka = np.float32(0.85 + 0.2 * beat)  # atria fill while the ventricles contract

    def ell(cx, cy, cz, ax, ay, az):
        return ((X - cx) / ax) ** 2 + ((Y - cy) / ay) ** 2 + ((Z - cz) / az) ** 2

    # chambers: (centre, semi-axes); ventricles below (-y), atria above
    lv = ell(0.17, -0.2, 0.0, 0.22 * kv, 0.38 * kv, 0.22 * kv)
    rv = ell(-0.22, -0.15, 0.05, 0.18 * kv, 0.3 * kv, 0.2 * kv)
    la = ell(0.15, 0.35, -0.05, 0.16 * ka, 0.14 * ka, 0.16 * ka)
    ra = ell(-0.2, 0.33, 0.0, 0.15 * ka, 0.13 * ka, 0.15 * ka)
    cavity = np.minimum(np.minimum(lv, rv), np.minimum(la, ra))
    wall = np.float32(1.0 + 0.45 * (1.0 - 0.3 * beat))  # walls thicken in systole (relative)
    # myocardium: within the wall band around each chamber
    outer = np.minimum(
        np.minimum(lv / wall**2, rv / (wall * 0.95) ** 2),
        np.minimum(la / (wall * 0.9) ** 2, ra / (wall * 0.9) ** 2),
    )
    blood = cavity < 1.0
    muscle = (outer < 1.0) & ~blood
    echo = np.full(cavity.shape, 0.18, dtype=np.float32)  # surrounding tissue
    echo[muscle] = 0.85
    echo[blood] = 0.05
    # soft edges: a smooth echo level from the chamber distance fields
    echo = echo * np.float32(0.8) + np.float32(0.2) * np.clip(1.5 - cavity, 0.0, 1.0) * (~blood)

    rng = np.random.default_rng(20240601)
    speckle = rng.rayleigh(scale=0.8, size=echo.shape).astype(np.float32)
    depth = np.float32(1.0) - Y  # probe at the top (y = +1)
    atten = np.exp(-np.float32(0.35) * depth)
    cone = np.sqrt(X * X + Z * Z) <= np.tan(np.float32(np.pi / 6)) * (depth + np.float32(0.05))
    v = echo * speckle * atten * cone
    out = np.clip(v * np.float32(255.0), 0, 255).astype(np.uint8)
    return Volume(out, spacing=spacing, origin=origin)


def vortex(size=96, t=0.0) -> Volume:
    """Vorticity magnitude of a travelling, slightly wavy vortex ring (CFD-like); float32.

    A Lamb-Oseen ring of radius 0.45 and core radius 0.09 lies in the xz-plane and
    moves along +y from y = -0.5 (t = 0) to y = +0.5 (t = 1) while its core radius
    and azimuthal wave (mode 5) evolve; a weaker trailing ring follows it. The field
    is normalised by the leading ring's peak vorticity (so values lie in [0, ~1.1]).
    """
    _, spacing, origin, axes = _centred_grid(size)
    X, Y, Z = _mesh(axes)
    t = float(t)
    rho = np.sqrt(X * X + Z * Z)
    theta = np.arctan2(Z, X)

    def ring(yc, R0, a, amp, m, ph):
        Rt = R0 * (1.0 + amp * np.sin(m * theta + ph))
        yt = yc + 0.5 * amp * R0 * np.cos(m * theta + ph)
        s2 = (rho - Rt) ** 2 + (Y - yt) ** 2
        return np.exp(-s2 / np.float32(a * a))

    a = 0.09 * (1.0 + 0.4 * t)  # viscous core growth
    lead = ring(-0.5 + t, 0.45, a, 0.06 * (0.5 + t), 5, 3.0 * t)
    trail = ring(-0.75 + 0.8 * t, 0.3, a * 1.2, 0.08, 3, -2.0 * t)
    peak = 1.0 / (1.0 + 0.4 * t) ** 2  # circulation conserved: peak ~ 1/a^2
    v = (lead * np.float32(peak) + np.float32(0.4 * peak) * trail).astype(np.float32)
    return Volume(v, spacing=spacing, origin=origin)


def marschner_lobb(size=41, *, f_m=6.0, alpha=0.25) -> Volume:
    """The Marschner-Lobb test signal (1994) on [-1, 1]^3, float32 in [0, 1].

    ``rho(x, y, z) = (1 - sin(pi z / 2) + alpha (1 + rho_r(sqrt(x^2 + y^2)))) / (2 (1 + alpha))``
    with ``rho_r(r) = cos(2 pi f_M cos(pi r / 2))``, f_M = 6, alpha = 0.25.
    """
    dims = _dims(size)
    spacing = tuple(2.0 / (n - 1) for n in dims)
    origin = (-1.0, -1.0, -1.0)
    axes = tuple(np.linspace(-1.0, 1.0, n) for n in dims)  # float64 for accuracy
    X, Y, Z = _mesh(axes)
    r = np.sqrt(X * X + Y * Y)
    rho_r = np.cos(2.0 * np.pi * f_m * np.cos(np.pi * r / 2.0))
    v = (1.0 - np.sin(np.pi * Z / 2.0) + alpha * (1.0 + rho_r)) / (2.0 * (1.0 + alpha))
    v = np.broadcast_to(v, (dims[2], dims[1], dims[0]))
    return Volume(np.clip(v, 0.0, 1.0).astype(np.float32), spacing=spacing, origin=origin)


def _to_dtype(v: np.ndarray, dtype) -> np.ndarray:
    dt = np.dtype(dtype)
    if dt == np.float32:
        return v
    if dt == np.float16:
        return v.astype(np.float16)
    if dt in (np.dtype(np.uint8), np.dtype(np.uint16)):
        m = float(np.iinfo(dt).max)
        return np.rint(v * np.float32(m)).astype(dt)
    raise TypeError(f"dtype must be float32, float16, uint8 or uint16, got {dt}")


SCENES: dict[str, Callable[..., Volume]] = {
    "supernova": supernova,
    "heart": heart,
    "vortex": vortex,
    "marschner_lobb": marschner_lobb,
}


def names() -> list[str]:
    return sorted(SCENES)


def get(name: str, **kw) -> Volume:
    """The scene ``name`` built with keyword arguments ``kw`` (e.g. ``size=64, t=0.5``)."""
    try:
        fn = SCENES[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown scene {name!r}; valid names: {', '.join(names())}") from None
    return fn(**kw)
