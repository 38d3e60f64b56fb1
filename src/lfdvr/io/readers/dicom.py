"""DICOM through pydicom: a folder of single-frame slices (one series), or one
multi-frame file (Enhanced CT/MR functional groups, RT dose, plain multi-frame).

Slices are grouped by SeriesInstanceUID (``dataset=`` picks one; a folder holding several
is refused with the list of series) and sorted along the slice normal
(ImageOrientationPatient row x column) by ImagePositionPatient. Geometry: spacing x, y
from PixelSpacing (row spacing is y), z from the positions; direction from
ImageOrientationPatient; origin from the first slice's position. DICOM's world is LPS:
direction and origin are turned to RAS (x and y negated). Multi-frame files take the
same from their shared / per-frame functional groups; RT dose from
GridFrameOffsetVector. RescaleSlope/RescaleIntercept (and DoseGridScaling) are applied;
integer data with an integer rescale stay integers.

Refused, with one error that says why: slices of different orientations, irregular slice
gaps (the gaps are listed; lfdvr does not resample), several images at one position (a
time series in one series), a tilted (sheared) stack, colour pixel data (RGB, YBR,
palette), unreadable slices (the file is named), non-finite rescale values, pixel data
shorter than Rows x Columns x NumberOfFrames declare (checked before anything is
allocated; what decoding costs is asked of the memory guard first), and pixel data whose
codec is not installed (the package to install is named).
"""

from __future__ import annotations

import os
import warnings

import numpy as np

from ._common import LPS_TO_RAS, ReadError, array_source, require, reserve, wrap_errors

WHAT = "DICOM"
_SKIP_EXT = (
    ".txt",
    ".md",
    ".json",
    ".xml",
    ".csv",
    ".html",
    ".htm",
    ".pdf",
    ".png",
    ".jpg",
    ".jpeg",
    ".log",
    ".ini",
    ".py",
    ".zip",
    ".nii",
    ".gz",
    ".bak",
)

#: Transfer syntax UID prefix -> (codec name, packages that decode it with pydicom).
_CODECS = {
    "1.2.840.10008.1.2.4.5": ("JPEG", "pylibjpeg pylibjpeg-libjpeg"),
    "1.2.840.10008.1.2.4.7": ("JPEG Lossless", "pylibjpeg pylibjpeg-libjpeg"),
    "1.2.840.10008.1.2.4.8": ("JPEG-LS", "pylibjpeg pylibjpeg-libjpeg (or pyjpegls)"),
    "1.2.840.10008.1.2.4.9": ("JPEG 2000", "pylibjpeg pylibjpeg-openjpeg"),
    "1.2.840.10008.1.2.4.20": ("HTJ2K", "pylibjpeg pylibjpeg-openjpeg"),
    "1.2.840.10008.1.2.5": ("RLE Lossless", "pylibjpeg pylibjpeg-rle"),
}


def _fail(where, problem):
    raise ReadError(where, WHAT, problem)


def _floats(where, name, value, n):
    try:
        v = [float(x) for x in value]
    except (TypeError, ValueError):
        _fail(where, f"{name} is not numeric: {value!r}")
    if len(v) != n or not all(np.isfinite(v)):
        _fail(where, f"{name} must be {n} finite numbers, got {v}")
    return v


def _pixel_spacing(where, ps):
    if ps is None:
        return 1.0, 1.0
    row, col = _floats(where, "PixelSpacing", ps, 2)
    if row <= 0 or col <= 0:
        _fail(where, f"PixelSpacing must be > 0, got {[row, col]}")
    return col, row  # (x = column spacing, y = row spacing)


def _check_grayscale(where, ds):
    spp = int(getattr(ds, "SamplesPerPixel", 1) or 1)
    pi = str(getattr(ds, "PhotometricInterpretation", "MONOCHROME2")).strip().upper()
    if spp != 1 or not pi.startswith("MONOCHROME"):
        _fail(
            where,
            f"colour pixel data ({pi}, {spp} samples per pixel); lfdvr renders scalar "
            "volumes: convert it to one grey channel first",
        )


