"""The VTK peer renders the same light field as lfdvr: same rays, same optics, loosely.

VTK's fixed-point caster quantises (15-bit opacities and weights, an 8-bit
framebuffer) and places its samples from the ray's entry point, not at
global t = k * step, so the images agree only loosely; the tolerances below
are set for that, with a margin of about 3x over what VTK 9.7 gives here.
What must agree closely is the geometry: a wrong sign of the window shift
moves the side views by tens of pixels, and toe-in (cameras turned towards
the focus instead of sheared frusta) adds vertical parallax, which a
horizontal-only off-axis rig never has.
"""

import numpy as np
import pytest

import lfdvr
from lfdvr import scenes
from lfdvr.bench import vtk_peer

pytestmark = pytest.mark.skipif(vtk_peer.available() is not None, reason=str(vtk_peer.available()))

# Observed (VTK 9.7.2): alpha correlation 0.993-0.996 per view, mean |alpha
# difference| 0.005-0.006, centroid offsets <= 0.13 px for the centred
# supernova. VTK's image is also magnified by a fraction of a pixel towards the
# edges (0.2-0.3 px for an object halfway out, at any resolution: its own
# pixel-grid convention), hence 0.5 px.
MIN_ALPHA_CORRELATION = 0.97
MAX_MEAN_ALPHA_DIFF = 0.02
MAX_CENTROID_PX = 0.5
# Spread of one object's row across the views of a horizontal rig: 0 for
# sheared frusta (VTK: 0.003 px); toe-in gives 1.2 px for the blob below.
MAX_VERTICAL_PARALLAX_PX = 0.15


def centroid(images):
    """Alpha-weighted (x, y) centroid of every view, in pixels: (nv, nu, 2)."""
    a = images[..., 3].astype(np.float64)
    H, W = a.shape[-2:]
    mass = a.sum((-1, -2))
    x = (a.sum(-2) * np.arange(W)).sum(-1) / mass
    y = (a.sum(-1) * np.arange(H)).sum(-1) / mass
    return np.stack([x, y], -1)


def rig(vol):
    # Focus in front of the volume's centre, so the views differ by a parallax
    # shift (about 9 px between neighbours) and not only by the window shift.
    c = vol.center
    return lfdvr.LightFieldCamera(
        c + np.array([0.0, 0.0, 4.0]),
        c,
        views=(3, 1),
        view_size=(64, 48),
        fov_y=35.0,
        baseline=(0.8, 0.0),
        focus=2.5,
    )


@pytest.fixture(scope="module")
def pair():
    vol = scenes.supernova(48, t=0.5)
    tf = lfdvr.TransferFunction.preset("fire", (0.0, 1.0))
    cam = rig(vol)
    vtk_images, seconds = vtk_peer.render_views_vtk(vol, tf, cam)
    ref = lfdvr.render(vol, cam, tf, method="naive", ert=vtk_peer.VTK_ERT).images
    return vtk_images, ref, seconds


def test_layout_and_timing(pair):
    vtk_images, ref, seconds = pair
    assert vtk_images.shape == ref.shape == (1, 3, 48, 64, 4)
    assert vtk_images.dtype == np.float32
    assert len(seconds) == 3 and all(s > 0 for s in seconds)
    assert vtk_peer.render_views_vtk.last_threads >= 1
    # Premultiplied: no colour channel exceeds alpha (up to the 8-bit readback).
    assert np.all(vtk_images[..., :3] <= vtk_images[..., 3:] + 1.5 / 255)


def test_images_agree(pair):
    vtk_images, ref, _ = pair
    for i in range(3):
        cmp = vtk_peer.compare(vtk_images[:, i], ref[:, i])
        assert cmp["alpha_correlation"] > MIN_ALPHA_CORRELATION, (i, cmp)
        assert cmp["mean_abs_alpha_diff"] < MAX_MEAN_ALPHA_DIFF, (i, cmp)
        assert cmp["mean_abs_diff"] < MAX_MEAN_ALPHA_DIFF, (i, cmp)


def test_per_view_shift_matches(pair):
    vtk_images, ref, _ = pair
    c_vtk, c_ref = centroid(vtk_images), centroid(ref)
    # The rig really shifts the views (else the check below proves nothing)...
    assert abs(c_ref[0, 2, 0] - c_ref[0, 0, 0]) > 10.0
    # ...and VTK's views land where lfdvr's do, in x and y.
    np.testing.assert_allclose(c_vtk, c_ref, atol=MAX_CENTROID_PX)


def test_checks_catch_a_wrong_view(pair):
    """The comparer itself: neighbouring views (a 9 px shift) must fail both checks."""
    vtk_images, ref, _ = pair
    assert np.abs(centroid(vtk_images[:, 1:]) - centroid(ref[:, :2])).max() > 5 * MAX_CENTROID_PX
    cmp = vtk_peer.compare(vtk_images[:, 1], ref[:, 0])
    assert cmp["alpha_correlation"] < MIN_ALPHA_CORRELATION


def test_no_vertical_parallax():
    """A small blob near the camera, up and right: toe-in would move it vertically between views."""
    n = 40
    ax = np.linspace(-1.0, 1.0, n, dtype=np.float32)
    z, y, x = np.meshgrid(ax, ax, ax, indexing="ij")
    blob = np.exp(-((x - 0.55) ** 2 + (y - 0.55) ** 2 + (z - 0.6) ** 2) / 0.01)
    vol = lfdvr.Volume(blob.astype(np.float32), spacing=(2.0 / (n - 1),) * 3, origin=(-1, -1, -1))
    tf = lfdvr.TransferFunction.ramp((0.0, 1.0), opacity=0.5, threshold=0.05)
    cam = rig(vol)
    vtk_images, _ = vtk_peer.render_views_vtk(vol, tf, cam)
    ref = lfdvr.render(vol, cam, tf, method="naive", ert=vtk_peer.VTK_ERT).images
    c_vtk, c_ref = centroid(vtk_images)[0], centroid(ref)[0]
    assert np.ptp(c_ref[:, 1]) < 0.02  # the reference rig itself has none
    assert np.ptp(c_vtk[:, 1]) < MAX_VERTICAL_PARALLAX_PX, c_vtk
    np.testing.assert_allclose(c_vtk, c_ref, atol=MAX_CENTROID_PX)


def test_vertical_rig():
    """Rows of views (j top to bottom, docs/conventions.md) map to the window's vertical shift
    too."""
    vol = scenes.supernova(32, t=0.5)
    tf = lfdvr.TransferFunction.preset("fire", (0.0, 1.0))
    c = vol.center
    cam = lfdvr.LightFieldCamera(
        c + np.array([0.0, 0.0, 4.0]),
        c,
        views=(1, 3),
        view_size=(48, 48),
        fov_y=35.0,
        baseline=(0.0, 0.8),
        focus=2.5,
    )
    vtk_images, _ = vtk_peer.render_views_vtk(vol, tf, cam)
    ref = lfdvr.render(vol, cam, tf, method="naive", ert=vtk_peer.VTK_ERT).images
    c_vtk, c_ref = centroid(vtk_images)[:, 0], centroid(ref)[:, 0]
    assert abs(c_ref[2, 1] - c_ref[0, 1]) > 10.0
    np.testing.assert_allclose(c_vtk, c_ref, atol=MAX_CENTROID_PX)
