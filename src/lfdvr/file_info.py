"""`lfdvr info FILE`: what a volume file (a 4D file, a sequence, a folder) holds, read as
`lfdvr render` reads it: shape, sample type, spacing, orientation, time steps and frame
time, the first step's value range and percentiles, and a transfer function and
`--range` to start from.

The statistics take bounded memory: the minimum and maximum run over the first step in
slabs, the percentiles over a strided sample of at most `MAX_SAMPLES` voxels.
"""

from __future__ import annotations

import math
import shlex

import numpy as np

from . import outputs
from ._transfer import MODALITY
from .io.readers import input_files, open_source

MAX_SAMPLES = 1 << 22  # voxels the percentiles are taken over
SLAB_VOXELS = 1 << 22  # voxels per pass of the min/max
PERCENTILES = (1.0, 50.0, 99.0)
DEFAULT_FPS = 10.0  # as lfdvr render's videos
_CODES = (("L", "R"), ("P", "A"), ("I", "S"))  # RAS world axes: (negative, positive)


def axis_codes(direction) -> str:
    """The anatomical letters of the index axes i, j, k in RAS world space (`RAS`,
    `LPS`, `LAS`, ...): each axis by the world axis it runs most along."""
    d = np.asarray(direction, np.float64)
    letters = []
    for c in range(3):
        w = int(np.argmax(np.abs(d[:, c])))
        letters.append(_CODES[w][1 if d[w, c] > 0 else 0])
    return "".join(letters)


def obliquity(direction) -> float:
    """Degrees by which the index axes stray from the world axes (0 for RAS, LPS...)."""
    d = np.abs(np.asarray(direction, np.float64))
    return float(np.degrees(np.arccos(np.clip(d.max(axis=0).min(), -1.0, 1.0))))


