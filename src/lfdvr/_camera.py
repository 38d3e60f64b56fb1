"""The light-field camera of docs/conventions.md: a plane of cameras sharing one window on the
focal plane."""

from __future__ import annotations

import math

import numpy as np

from . import _framing
from ._framing import DEFAULT_FILL
from ._validate import finite_float, finite_vector, positive_float, positive_int_pair
from ._volume import as_volume

# The kernels compute in float32: coordinates whose squares overflow it, pixels smaller than
# a few float32 steps of the coordinates, and rays longer than about 2^20 sample steps (where
# a float32 t can no longer place samples k * step apart) give blank or garbage images.
_EPS32 = float(np.finfo(np.float32).eps)
MAX_COORDINATE = 1e15
MIN_PIXEL_ULPS = 4.0
MAX_RAY_STEPS = 2.0**20
MAX_VIEW_CONE = 170.0  # degrees: the widest view cone `orbit` spreads a rig over

# Defaults of `orbit`: the spread of the rig seen from the focal plane, per rig kind.
QUILT_VIEW_CONE = 40.0  # Looking Glass displays (horizontal-only rigs)
GRID_VIEW_CONE = 20.0  # full-parallax grids
DEFAULT_FOV_Y = 30.0


class LightFieldCamera:
    """A rig of nu x nv off-axis cameras (columns x rows) looking through one shared window.

    Camera (i, j) sits at center + (i - (nu-1)/2)*bx*r - (j - (nv-1)/2)*by*u and
    its pixel (x, y) aims at the same point of the focal plane as in every
    other view (sheared frusta, as light-field displays need).

    A camera is immutable (its arrays are read-only): `replace(**changes)` returns a
    changed, re-validated copy. Geometries that float32 rays cannot render (a focus
    that underflows, coordinates or a baseline beyond 1e15, a camera so far away that
    its pixels are below float32 resolution) are refused.
    """

    # Set once by __init__ (the camera is frozen after it).
    center: np.ndarray
    look_at: np.ndarray
    up: np.ndarray
    views: tuple[int, int]
    view_size: tuple[int, int]
    fov_y: float
    baseline: np.ndarray
    focus: float
    forward: np.ndarray
    right: np.ndarray
    true_up: np.ndarray
    _focus_arg: float | None

    def __init__(
        self,
        center,
        look_at,
        up=(0.0, 1.0, 0.0),
        views=(1, 1),
        view_size=(256, 256),
        fov_y=30.0,
        baseline=(0.0, 0.0),
        focus=None,
    ):
        set_ = object.__setattr__
        set_(self, "center", finite_vector("center", center, 3))
        set_(self, "look_at", finite_vector("look_at", look_at, 3))
        set_(self, "up", finite_vector("up", up, 3))
        set_(self, "views", positive_int_pair("views", views))
        set_(self, "view_size", positive_int_pair("view_size", view_size))
        fov_y = positive_float("fov_y", fov_y)
        if fov_y >= 180.0:
            raise ValueError(f"fov_y must be below 180 degrees, got {fov_y}")
        set_(self, "fov_y", fov_y)
        set_(self, "baseline", finite_vector("baseline", baseline, 2))
        if np.any(self.baseline < 0):
            raise ValueError(f"baseline must be non-negative, got {self.baseline.tolist()}")
        view = self.look_at - self.center
        dist = float(np.linalg.norm(view))
        if dist <= 1e-12 * max(1.0, float(np.abs(self.center).max())):
            raise ValueError("look_at must differ from center (the view direction is undefined)")
        set_(self, "_focus_arg", focus)
        set_(self, "focus", dist if focus is None else positive_float("focus", focus))
        f = view / dist
        if np.linalg.norm(self.up) == 0:
            raise ValueError("up must be a non-zero vector")
        r = np.cross(f, self.up)
        if np.linalg.norm(r) <= 1e-9 * np.linalg.norm(self.up):
            raise ValueError("up must not be parallel to the view direction (look_at - center)")
        r /= np.linalg.norm(r)
        set_(self, "forward", f)
        set_(self, "right", r)
        set_(self, "true_up", np.cross(r, f))
        self._check_float32()
        for name in ("center", "look_at", "up", "baseline", "forward", "right", "true_up"):
            getattr(self, name).flags.writeable = False
        set_(self, "_frozen", True)

    def __setattr__(self, name, value):
        if getattr(self, "_frozen", False):
            raise AttributeError(
                f"LightFieldCamera is immutable; use camera.replace({name}=...) for a changed copy"
            )
        object.__setattr__(self, name, value)

    def __delattr__(self, name):
        raise AttributeError("LightFieldCamera is immutable")

    def replace(self, **changes) -> LightFieldCamera:
        """A copy with some constructor arguments changed (validated like a new camera)."""
        params = dict(
            center=self.center,
            look_at=self.look_at,
            up=self.up,
            views=self.views,
            view_size=self.view_size,
            fov_y=self.fov_y,
            baseline=self.baseline,
            focus=self._focus_arg,
        )
        unknown = set(changes) - set(params)
        if unknown:
            raise TypeError(
                f"replace() got unknown arguments {sorted(unknown)}; choose from {sorted(params)}"
            )
        return type(self)(**{**params, **changes})

    def _check_float32(self):
        nu, nv = self.views
        X = 0.5 * (nu - 1) * float(self.baseline[0])
        Y = 0.5 * (nv - 1) * float(self.baseline[1])
        size = max(float(np.abs(self.center).max()), float(np.abs(self.look_at).max()))
        reach = size + self.focus + math.hypot(X, Y)
        if reach > MAX_COORDINATE:
            raise ValueError(
                f"the rig reaches {reach:.3g} world units (center, focal plane, baseline); "
                f"the kernels' float32 arithmetic needs less than {MAX_COORDINATE:.0e}: lower "
                "the baseline or focus, or rescale the scene (spacing, origin)"
            )
        w, h = self.half_window
        W, H = self.view_size
        pixel = min(2.0 * w / W, 2.0 * h / H)
        if pixel < MIN_PIXEL_ULPS * _EPS32 * reach:
            raise ValueError(
                f"a pixel spans {pixel:.3g} world units on the focal plane "
                f"(focus={self.focus:.3g}, fov_y={self.fov_y:.3g}), below what float32 rays "
                f"resolve at coordinates of {reach:.3g}: raise focus or fov_y, or bring the "
                "cameras (center, baseline) "
                "closer to what they look at"
            )

    def check_reach(self, volume, step=None):
        """Refuse rays too long for float32 sample positions: the farthest point of `volume`
        from the farthest camera must lie within 2^20 sample steps (`step`, default half
        the smallest spacing)."""
        volume = as_volume(volume)
        step = 0.5 * float(np.min(volume.spacing)) if step is None else positive_float("step", step)
        radius = float(getattr(volume, "radius", 0.5 * float(np.linalg.norm(volume.extent))))
        nu, nv = self.views
        offset = math.hypot(0.5 * (nu - 1) * self.baseline[0], 0.5 * (nv - 1) * self.baseline[1])
        far = float(np.linalg.norm(np.asarray(volume.center) - self.center)) + offset + radius
        if far / step > MAX_RAY_STEPS:
            raise ValueError(
                f"the volume lies up to {far:.3g} world units from the cameras, {far / step:.3g} "
                f"sample steps of {step:.3g}: float32 sample positions need it within "
                f"{MAX_RAY_STEPS * step:.3g} (2^20 steps); move the camera closer or raise step"
            )

    @property
    def view_cone(self) -> tuple[float, float]:
        """(horizontal, vertical) angle in degrees between the outermost cameras, seen from the
        centre of the focal plane."""
        nu, nv = self.views
        h, v = (
            math.degrees(2.0 * math.atan(0.5 * (n - 1) * float(b) / self.focus))
            for n, b in zip((nu, nv), self.baseline)
        )
        return h, v

    @classmethod
    def from_total_resolution(cls, center, look_at, total=(1024, 1024), views=(32, 32), **kw):
        """A rig whose views split a total resolution (4096^2 with 32x32 views: 128^2 per view)."""
        tw, th = positive_int_pair("total", total)
        nu, nv = positive_int_pair("views", views)
        if tw % nu or th % nv:
            raise ValueError(f"total resolution {total} is not divisible by views {views}")
        return cls(center, look_at, views=(nu, nv), view_size=(tw // nu, th // nv), **kw)

    @classmethod
    def orbit(
        cls,
        volume,
        step=0,
        steps=50,
        distance=None,
        elevation=15.0,
        views=(8, 8),
        view_size=(64, 64),
        fov_y=None,
        baseline=None,
        up=None,
        total=None,
        *,
        zoom=None,
        view_cone=None,
        focus=None,
        tf=None,
        fill=DEFAULT_FILL,
        framing="step",
        content=None,
    ):
        """The rig on a circle about the framed content's centre, turning about `up`: step
        `step` of `steps`.

        The paper's experiment is a full rotation in 50 steps. The rig looks at the
        content's centre from `elevation` degrees above the orbit plane.

        Framing: the content is the volume's visible part where a transfer function `tf`
        is given (the blocks of voxels it does not make transparent), else the whole
        domain box. Whatever of `distance` and `fov_y` is not given is chosen so that the
        content, seen from the rig's centre, fills `fill` (0.9) of the view's binding side
        at the focal plane, the window every view shares; with neither given, `fov_y` is
        30 degrees. `framing="step"` fits this step's view of the content; "orbit" fits
        the widest of all `steps` positions, so that a rotation keeps one distance (the
        benchmark's orbit, a video). `zoom` then magnifies the images about the centre
        (2: twice as large). `content`, world positions (n, 3), replaces the content's
        points (a distributed render's visible part, which no one process holds).

        `up` defaults to the data's superior axis (+z of RAS world space) when the volume
        is oriented, else +y; step 0 then looks at the front (anterior) of oriented data.
        `view_cone` (degrees, default 40 for a horizontal-only rig as Looking Glass
        displays expect, 20 for a full-parallax grid) spreads the cameras so that the
        outermost ones are that angle apart seen from the focal plane; an explicit
        `baseline` (bx, by) replaces it. `focus` is the distance from the rig to the
        zero-parallax plane (default: through the content's centre). `volume` may be a
        3D numpy array (spacing 1); `total` splits a total resolution among the views.
        """
        volume = as_volume(volume)
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
            raise ValueError(f"steps must be a positive integer, got {steps!r}")
        step = finite_float("step", step)
        up = finite_vector("up", orbit_up(volume) if up is None else up, 3)
        if np.linalg.norm(up) == 0:
            raise ValueError("up must be a non-zero vector")
        up = up / np.linalg.norm(up)
        elevation = finite_float("elevation", elevation)
        if abs(elevation) >= 90.0:
            raise ValueError(
                f"elevation must lie strictly between -90 and 90 degrees, got {elevation}"
            )
        nu, nv = positive_int_pair("views", views)
        if total is not None:
            tw, th = positive_int_pair("total", total)
            if tw % nu or th % nv:
                raise ValueError(f"total resolution {total} is not divisible by views {views}")
            view_size = (tw // nu, th // nv)
        W, H = positive_int_pair("view_size", view_size)
        fill = finite_float("fill", fill)
        if not 0.0 < fill <= 1.0:
            raise ValueError(f"fill must lie in (0, 1], got {fill}")
        if baseline is not None and view_cone is not None:
            raise ValueError("give baseline or view_cone, not both")
        if baseline is not None:
            baseline = finite_vector("baseline", baseline, 2)
            cone = None
        else:
            default = QUILT_VIEW_CONE if nv == 1 else GRID_VIEW_CONE
            cone = default if view_cone is None else finite_float("view_cone", view_cone)
            if not 0.0 <= cone <= MAX_VIEW_CONE:
                raise ValueError(
                    f"view_cone must lie in [0, {MAX_VIEW_CONE:g}] degrees, got {cone}"
                )
        focus = None if focus is None else positive_float("focus", focus)
        if distance is not None:
            distance = positive_float("distance", distance)
        if fov_y is not None:
            fov_y = positive_float("fov_y", fov_y)
            if fov_y >= 180.0:
                raise ValueError(f"fov_y must be below 180 degrees, got {fov_y}")

        if framing not in ("step", "orbit"):
            raise ValueError(f"framing must be 'step' or 'orbit', got {framing!r}")

        def direction_at(s):
            return orbit_direction(up, 2.0 * math.pi * s / steps, math.radians(elevation))

        direction = direction_at(step)
        fitted = [direction] if framing == "step" else [direction_at(k) for k in range(steps)]

        if content is not None:
            points = np.asarray(content, np.float64).reshape(-1, 3)
            if not np.all(np.isfinite(points)):
                raise ValueError("content must be finite world positions (n, 3)")
            points = points if len(points) else None
        else:
            points = None if tf is None else _framing.visible_points(volume, tf)
        if points is None:  # no transfer function, or one that shows nothing: the domain
            points = _framing.box_corners(volume)
        target = 0.5 * (points.min(axis=0) + points.max(axis=0))
        reach = float(np.linalg.norm(points - target, axis=1).max())
        if not (np.all(np.isfinite(target)) and reach < MAX_COORDINATE):
            raise ValueError(
                f"cannot frame a volume whose bounding sphere has radius {reach:.3g}: the "
                f"kernels' float32 arithmetic needs less than {MAX_COORDINATE:.0e}; rescale the "
                "scene (spacing, origin)"
            )
        if distance is not None and distance <= reach:
            raise ValueError(
                f"distance {distance:g} puts the rig inside the volume's bounding sphere "
                f"(radius {reach:g} about the framed centre); give a larger distance"
            )
        aspect = W / H
        if distance is None:
            fov_y = DEFAULT_FOV_Y if fov_y is None else fov_y
            distance = max(
                _framing.fill_distance(points, target, d, up, fov_y, aspect, fill) for d in fitted
            )
            distance = max(distance, 1.001 * reach)  # the rig stays outside the content
        elif fov_y is None:
            fov_y = max(
                _framing.fill_fov(points, target, d, up, distance, aspect, fill) for d in fitted
            )
        if zoom is not None:
            fov_y = zoomed_fov(fov_y, positive_float("zoom", zoom))
        if baseline is None:
            baseline = cone_baseline(cone, distance if focus is None else focus, (nu, nv))
        cam = cls(
            target + distance * direction,
            target,
            up=up,
            views=(nu, nv),
            view_size=(W, H),
            fov_y=fov_y,
            baseline=baseline,
            focus=focus,
        )
        cam.check_reach(volume)
        return cam

    @property
    def half_window(self) -> tuple[float, float]:
        """(w, h): half-width and half-height of the shared window on the focal plane."""
        h = self.focus * math.tan(math.radians(self.fov_y) / 2.0)
        W, H = self.view_size
        return h * W / H, h

    def camera_position(self, i: int, j: int) -> np.ndarray:
        nu, nv = self.views
        bx, by = self.baseline
        return (
            self.center
            + (i - (nu - 1) / 2.0) * bx * self.right
            - (j - (nv - 1) / 2.0) * by * self.true_up
        )

    def shared(self) -> dict:
        """The plain parameters the kernels read (see kernels/shared.h: CameraParams)."""
        w, h = self.half_window
        return dict(
            center=self.center.tolist(),
            forward=self.forward.tolist(),
            right=self.right.tolist(),
            up=self.true_up.tolist(),
            focus=self.focus,
            half_w=w,
            half_h=h,
            views=self.views,
            view_size=self.view_size,
            baseline=self.baseline.tolist(),
        )

    def __repr__(self) -> str:
        return (
            f"LightFieldCamera(center={self.center.tolist()}, look_at={self.look_at.tolist()}, "
            f"views={self.views}, view_size={self.view_size}, fov_y={self.fov_y}, "
            f"baseline={self.baseline.tolist()}, focus={self.focus})"
        )


# -- the orbit's geometry (LightFieldCamera.orbit and the viewer's rig share it) --------------
def orbit_up(volume) -> tuple[float, float, float]:
    """The axis a rig orbits about by default: the data's superior axis (+z of RAS world
    space) for an oriented volume, else +y."""
    return (0.0, 0.0, 1.0) if getattr(volume, "oriented", False) else (0.0, 1.0, 0.0)


def orbit_axes(up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(front, side): the unit directions of azimuth 0 and 90 degrees in the plane normal to
    the unit `up`. Azimuth 0 looks from the front: +z for a +y up, anterior (+y) for RAS +z up."""
    ref = np.array([0.0, 0.0, 1.0]) if abs(up[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    front = ref - np.dot(ref, up) * up
    front /= np.linalg.norm(front)
    return front, np.cross(up, front)


def orbit_direction(up: np.ndarray, azimuth: float, elevation: float) -> np.ndarray:
    """The unit direction from the orbit's centre to the rig, `azimuth` about the unit `up`
    and `elevation` above the orbit plane (radians)."""
    front, side = orbit_axes(up)
    return (
        math.cos(elevation) * (math.cos(azimuth) * front + math.sin(azimuth) * side)
        + math.sin(elevation) * up
    )


def zoomed_fov(fov_y: float, zoom: float) -> float:
    """The vertical field of view (degrees) that magnifies `fov_y`'s images `zoom` times."""
    return math.degrees(2.0 * math.atan(math.tan(math.radians(fov_y) / 2.0) / zoom))


def cone_baseline(cone: float, focus: float, views) -> tuple[float, float]:
    """The baseline (bx, by) that puts the outermost cameras `cone` degrees apart seen from
    the focal plane `focus` away."""
    nu, nv = views
    spread = 2.0 * focus * math.tan(math.radians(cone) / 2.0)
    return (spread / (nu - 1) if nu > 1 else 0.0, spread / (nv - 1) if nv > 1 else 0.0)
