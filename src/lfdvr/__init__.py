"""lfdvr: light-field direct volume rendering of streaming, time-varying volumes."""

from . import io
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
    "view",
]
__version__ = "0.1.0"


def __getattr__(name):
    if name == "view":  # lazily: the viewer needs aiohttp (lfdvr[viewer])
        from .viewer import view

        return view
    raise AttributeError(f"module 'lfdvr' has no attribute {name!r}")
