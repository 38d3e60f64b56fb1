"""The brick pipeline's plan for one time step, and its exact checker.

`make_plan` runs the pipeline's steps 2-5 (docs/architecture.md) (ESS, render order, per-view lists,
sub-buffer minimisation) on the CPU and returns them as arrays; `check_plan`
verifies any plan, made here or by hand, ray by ray. docs/subbuffers.md
proves that the plans `make_plan` makes always pass.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from . import _core
from ._camera import LightFieldCamera
from ._params import camera_params, march_params, tf_args, volume_args
from ._records import PLAN_BUFFER, PLAN_ENTRY, as_records, records
from ._transfer import TransferFunction
from ._volume import Volume


@dataclasses.dataclass
class Plan:
    """Arrays of a plan.

    brick_grid: bricks per axis (x, y, z); brick id = (k * nby + j) * nbx + i.
    render_order: non-empty brick ids in the global (brick-major) render order.
    entries: PLAN_ENTRY records (fields view, brick, buffer, x0, y0, x1, y1),
        grouped by view (view = row * nu + column), each view's front to back; the
        rectangle is the brick's projection (pixels [x0, x1) x [y0, y1)).
    buffers: PLAN_BUFFER records (view, x0, y0, x1, y1), grouped by view, each
        view's sub-buffers in compositing order.
    brick_empty: per brick id, 1 when the TF makes it empty.

    The records' dtypes are the core's structs (`_records.py`); a hand-made plan may
    give entries and buffers as integer rows of those fields in that order.
    """

    brick_size: int
    brick_grid: tuple[int, int, int]
    render_order: np.ndarray
    entries: np.ndarray
    buffers: np.ndarray
    brick_empty: np.ndarray
    sub_buffer_bytes: int


def make_plan(
    volume: Volume, camera: LightFieldCamera, tf: TransferFunction, brick_size: int
) -> Plan:
    d = _core.plan(volume_args(volume), tf_args(tf), camera_params(camera, volume), int(brick_size))
    d["entries"] = records(d["entries"], PLAN_ENTRY)
    d["buffers"] = records(d["buffers"], PLAN_BUFFER)
    return Plan(brick_size=int(brick_size), **d)


def check_plan(
    volume: Volume, camera: LightFieldCamera, plan: Plan, step=None, max_report: int = 10
) -> tuple[int, list[str]]:
    """(number of pixels whose rays the plan composites out of order, first messages)."""
    march = march_params(volume, step)
    as_i32 = lambda a: np.ascontiguousarray(a, dtype=np.int32)  # noqa: E731
    v = volume_args(volume)
    spacing, origin = v.spacing, v.origin
    return _core.check_plan(
        list(volume.dims),
        spacing,
        origin,
        camera_params(camera, volume),
        march,
        plan.brick_size,
        as_i32(plan.render_order),
        as_records(plan.entries, PLAN_ENTRY).view(np.uint8),
        as_records(plan.buffers, PLAN_BUFFER).view(np.uint8),
        np.ascontiguousarray(plan.brick_empty, dtype=np.uint8),
        max_report,
    )
