"""lfdvr: light-field direct volume rendering of streaming, time-varying volumes."""

from ._params import Shading
from ._render import LightField, render
from ._simd import set_simd, simd_isa
from .camera import LightFieldCamera
from .stream import Frame, Renderer, StepError
from .transfer import TransferFunction
from .volume import Volume
from . import io

__all__ = ["Frame", "LightFieldCamera", "LightField", "Renderer", "Shading", "StepError",
           "TransferFunction", "Volume", "render", "set_simd", "simd_isa", "view"]
__version__ = "0.1.0"


def __getattr__(name):
    if name == "view":  # lazily: the viewer needs aiohttp (lfdvr[viewer])
        from .viewer import view

        return view
    raise AttributeError(f"module 'lfdvr' has no attribute {name!r}")
