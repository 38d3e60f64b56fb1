"""Shared pieces of the readers: the lazy `Source` every format opens, `ReadError` and
the checks every reader makes before it trusts a header (sizes, decompression, geometry)."""

from __future__ import annotations

import contextlib
import os
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..._volume import Volume

EXTRAS = {
    "nibabel": "nifti",
    "nrrd": "nrrd",
    "h5py": "hdf5",
    "zarr": "zarr",
    "tifffile": "tiff",
    "pydicom": "dicom",
}

#: deflate cannot expand data by more than about 1032:1; a header that declares more
#: than this times the compressed size is a lie, refused before anything is allocated.
MAX_DEFLATE_RATIO = 1100

#: LPS (DICOM, ITK, MetaImage, NRRD "left-posterior-superior") to RAS world coordinates.
LPS_TO_RAS = np.diag([-1.0, -1.0, 1.0])


class ReadError(ValueError):
    """A file that cannot be read as a volume: truncated, corrupt, inconsistent or lying.

    ``path``, ``format`` and ``problem`` are kept as attributes; the message names all
    three: ``cannot read <format> file '<path>': <problem>``.
    """

    def __init__(self, path, format: str, problem: str):
        self.path = os.fspath(path)
        self.format = format
        self.problem = problem
        super().__init__(f"cannot read {format} file {self.path!r}: {problem}")

    def __reduce__(self):
        return (type(self), (self.path, self.format, self.problem))


