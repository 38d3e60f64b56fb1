"""The WebGPU backend: the paper's GPU pipeline in WGSL through wgpu (WebGPU for Python
over wgpu-native), on whatever GPU the machine has (Vulkan, Metal, Direct3D 12), or on a
software Vulkan device such as Mesa's lavapipe.

It shares the CUDA backend's host half (`cuda.host_work`: the CPU's plan, the launch
records, the launch waves, the leaf flags, the octree) and renders what CUDA renders:
naive and octree ray casters (an invocation per pixel, the views along the dispatch's
z), and the brick-major pipeline (the brick pool upload, one dispatch per wave of
bricks in render order into the sub-buffers, with leaf skipping and the ERT map, then
tile compositing). The kernels are the WGSL twins of the C++ headers
(lfdvr/kernels/*.wgsl, put together by webgpu_compile.py).

Adapters: ``LFDVR_WEBGPU_ADAPTER`` (or `adapter=` of `WebGpuBackend.device`) picks one by
``hardware``, ``software`` or a part of its name. `backend="webgpu"` takes a hardware
adapter where there is one, else a software one; `backend="auto"` takes only hardware
(see lfdvr.backends.select). Sampling is "software" (the CPU's trilinear formula on
voxels in storage buffers). See docs/webgpu.md.
"""

from __future__ import annotations

import os
import time

import numpy as np

from .. import _core
from .._params import volume_args
from . import cpu as cpu_backend
from . import cuda
from . import webgpu_compile as wc
from ._base import Backend

ADAPTER_ENV = "LFDVR_WEBGPU_ADAPTER"
SOFTWARE_TYPES = ("CPU",)  # adapter_type of software devices (lavapipe, SwiftShader, WARP)
MAX_VIEWS = 65535  # the ray casters' and the compositor's dispatch z
MIN_BYTES = 512  # the smallest buffer: more than the largest record (OctreeParams)
WAVE_STRIDE = 256  # bytes between the waves' uniform records (offset alignment)

#: The bindings of group 0 each kernel reads (webgpu_entry.wgsl); group 1 is the wave.
BINDINGS = {
    "lfdvr_naive": (0, 1, 2, 3, 4),
    "lfdvr_octree": (0, 1, 2, 3, 4, 5, 6),
    "lfdvr_bricked": (0, 1, 2, 4, 7, 8, 9, 10, 11, 12, 13),
    "lfdvr_composite": (0, 3, 10, 11, 14),
}
STORAGE_BINDINGS_NEEDED = 10  # the bricked kernel's storage buffers

_STATE: dict = {}


# ------------------------------------------------------------------ adapters
def _wgpu():
    import wgpu

    return wgpu


def adapters() -> list:
    """Every compute-capable adapter wgpu finds (OpenGL ones left out), best first."""
    if "adapters" not in _STATE:
        try:
            found = _wgpu().gpu.enumerate_adapters_sync()
        except ImportError:
            found = []
        rank = {"DiscreteGPU": 0, "IntegratedGPU": 1, "VirtualGPU": 2, "Unknown": 3, "CPU": 4}
        found = [a for a in found if a.info.get("backend_type") != "OpenGL"]
        found.sort(key=lambda a: rank.get(a.info.get("adapter_type"), 3))
        _STATE["adapters"] = found
    return _STATE["adapters"]


def is_software(adapter) -> bool:
    return adapter.info.get("adapter_type") in SOFTWARE_TYPES


def describe_adapter(adapter) -> str:
    i = adapter.info
    kind = "software" if is_software(adapter) else "hardware"
    name = i.get("device") or i.get("vendor")
    return f"{name} ({i.get('backend_type')}, {i.get('adapter_type')}, {kind})"


def choose_adapter(spec: str | None = None, hardware_only: bool = False):
    """The adapter `spec` names ("hardware", "software", or part of its name; None:
    $LFDVR_WEBGPU_ADAPTER, else the best hardware adapter, else a software one unless
    `hardware_only`), or None with the reason in `choice_reason(...)`."""
    return _choose(spec, hardware_only)[0]