def _rescale_values(where, item):
    """(slope, intercept) from a dataset or functional-group item, checked finite."""
    slope = getattr(item, "RescaleSlope", None)
    inter = getattr(item, "RescaleIntercept", None)
    try:
        slope = 1.0 if slope in (None, "") else float(slope)
        inter = 0.0 if inter in (None, "") else float(inter)
    except (TypeError, ValueError):
        _fail(where, f"RescaleSlope/Intercept are not numbers: {slope!r}, {inter!r}")
    if not (np.isfinite(slope) and np.isfinite(inter)) or slope == 0:
        _fail(where, f"RescaleSlope = {slope}, RescaleIntercept = {inter}: need finite, slope != 0")
    return slope, inter


def _rescale(where, arr, slope, inter):
    """Apply a rescale; integers stay integers when the rescale and the result allow."""
    if slope == 1.0 and inter == 0.0:
        return arr
    lo, hi = (float(arr.min()), float(arr.max())) if arr.size else (0.0, 0.0)
    ends = [lo * slope + inter, hi * slope + inter]
    if not all(np.isfinite(e) and abs(e) < 3.4e38 for e in ends):
        _fail(where, f"RescaleSlope = {slope}, RescaleIntercept = {inter} give values {ends}")
    if arr.dtype.kind in "iu" and slope.is_integer() and inter.is_integer():
        for dt in (np.int16, np.uint16, np.int32):
            info = np.iinfo(dt)
            if info.min <= min(ends) and max(ends) <= info.max:
                return (arr.astype(np.int64) * int(slope) + int(inter)).astype(dt)
    return arr.astype(np.float32) * np.float32(slope) + np.float32(inter)


_PIXEL_ELEMENTS = ("PixelData", "FloatPixelData", "DoubleFloatPixelData")
_ITEM, _END = b"\xfe\xff\x00\xe0", b"\xfe\xff\xdd\xe0"


def _fragments(buf: bytes) -> int:
    """Fragments of encapsulated pixel data (the items after the offset table): one pass
    over the item headers, as many steps as there are items in the file."""
    pos, items = 0, 0
    while pos + 8 <= len(buf) and buf[pos : pos + 4] == _ITEM:
        pos += 8 + int.from_bytes(buf[pos + 4 : pos + 8], "little")
        items += 1
    return max(items - 1, 0)


