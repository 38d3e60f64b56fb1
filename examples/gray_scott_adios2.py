"""A small Gray-Scott reaction-diffusion simulation that publishes its field U through
ADIOS2 while it runs, as simulation codes on HPC machines do (docs/sources.md).

    python examples/gray_scott_adios2.py             # SST stream: gs.bp.sst is its contact
    lfdvr view adios2:gs.bp --var U                  # in another terminal, while it runs

    python examples/gray_scott_adios2.py --file      # a BP5 file gs.bp, step by step
    lfdvr render adios2:gs.bp --var U --formats mp4

Each output step writes U (float32, C order: (z, y, x)), the attributes U/spacing and
U/origin (x, y, z) and the variable time. The SST writer never waits for a reader
(RendezvousReaderCount=0: a viewer attaches and leaves at any time) and never blocks on
a slow one (QueueLimit=3, QueueFullPolicy=Discard); --wait-for-reader makes it wait for
one reader before its first step and keep every step for it (QueueFullPolicy=Block).
Needs adios2 (pip install 'lfdvr[streams]').
"""

from __future__ import annotations

import argparse
import time

import numpy as np

# The ADIOS2 Gray-Scott tutorial's parameters: spots and stripes within a few hundred steps.
F, K, DT, DU, DV, NOISE = 0.01, 0.05, 2.0, 0.2, 0.1, 0.01


def laplacian(a: np.ndarray) -> np.ndarray:
    """The 7-point Laplacian over 6 (as the tutorial's), with periodic boundaries."""
    return (
        np.roll(a, 1, 0)
        + np.roll(a, -1, 0)
        + np.roll(a, 1, 1)
        + np.roll(a, -1, 1)
        + np.roll(a, 1, 2)
        + np.roll(a, -1, 2)
    ) / 6.0 - a


class GrayScott:
    def __init__(self, size: int, seed: int = 0):
        self.rng = np.random.default_rng(seed)
        self.u = np.ones((size, size, size), np.float32)
        self.v = np.zeros((size, size, size), np.float32)
        c, h = size // 2, max(2, size // 8)
        self.u[c - h : c + h, c - h : c + h, c - h : c + h] = 0.25
        self.v[c - h : c + h, c - h : c + h, c - h : c + h] = 0.33
        self.iteration = 0

    def step(self, n: int = 1):
        u, v = self.u, self.v
        for _ in range(n):
            uvv = u * v * v
            du = DU * laplacian(u) - uvv + F * (1.0 - u)
            dv = DV * laplacian(v) + uvv - (F + K) * v
            u += DT * du + NOISE * self.rng.uniform(-1, 1, u.shape).astype(np.float32)
            v += DT * dv
            self.iteration += 1

    @property
    def time(self) -> float:
        return self.iteration * DT


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="gs.bp", help="stream or file name (gs.bp)")
    p.add_argument("--file", action="store_true", help="write a BP5 file instead of SST")
    p.add_argument("--size", type=int, default=48, help="cells per side (48)")
    p.add_argument("--steps", type=int, default=1000, help="output steps (1000)")
    p.add_argument("--plotgap", type=int, default=10, help="iterations per output step (10)")
    p.add_argument("--rate", type=float, default=4.0, help="output steps a second, at most (4)")
    p.add_argument(
        "--wait-for-reader", action="store_true", help="SST: wait for a reader, keep every step"
    )
    args = p.parse_args(argv)

    import adios2

    ad = adios2.Adios()
    io = ad.declare_io("gray-scott")
    if args.file:
        io.set_engine("BP5")
    else:
        io.set_engine("SST")
        io.set_parameters(
            {
                "DataTransport": "WAN",
                "RendezvousReaderCount": "1" if args.wait_for_reader else "0",
                "QueueLimit": "3",
                "QueueFullPolicy": "Block" if args.wait_for_reader else "Discard",
            }
        )
    sim = GrayScott(args.size)
    where = args.out if args.file else args.out + ".sst"
    print(f"gray_scott: {args.steps} steps of {args.size}^3 to {where}", flush=True)
    with adios2.Stream(io, args.out, "w") as out:
        for k in range(args.steps):
            t0 = time.monotonic()
            out.begin_step()
            if k == 0:
                out.write_attribute("U/spacing", np.array([1.0, 1.0, 1.0]))
                out.write_attribute("U/origin", np.array([0.0, 0.0, 0.0]))
            out.write("U", sim.u)
            out.write("V", sim.v)
            out.write("time", sim.time)
            out.end_step()
            sim.step(args.plotgap)
            if args.rate > 0:
                time.sleep(max(0.0, 1.0 / args.rate - (time.monotonic() - t0)))
    print(f"gray_scott: wrote {args.steps} steps", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
