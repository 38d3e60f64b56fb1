"""Sizes at and past the 32-bit boundaries, absurd settings and the memory guard:
each is one clear error before any work, never a crash (the reproducers of the
hardening review, as regression tests), on every backend where a backend does the
work. Sparse memory maps make the huge volumes cheap: nothing reads their voxels
before the checks refuse them."""

import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest
from small_scene import small_rig
from tolerances import PARITY

import lfdvr
from lfdvr import _memory, scenes


def sparse_volume(tmp_path, n, dtype=np.uint8):
    data = np.lib.format.open_memmap(tmp_path / "big.npy", mode="w+", dtype=dtype, shape=(n, n, n))
    return lfdvr.Volume(data)


TF = lfdvr.TransferFunction.preset("fire", (0, 255))


def test_more_bricks_than_memory_is_refused_before_planning(backend, tmp_path):
    vol = sparse_volume(tmp_path, 1627)  # 4.3 GB, brick_size=1: 4.3e9 bricks
    with pytest.raises(MemoryError, match="planning needs .*brick ranges"):
        backend.render(vol, small_rig(vol), TF, brick_size=1)


def test_a_grid_past_the_32_bit_ids_is_refused_by_the_core(backend, tmp_path, monkeypatch):
    # Without the memory guard (limits unknown), the core itself refuses the
    # grid instead of wrapping its count (2048^3 leaves of 8 cells used to be 0).
    monkeypatch.setattr(_memory, "available", lambda: None)
    vol = sparse_volume(tmp_path, 16385)
    with pytest.raises(ValueError, match="exceeds the 2147483647 a render can index"):
        backend.render(vol, small_rig(vol), TF, method="octree")


def test_default_settings_on_a_huge_sparse_volume_are_refused_cleanly(backend, tmp_path):
    vol = sparse_volume(tmp_path, 16385)
    with pytest.raises(MemoryError, match="leaf ranges"):
        backend.render(vol, small_rig(vol), TF)


def test_absurd_brick_sizes(backend):
    vol = scenes.supernova(16)
    tf = lfdvr.TransferFunction.preset("fire")
    with pytest.raises(ValueError, match="below 2\\*\\*31"):
        backend.render(vol, small_rig(vol), tf, brick_size=2**31)
    # One brick bigger than the volume: the memory estimate is the volume's, not 3.7e19 GiB.
    one = backend.render(vol, small_rig(vol), tf, brick_size=2**31 - 1)
    naive = lfdvr.render(vol, small_rig(vol), tf, method="naive").images
    assert naive[..., 3].max() > 0.02  # not empty
    np.testing.assert_allclose(one.images, naive, atol=PARITY)


def test_a_step_far_below_the_voxel_is_refused():
    vol = scenes.supernova(16)
    with pytest.raises(ValueError, match="below 0.001 of the smallest voxel spacing"):
        lfdvr.render(vol, small_rig(vol), lfdvr.TransferFunction.preset("fire"), step=1e-5)


def test_concurrent_renders_count_each_others_memory(monkeypatch):
    vol = scenes.supernova(16)
    cam = small_rig(vol, views=(4, 4), view_size=(32, 32))  # 256 KiB of light field
    tf = lfdvr.TransferFunction.preset("fire")
    monkeypatch.setattr(_memory, "available", lambda: 2 * 1024**2)
    lfdvr.render(vol, cam, tf)  # alone it fits
    with _memory.reserve(
        {"another render": 3 * 1024**2 // 2}, "a test", "-"
    ):  # held by another thread
        with pytest.raises(MemoryError, match="held by other renders"):
            lfdvr.render(vol, cam, tf)
    lfdvr.render(vol, cam, tf)  # released


def test_reservations_are_released_on_errors_and_across_threads(monkeypatch):
    monkeypatch.setattr(_memory, "available", lambda: 10 * 1024**2)
    errors = []

    def hold():
        try:
            with _memory.reserve({"x": 4 * 1024**2}, "a thread", "-"):
                raise RuntimeError("boom")
        except RuntimeError as exc:
            errors.append(exc)

    threads = [threading.Thread(target=hold) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(errors) == 8 and _memory._reserved == 0


def test_an_address_space_limit_is_a_memory_error_not_a_crash():
    # Under `ulimit -v` a render that would not fit used to die of std::bad_alloc.
    code = textwrap.dedent("""
        import resource
        import lfdvr
        from lfdvr import scenes
        vol = scenes.supernova(16)
        # 268 MB of images
        cam = lfdvr.LightFieldCamera.orbit(vol, views=(64, 64), view_size=(64, 64))
        resource.setrlimit(resource.RLIMIT_AS, (1 << 30, resource.RLIM_INFINITY))
        try:
            lfdvr.render(vol, cam, lfdvr.TransferFunction.preset("fire"), method="naive")
        except MemoryError as exc:
            print("refused:", exc)
    """)
    # A limit just above the process's size: read it first, then allow 128 MiB more.
    code = code.replace("(1 << 30,", "(_size() + (128 << 20),").replace(
        "import resource\n",
        "import resource\n"
        "def _size():\n"
        "    with open('/proc/self/status') as f:\n"
        "        return next(int(l.split()[1]) * 1024 for l in f if l.startswith('VmSize:'))\n",
        1,
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "refused: the CPU naive render needs" in out.stdout and "light field" in out.stdout


def test_framing_never_loops_on_degenerate_geometry():
    # Found by fuzzing (fuzz/fuzz_types.py): a spacing whose extent overflowed to
    # infinity made orbit's framing search run forever.
    with pytest.raises(ValueError, match="beyond float range"):
        lfdvr.Volume(np.zeros((4, 4, 4), np.float32), spacing=(1e308, 1.0, 1.0))
    vol = lfdvr.Volume(np.zeros((4, 4, 4), np.float32), spacing=(1e300, 1e300, 1e300))
    with pytest.raises(ValueError, match="cannot frame a volume whose bounding sphere has radius"):
        lfdvr.LightFieldCamera.orbit(vol, views=(2, 1), view_size=(4, 4))  # its diagonal overflows


def test_a_scene_larger_than_memory_is_refused_before_it_is_generated(monkeypatch):
    monkeypatch.setattr(_memory, "available", lambda: 512 * 1024**2)
    with pytest.raises(MemoryError, match="1200x1200x1200 scene needs .*use a smaller size"):
        scenes.supernova(1200)
    assert scenes.supernova(16).shape == (16, 16, 16)
