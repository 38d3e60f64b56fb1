"""The Looking Glass interleave in numpy: a quilt to the display-native image.

A Looking Glass is a lenticular monitor: each sub-pixel (R, G or B of one screen pixel) is
seen from one direction, and so shows one view of the quilt. The display's calibration
(`visual.json`) says which. For output pixel (x, y) of a `screenW` x `screenH` screen (y
counted from the bottom), its centre (u, v) = ((x + ½) / screenW, (y + ½) / screenH) and
sub-pixel c in {0, 1, 2} (R, G, B):

    pitch_u = pitch · screenW / DPI · cos(atan(1 / slope))
    tilt    = screenH / (screenW · slope)                  (negated when flipImageX)
    subp    = 1 / (3 · screenW)                            (negated when flipImageX)
    x_c     = u + c · subp,  y_c = v                       (without sub-pixel cells;
                                                            c → 2 − c when flipSubp)
    x_c     = u + offsetX_c / screenW,  y_c = v + offsetY_c / screenH
                                                           (with cells: the pixel's cell)
    phase   = fract((x_c + y_c · tilt) · pitch_u − center)
    t       = 1 − phase  (phase when invView is 0)         the view position in [0, 1]
    view    = min(floor(t · N), N − 1)                     N = the quilt's views

Sub-pixel cells (`subpixelCells`, Gen3 panels) give, per cell, the x/y offset of R, G and B
in display pixels (0.3333 is a third of a pixel to the right; negated in x when flipImageX,
like `subp`); `CellPatternMode` picks the cell of pixel (x, y): 0 → cell 0; 1 → 0 where x
and y have the same parity, else 1; 2 → y mod 4; 3 → (y + 2·(x mod 2)) mod 4; 4 → x mod 2;
always modulo the number of cells. `flipSubp` reverses the sub-pixel order of cell-less
panels (cells give each sub-pixel's place themselves).

View filtering, with view k centred at t = (k + ½) / N:

- ``nearest``: the view above, weight 1;
- ``linear``: the two views whose centres bracket t, weighted by where t lies between
  them (views past the cone's ends clamp to the end views: the first and last views are
  neighbours in phase but not in the rig, and never blend);
- ``gaussian``: the views within about 4σ of t (at least one either side), weighted by
  exp(−(t − centre)² / 2σ²), σ = 0.01 in t, normalised over the views that exist.

Then, per sub-pixel, view dimming (``dimming``) multiplies by a ramp that is 0 for t within
0.05 of either cone end and reaches 1 at 0.2 (smoothstep), and the edge fade multiplies
every pixel by a smoothstep over the last ``edge_fade`` (1 %) of the screen at each edge.

Where a view is sampled: tile k (column k mod cols, row k div cols counted from the
bottom; tiles of quilt size // layout, anchored at the quilt's bottom-left) at (u, v),
mirrored by flipImageX/flipImageY, plus the focus shift ``focus · (2 (k + ½) / N − 1)``
tile widths in u (0 at the centre view, ±focus at the outermost: positive values move the
right-hand views' images left, which brings the scene toward the viewer). ``sampling``
``"linear"`` is bilinear between the tile's texel centres, clamped to the tile's edge
texels (never reading a neighbouring tile); ``"nearest"`` takes the texel (u, v) lies in.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from typing import Literal

import numpy as np

from .io.quilts import tile_origin

Filter = Literal["nearest", "linear", "gaussian"]
Sampling = Literal["linear", "nearest"]
FILTERS = ("nearest", "linear", "gaussian")
SAMPLINGS = ("linear", "nearest")
CELL_PATTERNS = (0, 1, 2, 3, 4)
MAX_CELLS = 16  # as many as the page's shader holds
GAUSSIAN_SIGMA = 0.01  # in t (a view is 1/N wide)
DIM_END = 0.05  # view dimming: black within this much of either end of the cone (in t) ...
DIM_SIZE = 0.15  # ... then a smoothstep to full brightness over this much
EDGE_FADE = 0.01  # the edge fade's width, as a fraction of the screen
DEFAULT_FILTER: Filter = "linear"

REQUIRED = ("pitch", "slope", "center", "DPI", "screenW", "screenH")
FLAGS = ("flipImageX", "flipImageY", "flipSubp", "invView")
CELL_KEYS = ("ROffsetX", "ROffsetY", "GOffsetX", "GOffsetY", "BOffsetX", "BOffsetY")


@dataclasses.dataclass(frozen=True)
class Calibration:
    """A Looking Glass calibration (the display's `visual.json`).

    The attributes are the file's fields in snake case: pitch, slope, center, DPI (`dpi`),
    screenW/screenH (`screen_w`, `screen_h`, pixels), flipImageX/Y (`flip_x`, `flip_y`),
    flipSubp, invView, viewCone, verticalAngle, serial, subpixelCells (each cell the six
    offsets R x, R y, G x, G y, B x, B y in display pixels) and CellPatternMode
    (`cell_pattern`). Read one with `Calibration.load(path)` or `Calibration.from_json(doc)`.
    """

    pitch: float
    slope: float
    center: float
    dpi: float
    screen_w: int
    screen_h: int
    flip_x: bool = False
    flip_y: bool = False
    flip_subp: bool = False
    inv_view: bool = False
    view_cone: float = 40.0
    vertical_angle: float = 0.0
    serial: str = ""
    subpixel_cells: tuple[tuple[float, float, float, float, float, float], ...] = ()
    cell_pattern: int = 0

    def __post_init__(self):
        for name in ("pitch", "slope", "center", "dpi", "view_cone", "vertical_angle"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"calibration {name} must be a finite number, got {v!r}")
        for name in ("pitch", "dpi"):
            if getattr(self, name) <= 0:
                raise ValueError(f"calibration {name} must be positive, got {getattr(self, name)}")
        if self.slope == 0:
            raise ValueError("calibration slope must not be zero")
        for name in ("screen_w", "screen_h"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"calibration {name} must be a positive integer, got {v!r}")
        if self.cell_pattern not in CELL_PATTERNS:
            raise ValueError(
                f"calibration CellPatternMode must be one of 0-4, got {self.cell_pattern!r}"
            )
        if len(self.subpixel_cells) > MAX_CELLS:
            raise ValueError(
                f"calibration has {len(self.subpixel_cells)} subpixelCells; at most "
                f"{MAX_CELLS} are supported"
            )
        for i, cell in enumerate(self.subpixel_cells):
            if len(cell) != 6 or not all(math.isfinite(float(o)) for o in cell):
                raise ValueError(f"calibration subpixelCells[{i}] must be six finite offsets")

    # --- reading and writing ------------------------------------------------------------------

    @classmethod
    def from_json(cls, doc) -> Calibration:
        """From a visual.json document: a dict or its JSON text, each value wrapped as
        {"value": x} or plain. Raises ValueError naming the field that is missing or wrong."""
        if isinstance(doc, Calibration):
            return doc
        if isinstance(doc, (str, bytes)):
            try:
                doc = json.loads(doc)
            except json.JSONDecodeError as exc:
                raise ValueError(f"calibration is not valid JSON: {exc}") from None
        if not isinstance(doc, dict):
            raise ValueError("calibration must be a JSON object (a Looking Glass visual.json)")

        def number(name, default=None, where=doc, label=None):
            label = label or name
            v = _unwrap(where.get(name), label)
            if v is None:
                if default is None:
                    raise ValueError(f"calibration lacks {label!r}")
                return default
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"calibration {label!r} must be a finite number, got {v!r}")
            return float(v)

        values = {name: number(name) for name in REQUIRED}
        for name in ("screenW", "screenH"):
            v = values[name]
            if v != round(v) or v < 1:
                raise ValueError(f"calibration {name!r} must be a positive whole number, got {v}")
        flags = {name: number(name, 0.0) > 0.5 for name in FLAGS}
        pattern = number("CellPatternMode", 0.0)
        if pattern != round(pattern) or round(pattern) not in CELL_PATTERNS:
            raise ValueError(f"calibration 'CellPatternMode' must be one of 0-4, got {pattern:g}")
        serial = _unwrap(doc.get("serial"), "serial")
        if serial is None:
            serial = ""
        if not isinstance(serial, str):
            raise ValueError(f"calibration 'serial' must be a string, got {serial!r}")
        cells = _unwrap(doc.get("subpixelCells"), "subpixelCells")
        if cells is None:
            cells = []
        if not isinstance(cells, (list, tuple)):
            raise ValueError(f"calibration 'subpixelCells' must be a list, got {cells!r}")
        parsed = []
        for i, cell in enumerate(cells):
            if not isinstance(cell, dict):
                raise ValueError(f"calibration 'subpixelCells[{i}]' must be an object")
            parsed.append(
                tuple(number(k, where=cell, label=f"subpixelCells[{i}].{k}") for k in CELL_KEYS)
            )
        return cls(
            pitch=values["pitch"],
            slope=values["slope"],
            center=values["center"],
            dpi=values["DPI"],
            screen_w=int(round(values["screenW"])),
            screen_h=int(round(values["screenH"])),
            flip_x=flags["flipImageX"],
            flip_y=flags["flipImageY"],
            flip_subp=flags["flipSubp"],
            inv_view=flags["invView"],
            view_cone=number("viewCone", 40.0),
            vertical_angle=number("verticalAngle", 0.0),
            serial=serial,
            subpixel_cells=tuple(parsed),
            cell_pattern=int(round(pattern)),
        )

    @classmethod
    def load(cls, path) -> Calibration:
        """From a visual.json file; a ValueError names the file and the field."""
        try:
            with open(path, encoding="utf-8") as f:
                text = f.read()
        except UnicodeDecodeError:
            raise ValueError(f"{os.fspath(path)}: calibration is not a text file") from None
        try:
            return cls.from_json(text)
        except ValueError as exc:
            raise ValueError(f"{os.fspath(path)}: {exc}") from None

    @classmethod
    def of(cls, calibration) -> Calibration:
        """A Calibration from a Calibration, a visual.json dict or JSON text, or a path."""
        if isinstance(calibration, Calibration):
            return calibration
        if isinstance(calibration, dict):
            return cls.from_json(calibration)
        if isinstance(calibration, (str, bytes)) and str(calibration).lstrip()[:1] == "{":
            return cls.from_json(calibration)
        if isinstance(calibration, (str, os.PathLike)):
            return cls.load(calibration)
        raise TypeError(f"expected a calibration (visual.json), got {type(calibration).__name__}")

    def flat(self) -> dict:
        """The fields under visual.json's names as plain JSON values (what the page reads)."""
        return {
            "pitch": self.pitch,
            "slope": self.slope,
            "center": self.center,
            "DPI": self.dpi,
            "screenW": float(self.screen_w),
            "screenH": float(self.screen_h),
            "flipImageX": float(self.flip_x),
            "flipImageY": float(self.flip_y),
            "flipSubp": float(self.flip_subp),
            "invView": float(self.inv_view),
            "viewCone": self.view_cone,
            "verticalAngle": self.vertical_angle,
            "serial": self.serial,
            "subpixelCells": [dict(zip(CELL_KEYS, cell)) for cell in self.subpixel_cells],
            "CellPatternMode": float(self.cell_pattern),
        }

    def to_json(self) -> dict:
        """A visual.json document (numbers wrapped as {"value": x}, as the display's own)."""
        out = {}
        for k, v in self.flat().items():
            out[k] = v if k in ("serial", "subpixelCells") else {"value": v}
        return out

    # --- the interleave's constants -----------------------------------------------------------

    @property
    def pitch_u(self) -> float:
        """Lenticules across the screen's width (along u)."""
        return self.pitch * self.screen_w / self.dpi * math.cos(math.atan(1.0 / self.slope))

    @property
    def tilt(self) -> float:
        t = self.screen_h / (self.screen_w * self.slope)
        return -t if self.flip_x else t

    @property
    def subp(self) -> float:
        s = 1.0 / (3.0 * self.screen_w)
        return -s if self.flip_x else s

    @property
    def cell_offsets(self) -> np.ndarray:
        """(cells, 3, 2): per cell, sub-pixel c's (x, y) offset in [0, 1] screen units."""
        a = np.asarray(self.subpixel_cells, np.float64).reshape(-1, 3, 2)
        a = a / np.array([self.screen_w, self.screen_h], np.float64)
        if self.flip_x:
            a[..., 0] = -a[..., 0]
        return a

    @property
    def display(self):
        """The Looking Glass this calibration's serial names (io.devices), or None."""
        from .io.devices import display_for_serial

        return display_for_serial(self.serial)

    @property
    def generation(self) -> int | None:
        """3 for panels with sub-pixel cells or a Gen3 serial, else the serial's display's."""
        if self.subpixel_cells:
            return 3
        d = self.display
        return d.generation if d is not None else None


def _unwrap(v, label):
    if isinstance(v, dict):
        if "value" not in v:
            raise ValueError(f"calibration {label!r} is an object without a 'value'")
        return v["value"]
    return v


def default_dimming(calibration) -> bool:
    """View dimming by default on Gen3 panels (Go, Spatial Displays, any with sub-pixel
    cells), off on the others."""
    return Calibration.of(calibration).generation == 3


def cell_of_pixel(x, y, pattern: int, cells: int):
    """The sub-pixel cell of pixel (x, y) (integers, y from the bottom) by CellPatternMode."""
    x = np.asarray(x)
    y = np.asarray(y)
    if pattern == 0:
        cell = np.zeros(np.broadcast_shapes(x.shape, y.shape), np.int64)
    elif pattern == 1:
        cell = ((x % 2) != (y % 2)).astype(np.int64)
    elif pattern == 2:
        cell = y % 4 + 0 * x
    elif pattern == 3:
        cell = (y + 2 * (x % 2)) % 4
    elif pattern == 4:
        cell = x % 2 + 0 * y
    else:
        raise ValueError(f"CellPatternMode must be one of 0-4, got {pattern!r}")
    return cell % max(int(cells), 1)


def view_position(cal: Calibration, rows=None) -> np.ndarray:
    """t in [0, 1] of every sub-pixel: (len(rows), screenW, 3), rows counted from the top
    of the image (all of them by default), channels R, G, B."""
    W, H = cal.screen_w, cal.screen_h
    rows = np.arange(H) if rows is None else np.asarray(rows)
    x = np.arange(W)
    y = H - 1 - rows  # from the bottom
    u = (x + 0.5) / W
    v = (y + 0.5) / H
    if cal.subpixel_cells:
        cell = cell_of_pixel(x[None, :], y[:, None], cal.cell_pattern, len(cal.subpixel_cells))
        off = cal.cell_offsets[cell]  # (h, W, 3, 2)
        xc = u[None, :, None] + off[..., 0]
        yc = v[:, None, None] + off[..., 1]
    else:
        order = np.array([2.0, 1.0, 0.0] if cal.flip_subp else [0.0, 1.0, 2.0])
        xc = u[None, :, None] + order * cal.subp
        yc = v[:, None, None]
    phase = (xc + yc * cal.tilt) * cal.pitch_u - cal.center
    phase -= np.floor(phase)
    return 1.0 - phase if cal.inv_view else phase


def gaussian_radius(views: int, sigma: float = GAUSSIAN_SIGMA) -> int:
    """Views either side of the nearest that the Gaussian filter weighs (4σ, at least 1)."""
    return max(1, math.ceil(4.0 * sigma * views - 1e-9))


def filter_taps(t, views: int, filter: Filter = DEFAULT_FILTER, sigma: float = GAUSSIAN_SIGMA):
    """(views, weights), each t.shape + (taps,): the views a sub-pixel at t shows and their
    weights (summing to 1), by the module's filter rules."""
    t = np.asarray(t, np.float64)
    n = int(views)
    if filter == "nearest":
        k = np.minimum(np.floor(t * n), n - 1).astype(np.int32)
        return k[..., None], np.ones(k.shape + (1,), np.float64)
    if filter == "linear":
        f = t * n - 0.5
        k0 = np.floor(f)
        a = f - k0
        k = k0.astype(np.int32)[..., None] + np.array([0, 1], np.int32)
        return np.clip(k, 0, n - 1), np.stack([1.0 - a, a], axis=-1)
    if filter == "gaussian":
        if not sigma > 0:
            raise ValueError(f"the Gaussian filter's sigma must be positive, got {sigma}")
        r = gaussian_radius(n, sigma)
        kn = np.minimum(np.floor(t * n), n - 1)
        k = kn[..., None] + np.arange(-r, r + 1)
        d = t[..., None] - (k + 0.5) / n
        dn = t - (kn + 0.5) / n
        # relative to the nearest view's weight (1), so that nothing underflows
        w = np.exp(-(d * d - (dn * dn)[..., None]) / (2.0 * sigma * sigma))
        w[(k < 0) | (k >= n)] = 0.0
        w /= w.sum(axis=-1, keepdims=True)
        return np.clip(k, 0, n - 1).astype(np.int32), w
    raise ValueError(f"unknown view filter {filter!r}; choose one of {', '.join(FILTERS)}")


def _smoothstep(a, b, x):
    s = np.clip((x - a) / (b - a), 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def view_dimming(t, end: float = DIM_END, size: float = DIM_SIZE):
    """The dimming factor at view position t: 0 near the cone's ends, 1 in its middle."""
    t = np.asarray(t, np.float64)
    rise = _smoothstep(end, end + size, t)
    return np.minimum(rise, 1.0 - _smoothstep(1.0 - end - size, 1.0 - end, t))


def edge_fade_factor(cal: Calibration, width: float = EDGE_FADE, rows=None) -> np.ndarray:
    """(len(rows), screenW): 1 inside, falling to 0 over the last `width` of each edge."""
    W, H = cal.screen_w, cal.screen_h
    rows = np.arange(H) if rows is None else np.asarray(rows)
    if not width > 0:
        return np.ones((len(rows), W))
    u = (np.arange(W) + 0.5) / W
    v = (H - 1 - rows + 0.5) / H
    fu = np.minimum(_smoothstep(0.0, width, u), _smoothstep(0.0, width, 1.0 - u))
    fv = np.minimum(_smoothstep(0.0, width, v), _smoothstep(0.0, width, 1.0 - v))
    return fv[:, None] * fu[None, :]


@dataclasses.dataclass(frozen=True)
class ViewMap:
    """Per output sub-pixel (screenH, screenW, 3; rows from the top, channels R, G, B): the
    views it shows (`views`, with a last axis of taps), their `weights` (summing to 1 over
    the taps), the view position `t` and the `dimming` factor (1 where dimming is off)."""

    views: np.ndarray
    weights: np.ndarray
    t: np.ndarray
    dimming: np.ndarray


def view_map(
    calibration,
    columns: int,
    rows: int,
    filter: Filter = DEFAULT_FILTER,
    *,
    views: int | None = None,
    dimming: bool | None = False,
    sigma: float = GAUSSIAN_SIGMA,
) -> ViewMap:
    """Which view(s) each sub-pixel of the screen shows, and with what weights. Holds the
    whole screen's taps at once (about 100 bytes per pixel per tap): for checking and for
    small screens; `interleave` goes through the screen in blocks."""
    cal = Calibration.of(calibration)
    n = _views(columns, rows, views)
    t = view_position(cal)
    k, w = filter_taps(t, n, filter, sigma)
    dim = view_dimming(t) if _dimming(cal, dimming) else np.ones_like(t)
    return ViewMap(k, w, t, dim)


def _views(columns, rows, views):
    columns, rows = int(columns), int(rows)
    if columns < 1 or rows < 1:
        raise ValueError(f"a quilt needs at least one column and row, got {columns}x{rows}")
    n = columns * rows if views is None else int(views)
    if not 1 <= n <= columns * rows:
        raise ValueError(f"a {columns}x{rows} quilt cannot hold {n} views")
    return n


def _dimming(cal, dimming):
    return default_dimming(cal) if dimming is None else bool(dimming)


def interleave(
    quilt,
    calibration,
    columns: int,
    rows: int,
    filter: Filter = DEFAULT_FILTER,
    focus: float = 0.0,
    dimming: bool | None = None,
    edge_fade: float = EDGE_FADE,
    *,
    views: int | None = None,
    sampling: Sampling = "linear",
    sigma: float = GAUSSIAN_SIGMA,
) -> np.ndarray:
    """The display-native image of a quilt: (screenH, screenW, channels), rows from the top.

    `quilt` is (height, width, 3 or 4), rows from the top as images are (tile 0 at the
    bottom-left); an integer quilt gives an image of its dtype (rounded), a float one
    float32. A 4th channel is interleaved as alpha, the mean over R, G and B of the alpha
    that each one's views give. `calibration` is a Calibration, a visual.json dict or a
    path. `dimming` None: on for Gen3 panels (see default_dimming). `edge_fade` 0: off.
    `views`: how many of the quilt's tiles hold views (all by default). See the module's
    docstring for the rules.
    """
    cal = Calibration.of(calibration)
    n = _views(columns, rows, views)
    if filter not in FILTERS:
        raise ValueError(f"unknown view filter {filter!r}; choose one of {', '.join(FILTERS)}")
    if sampling not in SAMPLINGS:
        raise ValueError(f"unknown sampling {sampling!r}; choose one of {', '.join(SAMPLINGS)}")
    if not math.isfinite(float(focus)):
        raise ValueError(f"focus must be a finite number, got {focus!r}")
    if not (math.isfinite(float(edge_fade)) and 0 <= edge_fade < 0.5):
        raise ValueError(f"edge_fade must lie in [0, 0.5), got {edge_fade!r}")
    q = np.asarray(quilt)
    if q.ndim != 3 or q.shape[2] not in (3, 4):
        raise ValueError(f"a quilt must be (height, width, 3 or 4), got shape {q.shape}")
    Hq, Wq, C = q.shape
    tw, th = Wq // int(columns), Hq // int(rows)
    if tw < 1 or th < 1:
        raise ValueError(f"a {Wq}x{Hq} quilt is too small for {columns}x{rows} tiles")
    planes = np.ascontiguousarray(np.moveaxis(q, 2, 0), dtype=np.float32).reshape(C, -1)
    k = np.arange(n)
    top, left = tile_origin(k, int(columns), int(rows), tw, th, quilt_height=Hq)
    origin = (top * Wq + left).astype(np.int64)
    shift = float(focus) * (2.0 * (k + 0.5) / n - 1.0)  # per view, in tile widths
    dim_on = _dimming(cal, dimming)

    W, H = cal.screen_w, cal.screen_h
    out = np.empty((H, W, C), np.float32)
    taps = 1 if filter == "nearest" else 2 if filter == "linear" else 2 * gaussian_radius(n) + 1
    block = max(1, (1 << 19) // (W * 3 * taps))
    u = (np.arange(W) + 0.5) / W
    if cal.flip_x:
        u = 1.0 - u
    for r0 in range(0, H, block):
        rws = np.arange(r0, min(H, r0 + block))
        t = view_position(cal, rws)
        vk, vw = filter_taps(t, n, filter, sigma)  # (h, W, 3, K)
        vw = vw.astype(np.float32)
        vs = (H - 1 - rws + 0.5) / H
        if cal.flip_y:
            vs = 1.0 - vs
        ty = (1.0 - vs) * th - 0.5  # within the tile, from its top row
        if focus:
            tx = (u[None, :, None, None] + shift[vk]) * tw - 0.5  # (h, W, 3, K)
            ty_b = ty[:, None, None, None]
        else:
            tx = (u * tw - 0.5)[None, :, None, None]
            ty_b = ty[:, None, None, None]
        corners = _corners(tx, ty_b, tw, th, Wq, sampling)
        base = origin[vk]  # (h, W, 3, K)
        rgb = np.zeros(t.shape, np.float32)
        alpha = np.zeros(t.shape[:2], np.float32) if C == 4 else None
        for c in range(3):
            b = base[:, :, c, :]
            rgb[:, :, c] = (_gather(planes[c], b, corners, c) * vw[:, :, c, :]).sum(-1)
            if alpha is not None:
                alpha += (_gather(planes[3], b, corners, c) * vw[:, :, c, :]).sum(-1) / 3.0
        if dim_on:
            rgb *= view_dimming(t).astype(np.float32)
        if edge_fade > 0:
            rgb *= edge_fade_factor(cal, edge_fade, rws)[..., None].astype(np.float32)
        out[rws[0] : rws[-1] + 1, :, :3] = rgb
        if alpha is not None:
            out[rws[0] : rws[-1] + 1, :, 3] = alpha
    if np.issubdtype(q.dtype, np.integer):
        info = np.iinfo(q.dtype)
        return np.clip(np.rint(out), info.min, info.max).astype(q.dtype)
    return out


def _corners(tx, ty, tw, th, Wq, sampling):
    """[(offset within the quilt from a tile's origin, weight), ...] of the texels read."""
    if sampling == "nearest":
        ix = np.clip(np.floor(tx + 0.5), 0, tw - 1).astype(np.int64)
        iy = np.clip(np.floor(ty + 0.5), 0, th - 1).astype(np.int64)
        return [(iy * Wq + ix, None)]
    fx, fy = np.floor(tx), np.floor(ty)
    ax, ay = (tx - fx).astype(np.float32), (ty - fy).astype(np.float32)
    x0 = np.clip(fx, 0, tw - 1).astype(np.int64)
    x1 = np.clip(fx + 1, 0, tw - 1).astype(np.int64)
    y0 = np.clip(fy, 0, th - 1).astype(np.int64) * Wq
    y1 = np.clip(fy + 1, 0, th - 1).astype(np.int64) * Wq
    return [
        (y0 + x0, (1 - ax) * (1 - ay)),
        (y0 + x1, ax * (1 - ay)),
        (y1 + x0, (1 - ax) * ay),
        (y1 + x1, ax * ay),
    ]


def _gather(plane, base, corners, c):
    """plane's values at base + each corner's offset, weighted: (h, W, K)."""
    total = None
    for off, w in corners:
        if off.ndim == 4 and off.shape[2] == 3:  # per channel (the focus shift)
            off = off[:, :, c, :]
            w = None if w is None else w[:, :, c, :]
        else:
            off = off[:, :, 0, :]
            w = None if w is None else w[:, :, 0, :]
        v = np.take(plane, base + off)
        v = v if w is None else v * w
        total = v if total is None else total + v
    return total
