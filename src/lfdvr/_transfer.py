"""Transfer functions: straight RGBA tables over a value range, alpha per reference step.

Named tables (`TransferFunction.preset`): the built-in colour maps ('fire', 'bone', 'cool',
'grey' / 'gray'), modality presets with their value ranges in the data's units ('ct-bone',
'ct-soft-tissue', 'ct-lung' in Hounsfield units; 'mr-default' and 'ultrasound' over the
data's own range) and, when matplotlib is installed, every matplotlib colormap name
('viridis', 'magma', ...) with a rising opacity ramp.
"""

from __future__ import annotations

import numpy as np

BUILTIN = ("fire", "bone", "cool", "grey", "gray")
ALIASES = {"gray": "grey"}

# Modality presets: control points (value, r, g, b, alpha), linear between them and constant
# beyond the ends. CT values are Hounsfield units; the others are fractions of the data's
# range (None: the range comes from the data). Opacities are per reference step (one voxel).
MODALITY = {
    "ct-bone": (
        (
            (100.0, 0.55, 0.25, 0.15, 0.0),
            (200.0, 0.80, 0.55, 0.35, 0.08),
            (400.0, 0.95, 0.88, 0.75, 0.45),
            (1000.0, 1.00, 0.98, 0.92, 0.80),
            (2000.0, 1.00, 1.00, 1.00, 0.90),
        ),
        "HU",
    ),
    "ct-soft-tissue": (
        (
            (-300.0, 0.40, 0.20, 0.15, 0.0),
            (-100.0, 0.85, 0.65, 0.45, 0.02),  # fat
            (40.0, 0.80, 0.30, 0.25, 0.10),  # muscle, organs
            (200.0, 0.95, 0.60, 0.50, 0.20),  # contrast-enhanced tissue
            (400.0, 1.00, 0.95, 0.88, 0.60),  # bone
            (1500.0, 1.00, 1.00, 1.00, 0.80),
        ),
        "HU",
    ),
    "ct-lung": (
        (
            (-1000.0, 0.30, 0.30, 0.40, 0.0),  # air: clear
            (-900.0, 0.70, 0.55, 0.55, 0.02),
            (-600.0, 0.90, 0.60, 0.55, 0.12),  # parenchyma, airway walls
            (-300.0, 0.95, 0.70, 0.60, 0.05),
            (-100.0, 0.90, 0.80, 0.70, 0.0),  # soft tissue and beyond: clear
        ),
        "HU",
    ),
    "mr-default": (
        (
            (0.00, 0.00, 0.00, 0.00, 0.0),
            (0.08, 0.30, 0.05, 0.02, 0.0),
            (0.25, 0.60, 0.30, 0.15, 0.08),
            (0.60, 0.85, 0.75, 0.60, 0.25),
            (1.00, 1.00, 1.00, 1.00, 0.45),
        ),
        None,
    ),
    "ultrasound": (
        (
            (0.00, 0.00, 0.00, 0.00, 0.0),
            (0.20, 0.50, 0.25, 0.05, 0.0),
            (0.50, 0.90, 0.60, 0.25, 0.15),
            (1.00, 1.00, 0.95, 0.80, 0.50),
        ),
        None,
    ),
}
MODALITY_TABLE_SIZE = 1024  # fine enough for a bone edge over a few dozen HU


