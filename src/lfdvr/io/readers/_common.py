"""Shared pieces of the readers: the lazy `Source` every format opens, `ReadError` and
the checks every reader makes before it trusts a header (sizes, decompression, geometry)."""

from __future__ import annotations

import contextlib
import os
import stat
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ... import _memory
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


#: Largest finite float32: float64 data beyond it would become infinite when converted.
FLOAT32_MAX = float(np.finfo(np.float32).max)

_KINDS = (
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
    (stat.S_ISDIR, "a folder"),
)


def check_regular_file(path, what, target, role="its data file"):
    """`target`'s stat when it is a regular file; else a ReadError, before it is opened.

    Opening a FIFO for reading blocks until a writer comes, and a device has no end:
    neither is ever opened. ``role`` names what the file is to `path` ("its data file",
    "the external link '/v' target"...).
    """
    t = os.fspath(target)
    name = "it" if os.path.abspath(t) == os.path.abspath(os.fspath(path)) else f"{role} {t!r}"
    try:
        st = os.stat(t)
    except FileNotFoundError:
        raise ReadError(path, what, f"{name} is missing") from None
    except OSError as e:
        raise ReadError(path, what, f"{name} cannot be read: {e}") from None
    if not stat.S_ISREG(st.st_mode):
        kind = next((k for test, k in _KINDS if test(st.st_mode)), "not a plain file")
        raise ReadError(path, what, f"{name} is {kind}, not a regular file")
    return st


def check_not_itself(path, what, target):
    """A detached data file that is the header itself would read its text as voxels."""
    try:
        same = os.path.samefile(path, target)
    except OSError:
        same = False
    if same:
        raise ReadError(
            path, what, f"its data file {os.fspath(target)!r} is the header itself (text, not data)"
        )


def allowed_folders(path, allow_external, *, default_own=True) -> list[str] | None:
    """The folders a file may make the reader open other files in (None: anywhere).

    ``allow_external``: False (the file's own folder when ``default_own``, else none),
    True (anywhere when ``default_own``, else the file's own folder) or a folder path (that
    folder, and the file's own one when ``default_own``).
    """
    own = os.path.dirname(os.path.realpath(path))
    if allow_external is False or allow_external is None:
        return [own] if default_own else []
    if allow_external is True:
        return None if default_own else [own]
    named = os.path.realpath(os.fspath(allow_external))
    return [own, named] if default_own else [named]


def inside_any(target, folders) -> bool:
    """Whether `target` (resolved) lies inside one of `folders` (None: anywhere)."""
    if folders is None:
        return True
    t = os.path.realpath(target)
    return any(os.path.commonpath([f, t]) == f for f in folders)


def reserve(path, what, needs: dict, detail: str = ""):
    """Asks the memory guard for `needs` (bytes by part) before they are allocated.

    A request beyond what this process may use is a ReadError saying how much the file
    declares and how much is available; nothing has been allocated then.
    """
    needs = {k: int(v) for k, v in needs.items()}
    advice = detail or "read a smaller file, or free memory"
    try:
        _memory.check(needs, "reading it", advice)
    except MemoryError as e:
        raise ReadError(path, what, f"not enough memory: {e}") from None


def to_float32(path, what, data: np.ndarray) -> np.ndarray:
    """float64 (or wider) data as float32, refusing finite values beyond float32's range
    (they would silently become infinite, and be rendered as nothing)."""
    reserve(path, what, {"float32 copy": data.size * 4})
    with np.errstate(over="ignore", invalid="ignore"):
        out = data.astype(np.float32)
    inf = np.isinf(out)
    if inf.any():
        lost = data[inf]
        lost = lost[np.isfinite(lost)]
        if lost.size:
            worst = float(lost[np.argmax(np.abs(lost))])
            raise ReadError(
                path,
                what,
                f"{lost.size} value(s) lie beyond float32's range (+-{FLOAT32_MAX:.4g}), e.g. "
                f"{worst:.6g}: as float32 they would be infinite; rescale the data first",
            )
    return out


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
    reserve(path, what, {"decompressed data": expected})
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
        if not isinstance(arr, np.ndarray):  # h5py, zarr, nibabel: the frame is allocated
            per = getattr(arr, "bytes_per_voxel", np.dtype(arr.dtype).itemsize)
            need = nbytes_of(spatial, np.uint8) * int(per)
            reserve(path, fmt, {"frame": need}, f"the file declares a {spatial} frame")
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
    if data.dtype.kind not in "uifb":
        raise ReadError(path, fmt, f"unsupported sample type {data.dtype}")
    if data.dtype.kind == "f" and data.dtype.itemsize > 4:
        data = to_float32(path, fmt, data)  # float64: refused where it would overflow
    elif not data.dtype.isnative:
        reserve(path, fmt, {"native byte order copy": data.nbytes})
        data = data.astype(data.dtype.newbyteorder("="))
    if data.dtype == np.bool_:
        data = data.astype(np.uint8)
    elif data.dtype.type not in (np.uint8, np.uint16, np.int8, np.int16, np.float16, np.float32):
        reserve(path, fmt, {"float32 copy": data.size * 4})
        data = data.astype(np.float32)  # int32, uint32, int64...: no native kernel
    spacing = geometry_vector(path, fmt, "spacing", src.spacing, positive=True)
    origin = geometry_vector(path, fmt, "origin", src.origin)
    try:
        return Volume(data, spacing, origin, src.direction, oriented=src.oriented)
    except (ValueError, TypeError) as e:
        raise ReadError(path, fmt, str(e)) from e
