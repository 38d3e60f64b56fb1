"""The CUDA backend without a GPU: its kernels built by g++ as a serial host
emulation (tests/cuda_emulator.cpp) and driven by the backend's own host code,
`cuda.host_work` (planning, launch records, sizing) and `cuda.execute` (the
uploads and launches, in order, with their arguments), through `EmuDevice`,
which implements the few device operations `execute` uses. Only CuPy, NVRTC
and the hardware itself are left out."""

from __future__ import annotations

import ctypes
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np

from lfdvr.backends import Backend, cuda
from lfdvr.backends import cuda_compile as cc

HERE = Path(__file__).resolve().parent


def compiler() -> str | None:
    return shutil.which("g++") or shutil.which("c++")


def build(out_dir: Path, dtype, shading: bool) -> ctypes.CDLL:
    """The emulator of one variant: the NVRTC build's -D defines, texture off."""
    defines = list(cc.variant_defines(dtype, shading, False))
    so = Path(out_dir) / f"emu_{np.dtype(dtype).name}_{int(shading)}.so"
    cmd = [
        compiler(),
        "-std=c++17",
        "-O1",
        "-ffp-contract=off",
        "-fno-math-errno",
        "-fPIC",
        "-shared",
        "-Wall",
        "-Werror",
        f"-I{cc.KERNEL_DIR}",
        *defines,
        str(HERE / "cuda_emulator.cpp"),
        "-o",
        str(so),
    ]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"emulator build failed: {' '.join(cmd)}\n{res.stderr}")
    return ctypes.CDLL(str(so))


class Builds:
    """Emulator libraries by (dtype, shading), each built once per session."""

    def __init__(self, out_dir: Path):
        self.out_dir, self.libs = Path(out_dir), {}

    def get(self, dtype, shading: bool) -> ctypes.CDLL:
        key = (np.dtype(dtype).name, bool(shading))
        if key not in self.libs:
            self.libs[key] = build(self.out_dir, dtype, shading)
        return self.libs[key]


def _arg(a):
    """A kernel argument as ctypes passes it: arrays by address, scalars by their numpy type."""
    if isinstance(a, np.ndarray):
        return ctypes.c_void_p(a.ctypes.data)
    for t, c in (
        (np.uint64, ctypes.c_ulonglong),
        (np.int64, ctypes.c_longlong),
        (np.int32, ctypes.c_int),
        (np.float32, ctypes.c_float),
    ):
        if isinstance(a, t):
            return c(a.item())
    raise TypeError(
        f"kernel argument of type {type(a).__name__}: launches pass numpy arrays or scalars"
    )


class EmuDevice:
    """cuda.CupyDevice's operations on host memory, kernels run by the emulator."""

    def __init__(self, lib: ctypes.CDLL):
        self.lib, self.marks, self.launches = lib, [], []

    def upload(self, host):
        host = np.ascontiguousarray(host)
        if host.dtype.names is not None or host.ndim == 0:
            host = np.frombuffer(host.tobytes(), np.uint8)
        if host.size == 0:
            host = np.zeros(8, np.uint8)
        return host.copy()

    def zeros(self, n, dtype):
        return np.zeros(n, dtype)

    def empty(self, n, dtype):
        # Poisoned, not zeroed: every output element must be written by a kernel.
        a = np.empty(n, dtype)
        a.view(np.uint8)[:] = 0xFF  # NaN for floats
        return a

    def texture(self, array):
        raise NotImplementedError("hardware sampling (3D textures) runs on a GPU only")

    def pointer(self, arr) -> int:
        return int(arr.ctypes.data)

    def launch(self, name, grid, block, args):
        grid = tuple(grid) + (1,) * (3 - len(grid))
        block = tuple(block) + (1,) * (3 - len(block))
        self.launches.append((name, grid, block))
        fn = getattr(self.lib, "emu_" + name[len("lfdvr_") :])
        fn(*(ctypes.c_uint(int(v)) for v in grid + block), *(_arg(a) for a in args))

    def mark(self, name):
        self.marks.append((name, time.perf_counter()))

    def download(self, arr, out):
        out[...] = arr.reshape(out.shape)

    def finish(self):
        out = {}
        for (_, a), (name, b) in zip(self.marks, self.marks[1:]):
            out[name] = out.get(name, 0.0) + (b - a)
        return out


class EmuBackend(Backend):
    """The CUDA backend with the emulated device: its host code, its kernels, run serially on
    the CPU."""

    name = "cuda-emulated"
    sampling_modes = ("software",)

    def __init__(self, builds: Builds):
        self.builds = builds
        self.last_device: EmuDevice | None = None  # for tests of the launches

    def prepare(self, job):
        return cuda.CUDA.prepare(job)

    def run(self, job, prepared=None, progress=None):
        work = cuda.host_work(job, prepared)
        dev = EmuDevice(self.builds.get(job.volume.data.dtype, bool(job.march.shading)))
        images, extra = cuda.execute(dev, work, job)
        work.stats.update(extra)
        self.last_device = dev
        return images, work.stats
