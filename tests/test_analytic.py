"""Closed-form cases: empty volumes, Beer-Lambert through a slab, rig geometry."""

import math

import numpy as np
import pytest
from reference import render as reference_render
from tolerances import PARITY, REFERENCE, ert_bound

import lfdvr

METHODS = ["naive", "octree", "bricked"]


def constant_tf(rgb=(1.0, 0.5, 0.25), alpha=0.05, n=4):
    table = np.tile([*rgb, alpha], (n, 1))
    return lfdvr.TransferFunction(table, (0.0, 1.0))


@pytest.mark.parametrize("method", METHODS)
def test_empty_volume_renders_zero(backend, method):
    vol = lfdvr.Volume(np.zeros((9, 10, 11), np.float32))
    tf = lfdvr.TransferFunction.ramp(opacity=0.9, threshold=0.5)
    cam = lfdvr.LightFieldCamera.orbit(vol, step=3, views=(3, 2), view_size=(8, 6))
    lf = backend.render(vol, cam, tf, method=method, brick_size=4)
    assert lf.images.shape == (2, 3, 6, 8, 4)
    assert lf.images.dtype == np.float32
    assert not lf.images.any()
    if method == "bricked":
        assert lf.stats["nonempty_bricks"] == 0


def slab_samples(z0, zmin, zmax, step):
    """Number of k >= 0 with z0 + k*step in [zmin, zmax] (no sample on a face)."""
    return math.floor((zmax - z0) / step) - math.ceil((zmin - z0) / step) + 1


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("shading", [None, True])
@pytest.mark.parametrize("step", [0.5, 0.37, 1.3])
def test_constant_slab_is_beer_lambert(backend, method, shading, step):
    # A constant field seen head-on through the centre pixel: every sample has
    # the same alpha, so A = 1 - (1 - alpha)^N for the N samples in the slab.
    spacing = (1.0, 1.0, 0.8)
    vol = lfdvr.Volume(np.full((12, 7, 7), 0.5, np.float32), spacing=spacing, origin=(-3, -3, 2.0))
    a_tf = 0.05
    tf = constant_tf(alpha=a_tf)
    z0 = -4.123
    cam = lfdvr.LightFieldCamera((0, 0, z0), (0, 0, 10), views=(1, 1), view_size=(5, 5), fov_y=20)
    lf = backend.render(vol, cam, tf, method=method, step=step, shading=shading, brick_size=3)
    zmin, zmax = 2.0, 2.0 + 11 * 0.8
    n = slab_samples(z0, zmin, zmax, step)
    alpha = 1 - (1 - a_tf) ** (step / 0.8)
    expected_a = 1 - (1 - alpha) ** n
    px = lf.images[0, 0, 2, 2]
    assert px[3] == pytest.approx(expected_a, rel=1e-5)
    # Constant field: zero gradient, so shading gives n.l = 1.
    gain = 1.0 if shading is None else 0.25 + 0.65 + 0.0
    rgb = np.clip(np.array([1.0, 0.5, 0.25]) * gain + (0.35 if shading else 0.0), 0, 1)
    np.testing.assert_allclose(px[:3], rgb * expected_a, rtol=1e-5)
    assert lf.stats["samples"] >= n


@pytest.mark.parametrize("method", METHODS)
def test_ert_stops_once_alpha_reaches_threshold(backend, method):
    # alpha 0.6 per sample: A = 1 - 0.4^n reaches 0.9 at the third sample.
    vol = lfdvr.Volume(np.full((8, 8, 8), 0.5, np.float32))
    tf = constant_tf(alpha=0.6)
    cam = lfdvr.LightFieldCamera(
        (3.5, 3.5, -5), (3.5, 3.5, 3), views=(1, 1), view_size=(1, 1), fov_y=10
    )
    full = backend.render(vol, cam, tf, method=method, step=1.0, ref_step=1.0, brick_size=4)
    stopped = backend.render(
        vol, cam, tf, method=method, step=1.0, ref_step=1.0, ert=0.9, brick_size=4
    )
    assert stopped.stats["samples"] == 3
    assert full.stats["samples"] == 8
    assert stopped.images[0, 0, 0, 0, 3] == pytest.approx(1 - 0.4**3, rel=1e-6)
    np.testing.assert_allclose(stopped.images, full.images, atol=ert_bound(0.9))


@pytest.mark.parametrize("method", METHODS)
def test_single_view_equals_centre_of_odd_rig(backend, method, rng):
    vol = lfdvr.Volume(rng.random((13, 11, 9), dtype=np.float32), spacing=(1.0, 1.2, 0.9))
    tf = lfdvr.TransferFunction.ramp(opacity=0.3, threshold=0.3)
    common = dict(
        center=(20.0, 7.0, 25.0), look_at=vol.center, up=(0, 1, 0), view_size=(12, 10), fov_y=35.0
    )
    single = lfdvr.LightFieldCamera(**common, views=(1, 1))
    rig = lfdvr.LightFieldCamera(**common, views=(5, 3), baseline=(1.5, 2.5))
    a = backend.render(vol, single, tf, method=method, brick_size=4).images[0, 0]
    b = backend.render(vol, rig, tf, method=method, brick_size=4).images[1, 2]
    np.testing.assert_allclose(a, b, atol=PARITY)
    assert a[..., 3].max() > 0.05  # the case is not trivially empty


