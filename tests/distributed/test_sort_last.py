"""Sort-last in one process: the ranks' partial images, composited in each view's visibility
order, equal the single-process light field."""

import numpy as np
import pytest
import scene

import lfdvr
from lfdvr.distributed import (
    BrickBox,
    GlobalGrid,
    composite_views,
    kd_from_boxes,
    kd_split,
    make_settings,
    render_local,
    render_sort_last,
)
from lfdvr.distributed.local import block_of, view_eyes

TOL = 1e-5


@pytest.fixture(scope="module")
def vol():
    return scene.volume()


@pytest.mark.parametrize("shading", [None, True], ids=["unshaded", "shaded"])
@pytest.mark.parametrize("rig", [0, 1])
def test_uneven_boxes_equal_the_single_process(vol, rig, shading):
    cam = scene.rigs()[rig]
    ref = lfdvr.render(vol, cam, scene.tf(), brick_size=scene.BRICK, shading=shading).images
    img, tree, partials = render_sort_last(
        vol, cam, scene.tf(), boxes=scene.uneven_boxes(), brick_size=scene.BRICK, shading=shading
    )
    assert partials[0].stats["nonempty_bricks"] == 0  # a rank with nothing to draw
    assert not partials[0].images.any()
    np.testing.assert_allclose(img, ref, atol=TOL, rtol=0)
    settings = make_settings(GlobalGrid.of(vol), cam, scene.tf(), brick_size=scene.BRICK)
    orders = tree.orders(view_eyes(settings))
    if rig == 0:
        assert len({tuple(o) for o in orders}) > 1  # the views see the boxes in different orders
    # The order matters: back to front is far off.
    wrong = composite_views([p.images for p in partials], [o[::-1] for o in orders])
    assert np.abs(wrong - ref).max() > 0.05


@pytest.mark.parametrize("parts", [2, 3, 7])
def test_balanced_split_equals_the_single_process(vol, parts):
    cam = scene.rigs()[0]
    ref = lfdvr.render(vol, cam, scene.tf(), brick_size=scene.BRICK, shading=True).images
    img, tree, partials = render_sort_last(
        vol, cam, scene.tf(), parts=parts, brick_size=scene.BRICK, shading=True
    )
    assert len(tree.boxes) == parts
    np.testing.assert_allclose(img, ref, atol=TOL, rtol=0)
    work = [p.stats["nonempty_bricks"] for p in partials]
    assert (
        sum(work)
        == lfdvr.render(vol, cam, scene.tf(), brick_size=scene.BRICK).stats["nonempty_bricks"]
    )


def test_more_ranks_than_bricks_leaves_some_without_a_box():
    flags = np.ones((1, 1, 2), bool)
    tree = kd_split(flags, 4, 8)
    assert sum(b.count for b in tree.boxes) == 2
    assert sum(b.empty for b in tree.boxes) == 2
    assert sorted(tree.order(np.zeros(3, np.float32))) == [
        r for r, b in enumerate(tree.boxes) if not b.empty
    ]


def test_kd_order_puts_the_eyes_side_first():
    boxes = [BrickBox((0, 0, 0), (2, 1, 1)), BrickBox((2, 0, 0), (3, 1, 1))]
    tree = kd_from_boxes(boxes, (3, 1, 1), 10)
    assert tree.order(np.array([5.0, 0, 0], np.float32)) == [0, 1]
    assert tree.order(np.array([25.0, 0, 0], np.float32)) == [1, 0]
    assert tree.order(np.array([20.0, 0, 0], np.float32)) == [
        1,
        0,
    ]  # on the plane: the high side owns it


def test_boxes_that_do_not_tile_are_refused():
    with pytest.raises(ValueError, match="tile"):
        kd_from_boxes([BrickBox((0, 0, 0), (1, 1, 1))], (2, 1, 1), 8)
    pinwheel = [
        BrickBox((0, 0, 0), (2, 1, 1)),
        BrickBox((2, 0, 0), (3, 2, 1)),
        BrickBox((1, 2, 0), (3, 3, 1)),
        BrickBox((0, 1, 0), (1, 3, 1)),
        BrickBox((1, 1, 0), (2, 2, 1)),
    ]
    with pytest.raises(ValueError, match="pinwheel"):
        kd_from_boxes(pinwheel, (3, 3, 1), 8)


def test_a_block_without_ghost_layers_cannot_be_shaded(vol):
    cam = scene.rigs()[0]
    settings = make_settings(
        GlobalGrid.of(vol), cam, scene.tf(), brick_size=scene.BRICK, shading=True
    )
    box = BrickBox((1, 1, 1), (3, 3, 3))
    block = vol.data[8:25, 8:25, 8:25]  # the box's voxels, no ghost layer
    with pytest.raises(ValueError, match="ghost"):
        render_local(settings, block, (8, 8, 8), box)
    with pytest.raises(ValueError, match="voxel layer past"):
        render_local(settings, vol.data[8:24, 8:24, 8:24], (8, 8, 8), box)
    full, lo = block_of(vol.data, box, settings)
    assert full.shape == (19, 19, 19) and lo == (7, 7, 7)


def test_the_split_balances_work_not_bricks():
    # One heavy brick and three light ones: by count the cut would fall in the middle;
    # by work the heavy brick gets a rank of its own.
    from lfdvr.distributed import kd_split

    work = np.array([[[9.0, 1.0, 1.0, 1.0]]])
    tree = kd_split(work, 2, 8)
    assert [b.hi[0] - b.lo[0] for b in tree.boxes] == [1, 3]
    assert [b.hi[0] - b.lo[0] for b in kd_split(work > 0, 2, 8).boxes] == [2, 2]


def test_brick_work_counts_the_voxels_the_tf_does_not_hide():
    from lfdvr.distributed.local import GlobalGrid, brick_work, make_settings, nonempty_bricks

    vol = lfdvr.Volume(np.zeros((17, 17, 17), np.float32))
    data = np.array(vol.data)
    data[:4, :4, :4] = 1.0  # 64 visible voxels, all in brick (0, 0, 0)
    vol = lfdvr.Volume(data)
    tf = lfdvr.TransferFunction(np.array([[0, 0, 0, 0.0], [1, 1, 1, 0.5]]), (0.5, 1.0))
    cam = lfdvr.LightFieldCamera.orbit(vol, views=(2, 1), view_size=(8, 8))
    settings = make_settings(GlobalGrid.of(vol), cam, tf, brick_size=8)
    work = brick_work(vol.data, settings)
    assert work.shape == nonempty_bricks(vol.data, settings).shape == (2, 2, 2)
    assert work[0, 0, 0] == 64 + 1 and work.sum() == 65
