"""A render reuses the pages of the light field (and sub-buffers, and pool) that
the previous render freed, on the host or on a device: nothing of the previous
picture may show through, on any backend."""

import gc

import numpy as np
import pytest

import lfdvr
from lfdvr import scenes

METHODS = [
    dict(method="naive"),
    dict(method="octree"),
    dict(method="bricked", brick_size=8),
    dict(method="bricked", brick_size=8, leaf_skip=False),
]


def _camera(vol):
    return lfdvr.LightFieldCamera.orbit(vol, views=(4, 3), total=(160, 90))


@pytest.mark.parametrize("kw", METHODS, ids=lambda kw: "-".join(map(str, kw.values())))
def test_a_freed_light_field_leaves_nothing_in_the_next(backend, kw):
    vol = scenes.supernova(48, t=0.5)
    tf = lfdvr.TransferFunction.preset("fire", vol.finite_range())
    cam = _camera(vol)
    first = backend.render(vol, cam, tf, **kw).images
    assert first[..., 3].max() > 0.2
    del first
    gc.collect()
    # An empty volume: every pixel of the next light field must be transparent.
    empty = lfdvr.Volume(np.zeros(vol.data.shape, np.float32))
    again = backend.render(empty, cam, tf, **kw).images
    assert not again.any()


def test_light_fields_held_at_once_are_distinct_and_unchanged(backend):
    vol = scenes.supernova(40, t=0.5)
    tf = lfdvr.TransferFunction.preset("fire", vol.finite_range())
    cam = _camera(vol)
    a = backend.render(vol, cam, tf).images
    copy = a.copy()
    b = backend.render(vol, cam, tf, shading=True).images
    assert not np.shares_memory(a, b)
    np.testing.assert_array_equal(a, copy)
    del b
    gc.collect()
    c = backend.render(vol, cam, tf).images  # may take b's pages, never a's
    np.testing.assert_array_equal(a, copy)
    np.testing.assert_array_equal(c, copy)