def _check_pixel_bytes(where, ds, nframes):
    """The pixel data the header declares against what the file holds, before anything
    is allocated for them, and what decoding them costs against the memory guard.

    Uncompressed data must hold every byte (a ~400-byte file declaring 10^9 frames is
    refused here); compressed data need at least one fragment per frame.
    """
    try:
        rows, cols = int(ds.Rows), int(ds.Columns)
        spp = int(getattr(ds, "SamplesPerPixel", 1) or 1)
        bits = int(getattr(ds, "BitsAllocated", 8) or 8)
    except (TypeError, ValueError, AttributeError) as e:
        _fail(where, f"Rows/Columns/BitsAllocated are not numbers: {e}")
    if min(rows, cols, nframes, spp, bits) < 1:
        _fail(where, f"declares {nframes} frames of {rows} x {cols} pixels, {bits} bits")
    elem = next((k for k in _PIXEL_ELEMENTS if k in ds), None)
    if elem is None:
        _fail(where, "no pixel data")
    value = ds[elem].value or b""
    voxels = rows * cols * nframes * spp
    need = (voxels * bits + 7) // 8
    what = f"NumberOfFrames = {nframes} of {rows} x {cols} pixels, {bits} bits"
    if ds[elem].is_undefined_length:  # encapsulated (compressed) frames
        nfrag = _fragments(value)
        if nframes > nfrag:
            _fail(where, f"{what} in {nfrag} compressed fragments: at least one per frame")
    elif len(value) < need:
        _fail(
            where,
            f"{what} needs {need} bytes of pixel data; the file holds {len(value)} bytes "
            "(truncated, or NumberOfFrames / Rows / Columns lie)",
        )
    size = max(bits // 8, 1)
    reserve(
        where,
        WHAT,
        {"pixels": voxels * size, "sorted copy": voxels * size, "rescaled": voxels * 4},
        f"the file declares {what}",
    )


def _pixels(where, ds):
    """ds.pixel_array, with a missing codec named as such."""
    _check_pixel_bytes(where, ds, int(getattr(ds, "NumberOfFrames", 1) or 1))
    tsyntax = str(getattr(getattr(ds, "file_meta", None), "TransferSyntaxUID", ""))
    try:
        with wrap_errors(where, WHAT):
            return ds.pixel_array
    except ReadError as e:
        codec = next((v for k, v in _CODECS.items() if tsyntax.startswith(k)), None)
        text = str(e).lower()
        if codec and any(
            w in text
            for w in (
                "plugin",
                "missing",
                "dependenc",
                "install",
                "decoder",
                "handler",
                "not supported",
            )
        ):
            raise ReadError(
                where,
                WHAT,
                f"its pixel data are {codec[0]}-compressed (transfer syntax {tsyntax}) and no "
                f"decoder is installed: pip install {codec[1]}",
            ) from None
        raise


def _looks_like_text(path) -> bool:
    try:
        with open(path, "rb") as f:
            head = f.read(512)
    except OSError:
        return False
    return bool(head) and b"\x00" not in head


def _stack(where, iop, positions, names, fallback_sz):
    """Sort planes along the slice normal and check the stack is a regular grid.

    Returns (order, sz, origin LPS, direction LPS or None).
    """
    n = len(positions)
    if iop is None or any(p is None for p in positions):
        return list(range(n)), fallback_sz, (0.0, 0.0, 0.0), None
    row = np.asarray(iop[:3], dtype=np.float64)
    col = np.asarray(iop[3:], dtype=np.float64)
    normal = np.cross(row, col)
    if (
        abs(np.linalg.norm(row) - 1) > 1e-3
        or abs(np.linalg.norm(col) - 1) > 1e-3
        or abs(np.dot(row, col)) > 1e-3
    ):
        _fail(where, f"ImageOrientationPatient {list(iop)} is not two orthonormal vectors")
    pos = np.asarray(positions, dtype=np.float64)
    dist = pos @ normal
    order = [int(i) for i in np.argsort(dist, kind="stable")]
    origin = tuple(float(v) for v in pos[order[0]])
    d = np.diff(dist[order])
    if n < 2:
        return order, fallback_sz, origin, np.column_stack([row, col, normal])
    small = float(np.max(np.abs(dist))) * 1e-9 + 1e-6
    if np.any(d <= small):
        i = int(np.argmax(d <= small))
        _fail(
            where,
            f"several images at one position ({names[order[i]]} and {names[order[i + 1]]} "
            f"at {dist[order[i]]:.4g} mm along the normal): a time series or repeated "
            "acquisition in one series is not supported; split it into one series per step",
        )
    sz = float(np.median(d))
    tol = max(0.01 * sz, 1e-3)
    if np.any(np.abs(d - sz) > tol):
        gaps, counts = np.unique(np.round(d, 3), return_counts=True)
        listed = ", ".join(f"{g:g} mm x{c}" for g, c in zip(gaps, counts))
        _fail(
            where,
            f"irregular slice gaps ({listed}); lfdvr reads only regular grids and does not "
            "resample: resample the series to one gap, or read the regular part as its own "
            "series",
        )
    step = (pos[order[-1]] - pos[order[0]]) / (n - 1)
    if np.linalg.norm(step - sz * normal) > 1e-3 * sz + 1e-4:
        _fail(
            where,
            "the slices are offset sideways along the stack (gantry tilt: a sheared grid); "
            "resample the series to an orthogonal grid first",
        )
    return order, sz, origin, np.column_stack([row, col, normal])


def _z_fallback(ds):
    for key in ("SpacingBetweenSlices", "SliceThickness"):
        v = getattr(ds, key, None)
        if v not in (None, ""):
            try:
                v = float(v)
            except (TypeError, ValueError):
                continue
            if np.isfinite(v) and v > 0:
                return v
    return 1.0


def _source(where, vol, sx, sy, sz, origin, direction, frame_time=None):
    if direction is None:
        return array_source(where, WHAT, vol, spacing=(sx, sy, sz), frame_time=frame_time)
    return array_source(
        where,
        WHAT,
        vol,
        spacing=(sx, sy, sz),
        origin=tuple(LPS_TO_RAS @ np.asarray(origin)),
        direction=LPS_TO_RAS @ direction,
        frame_time=frame_time,
    )


def _item(seq_owner, name):
    seq = getattr(seq_owner, name, None)
    return seq[0] if seq else None


def _open_multiframe(path, ds):
    """One file with NumberOfFrames > 1: Enhanced functional groups, RT dose or plain."""
    _check_grayscale(path, ds)
    nframes = int(ds.NumberOfFrames)
    _check_pixel_bytes(path, ds, nframes)  # before any per-frame work
    shared = _item(ds, "SharedFunctionalGroupsSequence")
    per = getattr(ds, "PerFrameFunctionalGroupsSequence", None) or []
    if per and len(per) != nframes:
        _fail(path, f"{len(per)} per-frame functional groups for {nframes} frames")

    def group(name, i):
        """The functional-group item `name` of frame i (per-frame wins over shared)."""
        if per:
            it = _item(per[i], name)
            if it is not None:
                return it
        return _item(shared, name) if shared is not None else None

    measures = group("PixelMeasuresSequence", 0)
    sx, sy = _pixel_spacing(path, getattr(measures or ds, "PixelSpacing", None))
    fallback = _z_fallback(measures) if measures is not None else _z_fallback(ds)
    names = [f"frame {i}" for i in range(nframes)]
    slopes = []
    if per or shared is not None:  # Enhanced: orientation and positions per frame
        iops = [
            getattr(group("PlaneOrientationSequence", i), "ImageOrientationPatient", None)
            for i in range(nframes)
        ]
        if iops[0] is not None:
            first = _floats(path, "ImageOrientationPatient", iops[0], 6)
            for i, o in enumerate(iops):
                if (
                    o is None
                    or np.abs(
                        np.subtract(_floats(path, "ImageOrientationPatient", o, 6), first)
                    ).max()
                    > 1e-4
                ):
                    _fail(
                        path,
                        f"frames of different orientations (frame 0 and frame {i}); "
                        "split them into one volume per orientation",
                    )
        positions = []
        for i in range(nframes):
            pp = getattr(group("PlanePositionSequence", i), "ImagePositionPatient", None)
            positions.append(None if pp is None else _floats(path, "ImagePositionPatient", pp, 3))
        iop = None if iops[0] is None else _floats(path, "ImageOrientationPatient", iops[0], 6)
        for i in range(nframes):
            t = group("PixelValueTransformationSequence", i)
            slopes.append(_rescale_values(f"{path} ({names[i]})", t if t is not None else ds))
    else:
        iop = getattr(ds, "ImageOrientationPatient", None)
        ipp = getattr(ds, "ImagePositionPatient", None)
        offsets = getattr(ds, "GridFrameOffsetVector", None)
        iop = None if iop is None else _floats(path, "ImageOrientationPatient", iop, 6)
        ipp = None if ipp is None else _floats(path, "ImagePositionPatient", ipp, 3)
        if offsets is not None and iop is not None and ipp is not None:  # RT dose
            offsets = _floats(path, "GridFrameOffsetVector", offsets, nframes)
            normal = np.cross(iop[:3], iop[3:])
            positions = [list(np.asarray(ipp) + o * normal) for o in offsets]
        else:
            positions = [None] * nframes
            if ipp is not None and iop is not None:
                positions = None  # plain multi-frame: regular stack from the first position
        slopes = [_rescale_values(path, ds)] * nframes
    arr = _pixels(path, ds)
    if arr.ndim != 3 or arr.shape[0] != nframes:
        _fail(path, f"pixel data of shape {arr.shape} for {nframes} frames")
    if positions is None:
        order, sz, origin = list(range(nframes)), fallback, tuple(ipp)
        direction = np.column_stack([iop[:3], iop[3:], np.cross(iop[:3], iop[3:])])
    else:
        order, sz, origin, direction = _stack(path, iop, positions, names, fallback)
    scale = float(getattr(ds, "DoseGridScaling", 1.0) or 1.0)
    if not np.isfinite(scale) or scale <= 0:
        _fail(path, f"DoseGridScaling = {scale} must be finite and > 0")
    if len({s for s in slopes}) == 1:
        vol = _rescale(path, arr[order], slopes[0][0] * scale, slopes[0][1] * scale)
    else:
        vol = np.stack(
            [
                _rescale(path, arr[i], s * scale, b * scale)
                for i, (s, b) in ((i, slopes[i]) for i in order)
            ]
        ).astype(np.float32)
    ft = getattr(ds, "FrameTime", None)
    frame_time = float(ft) / 1000.0 if ft not in (None, "") and float(ft) > 0 else None
    return _source(path, vol, sx, sy, sz, origin, direction, frame_time)


def _scan(pydicom, folder, strict=True):
    """{series uid: [(file, header dataset)]} of the image slices in a folder.

    `strict` (a folder was given): a file that looks like DICOM but cannot be read is
    refused, naming it, rather than silently dropped. Not strict (one slice was given, its
    series is gathered from its folder): such files are skipped, since they cannot be
    told to belong to the series; a dropped inner slice still shows as an irregular gap.
    """
    series = {}
    for name in sorted(os.listdir(folder)):
        f = os.path.join(folder, name)
        if name.startswith(".") or not os.path.isfile(f):
            continue
        if os.path.splitext(name)[1].lower() in _SKIP_EXT or _looks_like_text(f):
            continue
        try:
            ds = pydicom.dcmread(f, stop_before_pixels=True)
            for _ in ds.iterall():  # decode every element now: bad values name this file
                pass
        except Exception as e:  # noqa: BLE001  (pydicom raises many types on bad files)
            if not strict:
                continue
            _fail(
                f,
                f"not a readable DICOM file (empty, truncated or corrupt: "
                f"{type(e).__name__}: {e}); remove it from the folder if it is not a slice",
            )
        if not hasattr(ds, "Rows"):
            sop = getattr(ds, "SOPClassUID", None) or getattr(
                getattr(ds, "file_meta", None), "MediaStorageSOPClassUID", None
            )
            is_image = sop is not None and "Image Storage" in str(getattr(sop, "name", ""))
            dicomdir = str(sop) == "1.2.840.10008.1.3.10"
            if strict and not dicomdir and (is_image or not hasattr(ds, "SeriesInstanceUID")):
                _fail(
                    f,
                    "a DICOM file without image rows or a series (truncated or corrupt?); "
                    "remove it from the folder if it is not a slice",
                )
            continue  # not an image (a DICOMDIR, a structured report...)
        series.setdefault(str(getattr(ds, "SeriesInstanceUID", "")), []).append((f, ds))
    return series


def _describe(series):
    return "; ".join(
        f"{uid} ({str(getattr(sl[0][1], 'SeriesDescription', '') or 'no description')!r}, "
        f"{len(sl)} slices)"
        for uid, sl in sorted(series.items())
    )


def open_dicom(path, dataset=None, **_):
    # pydicom warns of values that break the standard's rules but not the image (a
    # malformed UID or date): a line of its source per value would bury lfdvr's own.
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=UserWarning, module=r"pydicom(\.|$)")
        return _open_dicom(path, dataset)


