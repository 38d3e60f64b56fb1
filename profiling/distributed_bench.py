"""1 rank vs 2 ranks of the distributed render, one OpenMP thread each, the time split into
render, exchange, composite and gather; fits the cost model of docs/distributed.md.

    .venv/bin/python profiling/distributed_bench.py            # runs mpirun -n 1 and -n 2 itself

(It sets OMP_NUM_THREADS=1 and, for root, Open MPI's OMPI_ALLOW_RUN_AS_ROOT flags.)
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def workload(size: int):
    """A dense, smooth volume (sines; a TF-empty slab at low x) seen from +z by an 8 x 6 rig."""
    import lfdvr

    z, y, x = np.mgrid[0:size, 0:size, 0:size].astype(np.float32) * (45.0 / size)
    data = 0.5 + 0.25 * np.sin(x / 5) * np.cos(y / 4) + 0.25 * np.sin(z / 6 + x / 9)
    data[:, :, : size // 8] = 0.0
    vol = lfdvr.Volume(data.astype(np.float32))
    c = vol.center
    cam = lfdvr.LightFieldCamera(
        center=c + np.array([0.0, 0.2, 2.0]) * size,
        look_at=c,
        views=(8, 6),
        view_size=(96, 128),
        baseline=(0.04 * size, 0.04 * size),
        fov_y=35.0,
    )
    tf = lfdvr.TransferFunction.preset("fire", (0.3, 1.0))
    return vol, cam, tf


def worker(args):
    from mpi4py import MPI

    import lfdvr
    from lfdvr import distributed

    vol, cam, tf = workload(args.size)
    comm = MPI.COMM_WORLD
    runs = []
    for _ in range(args.reps + 1):  # the first warms the buffer cache
        comm.Barrier()
        lf = distributed.render(cam, tf, volume=vol, shading=True, brick_size=32)
        if comm.Get_rank() == 0:
            runs.append(lf.stats)
    if comm.Get_rank() == 0:
        runs = runs[1:]
        keys = ("t_render", "t_exchange", "t_composite", "t_gather", "t_total")
        med = {k: float(np.median([r[k] for r in runs])) for k in keys}
        last = runs[-1]
        med.update(
            ranks=comm.Get_size(),
            samples=last["samples"],
            bytes_sent=last["bytes_sent"],
            tiles_sent=last["tiles_sent"],
            tiles_skipped=last["tiles_skipped"],
            per_rank=[
                {
                    k: r[k]
                    for k in (
                        "rank",
                        "samples",
                        "t_render",
                        "cpu_render",
                        "bytes_sent",
                        "tiles_sent",
                    )
                }
                for r in last["ranks"]
            ],
            pixels=int(np.prod(lf.images.shape[:4])),
        )
        if comm.Get_size() == 1:
            t0 = time.perf_counter()
            lfdvr.render(vol, cam, tf, shading=True, brick_size=32)
            med["t_single_process"] = time.perf_counter() - t0
        Path(args.out).write_text(json.dumps(med))


def driver(args):
    mpirun = shutil.which(
        "mpirun", path=str(Path(sys.executable).parent) + os.pathsep + os.environ["PATH"]
    )
    if mpirun is None:
        sys.exit("mpirun not found: pip install 'lfdvr[mpi]'")
    env = dict(
        os.environ,
        OMP_NUM_THREADS="1",
        OMPI_ALLOW_RUN_AS_ROOT="1",
        OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
    )
    res = {}
    with tempfile.TemporaryDirectory() as tmp:
        for n in (1, 2):
            out = Path(tmp) / f"{n}.json"
            subprocess.run(
                [
                    mpirun,
                    "-n",
                    str(n),
                    "--oversubscribe",
                    sys.executable,
                    __file__,
                    "--worker",
                    "--out",
                    str(out),
                    "--size",
                    str(args.size),
                    "--reps",
                    str(args.reps),
                ],
                check=True,
                env=env,
                timeout=900,
            )
            res[n] = json.loads(out.read_text())
    print(
        f"workload: sines {args.size}^3 float32, shaded, bricks 32, 8x6 views of 96x128, "
        f"tiles 32; median of {args.reps}"
    )
    print(
        f"{'ranks':>5} {'render':>8} {'exchange':>9} {'composite':>10} {'gather':>8} {'total':>8} "
        f"{'MB sent':>8} {'tiles sent':>10} {'skipped':>8}"
    )
    for n, r in res.items():
        print(
            f"{n:>5} {r['t_render']:8.3f} {r['t_exchange']:9.4f} {r['t_composite']:10.4f} "
            f"{r['t_gather']:8.4f} {r['t_total']:8.3f} {r['bytes_sent'] / 1e6:8.2f} "
            f"{r['tiles_sent']:>10} "
            f"{r['tiles_skipped']:>8}"
        )
    one, two = res[1], res[2]
    print(f"single-process lfdvr.render: {one['t_single_process']:.3f} s")
    print(
        f"speed-up 2 ranks / 1 rank: total {one['t_total'] / two['t_total']:.2f}x, "
        f"render {one['t_render'] / two['t_render']:.2f}x"
    )
    # Cost model: render = c_s * samples of the slowest rank; exchange = a + b * bytes of the
    # busiest.
    c_s = one["t_render"] / one["samples"]
    worst = max(two["per_rank"], key=lambda r: r["samples"])
    print(
        f"model: {c_s * 1e9:.1f} ns/sample; "
        f"2-rank render predicted {c_s * worst['samples']:.3f} s "
        f"(slowest rank {worst['samples']} of {two['samples']} samples), "
        f"measured {two['t_render']:.3f} s"
    )
    print(
        "CPU seconds of each rank's render (1 rank / 2 ranks): "
        f"{[round(r['cpu_render'], 3) for r in one['per_rank']]} / "
        f"{[round(r['cpu_render'], 3) for r in two['per_rank']]}"
    )
    busiest = max(r["bytes_sent"] for r in two["per_rank"])
    print(
        f"exchange: busiest rank sent {busiest / 1e6:.2f} MB in {two['t_exchange']:.4f} s "
        "(tiling, packing and Alltoallv together: "
        f"{busiest / max(two['t_exchange'], 1e-9) / 1e9:.2f} GB/s)"
    )
    print(
        f"composite: {two['t_composite'] / max(two['pixels'], 1) * 1e9:.1f} ns "
        "per light-field pixel; "
        f"gather {two['t_gather']:.4f} s for {two['pixels'] * 16 / 1e6:.1f} MB"
    )


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=96)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    a = ap.parse_args()
    worker(a) if a.worker else driver(a)
