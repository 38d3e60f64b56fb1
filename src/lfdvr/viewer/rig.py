"""What the user steers: an orbiting light-field rig and an editable transfer function."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .._camera import LightFieldCamera
from .._transfer import ALIASES, TransferFunction, preset_names, preset_table
from .._volume import Volume

# The page's preset menu: every named transfer function (the aliases once).
PRESETS = tuple(name for name in preset_names() if name not in ALIASES)


@dataclasses.dataclass
class Orbit:
    """The rig on a sphere about the volume's centre, looking at it (camera.orbit's geometry)."""

    views: tuple[int, int]
    view_size: tuple[int, int]
    azimuth: float = 0.0  # degrees about +y
    elevation: float = 15.0  # degrees above the xz plane
    zoom: float = 1.0  # > 1 moves the rig closer
    cone: float = 40.0  # degrees spanned by the outermost cameras, seen from the focus
    fov_y: float = 30.0

    def camera(self, volume: Volume, scale: float = 1.0) -> LightFieldCamera:
        """The rig for `volume`; `scale` < 1 gives the reduced views shown while dragging."""
        radius = 0.5 * float(np.linalg.norm(volume.extent))
        distance = 2.2 * radius / self.zoom
        az, el = math.radians(self.azimuth), math.radians(self.elevation)
        direction = np.array(
            [math.cos(el) * math.sin(az), math.sin(el), math.cos(el) * math.cos(az)]
        )
        nu, nv = self.views
        spread = 2.0 * distance * math.tan(math.radians(self.cone) / 2.0)
        baseline = (spread / max(nu - 1, 1), spread / max(nv - 1, 1) if nv > 1 else 0.0)
        W, H = self.view_size
        size = (max(8, round(W * scale)), max(8, round(H * scale)))
        return LightFieldCamera(
            volume.center + distance * direction,
            volume.center,
            up=(0, 1, 0),
            views=self.views,
            view_size=size,
            fov_y=self.fov_y,
            baseline=baseline,
        )

    @classmethod
    def from_camera(cls, camera: LightFieldCamera, volume: Volume) -> Orbit:
        """The orbit that starts where `camera` is (its views, view size and spread)."""
        offset = camera.center - volume.center
        distance = float(np.linalg.norm(offset))
        if distance == 0:
            raise ValueError("the camera sits at the volume's centre; it cannot orbit it")
        radius = 0.5 * float(np.linalg.norm(volume.extent))
        x, y, z = offset / distance
        nu, _ = camera.views
        spread = float(camera.baseline[0]) * max(nu - 1, 1)
        return cls(
            views=camera.views,
            view_size=camera.view_size,
            azimuth=math.degrees(math.atan2(x, z)) % 360.0,
            elevation=float(np.clip(math.degrees(math.asin(y)), -85.0, 85.0)),
            zoom=float(np.clip(2.2 * radius / distance, 0.1, 10.0)),
            cone=float(np.clip(2 * math.degrees(math.atan(spread / 2 / distance)), 0, 90)),
            fov_y=camera.fov_y,
        )

    def state(self) -> dict:
        return {
            "azimuth": self.azimuth,
            "elevation": self.elevation,
            "zoom": self.zoom,
            "cone": self.cone,
        }


@dataclasses.dataclass
class TFEdit:
    """A preset's colours with opacity control points (x in [0, 1] of the range) over a range."""

    preset: str
    value_range: tuple[float, float]
    points: list = dataclasses.field(default_factory=list)  # [(x, opacity)]; empty: the preset's
    custom: np.ndarray | None = None  # the table of a TF given from Python (preset "custom")

    @classmethod
    def from_transfer_function(cls, tf: TransferFunction) -> TFEdit:
        return cls("custom", tf.value_range, custom=tf.table.copy())

    @property
    def presets(self) -> tuple[str, ...]:
        """The menu: PRESETS, the starting one if it is another (a matplotlib colormap,
        an alias), and "custom" for a table given from Python."""
        extra = () if self.preset in PRESETS or self.preset == "custom" else (self.preset,)
        return PRESETS + extra + (("custom",) if self.custom is not None else ())

    @staticmethod
    def own_range(preset: str) -> tuple[float, float] | None:
        """A preset's own value range (a CT preset's, in Hounsfield units), or None."""
        return None if preset == "custom" else preset_table(preset)[1]

    def _base(self) -> TransferFunction:
        if self.preset == "custom":
            return TransferFunction(self.custom, self.value_range)
        return TransferFunction.preset(self.preset, self.value_range)

    def transfer_function(self) -> TransferFunction:
        tf = self._base()
        if not self.points:
            return tf
        table = tf.table.copy()
        u = np.linspace(0.0, 1.0, len(table))
        xs, alphas = zip(*self.points)
        table[:, 3] = np.interp(u, xs, alphas)
        return TransferFunction(table, self.value_range)

    def default_points(self) -> list:
        """The preset's own opacity curve, sampled at a few control points."""
        tf = self._base()
        xs = np.linspace(0.0, 1.0, 6)
        alphas = np.interp(xs, np.linspace(0.0, 1.0, len(tf.table)), tf.table[:, 3])
        return [[round(float(x), 4), round(float(a), 4)] for x, a in zip(xs, alphas)]

    def state(self) -> dict:
        return {
            "preset": self.preset,
            "range": list(self.value_range),
            "points": [list(p) for p in self.points] or self.default_points(),
            "edited": bool(self.points),  # the points replace the preset's opacity
        }
