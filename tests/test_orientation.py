"""A volume's stored orientation is honoured: the renderer samples in index space
and moves the camera into the volume's frame, so any storage of the same anatomy
renders the same picture from the same world camera (docs/conventions.md), on
every backend: each renders the other storage, the CPU the plain one."""

import numpy as np
import pytest
from strategies import RENDERERS
from tolerances import SAME_PICTURE

import lfdvr
from lfdvr import scenes


def asymmetric(n=(18, 15, 12)):
    """A supernova with a blob off to +x, +y and +z: every mirror shows."""
    vol = scenes.supernova(n, t=0.5)
    z, y, x = np.meshgrid(*(np.arange(s) for s in vol.shape), indexing="ij")
    blob = np.exp(-((x - 0.8 * n[0]) ** 2 + (y - 0.7 * n[1]) ** 2 + (z - 0.75 * n[2]) ** 2) / 6.0)
    return lfdvr.Volume(
        (vol.data + 0.8 * blob).astype(np.float32), spacing=(1.0, 1.2, 0.9), origin=(-5.0, 3.0, 2.0)
    )


def world_camera(vol, **kw):
    return lfdvr.LightFieldCamera(
        vol.center + np.array([9.0, -14.0, 30.0]),
        vol.center + [0.5, 0.2, -0.3],
        up=(0, 1, 0),
        views=(3, 2),
        view_size=(20, 16),
        baseline=(1.5, 1.0),
        **kw,
    )


def mirrored_x(vol):
    """The same image stored LAS-like: i runs towards -x, voxel 0 is the old last column."""
    d = np.diag([-1.0, 1.0, 1.0])
    origin = vol.origin + np.array([(vol.dims[0] - 1) * vol.spacing[0], 0.0, 0.0])
    return lfdvr.Volume(
        np.ascontiguousarray(vol.data[:, :, ::-1]), spacing=vol.spacing, origin=origin, direction=d
    )


def transposed(vol):
    """Stored with the array's x and z swapped (i runs along world z, k along world x)."""
    data = np.ascontiguousarray(vol.data.transpose(2, 1, 0))
    d = np.array([[0.0, 0, 1], [0, 1, 0], [1, 0, 0]])
    sx, sy, sz = vol.spacing
    return lfdvr.Volume(data, spacing=(sz, sy, sx), origin=vol.origin, direction=d)


@pytest.mark.parametrize("name", sorted(RENDERERS))
@pytest.mark.parametrize("storage", [mirrored_x, transposed])
def test_another_storage_of_the_same_image_renders_the_same_picture(backend, storage, name):
    vol = asymmetric()
    other = storage(vol)
    assert np.allclose(other.center, vol.center) and other.oriented
    tf = lfdvr.TransferFunction.preset("fire", (0.05, 1.2))
    ref = lfdvr.render(vol, world_camera(vol), tf, brick_size=4, **RENDERERS[name])
    out = backend.render(other, world_camera(vol), tf, brick_size=4, **RENDERERS[name])
    assert ref.images[..., 3].max() > 0.3
    np.testing.assert_allclose(out.images, ref.images, atol=SAME_PICTURE)
    # ... and a renderer that ignored the orientation would not.
    naive_frame = lfdvr.Volume(other.data, spacing=other.spacing, origin=other.origin)
    wrong = backend.render(naive_frame, world_camera(vol), tf, brick_size=4, **RENDERERS[name])
    assert np.abs(wrong.images - ref.images).max() > 0.1


def test_an_oblique_volume_seen_by_a_camera_turned_with_it(backend):
    # Turning the volume and the camera together about the volume's origin
    # changes nothing in the picture: the kernels see the same rays in index space.
    vol = asymmetric()
    a, b = np.radians(30.0), np.radians(-20.0)
    rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    rot = rz @ rx
    oblique = lfdvr.Volume(vol.data, spacing=vol.spacing, origin=vol.origin, direction=rot)
    cam = world_camera(vol)
    o = vol.origin
    turned = lfdvr.LightFieldCamera(
        o + rot @ (cam.center - o),
        o + rot @ (cam.look_at - o),
        up=rot @ cam.up,
        views=cam.views,
        view_size=cam.view_size,
        baseline=cam.baseline,
        fov_y=cam.fov_y,
    )
    tf = lfdvr.TransferFunction.preset("fire", (0.05, 1.2))
    for name, kw in RENDERERS.items():
        ref = lfdvr.render(vol, cam, tf, brick_size=4, **kw).images
        np.testing.assert_allclose(
            backend.render(oblique, turned, tf, brick_size=4, **kw).images,
            ref,
            atol=SAME_PICTURE,
            err_msg=name,
        )
