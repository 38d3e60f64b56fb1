"""Live sources of time steps: a simulation's ADIOS2 stream or file, a scanner's OpenIGTLink
images (docs/sources.md). Each is an iterator of Volumes for ``Renderer.stream`` and
``lfdvr.view``:

    frames = renderer.stream(lfdvr.sources.adios2("gs.bp", "U", engine="SST"))
    lfdvr.view(lfdvr.sources.igtl("127.0.0.1", 18944), camera, "ultrasound")

They need the ``streams`` extra (``pip install 'lfdvr[streams]'``: adios2, pyigtl).
``iter_volumes`` (every other kind of source) is here too.
"""

from __future__ import annotations

from .._sources import copy_volume, iter_volumes
from ._common import SourceError, StreamSource

__all__ = [
    "SourceError",
    "StreamSource",
    "adios2",
    "copy_volume",
    "igtl",
    "iter_volumes",
    "open_uri",
]


def adios2(
    path,
    variable: str,
    *,
    engine: str | None = None,
    params: dict | None = None,
    timeout: float | None = None,
    mode: str = "lossless",
    spacing=None,
    origin=None,
    box=None,
) -> StreamSource:
    """The steps of the 3D ADIOS2 variable `variable` of the stream or file `path`.

    engine: "SST" (a running writer's stream; its contact file is ``path + ".sst"``),
    "BP5", "BP4" or "BPFile" (a BP file, read step by step while a writer appends to it).
    None: a BP file when `path` exists, else SST (waiting for the writer to start).
    params: the engine's parameters (strings); SST gets ``DataTransport=WAN`` unless given.

    The variable's shape is C order (slowest axis first, as numpy and C++ write it), read
    as (nz, ny, nx): its last axis is x. Spacing and origin come from the attributes
    ``<variable>/spacing`` and ``<variable>/origin`` (x, y, z), else from openPMD's
    ``gridSpacing``, ``gridGlobalOffset`` (times ``gridUnitSI``: metres) in the order of
    ``axisLabels``, else 1 and 0; `spacing` and `origin` given here win over both. The time
    of a step (``source.times``) is a ``time`` variable or attribute, else the step index.

    box: read only the voxels ((x0, x1), (y0, y1), (z0, z1)) (half-open) of each step, by an
    ADIOS2 selection, as a Volume whose origin is its first voxel's; or a callable given
    the variable's (nz, ny, nx) that returns the box (an MPI rank's block). ``grid`` holds
    the whole variable's shape, spacing and origin of the last step read.

    mode "lossless" reads every step, each when it is asked for; "latest" reads steps in a
    thread as they come and hands out the newest, dropping the others (``dropped``):
    the reader never holds the writer back. A step that does not come within `timeout`
    seconds ends the stream (``end_reason`` "timeout"), as do the writer's end ("end of
    stream") and a writer that goes away ("writer gone"). Bad input raises SourceError
    naming the path and the problem.
    """
    from ._adios2 import ADIOS2Source

    return ADIOS2Source(
        path,
        variable,
        engine=engine,
        params=params,
        timeout=timeout,
        mode=mode,
        spacing=spacing,
        origin=origin,
        box=box,
    )


def igtl(
    host: str = "127.0.0.1",
    port: int = 18944,
    *,
    device: str | None = None,
    timeout: float | None = None,
    mode: str = "latest",
) -> StreamSource:
    """The IMAGE messages an OpenIGTLink server at `host`:`port` sends, as Volumes.

    Each image's IJK-to-world matrix (LPS or RAS, as the message says) gives the Volume's
    spacing (its columns' lengths), direction (their directions, in RAS) and origin; its
    voxels are (k, j, i): data[k, j, i]. Any scalar type is taken (int32, uint32 become
    float32); vector images and 2D images are refused. `device`: only that device's
    images (default: the first image's device). A sender that stops is waited for and
    reconnected to (``connections`` counts them); `timeout`: seconds without an image
    after which the stream ends. mode "latest" (the default) keeps reading in a thread
    and hands out the newest image; "lossless" reads each image when it is asked for.
    """
    from ._igtl import IGTLSource

    return IGTLSource(host, port, device=device, timeout=timeout, mode=mode)


def open_uri(text: str, **options) -> StreamSource:
    """A source from ``adios2:PATH`` (options: variable, engine, params, timeout, mode)
    or ``igtl://HOST[:PORT][/DEVICE]`` (options: device, timeout, mode)."""
    kind, target = split_uri(text)
    if kind == "adios2":
        variable = options.pop("variable", None)
        if not variable:
            raise ValueError(f"{text!r} needs the variable to read (--var NAME)")
        return adios2(target, variable, **options)
    host, port, device = parse_igtl(target)
    if options.get("device") is None:
        options["device"] = device
    return igtl(host, port, **options)


def split_uri(text) -> tuple[str, str]:
    """("adios2", PATH) or ("igtl", "HOST:PORT/DEVICE"); ValueError for anything else."""
    s = str(text)
    if s.startswith("adios2:"):
        path = s[len("adios2:") :]
        if not path:
            raise ValueError("adios2: needs a path: adios2:PATH (a BP file or an SST stream)")
        return "adios2", path
    if s.startswith("igtl://"):
        return "igtl", s[len("igtl://") :]
    raise ValueError(f"not a stream source: {s!r} (adios2:PATH or igtl://HOST:PORT)")


def is_uri(text) -> bool:
    return isinstance(text, str) and (text.startswith("adios2:") or text.startswith("igtl://"))


def parse_igtl(target: str) -> tuple[str, int, str | None]:
    """HOST[:PORT][/DEVICE] -> (host, port, device or None)."""
    address, _, device = target.partition("/")
    host, sep, port_text = address.rpartition(":")
    if not sep:
        host, port_text = address, "18944"
    if not host:
        host = "127.0.0.1"
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"igtl://{target}: the port must be a number, got {port_text!r}") from None
    if not 0 < port < 65536:
        raise ValueError(f"igtl://{target}: the port must lie in 1..65535, got {port}")
    return host, port, device or None
