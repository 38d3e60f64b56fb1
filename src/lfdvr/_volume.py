"""The scalar grid of docs/conventions.md, placed in world space by an orthonormal `direction`.

Voxel ``data[k, j, i]`` sits at world ``origin + direction @ ((i, j, k) * spacing)``.
With the default identity `direction` this is the conventions' ``origin + (i, j, k) * spacing``.
"""

from __future__ import annotations

import numpy as np

from ._validate import finite_vector, positive_vector

SAMPLE_DTYPES = (np.uint8, np.uint16, np.int8, np.int16, np.float16, np.float32)

#: How far ``direction.T @ direction`` may stray from the identity: rounding in a file's
#: header (6 printed digits) is re-orthonormalised, anything larger is refused.
ORTHONORMAL_TOLERANCE = 1e-4

_FROZEN = ("data", "spacing", "origin", "direction", "oriented")


def _sample_array(data: np.ndarray) -> np.ndarray:
    """`data` in a dtype the render core takes: native byte order, one of SAMPLE_DTYPES."""
    if not data.dtype.isnative:
        data = data.astype(data.dtype.newbyteorder("="))
    if data.dtype == np.float64:
        data = data.astype(np.float32)
    if data.dtype.type not in SAMPLE_DTYPES:
        raise TypeError(
            "data dtype must be one of uint8, uint16, int8, int16, float16, float32 (or float64, "
            f"which is converted to float32), got {data.dtype}"
        )
    return data


def _orthonormal(direction) -> np.ndarray:
    """A validated 3x3 float64 direction matrix (columns: world directions of i, j, k)."""
    try:
        d = np.asarray(direction, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"direction must be a 3x3 matrix of numbers, got {direction!r}") from None
    if d.shape != (3, 3):
        raise ValueError(f"direction must be a 3x3 matrix, got shape {d.shape}")
    if not np.all(np.isfinite(d)):
        raise ValueError(f"direction must be finite, got {d.tolist()}")
    err = float(np.abs(d.T @ d - np.eye(3)).max())
    if err > ORTHONORMAL_TOLERANCE:
        raise ValueError(
            "direction must be orthonormal (columns of unit length, at right angles; "
            f"a sheared or scaled grid is not supported), got {d.tolist()} "
            f"(|D^T D - I| = {err:.2g})"
        )
    if err > 0:
        u, _, vt = np.linalg.svd(d)  # the nearest orthonormal matrix, mirroring kept
        d = u @ vt
    return d


