"""The `lfdvr` command line: render, demo, info, bench (and any subcommand a module adds
through `add_parser(subparsers)`). A user's mistake is one line on stderr and exit code 2."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from .. import _core
from .._machine import cache_bytes
from .._params import default_brick_size
from .._simd import simd_isa
from .._version import __version__
from ..backends import cuda, webgpu
from ..bench import run_bench
from . import args as A
from .demo import run_demo

USER_ERRORS = (
    ValueError,
    TypeError,
    FileNotFoundError,
    ImportError,
    MemoryError,
    RuntimeError,
    OSError,
    KeyError,
)

# Modules that add a subcommand with `add_parser(subparsers)` (each sets `func` on its parser);
# a module that is not there (an optional part) is skipped.
SUBCOMMAND_MODULES = (
    "lfdvr.cli.render",
    "lfdvr.cli.view",
    "lfdvr.cli.interleave",
    "lfdvr.cli.bridge",
)


def cmd_demo(args) -> int:
    run_demo(
        args.out, size=args.size, steps=args.steps, backend=args.backend, overwrite=args.overwrite
    )
    return 0


def cmd_info(args) -> int:
    if args.file:
        from ..file_info import describe, lines

        inputs = args.file[0] if len(args.file) == 1 else list(args.file)
        for line in lines(describe(inputs, dataset=args.dataset), " ".join(args.file)):
            print(line)
        return 0
    print(f"lfdvr {__version__}")
    print(
        f"cpu backend: {_core.max_threads()} OpenMP threads, SIMD {simd_isa()} of "
        f"{', '.join(_core.simd_isas())} (float32 volumes; LFDVR_SIMD chooses)"
    )
    for level in (2, 3):
        size = cache_bytes(level)
        print(f"  L{level} cache: {size // 1024 if size else '?'} KiB")
    print(f"  default brick size (float32, 512^3 volume): {default_brick_size()}^3")
    if cuda.available():
        print(f"cuda backend: {cuda.describe()}")
    else:
        print(f"cuda backend: unavailable ({cuda.unavailable_reason()})")
    for line in webgpu.report():
        print(line)
    return 0


def cmd_bench(args) -> int:
    studies = [s for s in args.studies.split(",") if s] if args.studies else None
    result = run_bench(
        args.preset,
        out=args.out,
        backend=args.backend,
        scene=args.scene,
        path=args.input,
        dataset=args.dataset,
        size=args.size,
        steps=args.steps,
        repeats=args.repeats,
        studies=studies,
        peer=not args.no_peer,
        stream=not args.no_stream,
        plots=not args.no_plots,
        argv=sys.argv[1:] if argv_is_cli() else None,
    )
    return 1 if result["failed"] else 0


def argv_is_cli() -> bool:
    return os.path.basename(sys.argv[0]) in ("lfdvr", "__main__.py", "commands.py")


def _add_demo(sub):
    p = sub.add_parser(
        "demo",
        help="the built-in time-varying supernova to a quilt video, "
        "a still quilt and a grid image in out/",
    )
    p.add_argument("--out", default="out")
    p.add_argument("--size", type=A.positive_int, default=128, help="voxels per side (128)")
    p.add_argument("--steps", type=A.positive_int, default=12, help="time steps (12)")
    p.add_argument("--backend", choices=["auto", "cpu", "cuda", "webgpu"], default="auto")
    p.add_argument(
        "--overwrite", action="store_true", help="replace an earlier demo's files in --out"
    )
    p.set_defaults(func=cmd_demo)


def _add_bench(sub):
    p = sub.add_parser(
        "bench",
        help="the paper's experiments side by side: JSON, CSV, tables and plots",
        description="Times naive, octree and bricked renderers interleaved over the rig's "
        "orbit; see docs/benchmarks.md.",
    )
    p.add_argument(
        "--preset",
        choices=["quick", "cpu", "gpu", "paper"],
        default="quick",
        help="quick: CI smoke run; cpu: ~6 min on 2 cores; gpu, paper: for a GPU",
    )
    p.add_argument("--backend", choices=["cpu", "cuda", "webgpu", "auto"], default="cpu")
    p.add_argument("--out", help="results folder (default out/bench-PRESET)")
    p.add_argument("--scene", default="supernova", help="built-in scene (default supernova)")
    p.add_argument("--input", help="a volume file instead of the built-in scene")
    p.add_argument("--dataset", help="dataset path inside an HDF5/Zarr file")
    p.add_argument("--size", type=A.positive_int, help="override every study's scene size")
    p.add_argument("--steps", type=A.positive_int, help="orbit positions (of 50) per study")
    p.add_argument("--repeats", type=A.positive_int, help="repetitions per configuration")
    p.add_argument("--studies", help="comma list: run only these studies of the preset")
    p.add_argument("--no-peer", action="store_true", help="skip the VTK peer quilt")
    p.add_argument(
        "--no-stream", action="store_true", help="skip the streaming overlap measurement"
    )
    p.add_argument("--no-plots", action="store_true", help="skip the matplotlib figures")
    p.set_defaults(func=cmd_bench)


def _add_info(sub):
    p = sub.add_parser(
        "info",
        help="backends, devices, caches and the chosen brick size; with FILE, what the file holds",
        description="Without FILE: lfdvr's backends, devices, caches and brick size. With "
        "FILE (a volume file, 4D file, pattern, folder, or several files as a sequence): its "
        "shape, sample type, spacing, orientation, time steps and frame time, the first "
        "step's value range and percentiles, and a --tf and --range to start from.",
    )
    p.add_argument("file", nargs="*", metavar="FILE", help="a volume file (optional)")
    p.add_argument("--dataset", help="dataset path inside an HDF5/Zarr file, or DICOM series")
    p.set_defaults(func=cmd_info)


def _subcommand_adders():
    for name in SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name is not None and name.startswith(exc.name):
                continue  # that optional part is not installed
            raise
        yield module.add_parser
    yield from (_add_demo, _add_info, _add_bench)


def build_parser() -> argparse.ArgumentParser:
    parser = A.OneLineParser(
        prog="lfdvr",
        description=("Light-field direct volume rendering of streaming, time-varying volumes."),
    )
    parser.add_argument("--version", action="version", version=f"lfdvr {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in _subcommand_adders():
        add(sub)
    return parser


def main(argv=None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except SystemExit as exc:  # argparse: --help, --version, one-line errors (code 2)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    except KeyboardInterrupt:
        print("lfdvr: interrupted", file=sys.stderr)
        return 130
    except USER_ERRORS as exc:
        # A user's mistake is one readable line, never a traceback (LFDVR_DEBUG=1 shows it).
        if os.environ.get("LFDVR_DEBUG"):
            raise
        message = " ".join(str(exc).split()) or type(exc).__name__
        print(f"lfdvr: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
