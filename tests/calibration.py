"""Looking Glass calibrations as a display's own visual.json holds them (each value
wrapped as {"value": v}), for the tests of the commands that read one."""

from __future__ import annotations

import json

#: A Looking Glass Portrait-like calibration.
PORTRAIT = dict(
    pitch=52.58,
    slope=-7.2,
    center=0.56,
    DPI=324.0,
    screenW=1536.0,
    screenH=2048.0,
    flipImageX=0.0,
    flipImageY=0.0,
    invView=1.0,
    viewCone=40.0,
    verticalAngle=0.0,
)


def wrap(values: dict) -> dict:
    """`values` as visual.json writes them: numbers wrapped, the serial and cells as they are."""
    return {k: v if k in ("serial", "subpixelCells") else {"value": v} for k, v in values.items()}


def write_calibration(path, serial: str | None = None, values: dict = PORTRAIT) -> str:
    """Writes the calibration `values` (with `serial`, if given) to `path`; returns the path."""
    doc = wrap(values)
    if serial is not None:
        doc["serial"] = serial
    path.write_text(json.dumps(doc))
    return str(path)
