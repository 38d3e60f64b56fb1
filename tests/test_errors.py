"""Bad input gets a clear ValueError/TypeError naming the parameter."""

import numpy as np
import pytest

import lfdvr

GOOD = np.zeros((4, 4, 4), np.float32)


def cam(**kw):
    args = dict(center=(0, 0, -10), look_at=(0, 0, 0), views=(2, 2), view_size=(4, 4))
    args.update(kw)
    return lfdvr.LightFieldCamera(**args)


@pytest.mark.parametrize(
    "data, exc, match",
    [
        (np.zeros((4, 4)), ValueError, "3D"),
        (np.zeros((4, 4, 4, 2)), ValueError, "3D"),
        (np.zeros((4, 1, 4)), ValueError, "at least 2 voxels"),
        (np.zeros((4, 4, 4), np.int32), TypeError, "dtype"),
        (np.zeros((4, 4, 4), np.complex64), TypeError, "dtype"),
        ([[[0.0]]], TypeError, "numpy array"),
    ],
)
def test_volume_data(data, exc, match):
    with pytest.raises(exc, match=match):
        lfdvr.Volume(data)


@pytest.mark.parametrize(
    "spacing, match",
    [
        ((1, 0, 1), "spacing must be positive"),
        ((1, -1, 1), "spacing must be positive"),
        ((1, np.nan, 1), "spacing must be finite"),
        ((1, np.inf, 1), "spacing must be finite"),
        ((1, 1), "spacing must have 3"),
    ],
)
def test_volume_spacing(spacing, match):
    with pytest.raises(ValueError, match=match):
        lfdvr.Volume(GOOD, spacing=spacing)


def test_volume_origin_nan():
    with pytest.raises(ValueError, match="origin must be finite"):
        lfdvr.Volume(GOOD, origin=(0, np.nan, 0))


def test_float64_is_converted():
    assert lfdvr.Volume(GOOD.astype(np.float64)).data.dtype == np.float32


@pytest.mark.parametrize(
    "table, rng_, exc, match",
    [
        (np.zeros((4, 3)), (0, 1), ValueError, r"shape \(N, 4\)"),
        (np.zeros((1, 4)), (0, 1), ValueError, "N >= 2"),
        (np.zeros(4), (0, 1), ValueError, "shape"),
        (np.full((3, 4), np.nan), (0, 1), ValueError, "finite"),
        (np.full((3, 4), 1.5), (0, 1), ValueError, r"\[0, 1\]"),
        (np.zeros((3, 4)), (1, 1), ValueError, "lo < hi"),
        (np.zeros((3, 4)), (2, 1), ValueError, "lo < hi"),
        (np.zeros((3, 4)), (0, np.inf), ValueError, "value_range must be finite"),
        (np.zeros((3, 4)), 5, TypeError, "value_range"),
        ("abc", (0, 1), TypeError, "table"),
    ],
)
def test_transfer_function(table, rng_, exc, match):
    with pytest.raises(exc, match=match):
        lfdvr.TransferFunction(table, rng_)


@pytest.mark.parametrize(
    "kw, exc, match",
    [
        (dict(views=(0, 2)), ValueError, "views"),
        (dict(views=(2, -1)), ValueError, "views"),
        (dict(views=(2.5, 2)), TypeError, "views"),
        (dict(views=3), TypeError, "views"),
        (dict(view_size=(0, 4)), ValueError, "view_size"),
        (dict(look_at=(0, 0, -10)), ValueError, "look_at must differ from center"),
        (dict(up=(0, 0, 1)), ValueError, "up must not be parallel"),
        (dict(up=(0, 0, 0)), ValueError, "up must be a non-zero"),
        (dict(center=(0, np.nan, 0)), ValueError, "center must be finite"),
        (dict(look_at=(np.inf, 0, 0)), ValueError, "look_at must be finite"),
        (dict(fov_y=0), ValueError, "fov_y"),
        (dict(fov_y=180), ValueError, "fov_y"),
        (dict(fov_y=np.nan), ValueError, "fov_y"),
        (dict(baseline=(np.nan, 0)), ValueError, "baseline must be finite"),
        (dict(baseline=(-1, 0)), ValueError, "baseline must be non-negative"),
        (dict(focus=0), ValueError, "focus"),
    ],
)
def test_camera(kw, exc, match):
    with pytest.raises(exc, match=match):
        cam(**kw)


