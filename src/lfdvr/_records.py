"""The core's records as numpy dtypes: the launch records the GPU backends upload and the
plan's entries and sub-buffers, each built from the one layout table the compiler gives
(`_core.record_layouts()`: the C++ structs' own sizeof and offsetof), so no record's
fields are written out twice."""

from __future__ import annotations

import numpy as np

from . import _core


def _record_dtypes() -> dict[str, np.dtype]:
    out = {}
    for name, (size, fields) in _core.record_layouts().items():
        out[name] = np.dtype(
            {
                "names": [f[0] for f in fields],
                "formats": [(f[1], f[3]) if f[3] else f[1] for f in fields],
                "offsets": [f[2] for f in fields],
                "itemsize": size,
            }
        )
    return out


#: Every record's numpy dtype, by the C++ struct's name.
RECORDS = _record_dtypes()
#: The records the GPU kernels read (kernels/cuda_launch.h, the WGSL structs).
DEVICE_RECORDS = ("LaunchParams", "BrickLaunch", "EntryLaunch", "SubBuffer", "OctreeParams")
#: A plan's entries and sub-buffers (plan.py).
PLAN_ENTRY, PLAN_BUFFER = RECORDS["PlanEntry"], RECORDS["PlanBuffer"]


def records(raw: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """The core's record bytes as a (writeable) structured array."""
    return raw.view(dtype) if raw.size else np.zeros(0, dtype)


def as_records(a, dtype: np.dtype) -> np.ndarray:
    """`a` as records of `dtype`: a structured array as it is, or rows of its fields in
    order (an (n, fields) integer array, as a hand-made plan may be)."""
    a = np.asarray(a)
    if a.dtype.names is not None:
        return np.ascontiguousarray(a.astype(dtype, copy=False))
    rows = a.reshape(-1, len(dtype.names))
    out = np.zeros(len(rows), dtype)
    for k, name in enumerate(dtype.names):
        out[name] = rows[:, k]
    return out