def _open_dicom(path, dataset):
    pydicom = require("pydicom", "DICOM")
    path = os.fspath(path)
    if os.path.isfile(path):
        with wrap_errors(path, WHAT):
            ds = pydicom.dcmread(path)
            nframes = int(getattr(ds, "NumberOfFrames", 1) or 1)
        if nframes > 1:
            with wrap_errors(path, WHAT):
                return _open_multiframe(path, ds)
        folder = os.path.dirname(path) or "."
        dataset = dataset or str(getattr(ds, "SeriesInstanceUID", ""))
        strict = False
    else:
        folder, strict = path, True
    series = _scan(pydicom, folder, strict)
    if not series:
        _fail(folder, "no DICOM image slices found in the folder")
    if dataset is None:
        if len(series) > 1:
            _fail(
                folder,
                f"the folder holds {len(series)} DICOM series; pass dataset= (--dataset) one "
                f"of: {_describe(series)}",
            )
        dataset = next(iter(series))
    if str(dataset) not in series:
        _fail(folder, f"no DICOM series {dataset!r}; the folder holds: {_describe(series)}")
    slices = series[str(dataset)]
    if len(slices) == 1:
        f, ds = slices[0]
        _check_grayscale(f, ds)
        if int(getattr(ds, "NumberOfFrames", 1) or 1) > 1:
            with wrap_errors(f, WHAT):
                return _open_multiframe(f, pydicom.dcmread(f))
        _fail(folder, f"DICOM series {dataset!r} has only one slice ({f})")
    with wrap_errors(folder, WHAT):
        return _open_series(pydicom, folder, slices)


