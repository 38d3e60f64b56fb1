"""Before a distributed render, the ranks check that they render the same thing.

Each rank describes what it is about to render (the volume's geometry and a
checksum of its voxels, the transfer function, the rig, the render options) as
named strings. One non-blocking `Iallreduce` of a 62-bit hash of them (its
minimum and its maximum) tells every rank, within the stall timeout, whether all
ranks hold the same description. Only when they do not, the ranks (all present,
since the reduction completed) gather the descriptions and every rank raises the
same `DistributedError` naming each field that differs and which ranks hold
which value. Without this check, ranks that read different data composite a
picture matching neither, and ranks with different shapes or rigs wait on each
other in collectives that never match.

The voxels' checksum is `zlib.crc32` over every byte of the volume a rank holds:
in the mode where every rank holds the whole volume, each one reads all of it, a
box of it could not be compared with another rank's box, and a sample or sums
would miss a change to a few voxels. It costs about 0.04 s per 64 MiB on one
core, far below the render of that volume. Floats of the geometry and the rig
are compared to 12 significant digits, the table of the transfer function
byte for byte.
"""

from __future__ import annotations

import hashlib
import json
import zlib
from collections.abc import Callable

import numpy as np

from .guard import DistributedError, _mpi

#: What a message shows of one value, at most (characters).
SHOWN = 120
#: Distinct values of one field a message lists before "and N more".
LISTED = 4
_MASK = (1 << 62) - 1


def _num(v) -> str:
    return format(float(v), ".12g")


def _vec(values) -> str:
    return "(" + ", ".join(_num(v) for v in np.asarray(values, np.float64).ravel()) + ")"


def data_checksum(data: np.ndarray) -> str:
    """`crc32 0x… of N bytes`, over the array's bytes in C order."""
    a = np.ascontiguousarray(data)
    return f"crc32 {zlib.crc32(memoryview(a).cast('B')):#010x} of {a.nbytes} bytes"


def data_summary(data: np.ndarray) -> str:
    """Minimum, maximum and mean: shown beside a checksum that differs (never compared)."""
    a = np.asarray(data)
    if a.size == 0:
        return "empty"
    mean = float(np.mean(a, dtype=np.float64))
    return f"min {float(np.min(a)):.6g}, max {float(np.max(a)):.6g}, mean {mean:.6g}"


def grid_fields(grid) -> dict[str, str]:
    return {
        "shape": str(tuple(int(n) for n in grid.shape)),
        "dtype": str(np.dtype(grid.dtype)),
        "spacing": _vec(grid.spacing),
        "origin": _vec(grid.origin),
        "direction": _vec(grid.direction),
    }


def tf_fields(tf) -> dict[str, str]:
    table = np.ascontiguousarray(tf.table)
    digest = hashlib.sha256(memoryview(table).cast("B")).hexdigest()[:16]
    return {
        "tf range": _vec(tf.value_range),
        "tf table": f"sha256 {digest} of a {table.shape} {table.dtype} table",
    }


def camera_fields(camera) -> dict[str, str]:
    """The rig as the user built it (LightFieldCamera)."""
    nu, nv = camera.views
    w, h = camera.view_size
    return {
        "views": f"{nu}x{nv}",
        "view size": f"{w}x{h}",
        "camera": (
            f"center {_vec(camera.center)}, look_at {_vec(camera.look_at)}, "
            f"up {_vec(camera.up)}, fov_y {_num(camera.fov_y)}, "
            f"baseline {_vec(camera.baseline)}, focus {_num(camera.focus)}"
        ),
    }


