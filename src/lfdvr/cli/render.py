"""`lfdvr render`: a file, a sequence or a built-in scene to light-field images, Looking Glass
quilts and quilt videos, EXR and .npy.

Everything that can be checked without the data is checked first (arguments, output
formats against the rig, the transfer function, the writers' libraries, the render
options and the light field's memory), so that a mistake never costs a render.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import os
import time
import types

import numpy as np

from .. import _memory, io, outputs, scenes
from .._camera import LightFieldCamera
from .._stream import Frame, Renderer
from .._transfer import TransferSpec, percentile_range, preset_names
from ..io.devices import NAMES, display
from ..io.quilts import quilt_filename, quilt_layout
from ..io.readers import detect_format, expand_pattern
from ..io.writers import QuiltVideoWriter
from . import args as A
from . import render_mpi as mpi
from . import sources as stream_cli
from .progress import Progress, log

FORMATS = ("grid", "views", "quilt", "exr", "npy", "mp4")
QUILT_FORMATS = {"quilt", "mp4"}  # these need a horizontal-only rig
DEFAULT_VIEW_SIZE = (96, 128)
DEFAULT_FPS = 10.0
PREVIEW_PIXELS = 32  # --preview: longest side of a view
PREVIEW_SIZE = 32  # --preview: voxels per side of a scene
PREVIEW_STEPS = 2
SCENE_BYTES_PER_VOXEL = scenes.BYTES_PER_VOXEL  # a float32 scene and its generator's temporaries


def add_parser(subparsers):
    p = subparsers.add_parser(
        "render",
        help="render a volume file, a sequence or a built-in scene",
        description="Render a volume file, a 4D file, a sequence of files (glob or printf "
        "pattern) or a built-in scene into light-field images, Looking Glass quilts and quilt "
        "videos. See docs/cli.md.",
    )
    p.add_argument(
        "input",
        nargs="*",
        metavar="INPUT",
        help="volume file, 4D file, glob ('frames/*.nrrd') or "
        "printf pattern ('step_%%03d.nrrd'), or a folder; several files are a sequence; "
        "or a stream: adios2:PATH, igtl://HOST:PORT",
    )
    p.add_argument("--scene", help="built-in scene: supernova, heart, vortex, marschner_lobb")
    p.add_argument("--size", type=A.positive_int, help="voxels per side of a built-in scene (96)")
    p.add_argument("--frames", type=A.positive_int, help="time steps of a built-in scene (1)")
    p.add_argument("--dataset", help="dataset path inside an HDF5/Zarr file, or DICOM series")

    rig = p.add_argument_group("rig (one of)")
    kind = rig.add_mutually_exclusive_group()
    kind.add_argument(
        "--views",
        type=A.pair("views"),
        help="full-parallax rig: columns x rows of views (default 8x6), for "
        "grid, views, exr and npy; UVx1 is horizontal-only and makes quilts too",
    )
    kind.add_argument(
        "--quilt",
        type=A.pair("quilt"),
        metavar="CxR",
        help="Looking Glass quilt: C*R horizontal-only views laid out C x R",
    )
    kind.add_argument(
        "--device",
        type=str.lower,
        metavar="NAME",
        help="Looking Glass display: its quilt layout, tile size and view cone "
        f"({', '.join(NAMES)})",
    )
    rig.add_argument(
        "--calibration",
        metavar="VISUAL_JSON",
        help="a Looking Glass's visual.json: its display (by the serial) is the rig "
        "when no --device, --quilt or --views is given",
    )
    size = rig.add_mutually_exclusive_group()
    size.add_argument(
        "--view-size",
        type=A.pair("view size"),
        metavar="WxH",
        help="pixels per view (default 96x128, or the device's tile)",
    )
    size.add_argument(
        "--total",
        type=A.pair("total"),
        metavar="WxH",
        help="total resolution split by the views (a quilt's size for --quilt)",
    )

    cam = p.add_argument_group("camera (default: the whole volume in every view)")
    cam.add_argument(
        "--orbit-step",
        type=A.integer,
        default=0,
        help="rig position on the 50-step orbit about the up axis",
    )
    cam.add_argument(
        "--up",
        type=A.up_vector,
        help="up axis: +z, -y, ... or x,y,z (default: superior for oriented medical data, else +y)",
    )
    cam.add_argument(
        "--elevation", type=A.elevation, default=15.0, help="degrees above the orbit plane (15)"
    )
    cam.add_argument(
        "--distance",
        type=A.positive_number,
        help="from the volume's centre (default: framed with --fov)",
    )
    cam.add_argument("--zoom", type=A.positive_number, help="magnify the framed views (2: twice)")
    cam.add_argument(
        "--fov",
        type=A.angle_below(180, "--fov"),
        help="vertical field of view in degrees (default 30, or framed to --distance)",
    )
    cam.add_argument(
        "--view-cone",
        type=A.angle_below(170, "--view-cone"),
        help="degrees between the outermost views (default 40 for quilts, the "
        "device's, 20 for full-parallax grids)",
    )
    cam.add_argument(
        "--baseline",
        type=A.non_negative_number,
        help="distance between neighbouring cameras (instead of --view-cone)",
    )
    cam.add_argument(
        "--focus",
        type=A.positive_number,
        help="distance to the zero-parallax plane (default: through the centre)",
    )

    look = p.add_argument_group("transfer function and background")
    look.add_argument(
        "--tf",
        default="fire",
        help=f"{', '.join(preset_names())}, any matplotlib colormap, or a .json/.csv table",
    )
    look.add_argument(
        "--range",
        nargs=2,
        type=A.number,
        metavar=("LO", "HI"),
        help="value range of the TF (default: the TF's own, else the 0.5-99.5 "
        "percentiles of the first step)",
    )
    look.add_argument(
        "--background",
        type=A.colour,
        help="black, white, #rrggbb, r,g,b or none (default: transparent "
        "grids and views, black quilts and videos)",
    )

    opt = p.add_argument_group("rendering")
    opt.add_argument("--step", type=A.positive_number, help="sample distance in world units")
    opt.add_argument("--shading", action="store_true", help="headlight Blinn-Phong shading")
    opt.add_argument(
        "--distributed",
        action="store_true",
        help="under mpirun: the ranks split the volume's bricks and composite each "
        "view in visibility order; rank 0 writes the files (docs/distributed.md)",
    )
    opt.add_argument(
        "--stall-timeout",
        type=A.positive_number,
        default=300.0,
        metavar="SECONDS",
        help="with --distributed: a rank that waits this long for another rank at any "
        "stage aborts the job, saying which stage (default 300)",
    )
    opt.add_argument(
        "--jitter",
        action="store_true",
        help="start each ray's samples at its own fraction of a step: no wood-grain "
        "rings (docs/conventions.md)",
    )
    opt.add_argument("--method", choices=["bricked", "octree", "naive"], default="bricked")
    opt.add_argument("--backend", choices=["auto", "cpu", "cuda", "webgpu"], default="auto")
    opt.add_argument("--brick-size", type=A.positive_int)
    opt.add_argument(
        "--sampling",
        choices=["software", "hardware"],
        help="CUDA and WebGPU: hardware = 3D texture filtering (faster, looser; docs/cuda.md)",
    )
    opt.add_argument(
        "--ert",
        type=A.positive_number,
        default=1.0,
        help="early ray termination threshold in (0, 1] (1 = off)",
    )

    out = p.add_argument_group("output")
    out.add_argument("--formats", default="grid", help="comma list of " + ",".join(FORMATS))
    out.add_argument(
        "--fps", type=A.positive_number, help="video frame rate (default: the file's, else 10)"
    )
    out.add_argument(
        "--cast",
        action="store_true",
        help="show the written quilt (the video where one is written) on the Looking Glass "
        "through Looking Glass Bridge (lfdvr bridge)",
    )
    out.add_argument("--out", default="out", help="output folder (out)")
    out.add_argument(
        "--name",
        help="file name stem (default: the input's name, scan for scan.nii.gz, or the scene's)",
    )
    out.add_argument(
        "--overwrite", action="store_true", help="replace outputs that exist (default: refuse)"
    )
    out.add_argument(
        "--preview",
        action="store_true",
        help=f"a quick check of the command: at most {PREVIEW_STEPS} steps, views of "
        f"at most {PREVIEW_PIXELS} px, scenes of {PREVIEW_SIZE}^3, written as "
        f"NAME{outputs.PREVIEW_SUFFIX}* (replacing an earlier preview)",
    )
    stream_cli.add_arguments(p)
    p.set_defaults(func=run, parser=p)
    return p


@dataclasses.dataclass
class Rig:
    views: tuple[int, int]
    view_size: tuple[int, int]
    layout: tuple[int, int] | None  # quilt columns, rows (None: not a horizontal-only rig)
    aspect: float  # the quilt's aspect (display's, or view W/H)
    view_cone: float | None


def _rig(args, formats, error) -> Rig:

    aspect = None
    cone = args.view_cone
    if args.device is not None:
        try:
            d = display(args.device)
        except ValueError as exc:
            error(str(exc))
        views, layout, aspect = (d.views, 1), (d.columns, d.rows), d.aspect
        size = d.tile_size
        cone = d.view_cone if cone is None and args.baseline is None else cone
    elif args.quilt is not None:
        c, r = args.quilt
        views, layout, size = (c * r, 1), (c, r), DEFAULT_VIEW_SIZE
    else:
        views = args.views or (8, 6)
        size = args.view_size or DEFAULT_VIEW_SIZE
        layout = quilt_layout(views[0], aspect=size[0] / size[1]) if views[1] == 1 else None
    if args.view_size is not None:
        size = args.view_size
    elif args.total is not None:
        tw, th = args.total
        cols, rows = layout if layout is not None else views
        if layout is None and (tw % cols or th % rows):
            error(f"--total {tw}x{th} is not divisible by --views {cols}x{rows}")
        size = (tw // cols, th // rows)
        if min(size) < 1:
            error(f"--total {tw}x{th} leaves no pixels for {cols}x{rows} tiles")
    if args.preview:
        scale = min(1.0, PREVIEW_PIXELS / max(size))
        size = (max(1, round(size[0] * scale)), max(1, round(size[1] * scale)))
    if formats & QUILT_FORMATS and layout is None:
        needs = sorted(formats & QUILT_FORMATS)
        verb = "needs" if len(needs) == 1 else "need"
        error(
            f"{' and '.join(needs)} {verb} a horizontal-only rig, and "
            f"--views {views[0]}x{views[1]} is full parallax: use --quilt 8x6 (48 views as an "
            "8x6 quilt), --device portrait, or --views 48x1"
        )
    return Rig(views, size, layout, aspect if aspect is not None else size[0] / size[1], cone)


def _formats(text, error) -> set[str]:
    formats = {f.strip() for f in text.split(",") if f.strip()}
    unknown = formats - set(FORMATS)
    if unknown or not formats:
        error(
            f"unknown output formats {sorted(unknown)}; choose from {', '.join(FORMATS)}"
            if unknown
            else "--formats is empty; choose from " + ", ".join(FORMATS)
        )
    return formats


def _check(args):
    """Every check that needs no data; returns what the run needs. Errors exit with code 2."""

    error = args.parser.error
    if isinstance(args.input, list):  # INPUT...: none, one path or pattern, or a sequence
        args.input = (
            None if not args.input else args.input[0] if len(args.input) == 1 else args.input
        )
    if (args.input is None) == (args.scene is None):
        error("give an INPUT file (or pattern) or --scene NAME, not both or neither")
    if args.input is not None and (args.size is not None or args.frames is not None):
        error("--size and --frames apply to --scene only")
    if args.scene is not None:
        if args.scene not in scenes.names():
            error(f"unknown scene {args.scene!r}; choose one of {', '.join(scenes.names())}")
        args.size = args.size or 96
        args.frames = args.frames or 1
        if args.preview:
            args.size, args.frames = min(args.size, PREVIEW_SIZE), min(args.frames, PREVIEW_STEPS)
        need, free = args.size**3 * SCENE_BYTES_PER_VOXEL, _memory.available()
        if free is not None and need > free:
            error(
                f"--size {args.size} needs about {need / 2**30:.3g} GiB to build one time step; "
                f"{free / 2**30:.3g} GiB are available"
            )
    formats = _formats(args.formats, error)
    if args.calibration is not None:
        try:
            implied = A.calibration_display(args.calibration, args.device)
        except (ValueError, OSError) as exc:
            error(str(exc))
        if implied is not None and args.device is None and not (args.quilt or args.views):
            args.device = implied.name
    rig = _rig(args, formats, error)
    if args.cast and not QUILT_FORMATS & set(formats):
        error("--cast shows a quilt: add quilt or mp4 to --formats")
    if args.baseline is not None and args.view_cone is not None:
        error("give --baseline or --view-cone, not both")
    if args.ert > 1:
        error(f"--ert must lie in (0, 1], got {args.ert}")
    if args.range is not None and not args.range[0] < args.range[1]:
        error(f"--range needs LO < HI, got {args.range[0]:g} {args.range[1]:g}")
    if "mp4" in formats:
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            error("--formats mp4 needs imageio-ffmpeg: pip install lfdvr[video]")
        if args.background == "none":
            error("a video cannot be transparent: give --background a colour")
    if "exr" in formats:
        try:
            import OpenEXR  # noqa: F401
        except ImportError:
            error("--formats exr needs the OpenEXR package: pip install lfdvr[exr]")
    try:
        tf_spec = TransferSpec(args.tf)
    except (ValueError, TypeError, OSError) as exc:
        error(f"--tf: {exc}")
    files = None
    if args.input is not None and not stream_cli.check(args, error):
        try:
            files = list(args.input) if isinstance(args.input, list) else expand_pattern(args.input)
            for f in files:
                if not os.path.exists(f):
                    raise FileNotFoundError(f"no such file or folder: {f!r}")
                detect_format(f)
        except (FileNotFoundError, ValueError) as exc:
            error(str(exc))
    try:
        os.makedirs(args.out, exist_ok=True)
    except OSError as exc:
        error(f"cannot create the output folder {args.out!r}: {exc.strerror or exc}")
    _check_options(args, rig, tf_spec, error)
    return formats, rig, tf_spec, files


def _render_options(args) -> dict:
    return dict(
        method=args.method,
        backend=args.backend,
        step=args.step,
        shading=True if args.shading else None,
        brick_size=args.brick_size,
        ert=args.ert,
        sampling=args.sampling,
        jitter=args.jitter,
    )


def _check_options(args, rig, tf_spec, error):
    """Render options and the light field's size, on a stand-in camera and volume."""
    probe = LightFieldCamera(
        (0.0, 0.0, 4.0), (0.0, 0.0, 0.0), views=rig.views, view_size=rig.view_size
    )
    try:
        Renderer(probe, tf_spec.build(), **_render_options(args))
    except (ValueError, TypeError, RuntimeError, ImportError, MemoryError) as exc:
        error(str(exc))


