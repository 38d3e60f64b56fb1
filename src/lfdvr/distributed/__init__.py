"""Rendering beyond one machine on MPI (docs/distributed.md).

Ranks own boxes of whole bricks, render them to every view with the global
sample positions, and composite the partial images per view in the boxes'
visibility order, exchanging screen tiles. The MPI parts need mpi4py
(`pip install "lfdvr[mpi]"`); the geometry and the in-process compositor do not.
"""

from .boxes import BrickBox, KdTree, brick_grid, kd_from_boxes, kd_split
from .composite import composite_views, over, render_sort_last
from .guard import DistributedError
from .insitu import InSitu
from .local import GlobalGrid, Partial, Settings, make_settings, render_local
from .mpi_render import render
from .stream import render_stream

__all__ = [
    "BrickBox",
    "KdTree",
    "brick_grid",
    "kd_from_boxes",
    "kd_split",
    "composite_views",
    "over",
    "render_sort_last",
    "render",
    "render_stream",
    "InSitu",
    "DistributedError",
    "GlobalGrid",
    "Partial",
    "Settings",
    "make_settings",
    "render_local",
]
