"""Each step is copied as it leaves the source, so a source that refills one buffer
(`buf[:] = ...; yield buf`, a simulation in flight) still gets each frame of its own step,
on every backend."""

import time

import numpy as np
import pytest
from tolerances import PARITY

import lfdvr
from lfdvr._sources import copy_volume, iter_volumes

STEPS = 30
SHAPE = (4, 5, 6)


@pytest.fixture(scope="module")
def rig():
    # A grey ramp: every step value k / (STEPS - 1) gives a different image.
    ramp = np.linspace(0, 1, 64, dtype=np.float32)
    tf = lfdvr.TransferFunction(np.stack([ramp, ramp, ramp, 0.2 + 0.5 * ramp], axis=1))
    vol = lfdvr.Volume(np.zeros(SHAPE, np.float32))
    cam = lfdvr.LightFieldCamera.orbit(vol, views=(2, 1), view_size=(4, 4))
    return cam, tf


def value(k):
    return np.float32(k / (STEPS - 1))


@pytest.fixture(scope="module")
def expected(rig):
    """Each step's light field as the CPU renders it alone."""
    cpu = lfdvr.Renderer(*rig)
    images = [cpu.render(lfdvr.Volume(np.full(SHAPE, value(k)))).images for k in range(STEPS)]
    for a, b in zip(images, images[1:]):
        # so a frame that shows another step cannot pass, on any backend
        assert np.abs(a - b).max() > 10 * PARITY
    return images


def assert_shows_its_step(frames, expected, backend):
    for f in frames:
        want = expected[f.index]
        if backend.name == "cpu":
            np.testing.assert_array_equal(f.images, want, err_msg=f"step {f.index}")
        else:
            np.testing.assert_allclose(f.images, want, atol=PARITY, err_msg=f"step {f.index}")


def reusing_source(wrap, pause):
    buf = np.zeros(SHAPE, np.float32)
    for k in range(STEPS):
        buf[:] = value(k)
        yield wrap(buf)
        time.sleep(pause)


@pytest.mark.parametrize("mode", ["lossless", "latest"])
@pytest.mark.parametrize("wrap", [lambda b: b, lambda b: lfdvr.Volume(b)], ids=["array", "Volume"])
def test_a_reused_source_buffer_gives_each_frame_its_own_step(backend, rig, expected, mode, wrap):
    renderer = backend.renderer(*rig)
    frames = []
    # "latest" drops what the source outruns: a source about as fast as the render
    # refills its buffer while a step is being planned or rendered.
    pause = 0.0 if mode == "lossless" else 0.001
    for f in renderer.stream(reusing_source(wrap, pause), mode=mode, queue_size=4):
        time.sleep(0.003)  # a slow display: the source runs ahead and refills its buffer
        frames.append(f)
    if mode == "lossless":
        assert [f.index for f in frames] == list(range(STEPS))
    assert frames[-1].index == STEPS - 1
    assert_shows_its_step(frames, expected, backend)


def test_steps_of_arrays_and_volumes_are_copied_when_pulled():
    data = np.stack([np.full(SHAPE, value(k)) for k in range(3)]).astype(np.float32)
    for source in (data, data[0], lfdvr.Volume(data[0])):
        steps = iter_volumes(source)
        first = next(steps)
        data[0] = 7  # the caller reuses its array once the step has been taken
        assert first.data.max() == value(0)
        data[0] = value(0)


def test_copy_false_renders_every_step_of_fresh_buffers(backend, rig, expected):
    fresh = (np.full(SHAPE, value(k)) for k in range(STEPS))
    frames = list(backend.renderer(*rig).stream(fresh, copy=False))
    assert [f.index for f in frames] == list(range(STEPS))
    assert_shows_its_step(frames, expected, backend)


def test_copy_takes_a_private_buffer_only_when_one_is_shared():
    buf = np.zeros(SHAPE, np.float32)
    (vol,) = iter_volumes(iter([buf]))
    assert not np.shares_memory(vol.data, buf)
    (vol,) = iter_volumes(iter([buf]), copy=False)
    assert np.shares_memory(vol.data, buf)
    # float64 is converted by Volume itself: no second copy is needed or taken
    wide = np.zeros(SHAPE)
    (vol,) = iter_volumes(iter([wide]))
    assert vol.data.dtype == np.float32 and not np.shares_memory(vol.data, wide)


def test_copy_volume_keeps_the_geometry():
    vol = lfdvr.Volume(
        np.arange(120, dtype=np.uint16).reshape(SHAPE), spacing=(0.5, 2, 3), origin=(-1, 0, 4)
    )
    c = copy_volume(vol)
    assert not np.shares_memory(c.data, vol.data)
    np.testing.assert_array_equal(c.data, vol.data)
    assert c.data.dtype == np.uint16
    np.testing.assert_array_equal(c.spacing, vol.spacing)
    np.testing.assert_array_equal(c.origin, vol.origin)


def test_copy_must_be_a_bool(rig):
    with pytest.raises(TypeError, match="copy"):
        lfdvr.Renderer(*rig).stream([], copy="no")
