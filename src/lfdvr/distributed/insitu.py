"""In-situ rendering: a simulation hands each step's local block to an adapter (the shape
of ParaView Catalyst's `execute`), and the light field lands on the root rank."""

from __future__ import annotations

import os
from collections.abc import Callable

from .._render import LightField
from .guard import Guard, _mpi
from .local import GlobalGrid
from .mpi_render import render


class InSitu:
    """Renders a decomposed simulation's steps as it runs.

    `grid` is the whole volume's GlobalGrid; `output` is None (execute returns the light
    field on the root), a callable `output(step, light_field)` called on the root, or a
    folder, where the root writes each step's Looking Glass quilt PNG. `every` renders every
    n-th step only. A failure on any rank, the output's included, is raised on every rank.
    The other keywords are `lfdvr.distributed.render`'s (shading, step, ...).
    """

    def __init__(
        self,
        camera,
        tf,
        grid: GlobalGrid,
        *,
        comm=None,
        output: str | Callable | None = None,
        every: int = 1,
        root: int = 0,
        timeout: float = 300.0,
        **kw,
    ):
        if not isinstance(grid, GlobalGrid):
            raise TypeError(
                f"grid must be a lfdvr.distributed.GlobalGrid, got {type(grid).__name__}"
            )
        if isinstance(every, bool) or not isinstance(every, int) or every < 1:
            raise ValueError(f"every must be a positive integer, got {every!r}")
        self.camera, self.tf, self.grid, self.comm = camera, tf, grid, comm
        self.output, self.every, self.root, self.timeout, self.kw = output, every, root, timeout, kw
        self.written: list[str] = []

    def execute(self, step: int, block, block_lo, cells) -> LightField | None:
        """Called by every rank once per step with its local numpy block (ghost layers
        included), the block's global voxel offset (x, y, z) and the cells it owns
        (((x0, x1), (y0, y1), (z0, z1)))."""
        if step % self.every:
            return None
        comm = _mpi().COMM_WORLD if self.comm is None else self.comm
        kw = dict(self.kw)
        agree_on = {**(kw.pop("agree_on", None) or {}), "step": step}  # every rank, one step
        lf = render(
            self.camera,
            self.tf,
            block=block,
            block_lo=block_lo,
            cells=cells,
            grid=self.grid,
            comm=comm,
            root=self.root,
            timeout=self.timeout,
            agree_on=agree_on,
            **kw,
        )
        with Guard(comm, self.timeout).stage(f"output of step {step}"):  # a failed write stops all
            if lf is not None and callable(self.output):
                self.output(step, lf)
            elif lf is not None and self.output is not None:
                from ..io.writers import write_quilt

                os.makedirs(self.output, exist_ok=True)
                self.written.append(
                    write_quilt(lf.images, os.path.join(self.output, f"step{step:05d}"))
                )
        return lf