def value_stats(data, max_samples: int = MAX_SAMPLES) -> dict:
    """min, max (finite voxels, in slabs), the count of non-finite ones, and the
    PERCENTILES of a strided sample of the finite voxels."""
    a = np.asarray(data)
    flat = a.reshape(-1)  # a view of a contiguous array
    lo, hi, nonfinite = math.inf, -math.inf, 0
    for start in range(0, flat.size, SLAB_VOXELS):
        slab = flat[start : start + SLAB_VOXELS]
        if slab.dtype.kind == "f":
            ok = np.isfinite(slab)
            nonfinite += int(slab.size - np.count_nonzero(ok))
            if not ok.all():
                slab = slab[ok]
        if slab.size:
            lo, hi = min(lo, float(slab.min())), max(hi, float(slab.max()))
    sample = flat[:: max(1, -(-flat.size // max_samples))]
    if sample.dtype.kind == "f":
        sample = sample[np.isfinite(sample)]
    if sample.size == 0:
        return {"min": None, "max": None, "nonfinite": nonfinite, "percentiles": {}}
    values = np.percentile(sample, PERCENTILES)  # on its own copy of the sample
    above = sample[sample > values[0]]
    return {
        "min": lo,
        "max": hi,
        "nonfinite": nonfinite,
        "percentiles": dict(zip(PERCENTILES, (float(v) for v in values))),
        # The bright part's percentiles, for data that are mostly background.
        "above_p1": tuple(float(v) for v in np.percentile(above, (1.0, 99.0)))
        if above.size
        else None,
    }


def suggest(info: dict, stats: dict) -> tuple[str, tuple[float, float] | None, str]:
    """(preset, --range or None for the preset's own, why) for a first render."""
    lo, hi = stats["min"], stats["max"]
    if lo is None:
        return "fire", None, "no voxel is finite"
    p = stats["percentiles"]
    integers = np.dtype(info["dtype"]).kind in "iu" or float(lo).is_integer()
    # A CT in Hounsfield units: air (-1000) or lung in at least 1 % of its voxels. An MR
    # can have a few negative voxels too (filtering, bias correction), but not that many.
    if integers and lo <= -500 and hi >= 300 and p[1.0] <= -200:
        points = MODALITY["ct-soft-tissue"][0]
        return (
            "ct-soft-tissue",
            None,
            f"values from {lo:g} to {hi:g} look like the Hounsfield units of a CT; the "
            f"preset spans {points[0][0]:g} to {points[-1][0]:g} HU, ct-bone and ct-lung "
            "are there too",
        )
    rng, whence = (p[1.0], p[99.0]), "the 1st to 99th percentiles"
    if not rng[1] > rng[0] and stats.get("above_p1"):
        rng = stats["above_p1"]
        whence = "the 1st to 99th percentiles of the voxels above the background"
    if not rng[1] > rng[0]:
        rng, whence = ((lo, hi) if hi > lo else (lo, lo + 1.0)), "the whole value range"
    if info["oriented"] and p[1.0] > -0.01 * max(abs(hi), 1.0):
        return (
            "mr-default",
            rng,
            f"an oriented scan of (99 % or more) non-negative values, MR-like; the range is "
            f"{whence}",
        )
    return "fire", rng, f"the range is {whence}"


def describe(inputs, *, dataset=None) -> dict:
    """What `inputs` (a path, pattern, folder or list of paths) holds, with the first
    step's value statistics and a suggestion (see `suggest`)."""
    files = input_files(inputs)
    src = open_source(files[0], dataset=dataset)
    try:
        per_file = src.nframes
        direction = np.eye(3) if src.direction is None else np.asarray(src.direction)
        info = {
            "path": inputs if isinstance(inputs, str) else f"{files[0]} ... ({len(files)} files)",
            "format": src.format,
            "files": len(files),
            "shape": tuple(int(s) for s in src.shape),  # (z, y, x)
            "dtype": np.dtype(src.dtype),
            "spacing": tuple(float(s) for s in src.spacing[:3]),
            "origin": tuple(float(o) for o in src.origin[:3]),
            "direction": direction,
            "oriented": bool(src.oriented),
            "steps": (per_file or 1) * len(files),
            "frame_time": src.frame_time,
        }
        data = src.frame(0 if per_file is not None else None)
        stats = value_stats(data)
    finally:
        src.close()
    info["stats"] = stats
    info["suggestion"] = suggest(info, stats)
    return info


def _num(v) -> str:
    return f"{v:.6g}"


def lines(info: dict, command_input: str) -> list[str]:
    """The report, one fact per line."""
    nz, ny, nx = info["shape"]
    sx, sy, sz = info["spacing"]
    out = [f"{info['path']}: {info['format']}"]
    if info["files"] > 1:
        out.append(f"  files:       {info['files']}, one after another")
    out.append(f"  shape:       {nx} x {ny} x {nz} voxels (x, y, z)")
    out.append(f"  dtype:       {info['dtype']}")
    out.append(f"  spacing:     {_num(sx)} x {_num(sy)} x {_num(sz)} (world units per voxel)")
    if info["oriented"]:
        codes, off = axis_codes(info["direction"]), obliquity(info["direction"])
        tilt = f", oblique by up to {off:.1f} degrees" if off >= 0.5 else ""
        out.append(f"  orientation: {codes} (the index axes i, j, k in RAS world space{tilt})")
    else:
        out.append("  orientation: none in the file (x, y, z taken as the world axes)")
    ft = info["frame_time"]
    steps = info["steps"]
    if ft is None:
        timing = "no frame time in the file" + (
            f" (videos: {DEFAULT_FPS:g} fps)" if steps > 1 else ""
        )
    else:
        fps, note = outputs.video_fps(ft, DEFAULT_FPS)
        timing = f"frame time {_num(ft)} s" + (
            f" ({fps:.3g} fps)"
            if note is None
            else f" ({1 / ft:.3g} fps, not a rate to watch: videos take {fps:g} fps)"
        )
    out.append(f"  time steps:  {steps}, {timing}")
    st = info["stats"]
    first = " of the first step" if steps > 1 else ""
    if st["min"] is None:
        out.append(f"  values{first}: no finite voxels")
    else:
        out.append(f"  value range{first}: {_num(st['min'])} to {_num(st['max'])}")
        pct = ", ".join(f"{k:g}%: {_num(v)}" for k, v in st["percentiles"].items())
        out.append(f"  percentiles: {pct}")
    if st["nonfinite"]:
        out.append(f"  non-finite:  {st['nonfinite']} voxels (NaN or inf; not rendered)")
    preset, rng, why = info["suggestion"]
    flags = f"--tf {preset}" + (f" --range {_num(rng[0])} {_num(rng[1])}" if rng else "")
    out.append(f"  suggested:   {flags}: {why}")
    out.append(
        f"  try:         lfdvr render {shlex.quote(command_input)} {flags} "
        "--device portrait --formats quilt"
    )
    return out