def _choose(spec, hardware_only):
    try:
        _wgpu()
    except ImportError:
        return None, "the wgpu package is not installed (pip install lfdvr[webgpu])"
    except Exception as exc:  # noqa: BLE001 - a broken wgpu-native library
        return None, f"wgpu failed to load ({type(exc).__name__}: {exc})"
    found = adapters()
    if not found:
        return None, "wgpu finds no Vulkan, Metal or Direct3D 12 adapter"
    if spec is None:
        spec = os.environ.get(ADAPTER_ENV) or None
    hw = [a for a in found if not is_software(a)]
    sw = [a for a in found if is_software(a)]
    if spec is None:
        if hw:
            return hw[0], ""
        if hardware_only:
            return None, "only software adapters (" + ", ".join(map(describe_adapter, sw)) + ")"
        return sw[0], ""
    key = str(spec).strip().lower()
    if key == "hardware":
        return (hw[0], "") if hw else (None, "no hardware adapter")
    if key == "software":
        return (sw[0], "") if sw else (None, "no software adapter")
    named = [a for a in found if key in describe_adapter(a).lower()]
    if named:
        return named[0], ""
    names = "; ".join(map(describe_adapter, found))
    return None, f"no adapter matches {ADAPTER_ENV}={spec!r} (found: {names})"


def report() -> list[str]:
    """Lines for `lfdvr info`: every adapter with its limits, and which one each choice takes."""
    adapter, why = _choose(None, False)
    if adapter is None:
        return [f"webgpu backend: unavailable ({why})"]
    lines = ["webgpu backend: adapters (best first)"]
    for a in adapters():
        lim = a.limits
        lines.append(
            f"  {describe_adapter(a)}: storage binding "
            f"{lim['max-storage-buffer-binding-size'] / 2**20:.0f} MiB, buffer "
            f"{lim['max-buffer-size'] / 2**20:.0f} MiB, "
            f"{lim['max-storage-buffers-per-shader-stage']}"
            f" storage buffers per stage, {lim['max-compute-workgroups-per-dimension']} workgroups "
            f"per dimension"
        )
    lines.append(f"  backend='webgpu' takes {describe_adapter(adapter)}")
    hw, hw_why = _choose(None, True)
    lines.append(
        f"  backend='auto' takes {'it' if hw is adapter else describe_adapter(hw)} where no CUDA "
        "device works"
        if hw is not None
        else f"  backend='auto' takes none of them ({hw_why}: a software adapter only when asked)"
    )
    return lines


def unavailable_reason(hardware_only: bool = False) -> str:
    """Why the backend cannot run here ('' when it can)."""
    return _choose(None, hardware_only)[1]


