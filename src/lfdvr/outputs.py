"""What `lfdvr render` and `lfdvr demo` write: file names taken from the input, the
outputs of a run listed before anything is read or rendered (so that an existing file
is refused up front, not half-way), and a video's frame rate from the file's frame time.

Names: ``{stem}{_step}{suffix}``, where the stem is the input's name without its
extension (``scan`` for ``scan.nii.gz``, the folder's name for a DICOM series or a glob
of files in one folder, the scene's name for ``--scene``), ``_0003`` numbers the steps
when there is more than one, and the suffix is the format's (``_qs8x6a0.75.png`` a quilt,
``_grid.png``, ``_views/``, ``.exr``, ``.npy``; the video is ``{stem}_qs8x6a0.75.mp4``).
"""

from __future__ import annotations

import os
import re

from .io.quilts import quilt_filename
from .io.readers import SUPPORTED

DEFAULT_STEM = "volume"  # an input whose name leaves nothing
PREVIEW_SUFFIX = "_preview"  # `--preview` runs write beside the real outputs, not over them
# A video plays at the file's frame rate only inside this range (frames per second); a
# frame time outside it (a file that says 2000 s between steps, or a microsecond) is not
# a rate anyone can watch, and the video takes the default rate instead.
PLAYABLE_FPS = (0.1, 240.0)

_EXTENSIONS = sorted((e for exts in SUPPORTED.values() for e in exts), key=len, reverse=True)
_PATTERN = re.compile(r"%0?\d*d|[*?\[]")
_UNSAFE = re.compile(r"[^\w.+-]+")
_TRAILING = re.compile(r"[\s._-]+$")
_COUNTER = re.compile(r"[\s._-]*\d+$")


def _clean(text: str) -> str:
    """A name that is one plain path component: unsafe characters become `_`."""
    return _TRAILING.sub("", _UNSAFE.sub("_", text)).lstrip(".")


def _strip_extension(name: str) -> str:
    low = name.lower()
    for ext in _EXTENSIONS:
        if low.endswith(ext) and len(name) > len(ext):
            return name[: -len(ext)]
    return os.path.splitext(name)[0] or name


def input_stem(inputs, scene: str | None = None) -> str:
    """The file-name stem for a run's outputs: a scene's name, or the input's name
    (a path, a glob, a printf pattern, a folder, or a list of several paths)."""
    if scene is not None:
        return _clean(scene) or DEFAULT_STEM
    if isinstance(inputs, (list, tuple)):
        if len(inputs) == 1:
            return input_stem(inputs[0])
        names = [_strip_extension(os.path.basename(os.fspath(p).rstrip("/\\"))) for p in inputs]
        common = _COUNTER.sub("", os.path.commonprefix(names))
        if _clean(common):
            return _clean(common)
        folder = os.path.dirname(os.path.abspath(os.fspath(inputs[0])))
        return _clean(os.path.basename(folder)) or DEFAULT_STEM
    path = os.fspath(inputs).rstrip("/\\")
    base = os.path.basename(path)
    m = _PATTERN.search(base)
    if m is not None and not os.path.exists(path):
        stem = _clean(_COUNTER.sub("", _strip_extension(base[: m.start()])))
        if stem:
            return stem
        return _clean(os.path.basename(os.path.dirname(os.path.abspath(path)))) or DEFAULT_STEM
    return _clean(_strip_extension(base)) or DEFAULT_STEM


def step_stem(stem: str, index: int, count: int | None) -> str:
    """The stem of one step's files: the run's stem alone for a single step, else with
    the step's number (`scan_0003`). `count` None: not known in advance, numbered."""
    return stem if count == 1 else f"{stem}_{index:04d}"


def planned_outputs(folder, stem, formats, count, *, views, layout=None, aspect=None) -> list[str]:
    """Every path a render of `count` steps in `formats` writes (views: columns, rows of
    the rig; layout: the quilt's columns, rows; aspect: the quilt's). `count` None (not
    known in advance): the first step's and the video."""
    paths = []
    if "mp4" in formats:
        paths.append(quilt_filename(os.path.join(folder, stem), *layout, aspect, ".mp4"))
    nu, nv = views
    dj, di = len(str(nv - 1)), len(str(nu - 1))
    for index in range(1 if count is None else count):
        s = os.path.join(folder, step_stem(stem, index, count))
        if "grid" in formats:
            paths.append(s + "_grid.png")
        if "views" in formats:
            paths += [
                os.path.join(s + "_views", f"view_{j:0{dj}d}_{i:0{di}d}.png")
                for j in range(nv)
                for i in range(nu)
            ]
        if "quilt" in formats:
            paths.append(quilt_filename(s, *layout, aspect))
        if "exr" in formats:
            paths.append(s + ".exr")
        if "npy" in formats:
            paths.append(s + ".npy")
    return paths


def existing(paths) -> list[str]:
    """The paths that are taken (a file, a folder or a link, dangling or not)."""
    return [p for p in paths if os.path.lexists(p)]


def refusal(paths, flag: str = "--overwrite", elsewhere: str = "--out or --name") -> str | None:
    """The one-line refusal for outputs that exist (None when none does)."""
    taken = existing(paths)
    if not taken:
        return None
    if len(taken) == 1:
        return f"{taken[0]} exists; {flag} replaces it, or give another {elsewhere}"
    return (
        f"{taken[0]} exists (and {len(taken) - 1} more of this run's outputs); "
        f"{flag} replaces them, or give another {elsewhere}"
    )


def video_fps(frame_time, default: float) -> tuple[float, str | None]:
    """(frames per second, a note or None) for a video of steps `frame_time` seconds
    apart (None: the file says nothing, the default rate)."""
    if frame_time is None:
        return default, None
    try:
        fps = 1.0 / float(frame_time)
    except (TypeError, ValueError, ZeroDivisionError):
        return default, None
    if PLAYABLE_FPS[0] <= fps <= PLAYABLE_FPS[1]:
        return fps, None
    return default, (
        f"the file's frame time, {float(frame_time):g} s, would play at {fps:.3g} fps; "
        f"the video plays at {default:g} fps (--fps sets the rate)"
    )
