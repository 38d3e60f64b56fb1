"""Looking Glass displays: the quilt each one expects (layout, quilt and tile size, aspect),
its view cone and the serial prefix its calibration carries.

A quilt holds `columns * rows` horizontal-only views (tile 0 bottom-left is the leftmost
view). The layouts and quilt sizes are the ones Looking Glass's own software picks by the
calibration's serial prefix. The aspect is the display's width / height (screenW / screenH),
the one Looking Glass software reads from the file name (`_qs{columns}x{rows}a{aspect}`);
the tiles are the quilt divided by the layout (rounded down), as Looking Glass's own tools
make them, so a few pixels at the right and top of a quilt may go unused.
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
    serial_prefix: str  # what the calibration's `serial` starts with
    generation: int  # 1: the first displays, 2: Portrait and Gen2, 3: Go and Spatial Displays
    view_cone: float = 40.0  # degrees
    aliases: tuple[str, ...] = ()

    @property
    def views(self) -> int:
        return self.columns * self.rows

    @property
    def tile_size(self) -> tuple[int, int]:
        return self.quilt_size[0] // self.columns, self.quilt_size[1] // self.rows


_TABLE = (
    Display("8.9", 'Looking Glass 8.9" (first generation)', 5, 9, (4096, 4096), 1.6, "LKG-2K", 1),
    Display(
        "15.6",
        'Looking Glass 15.6" (first generation)',
        5,
        9,
        (4096, 4096),
        16 / 9,
        "LKG-4K",
        1,
        aliases=("16-gen1",),
    ),
    Display(
        "32-gen1", 'Looking Glass 32" (first generation)', 5, 9, (8192, 8192), 16 / 9, "LKG-8K", 1
    ),
    Display("portrait", "Looking Glass Portrait", 8, 6, (3360, 3360), 0.75, "LKG-P", 2),
    Display("kiosk", "Looking Glass Kiosk", 8, 6, (3360, 3360), 0.75, "LKG-F", 2),
    Display("16", 'Looking Glass 16" (Gen2)', 5, 9, (4096, 4096), 16 / 9, "LKG-A", 2),
    Display("32", 'Looking Glass 32" (Gen2)', 5, 9, (8192, 8192), 16 / 9, "LKG-B", 2),
    Display("65", 'Looking Glass 65"', 8, 9, (8192, 8192), 16 / 9, "LKG-D", 2),
    Display("go", "Looking Glass Go", 11, 6, (4092, 4092), 0.5625, "LKG-E", 3),
    Display(
        "16-spatial",
        'Looking Glass 16" Spatial Display (portrait)',
        11,
        6,
        (5995, 6000),
        0.5625,
        "LKG-H",
        3,
        aliases=("16-spatial-portrait",),
    ),
    Display(
        "16-spatial-landscape",
        'Looking Glass 16" Spatial Display (landscape)',
        7,
        7,
        (5999, 5999),
        16 / 9,
        "LKG-J",
        3,
    ),
    Display(
        "32-spatial",
        'Looking Glass 32" Spatial Display (portrait)',
        11,
        6,
        (8184, 8184),
        0.5625,
        "LKG-K",
        3,
        aliases=("32-spatial-portrait",),
    ),
    Display(
        "32-spatial-landscape",
        'Looking Glass 32" Spatial Display (landscape)',
        7,
        7,
        (8190, 8190),
        16 / 9,
        "LKG-L",
        3,
    ),
)

NAMES = tuple(d.name for d in _TABLE)  # the displays, each once, in the table's order
# Every accepted name, the aliases included (for argparse choices and lookups).
DISPLAYS = {name: d for d in _TABLE for name in (d.name, *d.aliases)}


# The older 8x5 quilt of 40 views, which Looking Glass's tools still read.
_LEGACY_LAYOUTS = {40: (8, 5)}


def layout_for_views(views: int) -> tuple[int, int] | None:
    """The (columns, rows) Looking Glass displays use for a quilt of `views` views (5x9 for
    45, 8x6 for 48, 11x6 for 66, ...), or None where no display uses that many."""
    for d in _TABLE:
        if d.views == views:
            return d.columns, d.rows
    return _LEGACY_LAYOUTS.get(views)


def display(name: str) -> Display:
    """The display called `name` (see NAMES; an alias works too), or a ValueError listing them."""
    key = str(name).lower()
    if key not in DISPLAYS:
        raise ValueError(
            f"unknown Looking Glass display {name!r}; choose one of {', '.join(NAMES)}"
        )
    return DISPLAYS[key]


def display_for_serial(serial) -> Display | None:
    """The display whose calibration serial starts as `serial` does (`LKG-P...` is a
    Portrait), or None for a serial of no known display."""
    s = str(serial or "").strip().upper()
    for d in sorted(_TABLE, key=lambda d: -len(d.serial_prefix)):
        if s.startswith(d.serial_prefix):
            return d
    return None
