"""The `lfdvr` command line: render, demo, info, bench."""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

USER_ERRORS = (ValueError, TypeError, FileNotFoundError, ImportError, MemoryError, RuntimeError,
               OSError, KeyError)


def _pair(text: str, name: str) -> tuple[int, int]:
    try:
        a, b = text.lower().split("x")
        return int(a), int(b)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{name} must look like 8x6, got {text!r}") from None


def _views(text):
    return _pair(text, "views")


def _size(text):
    return _pair(text, "size")


def _add_render_options(p: argparse.ArgumentParser):
    p.add_argument("--views", type=_views, default=(8, 6), help="columns x rows of views (8x6)")
    size = p.add_mutually_exclusive_group()
    size.add_argument("--view-size", type=_size, help="pixels per view, WxH")
    size.add_argument("--total", type=_size, help="total resolution WxH, split by the views")
    p.add_argument("--tf", default="fire", help="preset (fire, bone, cool, grey) or a .json/.csv table")
    p.add_argument("--range", nargs=2, type=float, metavar=("LO", "HI"),
                   help="value range of the TF (default: the data's range)")
    p.add_argument("--step", type=float, help="sample distance in world units")
    p.add_argument("--shading", action="store_true", help="headlight Blinn-Phong shading")
    p.add_argument("--method", choices=["bricked", "octree", "naive"], default="bricked")
    p.add_argument("--backend", choices=["auto", "cpu", "cuda"], default="auto")
    p.add_argument("--brick-size", type=int)
    p.add_argument("--sampling", choices=["software", "hardware"],
                   help="CUDA only: hardware = 3D texture filtering (faster, looser; docs/cuda.md)")
    p.add_argument("--ert", type=float, default=1.0, help="early ray termination (1 = off)")
    p.add_argument("--orbit-step", type=int, default=0, help="rig position on the 50-step orbit")
    p.add_argument("--baseline", type=float, help="distance between neighbouring cameras")


def _camera(args, volume, horizontal_only=False):
    import lfdvr

    nu, nv = args.views
    kw = {}
    if args.baseline is not None:
        kw["baseline"] = (args.baseline, 0.0 if horizontal_only else args.baseline)
    if args.total is not None:
        return lfdvr.LightFieldCamera.orbit(volume, step=args.orbit_step, views=(nu, nv),
                                            total=args.total, **kw)
    return lfdvr.LightFieldCamera.orbit(volume, step=args.orbit_step, views=(nu, nv),
                                        view_size=args.view_size or (96, 128), **kw)


def _progress(iterable, total, desc):
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, unit="step", disable=None, leave=False)


def cmd_render(args) -> int:
    import lfdvr
    from lfdvr import io, scenes
    from lfdvr.transfer import load_transfer_function

    if (args.input is None) == (args.scene is None):
        raise ValueError("give an INPUT file (or pattern) or --scene NAME, not both or neither")
    if args.scene:
        steps = [scenes.get(args.scene, size=args.size, t=t) if args.scene != "marschner_lobb"
                 else scenes.get(args.scene, size=args.size) for t in np.linspace(0, 1, args.frames)]
        first = steps[0]
        source = iter(steps)
        count = len(steps)
    else:
        first = io.read_volume(args.input, dataset=args.dataset)
        source = args.input
        count = (io.probe(args.input, dataset=args.dataset).get("nframes") or 1) if os.path.exists(args.input) \
            else None
    tf = load_transfer_function(args.tf, tuple(args.range) if args.range else first.finite_range())
    cam = _camera(args, first)
    r = lfdvr.Renderer(cam, tf, method=args.method, backend=args.backend, step=args.step,
                       shading=True if args.shading else None, brick_size=args.brick_size,
                       ert=args.ert, sampling=args.sampling)
    os.makedirs(args.out, exist_ok=True)
    formats = set(args.formats.split(","))
    unknown = formats - {"grid", "views", "quilt", "exr", "npy", "mp4"}
    if unknown:
        raise ValueError(f"unknown output formats {sorted(unknown)}; "
                         "choose from grid, views, quilt, exr, npy, mp4")
    quilts = []
    t0 = time.perf_counter()
    frames = 0
    for frame in _progress(r.stream(source, dataset=args.dataset) if args.input else r.stream(source),
                           count, "render"):
        stem = os.path.join(args.out, f"{args.name}_{frame.index:04d}")
        images = frame.images
        if "grid" in formats:
            io.write_grid(images, stem + "_grid.png")
        if "views" in formats:
            io.write_views(images, stem + "_views", prefix="view")
        if "quilt" in formats:
            io.write_quilt(images, stem)
        if "exr" in formats:
            io.write_exr(io.grid(images), stem + ".exr")
        if "npy" in formats:
            io.write_npy(images, stem + ".npy")
        if "mp4" in formats:
            quilts.append(images)
        frames += 1
        stats = frame.light_field.stats
    if "mp4" in formats and quilts:
        io.write_quilt_video(quilts, os.path.join(args.out, f"{args.name}.mp4"), fps=args.fps)
    print(f"rendered {frames} step(s) of {cam.views[0]}x{cam.views[1]} views of "
          f"{cam.view_size[0]}x{cam.view_size[1]} px in {time.perf_counter() - t0:.1f} s "
          f"({stats['method']} on {stats['backend']}) to {args.out}/")
    return 0


