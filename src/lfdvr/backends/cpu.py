"""The CPU backend: the compiled core (OpenMP over the shared kernel headers)."""

from __future__ import annotations

from .. import _core, _simd  # noqa: F401  (_simd applies LFDVR_SIMD)
from .._params import volume_args
from . import Backend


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


def memory_needs(job, prepared) -> dict[str, int]:
    """Bytes of each big buffer of the render, by name."""
    c = job.camera
    pixels = c.nu * c.nv * c.width * c.height
    needs = {"light field": pixels * 16}
    if job.method == "bricked":
        st = prepared.stats
        apron = 1 if job.march.shading else 0
        needs["sub-buffers"] = int(st["sub_buffer_bytes"])
        needs["early-termination map"] = pixels * 4 if job.march.ert < 1.0 else 0
        # Upper bound of the brick pool: every non-empty brick with its apron.
        block = (job.brick_size + 1 + 2 * apron) ** 3
        needs["brick pool"] = int(st["nonempty_bricks"]) * block * job.volume.data.itemsize
    return needs


class CpuBackend(Backend):
    name = "cpu"
    sampling_modes = ("software",)

    def prepare(self, job):
        """The brick renderer's planning stages for one step (a _core.PreparedBricks);
        a leaf size > 0 also classifies the leaves that the render skips inside bricks."""
        lo, hi = job.tf.value_range
        return _core.prepare(*volume_args(job.volume), job.tf.table, lo, hi, job.camera, job.brick_size,
                             job.leaf_size)

    def run(self, job, prepared=None):
        self.sampling_mode(job.sampling)
        if job.method == "bricked" and prepared is None:
            prepared = self.prepare(job)
        check_memory(memory_needs(job, prepared), job.method)
        lo, hi = job.tf.value_range
        return _core.render(job.method, *volume_args(job.volume), job.tf.table, lo, hi, job.camera, job.march,
                            job.octree_leaf, prepared)


CPU = CpuBackend()
