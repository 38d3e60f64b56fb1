"""Streams: per-step equality with single renders (on every backend), settings changes,
delivery modes, failures."""

import threading
import time

import numpy as np
import pytest
from small_scene import small_scene
from tolerances import PARITY

import lfdvr
from lfdvr import scenes


def setup(n=24):
    return small_scene(n, t=0.0, step=4, view_size=(12, 10))


def sequence(n=24, steps=4):
    return [scenes.supernova(n, t=t) for t in np.linspace(0, 1, steps)]


def assert_renders_its_step(frame, backend, vol, cam, tf, **kw):
    """A frame is its step rendered alone on the stream's backend, and the CPU's picture."""
    assert frame.light_field.stats["backend"] == backend.name
    np.testing.assert_array_equal(frame.images, backend.render(vol, cam, tf, **kw).images)
    if backend.name != "cpu":
        ref = lfdvr.render(vol, cam, tf, **kw).images
        np.testing.assert_allclose(frame.images, ref, atol=PARITY, rtol=0)


@pytest.mark.parametrize("method", ["bricked", "octree", "naive"])
def test_each_step_equals_a_single_render(backend, method):
    _, cam, tf = setup()
    vols = sequence()
    kw = dict(method=method, brick_size=8, shading=True)
    frames = list(backend.renderer(cam, tf, **kw).stream(iter(vols)))
    assert [f.index for f in frames] == list(range(len(vols)))
    for f, v in zip(frames, vols):
        assert_renders_its_step(f, backend, v, cam, tf, **kw)
        assert {"ingest", "prepare", "render", "latency"} <= set(f.timings)
    assert not np.array_equal(frames[0].images, frames[-1].images)


def test_changes_apply_from_the_next_step(backend):
    _, cam, tf = setup()
    vols = sequence(steps=3)
    gate = threading.Event()
    other_tf = lfdvr.TransferFunction.preset("cool")
    other_cam = lfdvr.LightFieldCamera.orbit(vols[0], step=20, views=(3, 2), view_size=(12, 10))

    def gated():
        yield vols[0]
        gate.wait(10)
        yield vols[1]
        yield vols[2]

    r = backend.renderer(cam, tf, brick_size=8)
    frames = []
    for f in r.stream(gated()):
        frames.append(f)
        if f.index == 0:
            r.tf = other_tf
            r.camera = other_cam
            gate.set()
    assert_renders_its_step(frames[0], backend, vols[0], cam, tf, brick_size=8)
    for k in (1, 2):
        assert_renders_its_step(frames[k], backend, vols[k], other_cam, other_tf, brick_size=8)


def test_bad_settings_are_refused_at_once():
    _, cam, tf = setup()
    r = lfdvr.Renderer(cam, tf)
    with pytest.raises(TypeError, match="camera"):
        r.camera = "left"
    with pytest.raises(ValueError, match="method"):
        r.set_options(method="magic")
    assert r.options == {}
    with pytest.raises(ValueError, match="mode"):
        r.stream([], mode="fast")


def test_lossless_keeps_every_step_and_bounds_the_queue():
    vol, cam, tf = setup(n=12)
    produced = []
    consumed = []
    ahead = []

    def fast_source(n=20):
        for k in range(n):
            produced.append(k)
            ahead.append(len(produced) - len(consumed))
            yield vol

    r = lfdvr.Renderer(cam, tf, brick_size=8)
    for f in r.stream(fast_source(), queue_size=2):
        time.sleep(0.01)  # a slow consumer: the source must wait
        consumed.append(f.index)
    assert consumed == list(range(20))
    # Steps in flight at most: one waiting to enter the ingest queue, the ingest
    # queue (2), one being prepared, the prepared slot (1), one rendering, the
    # done queue (2) and the one in the consumer's hand.
    assert max(ahead) <= 1 + 2 + 1 + 1 + 1 + 2 + 1


def test_lossless_with_a_slow_source():
    vol, cam, tf = setup(n=12)

    def slow_source(n=5):
        for _ in range(n):
            time.sleep(0.02)
            yield vol

    frames = list(lfdvr.Renderer(cam, tf).stream(slow_source()))
    assert [f.index for f in frames] == list(range(5))
    assert all(f.dropped == 0 for f in frames)


def test_latest_drops_stale_steps_and_says_so():
    vol, cam, tf = setup(n=24)

    def live(n=40):
        for _ in range(n):
            time.sleep(0.002)
            yield vol

    r = lfdvr.Renderer(cam, tf, method="naive", shading=True)
    frames = []
    for f in r.stream(live(), mode="latest"):
        time.sleep(0.03)  # the display is slower than the source
        frames.append(f)
    dropped = sum(f.dropped for f in frames)
    assert dropped > 0
    assert len(frames) + dropped == 40
    assert frames[-1].index == 39  # the newest step always arrives
    assert [f.index for f in frames] == sorted(f.index for f in frames)


def test_source_failure_surfaces_with_its_index():
    vol, cam, tf = setup(n=12)

    def broken():
        yield vol
        yield vol
        raise OSError("disk gone")

    got = []
    with pytest.raises(lfdvr.StepError, match="step 2 failed in source") as info:
        for f in lfdvr.Renderer(cam, tf).stream(broken()):
            got.append(f.index)
    assert got == [0, 1]
    assert info.value.index == 2 and isinstance(info.value.error, OSError)


def test_bad_step_surfaces_with_its_index():
    vol, cam, tf = setup(n=12)
    with pytest.raises(lfdvr.StepError, match="step 1") as info:
        list(lfdvr.Renderer(cam, tf).stream([vol, np.zeros((3, 3)), vol]))
    assert info.value.index == 1


def test_4d_array_and_file_sequence_sources(tmp_path):
    vols = sequence(n=12, steps=3)
    _, cam, tf = setup(n=12)
    data = np.stack([v.data for v in vols])
    r = lfdvr.Renderer(cam, tf)
    from_array = [f.images for f in r.stream(data, spacing=vols[0].spacing, origin=vols[0].origin)]
    for k, v in enumerate(vols):
        np.save(tmp_path / f"step_{k:02d}.npy", v.data)
    from_files = [f.images for f in r.stream(str(tmp_path / "step_*.npy"))]
    assert len(from_array) == len(from_files) == 3
    # .npy files carry no spacing: unit spacing, so the images differ from the array's
    for a, v in zip(from_array, vols):
        np.testing.assert_array_equal(a, r.render(v).images)


def test_real_4d_mri_from_nibabel():
    nib = pytest.importorskip("nibabel")
    import os

    path = os.path.join(os.path.dirname(nib.__file__), "tests", "data", "example4d.nii.gz")
    if not os.path.exists(path):
        pytest.skip("nibabel's test data is not installed")
    from lfdvr.io import read_volume

    first = read_volume(path)
    lo, hi = np.percentile(first.data, [50, 99.5])
    tf = lfdvr.TransferFunction.preset("bone", (float(lo), float(hi)))
    cam = lfdvr.LightFieldCamera.orbit(first, step=3, views=(4, 1), view_size=(24, 18))
    frames = list(lfdvr.Renderer(cam, tf).stream(path))
    assert len(frames) == 2
    assert frames[0].images[..., 3].max() > 0.1
    assert not np.array_equal(frames[0].images, frames[1].images)
