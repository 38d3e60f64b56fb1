"""Volume file readers: ``read_volume``, ``read_sequence``, ``probe``.

Formats (by extension; folders by content):

=================  ==========================  ==============================
format             extensions                  needs
=================  ==========================  ==============================
NIfTI              .nii .nii.gz                nibabel   (lfdvr[nifti])
NRRD               .nrrd .nhdr                 pynrrd    (lfdvr[nrrd])
MetaImage          .mhd (+ raw) .mha           -
HDF5               .h5 .hdf5 .hdf              h5py      (lfdvr[hdf5])
Zarr               .zarr (folder)              zarr      (lfdvr[zarr])
TIFF stack         .tif .tiff                  tifffile  (lfdvr[tiff])
VTK image data     .vti                        -
NumPy              .npy .npz                   -
DICOM series       a folder of slices, .dcm    pydicom   (lfdvr[dicom])
=================  ==========================  ==============================

Inputs: a file, a 4D file, a glob (``"frames/*.nrrd"``), a printf pattern
(``"step_%03d.nrrd"``), a list of paths, or a folder: a Zarr store, a DICOM series
(only when the folder holds DICOM files), or a folder of files of one format (a
sequence, in natural order). ``dataset=`` picks an array in HDF5/Zarr/.npz/VTI files
and a series (SeriesInstanceUID) in a DICOM folder; it is refused for formats that hold
one array.

Arrays are returned as :class:`lfdvr._volume.Volume` in our (z, y, x) order with spacing
and origin in (x, y, z) world units and ``direction`` (3x3, columns: the world
directions of the index axes) in RAS world space; voxel ``[k, j, i]`` sits at
``origin + direction @ ((i, j, k) * spacing)``. Orientation is read from NIfTI affines,
NRRD space directions, MetaImage TransformMatrix, DICOM ImageOrientationPatient and
VTI Direction; LPS formats (DICOM, MetaImage, NRRD in LPS) are turned to RAS by negating
x and y. 4D files are time series: NIfTI and MetaImage store (x, y, z, t) (time last on
disk), HDF5/Zarr/NumPy/TIFF arrays are read as (t, z, y, x).

A file that cannot be read raises :class:`ReadError` (a ``ValueError``) naming the file,
the format and the problem: declared sizes are checked against what is there before
anything is read, compressed data are inflated to the declared size and no further,
and spacing, rescale values and orientations are checked, never patched. See
docs/readers.md.
"""

from __future__ import annotations

import glob as _glob
import os
import re
from collections.abc import Iterator

import numpy as np

from ..._volume import Volume
from ._common import ReadError, Source, check_regular_file

_FORMATS = [
    # (format name, extensions, opener module, opener function)
    ("nifti", (".nii", ".nii.gz"), "nifti", "open_nifti"),
    ("nrrd", (".nrrd", ".nhdr"), "nrrd", "open_nrrd"),
    ("metaimage", (".mhd", ".mha"), "metaimage", "open_metaimage"),
    ("hdf5", (".h5", ".hdf5", ".hdf", ".he5"), "hdf5", "open_hdf5"),
    ("zarr", (".zarr",), "zarr", "open_zarr"),
    ("tiff", (".tif", ".tiff"), "tiff", "open_tiff"),
    ("vti", (".vti",), "vti", "open_vti"),
    ("npy", (".npy",), "npy", "open_npy"),
    ("npz", (".npz",), "npy", "open_npz"),
    ("dicom", (".dcm", ".dicom", ".ima"), "dicom", "open_dicom"),
]

SUPPORTED = {name: exts for name, exts, _, _ in _FORMATS}


def supported_formats() -> str:
    items = [
        f"{name} ({' '.join(exts)}{', or a folder of slices' if name == 'dicom' else ''})"
        for name, exts, _, _ in _FORMATS
    ]
    return ", ".join(items)


_DATASET_FORMATS = ("hdf5", "zarr", "npz", "vti", "dicom")
_OPTIONS = ("allow_external", "allow_missing_chunks")
_NOT_DATA = (
    ".txt",
    ".md",
    ".json",
    ".xml",
    ".csv",
    ".html",
    ".pdf",
    ".png",
    ".jpg",
    ".raw",
    ".zraw",
    ".gz",
    ".log",
    ".ini",
    ".py",
)


def _by_extension(p: str):
    low = p.lower().rstrip("/\\")
    for name, exts, _, _ in _FORMATS:
        if any(low.endswith(e) for e in exts):
            return name
    return None


def _is_dicom_file(p: str) -> bool:
    if os.path.splitext(p)[1].lower() in (".dcm", ".dicom", ".ima"):
        return True
    try:
        with open(p, "rb") as f:
            head = f.read(132)
    except OSError:
        return False
    return head[128:132] == b"DICM"


