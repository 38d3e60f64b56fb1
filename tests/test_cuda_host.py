"""The CUDA backend's host code, on any machine: the launch records the core
writes, plan -> launch arrays, launch waves, the brick pool and texture
atlas, device-memory sizing and its errors, sampling modes and backend
selection. (Its kernels run in the parity suite and tests/test_cuda.py, on
the emulated device everywhere and on a GPU where there is one.)"""

import dataclasses

import numpy as np
import pytest
from small_scene import small_scene

import lfdvr
from lfdvr import _core
from lfdvr._params import camera_params, march_params, tf_args, volume_args
from lfdvr._render import make_job
from lfdvr.backends import cpu as cpu_backend
from lfdvr.backends import cuda
from lfdvr.backends import cuda_compile as cc
from lfdvr.backends import cuda_memory as cm
from lfdvr.plan import make_plan

no_gpu = pytest.mark.skipif(cuda.available(), reason="a CUDA device works here")


def prepared_of(vol, cam, tf, brick):
    return cpu_backend.CPU.prepare(make_job(vol, cam, tf, brick_size=brick, leaf_skip=False))


def launch_of(vol, cam, tf, brick, apron=0):
    plan = make_plan(vol, cam, tf, brick)
    return plan, cm.launch_arrays(prepared_of(vol, cam, tf, brick), apron)


def pool_of(vol, cam, tf, brick, apron=0):
    return _core.pack_pool(volume_args(vol), prepared_of(vol, cam, tf, brick), apron).view(
        vol.data.dtype
    )


# ------------------------------------------------------------------ records
def test_record_dtypes_are_the_compilers_layout():
    # The dtypes are built from the core's offsetof table; a field of the
    # wrong size or at the wrong offset would overlap its neighbour.
    for name, dt in cm.RECORDS.items():
        size, fields = _core.record_layouts()[name]
        assert dt.itemsize == size, name
        spans = sorted(
            (off, off + dt.fields[f][0].itemsize)
            for f, (_, off) in ((f, dt.fields[f][:2]) for f in dt.names)
        )
        assert all(a[1] <= b[0] for a, b in zip(spans, spans[1:])), name
        assert spans[-1][1] <= size, name


def test_launch_params_are_the_cpus_parameters():
    vol = lfdvr.Volume(
        np.zeros((3, 4, 5), np.float32), spacing=(0.3, 0.7, 1.1), origin=(1.5, -2, 0.25)
    )
    cam = lfdvr.LightFieldCamera(
        (1, 2, 30), (0, 0, 0), views=(4, 3), view_size=(7, 5), baseline=(0.1, 0.2)
    )
    march = march_params(vol, 0.37, None, 0.9, True)
    table = np.zeros((11, 4), np.float32)
    tf = _core.TFArgs(table, -0.5, 2.0)
    raw = _core.launch_params(volume_args(vol), tf, camera_params(cam), march)
    p = cm.records(raw, cm.LAUNCH_PARAMS)[0]
    assert (p["nx"], p["ny"], p["nz"]) == (5, 4, 3)
    assert (p["nu"], p["nv"], p["width"], p["height"]) == (4, 3, 7, 5)
    assert p["inv_spacing_y"] == np.float32(1) / np.float32(0.7)
    assert p["step"] == np.float32(0.37) and p["ert"] == np.float32(0.9) and p["shading"] == 1
    assert p["ka"] == np.float32(0.25) and p["shininess"] == np.float32(24)
    assert (
        p["tf_n"] == 11
        and p["tf_lo"] == np.float32(-0.5)
        and p["tf_inv_range"] == np.float32(1 / 2.5)
    )
    assert p["center_z"] == np.float32(30) and p["forward_z"] == np.float32(cam.forward[2])
    assert p["right_x"] == np.float32(cam.right[0]) and p["half_h"] == np.float32(
        cam.half_window[1]
    )


