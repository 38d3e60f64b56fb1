"""Backends run the renderers of a RenderJob; `select` turns a backend name into one.

A backend is a small object: its `name`, the sampling modes it has, whether
it can run here, `prepare(job)` (the CPU planning half of a bricked render,
which a stream overlaps with the previous step's render) and
`run(job, prepared, progress)` -> (images, stats), where `progress` is a
`_core.Progress` the backend may advance (or None).
"""

from __future__ import annotations

from . import cpu, cuda  # cuda imports CuPy only when it runs
from ._base import Backend

__all__ = ["Backend", "select"]


def select(name: str) -> Backend:
    """The backend called `name`: "cpu", "cuda", or "auto" (CUDA where a device works, else
    the CPU)."""
    if name == "cpu":
        return cpu.CPU
    if name in ("cuda", "auto"):
        if cuda.CUDA.available():
            return cuda.CUDA
        if name == "cuda":
            raise RuntimeError(f"backend='cuda' is not available: {cuda.CUDA.unavailable_reason()}")
        return cpu.CPU
    raise ValueError(f"backend must be 'cpu', 'cuda' or 'auto', got {name!r}")
