"""Rank boxes of whole bricks, the k-d tree over them, and each view's visibility order.

A box is a half-open range of brick coordinates `[lo, hi)` per axis (x, y, z),
so it owns exactly the samples its bricks own (docs/conventions.md). A k-d
tree of the boxes gives every view a front-to-back order of the ranks: at
each split plane, the side holding the view's eye comes first. That order is
exact for every ray of the view, because a ray's index-space position moves
monotonically away from the eye along every axis, so it crosses each plane
at most once, from the eye's side to the other.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .._params import brick_grid  # noqa: F401  (re-exported: lfdvr.distributed.brick_grid)


@dataclasses.dataclass(frozen=True)
class BrickBox:
    """Bricks [lo, hi) per axis (x, y, z) of the global brick grid."""

    lo: tuple[int, int, int]
    hi: tuple[int, int, int]

    @property
    def empty(self) -> bool:
        return any(h <= l for l, h in zip(self.lo, self.hi))

    @property
    def count(self) -> int:
        return 0 if self.empty else math.prod(h - l for l, h in zip(self.lo, self.hi))

    def cells(self, brick_size: int, dims) -> tuple[tuple[int, int], ...]:
        """Per axis the half-open cell range [c0, c1) the box owns (the last brick to n - 1)."""
        nb = brick_grid(dims, brick_size)
        return tuple(
            (lo * brick_size, (dims[a] - 1) if hi == nb[a] else hi * brick_size)
            for a, (lo, hi) in enumerate(zip(self.lo, self.hi))
        )

    def voxels(self, brick_size: int, dims, ghost: int = 0) -> tuple[tuple[int, int], ...]:
        """Per axis the half-open voxel range a rank needs for this box: its cells, the
        voxel layer past its upper faces, and `ghost` more layers either way (1 when shading
        reads gradients), clamped to the volume."""
        return tuple(
            (max(c0 - ghost, 0), min(c1 + 1 + ghost, dims[a]))
            for a, (c0, c1) in enumerate(self.cells(brick_size, dims))
        )


@dataclasses.dataclass(frozen=True)
class KdNode:
    """A split at brick plane `plane` along `axis` (low side first from an eye below it),
    or a leaf holding one rank (axis -1)."""

    axis: int
    plane: int = 0
    low: KdNode | None = None
    high: KdNode | None = None
    rank: int = -1


class KdTree:
    """The k-d tree of the ranks' boxes; `order(eye)` is a view's front-to-back rank order.

    Ranks whose box is empty render nothing and are left out of every order.
    """

    def __init__(self, root: KdNode | None, boxes: list[BrickBox], brick_size: int):
        self.root, self.boxes, self.brick_size = root, list(boxes), int(brick_size)

    def order(self, eye) -> list[int]:
        """The ranks front to back for a view whose camera sits at index-space point `eye`
        (float32, as the kernels compute it: `_core.view_eyes`)."""
        out: list[int] = []
        eye = np.asarray(eye, np.float32)
        stack = [self.root] if self.root is not None else []
        while stack:
            node = stack.pop()
            if node.axis < 0:
                out.append(node.rank)
                continue
            # Samples with q < plane * B belong to the low side (half-open ownership).
            near_low = eye[node.axis] < np.float32(node.plane * self.brick_size)
            first, second = (node.low, node.high) if near_low else (node.high, node.low)
            stack.append(second)
            stack.append(first)
        return out

    def orders(self, eyes) -> list[list[int]]:
        """`order` for every view's eye (views x 3)."""
        return [self.order(e) for e in np.asarray(eyes)]