def settings_fields(settings) -> dict[str, str]:
    """The geometry, TF, rig and march parameters of a render's Settings (local.Settings)."""
    m = settings.march
    march = (
        f"step {_num(m.step)}, opacity exponent {_num(m.opacity_exponent)}, ert {_num(m.ert)}, "
        f"jitter {bool(m.jitter)}, shading "
        + (
            f"ka {_num(m.ka)} kd {_num(m.kd)} ks {_num(m.ks)} shininess {_num(m.shininess)}"
            if m.shading
            else "off"
        )
    )
    c = settings.camera
    return {
        **grid_fields(settings.grid),
        "views": f"{c.nu}x{c.nv}",
        "view size": f"{c.width}x{c.height}",
        "camera": (
            f"center {_vec(c.center)}, forward {_vec(c.forward)}, right {_vec(c.right)}, "
            f"up {_vec(c.up)}, focus {_num(c.focus)}, window {_vec((c.half_w, c.half_h))}, "
            f"baseline {_vec((c.bx, c.by))}"
        ),
        **tf_fields(settings.tf),
        "march": march,
        "leaf size": str(settings.leaf_size),
    }


def extra_fields(extra: dict | None) -> dict[str, str]:
    """A caller's own values every rank must share (e.g. the number of steps)."""
    if not extra:
        return {}
    if not isinstance(extra, dict):
        raise TypeError(f"agree_on must be a dict of names to values, got {type(extra).__name__}")
    return {str(k): repr(v) for k, v in extra.items()}


def _hash(fields: dict[str, str]) -> int:
    text = json.dumps(list(fields.items()), ensure_ascii=True)
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little") & _MASK


def _ranks(ranks: list[int]) -> str:
    runs, start = [], None
    for i, r in enumerate(ranks):
        if start is None:
            start = r
        if i + 1 == len(ranks) or ranks[i + 1] != r + 1:
            runs.append(str(start) if start == r else f"{start}-{r}")
            start = None
    return ("rank " if len(ranks) == 1 else "ranks ") + ",".join(runs)


def _shown(value: str) -> str:
    return value if len(value) <= SHOWN else value[: SHOWN - 3] + "..."


def disagreement(everyone: list[tuple[dict, dict]]) -> str:
    """The message for ranks whose (fields, notes) differ: each differing field, with the
    ranks holding each value (and a note such as the data's range beside it)."""
    names = list(dict.fromkeys(n for fields, _ in everyone for n in fields))
    differ, parts = [], []
    for name in names:
        values = [fields.get(name, "(not given)") for fields, _ in everyone]
        if len(set(values)) == 1:
            continue
        groups: dict[str, list[int]] = {}
        for r, v in enumerate(values):
            groups.setdefault(v, []).append(r)
        shown = []
        for v, ranks in list(groups.items())[:LISTED]:
            note = everyone[ranks[0]][1].get(name)
            shown.append(f"{_ranks(ranks)}: {_shown(v)}" + (f" ({note})" if note else ""))
        if len(groups) > LISTED:
            shown.append(f"and {len(groups) - LISTED} more values")
        differ.append(name)
        parts.append(f"{name}: " + "; ".join(shown))
    return (
        f"the ranks disagree on their input before rendering ({', '.join(differ)} "
        f"differ{'s' if len(differ) == 1 else ''}): "
        + " | ".join(parts)
        + ". Every rank must read the same input with the same options."
    )


def agree(comm, fields: dict[str, str], guard, notes: Callable[[], dict] | None = None):
    """Every rank of `comm` calls this with its description (a collective). Returns when all
    are equal; raises the same DistributedError on every rank otherwise. A rank that does not
    arrive within the guard's timeout makes the others abort the job. `notes()` (called only
    on a mismatch) gives strings shown beside a field's value, never compared."""
    MPI = _mpi()
    h = _hash(fields)
    mine = np.array([h, -h], np.int64)
    out = np.zeros(2, np.int64)
    guard._wait(comm.Iallreduce(mine, out, op=MPI.MIN), "agreement on the input")
    if out[0] == -out[1]:  # the smallest hash is the largest: every rank holds the same
        return
    try:
        shown = notes() if notes is not None else {}
    except Exception:  # noqa: BLE001 - a note is a courtesy: every rank must reach the gather
        shown = {}
    everyone = comm.allgather((fields, shown))
    raise DistributedError(disagreement(everyone))
