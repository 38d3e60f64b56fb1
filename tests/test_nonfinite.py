"""NaN and infinite voxels are transparent: they never crash or poison an image."""

import numpy as np
import pytest
from tolerances import PARITY

import lfdvr

METHODS = ["naive", "octree", "bricked"]


def scene(data):
    vol = lfdvr.Volume(data)
    tf = lfdvr.TransferFunction.ramp(opacity=0.4, threshold=0.1)
    cam = lfdvr.LightFieldCamera(
        (6.0, 6.0, -20.0),
        (6.0, 6.0, 6.0),
        views=(3, 3),
        view_size=(13, 13),
        fov_y=40,
        baseline=(0.5, 0.5),
    )
    return vol, cam, tf


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_one_bad_voxel_only_blanks_its_neighbourhood(backend, method, bad):
    data = np.full((13, 13, 13), 0.5, np.float32)
    clean = backend.render(*scene(data), method=method, brick_size=4, shading=True).images
    data[6, 6, 6] = bad
    dirty = backend.render(*scene(data), method=method, brick_size=4, shading=True).images
    assert np.isfinite(dirty).all()
    diff = np.abs(dirty - clean).max(axis=-1)
    # Rays that pass within the bad voxel's stencil change; the rest do not.
    assert 0 < (diff > PARITY).sum() < diff.size * 0.2
    hit = clean[..., 3] > 0
    assert hit.any() and (dirty[..., 3][hit] > 0).all()  # only the bad samples went transparent


@pytest.mark.parametrize("method", METHODS)
def test_all_nan_volume_is_empty(backend, method):
    data = np.full((6, 7, 8), np.nan, np.float32)
    lf = backend.render(*scene(data), method=method, brick_size=4)
    assert not lf.images.any()


def test_float16_nan_matches_float32_nan(backend):
    data = np.random.default_rng(3).random((9, 9, 9)).astype(np.float16)
    data[4, 2:6, 3] = np.nan
    a = backend.render(*scene(data), method="bricked", brick_size=4).images
    b = backend.render(*scene(data.astype(np.float32)), method="bricked", brick_size=4).images
    np.testing.assert_array_equal(a, b)