class TransferFunction:
    """A table of N >= 2 straight (not premultiplied) RGBA entries over `value_range`.

    A value v maps to u = clamp((v - lo) / (hi - lo), 0, 1) and linearly
    between entries floor(u * (N - 1)) and the next. The alpha column is the
    opacity per reference step (`ref_step` of `render`).

    A transfer function is immutable (its table is read-only): `replace(table=...,
    value_range=...)` returns a changed, re-validated copy.
    """

    # Set once by __init__ (the transfer function is frozen after it).
    table: np.ndarray
    value_range: tuple[float, float]

    def __init__(self, table, value_range=(0.0, 1.0)):
        try:
            arr = np.asarray(table, dtype=np.float64)
        except (TypeError, ValueError):
            raise TypeError("table must be an (N, 4) array of RGBA numbers") from None
        if arr.ndim != 2 or arr.shape[1] != 4 or arr.shape[0] < 2:
            raise ValueError(f"table must have shape (N, 4) with N >= 2, got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError("table must be finite")
        if np.any(arr < 0) or np.any(arr > 1):
            raise ValueError("table entries must lie in [0, 1]")
        lo, hi = _value_range(value_range)
        table = np.array(arr, dtype=np.float32, order="C")  # our own copy
        table.flags.writeable = False
        object.__setattr__(self, "table", table)
        object.__setattr__(self, "value_range", (lo, hi))

    def __setattr__(self, name, value):
        raise AttributeError(
            f"TransferFunction is immutable; use tf.replace({name}=...) for a changed copy"
        )

    def __delattr__(self, name):
        raise AttributeError("TransferFunction is immutable")

    def replace(self, *, table=None, value_range=None) -> TransferFunction:
        """A copy with a new table and/or value range (validated like a new one)."""
        return type(self)(
            self.table if table is None else table,
            self.value_range if value_range is None else value_range,
        )

    @classmethod
    def ramp(cls, value_range=(0.0, 1.0), color=(1.0, 1.0, 1.0), opacity=0.1, threshold=0.0, n=256):
        """Constant colour; alpha zero below `threshold` (in u) and rising linearly to `opacity`."""
        u = np.linspace(0.0, 1.0, n)
        alpha = np.clip((u - threshold) / max(1.0 - threshold, 1e-6), 0.0, 1.0) * opacity
        table = np.empty((n, 4))
        table[:, :3] = color
        table[:, 3] = alpha
        return cls(table, value_range)

    @classmethod
    def preset(cls, name: str, value_range=None):
        """A named table (see the module's docstring for the names).

        `value_range` None: a modality preset's own range (Hounsfield units for CT),
        else (0, 1). Given, it replaces the preset's range (the table is stretched).
        """
        table, own = preset_table(name)
        if value_range is None:
            value_range = own if own is not None else (0.0, 1.0)
        return cls(table, value_range)

    def __repr__(self) -> str:
        return f"TransferFunction(N={len(self.table)}, value_range={self.value_range})"


def _value_range(value_range) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value_range)
    except (TypeError, ValueError):
        raise TypeError(f"value_range must be a pair (lo, hi), got {value_range!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi)):
        raise ValueError(f"value_range must be finite, got {(lo, hi)}")
    if lo >= hi:
        raise ValueError(f"value_range must have lo < hi, got {(lo, hi)}")
    # The kernels divide by hi - lo in float32.
    with np.errstate(over="ignore", invalid="ignore"):
        lo32, hi32 = np.float32(lo), np.float32(hi)
        narrow_or_wide = not np.isfinite(hi32 - lo32) or hi32 <= lo32
    if narrow_or_wide:
        raise ValueError(
            f"value_range {(lo, hi)} is not a float32 interval (too wide or too narrow)"
        )
    return lo, hi


def preset_names() -> list[str]:
    """The built-in and modality preset names (matplotlib's colormaps come on top)."""
    return list(BUILTIN) + list(MODALITY)


def preset_table(name: str) -> tuple[np.ndarray, tuple[float, float] | None]:
    """(table, own value range or None) of a named transfer function."""
    if not isinstance(name, str):
        raise TypeError(f"preset name must be a string, got {type(name).__name__}")
    key = ALIASES.get(name, name)
    if key in BUILTIN:
        return _builtin_table(key), None
    if key.lower() in MODALITY:
        points, units = MODALITY[key.lower()]
        return _table_from_points(points), ((points[0][0], points[-1][0]) if units else None)
    try:
        import matplotlib
    except ImportError:
        raise ValueError(
            f"unknown transfer-function preset {name!r}; choose one of "
            f"{', '.join(preset_names())} (matplotlib's colormap names need "
            "matplotlib: pip install lfdvr[plots])"
        ) from None
    try:
        cmap = matplotlib.colormaps[name]
    except KeyError:
        raise ValueError(
            f"unknown transfer-function preset {name!r}; choose one of "
            f"{', '.join(preset_names())} or a matplotlib colormap name "
            "(viridis, magma, ...)"
        ) from None
    u = np.linspace(0.0, 1.0, 256)
    rgb = np.asarray(cmap(u), dtype=np.float64)[:, :3]
    return np.column_stack([rgb, u * 0.3]), None  # the opacity ramp of 'grey'


def _builtin_table(name: str) -> np.ndarray:
    u = np.linspace(0.0, 1.0, 256)
    if name == "fire":
        rgb = np.stack(
            [np.clip(3 * u, 0, 1), np.clip(3 * u - 1, 0, 1), np.clip(3 * u - 2, 0, 1)], 1
        )
        alpha = np.clip((u - 0.15) / 0.85, 0, 1) ** 1.5 * 0.3
    elif name == "bone":
        rgb = np.stack([0.9 * u + 0.1, 0.85 * u + 0.1, 0.75 * u + 0.1], 1)
        alpha = np.clip((u - 0.3) / 0.7, 0, 1) * 0.5
    elif name == "cool":
        rgb = np.stack([u, 1 - u, np.ones_like(u)], 1)
        alpha = np.clip((u - 0.1) / 0.9, 0, 1) * 0.4
    else:  # grey
        rgb = np.stack([u, u, u], 1)
        alpha = u * 0.3
    return np.column_stack([rgb, alpha])


def _table_from_points(points) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    values = np.linspace(pts[0, 0], pts[-1, 0], MODALITY_TABLE_SIZE)
    return np.column_stack([np.interp(values, pts[:, 0], pts[:, c]) for c in range(1, 5)])


def percentile_range(data, low=0.5, high=99.5, max_samples=1 << 22) -> tuple[float, float]:
    """(low, high) percentiles of the finite values of `data` (NaN and inf ignored), widened
    to (lo, lo + 1) when flat and (0, 1) when nothing is finite. Large arrays are
    subsampled with a fixed stride (`max_samples` values), which moves a percentile by
    far less than a table entry."""
    a = np.asarray(getattr(data, "data", data)).reshape(-1)
    if a.size > max_samples:
        a = a[:: -(-a.size // max_samples)]
    if a.dtype.kind == "f":
        a = a[np.isfinite(a)]
    if a.size == 0:
        return 0.0, 1.0
    lo, hi = (float(v) for v in np.percentile(a, [low, high]))
    return (lo, hi) if hi > lo else (lo, lo + 1.0)


class TransferSpec:
    """A transfer function named on a command line, checked before any data is read:
    its table, and its own value range when it has one (a modality preset, a JSON "range")."""

    def __init__(self, spec: str):
        self.spec = spec
        table, self.own_range = _load_table(spec)
        self.table = TransferFunction(table).table  # validated now

    def build(self, value_range=None, fallback_range=None) -> TransferFunction:
        """The transfer function over `value_range` if given, else its own range, else
        `fallback_range` (a pair, or a callable returning one: the data's range), else (0, 1)."""
        rng = value_range if value_range is not None else self.own_range
        if rng is None:
            rng = fallback_range() if callable(fallback_range) else fallback_range
        return TransferFunction(self.table, (0.0, 1.0) if rng is None else rng)


def load_transfer_function(spec: str, value_range=None, fallback_range=None) -> TransferFunction:
    """A preset name, a JSON file ({"table": [[r, g, b, a], ...], "range": [lo, hi]}) or a
    CSV file of r,g,b,a rows (a header line is skipped).

    The range is `value_range` if given, else the spec's own (a JSON "range", a modality
    preset's), else `fallback_range` (a pair or a callable), else (0, 1).
    """
    return TransferSpec(spec).build(value_range, fallback_range)


def _load_table(spec: str):
    import json
    import os

    if not isinstance(spec, str):
        raise TypeError(f"transfer function must be a preset name or a file path, got {spec!r}")
    if not os.path.exists(spec):
        if spec.endswith((".json", ".csv")):
            raise FileNotFoundError(f"transfer function file {spec!r} does not exist")
        return preset_table(spec)
    if spec.endswith(".json"):
        try:
            with open(spec) as f:
                doc = json.load(f)
            table = doc["table"]
            own = doc.get("range")
        except (json.JSONDecodeError, KeyError, TypeError, AttributeError) as exc:
            raise ValueError(f"{spec}: expected JSON with a 'table' of RGBA rows ({exc})") from None
        if own is not None:
            own = _value_range(own)
        return table, own
    try:
        table = np.loadtxt(spec, delimiter=",", ndmin=2, skiprows=_header_lines(spec))
    except ValueError as exc:
        raise ValueError(f"{spec}: expected CSV rows r,g,b,a ({exc})") from None
    return table, None


def _header_lines(path: str) -> int:
    with open(path) as f:
        first = f.readline()
    try:
        [float(v) for v in first.split(",")]
        return 0
    except ValueError:
        return 1
