"""The plan checker rejects hand-built invalid plans and accepts valid ones."""

import numpy as np
import pytest

import lfdvr
from lfdvr.plan import Plan, check_plan, make_plan

# Three bricks of 4 cells along x, one pixel looking down +x through all of them.
VOL = lfdvr.Volume(np.full((3, 3, 13), 0.5, np.float32), origin=(0, -1, -1))
CAM = lfdvr.LightFieldCamera((-5.0, 0.0, 0.0), (10.0, 0.0, 0.0), views=(1, 1), view_size=(1, 1))
FULL = [0, 0, 1, 1]


def plan(order, entries, buffers):
    return Plan(
        brick_size=4,
        brick_grid=(3, 1, 1),
        render_order=np.array(order, np.int32),
        entries=np.array(entries, np.int32).reshape(-1, 7),
        buffers=np.array(buffers, np.int32).reshape(-1, 5),
        brick_empty=np.zeros(3, np.uint8),
        sub_buffer_bytes=0,
    )


def test_accepts_one_buffer_in_ray_order():
    p = plan([0, 1, 2], [[0, b, 0, *FULL] for b in (0, 1, 2)], [[0, *FULL]])
    assert check_plan(VOL, CAM, p) == (0, [])


def test_accepts_one_buffer_per_brick_in_order():
    p = plan([2, 0, 1], [[0, b, b, *FULL] for b in (0, 1, 2)], [[0, *FULL]] * 3)
    assert check_plan(VOL, CAM, p) == (0, [])


def test_rejects_buffer_split_by_another_along_a_ray():
    p = plan([0, 1, 2], [[0, 0, 0, *FULL], [0, 1, 1, *FULL], [0, 2, 0, *FULL]], [[0, *FULL]] * 2)
    bad, report = check_plan(VOL, CAM, p)
    assert bad == 1
    assert "composited first" in report[0]


def test_rejects_shared_buffer_rendered_back_to_front():
    p = plan([2, 1, 0], [[0, b, 0, *FULL] for b in (0, 1, 2)], [[0, *FULL]])
    bad, report = check_plan(VOL, CAM, p)
    assert bad == 1
    assert "opposite order" in report[0]


def test_rejects_missing_brick():
    p = plan([0, 1, 2], [[0, 0, 0, *FULL], [0, 2, 0, *FULL]], [[0, *FULL]])
    bad, report = check_plan(VOL, CAM, p)
    assert bad == 1 and "not in the view's list" in report[0]


def test_rejects_rectangle_that_misses_the_pixel():
    p = plan([0, 1, 2], [[0, 0, 0, *FULL], [0, 1, 0, 0, 0, 0, 0], [0, 2, 0, *FULL]], [[0, *FULL]])
    bad, report = check_plan(VOL, CAM, p)
    assert bad == 1 and "outside its projection rectangle" in report[0]


def test_rejects_entry_outside_its_buffer():
    p = plan([0, 1, 2], [[0, b, 0, *FULL] for b in (0, 1, 2)], [[0, 0, 0, 0, 0]])
    bad, report = check_plan(VOL, CAM, p)
    assert bad >= 1 and "not inside its sub-buffer" in report[0]


def test_rejects_malformed_arrays():
    with pytest.raises(ValueError, match="out of range"):
        check_plan(VOL, CAM, plan([0, 1, 2], [[0, 5, 0, *FULL]], [[0, *FULL]]))


def test_made_plan_of_this_case_is_accepted_and_matches_render():
    tf = lfdvr.TransferFunction.ramp(opacity=0.2)
    p = make_plan(VOL, CAM, tf, 4)
    assert p.brick_grid == (3, 1, 1)
    assert list(p.render_order) == [0, 1, 2]  # nearest the rig centre first
    assert p.entries["brick"].tolist() == [0, 1, 2]  # front to back
    assert check_plan(VOL, CAM, p) == (0, [])
    lf = lfdvr.render(VOL, CAM, tf, method="bricked", brick_size=4)
    assert lf.stats["sub_buffers"] == len(p.buffers)
    assert lf.stats["sub_buffer_bytes"] == p.sub_buffer_bytes


@pytest.mark.parametrize("seed", range(6))
def test_adversarial_wide_rigs_pass(seed):
    # Wide baselines on a finely bricked volume make per-view orders differ
    # most from the global one: many sub-buffers, all of them valid.
    rng = np.random.default_rng(seed)
    vol = lfdvr.Volume(rng.random((17, 19, 23), dtype=np.float32), spacing=(1.0, 0.8, 1.3))
    tf = lfdvr.TransferFunction.ramp(opacity=0.2, threshold=0.2)
    cam = lfdvr.LightFieldCamera.orbit(
        vol,
        step=seed * 7,
        steps=50,
        distance=25.0,
        views=(9, 5),
        view_size=(12, 9),
        baseline=(6.0, 6.0),
    )
    p = make_plan(vol, cam, tf, 3)
    assert len(p.buffers) > 45  # the rig really forces splits
    assert check_plan(vol, cam, p) == (0, [])
