"""`lfdvr view`: serve a live light field of a file or a built-in scene to a browser."""

from __future__ import annotations

import argparse

from ..io.devices import DISPLAYS
from ..viewer.rig import PRESETS
from . import sources as stream_cli
from .args import calibration_display, number, pair

VIEW_HEIGHT = 128  # default pixels per view: interactive on a CPU


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "view",
        help="a live light field in the browser (or on a Looking Glass)",
        description="Renders a volume stream and serves it to a browser page with parallax, "
        "playback, camera and transfer-function controls; see docs/viewer.md.",
    )
    p.add_argument(
        "input",
        nargs="*",
        metavar="INPUT",
        help="volume file, 4D file, glob or printf pattern; several files are a sequence; "
        "or a stream: adios2:PATH, igtl://HOST:PORT",
    )
    p.add_argument("--scene", help="built-in scene: supernova, heart, vortex, marschner_lobb")
    p.add_argument("--size", type=int, default=96, help="voxels per side of a built-in scene")
    p.add_argument("--frames", type=int, default=24, help="time steps of a built-in scene")
    p.add_argument("--dataset", help="dataset path inside an HDF5/Zarr file, or DICOM series")
    rig = p.add_mutually_exclusive_group()
    rig.add_argument(
        "--quilt", type=pair("--quilt"), help="horizontal rig shown as a COLSxROWS quilt (8x6)"
    )
    rig.add_argument("--views", type=pair("--views"), help="a 2D grid of COLSxROWS views (5x5)")
    rig.add_argument(
        "--device", choices=sorted(DISPLAYS), help="a Looking Glass's quilt and aspect"
    )
    p.add_argument("--view-size", type=pair("--view-size"), help="pixels per view, WxH")
    p.add_argument(
        "--tf",
        default="fire",
        help=f"starting preset: {', '.join(PRESETS)} or a matplotlib colormap (fire)",
    )
    p.add_argument(
        "--range",
        nargs=2,
        type=number,
        metavar=("LO", "HI"),
        help="value range of the TF (default: the TF's own, else the 0.5-99.5 "
        "percentiles of the first step, as lfdvr render)",
    )
    p.add_argument("--backend", choices=["auto", "cpu", "cuda", "webgpu"], default="auto")
    p.add_argument("--shading", action="store_true", help="headlight Blinn-Phong shading")
    p.add_argument(
        "--render",
        choices=["auto", "client", "server"],
        default="auto",
        help="where the light field is drawn: the page's GPU (WebGPU) or this process "
        "(auto: the page where it has a hardware WebGPU adapter)",
    )
    p.add_argument(
        "--lossless",
        action="store_true",
        help="render every step (default: the latest, dropping steps that wait)",
    )
    p.add_argument("--fps", type=float, default=0.0, help="playback limit (0: as fast as rendered)")
    p.add_argument(
        "--calibration",
        help="Looking Glass visual.json for the lenticular mode; its display (by the "
        "serial) is the rig when no --device, --quilt or --views is given",
    )
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to bind; anything but loopback requires the printed token",
    )
    p.add_argument("--port", type=int, default=0, help="port (default: a free one)")
    p.add_argument("--no-browser", action="store_true", help="do not open a browser")
    stream_cli.add_arguments(p)
    p.set_defaults(func=run)
    return p


def rig_of(args) -> tuple[tuple[int, int], tuple[int, int], tuple[int, int] | None]:
    """(views, view_size, quilt) from the command line."""
    if args.views:
        views, quilt, aspect = args.views, None, 1.0
    elif args.device:
        d = DISPLAYS[args.device]
        quilt, aspect = (d.columns, d.rows), d.aspect
        views = (quilt[0] * quilt[1], 1)
    else:
        quilt, aspect = args.quilt or (8, 6), 0.75
        views = (quilt[0] * quilt[1], 1)
    size = args.view_size or (max(8, round(VIEW_HEIGHT * aspect)), VIEW_HEIGHT)
    return views, size, quilt


def _refuse(message):
    raise ValueError(message)


def run(args) -> int:
    import time

    from .. import viewer
    from .._camera import LightFieldCamera
    from ..viewer.api import starting_edit
    from ..viewer.calibration import load_calibration
    from ..viewer.timeline import Steps

    if isinstance(args.input, list):  # INPUT...: none, one path or pattern, or a sequence
        args.input = args.input[0] if len(args.input) == 1 else args.input or None
    if (args.input is None) == (args.scene is None):
        raise ValueError("give an INPUT file (or pattern) or --scene NAME, not both or neither")
    if args.calibration:
        implied = calibration_display(args.calibration, args.device)
        if implied is not None and not (args.device or args.quilt or args.views):
            args.device = implied.name
    if args.scene:
        steps = Steps.scene(args.scene, args.size, args.frames)
    elif stream_cli.check(args, _refuse):
        mode = "lossless" if args.lossless else "latest"
        steps = Steps.from_source(stream_cli.open_stream(args, mode=mode))
    elif isinstance(args.input, list):
        from ..io import read_sequence

        steps = Steps.from_source(read_sequence(args.input, dataset=args.dataset))
    else:
        steps = Steps.from_source(args.input, dataset=args.dataset)
    views, size, quilt = rig_of(args)
    calibration = load_calibration(args.calibration) if args.calibration else None
    first = steps.get(0)
    value_range = tuple(args.range) if args.range else None
    tf = starting_edit(args.tf, first, value_range).transfer_function()
    # lfdvr render's rig: the same view of the same data from both commands.
    cone = DISPLAYS[args.device].view_cone if args.device else None
    camera = LightFieldCamera.orbit(first, views=views, view_size=size, tf=tf, view_cone=cone)
    handle = viewer.view(
        steps,
        camera,
        args.tf,
        value_range=value_range,
        quilt=quilt,
        mode="lossless" if args.lossless else "latest",
        host=args.host,
        port=args.port,
        calibration=calibration,
        open_browser=not args.no_browser,
        backend=args.backend,
        shading=True if args.shading else None,
        render=args.render,
    )
    handle.server.player.set_fps(args.fps)
    print(
        f"lfdvr view: serving {views[0]}x{views[1]} views of {size[0]}x{size[1]} px at\n"
        f"  {handle.url}\n(Ctrl-C stops)",
        flush=True,
    )
    try:
        while True:
            time.sleep(3600)
    finally:
        handle.close()
