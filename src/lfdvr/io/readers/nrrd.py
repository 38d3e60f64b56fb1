"""NRRD (.nrrd, .nhdr + data file): the header through pynrrd, the data read here.

The data are read here rather than by pynrrd so that every size is checked first:
raw data must be exactly as large as the header declares (memory-mapped), gzip/bzip2
data are decompressed to the declared size and no further, and ASCII data must hold
exactly the declared count of numbers and end with whitespace (a file cut mid-number
is refused). A detached data file must be a regular file (a FIFO or a device is refused
before it is opened) other than the header itself, in the header's folder unless
``allow_external`` says otherwise; ``line skip`` and ``byte skip`` are checked against the
data file's size before any line is skipped.

Geometry: ``space directions`` (one vector per spatial axis; ``none`` marks the time
axis) give spacing (lengths) and direction (unit vectors, mirroring kept), ``space
origin`` the origin; without directions, ``spacings``. The ``space`` names the world:
``left-posterior-superior`` (LPS), ``left-anterior-superior`` (LAS) and
``right-anterior-superior`` (RAS) are turned to RAS; other spaces (``scanner-xyz``...)
are taken as they are.
"""

from __future__ import annotations

import bz2
import os
import zlib

import numpy as np

from ._common import (
    MAX_DEFLATE_RATIO,
    ReadError,
    allowed_folders,
    array_source,
    check_dims,
    check_not_itself,
    check_regular_file,
    geometry_vector,
    inflate,
    inside_any,
    nbytes_of,
    require,
    reserve,
    split_axes,
    wrap_errors,
)

WHAT = "NRRD"
_TO_RAS = {
    "left-posterior-superior": (-1, -1, 1),
    "lps": (-1, -1, 1),
    "left-anterior-superior": (-1, 1, 1),
    "las": (-1, 1, 1),
    "right-anterior-superior": (1, 1, 1),
    "ras": (1, 1, 1),
}


def _flip(header):
    space = str(header.get("space", "")).lower().replace("-time", "")
    return np.diag(np.asarray(_TO_RAS.get(space, (1, 1, 1)), dtype=np.float64))


def _geometry(p, header, ndim):
    """(spatial file axes, spacing, direction or None, origin), in RAS."""
    dirs = header.get("space directions")
    kinds = [str(k).lower() for k in header.get("kinds", [])]
    if dirs is not None:
        dirs = np.asarray(dirs, dtype=np.float64)
        if dirs.ndim != 2 or dirs.shape[0] != ndim:
            raise ReadError(
                p,
                WHAT,
                f"'space directions' has {dirs.shape[0] if dirs.ndim else 0} entries "
                f"for {ndim} axes",
            )
        if dirs.shape[1] != 3:
            raise ReadError(p, WHAT, f"'space directions' are {dirs.shape[1]}D; only 3D spaces")
        finite = [bool(np.all(np.isfinite(dirs[a]))) for a in range(ndim)]
        partial = [a for a in range(ndim) if not finite[a] and np.any(np.isfinite(dirs[a]))]
        if partial:
            raise ReadError(p, WHAT, f"'space directions' of axis {partial[0]} are partly NaN")
        spatial = [a for a in range(ndim) if finite[a]]
        if len(spatial) != 3:
            raise ReadError(
                p, WHAT, f"expected 3 spatial axes in 'space directions', got {len(spatial)}"
            )
        spacing, unit = split_axes(p, WHAT, dirs[spatial].T)
        flip = _flip(header)
        direction = flip @ unit
    else:
        if ndim == 4 and len(kinds) == 4:
            spatial = [a for a, k in enumerate(kinds) if k in ("domain", "space")]
            if len(spatial) != 3:
                spatial = [0, 1, 2]
        else:
            spatial = list(range(min(ndim, 3)))
        spacing = (1.0, 1.0, 1.0)
        if "spacings" in header:
            sp = np.asarray(header["spacings"], dtype=np.float64).reshape(-1)
            if sp.size != ndim:
                raise ReadError(p, WHAT, f"'spacings' has {sp.size} entries for {ndim} axes")
            spacing = geometry_vector(p, WHAT, "spacings", sp[spatial], positive=True)
        flip, direction = np.eye(3), None
    origin = header.get("space origin")
    if origin is None:
        origin = (0.0, 0.0, 0.0)
    else:
        origin = flip @ np.asarray(geometry_vector(p, WHAT, "space origin", origin))
    return spatial, spacing, direction, tuple(float(o) for o in origin)


