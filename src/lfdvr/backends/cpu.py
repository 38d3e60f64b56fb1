"""The CPU backend: the compiled core (OpenMP over the shared kernel headers)."""

from __future__ import annotations

import os

from .. import _core


def simd(isa: str | None = None) -> str:
    """The instruction set of the CPU renderers' SIMD paths, after choosing `isa` if given.

    "auto" (the default: the best this CPU has), "avx512", "avx2" or "none"
    (the scalar loops). Images are bitwise the same with every choice; the
    environment variable LFDVR_SIMD sets it for a whole process.
    """
    if isa is not None:
        _core.set_simd(isa)  # ValueError naming the choices this CPU has
    return _core.simd_isa()


if os.environ.get("LFDVR_SIMD"):
    try:
        simd(os.environ["LFDVR_SIMD"])
    except ValueError as exc:
        raise ValueError(f"LFDVR_SIMD={os.environ['LFDVR_SIMD']!r}: {exc}") from None


def sampling_mode(value=None) -> str:
    """The CPU samples in software only (trilinear from the voxels)."""
    if value is None or value == "software":
        return "software"
    if value == "hardware":
        raise ValueError("sampling='hardware' (3D texture filtering) needs backend='cuda'; "
                         "the CPU backend samples in software only")
    raise ValueError(f"sampling must be None, 'software' or 'hardware', got {value!r}")


def available_memory() -> int | None:
    """MemAvailable of /proc/meminfo in bytes, or None where the system does not say."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def check_memory(needs: dict[str, int], method: str):
    """MemoryError naming the parts, before a render maps more than the machine has:
    the buffers are mapped lazily, so an overcommitted render would be killed, not refused."""
    free = available_memory()
    if free is None or sum(needs.values()) <= free:
        return
    gib = lambda n: f"{n / 1024**3:.2f} GiB"  # noqa: E731
    parts = ", ".join(f"{k} {gib(v)}" for k, v in sorted(needs.items(), key=lambda kv: -kv[1]))
    raise MemoryError(f"the CPU {method} render needs {gib(sum(needs.values()))} ({parts}) but "
                      f"{gib(free)} of memory is available; use fewer views or pixels, or a larger "
                      "brick size")


def run(method, volume, tf, camera, march, region, prepared=None, leaf=0, sampling=None):
    sampling_mode(sampling)
    lo, hi = tf.value_range
    nu, nv, W, H = (int(v) for v in camera[17:21])
    needs = {"light field": nu * nv * W * H * 16}
    if method == "bricked":
        if prepared is None:
            prepared = prepare(volume, tf, camera, region, leaf)
        st = prepared.stats
        apron = 1 if march[3] else 0
        needs["sub-buffers"] = int(st["sub_buffer_bytes"])
        needs["early-termination map"] = nu * nv * W * H * 4 if march[2] < 1.0 else 0
        # Upper bound of the brick pool: every non-empty brick with its apron.
        needs["brick pool"] = int(st["nonempty_bricks"]) * (region + 1 + 2 * apron) ** 3 * volume.data.itemsize
    check_memory(needs, method)
    return _core.render(method, volume.data, list(volume.spacing), list(volume.origin), tf.table,
                        lo, hi, camera, march, region, prepared)


def prepare(volume, tf, camera, brick_size, leaf=0):
    """The brick renderer's planning stages for one step (a _core.PreparedBricks);
    `leaf` > 0 also classifies the leaves that the render skips inside bricks."""
    lo, hi = tf.value_range
    return _core.prepare(volume.data, list(volume.spacing), list(volume.origin), tf.table, lo, hi,
                         camera, brick_size, leaf)


run.name = "cpu"
run.sampling_mode = sampling_mode
run.prepare = prepare
