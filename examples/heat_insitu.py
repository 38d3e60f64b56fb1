"""A toy heat-diffusion simulation decomposed over MPI ranks, rendered in situ every step.

Each rank owns a slab of z of a node-centred N^3 grid, keeps two ghost rows either way
(exchanged with its neighbours after every update), and hands its block to
lfdvr.distributed.InSitu once per step; rank 0 writes each step's Looking Glass quilt.

    mpirun -n 2 python examples/heat_insitu.py --steps 4 --out heat_quilts

(As root, Open MPI also needs OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1;
add --oversubscribe for more ranks than cores.)
"""

import argparse
import time

import numpy as np
from mpi4py import MPI

import lfdvr
from lfdvr.distributed import GlobalGrid, InSitu

GHOST = 2  # rows kept either way: one for the stencil, one more for the renderer's gradients


def slab(n_cells: int, rank: int, size: int, brick: int) -> tuple[int, int]:
    """This rank's cells [z0, z1) of z, cut on brick planes."""
    planes = [n_cells * r // size // brick * brick for r in range(size)] + [n_cells]
    return planes[rank], planes[rank + 1]


class HeatSlab:
    """u_t = k lap(u) on this rank's rows, explicit Euler, u = 0 on the domain's faces,
    plus a heater orbiting in the x-y plane."""

    def __init__(self, comm, n: int, z0: int, z1: int):
        self.comm, self.n = comm, n
        self.z0, self.z1 = z0, (n if z1 == n - 1 else z1)  # owned voxel rows; the last rank to n
        self.lo, self.hi = max(z0 - GHOST, 0), min(self.z1 + GHOST, n)
        self.u = np.zeros((self.hi - self.lo, n, n), np.float32)
        self.t = 0

    def heat(self):
        n, c = self.n, self.n / 2
        a = 0.1 * self.t
        z, y, x = np.mgrid[self.lo : self.hi, 0:n, 0:n].astype(np.float32)
        for px, py, pz in [
            (c + 0.25 * n * np.cos(a), c + 0.25 * n * np.sin(a), c),
            (c, c, 0.3 * n),
        ]:
            r2 = (x - px) ** 2 + (y - py) ** 2 + (z - pz) ** 2
            self.u += 0.5 * np.exp(-r2 / (0.004 * n * n)).astype(np.float32)

    def step(self, iterations: int = 4, k: float = 0.15):
        for _ in range(iterations):
            self.heat()
            u = self.u
            lap = np.zeros_like(u)
            lap[1:-1, 1:-1, 1:-1] = (
                u[2:, 1:-1, 1:-1]
                + u[:-2, 1:-1, 1:-1]
                + u[1:-1, 2:, 1:-1]
                + u[1:-1, :-2, 1:-1]
                + u[1:-1, 1:-1, 2:]
                + u[1:-1, 1:-1, :-2]
                - 6 * u[1:-1, 1:-1, 1:-1]
            )
            u += k * lap
            np.clip(u, 0.0, 1.0, out=u)
            u[:, 0], u[:, -1], u[:, :, 0], u[:, :, -1] = 0, 0, 0, 0
            if self.lo == 0:
                u[0] = 0
            if self.hi == self.n:
                u[-1] = 0
            self.exchange()
            self.t += 1

    def exchange(self):
        """The ghost rows from the neighbours' owned rows."""
        rank, size = self.comm.Get_rank(), self.comm.Get_size()
        g_lo, g_hi = self.z0 - self.lo, self.hi - self.z1  # ghost rows below and above
        own = self.u[g_lo : self.u.shape[0] - g_hi]
        if rank + 1 < size:  # my top rows up, their bottom rows down
            recv = np.empty((g_hi, self.n, self.n), np.float32)
            self.comm.Sendrecv(np.ascontiguousarray(own[-GHOST:]), rank + 1, 0, recv, rank + 1, 1)
            self.u[self.u.shape[0] - g_hi :] = recv
        if rank > 0:
            recv = np.empty((g_lo, self.n, self.n), np.float32)
            self.comm.Sendrecv(np.ascontiguousarray(own[:GHOST]), rank - 1, 1, recv, rank - 1, 0)
            self.u[:g_lo] = recv

    def block(self):
        """The renderer's block: owned cells' voxels, the layer past them, one ghost layer."""
        lo, hi = max(self.z0 - 1, 0), min(self.z1 + 1, self.n)
        if self.z1 < self.n:
            hi = min(self.z1 + 2, self.n)
        return self.u[lo - self.lo : hi - self.lo], (0, 0, lo)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=65, help="voxels per axis (default 65)")
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--out", default="heat_quilts", help="folder for the quilts (rank 0)")
    args = ap.parse_args()
    comm = MPI.COMM_WORLD
    n, brick = args.size, 16
    z0, z1 = slab(n - 1, comm.Get_rank(), comm.Get_size(), brick)
    sim = HeatSlab(comm, n, z0, z1)
    grid = GlobalGrid.make((n, n, n))
    c = (n - 1) / 2
    cam = lfdvr.LightFieldCamera(
        center=(c, c - 0.8 * n, c + 1.6 * n),
        look_at=(c, c, c),
        up=(0, 0, 1),
        views=(8, 1),
        view_size=(96, 128),
        baseline=(0.06 * n, 0.0),
    )
    tf = lfdvr.TransferFunction.preset("fire", (0.02, 0.6))
    adapter = InSitu(cam, tf, grid, output=args.out, shading=True, brick_size=brick)
    cells = ((0, n - 1), (0, n - 1), (z0, z1))
    for step in range(args.steps):
        t0 = time.perf_counter()
        sim.step()
        t1 = time.perf_counter()
        block, lo = sim.block()
        lf = adapter.execute(step, block, lo, cells)
        if lf is not None:
            s = lf.stats
            print(
                f"step {step}: simulate {t1 - t0:.3f} s, render {s['t_render']:.3f} s, exchange "
                f"{s['t_exchange']:.3f} s, composite {s['t_composite']:.3f} s, "
                f"{s['bytes_sent'] / 1e6:.2f} MB sent -> {adapter.written[-1]}",
                flush=True,
            )


if __name__ == "__main__":
    main()
