"""The backends every parity test runs on, as test variants (one suite, every backend).

- "cpu": the compiled core, the reference;
- "cuda-emulated": the CUDA backend's own host code (`cuda.host_work`,
  `cuda.execute`) driving the kernels of cuda_entry.cu built by g++ as a
  serial emulation (tests/cuda_emu.py): everything but CuPy, NVRTC and the
  hardware, on any machine;
- "cuda": the real thing, skipped where no CUDA device works;
- "webgpu": the WebGPU backend on the adapter it picks (LFDVR_WEBGPU_ADAPTER; in CI Mesa's
  lavapipe, a software Vulkan device), skipped where wgpu finds none.
"""

from __future__ import annotations

import dataclasses

import lfdvr
from lfdvr._render import make_job, run_job
from lfdvr.backends import cuda, select, webgpu

BACKENDS = ("cpu", "cuda-emulated", "cuda", "webgpu")


@dataclasses.dataclass
class TestBackend:
    """A backend under test: `render` takes lfdvr.render's arguments."""

    __test__ = False  # not a test class
    name: str
    emulator: object = None  # cuda_emu.EmuBackend for "cuda-emulated"

    @property
    def exact_samples(self) -> bool:
        """Whether its sample counts equal the CPU's everywhere: the GPU's powf (an opacity
        exponent other than 1 or 1/2) may differ by an ulp from glibc's, which can stop a
        saturating ray one sample apart."""
        if self.name == "webgpu":
            # A software Vulkan device rounds as the CPU does; a GPU's compiler may fuse
            # multiply-adds, which WGSL cannot forbid.
            return webgpu.is_software(webgpu.gpu().adapter)
        return self.name != "cuda"

    @property
    def sampling_modes(self) -> tuple[str, ...]:
        """Its sampling modes: ("software",), or with "hardware" (texture filtering) too."""
        if self.emulator is not None:
            return self.emulator.sampling_modes
        return select(self.name).sampling_modes

    def render(self, vol, cam, tf, **kw) -> lfdvr.LightField:
        if self.name == "cuda-emulated":
            job = make_job(vol, cam, tf, backend="cpu", **kw)
            return run_job(dataclasses.replace(job, backend=self.emulator))
        return lfdvr.render(vol, cam, tf, backend=self.name, **kw)

    def renderer(self, cam, tf, **options) -> lfdvr.Renderer:
        """An lfdvr.Renderer (streams included) whose every step renders on this backend."""
        if self.name == "cuda-emulated":
            return _EmulatedRenderer(self.emulator, cam, tf, **options)
        return lfdvr.Renderer(cam, tf, backend=self.name, **options)


class _EmulatedRenderer(lfdvr.Renderer):
    """A Renderer whose jobs, validated as the CPU's, run on the emulated CUDA backend (its
    prepare stage too: the CUDA backend's own)."""

    def __init__(self, emulator, cam, tf, **options):
        super().__init__(cam, tf, backend="cpu", **options)
        self._emulator = emulator

    def _job(self, volume):
        return dataclasses.replace(super()._job(volume), backend=self._emulator)


def under_test(name: str, emulator_builds) -> TestBackend:
    """Backend `name` for a test, or pytest.skip saying why it cannot run here."""
    import pytest

    reason = skip_reason(name)
    if reason:
        pytest.skip(reason)
    if name == "cuda-emulated":
        import cuda_emu

        return TestBackend(name, cuda_emu.EmuBackend(emulator_builds))
    return TestBackend(name)


def skip_reason(name: str) -> str:
    """Why backend `name` cannot run here ('' when it can)."""
    if name == "cuda":
        return cuda.unavailable_reason() and f"no CUDA device: {cuda.unavailable_reason()}"
    if name == "webgpu":
        return webgpu.unavailable_reason() and f"no WebGPU adapter: {webgpu.unavailable_reason()}"
    if name == "cuda-emulated":
        import cuda_emu

        return "" if cuda_emu.compiler() else "no C++ compiler for the emulator"
    return ""