def test_total_resolution_must_divide():
    with pytest.raises(ValueError, match="not divisible"):
        lfdvr.LightFieldCamera.from_total_resolution(
            (0, 0, -5), (0, 0, 0), total=(1000, 1000), views=(32, 32)
        )
    c = lfdvr.LightFieldCamera.from_total_resolution(
        (0, 0, -5), (0, 0, 0), total=(4096, 4096), views=(32, 32)
    )
    assert c.view_size == (128, 128) and c.views == (32, 32)


@pytest.mark.parametrize(
    "kw, exc, match",
    [
        (dict(method="fast"), ValueError, "method"),
        (dict(backend="tpu"), ValueError, "backend"),
        (dict(step=0), ValueError, "step"),
        (dict(step=-1), ValueError, "step"),
        (dict(step=np.nan), ValueError, "step"),
        (dict(step=1e-9), ValueError, "below 0.001 of the smallest voxel spacing"),
        (dict(ref_step=0), ValueError, "ref_step"),
        (dict(ert=0), ValueError, "ert"),
        (dict(ert=1.5), ValueError, "ert"),
        (dict(brick_size=0), ValueError, "brick_size"),
        (dict(brick_size=2.5), TypeError, "brick_size"),
        (dict(shading="yes"), TypeError, "shading"),
        (dict(shading=lfdvr.Shading(ka=-1)), ValueError, "shading"),
    ],
)
def test_render_arguments(kw, exc, match):
    vol = lfdvr.Volume(GOOD)
    tf = lfdvr.TransferFunction.ramp()
    with pytest.raises(exc, match=match):
        lfdvr.render(vol, cam(), tf, **kw)


def test_render_argument_types():
    vol, tf = lfdvr.Volume(GOOD), lfdvr.TransferFunction.ramp()
    # A numpy array is a volume of spacing 1; anything else says what to pass.
    np.testing.assert_array_equal(
        lfdvr.render(GOOD, cam(), tf).images, lfdvr.render(vol, cam(), tf).images
    )
    with pytest.raises(TypeError, match=r"volume must be an lfdvr.Volume \(lfdvr.Volume\(data"):
        lfdvr.render([[1, 2]], cam(), tf)
    with pytest.raises(TypeError, match="camera"):
        lfdvr.render(vol, None, tf)
    with pytest.raises(TypeError, match="tf"):
        lfdvr.render(vol, cam(), np.zeros((2, 4)))


def test_absurd_light_field_is_refused_before_allocating():
    vol, tf = lfdvr.Volume(GOOD), lfdvr.TransferFunction.ramp()
    huge = cam(views=(64, 64), view_size=(2048, 2048))
    with pytest.raises(
        MemoryError, match="GiB light field"
    ):  # a MemoryError, as every size refusal
        lfdvr.render(vol, huge, tf)


def test_cpu_render_refuses_what_memory_cannot_hold(monkeypatch):
    """Buffers are mapped lazily: without the check an oversized render is killed, not refused."""
    from lfdvr import _memory

    vol = lfdvr.Volume(np.random.default_rng(0).random((20, 20, 20), dtype=np.float32))
    cam = lfdvr.LightFieldCamera.orbit(vol, views=(4, 4), view_size=(32, 32))
    tf = lfdvr.TransferFunction.ramp(opacity=0.5)
    monkeypatch.setattr(_memory, "available", lambda: 100_000)  # 100 kB
    for method in ("naive", "bricked"):
        with pytest.raises(MemoryError, match=f"CPU {method} render needs .*light field"):
            lfdvr.render(vol, cam, tf, method=method, brick_size=8)
    monkeypatch.setattr(_memory, "available", lambda: None)  # unknown: no check
    assert lfdvr.render(vol, cam, tf, method="bricked", brick_size=8).images.shape == (
        4,
        4,
        32,
        32,
        4,
    )


@pytest.mark.parametrize("method", ["naive", "octree", "bricked"])
def test_progress_moves_during_a_single_render(method):
    from lfdvr import scenes

    vol = scenes.supernova(48)
    cam = lfdvr.LightFieldCamera.orbit(vol, views=(6, 6), view_size=(48, 48))
    seen = []
    lf = lfdvr.render(
        vol,
        cam,
        lfdvr.TransferFunction.preset("fire"),
        method=method,
        brick_size=8,
        progress=seen.append,
    )
    assert seen[-1] == 1.0 and all(0 <= f <= 1 for f in seen) and seen == sorted(seen)
    np.testing.assert_array_equal(
        lf.images,
        lfdvr.render(
            vol, cam, lfdvr.TransferFunction.preset("fire"), method=method, brick_size=8
        ).images,
    )
