"""The CPU backend: the compiled core (OpenMP over the shared kernel headers)."""

from __future__ import annotations

import math

from .. import _core, _memory, _simd  # noqa: F401  (_simd applies LFDVR_SIMD)
from .._params import brick_grid, tf_args, volume_args
from ._base import Backend

ADVICE = "use fewer views or pixels, or a larger brick size"


def _regions(dims, size: int) -> int:
    """Bricks (or leaves) of `size` cells over a volume of `dims` voxels."""
    return math.prod(brick_grid(dims, size))


def planning_needs(job) -> dict[str, int]:
    """Upper bounds of the planning stages' memory (ESS, lists), before they run: every
    brick seen by every view is the most the render lists can hold."""
    c = job.camera
    bricks = _regions(job.volume.dims, job.brick_size)
    needs = {"brick ranges and flags": bricks * 17, "render lists": bricks * c.nu * c.nv * 28}
    if job.leaf_size:
        needs["leaf ranges and flags"] = _regions(job.volume.dims, job.leaf_size) * 10
    return needs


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
        block = math.prod(min(job.brick_size, n - 1) + 1 + 2 * apron for n in job.volume.dims)
        needs["brick pool"] = int(st["nonempty_bricks"]) * block * job.volume.data.itemsize
        # The pass's entries by brick (40 bytes each; cpu_render.cpp EntryWork): at most
        # every non-empty brick in every view.
        needs["brick pass entries"] = int(st["nonempty_bricks"]) * c.nu * c.nv * 40
    elif job.method == "octree":
        needs["octree"] = (
            _regions(job.volume.dims, job.octree_leaf) * 11
        )  # nodes: leaves * 8/7, 9 bytes
    return needs


class CpuBackend(Backend):
    name = "cpu"
    sampling_modes = ("software",)

    def prepare(self, job):
        """The brick renderer's planning stages for one step (a _core.PreparedBricks);
        a leaf size > 0 also classifies the leaves that the render skips inside bricks."""
        with _memory.reserve(planning_needs(job), "the CPU bricked render's planning", ADVICE):
            return _core.prepare(
                volume_args(job.volume),
                tf_args(job.tf),
                job.camera,
                job.brick_size,
                job.leaf_size,
            )

    def run(self, job, prepared=None, progress=None):
        self.sampling_mode(job.sampling)
        if job.method == "bricked" and prepared is None:
            prepared = self.prepare(job)
        with _memory.reserve(memory_needs(job, prepared), f"the CPU {job.method} render", ADVICE):
            return _core.render(
                job.method,
                volume_args(job.volume),
                tf_args(job.tf),
                job.camera,
                job.march,
                job.octree_leaf,
                prepared,
                progress,
            )


CPU = CpuBackend()
