"""The light-field camera of docs/conventions.md: a plane of cameras sharing one window on the
focal plane."""

from __future__ import annotations

import math

import numpy as np

from ._validate import as_volume, finite_float, finite_vector, positive_float, positive_int_pair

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
DEFAULT_MARGIN = 0.05  # the framed sphere's radius is enlarged by this fraction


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
        margin=DEFAULT_MARGIN,
    ):
        """The rig on a circle about `volume`'s centre, turning about `up`: step `step` of `steps`.

        The paper's experiment is a full rotation in 50 steps. The rig looks at the
        volume's centre from `elevation` degrees above the orbit plane.

        Framing: whatever of `distance` and `fov_y` is not given is chosen so that the
        volume's bounding sphere (radius enlarged by `margin`) lies inside every view of
        the rig, inside the border pixels, at every orbit position; with neither given,
        `fov_y` is 30 degrees (and with `focus` too, `fov_y` is fitted to it).
        `zoom` then magnifies the images about the centre (2: twice as large).

        `up` defaults to the data's superior axis (+z of RAS world space) when the volume
        is oriented, else +y. `view_cone` (degrees, default 40 for a horizontal-only rig
        as Looking Glass displays expect, 20 for a full-parallax grid) spreads the cameras
        so that the outermost ones are that angle apart seen from the focal plane; an
        explicit `baseline` (bx, by) replaces it. `focus` is the distance from the rig to
        the zero-parallax plane (default: through the volume's centre). `volume` may be a
        3D numpy array (spacing 1); `total` splits a total resolution among the views.
        """
        volume = as_volume(volume)
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
            raise ValueError(f"steps must be a positive integer, got {steps!r}")
        step = finite_float("step", step)
        if up is None:
            up = (0.0, 0.0, 1.0) if getattr(volume, "oriented", False) else (0.0, 1.0, 0.0)
        up = finite_vector("up", up, 3)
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
        margin = finite_float("margin", margin)
        if margin < 0:
            raise ValueError(f"margin must be non-negative, got {margin}")
        radius = float(getattr(volume, "radius", 0.5 * float(np.linalg.norm(volume.extent))))
        sphere = radius * (1.0 + margin)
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
        frame = _Framing(sphere, (nu, nv), (W, H), cone, baseline, focus)
        fit_fov = fov_y is None
        if distance is None:
            # The distance for the focal plane through the centre; another focal plane then
            # changes only the field of view (a focus far from the centre has no distance).
            centred = _Framing(sphere, (nu, nv), (W, H), cone, baseline, None)
            distance = centred.fit_distance(DEFAULT_FOV_Y if fov_y is None else fov_y)
            fov_y = DEFAULT_FOV_Y if fov_y is None else fov_y
            fit_fov = fit_fov and focus is not None
        if fit_fov:
            fov_y = frame.fit_fov(distance)
        if zoom is not None:
            zoom = positive_float("zoom", zoom)
            fov_y = math.degrees(2.0 * math.atan(math.tan(math.radians(fov_y) / 2.0) / zoom))
        F = distance if focus is None else focus
        if baseline is None:
            spread = 2.0 * F * math.tan(math.radians(cone) / 2.0)
            baseline = (spread / (nu - 1) if nu > 1 else 0.0, spread / (nv - 1) if nv > 1 else 0.0)

        # Step 0 looks from the front: +z for a +y up (as before), anterior (+y) for RAS +z up.
        ref = np.array([0.0, 0.0, 1.0]) if abs(up[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
        front = ref - np.dot(ref, up) * up
        front /= np.linalg.norm(front)
        side = np.cross(up, front)
        angle = 2.0 * math.pi * step / steps
        el = math.radians(elevation)
        direction = (
            math.cos(el) * (math.cos(angle) * front + math.sin(angle) * side) + math.sin(el) * up
        )
        target = np.asarray(volume.center, dtype=np.float64)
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


class _Framing:
    """Fits the distance or the field of view so that a sphere at the look-at point lies
    inside every view of a rig.

    Per axis the test is 2D: the frustum's side plane through an outermost camera (offset
    -X or +X from the rig's centre) and the window's edge (half-size w on the focal plane
    at F) must stay at least the radius from the sphere's centre (at depth d):
    ((w + X) d - X F) / sqrt(F^2 + (w + X)^2) >= radius, and the same with -X. The
    window fitted is the one inside the border pixels, so that they stay clear.
    """

    def __init__(self, radius, views, view_size, cone, baseline, focus):
        if not (math.isfinite(radius) and radius > 0):
            raise ValueError(f"cannot frame a volume whose bounding sphere has radius {radius}")
        W, H = view_size
        self.radius, self.views, self.aspect = radius, views, W / H
        self.cone, self.baseline, self.focus = cone, baseline, focus
        # The share of each half-window inside its border pixels (all of it below 3 pixels).
        self.inner = (1.0 - 2.0 / W if W > 2 else 1.0, 1.0 - 2.0 / H if H > 2 else 1.0)

    def _geometry(self, d):
        F = d if self.focus is None else self.focus
        offsets = []
        for n, axis in zip(self.views, (0, 1)):
            if self.baseline is not None:
                offsets.append(0.5 * (n - 1) * float(self.baseline[axis]))
            else:
                offsets.append(F * math.tan(math.radians(self.cone) / 2.0) if n > 1 else 0.0)
        return F, offsets

    @staticmethod
    def _clearance(half, offset, d, F):
        return min(((half + o) * d - o * F) / math.hypot(F, half + o) for o in (offset, -offset))

    def _fits(self, d, tan_y):
        F, (X, Y) = self._geometry(d)
        h = F * tan_y
        w = h * self.aspect
        return (
            min(
                self._clearance(w * self.inner[0], X, d, F),
                self._clearance(h * self.inner[1], Y, d, F),
            )
            >= self.radius
        )

    def fit_distance(self, fov_y) -> float:
        tan_y = math.tan(math.radians(fov_y) / 2.0)
        lo, hi = self.radius, 2.0 * self.radius
        while not self._fits(hi, tan_y):
            lo, hi = hi, 2.0 * hi
            if not hi <= 1e12 * self.radius:  # (also ends the search on a NaN)
                raise ValueError(
                    f"no distance frames the volume with fov_y={fov_y} and this "
                    "baseline or focus: widen fov_y or lower the baseline"
                )
        for _ in range(100):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if self._fits(mid, tan_y) else (mid, hi)
        return hi

    def fit_fov(self, d) -> float:
        F, (X, Y) = self._geometry(d)
        if d <= self.radius * 1.0001:
            raise ValueError(
                f"distance {d:.4g} puts the cameras inside the volume's bounding "
                f"sphere (radius {self.radius:.4g} with the margin): the volume "
                "cannot fit in the views; give a larger distance, or fov_y"
            )

        def half_needed(offset):
            lo, hi = 0.0, F
            while not self._clearance(hi, offset, d, F) >= self.radius:
                lo, hi = hi, 2.0 * hi
                if not hi <= 1e12 * F:  # (also ends the search on a NaN)
                    raise ValueError(
                        f"no field of view frames the volume at distance {d:.4g} "
                        "with this baseline or focus"
                    )
            for _ in range(100):
                mid = 0.5 * (lo + hi)
                fits = self._clearance(mid, offset, d, F) >= self.radius
                lo, hi = (lo, mid) if fits else (mid, hi)
            return hi

        h = max(half_needed(Y) / self.inner[1], half_needed(X) / self.inner[0] / self.aspect)
        fov = math.degrees(2.0 * math.atan(h / F))
        if fov >= 179.0:
            raise ValueError(
                f"framing the volume at distance {d:.4g} needs fov_y={fov:.1f} "
                "degrees; give a larger distance"
            )
        return fov
