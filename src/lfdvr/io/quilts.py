"""Looking Glass quilt geometry, in one place: how many columns and rows a quilt of N views
has, where each view's tile sits, and the `_qsCxRaA` file-name convention that carries the
layout and the view aspect.

A quilt holds the views of a horizontal rig left to right: tile 0 (the leftmost view) is
the bottom-left tile, tiles fill a row left to right, then the row above.
"""

from __future__ import annotations

import os
import re

import numpy as np

from .devices import layout_for_views

#: `_qsCxR` and, where it follows, `aA` (the view aspect W/H) in a quilt's file name.
QUILT_NAME = re.compile(r"_qs(\d+)x(\d+)(?:a(\d+(?:\.\d+)?))?", re.I)


def quilt_layout(nviews, columns=None, rows=None, aspect=None) -> tuple[int, int]:
    """(columns, rows) of a quilt for ``nviews`` views.

    Explicit values win (one may be derived from the other). Otherwise a Looking Glass
    display's own layout for that many views (48 -> 8x6, 66 -> 11x6, 45 -> 5x9, 49 -> 7x7,
    72 -> 8x9; `devices.layout_for_views`), else the exact factorisation whose quilt is
    closest to square for view aspect ``aspect`` (W/H, default 1).
    """
    n = int(nviews)
    if n < 1:
        raise ValueError("a quilt needs at least one view")
    if columns is not None or rows is not None:
        if columns is None:
            columns = -(-n // int(rows))
        if rows is None:
            rows = -(-n // int(columns))
        columns, rows = int(columns), int(rows)
        if columns < 1 or rows < 1 or columns * rows < n:
            raise ValueError(f"a {columns}x{rows} quilt cannot hold {n} views")
        return columns, rows
    known = layout_for_views(n)
    if known is not None:
        return known
    asp = 1.0 if aspect is None else float(aspect)
    best = None
    for c in range(1, n + 1):
        if n % c:
            continue
        r = n // c
        score = abs(np.log(c * asp / r))
        if best is None or score < best[0] - 1e-12:
            best = (score, c, r)
    return best[1], best[2]


def tile_origin(k, columns: int, rows: int, width: int, height: int, quilt_height=None):
    """(top, left) pixel of view k's tile (k may be an array) in a quilt of `columns` x
    `rows` tiles of `width` x `height`, image row 0 on top. The tiles are anchored at the
    quilt's bottom-left, so a quilt taller than its tiles (`quilt_height`, default
    rows x height) keeps the spare rows on top."""
    bottom = rows * height if quilt_height is None else quilt_height
    return bottom - (k // columns + 1) * height, (k % columns) * width


def quilt_filename(stem, columns, rows, aspect, ext=".png") -> str:
    """``{stem}_qs{columns}x{rows}a{aspect}{ext}``, aspect compact (0.75, 1, 1.7778)."""
    compact = f"{float(aspect):.4f}".rstrip("0").rstrip(".") or "0"
    return f"{os.fspath(stem)}_qs{int(columns)}x{int(rows)}a{compact}{ext}"


def parse_quilt_name(path) -> tuple[int, int, float | None] | None:
    """(columns, rows, aspect or None) from a quilt's `_qsCxR[aA]` file name, else None."""
    m = QUILT_NAME.search(os.path.basename(os.fspath(path)))
    if not m:
        return None
    return int(m.group(1)), int(m.group(2)), float(m.group(3)) if m.group(3) else None
