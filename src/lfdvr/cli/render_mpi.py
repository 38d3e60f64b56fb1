"""`lfdvr render --distributed`: each step rendered by all the MPI ranks (docs/distributed.md);
an ADIOS2 stream read as each rank's slab of every step (distributed/slabs.py)."""

from __future__ import annotations

import itertools
import time

from .._stream import Frame
from ..distributed import render as render_distributed
from ..distributed import slabs
from . import sources as stream_cli


def distributed_frames(args, volumes, cam, tf, comm, count):
    """Each step rendered by all the ranks of `comm` (a collective per step, which first
    checks that the ranks agree on the input, the options and the `count` of steps); the
    frames come out on rank 0 only, the other ranks yield nothing."""
    return _frames(args, ({"volume": v} for v in volumes), cam, tf, comm, count)


def slab_frames(args, steps, cam, tf, comm, count):
    """As distributed_frames, for the ranks' slabs of each step."""
    data = (
        {"block": s.block.data, "block_lo": s.lo, "cells": s.cells, "grid": s.grid} for s in steps
    )
    return _frames(args, data, cam, tf, comm, count)


def _frames(args, steps, cam, tf, comm, count):
    """The frames of `steps`, each the keyword arguments that give distributed.render a
    step's data (a whole volume, or this rank's block)."""
    opts = dict(
        step=args.step, ert=args.ert, shading=True if args.shading else None, jitter=args.jitter
    )
    for index, data in enumerate(steps):
        lf = render_distributed(
            cam,
            tf,
            comm=comm,
            brick_size=args.brick_size,
            timeout=args.stall_timeout,
            agree_on={"steps": count},
            **data,
            **opts,
        )
        if lf is not None:
            yield Frame(index=index, timestamp=time.time(), light_field=lf, timings={})


def slab_steps(args, files, comm, limit=None):
    """Under --distributed, an ADIOS2 stream read as each rank's slab of every step
    (distributed/slabs.py: no rank holds a whole step), at most `limit` steps; None for
    any other input."""
    if comm is None or files is not None or args.scene is not None:
        return None
    if stream_cli.split_uri(args.input)[0] != "adios2":
        return None

    def open_source(box):
        return stream_cli.open_stream(args, mode="lossless", box=box)

    steps = slabs.SlabStream(open_source, comm, args.brick_size, ghost=1 if args.shading else 0)
    return iter(steps) if limit is None else itertools.islice(steps, limit)


def world(args):
    """MPI.COMM_WORLD for --distributed (None without it); a missing mpi4py is a usage error."""
    if not args.distributed:
        return None
    if (
        args.method != "bricked"
        or args.backend in ("cuda", "webgpu")
        or args.sampling == "hardware"
    ):
        args.parser.error("--distributed renders with the bricked renderer on the CPU")
    try:
        from mpi4py import MPI
    except ImportError:
        args.parser.error(
            "--distributed needs mpi4py and an MPI: pip install 'lfdvr[mpi]', then "
            "mpirun -n N lfdvr render ... --distributed"
        )
    return MPI.COMM_WORLD
