"""The writers that tests/test_stream_sources.py runs as processes of their own.

    python tests/stream_peers.py adios2 PATH --steps N [--engine SST] [--param K=V ...]

writes N steps of `step_array(k)` as the variable U, with U/spacing, U/origin and a time
variable, and prints "wrote N in S s" when done (the writer's own time: it never waited
for the reader if that time is short).

    mpirun -n P python tests/stream_peers.py mpi-boxes PATH

reads that BP file on P ranks, each rank only its slab of brick layers (an ADIOS2
selection), renders each step with lfdvr.distributed, and prints "OK N steps" when the
light fields equal one process's and no rank read the whole volume.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

SHAPE = (10, 12, 14)  # (nz, ny, nx)
SPACING = (0.5, 1.0, 2.0)  # x, y, z
ORIGIN = (1.0, -2.0, 3.0)


def step_array(k: int, shape=SHAPE) -> np.ndarray:
    """Step k's voxels: a blob that moves with k, plus seeded noise."""
    z, y, x = np.meshgrid(*(np.linspace(-1, 1, n) for n in shape), indexing="ij")
    blob = np.exp(-4 * ((x - 0.1 * k) ** 2 + y**2 + (z + 0.05 * k) ** 2))
    noise = np.random.default_rng(k).random(shape)
    return (blob + 0.1 * noise).astype(np.float32)


def adios2_writer(args):
    import adios2

    ad = adios2.Adios()
    io = ad.declare_io("writer")
    io.set_engine(args.engine)
    params = dict(p.split("=", 1) for p in args.param)
    if args.engine == "SST":
        params.setdefault("DataTransport", "WAN")
    io.set_parameters(params)
    shape = tuple(args.shape)
    with adios2.Stream(io, args.path, "w") as out:
        t0 = time.monotonic()
        for k in range(args.steps):
            out.begin_step()
            if k == 0:
                out.write_attribute("U/spacing", np.array(SPACING))
                out.write_attribute("U/origin", np.array(ORIGIN))
            out.write("U", step_array(k, shape))
            out.write("time", 0.25 * k)
            out.end_step()
            if args.sleep:
                time.sleep(args.sleep)
        took = time.monotonic() - t0
    print(f"wrote {args.steps} in {took:.3f} s", flush=True)


def mpi_boxes(args):
    from mpi4py import MPI

    import lfdvr
    from lfdvr import distributed

    comm = MPI.COMM_WORLD
    rank, size = comm.Get_rank(), comm.Get_size()
    brick = args.brick

    def cells_of(shape):  # this rank's slab of brick layers along z
        nz, ny, nx = shape
        layers = -(-(nz - 1) // brick)
        z0 = layers * rank // size * brick
        z1 = min(layers * (rank + 1) // size * brick, nz - 1)
        return ((0, nx - 1), (0, ny - 1), (z0, z1))

    def box(shape):  # the owned cells' voxels and the layer past their upper faces
        return tuple((c0, c1 + 1) for c0, c1 in cells_of(shape))

    source = lfdvr.sources.adios2(args.path, "U", box=box)
    tf = lfdvr.TransferFunction.preset("fire", (0.2, 1.0))
    k = -1
    for k, block in enumerate(source):
        g = source.grid
        grid = distributed.GlobalGrid.make(g["shape"], g["spacing"], g["origin"])
        whole = lfdvr.Volume(step_array(k), g["spacing"], g["origin"])
        cam = lfdvr.LightFieldCamera.orbit(whole, views=(4, 3), view_size=(12, 10))
        cells = cells_of(grid.shape)
        lf = distributed.render(
            cam,
            tf,
            block=block.data,
            block_lo=(0, 0, cells[2][0]),
            cells=cells,
            grid=grid,
            brick_size=brick,
            comm=comm,
        )
        read = comm.gather(block.data.nbytes, root=0)
        if rank == 0:
            ref = lfdvr.render(whole, cam, tf, backend="cpu", brick_size=brick)
            err = float(np.abs(lf.images - ref.images).max())
            problem = f"step {k}: max error {err}" if err > 1e-5 else None
            if max(read) >= whole.data.nbytes:
                problem = f"a rank read the whole volume: {read} bytes"
            if problem:  # every rank stops, none waits in the next step's collectives
                print(problem, file=sys.stderr, flush=True)
                comm.Abort(1)
    if rank == 0:
        print(f"OK {k + 1} steps", flush=True)


def main(argv=None):
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="kind", required=True)
    a = sub.add_parser("adios2")
    a.add_argument("path")
    a.add_argument("--steps", type=int, default=4)
    a.add_argument("--engine", default="SST")
    a.add_argument("--param", action="append", default=[])
    a.add_argument("--shape", type=int, nargs=3, default=list(SHAPE))
    a.add_argument("--sleep", type=float, default=0.0)
    m = sub.add_parser("mpi-boxes")
    m.add_argument("path")
    m.add_argument("--brick", type=int, default=4)
    args = p.parse_args(argv)
    if args.kind == "adios2":
        adios2_writer(args)
    else:
        mpi_boxes(args)


if __name__ == "__main__":
    main()
