"""lfdvr: light-field direct volume rendering of streaming, time-varying volumes."""

from .camera import LightFieldCamera
from .render import LightField, Shading, render
from .stream import Frame, Renderer, StepError
from .transfer import TransferFunction
from .volume import Volume
from . import io

__all__ = ["Frame", "LightFieldCamera", "LightField", "Renderer", "Shading", "StepError",
           "TransferFunction", "Volume", "render"]
__version__ = "0.1.0"
