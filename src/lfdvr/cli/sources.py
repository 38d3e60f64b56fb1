"""The stream inputs of `lfdvr render` and `lfdvr view`: ``adios2:PATH`` and
``igtl://HOST:PORT[/DEVICE]``, with their options (docs/sources.md)."""

from __future__ import annotations

import argparse
import os

from ..sources import is_uri, open_uri, parse_igtl, split_uri
from ..sources._common import require
from . import args as A

OPTIONS = ("var", "engine", "params", "timeout", "igtl_device")


def _engine(text) -> str:
    from ..sources._adios2 import ENGINES

    name = ENGINES.get(str(text).upper())
    if name is None:
        raise argparse.ArgumentTypeError(f"expected SST, BP5, BP4 or BPFile, got {text!r}")
    return name


def params(text) -> dict[str, str]:
    """'K=V,K=V' -> {K: V}."""
    out = {}
    for item in str(text).split(","):
        if not item.strip():
            continue
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise argparse.ArgumentTypeError(f"expected K=V,K=V,..., got {text!r}")
        out[key.strip()] = value.strip()
    return out


def add_arguments(parser: argparse.ArgumentParser):
    g = parser.add_argument_group(
        "stream inputs (INPUT adios2:PATH or igtl://HOST:PORT[/DEVICE]; docs/sources.md)"
    )
    g.add_argument("--var", metavar="NAME", help="adios2: the 3D variable to render")
    g.add_argument(
        "--engine",
        type=_engine,
        metavar="SST|BP5|BP4",
        help="adios2: the engine (default: a BP file when PATH exists, else SST)",
    )
    g.add_argument(
        "--params", type=params, metavar="K=V,...", help="adios2: the engine's parameters"
    )
    g.add_argument(
        "--timeout",
        type=A.positive_number,
        metavar="SECONDS",
        help="end the stream when no step comes for this long (default: wait)",
    )
    g.add_argument("--igtl-device", metavar="NAME", help="igtl: only this device's IMAGE messages")


def check(args, error) -> bool:
    """Whether INPUT is a stream (its options checked; `error(message)` stops with one line).
    For `lfdvr render`, the outputs' name is the stream's when --name is not given."""
    given = [o for o in OPTIONS if getattr(args, o, None) is not None]
    if not is_uri(args.input):
        if given:
            flags = ", ".join("--" + o.replace("_", "-") for o in given)
            error(f"{flags}: for adios2:PATH and igtl://HOST:PORT inputs only")
        return False
    try:
        kind, target = split_uri(args.input)
        if kind == "igtl":
            host, port, _ = parse_igtl(target)
    except ValueError as exc:
        error(str(exc))
    wrong = [o for o in given if (o == "igtl_device") != (kind == "igtl") and o != "timeout"]
    if wrong:
        flags = ", ".join("--" + o.replace("_", "-") for o in wrong)
        error(f"{flags}: not for {kind} inputs")
    if kind == "adios2" and not args.var:
        error(f"{args.input}: give the variable to render, --var NAME")
    if getattr(args, "dataset", None) is not None:
        error("--dataset is for HDF5, Zarr and DICOM files, not a stream")
    try:
        require("adios2" if kind == "adios2" else "pyigtl", f"the input {args.input}")
    except ImportError as exc:
        error(str(exc))
    if hasattr(args, "name") and args.name is None:
        from ..outputs import input_stem

        args.name = input_stem(target) if kind == "adios2" else f"igtl_{host}_{port}"
    return True


def open_stream(args, mode: str, box=None):
    """The source INPUT names, in `mode` ("lossless" or "latest"); `box` (ADIOS2 only) is
    the selection each step is read through."""
    from .progress import log

    kind, target = split_uri(args.input)
    if kind == "adios2":
        sst = (args.engine or ("BPFile" if os.path.exists(target) else "SST")) == "SST"
        waits_for = target + ".sst" if sst else target
        if not os.path.exists(waits_for):
            log(f"waiting for the writer of {args.input} ({waits_for} appears when it starts)")
        return open_uri(
            args.input,
            variable=args.var,
            engine=args.engine,
            params=args.params,
            timeout=args.timeout,
            mode=mode,
            box=box,
        )
    log(f"connecting to {args.input}")
    return open_uri(args.input, device=args.igtl_device, timeout=args.timeout, mode=mode)