def _folder_files(folder: str) -> tuple[str, list[str]]:
    """What a folder is: ("zarr", [folder]), ("dicom", [folder]) or (format, its files)."""
    markers = (".zarray", ".zgroup", "zarr.json")
    if any(os.path.exists(os.path.join(folder, m)) for m in markers):
        return "zarr", [folder]
    names = sorted((n for n in os.listdir(folder) if not n.startswith(".")), key=_natural_key)
    paths = [os.path.join(folder, n) for n in names]
    files = [p for p in paths if os.path.isfile(p)]
    if any(_is_dicom_file(p) for p in files):
        return "dicom", [folder]
    found: dict[str, list[str]] = {}
    for p in paths:
        fmt = _by_extension(p)
        if fmt is not None and (os.path.isfile(p) or fmt == "zarr"):
            found.setdefault(fmt, []).append(p)
    if len(found) > 1:
        raise ValueError(
            f"folder {folder!r} holds files of several formats "
            f"({', '.join(f'{len(v)} {k}' for k, v in sorted(found.items()))}); "
            "pass a pattern such as 'folder/*.nrrd'"
        )
    if found:
        ((fmt, members),) = found.items()
        return fmt, members
    # no known extension: slices without a DICOM preamble are still DICOM to pydicom
    return "dicom", [folder]


def detect_format(path) -> str:
    """The format name of ``path``: by extension; a folder by its content (a Zarr store,
    a DICOM series when it holds DICOM files, else the format of the files it holds)."""
    p = os.fspath(path)
    fmt = _by_extension(p)
    if fmt is not None:
        return fmt
    if os.path.isdir(p):
        return _folder_files(p)[0]
    raise ValueError(f"unknown volume format for {p!r}; supported: {supported_formats()}")


def _check_options(options):
    unknown = set(options) - set(_OPTIONS)
    if unknown:
        raise TypeError(f"unknown reader option(s) {sorted(unknown)}; known: {list(_OPTIONS)}")


def open_source(path, *, dataset=None, format=None, **options) -> Source:
    """Open one file (or Zarr store, or DICOM folder) as a lazy :class:`Source`.

    ``format`` overrides the extension. ``options``: ``allow_external`` lets a file make
    the reader open other files: HDF5 external links, virtual datasets and external raw
    storage are followed only with ``allow_external=True`` (inside the HDF5 file's folder)
    or a folder (inside that folder); MetaImage and detached NRRD data files may lie
    outside the header's folder with ``True`` (anywhere) or a folder (that one).
    ``allow_missing_chunks=True`` reads absent Zarr chunks and unwritten HDF5 chunks as the
    fill value.
    """
    import importlib

    _check_options(options)
    p = os.fspath(path)
    if not os.path.exists(p):
        raise FileNotFoundError(f"no such file or folder: {p!r}")
    fmt = format or detect_format(p)
    entry = next((e for e in _FORMATS if e[0] == fmt), None)
    if entry is None:
        raise ValueError(f"unknown format {fmt!r}; supported: {supported_formats()}")
    _, _, module, fn = entry
    if dataset is not None and fmt not in _DATASET_FORMATS:
        raise ValueError(
            f"{p!r} is a {fmt} file, which holds one array: dataset={dataset!r} does not "
            f"apply (dataset= picks an array in {', '.join(_DATASET_FORMATS)} files)"
        )
    mod = importlib.import_module(f".{module}", __name__)
    if not os.path.isdir(p):  # a FIFO would block the first open, a device never end
        what = getattr(mod, "WHAT", {"npy": "NumPy .npy", "npz": "NumPy .npz"}.get(fmt, fmt))
        check_regular_file(p, what, p)
    return getattr(mod, fn)(p, dataset=dataset, **options)


def _steps(files, dataset, format, options) -> Iterator[tuple[Source, int | None]]:
    for f in files:
        src = open_source(f, dataset=dataset, format=format, **options)
        try:
            if src.nframes is None:
                yield src, None
            else:
                for t in range(src.nframes):
                    yield src, t
        finally:
            src.close()


def read_volume(path, *, dataset=None, time=None, format=None, **options) -> Volume:
    """Read one 3D volume.

    ``path``: a file, a folder or a pattern (as for :func:`read_sequence`; a sequence gives
    its step ``time``). ``dataset``: the array inside a container (HDF5/Zarr path, .npz key,
    VTI array name, DICOM SeriesInstanceUID). ``time``: the step of a 4D file or sequence
    (default: the first; negative counts from the end). ``format``: force a format name
    (see ``SUPPORTED``). ``options``: see :func:`open_source`.
    """
    _check_options(options)
    files = input_files(path, format=format)
    if len(files) == 1:
        src = open_source(files[0], dataset=dataset, format=format, **options)
        try:
            if src.nframes is None:
                if time not in (None, 0, -1):
                    raise ValueError(f"{src.path!r} is a 3D volume; it has no time step {time}")
                return src.volume(None)
            t = _step_index(time, src.nframes, src.path)
            return src.volume(t)
        finally:
            src.close()
    t = _step_index(time, len(files), f"{path!r} ({len(files)} files)")
    return read_volume(files[t], dataset=dataset, format=format, **options)