def _read_data(p, header, fh, dtype, shape, allow_external):
    """The data as a flat array of the declared count (memory-mapped where raw)."""
    count = int(np.prod([int(s) for s in shape], dtype=object))
    need = nbytes_of(shape, dtype)
    encoding = str(header.get("encoding", "raw")).lower()
    line_skip = int(header.get("lineskip", header.get("line skip", 0)))
    byte_skip = int(header.get("byteskip", header.get("byte skip", 0)))
    datafile = header.get("datafile", header.get("data file"))
    if line_skip < 0 or byte_skip < -1:
        raise ReadError(p, WHAT, f"line skip {line_skip} / byte skip {byte_skip} are invalid")
    if datafile is not None:
        datafile = str(datafile)
        if datafile.startswith("LIST") or "%" in datafile or " " in datafile.strip():
            raise ReadError(p, WHAT, f"data file lists ({datafile[:60]!r}) are not supported")
        dpath = os.path.join(os.path.dirname(p), datafile)
        if not inside_any(dpath, allowed_folders(p, allow_external)):
            raise ReadError(
                p,
                WHAT,
                f"data file {datafile!r} lies outside the header's folder; pass "
                "allow_external=True (anywhere) or allow_external='/a/folder' if that is "
                "intended",
            )
        # before it is opened: a FIFO would block, a device never end, the header be
        # read as voxels
        check_regular_file(p, WHAT, dpath)
        check_not_itself(p, WHAT, dpath)
        fh = open(dpath, "rb")  # noqa: SIM115 (closed below)
    else:
        dpath = p
    try:
        size = os.fstat(fh.fileno()).st_size
        left = size - fh.tell()
        if line_skip > left:
            raise ReadError(
                p, WHAT, f"line skip: {line_skip}, but only {left} bytes follow in {dpath!r}"
            )
        for i in range(line_skip):  # at most one line per byte of the file
            if not fh.readline():
                raise ReadError(
                    p, WHAT, f"line skip: {line_skip}, but {dpath!r} ends after {i} lines"
                )
        start = fh.tell()
        if encoding == "raw":
            if byte_skip > size - start:
                raise ReadError(
                    p,
                    WHAT,
                    f"byte skip: {byte_skip} lies beyond the end of the {size}-byte data "
                    f"file {dpath!r}",
                )
            if byte_skip == -1:  # the data end the file
                if need > size - start:
                    raise ReadError(
                        p,
                        WHAT,
                        f"raw data in {dpath!r} are truncated: {size - start} bytes, the "
                        f"header needs {need}",
                    )
                start = size - need
            else:
                start += byte_skip
            if size - start != need:
                problem = "truncated" if size - start < need else "larger than declared"
                raise ReadError(
                    p,
                    WHAT,
                    f"raw data in {dpath!r} are {problem}: {max(size - start, 0)} "
                    f"bytes, the header needs {need}",
                )
            return np.memmap(dpath, dtype=dtype, mode="r", offset=start, shape=(count,))
        if encoding in ("gzip", "gz", "bzip2", "bz2"):
            skip = max(byte_skip, 0)  # counted in the decompressed data
            gz = encoding in ("gzip", "gz")
            if gz and skip > MAX_DEFLATE_RATIO * (size - start) + 4096:
                raise ReadError(
                    p,
                    WHAT,
                    f"byte skip: {byte_skip} is more than the {size - start} compressed "
                    f"bytes of {dpath!r} can hold",
                )
            reserve(p, WHAT, {"compressed data": size - start})
            comp = fh.read()
            if gz:
                buf = inflate(p, WHAT, comp, skip + need, wbits=zlib.MAX_WBITS | 16)
            else:
                reserve(p, WHAT, {"decompressed data": skip + need})
                buf = _bunzip(p, comp, skip + need)
            return np.frombuffer(buf, dtype=dtype, count=count, offset=skip)
        if encoding in ("ascii", "text", "txt"):
            if size - start > 64 * need + (1 << 20):
                raise ReadError(p, WHAT, "ASCII data far larger than the declared count")
            # the text, its words (about 60 bytes each in Python) and the numbers
            reserve(p, WHAT, {"text": size - start, "words": count * 72, "numbers": count * 8})
            text = fh.read()
            if text and not text[-1:].isspace():
                raise ReadError(p, WHAT, "ASCII data end in the middle of a number (truncated?)")
            tokens = text.split()
            if len(tokens) != count:
                raise ReadError(
                    p, WHAT, f"ASCII data hold {len(tokens)} numbers, the header declares {count}"
                )
            try:
                return np.array([float(t) for t in tokens]).astype(dtype.newbyteorder("="))
            except (ValueError, OverflowError) as e:
                raise ReadError(p, WHAT, f"bad ASCII number: {e}") from None
        raise ReadError(p, WHAT, f"unsupported encoding {encoding[:40]!r}")
    finally:
        if datafile is not None:
            fh.close()


def _bunzip(p, comp, expected):
    d = bz2.BZ2Decompressor()
    try:
        out = d.decompress(comp, expected)
        if len(out) == expected and not d.eof and d.decompress(b"", 1):
            raise ReadError(p, WHAT, f"bzip2 data give more than the {expected} bytes declared")
    except OSError as e:
        raise ReadError(p, WHAT, f"corrupted bzip2 data: {e}") from None
    if len(out) < expected:
        raise ReadError(p, WHAT, f"bzip2 data are truncated: {len(out)} of {expected} bytes")
    return out


def open_nrrd(path, dataset=None, allow_external=False, **_):
    nrrd = require("nrrd", "NRRD")
    p = os.fspath(path)
    with open(p, "rb") as fh:
        with wrap_errors(p, WHAT):
            header = nrrd.read_header(fh)
            sizes = [int(s) for s in np.asarray(header["sizes"]).reshape(-1)]
            if int(header["dimension"]) != len(sizes):
                raise ReadError(p, WHAT, f"dimension {header['dimension']} but {len(sizes)} sizes")
            dtype = nrrd.reader._determine_datatype(header)
        ndim = len(sizes)
        if ndim not in (3, 4):
            raise ReadError(
                p, WHAT, f"expected 3 spatial axes (and at most one time axis), got sizes {sizes}"
            )
        check_dims(p, WHAT, sizes)
        spatial, spacing, direction, origin = _geometry(p, header, ndim)
        shape = tuple(sizes[::-1])  # C order
        with wrap_errors(p, WHAT):
            flat = _read_data(p, header, fh, dtype, shape, allow_external)
    data = flat.reshape(shape)
    if ndim == 4:
        (tfile,) = [a for a in range(4) if a not in spatial]
        data = np.moveaxis(data, 3 - tfile, 0)  # C-order axis of time first
    return array_source(
        p, WHAT, data, time_axis=0, spacing=spacing, origin=origin, direction=direction
    )
