"""Looking Glass displays: the quilt each one expects (layout, quilt and tile size, aspect)
and its view cone.

A quilt holds `columns * rows` horizontal-only views (tile 0 bottom-left is the leftmost
view). The aspect is the display's width / height, the one Looking Glass software reads
from the file name (`_qs{columns}x{rows}a{aspect}`); the tiles are the quilt divided by
the layout (rounded down), as Looking Glass's own tools make them.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class Display:
    name: str
    title: str
    columns: int
    rows: int
    quilt_size: tuple[int, int]  # quilt width, height in pixels
    aspect: float  # the display's width / height
    view_cone: float = 40.0  # degrees

    @property
    def views(self) -> int:
        return self.columns * self.rows

    @property
    def tile_size(self) -> tuple[int, int]:
        return self.quilt_size[0] // self.columns, self.quilt_size[1] // self.rows


DISPLAYS = {
    d.name: d
    for d in (
        Display("portrait", "Looking Glass Portrait", 8, 6, (3360, 3360), 0.75),
        Display("go", "Looking Glass Go", 11, 6, (4092, 4092), 0.5625),
        Display("16", 'Looking Glass 16" (Gen2, landscape)', 5, 9, (4096, 4096), 16 / 9),
        Display("32", 'Looking Glass 32" (Gen2)', 5, 9, (8192, 8192), 16 / 9),
        Display("16-spatial", 'Looking Glass 16" Spatial (portrait)', 11, 6, (5995, 6000), 0.5625),
        Display("16-gen1", 'Looking Glass 16" (first generation)', 7, 7, (4096, 4096), 16 / 9),
        Display("32-gen1", 'Looking Glass 32" (first generation)', 7, 7, (8192, 8192), 16 / 9),
        Display("65", 'Looking Glass 65"', 8, 9, (8192, 8192), 16 / 9),
    )
}


def display(name: str) -> Display:
    """The display called `name` (see DISPLAYS), or a ValueError listing them."""
    key = str(name).lower()
    if key not in DISPLAYS:
        raise ValueError(
            f"unknown Looking Glass display {name!r}; choose one of {', '.join(DISPLAYS)}"
        )
    return DISPLAYS[key]
