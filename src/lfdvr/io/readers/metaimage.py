"""MetaImage (.mhd + raw data file, or .mha with LOCAL data): a small text header parser.

Supported keys: NDims, DimSize, ElementType, ElementSpacing (or ElementSize),
ElementDataFile (a file name relative to the header, or LOCAL), BinaryDataByteOrderMSB /
ElementByteOrderMSB, Offset (or Position / Origin), HeaderSize, CompressedData (zlib),
ElementNumberOfChannels (must be 1), TransformMatrix (or Rotation / Orientation).
4D files (x, y, z, t) are time series. With a TransformMatrix, the world is ITK's LPS:
direction and origin are turned to RAS (x and y negated). Without one, the grid is
read in the file's own frame (identity direction, origin as written, not oriented).
The data's size must match the header exactly; compressed data are inflated to the
declared size and no further. A separate data file must be a regular file (a FIFO or a
device is refused before it is opened) other than the header, in the header's folder
unless ``allow_external`` says otherwise; ``HeaderSize`` must lie inside it.
"""

from __future__ import annotations

import os

import numpy as np

from ._common import (
    LPS_TO_RAS,
    ReadError,
    allowed_folders,
    array_source,
    check_compressed_size,
    check_dims,
    check_not_itself,
    check_regular_file,
    geometry_vector,
    inflate,
    inside_any,
    nbytes_of,
    reserve,
    split_axes,
)

WHAT = "MetaImage"

MET_TYPES = {
    "MET_UCHAR": "u1",
    "MET_CHAR": "i1",
    "MET_USHORT": "u2",
    "MET_SHORT": "i2",
    "MET_UINT": "u4",
    "MET_INT": "i4",
    "MET_ULONG": "u4",
    "MET_LONG": "i4",
    "MET_ULONG_LONG": "u8",
    "MET_LONG_LONG": "i8",
    "MET_FLOAT": "f4",
    "MET_DOUBLE": "f8",
}

_TRUE = ("true", "1", "yes")


def read_header(path):
    """(fields dict with upper-cased keys, byte offset of LOCAL data) of a MetaImage header."""
    fields = {}
    with open(path, "rb") as f:
        raw = f.read(1 << 16)
    pos = 0
    for line in raw.splitlines(keepends=True):
        pos += len(line)
        text = line.decode("latin-1").strip()
        if not text:
            continue
        if "=" not in text:
            raise ReadError(path, WHAT, f"cannot parse header line {text[:80]!r}")
        key, value = (s.strip() for s in text.split("=", 1))
        fields[key.upper()] = value
        if key.upper() == "ELEMENTDATAFILE":
            return fields, pos
    raise ReadError(path, WHAT, "the header has no ElementDataFile line (not MetaImage?)")


def _numbers(fields, key, n, path, default=None, cast=float):
    if key not in fields:
        if default is None:
            raise ReadError(path, WHAT, f"the header lacks {key}")
        return list(default)
    try:
        vals = [cast(v) for v in fields[key].split()]
    except (ValueError, OverflowError):
        raise ReadError(path, WHAT, f"bad {key} = {fields[key][:80]!r}") from None
    if len(vals) < n:
        raise ReadError(path, WHAT, f"{key} needs {n} values, got {fields[key][:80]!r}")
    return vals[:n]


def _direction(fields, path):
    """RAS direction (columns: world directions of i, j, k) or None when not given.

    MetaImage (ITK) stores LPS; each group of three TransformMatrix numbers is the world
    direction of one index axis.
    """
    key = next((k for k in ("TRANSFORMMATRIX", "ROTATION", "ORIENTATION") if k in fields), None)
    if key is None:
        return None
    ndims = len(fields["DIMSIZE"].split())
    vals = _numbers(fields, key, ndims * ndims, path)
    m = np.asarray(vals, dtype=np.float64).reshape(ndims, ndims)[:3, :3].T  # rows -> columns
    _, unit = split_axes(path, WHAT, m)
    return LPS_TO_RAS @ unit


