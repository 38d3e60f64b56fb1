"""`lfdvr interleave`: a Looking Glass quilt to the display-native image, by the display's
calibration (for checking a display, printing a lenticular sheet, or showing the quilt
through any full-screen image viewer). See lfdvr.lenticular for the rules."""

from __future__ import annotations

import argparse
import contextlib
import os
import tempfile

import numpy as np

from .. import lenticular
from ..io.quilts import parse_quilt_name
from . import args as A


def add_parser(subparsers):
    p = subparsers.add_parser(
        "interleave",
        help="a Looking Glass quilt to the display-native image, by the display's calibration",
        description="Interleave a quilt PNG for a Looking Glass: per sub-pixel, the view its "
        "lenticule shows, from the display's visual.json (sub-pixel cells, view filtering, "
        "dimming, focus). Writes a screenW x screenH PNG. See docs/cli.md.",
    )
    p.add_argument("quilt", help="the quilt image (tile 0 bottom-left), e.g. scan_qs8x6a0.75.png")
    p.add_argument("--calibration", required=True, help="the display's visual.json")
    p.add_argument(
        "--columns",
        type=A.positive_int,
        help="the quilt's columns (default: from the _qsCxR file name or the quilt's metadata)",
    )
    p.add_argument("--rows", type=A.positive_int, help="the quilt's rows (give with --columns)")
    p.add_argument("--views", type=A.positive_int, help="views in the quilt (default: all tiles)")
    p.add_argument(
        "--filter",
        choices=lenticular.FILTERS,
        default=lenticular.DEFAULT_FILTER,
        help=f"view filtering (default {lenticular.DEFAULT_FILTER})",
    )
    p.add_argument(
        "--focus",
        type=A.number,
        default=0.0,
        help="horizontal shift of the outermost views, in tile widths (0)",
    )
    p.add_argument(
        "--dimming",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="dim the views at the cone's ends (default: on for Go and Spatial Displays)",
    )
    p.add_argument(
        "--edge-fade",
        type=A.non_negative_number,
        default=lenticular.EDGE_FADE,
        help=f"fade the screen's edges over this fraction ({lenticular.EDGE_FADE}; 0: off)",
    )
    p.add_argument("-o", "--output", required=True, help="the PNG to write")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output")
    p.set_defaults(func=run)
    return p


def quilt_layout_of(path) -> tuple[int, int, int | None] | None:
    """(columns, rows, views or None) from a quilt's `_qsCxR` name or its LKG metadata."""
    named = parse_quilt_name(path)
    meta = {}
    try:
        from ..io.writers import read_quilt_metadata

        meta = read_quilt_metadata(path)
    except (ValueError, OSError):
        pass
    views = meta.get("LKGNumViews") if isinstance(meta, dict) else None
    views = int(views) if isinstance(views, (int, float)) and views >= 1 else None
    if named:
        return named[0], named[1], views
    try:
        return int(meta["LKGColumns"]), int(meta["LKGRows"]), views
    except (KeyError, TypeError, ValueError):
        return None


def read_quilt(path) -> np.ndarray:
    """The quilt as (height, width, 3) uint8, any alpha composited over black (the
    display's own black)."""
    from PIL import Image

    with Image.open(path) as img:
        img.load()
        if img.mode in ("RGBA", "LA", "PA") or "transparency" in img.info:
            a = np.asarray(img.convert("RGBA"), np.float32)
            return np.rint(a[..., :3] * (a[..., 3:] / 255.0)).astype(np.uint8)
        return np.asarray(img.convert("RGB"))


def run(args) -> int:
    cal = lenticular.Calibration.load(args.calibration)
    if (args.columns is None) != (args.rows is None):
        raise ValueError("give both --columns and --rows, or neither")
    out = os.fspath(args.output)
    if not out.lower().endswith(".png"):
        raise ValueError(f"the output must be a .png file, got {out!r}")
    if os.path.exists(out) and not args.overwrite:
        raise ValueError(f"{out} exists (--overwrite replaces it)")
    if not os.path.exists(args.quilt):
        raise FileNotFoundError(f"no such quilt: {args.quilt}")
    views = args.views
    if args.columns is not None:
        cols, rows = args.columns, args.rows
    else:
        layout = quilt_layout_of(args.quilt)
        if layout is None:
            raise ValueError(
                f"{args.quilt} names no quilt layout (no _qsCxR in its name, no LKG "
                "metadata): give --columns and --rows"
            )
        cols, rows, meta_views = layout
        views = views or meta_views
    quilt = read_quilt(args.quilt)
    image = lenticular.interleave(
        quilt,
        cal,
        cols,
        rows,
        args.filter,
        focus=args.focus,
        dimming=args.dimming,
        edge_fade=args.edge_fade,
        views=views,
    )
    write_png(image, out)
    dimming = lenticular.default_dimming(cal) if args.dimming is None else args.dimming
    print(
        f"{out}: {cal.screen_w}x{cal.screen_h} from a {cols}x{rows} quilt "
        f"({views or cols * rows} views), filter {args.filter}, "
        f"dimming {'on' if dimming else 'off'}, focus {args.focus:g}"
    )
    return 0


def write_png(image, path) -> None:
    """Write to a temporary name in the target folder, then rename: the path holds either
    the old file or the whole new one, and an interrupted write leaves nothing behind."""
    from PIL import Image

    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix="." + os.path.basename(path) + ".", suffix=".png")
    try:
        with os.fdopen(fd, "wb") as f:
            Image.fromarray(np.ascontiguousarray(image)).save(f, format="PNG")
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # as a plain open() would make it, not mkstemp's 0600
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
