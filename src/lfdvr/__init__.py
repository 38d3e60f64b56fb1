"""lfdvr: light-field direct volume rendering of streaming, time-varying volumes."""

from importlib.metadata import PackageNotFoundError as _PackageNotFoundError
from importlib.metadata import version as _version

from . import io, sources
from ._camera import LightFieldCamera
from ._params import Shading
from ._render import LightField, render
from ._simd import set_simd, simd_isa
from ._sources import iter_volumes
from ._stream import Frame, Renderer, StepError, Stream
from ._transfer import TransferFunction, load_transfer_function, percentile_range, preset_names
from ._volume import Volume

__all__ = [
    "Frame",
    "LightField",
    "LightFieldCamera",
    "Renderer",
    "Shading",
    "StepError",
    "Stream",
    "TransferFunction",
    "Volume",
    "io",
    "iter_volumes",
    "load_transfer_function",
    "percentile_range",
    "preset_names",
    "render",
    "set_simd",
    "simd_isa",
    "sources",
    "view",
]
# The version is written once, in pyproject.toml; an installed package's metadata carries it.
try:
    __version__ = _version("lfdvr")
except _PackageNotFoundError:  # the sources on sys.path without an install
    __version__ = "0+unknown"


def __getattr__(name):
    if name == "view":  # lazily: the viewer needs aiohttp (lfdvr[viewer])
        from .viewer import view

        return view
    raise AttributeError(f"module 'lfdvr' has no attribute {name!r}")