def _step_count(args, files):
    """(steps to render, seconds between steps or None), from the scene or the header."""
    if args.scene is not None:
        count, frame_time = args.frames, None
    elif files is None:  # a stream: its steps are not known in advance
        return (PREVIEW_STEPS if args.preview else None), None
    else:
        info = io.probe(files[0], dataset=args.dataset)
        count = (info.get("nframes") or 1) * len(files)
        frame_time = info.get("frame_time")
    return (min(count, PREVIEW_STEPS) if args.preview else count), frame_time


def _first_step(args, files):
    """(first volume, iterator of all steps)."""

    if args.scene is not None:

        def build(t):
            if args.scene == "marschner_lobb":
                return scenes.get(args.scene, size=args.size)
            return scenes.get(args.scene, size=args.size, t=t)

        volumes = (build(t) for t in np.linspace(0.0, 1.0, args.frames))
    elif files is None:
        volumes = stream_cli.open_stream(args, mode="lossless")
    else:
        volumes = io.read_sequence(files if len(files) > 1 else files[0], dataset=args.dataset)
    if args.preview:
        volumes = itertools.islice(volumes, PREVIEW_STEPS)
    first = next(iter(volumes))
    return first, itertools.chain([first], volumes)


def _output_stem(args, formats, rig, count, comm) -> str:
    """The stem of this run's files; a run whose outputs exist stops here (before any
    voxel is read) unless --overwrite (a preview replaces an earlier preview)."""
    stem = args.name or outputs.input_stem(args.input, args.scene)
    if args.preview:
        stem += outputs.PREVIEW_SUFFIX
    problem = None
    if not (args.overwrite or args.preview) and (comm is None or comm.Get_rank() == 0):
        planned = outputs.planned_outputs(
            args.out, stem, formats, count, views=rig.views, layout=rig.layout, aspect=rig.aspect
        )
        problem = outputs.refusal(planned)
    if comm is not None:
        problem = comm.bcast(problem, root=0)  # every rank stops, not only the writer
    if problem:
        args.parser.error(problem)
    return stem