def test_views_are_sheared_not_rotated(backend):
    # A single bright voxel on the focal plane lands on the same pixel in every view.
    data = np.zeros((21, 21, 21), np.float32)
    data[10, 10, 10] = 1.0
    vol = lfdvr.Volume(data, origin=(-10, -10, -10))
    tf = lfdvr.TransferFunction.ramp(opacity=1.0, threshold=0.2)
    cam = lfdvr.LightFieldCamera(
        (0, 0, -30), (0, 0, 0), views=(5, 5), view_size=(21, 21), fov_y=20, baseline=(1.0, 1.0)
    )
    img = backend.render(vol, cam, tf, method="naive").images[..., 3]
    peaks = {
        np.unravel_index(np.argmax(img[j, i]), img[j, i].shape) for j in range(5) for i in range(5)
    }
    assert peaks == {(10, 10)}
    # ...while a voxel in front of the focal plane shifts against the camera offset.
    data[10, 10, 10] = 0.0
    data[0, 10, 10] = 1.0
    vol = lfdvr.Volume(data, origin=(-10, -10, -10))
    img = backend.render(vol, cam, tf, method="naive").images[..., 3]
    left = np.unravel_index(np.argmax(img[2, 0]), img[2, 0].shape)
    right = np.unravel_index(np.argmax(img[2, 4]), img[2, 4].shape)
    top = np.unravel_index(np.argmax(img[0, 2]), img[0, 2].shape)
    assert left[1] > 10 > right[1]  # camera left of centre sees a near point further right
    assert top[0] > 10  # camera above sees a near point lower in the image


# Shininess from below 1 to far above the default: the specular power is lfdvr's own
# series (unit_pow), checked here against numpy's float64 power.
@pytest.mark.parametrize(
    "shading",
    [
        None,
        (0.25, 0.65, 0.35, 24.0),
        (0.1, 0.3, 0.9, 0.6),
        (0.1, 0.3, 0.9, 3.7),
        (0.0, 0.2, 1.0, 300.0),
    ],
)
def test_naive_matches_float64_reference(backend, rng, shading):
    data = rng.random((9, 8, 10), dtype=np.float32)
    data[2:5, 3:6, 1:4] += 1.0
    vol = lfdvr.Volume(data, spacing=(0.9, 1.1, 1.0), origin=(0.3, -0.2, 0.1))
    table = rng.random((7, 4))
    table[:2, 3] = 0.0
    tf = lfdvr.TransferFunction(table, (0.2, 1.8))
    cam = lfdvr.LightFieldCamera(
        (-6.0, 9.0, -8.0),
        vol.center + 0.3,
        views=(3, 2),
        view_size=(9, 7),
        fov_y=40.0,
        baseline=(0.7, 0.4),
    )
    coefficients = None if shading is None else lfdvr.Shading(*shading)
    ours = backend.render(vol, cam, tf, method="naive", step=0.41, shading=coefficients).images
    ref = reference_render(vol, cam, tf, step=0.41, shading=shading)
    np.testing.assert_allclose(ours, ref, atol=REFERENCE)
    assert ref[..., 3].max() > 0.2


def test_jitter_moves_each_rays_samples_by_less_than_a_step(backend):
    # A slab whose opacity grows linearly along z: a ray's colour depends on where
    # its samples fall, so jitter changes pixels, each ray by its own amount, but
    # only within what one step of the ramp can change; off, nothing moves.
    n = 24
    data = np.tile(np.linspace(0.0, 1.0, n, dtype=np.float32)[:, None, None], (1, n, n))
    vol = lfdvr.Volume(data)
    tf = lfdvr.TransferFunction(np.array([[1, 1, 1, 0.0], [1, 1, 1, 0.2]]), (0.0, 1.0))
    cam = lfdvr.LightFieldCamera(
        (11.5, 11.5, -40),
        (11.5, 11.5, 11.5),
        views=(2, 2),
        view_size=(16, 16),
        baseline=(1.0, 1.0),
        fov_y=20,
    )
    plain = backend.render(vol, cam, tf, method="naive").images
    jit = {
        m: backend.render(vol, cam, tf, method=m, jitter=True).images
        for m in ("naive", "octree", "bricked")
    }
    diff = np.abs(jit["naive"] - plain)[..., 3]
    assert 0 < diff.max() < 0.05 and np.unique(np.round(diff, 6)).size > 20  # per-ray offsets
    for m in ("octree", "bricked"):
        np.testing.assert_allclose(jit[m], jit["naive"], atol=1e-4)
    np.testing.assert_array_equal(
        backend.render(vol, cam, tf, method="naive", jitter=False).images, plain
    )
