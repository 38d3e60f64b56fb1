"""Looking Glass calibration (visual.json) for the page: read and checked by
lfdvr.lenticular.Calibration, handed to the page as flat values under the file's own names
(pitch, slope, center, DPI, screenW, screenH, flipImageX, flipImageY, flipSubp, invView,
viewCone, verticalAngle, serial, subpixelCells, CellPatternMode)."""

from __future__ import annotations

from ..lenticular import Calibration


def parse_calibration(doc) -> dict:
    """Flat values from a visual.json document (a dict or its JSON text); raises ValueError."""
    return Calibration.from_json(doc).flat()


def load_calibration(path) -> dict:
    return Calibration.load(path).flat()
