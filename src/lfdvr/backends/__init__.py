"""Backends run the renderers of a RenderJob; `select` turns a backend name into one.

A backend is a small object: its `name`, the sampling modes it has, whether
it can run here, `prepare(job)` (the CPU planning half of a bricked render,
which a stream overlaps with the previous step's render) and
`run(job, prepared, progress)` -> (images, stats), where `progress` is a
`_core.Progress` the backend may advance (or None).
"""

from __future__ import annotations

from . import cpu, cuda, webgpu  # cuda imports CuPy and webgpu imports wgpu only when they run
from ._base import Backend

__all__ = ["Backend", "select"]

NAMES = ("cpu", "cuda", "webgpu", "auto")


def select(name: str) -> Backend:
    """The backend called `name`: "cpu", "cuda", "webgpu", or "auto" (CUDA where a device
    works, else WebGPU on a hardware adapter, else the CPU; a software WebGPU adapter is
    taken only when asked for, by backend="webgpu")."""
    if name == "cpu":
        return cpu.CPU
    if name == "webgpu":
        reason = webgpu.unavailable_reason()
        if reason:
            raise RuntimeError(f"backend='webgpu' is not available: {reason}")
        return webgpu.WEBGPU
    if name in ("cuda", "auto"):
        if cuda.CUDA.available():
            return cuda.CUDA
        if name == "cuda":
            raise RuntimeError(f"backend='cuda' is not available: {cuda.CUDA.unavailable_reason()}")
        if not webgpu.unavailable_reason(hardware_only=True):
            return webgpu.WEBGPU
        return cpu.CPU
    raise ValueError(f"backend must be one of {', '.join(NAMES)}, got {name!r}")
