"""Backends run the renderers of a RenderJob; `select` turns a backend name into one.

A backend is a small object: its `name`, the sampling modes it has, whether
it can run here, `prepare(job)` (the CPU planning half of a bricked render,
which a stream overlaps with the previous step's render) and
`run(job, prepared, progress)` -> (images, stats), where `progress` is a
`_core.Progress` the backend may advance (or None).
"""

from __future__ import annotations


class Backend:
    """What every backend provides (see the module docstring)."""

    name = ""
    sampling_modes: tuple[str, ...] = ("software",)

    def available(self) -> bool:
        return True

    def unavailable_reason(self) -> str:
        """Why the backend cannot run here ('' when it can)."""
        return ""

    def sampling_mode(self, value=None) -> str:
        """The sampling mode `value` (None: "software") if this backend has it, else ValueError."""
        if value is None:
            return "software"
        if value in self.sampling_modes:
            return value
        if value in ("software", "hardware"):
            raise ValueError(f"sampling={value!r} (3D texture filtering) needs backend='cuda'; the "
                             f"{self.name.upper()} backend samples in {', '.join(self.sampling_modes)} only")
        raise ValueError(f"sampling must be None, 'software' or 'hardware', got {value!r}")

    def prepare(self, job):
        raise NotImplementedError

    def run(self, job, prepared=None, progress=None):
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"<lfdvr backend {self.name!r}>"


def select(name: str) -> Backend:
    """The backend called `name`: "cpu", "cuda", or "auto" (CUDA where a device works, else the CPU)."""
    from . import cpu, cuda  # cuda imports CuPy only when it runs

    if name == "cpu":
        return cpu.CPU
    if name in ("cuda", "auto"):
        if cuda.CUDA.available():
            return cuda.CUDA
        if name == "cuda":
            raise RuntimeError(f"backend='cuda' is not available: {cuda.CUDA.unavailable_reason()}")
        return cpu.CPU
    raise ValueError(f"backend must be 'cpu', 'cuda' or 'auto', got {name!r}")