def _step_index(time, n, what):
    t = 0 if time is None else int(time)
    if t < 0:
        t += n
    if not 0 <= t < n:
        raise ValueError(f"{what} has {n} time steps; time={time} is out of range")
    return t


def probe(path, *, dataset=None, format=None, **options) -> dict:
    """What a file, folder or pattern holds, without reading the voxels.

    Keys: ``format``, ``shape`` (per step, (z, y, x)), ``nframes`` (None: one 3D volume;
    for a sequence of files, the number of steps, counting the first file's frames per
    file), ``files``, ``dtype``, ``spacing``, ``origin``, ``direction`` (3x3, RAS),
    ``oriented`` and ``frame_time`` (seconds between steps where the file says, else None).
    """
    _check_options(options)
    files = input_files(path, format=format)
    src = open_source(files[0], dataset=dataset, format=format, **options)
    try:
        nframes = src.nframes
        if len(files) > 1:
            nframes = len(files) * (src.nframes or 1)
        direction = np.eye(3) if src.direction is None else np.asarray(src.direction)
        return {
            "format": src.format,
            "shape": tuple(src.shape),
            "nframes": nframes,
            "files": len(files),
            "dtype": src.dtype,
            "spacing": tuple(float(s) for s in src.spacing[:3]),
            "origin": tuple(float(o) for o in src.origin[:3]),
            "direction": direction.tolist(),
            "oriented": bool(src.oriented),
            "frame_time": src.frame_time,
        }
    finally:
        src.close()


def _natural_key(s):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", s)]


_PRINTF = re.compile(r"%(0?\d*)d")


def expand_pattern(pattern) -> list[str]:
    """The files of a glob (``frames/*.nrrd``, natural order) or printf pattern
    (``frame_%03d.mhd``, counting up from 0 or 1 until a number is missing)."""
    p = os.fspath(pattern)
    if _PRINTF.search(p) and not os.path.exists(p):
        try:
            p % 0
        except (TypeError, ValueError):
            raise ValueError(f"{p!r} is not a printf pattern with one %d") from None
        start = next((s for s in (0, 1) if os.path.exists(p % s)), None)
        if start is None:
            raise FileNotFoundError(f"no file matches {p!r} (tried {p % 0!r} and {p % 1!r})")
        out, i = [], start
        while os.path.exists(p % i):
            out.append(p % i)
            i += 1
        return out
    if any(c in p for c in "*?[") and not os.path.exists(p):
        files = sorted(_glob.glob(p), key=_natural_key)
        if not files:
            raise FileNotFoundError(f"no file matches {p!r}")
        return files
    return [p]


def input_files(path_or_pattern, *, format=None) -> list[str]:
    """The files of an input, in step order: a list of paths, a glob, a printf pattern,
    a folder of files (a Zarr store or a DICOM series is one input), or one file."""
    if isinstance(path_or_pattern, (list, tuple)):
        files = [os.fspath(f) for f in path_or_pattern]
        if not files:
            raise ValueError("the list of files is empty")
    else:
        files = expand_pattern(path_or_pattern)
    if len(files) == 1 and os.path.isdir(files[0]) and format is None:
        kind, members = _folder_files(files[0])
        files = members
        if not files:
            raise ValueError(f"folder {path_or_pattern!r} holds no volume files")
    for f in files:
        if not os.path.exists(f):
            raise FileNotFoundError(f"no such file or folder: {f!r}")
        if format is None:
            detect_format(f)  # unknown extensions fail now, not mid-stream
    return files


def read_sequence(path_or_pattern, *, dataset=None, format=None, **options) -> Iterator[Volume]:
    """Iterate over the time steps of a 4D file, or over a sequence of files.

    ``path_or_pattern``: one file (4D: each frame; 3D: the one volume), a glob
    (``"frames/*.nrrd"``), a printf pattern (``"frame_%03d.mhd"``), a folder (a DICOM
    series, a Zarr store, or a folder of files of one format, in natural order), or a
    list of paths. Missing files are reported at once; frames are read lazily.
    """
    _check_options(options)
    files = input_files(path_or_pattern, format=format)
    return (src.volume(t) for src, t in _steps(files, dataset, format, options))


__all__ = [
    "SUPPORTED",
    "Source",
    "detect_format",
    "ReadError",
    "expand_pattern",
    "input_files",
    "open_source",
    "probe",
    "read_sequence",
    "read_volume",
    "supported_formats",
]
