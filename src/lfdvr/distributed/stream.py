"""Time-parallel streams: groups of ranks take consecutive time steps (docs/distributed.md).

The ranks are cut into `groups` contiguous groups; in round k, group g renders
step k * groups + g data-parallel over its own ranks (a group of one rank is
purely time-parallel, one group of all ranks purely data-parallel). Each
group's light field goes to world rank 0, which yields the steps in order,
each once. A failure on any rank in a round is raised on every rank.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np

from .._render import LightField
from .agreement import agree, camera_fields, tf_fields
from .guard import Guard, _mpi
from .mpi_render import render as render_step


def render_stream(
    source: Callable[[int], object],
    steps: int,
    camera,
    tf,
    *,
    comm=None,
    groups: int = 1,
    timeout: float = 300.0,
    **kw,
) -> Iterator[tuple[int, LightField]]:
    """Yields (step, LightField) for steps 0..steps-1 in order on world rank 0 (nothing on the
    other ranks, which must still iterate to the end). `source(step)` returns the step's
    Volume on each rank of the group that renders it. The keywords are `distributed.render`'s.
    Before the first step all ranks agree on the rig, the TF, `steps`, `groups` and the
    keywords, and the ranks of a group on each step's volume (a DistributedError otherwise)."""
    world = _mpi().COMM_WORLD if comm is None else comm
    size, rank = world.Get_size(), world.Get_rank()
    guard = Guard(world, timeout)
    with guard.stage("setup of the stream"):
        if isinstance(groups, bool) or not isinstance(groups, int) or not 1 <= groups <= size:
            raise ValueError(
                f"groups must be an integer from 1 to the {size} ranks, got {groups!r}"
            )
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
            raise ValueError(f"steps must be a non-negative integer, got {steps!r}")
        # Every group renders its own steps (each step's data is checked inside its group);
        # what all the ranks must share is checked here, before the groups split.
        fields = {
            **camera_fields(camera),
            **tf_fields(tf),
            "steps": repr(steps),
            "groups": repr(groups),
            "options": repr(sorted(kw.items())),
        }
    agree(world, fields, guard)
    group = rank * groups // size
    roots = [min(r for r in range(size) if r * groups // size == g) for g in range(groups)]
    sub = world.Split(color=group, key=rank)
    nu, nv = camera.views
    W, H = camera.view_size
    try:
        for base in range(0, steps, groups):
            step = base + group
            lf = None
            with guard.stage(f"render of steps {base}..{min(base + groups, steps) - 1}"):
                if step < steps:
                    lf = render_step(
                        camera, tf, volume=source(step), comm=sub, timeout=timeout, **kw
                    )
            delivered = []
            with guard.stage(f"delivery of steps {base}..{min(base + groups, steps) - 1}"):
                if rank == 0:
                    for g in range(groups):
                        s = base + g
                        if s >= steps:
                            break
                        if roots[g] == 0:
                            delivered.append((s, lf))
                            continue
                        stats = world.recv(source=roots[g], tag=2 * s)
                        images = np.empty((nv, nu, H, W, 4), np.float32)
                        world.Recv(images, source=roots[g], tag=2 * s + 1)
                        stats["time_group"] = g
                        delivered.append((s, LightField(images, stats)))
                elif rank == roots[group] and step < steps:
                    world.send(lf.stats, dest=0, tag=2 * step)
                    world.Send(lf.images, dest=0, tag=2 * step + 1)
            yield from delivered
    finally:
        sub.Free()
