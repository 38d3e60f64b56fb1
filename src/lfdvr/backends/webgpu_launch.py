"""The device half of one WebGPU render: uploads, dispatches and read-back, in batches of
views where the light field does not fit one storage binding.

The plan is the CUDA backend's host half (`cuda.host_work`): the same launch records,
waves and flags. A batch of views [v0, v1) gets its own image, sub-buffers and ERT map;
its entries, sub-buffers and prefix sums are the plan's, cut to its views
(`batch_launch`), and the kernels read the batch's first view from the wave record.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from .. import _core
from .._params import tf_args, volume_args
from . import cuda
from . import cuda_memory as cm
from . import webgpu_compile as wc

WAVE_STRIDE = 256  # bytes between the wave records (uniform offsets align to 256 at most)
WAVE_BYTES = 48  # the Wave struct of webgpu_entry.wgsl, padded
WORKGROUP = 64  # invocations of the brick kernel's workgroup


def _ceil(a: int, b: int) -> int:
    return -(-a // b)


def low_words(arr: np.ndarray, *names: str) -> np.ndarray:
    """`arr`, checked that its 64-bit fields `names` fit 32 bits (the kernels read their
    low word)."""
    for n in names:
        if arr.size and (int(arr[n].max()) >= 2**32 or int(arr[n].min()) < 0):
            raise MemoryError(f"WebGPU render: {n} past 2^32 (the kernels index in 32 bits)")
    return arr


def u32(values, what: str) -> np.ndarray:
    v = np.asarray(values, np.int64)
    if v.size and int(v.max()) >= 2**32:
        raise MemoryError(f"WebGPU render: {what} past 2^32 (the kernels index in 32 bits)")
    return v.astype(np.uint32)


# ------------------------------------------------------------------- batches
def view_batches(work, camera, cap: int) -> list[tuple[int, int]]:
    """Consecutive batches of views whose image, sub-buffers and ERT map each fit `cap`
    bytes (one storage binding); a MemoryError where one view alone does not."""
    views = camera.nu * camera.nv
    pixel_bytes = camera.width * camera.height * 16
    if work.launch is not None:
        b, vbo = work.launch.buffers, work.launch.view_buffer_offset
        area = (b["x1"] - b["x0"]).astype(np.int64) * (b["y1"] - b["y0"])
        ends = np.concatenate([[0], np.cumsum(area * 16)])[vbo]  # sub-buffer bytes before view v
    else:
        ends = np.zeros(views + 1, np.int64)
    batches, v0 = [], 0
    for v in range(views):
        image = (v + 1 - v0) * pixel_bytes
        sub = int(ends[v + 1] - ends[v0])
        if image <= cap and sub <= cap:
            continue
        if v == v0:
            what = "light field's view" if image > cap else "sub-buffers of one view"
            need = max(image, sub)
            raise MemoryError(
                f"WebGPU render: the {what} need {need / 2**20:.1f} MiB in one binding, but the "
                f"adapter binds at most {cap / 2**20:.1f} MiB; use fewer pixels per view, "
                "or backend='cpu'"
            )
        batches.append((v0, v))
        v0 = v
    batches.append((v0, views))
    return batches


def batch_launch(L: cm.Launch, v0: int, v1: int) -> cm.Launch:
    """The plan's launch records cut to views [v0, v1): their entries (render order kept),
    their sub-buffers (offsets from the batch's first), prefix sums and view offsets."""
    views = L.view_buffer_offset.size - 1
    if (v0, v1) == (0, views):
        return L
    keep = (L.entries["view"] >= v0) & (L.entries["view"] < v1)
    b0, b1 = int(L.view_buffer_offset[v0]), int(L.view_buffer_offset[v1])
    entries = L.entries[keep].copy()
    entries["buffer"] -= b0
    buffers = L.buffers[b0:b1].copy()
    base = int(buffers["offset"][0]) if len(buffers) else 0
    buffers["offset"] -= base
    area = (entries["x1"] - entries["x0"]).astype(np.int64) * (entries["y1"] - entries["y0"])
    counts = np.bincount(entries["render_pos"], minlength=len(L.bricks))
    if len(buffers):
        last = buffers[-1]
        floats = int(last["offset"]) + 4 * int(
            (last["x1"] - last["x0"]) * (last["y1"] - last["y0"])
        )
    else:
        floats = 0
    return dataclasses.replace(
        L,
        entries=entries,
        entry_index=L.entry_index[keep],
        pixel_start=np.concatenate([[0], np.cumsum(area)]).astype(np.int64),
        brick_entry_offset=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        buffers=buffers,
        view_buffer_offset=(L.view_buffer_offset[v0 : v1 + 1] - b0).astype(np.int64),
        sub_buffer_floats=floats,
    )


# ------------------------------------------------------------------- execute
class _Timer:
    """Sums each stage's (host, device) seconds over the batches."""

    def __init__(self):
        self.host: dict[str, float] = {}
        self.device: dict[str, float | None] = {}

    def add(self, key: str, times: tuple[float, float | None]):
        host, dev = times
        self.host[key] = self.host.get(key, 0.0) + host
        prev = self.device.get(key, 0.0)
        self.device[key] = None if dev is None or prev is None else prev + dev

    def stats(self) -> dict:
        out: dict = {}
        device_timed = all(v is not None for v in self.device.values())
        for key, host in self.host.items():
            out[key] = self.device[key] if device_timed else host
            out[key + "_host"] = host
        # Device times where the adapter has timestamp queries (as CUDA's events), else host
        # clocks around each stage's submission and completion.
        out["timing"] = "timestamp queries" if device_timed else "host clocks"
        return out


def execute(g, work, job) -> tuple[np.ndarray, dict]:
    """The device half of one render on `g` (a webgpu.Gpu), the plan in `work`."""
    method, volume, tf = work.method, job.volume, job.tf
    data, c = volume.data, job.camera
    W, H = c.width, c.height
    views = c.nu * c.nv
    dtype_name, shading = data.dtype.name, bool(job.march.shading)
    hardware = work.sampling == "hardware"
    cap = g.binding_cap()
    batches = view_batches(work, c, cap)
    out: dict = {"view_batches": len(batches)}
    th = time.perf_counter()
    params = _core.launch_params(volume_args(volume), tf_args(tf), c, job.march)
    if hardware:
        fmt = g.texture_format(dtype_name)[0]
        tex_dtype = cm.texture_dtype(data.dtype)
        if tex_dtype == np.uint16 and fmt == "r32float":
            tex_dtype = np.dtype(np.float32)
        if method == "bricked":
            host_voxels = cm.pack_atlas(data, work.launch, work.atlas_shape, tex_dtype)
            out["pool_bytes"] = int(host_voxels.nbytes)
        else:
            host_voxels = data.astype(tex_dtype, copy=False)
    elif method == "bricked":
        pool = _core.pack_pool(volume_args(volume), work.prepared, work.apron).view(data.dtype)
        host_voxels = wc.pack_voxels(pool)
        out["pool_bytes"] = int(pool.nbytes)
    else:
        host_voxels = wc.pack_voxels(data)
    out["t_pack"] = time.perf_counter() - th

    t0 = time.perf_counter()
    common = {
        0: g.buffer(params, "launch parameters", uniform=True),
        1: g.buffer(np.ascontiguousarray(tf.table, np.float32), "transfer function"),
        4: g.zeros(4 * 256, "sample counters"),
    }
    if hardware:
        common[15], common[16] = g.texture(host_voxels, fmt)
    else:
        common[2] = g.buffer(host_voxels, "brick pool" if method == "bricked" else "volume")
    if method == "octree":
        common[5] = g.buffer(wc.pack_voxels(np.asarray(work.octree["empty"], np.uint8)), "octree")
        rec = cm.records(work.octree["record"], cm.OCTREE_PARAMS).copy()
        levels = int(rec["levels"][0])
        rec["offset"][0, levels:] = 0  # the levels past the octree's are not written
        rec["dims"][0, levels:] = 0
        common[6] = g.buffer(low_words(rec, "offset").tobytes(), "octree record")
    elif method == "bricked":
        common[7] = g.buffer(low_words(work.launch.bricks, "pool_offset").tobytes(), "bricks")
        leaves = work.leaf_empty if work.leaf else np.zeros(4, np.uint8)
        common[13] = g.buffer(wc.pack_voxels(np.asarray(leaves, np.uint8)), "leaf flags")
    g.wait()
    out["t_upload"] = time.perf_counter() - t0
    out["t_download"] = 0.0

    host = np.empty((views, H, W, 4), np.float32)
    timer = _Timer()
    for v0, v1 in batches:
        t1 = time.perf_counter()
        image = g.zeros((v1 - v0) * H * W * 16, "light field")
        if method == "bricked":
            _bricked_batch(g, work, job, common, image, v0, v1, timer, out, t1)
        else:
            pipe = g.pipeline(dtype_name, shading, f"lfdvr_{method}", hardware)
            wave = np.zeros(WAVE_BYTES // 4, np.uint32)
            wave[10] = v0
            binds = {k: common[k] for k in g.bindings(method, hardware)} | {3: image}
            group0 = g.bind_group(pipe, 0, binds)
            group1 = g.bind_group(pipe, 1, {0: g.buffer(wave, "wave record", uniform=True)})
            out["t_upload"] += time.perf_counter() - t1
            grid = (_ceil(W, 8), _ceil(H, 8), v1 - v0)
            timer.add("t_render", g.run_pass(pipe, {0: group0, 1: group1}, [(grid, {})]))
        t2 = time.perf_counter()
        host[v0:v1] = g.read(image, np.float32)[: (v1 - v0) * H * W * 4].reshape(v1 - v0, H, W, 4)
        out["t_download"] += time.perf_counter() - t2
    t3 = time.perf_counter()
    out["samples"] = int(g.read(common[4], np.uint32).astype(np.uint64).sum())
    out["t_download"] += time.perf_counter() - t3
    out["t_transfer"] = out["t_pack"] + out["t_upload"]
    out.update(timer.stats())
    return host.reshape(c.nv, c.nu, H, W, 4), out


def _bricked_batch(g, work, job, common, image, v0, v1, timer, out, t1):
    """One batch of the brick-major render: its waves, then its compositing."""
    c = job.camera
    dtype_name, shading = job.volume.data.dtype.name, bool(job.march.shading)
    hardware = work.sampling == "hardware"
    L = batch_launch(work.launch, v0, v1)
    waves = work.waves if L is work.launch else cm.make_waves(L, cuda.wave_mode())
    has_ended = float(job.march.ert) < 1.0
    pixels = (v1 - v0) * c.width * c.height
    binds = dict(common)
    binds[8] = g.buffer(L.entries.tobytes(), "entry records")
    binds[9] = g.buffer(u32(L.pixel_start, "pixels of a render"), "pixel prefix sums")
    binds[10] = g.buffer(low_words(L.buffers, "offset").tobytes(), "sub-buffer records")
    u32(np.array([L.sub_buffer_floats]), "sub-buffer floats")
    binds[11] = g.zeros(4 * max(L.sub_buffer_floats, 4), "sub-buffers")
    binds[12] = (
        g.buffer(np.full(pixels, 0xFFFFFFFF, np.uint32), "early-termination map")
        if has_ended
        else g.zeros(16, "early-termination map")
    )
    vbo = g.buffer(u32(L.view_buffer_offset, "sub-buffers"), "view offsets")
    maxg = g.limits["max-compute-workgroups-per-dimension"]
    records = np.zeros((max(len(waves), 1), WAVE_STRIDE // 4), np.uint32)
    grids = []
    lnx, lny, lnz = work.leaf_dims
    for i, (e0, e1, npix) in enumerate(waves):
        groups = _ceil(npix, WORKGROUP)
        gx = min(groups, maxg)
        gy = _ceil(groups, gx)
        if gy > maxg:
            raise MemoryError(f"WebGPU render: a wave of {npix} pixels exceeds the dispatch grid")
        row = gx * WORKGROUP
        record = (
            e0,
            e1,
            int(L.pixel_start[e0]),
            npix,
            row,
            work.leaf,
            lnx,
            lny,
            lnz,
            has_ended,
            v0,
        )
        records[i, : len(record)] = record
        grids.append((gx, gy))
    wave_buf = g.buffer(records, "wave records", uniform=True)
    pipe = g.pipeline(dtype_name, shading, "lfdvr_bricked", hardware)
    comp = g.pipeline(dtype_name, shading, "lfdvr_composite", hardware)
    group0 = g.bind_group(pipe, 0, {k: binds[k] for k in g.bindings("bricked", hardware)})
    wave_groups = [
        g.bind_group(
            pipe, 1, {0: {"buffer": wave_buf, "offset": i * WAVE_STRIDE, "size": WAVE_BYTES}}
        )
        for i in range(len(waves))
    ]
    comp_group = g.bind_group(
        comp, 0, {0: binds[0], 3: image, 10: binds[10], 11: binds[11], 14: vbo}
    )
    g.wait()
    out["t_upload"] += time.perf_counter() - t1
    dispatches = [((gx, gy, 1), {1: wg}) for wg, (gx, gy) in zip(wave_groups, grids)]
    timer.add("t_render", g.run_pass(pipe, {0: group0}, dispatches))
    grid = (_ceil(c.width, 8), _ceil(c.height, 8), v1 - v0)
    timer.add("t_composite", g.run_pass(comp, {0: comp_group}, [(grid, {})]))