def test_octree_record_carries_the_octree():
    vol, cam, tf = small_scene()
    o = _core.octree(volume_args(vol), tf_args(tf), 4)
    r = cm.octree_record(o, 12345)
    assert r["empty"] == 12345 and r["leaf"] == 4 and r["levels"] == o["levels"] > 1
    assert r["dims"][0].tolist() == [-(-(n - 1) // 4) for n in vol.dims]


# ----------------------------------------------------------- launch arrays
@pytest.mark.parametrize("brick, apron", [(4, 0), (5, 1), (16, 1)])
def test_launch_arrays_follow_the_plan(brick, apron):
    vol, cam, tf = small_scene()
    plan, L = launch_of(vol, cam, tf, brick, apron)
    order = np.asarray(plan.render_order)
    assert len(L.bricks) == len(order)
    # Pool blocks back to back, in render order; each the brick's voxels plus apron, clamped.
    sizes = L.bricks["sx"].astype(np.int64) * L.bricks["sy"] * L.bricks["sz"]
    np.testing.assert_array_equal(
        L.bricks["pool_offset"], np.concatenate([[0], np.cumsum(sizes)[:-1]])
    )
    assert L.pool_voxels == sizes.sum()
    nb = plan.brick_grid
    for k, bid in enumerate(order):
        b = L.bricks[k]
        c = (bid % nb[0], bid // nb[0] % nb[1], bid // (nb[0] * nb[1]))
        assert (b["bx"], b["by"], b["bz"]) == c
        for a, (o, s, n) in enumerate(zip(("x0", "y0", "z0"), ("sx", "sy", "sz"), vol.dims)):
            end = n - 1 if c[a] == nb[a] - 1 else (c[a] + 1) * brick  # last voxel its samples read
            assert (b[o], b[o] + b[s] - 1) == (
                max(c[a] * brick - apron, 0),
                min(end + apron, n - 1),
            )
    # Every plan entry once, grouped by render position, plan order kept within a brick.
    assert sorted(L.entry_index.tolist()) == list(range(len(plan.entries)))
    assert np.all(np.diff(L.entries["render_pos"]) >= 0)
    ent = plan.entries[L.entry_index]
    np.testing.assert_array_equal(L.entries["view"], ent["view"])
    np.testing.assert_array_equal(L.entries["buffer"], ent["buffer"])
    np.testing.assert_array_equal(order[L.entries["render_pos"]], ent["brick"])
    areas = (ent["x1"] - ent["x0"]) * (ent["y1"] - ent["y0"])
    np.testing.assert_array_equal(np.diff(L.pixel_start), areas)
    for k in range(len(order)):
        assert np.all(
            L.entries["render_pos"][L.brick_entry_offset[k] : L.brick_entry_offset[k + 1]] == k
        )
    # Sub-buffers: disjoint slices of one pool, views' ranges in order.
    buf = plan.buffers
    floats = 4 * (buf["x1"] - buf["x0"]) * (buf["y1"] - buf["y0"])
    np.testing.assert_array_equal(
        np.diff(np.append(L.buffers["offset"], L.sub_buffer_floats)), floats
    )
    for v in range(cam.views[0] * cam.views[1]):
        assert np.all(buf[L.view_buffer_offset[v] : L.view_buffer_offset[v + 1]]["view"] == v)


def test_pool_is_the_cpu_backends_working_set():
    vol, cam, tf = small_scene(dtype=np.uint16)
    for shading, apron in ((None, 0), (True, 1)):
        _, L = launch_of(vol, cam, tf, 4, apron)
        pool = pool_of(vol, cam, tf, 4, apron)
        cpu = lfdvr.render(
            vol, cam, tf, method="bricked", brick_size=4, shading=shading, leaf_skip=False
        )
        assert pool.nbytes == cpu.stats["pool_bytes"]
        b = L.bricks[len(L.bricks) // 2]
        o = int(b["pool_offset"])
        block = pool[o : o + b["sx"] * b["sy"] * b["sz"]].reshape(b["sz"], b["sy"], b["sx"])
        np.testing.assert_array_equal(
            block,
            vol.data[
                b["z0"] : b["z0"] + b["sz"],
                b["y0"] : b["y0"] + b["sy"],
                b["x0"] : b["x0"] + b["sx"],
            ],
        )


def test_empty_plan_gives_valid_launch_arrays():
    vol = lfdvr.Volume(np.zeros((6, 6, 6), np.float32))
    cam = lfdvr.LightFieldCamera((0, 0, 20), (2.5, 2.5, 2.5), views=(2, 2), view_size=(4, 4))
    tf = lfdvr.TransferFunction.ramp(threshold=0.5)
    _, L = launch_of(vol, cam, tf, 4)
    assert len(L.bricks) == 0 and L.pixels == 0 and cm.make_waves(L) == []
    assert L.pool_voxels == 0 and len(pool_of(vol, cam, tf, 4)) == 0


# -------------------------------------------------------------------- waves
@pytest.mark.parametrize("step, brick", [(0, 4), (9, 3), (31, 6), (44, 16)])
def test_waves_have_no_conflicts_and_keep_render_order(step, brick):
    vol, cam, tf = small_scene((20, 17, 15), t=0.5, step=step, views=(5, 3), view_size=(16, 12))
    _, L = launch_of(vol, cam, tf, brick)
    per_brick = cm.make_waves(L, "brick")
    waves = cm.make_waves(L, "overlap")
    for ws in (per_brick, waves):
        assert cm.wave_conflicts(L, ws) == 0
        # Consecutive entry ranges covering every pixel in render order.
        covered = [e for e0, e1, _ in ws for e in range(e0, e1)]
        assert covered == sorted(covered) and sum(n for *_, n in ws) == L.pixels
        assert all(n == L.pixel_start[e1] - L.pixel_start[e0] for e0, e1, n in ws)
    assert (
        len(waves)
        <= len(per_brick)
        == np.count_nonzero(np.diff(L.pixel_start[L.brick_entry_offset]))
    )


def test_wave_checker_finds_overlaps():
    vol, cam, tf = small_scene()
    _, L = launch_of(vol, cam, tf, 4)
    everything = [(0, len(L.entries), L.pixels)]  # all bricks in one launch: they do overlap
    assert cm.wave_conflicts(L, everything) > 0


# ------------------------------------------------------------ texture atlas
def test_atlas_places_blocks_apart_with_a_guard_voxel():
    vol, cam, tf = small_scene(dtype=np.uint8)
    _, L = launch_of(vol, cam, tf, 4, apron=1)
    shape = cm.atlas_layout(L, max_dim=24)
    atlas = cm.pack_atlas(vol.data, L, shape, cm.texture_dtype(vol.data.dtype))
    assert atlas.shape == shape and atlas.dtype == np.uint8 and max(shape) <= 24
    occupied = np.zeros(shape, np.int32)
    for b in L.bricks:
        z0, y0, x0, sz, sy, sx = (int(b[n]) for n in ("z0", "y0", "x0", "sz", "sy", "sx"))
        az, ay, ax = int(b["az"]), int(b["ay"]), int(b["ax"])
        occupied[az : az + sz + 1, ay : ay + sy + 1, ax : ax + sx + 1] += 1
        block = vol.data[z0 : z0 + sz, y0 : y0 + sy, x0 : x0 + sx]
        np.testing.assert_array_equal(atlas[az : az + sz, ay : ay + sy, ax : ax + sx], block)
        # The guard layer repeats the block's last voxels (weight-0 texels stay in the block).
        np.testing.assert_array_equal(atlas[az + sz, ay : ay + sy, ax : ax + sx], block[-1])
        np.testing.assert_array_equal(atlas[az : az + sz, ay : ay + sy, ax + sx], block[:, :, -1])
    assert occupied.max() == 1
    assert cm.texture_dtype(np.float16) == np.float32 and cm.texture_dtype(np.uint16) == np.uint16
    with pytest.raises(MemoryError, match="texture atlas"):
        cm.atlas_layout(L, max_dim=8)


# ------------------------------------------------------------ memory sizing
def test_memory_needs_count_every_allocation():
    vol, cam, tf = small_scene()
    _, L = launch_of(vol, cam, tf, 4)
    nx, ny, nz = vol.dims
    n = cm.memory_needs("naive", vol.dims, np.uint16, 6, 9, 7, "software", tf_entries=5)
    assert n == {"images": 6 * 9 * 7 * 16, "transfer function": 80, "volume": nx * ny * nz * 2}
    n = cm.memory_needs("octree", vol.dims, np.float16, 6, 9, 7, "hardware", octree_nodes=99)
    assert (
        n["volume texture"] == nx * ny * nz * 4 and n["octree flags"] == 99
    )  # float16 -> float32 texels
    n = cm.memory_needs("bricked", vol.dims, np.float32, 6, 9, 7, "software", L, leaf_flags=17)
    assert n["brick pool"] == L.pool_voxels * 4 and n["sub-buffers"] == L.sub_buffer_floats * 4
    assert n["leaf flags"] == 17 and n["launch records"] > 0
    n = cm.memory_needs("bricked", vol.dims, np.uint8, 6, 9, 7, "hardware", L, (4, 5, 6))
    assert n["brick atlas texture"] == 120 and "brick pool" not in n
    with pytest.raises(ValueError, match="launch arrays"):
        cm.memory_needs("bricked", vol.dims, np.float32, 6, 9, 7)


def test_check_fits_names_what_does_not_fit():
    needs = {"images": 3 * 1024**3, "volume": 20 * 1024**3, "transfer function": 4096}
    cm.check_fits(needs, 24 * 1024**3, "naive")
    with pytest.raises(MemoryError, match=r"volume alone exceeds it") as e:
        cm.check_fits(needs, 16 * 1024**3, "naive")
    assert "needs 23.06 GiB" in str(e.value) and "16.00 GiB is free" in str(e.value)
    with pytest.raises(MemoryError, match="together with 64.0 MiB headroom"):
        cm.check_fits(needs, 23 * 1024**3 + 32 * 1024**2, "naive")


def test_host_work_sizes_a_render_before_allocating():
    # 1 MiB of float32
    vol, cam, tf = small_scene(64, t=0.0, step=3, views=(4, 4), view_size=(32, 32))
    job = make_job(vol, cam, tf, method="bricked", brick_size=16)
    work = cuda.host_work(job)
    assert work.needs["images"] == 16 * 32 * 32 * 16
    assert work.stats["device_bytes"] == sum(work.needs.values())
    with pytest.raises(MemoryError, match="brick pool"):
        cm.check_fits(work.needs, work.needs["brick pool"] // 2, "bricked")
    naive = cuda.host_work(make_job(vol, cam, tf, method="naive"))
    assert naive.needs["volume"] == 64**3 * 4 and naive.launch is None


# ---------------------------------------------------- planning and its stats
@pytest.mark.parametrize("method", ["naive", "octree", "bricked"])
def test_host_stats_have_the_cpu_backends_keys(method):
    vol, cam, tf = small_scene()
    job = make_job(vol, cam, tf, method=method, brick_size=4)
    work = cuda.host_work(job)
    cpu = lfdvr.render(vol, cam, tf, method=method, brick_size=4).stats
    own = {
        "t_total",
        "method",
        "backend",
        "brick_size",
        "leaf_skip",
        "leaf_size",
        "sampling",
    }  # added by run_job
    assert set(cpu) - own <= set(work.stats)
    for key in (
        "bricks",
        "nonempty_bricks",
        "sub_buffers",
        "sub_buffer_bytes",
        "octree_nodes",
        "empty_nodes",
    ):
        assert work.stats[key] == cpu[key], key
    if method == "bricked":
        assert work.stats["launches"] == len(work.waves) and work.stats["t_lists"] > 0


def test_host_work_uses_a_prepared_plan_and_rejects_a_foreign_one():
    vol, cam, tf = small_scene()
    job = make_job(vol, cam, tf, method="bricked", brick_size=4)
    prepared = cpu_backend.CPU.prepare(job)
    work = cuda.host_work(job, prepared)
    assert work.stats["t_ess"] == prepared.stats["t_ess"]  # the stream's planning, not a second one
    with pytest.raises(ValueError, match="another volume or brick size"):
        cuda.host_work(dataclasses.replace(job, brick_size=5), prepared)


def test_host_work_errors():
    vol, cam, tf = small_scene()
    job = make_job(vol, cam, tf, method="naive")
    with pytest.raises(ValueError, match="texture limit"):
        cuda.host_work(dataclasses.replace(job, sampling="hardware"), max_tex3d=8)
    with pytest.raises(ValueError, match="unknown method"):
        cuda.host_work(dataclasses.replace(job, method="splat"))
    wide = lfdvr.LightFieldCamera(cam.center, cam.look_at, views=(300, 300), view_size=(1, 1))
    with pytest.raises(ValueError, match="at most 65535 views"):
        cuda.host_work(make_job(vol, wide, tf, method="naive"))


# ------------------------------------------------------ compile cache keys
def test_cache_key_changes_with_defines_arch_source_and_compiler():
    d = cc.variant_defines("float32", False, False)
    key = cc.cache_key(d, "sm_90", "abc", (12, 9))
    assert key == cc.cache_key(tuple(d), "sm_90", "abc", (12, 9))
    others = [
        cc.cache_key(cc.variant_defines("float32", True, False), "sm_90", "abc", (12, 9)),
        cc.cache_key(cc.variant_defines("uint8", False, False), "sm_90", "abc", (12, 9)),
        cc.cache_key(cc.variant_defines("float32", False, True), "sm_90", "abc", (12, 9)),
        cc.cache_key(d, "sm_80", "abc", (12, 9)),
        cc.cache_key(d, "compute_90", "abc", (12, 9)),
        cc.cache_key(d, "sm_90", "abd", (12, 9)),
        cc.cache_key(d, "sm_90", "abc", (13, 0)),
    ]
    assert len({key, *others}) == 1 + len(others)


def test_source_hash_covers_every_kernel_file(tmp_path):
    import shutil

    kdir = tmp_path / "k"
    shutil.copytree(cc.KERNEL_DIR, kdir)
    base = cc.source_hash(cc.kernel_sources(kdir))
    assert base == cc.source_hash()
    assert {"cuda_entry.cu", "cuda_launch.h", "sample.h", "device.h"} <= set(
        cc.kernel_sources(kdir)
    )
    (kdir / "device.h").write_text((kdir / "device.h").read_text() + "\n// edit\n")
    assert cc.source_hash(cc.kernel_sources(kdir)) != base


@pytest.mark.parametrize(
    "cc_, supported, target",
    [
        (90, [80, 86, 90], ("sm_90", True)),
        (91, [80, 86, 90], ("sm_90", True)),  # same major: SASS of the older minor runs
        (89, [80, 86, 90], ("sm_86", True)),
        (100, [80, 86, 90], ("compute_90", False)),  # newer major: PTX, compiled by the driver
    ],
)
def test_compile_target(cc_, supported, target):
    assert cc.target_for(cc_, supported) == target


def test_compile_target_needs_a_known_architecture():
    with pytest.raises(RuntimeError, match="supports none"):
        cc.target_for(50, [80, 90])


def test_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(cc.CACHE_ENV, str(tmp_path))
    assert cc.cache_dir() == tmp_path
    monkeypatch.setenv(cc.CACHE_ENV, "")
    assert cc.cache_dir() is None
    monkeypatch.delenv(cc.CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cc.cache_dir() == tmp_path / "lfdvr" / "cuda"


def test_compile_options_round_like_the_cpu_build():
    opts = cc.compile_options(cc.variant_defines("float16", True, False))
    assert {"--fmad=false", "--ftz=false", "--prec-div=true", "--prec-sqrt=true"} <= set(opts)
    assert "-DLFDVR_SAMPLE_T=Half" in opts and f"-I{cc.KERNEL_DIR}" in opts
    with pytest.raises(ValueError, match="dtype"):
        cc.variant_defines("float64", False, False)


# ------------------------------------------------------- sampling, selection
def test_sampling_modes(monkeypatch):
    monkeypatch.delenv(cuda.SAMPLING_ENV, raising=False)
    assert cuda.sampling_mode(None) == "software"
    assert cuda.sampling_mode("Hardware") == "hardware"
    with pytest.raises(ValueError, match="sampling must be 'software' or 'hardware'"):
        cuda.sampling_mode("bilinear")
    monkeypatch.setenv(cuda.SAMPLING_ENV, "hardware")
    assert cuda.sampling_mode(None) == "hardware" and cuda.sampling_mode("software") == "software"
    monkeypatch.setenv(cuda.SAMPLING_ENV, "fast")
    with pytest.raises(ValueError, match=cuda.SAMPLING_ENV):
        cuda.sampling_mode(None)
    monkeypatch.setenv(cuda.WAVES_ENV, "all")
    with pytest.raises(ValueError, match=cuda.WAVES_ENV):
        cuda.wave_mode()


def test_cpu_backend_samples_in_software_only():
    vol, cam, tf = small_scene()
    lf = lfdvr.render(vol, cam, tf, method="naive", sampling="software")
    assert lf.stats["sampling"] == "software"
    with pytest.raises(ValueError, match="needs backend='cuda'"):
        lfdvr.render(vol, cam, tf, method="naive", sampling="hardware")
    with pytest.raises(ValueError, match="sampling must be"):
        lfdvr.render(vol, cam, tf, sampling="nearest")
    with pytest.raises(ValueError, match="needs backend='cuda'"):
        lfdvr.Renderer(cam, tf, sampling="hardware")
    r = lfdvr.Renderer(cam, tf, method="bricked", brick_size=4, sampling="software")
    np.testing.assert_array_equal(
        r.render(vol).images, lfdvr.render(vol, cam, tf, brick_size=4).images
    )


@no_gpu
def test_cuda_backend_is_a_clear_error_without_a_device():
    vol, cam, tf = small_scene()
    assert cuda.unavailable_reason()
    with pytest.raises(RuntimeError, match="backend='cuda' is not available: "):
        lfdvr.render(vol, cam, tf, backend="cuda")
    with pytest.raises(RuntimeError, match="not available"):
        cuda.CUDA.run(make_job(vol, cam, tf, method="naive"))


@no_gpu
def test_auto_falls_back_to_the_cpu_and_says_so():
    vol, cam, tf = small_scene()
    lf = lfdvr.render(vol, cam, tf, method="octree", backend="auto")
    assert lf.stats["backend"] == "cpu"
    np.testing.assert_array_equal(lf.images, lfdvr.render(vol, cam, tf, method="octree").images)


def test_probe_reports_a_missing_cupy(monkeypatch):
    import builtins

    real = builtins.__import__

    def no_cupy(name, *a, **kw):
        if name == "cupy" or name.startswith("cupy."):
            raise ImportError("no cupy")
        return real(name, *a, **kw)

    monkeypatch.setattr(builtins, "__import__", no_cupy)
    assert "CuPy is not installed" in cuda._probe()
