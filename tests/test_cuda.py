"""What is the CUDA backend's own, beyond the tests that run every backend (the parity
suite, tests/test_parity.py, with texture sampling's bound; the analytic, orientation,
stream and limit tests): its launch grouping, waves and ERT across sub-buffers, leaf
skipping and stats on the emulated device and on a GPU, and, on a GPU only (skipped
where no CUDA device works, never failed), shaded texture sampling, the device memory
check, the texture limits and "auto"."""

import backends
import numpy as np
import pytest
from small_scene import small_scene
from tolerances import PARITY, ert_bound

import lfdvr
from lfdvr.backends import cuda

needs_gpu = pytest.mark.skipif(
    not cuda.available(), reason=f"no CUDA device: {cuda.unavailable_reason() or '?'}"
)

METHODS = ("naive", "octree", "bricked")


@pytest.fixture(scope="module", params=["cuda-emulated", "cuda"])
def device(request, emulator_builds):
    """The CUDA backend on the emulated device, then on a GPU."""
    return backends.under_test(request.param, emulator_builds)


def against_cpu(device, vol, cam, tf, method, **kw):
    out = device.render(vol, cam, tf, method=method, **kw)
    ref = lfdvr.render(vol, cam, tf, method=method, **kw)
    assert np.isfinite(out.images).all(), f"{method}: a pixel was not written"
    np.testing.assert_allclose(out.images, ref.images, atol=PARITY, rtol=0, err_msg=method)
    return out, ref


# ------------------------------------------------- launches and their stats
def test_launches_are_the_kernels_of_each_method(device):
    if device.name != "cuda-emulated":
        pytest.skip("the launch list is recorded by the emulated device")
    vol, cam, tf = small_scene()
    for method in METHODS:
        out = device.render(vol, cam, tf, method=method, brick_size=4)
        names = [name for name, *_ in device.emulator.last_device.launches]
        if method == "bricked":
            assert (
                names[-1] == "lfdvr_composite"
                and names.count("lfdvr_bricked") == out.stats["launches"] > 1
            )
        else:
            assert names == [f"lfdvr_{method}"]


@pytest.mark.parametrize("waves", ["brick", "overlap"])
def test_wave_groupings_give_the_same_image(device, waves, monkeypatch):
    monkeypatch.setenv(cuda.WAVES_ENV, waves)
    vol, cam, tf = small_scene(20, t=0.6, step=5, views=(4, 3), view_size=(16, 12))
    out, ref = against_cpu(device, vol, cam, tf, "bricked", brick_size=3)
    assert out.stats["launches"] > 1


def test_ert_across_sub_buffers_takes_the_cpus_samples(device, monkeypatch):
    # Rays that saturate across many sub-buffers: the kernel skips what the
    # CPU skips (its pixel's saturation, and the per-pixel map of the
    # frontmost saturated sub-buffer). One brick per launch renders in the
    # CPU's order, so the samples are the CPU's exactly; waves (threads of
    # several bricks at once, read before another lowers the map) stay within
    # the ERT bound.
    tf = lfdvr.TransferFunction(np.array([[1.0, 0.5, 0.2, 0.15], [0.2, 0.6, 1.0, 0.2]]), (0.0, 1.0))
    vol, cam, tf = small_scene(32, t=0.8, tf=tf, step=9, views=(4, 3), view_size=(14, 12), zoom=3.0)
    plain = lfdvr.render(vol, cam, tf, method="bricked", brick_size=4, ert=1.0)
    monkeypatch.setenv(cuda.WAVES_ENV, "brick")
    out, ref = against_cpu(device, vol, cam, tf, "bricked", brick_size=4, ert=0.9)
    assert out.stats["samples"] == ref.stats["samples"] < 0.7 * plain.stats["samples"]
    monkeypatch.setenv(cuda.WAVES_ENV, "overlap")
    out = device.render(vol, cam, tf, method="bricked", brick_size=4, ert=0.9)
    np.testing.assert_allclose(out.images, ref.images, atol=ert_bound(0.9), rtol=0)
    assert out.stats["samples"] < 0.7 * plain.stats["samples"]


def test_leaf_skipping_takes_the_cpus_samples(device):
    vol, cam, tf = small_scene(33, t=0.0)
    skip, ref = against_cpu(
        device, vol, cam, tf, "bricked", brick_size=16
    )  # leaves of 8 cells inside
    full = lfdvr.render(vol, cam, tf, brick_size=16, leaf_skip=False)
    assert skip.stats["leaf_skip_device"] and ref.stats["leaf_skip"]
    assert skip.stats["samples"] == ref.stats["samples"] < full.stats["samples"]


def test_stats_time_every_device_stage(device):
    vol, cam, tf = small_scene(16, t=0.0, step=1, views=(4, 4), view_size=(8, 8))
    for method in METHODS:
        s = device.render(vol, cam, tf, method=method, brick_size=4).stats
        cpu = lfdvr.render(vol, cam, tf, method=method, brick_size=4)
        assert set(cpu.stats) <= set(s)
        assert s["t_render"] > 0 and s["t_upload"] > 0 and s["t_download"] > 0
        if method == "bricked":
            assert s["t_composite"] > 0 and s["t_lists"] > 0 and s["pool_bytes"] > 0


# ------------------------------------------------------- hardware sampling
@needs_gpu
@pytest.mark.parametrize("method", METHODS)
def test_hardware_sampling_with_shading_is_a_valid_image(method):
    tf = lfdvr.TransferFunction.preset("fire", (0, 255))
    vol, cam, tf = small_scene(
        40, t=0.5, dtype=np.uint8, tf=tf, step=3, views=(4, 4), view_size=(16, 16)
    )
    img = lfdvr.render(
        vol, cam, tf, method=method, backend="cuda", sampling="hardware", shading=True, brick_size=8
    ).images
    a = img[..., 3]
    assert np.isfinite(img).all() and a.min() >= 0 and a.max() <= 1 + 1e-5
    assert (img[..., :3] <= a[..., None] + 1e-5).all()  # premultiplied
    ref = lfdvr.render(vol, cam, tf, method=method, shading=True, brick_size=8).images
    assert np.abs(img - ref).mean() < 0.01  # the same picture, up to filtering


# ---------------------------------------------------- memory, streams
@needs_gpu
def test_memory_check_comes_before_any_allocation(monkeypatch):
    vol, cam, tf = small_scene(32, t=0.0, step=1, views=(4, 4), view_size=(16, 16))
    monkeypatch.setattr(cuda, "_free_bytes", lambda cp: 1024 * 1024)
    with pytest.raises(MemoryError, match="CUDA bricked render needs .* of device memory"):
        lfdvr.render(vol, cam, tf, backend="cuda", brick_size=8)


@needs_gpu
def test_auto_picks_the_gpu():
    vol, cam, tf = small_scene()
    assert lfdvr.render(vol, cam, tf, backend="auto").stats["backend"] == "cuda"


@needs_gpu
def test_hardware_sampling_of_a_volume_over_the_texture_limit_is_refused(monkeypatch):
    vol, cam, tf = small_scene(20, t=0.0, step=1, views=(2, 2), view_size=(8, 8))
    real = cuda._device_info
    monkeypatch.setattr(cuda, "_device_info", lambda cp: {**real(cp), "max_tex3d": 16})
    with pytest.raises(ValueError, match="texture limit"):
        lfdvr.render(vol, cam, tf, method="naive", backend="cuda", sampling="hardware")
    with pytest.raises(MemoryError, match="texture atlas"):  # 125 bricks, room for 8
        lfdvr.render(vol, cam, tf, backend="cuda", sampling="hardware", brick_size=4)
