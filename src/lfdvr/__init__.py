"""lfdvr: light-field direct volume rendering of streaming, time-varying volumes."""

from . import io, sources
from ._camera import LightFieldCamera
from ._params import Shading
from ._render import LightField, render
from ._simd import set_simd, simd_isa
from ._sources import iter_volumes
from ._stream import Frame, Renderer, StepError, Stream
from ._transfer import TransferFunction, load_transfer_function, percentile_range, preset_names
from ._version import __version__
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
    "__version__",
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


def __getattr__(name):
    if name == "view":  # lazily: the viewer needs aiohttp (lfdvr[viewer])
        from .viewer import view

        return view
    raise AttributeError(f"module 'lfdvr' has no attribute {name!r}")
