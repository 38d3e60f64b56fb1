"""The writers that tests/test_stream_sources.py runs as processes of their own.

    python tests/stream_peers.py adios2 PATH --steps N [--engine SST] [--param K=V ...]

writes N steps of `step_array(k)` as the variable U, with U/spacing, U/origin and a time
variable, and prints "wrote N in S s" when done (the writer's own time: it never waited
for the reader if that time is short).
"""

from __future__ import annotations

import argparse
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
    args = p.parse_args(argv)
    adios2_writer(args)


if __name__ == "__main__":
    main()
