"""`lfdvr bridge`: Looking Glass Bridge's displays, their calibrations, and quilts cast to
them (lfdvr.bridge)."""

from __future__ import annotations

import json
import os

from ..bridge import Bridge
from ..io.quilts import parse_quilt_name
from . import args as A


def add_parser(subparsers):
    p = subparsers.add_parser(
        "bridge",
        help="Looking Glass Bridge: list displays, save a calibration, cast a quilt",
        description="Talks to Looking Glass Bridge on this machine (localhost:33334, or "
        "--url / $LFDVR_BRIDGE_URL). See docs/cli.md.",
    )
    p.add_argument("--url", help="Bridge's address (default localhost:33334)")
    sub = p.add_subparsers(dest="bridge_command", required=True)
    sub.add_parser("displays", help="the displays Bridge drives, with their quilts")
    cal = sub.add_parser("calibration", help="a display's calibration as visual.json")
    cal.add_argument("--display", type=A.integer, default=0, help="display index (0)")
    cal.add_argument("-o", "--output", help="write it here (default: print it)")
    cast = sub.add_parser("cast", help="show a quilt image or video on the display")
    cast.add_argument("quilt", help="a quilt file, e.g. scan_qs8x6a0.75.png or .mp4")
    cast.add_argument("--columns", type=A.positive_int, help="default: from the file name")
    cast.add_argument("--rows", type=A.positive_int, help="default: from the file name")
    cast.add_argument("--aspect", type=A.positive_number, help="default: from the file name")
    cast.add_argument("--display", type=A.integer, default=-1, help="display index (-1: every one)")
    cast.add_argument("--focus", type=A.number, default=0.0, help="Bridge's focus (0)")
    p.set_defaults(func=run)
    return p


def quilt_of(path, columns=None, rows=None, aspect=None) -> tuple[int, int, float, int | None]:
    """(columns, rows, aspect, views) of a quilt file: the arguments, else its `_qsCxRaA`
    name or (for images) its metadata; a ValueError saying what is missing."""
    from .interleave import quilt_layout_of

    views = None
    if columns is None or rows is None:
        layout = quilt_layout_of(path) if os.path.isfile(path) else None
        if layout is None:
            raise ValueError(
                f"{path}: no quilt layout in its name (_qsCxR) or metadata; give --columns "
                "and --rows"
            )
        columns, rows, views = layout
    if aspect is None:
        named = parse_quilt_name(path)
        if not named or named[2] is None:
            raise ValueError(f"{path}: no aspect in its name (_qsCxRaA); give --aspect")
        aspect = named[2]
    return int(columns), int(rows), float(aspect), views


def run(args) -> int:
    """One request to Bridge; its errors (BridgeError, a RuntimeError) are the command line's
    one-line user errors."""
    bridge = Bridge(args.url)
    if args.bridge_command == "displays":
        shown = bridge.displays()
        if not shown:
            print("Looking Glass Bridge drives no display")
        for d in shown:
            cal = d.get("calibration") or {}
            serial = cal.get("serial", {})
            serial = serial.get("value", serial) if isinstance(serial, dict) else serial
            quilt = d.get("default_quilt") or {}
            print(
                f"display {d.get('index')}: {d.get('hardwareVersion') or '?'} "
                f"(serial {serial or '?'}, {d.get('state') or '?'}); default quilt "
                f"{json.dumps(quilt) if quilt else 'not given'}"
            )
    elif args.bridge_command == "calibration":
        text = json.dumps(bridge.calibration(args.display), indent=1) + "\n"
        if args.output:
            from ..io.writers import atomic_output

            with atomic_output(args.output) as out:
                out.file.write(text.encode())
            print(f"wrote {args.output}")
        else:
            print(text, end="")
    else:
        columns, rows, aspect, views = quilt_of(args.quilt, args.columns, args.rows, args.aspect)
        bridge.cast(args.quilt, columns, rows, aspect, views, args.focus, args.display)
        print(f"cast {args.quilt} ({columns}x{rows} quilt, aspect {aspect:g}) to the display")
    return 0
