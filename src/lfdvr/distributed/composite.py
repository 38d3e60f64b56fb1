"""Front-to-back compositing of premultiplied partial images, and the whole sort-last
render in one process (every box rendered in turn): the reference the MPI path equals."""

from __future__ import annotations

import numpy as np

from .._camera import LightFieldCamera
from .._transfer import TransferFunction
from .._volume import Volume
from .boxes import BrickBox, KdTree, brick_grid, kd_from_boxes, kd_split
from .local import (
    GlobalGrid,
    block_of,
    brick_work,
    make_settings,
    nonempty_bricks,
    render_local,
    view_eyes,
)


def over(front: np.ndarray, back: np.ndarray) -> np.ndarray:
    """`front` over `back` (premultiplied RGBA, ... x 4), in place in `front`."""
    front += (1.0 - front[..., 3:4]) * back
    return front


def composite_views(partials: list[np.ndarray], orders: list[list[int]]) -> np.ndarray:
    """Per view v, the partial images `partials[r]` (nv, nu, H, W, 4) composited front to back
    in the rank order `orders[v]`."""
    out = np.zeros_like(partials[0])
    nv, nu = out.shape[:2]
    for v, order in enumerate(orders):
        j, i = divmod(v, nu)
        for r in order:
            over(out[j, i], partials[r][j, i])
    return out


def render_sort_last(
    volume: Volume,
    camera: LightFieldCamera,
    tf: TransferFunction,
    *,
    parts: int = 2,
    boxes: list[BrickBox] | None = None,
    **kw,
):
    """The data-parallel render with its ranks simulated in this process: the volume is split
    into `parts` balanced boxes of whole bricks (or the given `boxes`, which must tile the
    brick grid), each box rendered from its own block (ghost layers included where shading
    needs them), and the partial images composited per view in the boxes' visibility order.

    Returns (images, tree, partials). The images equal `lfdvr.render`'s to float rounding.
    """
    settings = make_settings(GlobalGrid.of(volume), camera, tf, **kw)
    if boxes is None:
        work = brick_work(volume.data, settings) * nonempty_bricks(volume.data, settings)
        tree = kd_split(work, parts, settings.brick_size)
    else:
        tree = kd_from_boxes(
            boxes, brick_grid(settings.grid.dims, settings.brick_size), settings.brick_size
        )
    partials = []
    for box in tree.boxes:
        block, lo = block_of(volume.data, box, settings)
        partials.append(render_local(settings, block, lo, box))
    orders = tree.orders(view_eyes(settings))
    return composite_views([p.images for p in partials], orders), tree, partials


__all__ = ["over", "composite_views", "render_sort_last", "KdTree"]