def open_metaimage(path, dataset=None, allow_external=False, **_):
    path = os.fspath(path)
    fields, local_offset = read_header(path)
    ndims = int(_numbers(fields, "NDIMS", 1, path, cast=int)[0])
    if ndims not in (3, 4):
        raise ReadError(path, WHAT, f"NDims = {ndims}; only 3D and 4D images are supported")
    dims = _numbers(fields, "DIMSIZE", ndims, path, cast=int)
    check_dims(path, WHAT, dims)
    etype = fields.get("ELEMENTTYPE", "").upper()
    if etype not in MET_TYPES:
        raise ReadError(
            path,
            WHAT,
            f"unsupported ElementType {etype[:40]!r} (supported: {', '.join(MET_TYPES)})",
        )
    channels = _numbers(fields, "ELEMENTNUMBEROFCHANNELS", 1, path, default=(1,), cast=int)[0]
    if channels != 1:
        raise ReadError(path, WHAT, f"{channels} channels; only scalar images are supported")
    msb = fields.get("BINARYDATABYTEORDERMSB", fields.get("ELEMENTBYTEORDERMSB", "False"))
    dtype = np.dtype(MET_TYPES[etype]).newbyteorder(">" if msb.lower() in _TRUE else "<")
    key = "ELEMENTSPACING" if "ELEMENTSPACING" in fields else "ELEMENTSIZE"
    spacing = geometry_vector(
        path, WHAT, key, _numbers(fields, key, 3, path, default=(1.0, 1.0, 1.0)), positive=True
    )
    okey = next((k for k in ("OFFSET", "POSITION", "ORIGIN") if k in fields), "OFFSET")
    origin = geometry_vector(path, WHAT, okey, _numbers(fields, okey, 3, path, (0.0, 0.0, 0.0)))
    direction = _direction(fields, path)
    if direction is not None:  # without one, the grid stays in the file's own frame
        origin = tuple(LPS_TO_RAS @ np.asarray(origin))
    header_size = _numbers(fields, "HEADERSIZE", 1, path, default=(0,), cast=int)[0]
    if header_size < -1:
        raise ReadError(path, WHAT, f"HeaderSize = {header_size}; it must be >= 0 (or -1)")

    datafile = fields["ELEMENTDATAFILE"]
    if datafile.upper() == "LOCAL":
        datapath, offset = path, local_offset
    elif datafile.upper().startswith("LIST") or "%" in datafile:
        raise ReadError(
            path,
            WHAT,
            f"ElementDataFile {datafile[:80]!r} (slice lists) is not supported; "
            "use read_sequence on the slice files",
        )
    else:
        datapath = os.path.join(os.path.dirname(path), datafile)
        offset = 0
        if not inside_any(datapath, allowed_folders(path, allow_external)):
            raise ReadError(
                path,
                WHAT,
                f"ElementDataFile {datafile!r} lies outside the header's folder; pass "
                "allow_external=True (anywhere) or allow_external='/a/folder' if that is "
                "intended",
            )
        # before it is opened: a FIFO would block, a device never end, and the header
        # itself would be read as voxels (LOCAL says that)
        check_regular_file(path, WHAT, datapath)
        check_not_itself(path, WHAT, datapath)
    count = int(np.prod([int(d) for d in dims], dtype=object))
    nbytes = nbytes_of(dims, dtype)
    shape = tuple(dims[::-1])  # (t,) z, y, x
    have = os.path.getsize(datapath)
    compressed = fields.get("COMPRESSEDDATA", "False").lower() in _TRUE
    if header_size > have - offset:
        raise ReadError(
            path,
            WHAT,
            f"HeaderSize = {header_size} lies beyond the end of the {have - offset}-byte "
            f"data in {datapath!r}",
        )
    start = offset + max(header_size, 0)
    if compressed:
        if header_size == -1:
            raise ReadError(path, WHAT, "HeaderSize = -1 with CompressedData is ambiguous")
        check_compressed_size(path, WHAT, nbytes, have - start)
        reserve(path, WHAT, {"compressed data": have - start})
        with open(datapath, "rb") as f:
            f.seek(start)
            comp = f.read()
        buf = inflate(path, WHAT, comp, nbytes)
        arr = np.frombuffer(buf, dtype=dtype, count=count).reshape(shape)
    else:
        if header_size == -1:  # data at the end of the file
            start = max(have - nbytes, offset)
        payload = have - start
        if payload != nbytes:
            problem = "truncated" if payload < nbytes else "larger than the header declares"
            raise ReadError(
                path,
                WHAT,
                f"data in {datapath!r} are {problem}: {max(payload, 0)} bytes, the header "
                f"({' x '.join(map(str, dims))} {etype}) needs {nbytes}",
            )
        arr = np.memmap(datapath, dtype=dtype, mode="r", offset=start, shape=shape)
    return array_source(
        path, WHAT, arr, time_axis=0, spacing=spacing, origin=origin, direction=direction
    )
