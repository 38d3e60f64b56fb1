"""Where a benchmark ran: CPU, caches, threads, memory bandwidth, GPU, versions, command, commit."""

from __future__ import annotations

import datetime
import os
import platform
import subprocess
import sys
import time

import numpy

from .. import _core
from .._machine import cache_bytes as _cache_bytes
from .._params import default_brick_size
from .._version import __version__
from ..backends import cuda

#: The array that measures the machine's copy bandwidth: far larger than any cache.
COPY_BYTES = 256 * 1024**2


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def git_commit() -> str | None:
    """The checkout's short commit, with "-dirty" when tracked files changed; None outside git."""
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        out = subprocess.run(
            ["git", "-C", here, "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
        )
        dirty = subprocess.run(
            ["git", "-C", here, "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0:
        return None
    return out.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")


def _gpu() -> dict:
    try:
        dev = cuda.device_info()
        if dev is None:
            return {"gpu": None, "gpu_reason": cuda.unavailable_reason()}
        import cupy

        return {
            "gpu": dev["name"],
            "gpu_compute_capability": dev["cc"],
            "gpu_l2_bytes": dev["l2"],
            "gpu_memory_bytes": dev["memory"],
            "cuda": cuda.describe(),
            "driver": cupy.cuda.runtime.driverGetVersion(),
            "cuda_runtime": cupy.cuda.runtime.runtimeGetVersion(),
        }
    except Exception as exc:  # noqa: BLE001 - describe what we can, never fail a benchmark on it
        return {"gpu": "unknown", "gpu_reason": f"{type(exc).__name__}: {exc}"}


def copy_bandwidth(nbytes: int = COPY_BYTES, repeats: int = 3) -> float:
    """GB/s (bytes read + written) of the best of `repeats` numpy copies of an `nbytes` array,
    one thread: what the stages' GB/s compare with. Both arrays are touched first, so no
    copy pays page faults."""
    src = numpy.ones(nbytes, numpy.uint8)
    dst = numpy.empty_like(src)
    dst.fill(0)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        numpy.copyto(dst, src)
        best = min(best, time.perf_counter() - t0)
    return 2 * nbytes / best / 1e9


def machine_info(argv: list[str] | None = None, copy_bytes: int = COPY_BYTES) -> dict:
    """The machine, versions, command and commit of a run; `copy_bytes` 0 skips the copy
    bandwidth."""
    info = {
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "command": " ".join(["lfdvr"] + list(sys.argv[1:] if argv is None else argv)),
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "omp_threads": _core.max_threads(),
        "simd": _core.simd_isa(),
        "l2_bytes": _cache_bytes(2),
        "l3_bytes": _cache_bytes(3),
        "default_brick_size": default_brick_size(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "lfdvr": __version__,
        "commit": git_commit(),
    }
    if copy_bytes:
        info["copy_gbs"] = copy_bandwidth(copy_bytes)
        info["copy_method"] = f"numpy copy of {copy_bytes / 1024**2:.0f} MiB, 1 thread, best of 3"
    info.update(_gpu())
    return info
