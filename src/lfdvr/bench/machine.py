"""Where a benchmark ran: CPU, caches, threads, GPU, versions, command, commit."""

from __future__ import annotations

import datetime
import os
import platform
import subprocess
import sys


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _git_commit() -> str | None:
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        out = subprocess.run(["git", "-C", here, "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, timeout=5)
        dirty = subprocess.run(["git", "-C", here, "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0:
        return None
    return out.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")


def _gpu() -> dict:
    from ..backends import cuda

    if not cuda.available():
        return {"gpu": None, "gpu_reason": cuda.unavailable_reason()}
    try:
        import cupy

        dev = cupy.cuda.Device()
        props = cupy.cuda.runtime.getDeviceProperties(dev.id)
        name = props["name"]
        return {"gpu": name.decode() if isinstance(name, bytes) else str(name),
                "gpu_l2_bytes": int(props.get("l2CacheSize", 0)),
                "gpu_memory_bytes": int(props.get("totalGlobalMem", 0)),
                "driver": cupy.cuda.runtime.driverGetVersion(),
                "cuda_runtime": cupy.cuda.runtime.runtimeGetVersion()}
    except Exception as exc:  # noqa: BLE001 - describe what we can, never fail a benchmark on it
        return {"gpu": "unknown", "gpu_reason": f"{type(exc).__name__}: {exc}"}


def machine_info(argv: list[str] | None = None) -> dict:
    import numpy

    import lfdvr
    from .. import _core
    from .._params import cache_bytes as _cache_bytes, default_brick_size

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
        "lfdvr": lfdvr.__version__,
        "commit": _git_commit(),
    }
    info.update(_gpu())
    return info