def cmd_demo(args) -> int:
    from .demo import run_demo

    run_demo(args.out, size=args.size, steps=args.steps, backend=args.backend)
    return 0


def cmd_info(args) -> int:
    import lfdvr
    from lfdvr import _core
    from lfdvr.backends import cuda
    from lfdvr.render import _cache_bytes, default_brick_size

    print(f"lfdvr {lfdvr.__version__}")
    from lfdvr.backends import cpu

    print(f"cpu backend: {_core.max_threads()} OpenMP threads, SIMD {cpu.simd()} of {', '.join(_core.simd_isas())} "
          "(float32 volumes, unshaded; LFDVR_SIMD chooses)")
    for level in (2, 3):
        size = _cache_bytes(level)
        print(f"  L{level} cache: {size // 1024 if size else '?'} KiB")
    print(f"  default brick size (float32, 512^3 volume): {default_brick_size()}^3")
    if cuda.available():
        print(f"cuda backend: {cuda.describe()}")
    else:
        print(f"cuda backend: unavailable ({cuda.unavailable_reason()})")
    return 0


def cmd_bench(args) -> int:
    from .bench import run_bench

    studies = [s for s in args.studies.split(",") if s] if args.studies else None
    result = run_bench(args.preset, out=args.out, backend=args.backend, scene=args.scene, path=args.input,
                       dataset=args.dataset, size=args.size, steps=args.steps, repeats=args.repeats,
                       studies=studies, peer=not args.no_peer, stream=not args.no_stream,
                       plots=not args.no_plots,
                       argv=sys.argv[1:] if argv_is_cli() else None)
    return 1 if result["failed"] else 0


def argv_is_cli() -> bool:
    return os.path.basename(sys.argv[0]) in ("lfdvr", "__main__.py", "cli.py")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="lfdvr", description=(
        "Light-field direct volume rendering of streaming, time-varying volumes."))
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("render", help="render a volume file, a sequence or a built-in scene")
    p.add_argument("input", nargs="?", help="volume file, 4D file, glob or printf pattern")
    p.add_argument("--scene", help="built-in scene: supernova, heart, vortex, marschner_lobb")
    p.add_argument("--size", type=int, default=96, help="voxels per side of a built-in scene")
    p.add_argument("--frames", type=int, default=1, help="time steps of a built-in scene")
    p.add_argument("--dataset", help="dataset path inside an HDF5/Zarr file, or DICOM series")
    _add_render_options(p)
    p.add_argument("--formats", default="grid", help="comma list of grid,views,quilt,exr,npy,mp4")
    p.add_argument("--fps", type=int, default=10)
    p.add_argument("--out", default="out")
    p.add_argument("--name", default="lightfield")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("demo", help="the built-in time-varying supernova to a quilt video, "
                       "a still quilt and a grid image in out/")
    p.add_argument("--out", default="out")
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--steps", type=int, default=12)
    p.add_argument("--backend", choices=["auto", "cpu", "cuda"], default="auto")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("bench", help="the paper's experiments side by side: JSON, CSV, tables and plots",
                       description="Times naive, octree and bricked renderers interleaved over the rig's "
                       "orbit; see docs/benchmarks.md.")
    p.add_argument("--preset", choices=["quick", "cpu", "gpu", "paper"], default="quick",
                   help="quick: CI smoke run; cpu: ~6 min on 2 cores; gpu, paper: for a GPU")
    p.add_argument("--backend", choices=["cpu", "cuda", "auto"], default="cpu")
    p.add_argument("--out", help="results folder (default out/bench-PRESET)")
    p.add_argument("--scene", default="supernova", help="built-in scene (default supernova)")
    p.add_argument("--input", help="a volume file instead of the built-in scene")
    p.add_argument("--dataset", help="dataset path inside an HDF5/Zarr file")
    p.add_argument("--size", type=int, help="override every study's scene size")
    p.add_argument("--steps", type=int, help="orbit positions (of 50) per study")
    p.add_argument("--repeats", type=int, help="repetitions per configuration")
    p.add_argument("--studies", help="comma list: run only these studies of the preset")
    p.add_argument("--no-peer", action="store_true", help="skip the VTK peer quilt")
    p.add_argument("--no-stream", action="store_true", help="skip the streaming overlap measurement")
    p.add_argument("--no-plots", action="store_true", help="skip the matplotlib figures")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("info", help="backends, devices, caches and the chosen brick size")
    p.set_defaults(func=cmd_info)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("lfdvr: interrupted", file=sys.stderr)
        return 130
    except USER_ERRORS as exc:
        # A user's mistake is one readable line, never a traceback (LFDVR_DEBUG=1 shows it).
        if os.environ.get("LFDVR_DEBUG"):
            raise
        print(f"lfdvr: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