def require(module: str, what: str):
    """Import an optional library or raise ImportError naming the extra that installs it."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as e:
        extra = EXTRAS.get(module, "io")
        pip_name = {"nrrd": "pynrrd"}.get(module, module)
        raise ImportError(
            f"reading {what} needs the '{pip_name}' package: pip install lfdvr[{extra}] "
            f"(or pip install {pip_name})"
        ) from e


@contextlib.contextmanager
def wrap_errors(path, what: str):
    """Turn whatever a library raises on a bad file into a ReadError naming the file."""
    try:
        yield
    except (ReadError, FileNotFoundError, PermissionError):
        raise
    except MemoryError as e:
        raise ReadError(
            path, what, f"not enough memory to read it ({e or 'the header declares more data'})"
        ) from e
    except IsADirectoryError as e:
        raise ReadError(path, what, f"a folder where a file was expected: {e}") from e
    except ImportError as e:  # e.g. tifffile's codec for an unknown compression tag
        raise ReadError(path, what, f"needs a codec that is not available: {e}") from e
    except RecursionError as e:
        raise ReadError(path, what, "its structure is nested too deeply (corrupt?)") from e
    except Exception as e:  # library errors: EOFError, OSError, zlib.error, KeyError, ...
        raise ReadError(path, what, f"truncated or corrupted? {type(e).__name__}: {e}") from e


def nbytes_of(shape, dtype) -> int:
    """Bytes of an array, in Python integers (no overflow for lying headers)."""
    n = 1
    for s in shape:
        n *= int(s)
    return n * np.dtype(dtype).itemsize


def check_dims(path, what, dims):
    """Declared voxel counts: positive integers."""
    if any(int(d) < 1 for d in dims):
        raise ReadError(path, what, f"declares sizes {list(dims)}; every size must be >= 1")


def check_compressed_size(path, what, declared: int, compressed: int):
    if declared > MAX_DEFLATE_RATIO * max(compressed, 1) + 4096:
        raise ReadError(
            path,
            what,
            f"declares {declared} bytes of data but holds {compressed} compressed bytes "
            "(more than zlib/gzip can expand): the header lies or the data are truncated",
        )


def inflate(path, what, data: bytes, expected: int, *, wbits=zlib.MAX_WBITS) -> bytes:
    """Decompress zlib/gzip `data` to exactly `expected` bytes, never more.

    A stream that would give more (a decompression bomb, or a header that declares too
    little) or less (truncated) is refused; memory never passes `expected`.
    """
    check_compressed_size(path, what, expected, len(data))
    d = zlib.decompressobj(wbits)
    try:
        out = d.decompress(data, expected)
        if len(out) == expected and not d.eof and d.decompress(d.unconsumed_tail, 1):
            raise ReadError(
                path, what, f"compressed data give more than the {expected} bytes declared"
            )
    except zlib.error as e:
        raise ReadError(path, what, f"corrupted compressed data: {e}") from None
    if len(out) < expected:
        raise ReadError(
            path, what, f"compressed data are truncated: {len(out)} of {expected} bytes"
        )
    return out


def geometry_vector(path, what, name, values, n=3, positive=False) -> tuple:
    """`n` finite numbers (and > 0 when `positive`), or a ReadError: never replaced."""
    try:
        v = np.asarray(values, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ReadError(path, what, f"{name} is not numeric: {values!r}") from None
    if v.size < n:
        raise ReadError(path, what, f"{name} needs {n} numbers, got {v.tolist()}")
    v = v[:n]
    if not np.all(np.isfinite(v)):
        raise ReadError(path, what, f"{name} must be finite, got {v.tolist()}")
    if positive and np.any(v <= 0):
        raise ReadError(path, what, f"{name} must be > 0, got {v.tolist()}")
    return tuple(float(x) for x in v)


def split_axes(path, what, axes) -> tuple[tuple, np.ndarray]:
    """(spacing, direction) from a 3x3 matrix whose columns are the steps of i, j, k.

    A mirrored grid (negative determinant) keeps the mirror in the direction; spacing is
    the length of each step. A sheared grid (steps not at right angles) is refused.
    """
    m = np.asarray(axes, dtype=np.float64)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        raise ReadError(path, what, f"axis directions must be 3x3 finite numbers, got {m.tolist()}")
    spacing = np.linalg.norm(m, axis=0)
    if np.any(spacing <= 0):
        raise ReadError(path, what, f"an axis has a zero step: {m.tolist()}")
    d = m / spacing
    err = float(np.abs(d.T @ d - np.eye(3)).max())
    if err > 1e-4:
        raise ReadError(
            path,
            what,
            f"the grid is sheared (axis directions not at right angles, |D^T D - I| = "
            f"{err:.2g}); resample it to an orthogonal grid first",
        )
    return tuple(float(s) for s in spacing), d


def inside_folder(path, target) -> bool:
    """Whether `target` (resolved) lies inside the folder of `path`."""
    base = os.path.dirname(os.path.realpath(path))
    t = os.path.realpath(target)
    return os.path.commonpath([base, t]) == base


@dataclass
class Source:
    """An opened volume file: 3D (``nframes is None``) or a 4D series of frames.

    ``frame(t)`` returns a (nz, ny, nx) array (t is None for 3D sources); frames are read
    lazily where the format allows (memory maps, HDF5/Zarr/NIfTI slicing). Geometry is in
    RAS world space: ``direction`` columns are the world directions of i, j, k.
    """

    path: str
    format: str
    frame: Callable[[int | None], np.ndarray]
    nframes: int | None = None
    spacing: tuple = (1.0, 1.0, 1.0)
    origin: tuple = (0.0, 0.0, 0.0)
    shape: tuple = ()
    dtype: object = None
    close: Callable[[], None] = field(default=lambda: None)
    direction: np.ndarray | None = None
    oriented: bool = False
    frame_time: float | None = None  # seconds between time steps, where the file says

    def volume(self, t=None) -> Volume:
        return to_volume(self.frame(t), self)


def array_source(
    path,
    fmt,
    arr,
    *,
    time_axis=0,
    spacing=(1, 1, 1),
    origin=(0, 0, 0),
    direction=None,
    xyz=False,
    close=lambda: None,
    frame_time=None,
) -> Source:
    """A Source over an array-like (numpy, memmap, h5py, zarr, nibabel proxy).

    ``arr`` is 3D or 4D; for 4D, ``time_axis`` (0 or -1) says where time is.
    ``xyz=True``: the spatial axes are stored (x, y, z) (NIfTI) and get reversed.
    Singleton axes beyond the spatial ones (e.g. a length-1 time or channel axis)
    are dropped. ``direction`` (3x3, RAS) given means the file is oriented.
    """
    shape = tuple(int(s) for s in arr.shape)
    nd = len(shape)
    keep = list(range(nd))
    if nd > 4:
        keep = [a for a in range(nd) if shape[a] != 1]
        if len(keep) < 3:
            keep = list(range(nd))[-3:]
    if len(keep) not in (3, 4):
        raise ReadError(path, fmt, f"expected a 3D or 4D scalar array, got shape {shape}")
    index = [0] * nd
    for a in keep:
        index[a] = slice(None)
    kshape = tuple(shape[a] for a in keep)

    def take(extra):
        idx = list(index)
        if extra is not None:
            ax, t = extra
            idx[ax] = t
        with wrap_errors(path, fmt):
            a = np.asarray(arr[tuple(idx)])
        return a.transpose(2, 1, 0) if xyz else a

    if len(keep) == 3:
        nframes = None
        spatial = kshape

        def frame(t):
            return take(None)
    else:
        tax = keep[0] if time_axis == 0 else keep[-1]
        nframes = shape[tax]
        spatial = tuple(shape[a] for a in keep if a != tax)

        def frame(t):
            return take((tax, t))

    zyx = spatial[::-1] if xyz else spatial
    return Source(
        str(path),
        fmt,
        frame,
        nframes,
        tuple(spacing),
        tuple(origin),
        zyx,
        np.dtype(arr.dtype),
        close,
        None if direction is None else np.asarray(direction, dtype=np.float64),
        direction is not None,
        frame_time,
    )


def to_volume(data: np.ndarray, src: Source) -> Volume:
    """A Volume from reader output: a supported dtype, checked (never patched) geometry."""
    path, fmt = src.path, src.format
    data = np.asarray(data)
    if data.ndim != 3:
        raise ReadError(path, fmt, f"expected a 3D volume, got shape {data.shape}")
    if data.shape != tuple(src.shape):
        raise ReadError(path, fmt, f"a frame is {data.shape}, the header says {tuple(src.shape)}")
    if not data.dtype.isnative:
        data = data.astype(data.dtype.newbyteorder("="))
    if data.dtype == np.bool_:
        data = data.astype(np.uint8)
    elif data.dtype.type not in (
        np.uint8,
        np.uint16,
        np.int8,
        np.int16,
        np.float16,
        np.float32,
        np.float64,
    ):
        if data.dtype.kind not in "uif":
            raise ReadError(path, fmt, f"unsupported sample type {data.dtype}")
        data = data.astype(np.float32)  # int32, uint32, int64...: no native kernel
    spacing = geometry_vector(path, fmt, "spacing", src.spacing, positive=True)
    origin = geometry_vector(path, fmt, "origin", src.origin)
    try:
        return Volume(data, spacing, origin, src.direction, oriented=src.oriented)
    except (ValueError, TypeError) as e:
        raise ReadError(path, fmt, str(e)) from e