def kd_from_boxes(boxes: list[BrickBox], nb, brick_size: int) -> KdTree:
    """The k-d tree of boxes that tile the brick grid `nb` (empty boxes aside) by guillotine cuts:
    a simulation's regular or irregular block decomposition. Boxes that overlap, leave bricks
    out, or cannot be cut apart by planes (a pinwheel) are a ValueError."""
    ranks = [r for r, b in enumerate(boxes) if not b.empty]
    for r, b in enumerate(boxes):
        if not b.empty and any(l < 0 or h > n for l, h, n in zip(b.lo, b.hi, nb)):
            raise ValueError(f"rank {r}'s box {b} lies outside the brick grid {tuple(nb)}")
    if sum(boxes[r].count for r in ranks) != math.prod(nb):
        raise ValueError(
            f"the ranks' boxes hold {sum(boxes[r].count for r in ranks)} bricks, the grid "
            f"{math.prod(nb)}: the boxes must tile the brick grid {tuple(nb)} exactly"
        )

    def build(members: list[int]) -> KdNode:
        if len(members) == 1:
            return KdNode(-1, rank=members[0])
        for axis in range(3):
            for plane in sorted({boxes[r].lo[axis] for r in members}):
                low = [r for r in members if boxes[r].hi[axis] <= plane]
                high = [r for r in members if boxes[r].lo[axis] >= plane]
                if low and high and len(low) + len(high) == len(members):
                    return KdNode(axis, plane, build(low), build(high))
        raise ValueError(
            "the ranks' boxes overlap, or no plane separates them (a pinwheel layout): "
            f"{[boxes[r] for r in members]}"
        )

    return KdTree(build(ranks) if ranks else None, boxes, brick_size)


def kd_split(nonempty: np.ndarray, parts: int, brick_size: int) -> KdTree:
    """A balanced k-d split of the brick grid into `parts` boxes of whole bricks.

    `nonempty` is (nbz, nby, nbx): the work of each brick, as a weight (e.g. local.brick_work)
    or as bool (1 for the bricks with work). Each split cuts the longest axis (in bricks)
    of a box at the plane that best divides its work in proportion to the ranks on either
    side; a box of one brick left to several ranks gives the extra ranks empty boxes (they
    render nothing).
    """
    nonempty = np.asarray(nonempty, np.float64)
    if nonempty.ndim != 3:
        raise ValueError("nonempty must be (nbz, nby, nbx)")
    if parts < 1:
        raise ValueError(f"parts must be at least 1, got {parts}")
    nb = (nonempty.shape[2], nonempty.shape[1], nonempty.shape[0])
    boxes: list[BrickBox | None] = [None] * parts

    def build(lo, hi, first: int, n: int) -> KdNode:
        if n == 1:
            boxes[first] = BrickBox(tuple(lo), tuple(hi))
            return KdNode(-1, rank=first)
        extents = [h - l for l, h in zip(lo, hi)]
        axis = int(np.argmax(extents))
        if extents[axis] <= 1:  # one brick for several ranks: the others get nothing
            boxes[first] = BrickBox(tuple(lo), tuple(hi))
            for r in range(first + 1, first + n):
                boxes[r] = BrickBox(tuple(lo), tuple(lo))
            return KdNode(-1, rank=first)
        n_low = n // 2
        # Non-empty bricks per slab along the axis, and the plane nearest the share.
        sl = nonempty[lo[2] : hi[2], lo[1] : hi[1], lo[0] : hi[0]]
        per = sl.sum(axis=tuple(a for a in range(3) if a != 2 - axis))
        total = per.sum()
        cum = np.cumsum(per)[:-1]  # work below plane lo + 1 ... hi - 1
        target = total * n_low / n
        if total == 0:
            k = extents[axis] * n_low // n
            k = min(max(k, 1), extents[axis] - 1)
        else:
            k = int(np.argmin(np.abs(cum - target))) + 1
        plane = lo[axis] + k
        lo_hi, hi_lo = list(hi), list(lo)
        lo_hi[axis] = plane
        hi_lo[axis] = plane
        return KdNode(
            axis, plane, build(lo, lo_hi, first, n_low), build(hi_lo, hi, first + n_low, n - n_low)
        )

    root = build([0, 0, 0], list(nb), 0, parts)
    return KdTree(root, boxes, brick_size)