def _open_series(pydicom, folder, slices):
    first_file, first = slices[0]
    names = [os.path.basename(f) for f, _ in slices]
    for f, ds in slices:
        _check_grayscale(f, ds)
        if int(getattr(ds, "NumberOfFrames", 1) or 1) > 1:
            _fail(f, "a multi-frame file inside a series of slices; read it on its own")
    rows, cols = int(first.Rows), int(first.Columns)
    iop0 = getattr(first, "ImageOrientationPatient", None)
    iop = None if iop0 is None else _floats(first_file, "ImageOrientationPatient", iop0, 6)
    positions = []
    for f, ds in slices:
        o = getattr(ds, "ImageOrientationPatient", None)
        if (o is None) != (iop is None) or (
            o is not None
            and np.abs(np.subtract(_floats(f, "ImageOrientationPatient", o, 6), iop)).max() > 1e-4
        ):
            _fail(
                folder,
                f"slices of different orientations ({os.path.basename(first_file)}: {iop}, "
                f"{os.path.basename(f)}: {None if o is None else [float(v) for v in o]}); "
                "a volume needs one orientation: split the series (e.g. a localizer) by "
                "orientation",
            )
        ipp = getattr(ds, "ImagePositionPatient", None)
        positions.append(None if ipp is None else _floats(f, "ImagePositionPatient", ipp, 3))
        if (int(ds.Rows), int(ds.Columns)) != (rows, cols):
            _fail(f, f"slice is {int(ds.Rows)} x {int(ds.Columns)}, the series is {rows} x {cols}")
    if any(p is None for p in positions):
        inst = [int(getattr(ds, "InstanceNumber", 0) or 0) for _, ds in slices]
        order = [int(i) for i in np.argsort(inst, kind="stable")]
        sz, origin, direction = _z_fallback(first), (0.0, 0.0, 0.0), None
    else:
        order, sz, origin, direction = _stack(folder, iop, positions, names, _z_fallback(first))
    sx, sy = _pixel_spacing(first_file, getattr(first, "PixelSpacing", None))
    voxels = rows * cols * len(slices)
    reserve(
        folder,
        WHAT,
        {"slices": voxels * 4, "volume": voxels * 4},
        f"the series holds {len(slices)} slices of {rows} x {cols}",
    )
    planes = []
    for i in order:
        f = slices[i][0]
        with wrap_errors(f, WHAT):
            ds = pydicom.dcmread(f)
        a = _pixels(f, ds)
        if a.shape != (rows, cols):
            _fail(f, f"pixel data are {a.shape}, the series is {(rows, cols)}")
        slope, inter = _rescale_values(f, ds)
        planes.append(_rescale(f, a, slope, inter))
    dtype = np.result_type(*planes)
    vol = np.stack([p.astype(dtype, copy=False) for p in planes])
    return _source(folder, vol, sx, sy, sz, origin, direction)
