"""Looking Glass calibration (visual.json): each value wrapped as {"value": x}."""

from __future__ import annotations

import json
import math

FIELDS = ("pitch", "slope", "center", "DPI", "screenW", "screenH")
FLAGS = ("flipImageX", "flipImageY", "invView")


def parse_calibration(doc) -> dict:
    """Flat numbers from a visual.json document (a dict or its JSON text); raises ValueError."""
    if isinstance(doc, (str, bytes)):
        try:
            doc = json.loads(doc)
        except json.JSONDecodeError as exc:
            raise ValueError(f"calibration is not valid JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise ValueError("calibration must be a JSON object (visual.json)")

    def number(name, default=None):
        v = doc.get(name, default)
        v = v.get("value") if isinstance(v, dict) else v
        if v is None:
            raise ValueError(f"calibration lacks {name!r}")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"calibration {name!r} must be a finite number, got {v!r}")
        return float(v)

    cal = {name: number(name) for name in FIELDS}
    cal.update({name: number(name, 0.0) for name in FLAGS})
    cal["viewCone"] = number("viewCone", 40.0)
    for name in ("DPI", "screenW", "screenH", "pitch"):
        if cal[name] <= 0:
            raise ValueError(f"calibration {name!r} must be positive, got {cal[name]}")
    if cal["slope"] == 0:
        raise ValueError("calibration 'slope' must not be zero")
    return cal


def load_calibration(path) -> dict:
    with open(path, encoding="utf-8") as f:
        try:
            return parse_calibration(f.read())
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None