class Volume:
    """A scalar volume of shape (nz, ny, nx) placed in world space.

    ``spacing`` and ``origin`` are (x, y, z); ``direction`` is a 3x3 orthonormal
    matrix whose columns are the world directions of the index axes i, j, k (the x, y, z
    axes of the array; default: the identity). Voxel ``data[k, j, i]`` sits at world
    ``origin + direction @ ((i, j, k) * spacing)``. A negative determinant means mirrored
    storage; spacing is always positive. ``oriented`` says whether the direction came
    from a file (default: True when ``direction`` is given). The readers give world
    space as RAS: +x towards the patient's right, +y anterior, +z superior.

    The data are a C-contiguous array of one of the sample dtypes (uint8, uint16,
    int8, int16, float16, float32: the kernels sample each natively); float64 is
    converted to float32, big-endian
    arrays to native byte order. ``Volume(data)`` does not copy when it can avoid it:
    it keeps a read-only *view* of the caller's array, so writing into that array later
    changes the volume (copy it first if the buffer is reused). NaN and infinite voxels
    are allowed: every sample whose trilinear stencil touches one is transparent.

    A Volume is validated once and frozen: ``data``, ``spacing``, ``origin``,
    ``direction`` and ``oriented`` cannot be reassigned (build a new Volume instead).
    """

    __slots__ = ("_data", "_spacing", "_origin", "_direction", "_oriented")
    _data: np.ndarray
    _spacing: np.ndarray
    _origin: np.ndarray
    _direction: np.ndarray
    _oriented: bool

    def __init__(
        self,
        data,
        spacing=(1.0, 1.0, 1.0),
        origin=(0.0, 0.0, 0.0),
        direction=None,
        *,
        oriented: bool | None = None,
    ):
        if not isinstance(data, np.ndarray):
            raise TypeError(f"data must be a numpy array, got {type(data).__name__}")
        if data.ndim != 3:
            raise ValueError(f"data must be 3D (nz, ny, nx), got {data.ndim}D shape {data.shape}")
        if min(data.shape) < 2:
            raise ValueError(f"data must have at least 2 voxels on every axis, got {data.shape}")
        arr = np.ascontiguousarray(_sample_array(data)).view()
        arr.flags.writeable = False
        spacing = positive_vector("spacing", spacing, 3)
        origin = finite_vector("origin", origin, 3)
        dmat = np.eye(3) if direction is None else _orthonormal(direction)
        with np.errstate(over="ignore"):
            far = origin + (np.array(data.shape[::-1], np.float64) - 1.0) * spacing
        if not np.all(np.isfinite(far)):
            raise ValueError(
                f"spacing {spacing.tolist()} and origin {origin.tolist()} put the volume's "
                f"far corner beyond float range for its {data.shape[::-1]} voxels"
            )
        for a in (spacing, origin, dmat):
            a.flags.writeable = False
        set_ = object.__setattr__
        set_(self, "_data", arr)
        set_(self, "_spacing", spacing)
        set_(self, "_origin", origin)
        set_(self, "_direction", dmat)
        set_(self, "_oriented", bool(direction is not None if oriented is None else oriented))

    def __setattr__(self, name, value):
        if name.lstrip("_") in _FROZEN:
            raise AttributeError(
                f"Volume.{name.lstrip('_')} is read-only: a Volume is validated once; "
                "build a new Volume(data, spacing, origin, direction) instead"
            )
        raise AttributeError(f"Volume has no attribute {name!r} to set")

    # -- the frozen fields -------------------------------------------------------------

    @property
    def data(self) -> np.ndarray:
        """The samples, (nz, ny, nx), read-only."""
        return self._data

    @property
    def spacing(self) -> np.ndarray:
        """World distance between neighbouring voxels along i, j, k (x, y, z), all > 0."""
        return self._spacing

    @property
    def origin(self) -> np.ndarray:
        """World position of voxel [0, 0, 0]."""
        return self._origin

    @property
    def direction(self) -> np.ndarray:
        """3x3 orthonormal; column c is the world direction of index axis c (i, j, k)."""
        return self._direction

    @property
    def oriented(self) -> bool:
        """Whether the direction came from the file (False: the identity by default)."""
        return self._oriented

    # -- derived geometry --------------------------------------------------------------

    @property
    def shape(self) -> tuple[int, int, int]:
        return self._data.shape

    @property
    def dims(self) -> tuple[int, int, int]:
        """Voxel counts as (nx, ny, nz)."""
        nz, ny, nx = self._data.shape
        return nx, ny, nz

    @property
    def extent(self) -> np.ndarray:
        """Size of the domain (first to last voxel centre) along i, j, k, in world units."""
        return (np.array(self.dims, dtype=np.float64) - 1.0) * self._spacing

    @property
    def index_to_world(self) -> np.ndarray:
        """4x4 matrix taking (i, j, k, 1) to world (x, y, z, 1)."""
        m = np.eye(4)
        m[:3, :3] = self._direction * self._spacing  # column c scaled by spacing[c]
        m[:3, 3] = self._origin
        return m

    @property
    def center(self) -> np.ndarray:
        """World position of the centre of the domain box."""
        return self._origin + self._direction @ (0.5 * self.extent)

    @property
    def radius(self) -> float:
        """Half the diagonal of the domain box: its bounding sphere about `center`."""
        return 0.5 * float(np.linalg.norm(self.extent))

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The domain box in the volume's own (index-aligned) frame: (origin, origin + extent).

        This is the axis-aligned box the renderer samples; it is the world box only
        when `direction` is the identity (use `index_to_world` otherwise).
        """
        return self._origin.copy(), self._origin + self.extent

    def finite_range(self) -> tuple[float, float]:
        """(min, max) of the finite voxels, widened to (lo, lo + 1) when flat and
        (0, 1) when there are none: a default value range for a transfer function."""
        data = self._data
        finite = data[np.isfinite(data)] if data.dtype.kind == "f" else data
        if finite.size == 0:
            return 0.0, 1.0
        lo, hi = float(finite.min()), float(finite.max())
        return (lo, hi) if hi > lo else (lo, lo + 1.0)

    def __reduce__(self):
        return (
            _rebuild,
            (
                np.array(self._data),
                self._spacing.copy(),
                self._origin.copy(),
                self._direction.copy(),
                self._oriented,
            ),
        )

    def __repr__(self) -> str:
        extra = f", direction={self._direction.round(6).tolist()}" if self._oriented else ""
        return (
            f"Volume(shape={self.shape}, dtype={self._data.dtype}, "
            f"spacing={self._spacing.tolist()}, origin={self._origin.tolist()}{extra})"
        )


def _rebuild(data, spacing, origin, direction, oriented):
    return Volume(data, spacing, origin, direction, oriented=oriented)


def as_volume(value, name: str = "volume"):
    """`value` as an lfdvr.Volume: a Volume as it is, a 3D numpy array with spacing 1 and
    origin 0; anything else is a TypeError that says what to pass."""
    if isinstance(value, Volume):
        return value
    if isinstance(value, np.ndarray):
        if value.ndim != 3:
            raise ValueError(
                f"{name} must be an lfdvr.Volume or a 3D array (nz, ny, nx), "
                f"got a {value.ndim}D array of shape {value.shape}"
            )
        return Volume(value)
    raise TypeError(
        f"{name} must be an lfdvr.Volume (lfdvr.Volume(data, spacing=(sx, sy, sz))) "
        f"or a 3D numpy array, got {type(value).__name__}"
    )