# -------------------------------------------------------------------- device
class Gpu:
    """One adapter's device, its limits and compiled pipelines (one per variant and kernel)."""

    def __init__(self, adapter):
        wgpu = _wgpu()
        self.wgpu, self.adapter = wgpu, adapter
        lim = adapter.limits
        want = (
            "max-storage-buffer-binding-size",
            "max-buffer-size",
            "max-storage-buffers-per-shader-stage",
            "max-compute-workgroups-per-dimension",
        )
        if lim["max-storage-buffers-per-shader-stage"] < STORAGE_BINDINGS_NEEDED:
            have = lim["max-storage-buffers-per-shader-stage"]
            raise RuntimeError(
                f"{describe_adapter(adapter)} binds {have} storage buffers per shader stage; "
                f"the brick kernel needs {STORAGE_BINDINGS_NEEDED}"
            )
        self.timestamps = "timestamp-query" in adapter.features
        features = ["timestamp-query"] if self.timestamps else []
        self.device = adapter.request_device_sync(
            required_limits={k: lim[k] for k in want}, required_features=features
        )
        self.limits = {k: int(self.device.limits[k]) for k in want}
        self.name = describe_adapter(adapter)
        self.pipelines: dict = {}

    def pipeline(self, dtype_name: str, shading: bool, entry: str):
        key = (dtype_name, bool(shading), entry)
        if key not in self.pipelines:
            mod = self.module(dtype_name, shading)
            self.pipelines[key] = self.device.create_compute_pipeline(
                layout="auto", compute={"module": mod, "entry_point": entry}
            )
        return self.pipelines[key]

    def module(self, dtype_name: str, shading: bool):
        key = ("module", dtype_name, bool(shading))
        if key not in self.pipelines:
            src = wc.module_source(dtype_name, bool(shading))
            self.pipelines[key] = self.device.create_shader_module(code=src)
        return self.pipelines[key]

    def buffer(self, data: np.ndarray | bytes, name: str, writable: bool = False, uniform=False):
        """A device buffer holding `data`, checked against the limits; at least MIN_BYTES
        (an empty array of records still binds one record's size)."""
        raw = data.tobytes() if isinstance(data, np.ndarray) else bytes(data)
        if len(raw) < MIN_BYTES:
            raw = raw + bytes(MIN_BYTES - len(raw))
        raw = raw + bytes(-len(raw) % 4)
        self.check_size(len(raw), name)
        u = self.wgpu.BufferUsage
        usage = (u.UNIFORM if uniform else u.STORAGE) | u.COPY_DST | u.COPY_SRC
        return self.device.create_buffer_with_data(data=raw, usage=usage)

    def zeros(self, nbytes: int, name: str):
        nbytes = max(MIN_BYTES, -(-int(nbytes) // 4) * 4)
        self.check_size(nbytes, name)
        u = self.wgpu.BufferUsage
        return self.device.create_buffer(size=nbytes, usage=u.STORAGE | u.COPY_DST | u.COPY_SRC)

    def check_size(self, nbytes: int, name: str):
        cap = min(self.limits["max-storage-buffer-binding-size"], self.limits["max-buffer-size"])
        if nbytes > cap:
            raise MemoryError(
                f"WebGPU render: the {name} needs {nbytes / 2**20:.1f} MiB in one buffer, but "
                f"{self.name} binds at most {cap / 2**20:.1f} MiB; use fewer views or pixels, "
                "a smaller volume, or backend='cpu'"
            )

    def bind_group(self, pipeline, group: int, buffers: dict):
        layout = pipeline.get_bind_group_layout(group)
        entries = [
            {"binding": b, "resource": r if isinstance(r, dict) else {"buffer": r}}
            for b, r in buffers.items()
        ]
        return self.device.create_bind_group(layout=layout, entries=entries)

    def run_pass(self, pipeline, groups: dict, dispatches) -> tuple[float, float | None]:
        """One compute pass: `groups` (index -> bind group) set, then each dispatch as
        (workgroups, {index: bind group} set before it). Returns (host seconds, device
        seconds from timestamp queries or None where the adapter has none)."""
        wgpu = self.wgpu
        encoder = self.device.create_command_encoder()
        kw, qs = {}, None
        if self.timestamps:
            qs = self.device.create_query_set(type="timestamp", count=2)
            kw["timestamp_writes"] = {
                "query_set": qs,
                "beginning_of_pass_write_index": 0,
                "end_of_pass_write_index": 1,
            }
        p = encoder.begin_compute_pass(**kw)
        p.set_pipeline(pipeline)
        for index, group in groups.items():
            p.set_bind_group(index, group)
        for grid, extra in dispatches:
            for index, group in extra.items():
                p.set_bind_group(index, group)
            p.dispatch_workgroups(*grid)
        p.end()
        if qs is not None:
            u = wgpu.BufferUsage
            stamps = self.device.create_buffer(size=16, usage=u.QUERY_RESOLVE | u.COPY_SRC)
            encoder.resolve_query_set(qs, 0, 2, stamps, 0)
        t0 = time.perf_counter()
        self.device.queue.submit([encoder.finish()])
        self.wait()
        host = time.perf_counter() - t0
        if qs is None:
            return host, None
        a, b = (int(v) for v in self.read(stamps, np.uint64))
        return host, (b - a) / 1e9 if b >= a else None

    def wait(self):
        self.device.queue.on_submitted_work_done_sync()

    def read(self, buf, dtype) -> np.ndarray:
        return np.frombuffer(self.device.queue.read_buffer(buf), dtype).copy()


def gpu(spec: str | None = None, hardware_only: bool = False) -> Gpu:
    """The device of the adapter `spec` picks (created once per adapter)."""
    adapter, why = _choose(spec, hardware_only)
    if adapter is None:
        raise RuntimeError(f"backend='webgpu' is not available: {why}")
    key = describe_adapter(adapter)
    devices = _STATE.setdefault("devices", {})
    if key not in devices:
        devices[key] = Gpu(adapter)
    return devices[key]


# ------------------------------------------------------------------- execute
def _ceil(a: int, b: int) -> int:
    return -(-a // b)


def _low_words(arr: np.ndarray, *names: str) -> np.ndarray:
    """Checks that the 64-bit fields `names` of a record array fit 32 bits (the kernels
    read their low word)."""
    for n in names:
        if arr.size and (int(arr[n].max()) >= 2**32 or int(arr[n].min()) < 0):
            raise MemoryError(f"WebGPU render: {n} past 2^32 (the kernels index in 32 bits)")
    return arr


def _u32(values: np.ndarray, what: str) -> np.ndarray:
    v = np.asarray(values, np.int64)
    if v.size and int(v.max()) >= 2**32:
        raise MemoryError(f"WebGPU render: {what} past 2^32 (the kernels index in 32 bits)")
    return v.astype(np.uint32)


def execute(g: Gpu, work, job) -> tuple[np.ndarray, dict]:
    """The device half of one render (the plan in `work`, from cuda.host_work)."""
    method, volume, tf = work.method, job.volume, job.tf
    data = volume.data
    c = job.camera
    nu, nv, W, H = c.nu, c.nv, c.width, c.height
    views = nu * nv
    dtype_name, shading = data.dtype.name, bool(job.march.shading)
    lo, hi = tf.value_range
    out: dict = {}
    th = time.perf_counter()
    params = _core.launch_params(*volume_args(volume), tf.table, lo, hi, c, job.march)
    if method == "bricked":
        pool = _core.pack_pool(*volume_args(volume), work.prepared, work.apron).view(data.dtype)
        host_voxels = wc.pack_voxels(pool)
        out["pool_bytes"] = int(pool.nbytes)
    else:
        host_voxels = wc.pack_voxels(data)
    out["t_pack"] = time.perf_counter() - th

    t0 = time.perf_counter()
    P = g.buffer(params, "launch parameters", uniform=True)
    table = g.buffer(np.ascontiguousarray(tf.table, np.float32), "transfer function")
    voxels = g.buffer(host_voxels, "brick pool" if method == "bricked" else "volume")
    counters = g.zeros(4 * 256, "sample counters")
    image = g.zeros(views * H * W * 16, "light field")
    common = {0: P, 1: table, 2: voxels, 4: counters}
    timed: dict = {}
    if method in ("naive", "octree"):
        entry = f"lfdvr_{method}"
        binds = {**common, 3: image}
        if method == "octree":
            binds[5] = g.buffer(
                wc.pack_voxels(np.asarray(work.octree["empty"], np.uint8)), "octree"
            )
            rec = cuda.cm.records(work.octree["record"], cuda.cm.OCTREE_PARAMS).copy()
            levels = int(rec["levels"][0])
            rec["offset"][0, levels:] = 0  # the levels past the octree's are not written
            rec["dims"][0, levels:] = 0
            binds[6] = g.buffer(_low_words(rec, "offset").tobytes(), "octree record")
        pipe = g.pipeline(dtype_name, shading, entry)
        g.wait()
        out["t_upload"] = time.perf_counter() - t0
        grid = (_ceil(W, 8), _ceil(H, 8), views)
        timed["t_render"] = g.run_pass(pipe, {0: g.bind_group(pipe, 0, binds)}, [(grid, {})])
    else:
        L = work.launch
        bricks = g.buffer(_low_words(L.bricks, "pool_offset").tobytes(), "brick records")
        entries = g.buffer(L.entries.tobytes(), "entry records")
        pixel_start = g.buffer(_u32(L.pixel_start, "pixels of a render"), "pixel prefix sums")
        buffers = g.buffer(_low_words(L.buffers, "offset").tobytes(), "sub-buffer records")
        vbo = g.buffer(_u32(L.view_buffer_offset, "sub-buffers"), "view offsets")
        leaves = work.leaf_empty if work.leaf else np.zeros(4, np.uint8)
        leaf_flags = g.buffer(wc.pack_voxels(np.asarray(leaves, np.uint8)), "leaf flags")
        _u32(np.array([L.sub_buffer_floats]), "sub-buffer floats")
        sub = g.zeros(4 * max(L.sub_buffer_floats, 4), "sub-buffers")
        has_ended = float(job.march.ert) < 1.0
        ended = (
            g.buffer(np.full(views * H * W, 0xFFFFFFFF, np.uint32), "early-termination map")
            if has_ended
            else g.zeros(16, "early-termination map")
        )
        maxg = g.limits["max-compute-workgroups-per-dimension"]
        waves = np.zeros((max(len(work.waves), 1), WAVE_STRIDE // 4), np.uint32)
        grids = []
        lnx, lny, lnz = work.leaf_dims
        ps = L.pixel_start
        for i, (e0, e1, npix) in enumerate(work.waves):
            groups = _ceil(npix, 64)
            gx = min(groups, maxg)
            gy = _ceil(groups, gx)
            if gy > maxg:
                raise MemoryError(
                    f"WebGPU render: a wave of {npix} pixels exceeds the dispatch grid"
                )
            record = (e0, e1, int(ps[e0]), npix, gx * 64, work.leaf, lnx, lny, lnz, has_ended)
            waves[i, : len(record)] = record
            grids.append((gx, gy))
        wave_buf = g.buffer(waves, "wave records", uniform=True)
        pipe = g.pipeline(dtype_name, shading, "lfdvr_bricked")
        comp = g.pipeline(dtype_name, shading, "lfdvr_composite")
        group0 = g.bind_group(
            pipe,
            0,
            {
                **common,
                7: bricks,
                8: entries,
                9: pixel_start,
                10: buffers,
                11: sub,
                12: ended,
                13: leaf_flags,
            },
        )
        wave_groups = [
            g.bind_group(pipe, 1, {0: {"buffer": wave_buf, "offset": i * WAVE_STRIDE, "size": 48}})
            for i in range(len(work.waves))
        ]
        comp_group = g.bind_group(comp, 0, {0: P, 3: image, 10: buffers, 11: sub, 14: vbo})
        g.wait()
        out["t_upload"] = time.perf_counter() - t0
        dispatches = [((gx, gy, 1), {1: wg}) for wg, (gx, gy) in zip(wave_groups, grids)]
        timed["t_render"] = g.run_pass(pipe, {0: group0}, dispatches)
        grid = (_ceil(W, 8), _ceil(H, 8), views)
        timed["t_composite"] = g.run_pass(comp, {0: comp_group}, [(grid, {})])
    t3 = time.perf_counter()
    host = g.read(image, np.float32)[: views * H * W * 4].reshape(nv, nu, H, W, 4)
    n_samples = int(g.read(counters, np.uint32).astype(np.uint64).sum())
    out["t_download"] = time.perf_counter() - t3
    out["t_transfer"] = out["t_pack"] + out["t_upload"]
    out["samples"] = n_samples
    # Device times where the adapter has timestamp queries (as CUDA's events), else host
    # clocks around each stage's submission and completion.
    device_timed = all(dev is not None for _, dev in timed.values())
    for key, (host_s, dev_s) in timed.items():
        out[key] = dev_s if device_timed else host_s
        out[key + "_host"] = host_s
    out["timing"] = "timestamp queries" if device_timed else "host clocks"
    return host, out


class WebGpuBackend(Backend):
    name = "webgpu"
    sampling_modes = ("software",)

    def available(self) -> bool:
        return not unavailable_reason()

    def unavailable_reason(self) -> str:
        return unavailable_reason()

    def sampling_mode(self, value=None) -> str:
        if value in (None, "software"):
            return "software"
        if value == "hardware":
            raise ValueError(
                "sampling='hardware' (3D texture filtering) is not in the WebGPU backend yet; "
                "use sampling='software' or backend='cuda'"
            )
        raise ValueError(f"sampling must be None, 'software' or 'hardware', got {value!r}")

    def prepare(self, job):
        """The CPU half of the pipeline: a stream plans step t + 1 while step t renders."""
        return cpu_backend.CPU.prepare(job)

    def run(self, job, prepared=None, progress=None):
        self.sampling_mode(job.sampling)
        views = job.camera.nu * job.camera.nv
        if views > MAX_VIEWS:
            raise ValueError(f"the WebGPU backend renders at most {MAX_VIEWS} views, got {views}")
        g = gpu()
        work = cuda.host_work(job, prepared)
        for part, nbytes in work.needs.items():  # before any device work of this render
            g.check_size(nbytes, part)
        stats = work.stats
        stats.update(device=g.name, sampling="software")
        stats.pop("defines", None)
        t0 = time.perf_counter()
        entries = (
            ("lfdvr_bricked", "lfdvr_composite")
            if job.method == "bricked"
            else (f"lfdvr_{job.method}",)
        )
        for entry in entries:  # compiled once per process and variant
            g.pipeline(job.volume.data.dtype.name, bool(job.march.shading), entry)
        stats["t_compile"] = time.perf_counter() - t0
        images, extra = execute(g, work, job)
        stats.update(extra)
        return images, stats


WEBGPU = WebGpuBackend()
