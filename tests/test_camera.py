"""LightFieldCamera: default framing, the orbit's options, immutability, and geometries that
float32 rays cannot render."""

import math

import numpy as np
import pytest

import lfdvr

OPAQUE = lfdvr.TransferFunction(np.ones((2, 4)), (0.0, 2.0))  # every sample fully opaque


def cube(shape=(16, 16, 16), spacing=(1.0, 1.0, 1.0)):
    return lfdvr.Volume(np.ones(shape, np.float32), spacing=spacing)


def coverage(volume, cam):
    a = lfdvr.render(volume, cam, OPAQUE, method="naive").images[..., 3]
    border = np.concatenate([a[..., 0, :], a[..., -1, :], a[..., :, 0], a[..., :, -1]], axis=-1)
    return border.max(), a.max(axis=(-1, -2)).min()


class Oriented(lfdvr.Volume):
    """A stand-in for a volume read with an orientation (world space RAS)."""

    oriented = True


def fill(volume, cam, tf=OPAQUE, view=None):
    """The share of the binding side (the larger of width and height fractions) that the
    rendered content spans in the rig's middle view."""
    a = lfdvr.render(volume, cam, tf, method="naive").images[..., 3]
    nv, nu = a.shape[:2]
    img = a[nv // 2, nu // 2] if view is None else a[view]
    ys, xs = np.nonzero(img > 1e-3)
    H, W = img.shape
    return max((xs.max() - xs.min() + 1) / W, (ys.max() - ys.min() + 1) / H)


RIGS = [((1, 1), (48, 36)), ((9, 1), (36, 48)), ((3, 3), (40, 40))]


@pytest.mark.parametrize("views, size", RIGS)
@pytest.mark.parametrize(
    "volume", [cube(), cube((8, 20, 12), (1.0, 0.5, 2.0))], ids=["cube", "anisotropic"]
)
def test_default_framing_fills_nine_tenths_of_the_binding_side(views, size, volume):
    for step in range(0, 50, 7):
        cam = lfdvr.LightFieldCamera.orbit(volume, step=step, views=views, view_size=size)
        # The box spans 90 % of the binding side unless perspective puts it off centre, where
        # its nearest edge stops 2 % short of the window's; pixels round the span by 2 px.
        assert 0.75 <= fill(volume, cam) <= 0.9 + 2.5 / min(size), (step, cam)
        border, least_peak = coverage(volume, cam)
        assert least_peak == 1.0  # every view sees the volume


@pytest.mark.parametrize(
    "kw",
    [
        dict(distance=60.0),
        dict(fov_y=12.0),
        dict(elevation=70.0),
        dict(up=(1.0, 1.0, 0.0)),
        dict(view_cone=90.0),
        dict(baseline=(3.0, 0.0)),
        dict(focus=70.0),
        dict(distance=50.0, focus=40.0),
        dict(fill=0.6),
    ],
)
def test_framing_holds_for_each_option(kw):
    vol = cube()
    share = kw.get("fill", 0.9)
    for step in range(0, 50, 7):
        cam = lfdvr.LightFieldCamera.orbit(vol, step=step, views=(9, 1), view_size=(36, 48), **kw)
        assert share - 0.12 <= fill(vol, cam) <= share + 2.5 / 36, (kw, step)


def test_the_transfer_function_frames_what_it_shows():
    from lfdvr import scenes

    vol = scenes.supernova(64, t=0.5)
    tf = lfdvr.TransferFunction.preset("fire")
    box = lfdvr.LightFieldCamera.orbit(vol, views=(48, 1), view_size=(42, 56))
    shown = lfdvr.LightFieldCamera.orbit(vol, views=(48, 1), view_size=(42, 56), tf=tf)
    assert fill(vol, shown, tf, view=(0, 24)) >= 0.8  # the measure: the centre view
    assert fill(vol, shown, tf, view=(0, 24)) > fill(vol, box, tf, view=(0, 24)) + 0.2
    # Nothing visible: the domain is framed.
    clear = lfdvr.TransferFunction(np.zeros((2, 4)), (0.0, 1.0))
    assert lfdvr.LightFieldCamera.orbit(vol, tf=clear).center.tolist() == box.center.tolist() or (
        np.allclose(lfdvr.LightFieldCamera.orbit(vol, tf=clear).look_at, vol.center)
    )


def test_a_head_mri_fills_a_portrait_quilts_centre_view():
    nib = pytest.importorskip("nibabel")
    import os

    from lfdvr._transfer import percentile_range
    from lfdvr.io import read_volume
    from lfdvr.io.devices import display

    path = os.path.join(os.path.dirname(nib.__file__), "tests", "data", "anatomical.nii")
    vol = read_volume(path)
    assert vol.oriented
    tf = lfdvr.TransferFunction.preset("fire", percentile_range(vol.data))
    portrait = display("portrait")
    w, h = portrait.tile_size
    size = (w // 8, h // 8)  # the display's view aspect, small
    cam = lfdvr.LightFieldCamera.orbit(vol, views=(portrait.views, 1), view_size=size, tf=tf)
    assert fill(vol, cam, tf, view=(0, portrait.views // 2)) >= 0.8


def test_orbit_framing_keeps_one_distance_over_the_rotation():
    vol = cube((8, 20, 12), (1.0, 0.5, 2.0))
    per_step = [
        np.linalg.norm(lfdvr.LightFieldCamera.orbit(vol, step=k).center - vol.center)
        for k in range(0, 50, 5)
    ]
    whole = [
        np.linalg.norm(
            lfdvr.LightFieldCamera.orbit(vol, step=k, framing="orbit").center - vol.center
        )
        for k in range(0, 50, 5)
    ]
    assert np.ptp(per_step) > 0.05 * max(per_step)  # each step fitted to its own view
    assert np.allclose(whole, whole[0]) and whole[0] >= max(per_step) - 1e-9
    with pytest.raises(ValueError, match="framing"):
        lfdvr.LightFieldCamera.orbit(vol, framing="tight")


def test_zoom_magnifies_and_the_border_check_can_fail():
    vol = cube()
    cam = lfdvr.LightFieldCamera.orbit(vol, views=(6, 1), view_size=(12, 16), zoom=1.6)
    assert coverage(vol, cam)[0] > 0.0
    base = lfdvr.LightFieldCamera.orbit(vol, views=(6, 1), view_size=(12, 16))
    assert math.tan(math.radians(cam.fov_y) / 2) == pytest.approx(
        math.tan(math.radians(base.fov_y) / 2) / 1.6
    )


def test_view_cone_defaults_suit_the_rig():
    vol = cube()
    quilt = lfdvr.LightFieldCamera.orbit(vol, views=(48, 1), view_size=(24, 32))
    grid = lfdvr.LightFieldCamera.orbit(vol, views=(5, 5), view_size=(16, 16))
    assert quilt.view_cone == pytest.approx((40.0, 0.0))
    assert grid.view_cone == pytest.approx((20.0, 20.0))
    assert lfdvr.LightFieldCamera.orbit(vol, views=(8, 1), view_cone=35.0).view_cone[
        0
    ] == pytest.approx(35.0)
    with pytest.raises(ValueError, match="baseline or view_cone"):
        lfdvr.LightFieldCamera.orbit(vol, baseline=(1, 1), view_cone=30)


def test_focal_plane_passes_through_the_centre_by_default():
    vol = cube()
    cam = lfdvr.LightFieldCamera.orbit(vol, step=9, views=(8, 1))
    assert np.allclose(cam.center + cam.focus * cam.forward, vol.center)
    assert lfdvr.LightFieldCamera.orbit(vol, focus=30.0).focus == 30.0


def test_up_defaults_to_superior_for_oriented_data_and_the_orbit_turns_about_it():
    vol = Oriented(np.ones((8, 8, 8), np.float32))
    heights, cams = [], []
    for step in range(0, 50, 5):
        cam = lfdvr.LightFieldCamera.orbit(vol, step=step, views=(4, 1), framing="orbit")
        assert tuple(cam.up) == (0.0, 0.0, 1.0)
        heights.append(np.dot(cam.center - vol.center, cam.up))
        cams.append(cam)
    assert np.allclose(heights, heights[0]) and heights[0] > 0  # elevation 15: above
    front = cams[0]
    # Step 0 looks from the front (anterior, +y), the patient's right on the left of the image.
    assert front.center[1] > vol.center[1] and front.right[0] < 0
    assert tuple(lfdvr.LightFieldCamera.orbit(cube()).up) == (0.0, 1.0, 0.0)


def test_step_zero_with_up_y_is_where_it_always_was():
    vol = cube()
    cam = lfdvr.LightFieldCamera.orbit(vol, step=0, elevation=0.0)
    d = cam.center - vol.center
    assert np.allclose(d / np.linalg.norm(d), (0, 0, 1))


def test_orbit_takes_an_array_and_says_what_to_pass_otherwise():
    cam = lfdvr.LightFieldCamera.orbit(np.zeros((6, 7, 8), np.float32), views=(2, 2))
    assert np.allclose(cam.look_at, (3.5, 3.0, 2.5))
    with pytest.raises(TypeError, match=r"lfdvr\.Volume"):
        lfdvr.LightFieldCamera.orbit([[1, 2], [3, 4]])
    with pytest.raises(ValueError, match="3D"):
        lfdvr.LightFieldCamera.orbit(np.zeros((4, 4)))


@pytest.mark.parametrize(
    "kw, words",
    [
        (dict(distance=5.0), "inside the volume's bounding sphere"),
        (dict(elevation=90.0), "elevation"),
        (dict(steps=0), "steps"),
        (dict(zoom=0.0), "zoom"),
        (dict(view_cone=175.0), "view_cone"),
        (dict(distance=1e9, fov_y=30.0), "sample steps"),
        (dict(distance=1e9), "float32"),
    ],
)
def test_orbit_refuses_what_it_cannot_frame(kw, words):
    with pytest.raises(ValueError, match=words):
        lfdvr.LightFieldCamera.orbit(cube(), **kw)


def test_camera_is_immutable_and_replace_revalidates():
    cam = lfdvr.LightFieldCamera((0, 0, 10), (0, 0, 0), views=(3, 2), baseline=(0.1, 0.1))
    for name, value in [("views", (0, 0)), ("focus", 0.0), ("fov_y", 500.0), ("center", (1, 2, 3))]:
        with pytest.raises(AttributeError, match="immutable"):
            setattr(cam, name, value)
    with pytest.raises(ValueError, match="read-only"):
        cam.center[0] = np.nan
    with pytest.raises(ValueError, match="views"):
        cam.replace(views=(0, 0))
    moved = cam.replace(center=(0, 0, 20))
    assert moved.focus == 20.0 and cam.focus == 10.0 and moved.views == (3, 2)
    with pytest.raises(TypeError, match="unknown"):
        cam.replace(colour="red")


@pytest.mark.parametrize(
    "kw, words",
    [
        (dict(focus=1e-300), "pixel spans"),
        (dict(baseline=(1e30, 0.0)), "lower the baseline"),
        (dict(baseline=(0.0, 1e30)), "lower the baseline"),
        (dict(baseline=(1e12, 0.0)), "baseline"),
        (dict(center=(0.0, 0.0, 1e9), fov_y=1e-6), "float32"),
        (dict(center=(0.0, 0.0, 1e20)), "float32"),
        (dict(fov_y=1e-30), "pixel spans"),
    ],
)
def test_extreme_geometries_are_refused(kw, words):
    args = dict(center=(0.0, 0.0, 100.0), look_at=(0.0, 0.0, 0.0), views=(4, 3))
    args.update(kw)
    with pytest.raises(ValueError, match=words):
        lfdvr.LightFieldCamera(**args)


def test_check_reach_refuses_a_camera_too_far_for_float32_samples():
    cam = lfdvr.LightFieldCamera((0.0, 0.0, 1e9), (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="sample steps"):
        cam.check_reach(cube())
    cam.check_reach(lfdvr.Volume(np.ones((4, 4, 4), np.float32), spacing=(1e4, 1e4, 1e4)))


@pytest.mark.parametrize("seed", range(4))
def test_block_ranges_of_parts_combine_into_the_wholes(seed):
    """Any boxes that cover a volume (offsets off the block grid, overlapping, NaN and inf
    voxels) give per-block ranges whose min and max are the whole volume's, and the
    camera framed from the combined blocks (content=) is the whole volume's camera."""
    from lfdvr import _framing
    from lfdvr.distributed import GlobalGrid
    from lfdvr.distributed.slabs import Slab, _Shape, outline

    rng = np.random.default_rng(seed)
    shape = tuple(int(n) for n in rng.integers(5, 40, 3))
    data = rng.normal(size=shape).astype(np.float32)
    data[tuple(rng.integers(0, n, 20) for n in shape)] = rng.choice([np.nan, np.inf, -np.inf])
    vol = lfdvr.Volume(data, (0.5, 1.0, 2.0), (1.0, -2.0, 3.0))
    tf = lfdvr.TransferFunction.preset("fire", (1.0, 3.0))
    block = int(rng.integers(1, 6))
    dims = vol.dims
    blocks = tuple(-(-n // block) for n in dims)
    whole = _framing.block_ranges(data, block)
    lo_all = np.full(whole[0].shape, np.inf, np.float32)
    hi_all = np.full(whole[0].shape, -np.inf, np.float32)
    cuts = [sorted({0, n, *rng.integers(1, n, 2).tolist()}) for n in shape]  # z, y, x
    for z0, z1 in zip(cuts[0], cuts[0][1:]):
        for y0, y1 in zip(cuts[1], cuts[1][1:]):
            for x0, x1 in zip(cuts[2], cuts[2][1:]):
                z1o = min(z1 + 1, shape[0])  # overlap by a layer, as ranks' blocks do
                part = data[z0:z1o, y0:y1, x0:x1]
                bmin, bmax = _framing.block_ranges(part, block, (x0, y0, z0), blocks)
                np.minimum(lo_all, bmin, out=lo_all)
                np.maximum(hi_all, bmax, out=hi_all)
    np.testing.assert_array_equal(lo_all, whole[0])
    np.testing.assert_array_equal(hi_all, whole[1])
    assert _Shape(dims).dims == dims
    edge = _framing.block_size(vol)
    parts = _framing.block_ranges(data, edge)
    points = _framing.corner_points(
        _framing.opaque_blocks(*parts, tf), edge, dims, vol.index_to_world
    )
    assert (points is None) == (_framing.visible_points(vol, tf) is None)
    box = outline(Slab(vol, (0, 0, 0), None, GlobalGrid.of(vol)))  # the box, no voxels
    ours = lfdvr.LightFieldCamera.orbit(box, tf=tf, content=points)
    assert repr(ours) == repr(lfdvr.LightFieldCamera.orbit(vol, tf=tf))
