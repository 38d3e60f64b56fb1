#!/usr/bin/env python3
"""Backends side by side in one run: the same light fields rendered by each backend in
turn, interleaved, so that both see the same machine state.

    python profiling/backend_ratios.py                         # cpu vs webgpu, 96^3, Portrait/4
    python profiling/backend_ratios.py --backends cpu,cuda,webgpu --size 512 --views 32x32 \\
        --total 1024x1024 --out results/backends.json

For every renderer (naive, octree, bricked) it prints the median wall time per light
field of each backend, each backend's ratio to the first, and where a backend reports
device times (CUDA events, WebGPU timestamp queries) the median device render time.
The images are checked against the first backend's (max abs difference). On a software
adapter (lavapipe, SwiftShader) WebGPU times are CPU times: a ratio to the CPU backend,
not a GPU figure.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

import numpy as np

import lfdvr
from lfdvr import scenes


def pair(text):
    a, b = (int(v) for v in text.lower().split("x"))
    return a, b


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--backends", default="cpu,webgpu")
    ap.add_argument("--methods", default="naive,octree,bricked")
    ap.add_argument("--scene", default="supernova")
    ap.add_argument("--size", type=int, default=96)
    ap.add_argument("--tf", default="fire", help="transfer-function preset (fire)")
    ap.add_argument("--views", type=pair, default=(8, 6), help="columns x rows (8x6)")
    ap.add_argument("--view-size", type=pair, default=(105, 140), help="W x H per view")
    ap.add_argument("--total", type=pair, help="total resolution instead of --view-size")
    ap.add_argument("--shading", action="store_true")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", help="write the results as JSON here")
    args = ap.parse_args(argv)

    vol = scenes.get(args.scene, size=args.size, t=0.5)
    tf = lfdvr.TransferFunction.preset(args.tf)
    view_size = args.view_size
    if args.total:
        view_size = (args.total[0] // args.views[0], args.total[1] // args.views[1])
    cam = lfdvr.LightFieldCamera.orbit(vol, step=0, views=args.views, view_size=view_size)
    backends = args.backends.split(",")
    shading = True if args.shading else None
    rows = []
    print(
        f"{args.scene} {args.size}^3, {args.views[0]}x{args.views[1]} views of "
        f"{view_size[0]}x{view_size[1]}, shading {'on' if shading else 'off'}, "
        f"median of {args.repeats}"
    )
    for method in args.methods.split(","):
        times = {b: [] for b in backends}
        device = {b: [] for b in backends}
        images, names = {}, {}
        for b in backends:  # warm-up: pipelines, modules, caches
            lf = lfdvr.render(vol, cam, tf, method=method, backend=b, shading=shading)
            images[b] = lf.images
            names[b] = lf.stats.get("device", platform.processor() or "cpu")
        for _ in range(args.repeats):
            for b in backends:
                t0 = time.perf_counter()
                lf = lfdvr.render(vol, cam, tf, method=method, backend=b, shading=shading)
                times[b].append(time.perf_counter() - t0)
                if lf.stats.get("timing") in ("timestamp queries",) or b == "cuda":
                    device[b].append(lf.stats["t_render"] + lf.stats.get("t_composite", 0.0))
        base = statistics.median(times[backends[0]])
        for b in backends:
            med = statistics.median(times[b])
            dev = statistics.median(device[b]) if device[b] else None
            diff = float(np.abs(images[b] - images[backends[0]]).max())
            row = dict(
                method=method,
                backend=b,
                device=names[b],
                seconds=med,
                ratio_to_first=med / base,
                device_render_seconds=dev,
                max_abs_diff=diff,
            )
            rows.append(row)
            print(
                f"  {method:8s} {b:7s} {med:8.3f} s  {med / base:6.2f}x {backends[0]}"
                + (f"  device render {dev:.3f} s" if dev is not None else "")
                + f"  max |diff| {diff:.1e}  ({names[b]})"
            )
    if args.out:
        with open(args.out, "w") as f:
            json.dump(dict(args=vars(args) | {"views": args.views}, rows=rows), f, indent=1)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
