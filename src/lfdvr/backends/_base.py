"""The interface every backend implements (see lfdvr.backends)."""

from __future__ import annotations

from .. import _params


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
            raise ValueError(
                f"sampling={value!r} (3D texture filtering) needs backend='cuda' or 'webgpu'; the "
                f"{self.name.upper()} backend samples in {', '.join(self.sampling_modes)} only"
            )
        raise ValueError(f"sampling must be None, 'software' or 'hardware', got {value!r}")

    def default_brick_size(self, volume) -> int:
        """The brick size of a bricked render that names none: the CPU's cache rule."""
        return _params.default_brick_size(volume)

    def prepare(self, job):
        raise NotImplementedError

    def run(self, job, prepared=None, progress=None):
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"<lfdvr backend {self.name!r}>"