def _camera(args, rig, volume, tf=None, content=None):
    baseline = None
    if args.baseline is not None:
        baseline = (args.baseline, args.baseline if rig.views[1] > 1 else 0.0)
    return LightFieldCamera.orbit(
        volume,
        step=args.orbit_step,
        views=rig.views,
        view_size=rig.view_size,
        distance=args.distance,
        zoom=args.zoom,
        elevation=args.elevation,
        fov_y=args.fov,
        view_cone=None if baseline is not None else rig.view_cone,
        baseline=baseline,
        focus=args.focus,
        up=args.up,
        tf=tf,  # frames what the transfer function shows
        content=content,
    )


def _single_frame(light_field):
    """The one rendered light field as the stream's frames would give it."""
    yield Frame(index=0, timestamp=time.time(), light_field=light_field, timings={})


def run(args) -> int:

    formats, rig, tf_spec, files = _check(args)
    comm = mpi.world(args)
    writer = comm is None or comm.Get_rank() == 0  # the one process that writes and reports
    bridge = None
    if args.cast and writer:
        from ..bridge import Bridge

        bridge = Bridge()
        bridge.orchestration  # noqa: B018 - no Bridge: one line now, not after the render
    t0 = time.perf_counter()
    count, frame_time = _step_count(args, files)
    name = _output_stem(args, formats, rig, count, comm)
    value_range = tuple(args.range) if args.range else None
    slab_steps = mpi.slab_steps(args, files, comm, PREVIEW_STEPS if args.preview else None)
    if slab_steps is not None:  # each rank holds its slab: the ranks frame the step together
        first_slab = next(iter(slab_steps))
        slab_steps = itertools.chain([first_slab], slab_steps)
        tf = tf_spec.build(value_range, lambda: mpi.slabs.value_range(first_slab, comm))
        content = mpi.slabs.visible_points(first_slab, tf, comm)
        cam = _camera(args, rig, mpi.slabs.outline(first_slab), tf, content=content)
    else:
        first, volumes = _first_step(args, files)
        tf = tf_spec.build(value_range, lambda: percentile_range(first.data))
        cam = _camera(args, rig, first, tf)
    renderer = Renderer(cam, tf, **_render_options(args))

    # Not given: grids and views keep their alpha; quilts and videos go on black, as the
    # displays show them. "none": transparent wherever the format allows.
    bg = args.background
    png_bg = None if bg in (None, "none") else bg
    quilt_bg = (0.0, 0.0, 0.0) if bg is None else png_bg
    cols, rows = rig.layout if rig.layout else (None, None)
    video = None
    if "mp4" in formats and writer:
        fps, note = (args.fps, None) if args.fps else outputs.video_fps(frame_time, DEFAULT_FPS)
        if note:
            log(note)
        W, H = rig.view_size
        # Started before the render threads: a fork beside a busy BLAS thread can deadlock.
        video = QuiltVideoWriter(
            quilt_filename(os.path.join(args.out, name), cols, rows, rig.aspect, ".mp4"),
            fps,
            columns=cols,
            rows=rows,
            background=quilt_bg,
            size=(cols * W, rows * H),
        )
    frames = 0
    stats = {}
    cast = video.path if video is not None else None  # the file --cast shows
    desc = "render+encode" if video is not None else "render"
    try:
        if slab_steps is not None:
            frame_source = mpi.slab_frames(args, slab_steps, cam, tf, comm, count)
        elif comm is not None:
            frame_source = mpi.distributed_frames(args, volumes, cam, tf, comm, count)
        elif count == 1 and video is None:
            # One long render: the core counts its rows or bricks, so the bar moves within it.
            with Progress(100, "render", unit="%") as bar:

                def advance(fraction):
                    bar.update(max(int(100 * fraction) - bar.n, 0))

                single = renderer.render(first, progress=advance)
            frame_source = _single_frame(single)
        else:
            frame_source = renderer.stream(volumes)
        quiet = contextlib.nullcontext(types.SimpleNamespace(update=lambda n: None))
        with Progress(count, desc) if writer else quiet as bar:
            for frame in frame_source:
                stem = os.path.join(args.out, outputs.step_stem(name, frame.index, count))
                images = frame.images
                if "grid" in formats:
                    io.write_grid(images, stem + "_grid.png", background=png_bg)
                if "views" in formats:
                    io.write_views(images, stem + "_views", prefix="view", background=png_bg)
                if "quilt" in formats:
                    still = io.write_quilt(
                        images,
                        stem,
                        aspect=rig.aspect,
                        columns=cols,
                        rows=rows,
                        background=quilt_bg,
                    )
                    cast = cast if video is not None else still
                if "exr" in formats:
                    io.write_exr(io.grid(images), stem + ".exr")
                if "npy" in formats:
                    io.write_npy(images, stem + ".npy")
                if video is not None:
                    video.write(images)
                frames += 1
                stats = frame.light_field.stats
                bar.update(1)
        if video is not None:
            log(f"finishing {video.path}")
            video.close()
            video = None
    finally:
        if video is not None:
            video.__exit__(RuntimeError, None, None)  # stop the encoder, keep the error
    if not writer:
        return 0
    where = f"{stats.get('method')} on {stats.get('backend')}"
    if "distributed" in stats:
        held = max(r["block_voxels"] for r in stats["ranks"]) / stats["distributed"]["voxels"]
        where += f", {len(stats['ranks'])} ranks, each holding at most {held:.0%} of a step"
    print(
        f"rendered {frames} step(s) of {cam.views[0]}x{cam.views[1]} views of "
        f"{cam.view_size[0]}x{cam.view_size[1]} px in {time.perf_counter() - t0:.1f} s "
        f"({where}) to {args.out}/ as {name}*"
    )
    if bridge is not None and cast is not None:
        bridge.cast(cast, cols, rows, rig.aspect, cols * rows)
        print(f"cast {cast} to the Looking Glass")
    return 0
