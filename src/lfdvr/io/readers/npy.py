"""NumPy .npy (memory-mapped) and .npz archives; arrays are (z, y, x) or (t, z, y, x).

An .npz may carry ``spacing`` and ``origin`` arrays (x, y, z) beside the data; the data
array is ``dataset=`` or the only other array (or one named ``data``/``volume``).
A .npy file must be exactly as large as its header declares; an .npz member's declared
shape is checked against the archive's sizes before it is decompressed.
"""

from __future__ import annotations

import os
import zipfile

import numpy as np

from ._common import (
    ReadError,
    array_source,
    check_compressed_size,
    check_dims,
    geometry_vector,
    nbytes_of,
    reserve,
    wrap_errors,
)

_META = ("spacing", "origin")


def _header(fp):
    version = np.lib.format.read_magic(fp)
    if version == (1, 0):
        return np.lib.format.read_array_header_1_0(fp)
    return np.lib.format.read_array_header_2_0(fp)


def _check_npy(p, what, fp, size):
    shape, _fortran, dtype = _header(fp)
    if dtype.hasobject:
        raise ReadError(p, what, "holds Python objects, not numbers")
    check_dims(p, what, shape)
    need = fp.tell() + nbytes_of(shape, dtype)
    if size != need:
        problem = "truncated" if size < need else "larger than its header declares"
        raise ReadError(p, what, f"{problem}: {size} bytes, the header needs {need}")


def open_npy(path, dataset=None, **_):
    p = os.fspath(path)
    with wrap_errors(p, "NumPy .npy"):
        with open(p, "rb") as fp:
            _check_npy(p, "NumPy .npy", fp, os.path.getsize(p))
        arr = np.load(p, mmap_mode="r", allow_pickle=False)
    return array_source(p, "npy", arr, time_axis=0)


def open_npz(path, dataset=None, **_):
    p = os.fspath(path)
    what = "NumPy .npz"
    with wrap_errors(p, what):
        with zipfile.ZipFile(p) as zf:
            infos = {i.filename[:-4]: i for i in zf.infolist() if i.filename.endswith(".npy")}
            keys = list(infos)
            if dataset is None:
                cands = [k for k in keys if k not in _META]
                named = [k for k in cands if k in ("data", "volume")]
                if len(cands) == 1:
                    dataset = cands[0]
                elif len(named) == 1:
                    dataset = named[0]
                else:
                    raise ReadError(
                        p, what, f"the archive holds several arrays; pass dataset= one of {cands}"
                    )
            if dataset not in keys:
                raise ReadError(p, what, f"the archive has no array {dataset!r}; it holds {keys}")
            for k in [dataset] + [m for m in _META if m in keys]:
                info = infos[k]
                if info.compress_type != zipfile.ZIP_STORED:
                    check_compressed_size(p, what, info.file_size, info.compress_size)
                with zf.open(info) as fp:
                    _check_npy(f"{p}[{k}]", what, fp, info.file_size)
        reserve(p, what, {"array": infos[dataset].file_size}, "the archive's array")
        z = np.load(p, allow_pickle=False)
        arr = z[dataset]
        spacing = z["spacing"] if "spacing" in keys else (1.0, 1.0, 1.0)
        origin = z["origin"] if "origin" in keys else (0.0, 0.0, 0.0)
    spacing = geometry_vector(p, what, "spacing", spacing, positive=True)
    origin = geometry_vector(p, what, "origin", origin)
    return array_source(p, "npz", arr, time_axis=0, spacing=spacing, origin=origin)
