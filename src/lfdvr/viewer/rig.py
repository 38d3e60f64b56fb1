"""What the user steers: an orbiting light-field rig and an editable transfer function."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .._camera import (
    LightFieldCamera,
    cone_baseline,
    orbit_axes,
    orbit_direction,
    zoomed_fov,
)
from .._transfer import ALIASES, TransferFunction, preset_names, preset_table

# The page's preset menu: every named transfer function (the aliases once).
PRESETS = tuple(name for name in preset_names() if name not in ALIASES)


@dataclasses.dataclass
class Orbit:
    """The rig on a circle about a fixed centre, looking at it: the geometry of
    LightFieldCamera.orbit, with the distance it framed the content at kept while the user
    turns the rig (so the content does not grow and shrink as it turns)."""

    views: tuple[int, int]
    view_size: tuple[int, int]
    target: tuple[float, float, float]  # the point orbited and looked at
    distance: float  # from the target to the rig's centre
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)  # the unit axis turned about
    azimuth: float = 0.0  # degrees about `up`, from the front (camera.orbit's step 0)
    elevation: float = 15.0  # degrees above the orbit plane
    zoom: float = 1.0  # magnification (a narrower field of view), as orbit(zoom=)
    cone: float = 40.0  # degrees spanned by the outermost cameras, seen from the focus
    fov_y: float = 30.0  # at zoom 1

    def camera(self, scale: float = 1.0) -> LightFieldCamera:
        """The rig; `scale` < 1 gives the reduced views shown while dragging."""
        up = np.array(self.up, np.float64)
        direction = orbit_direction(up, math.radians(self.azimuth), math.radians(self.elevation))
        target = np.array(self.target, np.float64)
        W, H = self.view_size
        return LightFieldCamera(
            target + self.distance * direction,
            target,
            up=up,
            views=self.views,
            view_size=(max(8, round(W * scale)), max(8, round(H * scale))),
            fov_y=zoomed_fov(self.fov_y, self.zoom),
            baseline=cone_baseline(self.cone, self.distance, self.views),
        )

    @classmethod
    def from_camera(cls, camera: LightFieldCamera) -> Orbit:
        """The orbit that starts where `camera` is: its views, view size, centre, distance,
        up (the axis turned about), field of view and spread; `camera` itself for a camera
        made by LightFieldCamera.orbit."""
        target = np.asarray(camera.look_at, np.float64)
        offset = np.asarray(camera.center, np.float64) - target
        distance = float(np.linalg.norm(offset))
        up = np.asarray(camera.up, np.float64)
        up = up / np.linalg.norm(up)
        front, side = orbit_axes(up)
        d = offset / distance
        nu, nv = camera.views
        bx, by = (float(b) for b in camera.baseline)
        spread = bx * (nu - 1) if nu > 1 else by * (nv - 1)  # the spread across the rig
        return cls(
            views=camera.views,
            view_size=camera.view_size,
            target=tuple(float(v) for v in target),
            distance=distance,
            up=tuple(float(v) for v in up),
            azimuth=math.degrees(math.atan2(float(d @ side), float(d @ front))) % 360.0,
            elevation=float(np.clip(math.degrees(math.asin(np.clip(d @ up, -1, 1))), -85, 85)),
            cone=float(np.clip(2 * math.degrees(math.atan(spread / 2 / distance)), 0, 90)),
            fov_y=camera.fov_y,
        )

    def rig(self) -> dict:
        """What the page needs to make the same cameras from the state (camera.js)."""
        return {
            "target": list(self.target),
            "distance": self.distance,
            "up": list(self.up),
            "fov_y": self.fov_y,
        }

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
