"""The CUDA backend: CuPy + NVRTC over the shared kernel headers.

`CUDA.run(job, prepared)` mirrors the CPU backend: naive and octree ray casters
(a thread per pixel) and the brick-major pipeline (CPU plan, brick pool upload,
one launch per brick or per wave of bricks with disjoint sub-buffer pixels, in
render order on one stream, then tile compositing). Device stages are timed with CUDA events.

Everything up to the first device allocation (planning, launch records, the
memory check) is `host_work`, which needs no GPU and is tested everywhere.

Sampling (`lfdvr.render(..., sampling=...)`): "software" (default) is the
CPU's trilinear formula on voxels in global memory; "hardware" reads a 3D
texture with linear filtering (9-bit weights), a looser, documented
tolerance. ``LFDVR_CUDA_SAMPLING`` supplies the mode when the argument is
None. ``LFDVR_CUDA_WAVES`` = ``overlap`` (default) or ``brick`` picks the
launch grouping of the bricked renderer. See docs/cuda.md.
"""

from __future__ import annotations

import dataclasses
import os
import time

import numpy as np

from .. import _core
from .._params import brick_grid, tf_args, volume_args
from . import cpu as cpu_backend
from . import cuda_compile as cc
from . import cuda_memory as cm
from ._base import Backend

SAMPLING_ENV = "LFDVR_CUDA_SAMPLING"
WAVES_ENV = "LFDVR_CUDA_WAVES"
SAMPLING_MODES = ("software", "hardware")
MAX_VIEWS = 65535  # gridDim.z of the ray casters and the compositor

_STATE: dict = {}


def sampling_mode(value: str | None = None) -> str:
    """The sampling mode: `value`, else $LFDVR_CUDA_SAMPLING, else "software"."""
    if value is None:
        value = os.environ.get(SAMPLING_ENV) or "software"
        where = SAMPLING_ENV
    else:
        where = "sampling"
    if not isinstance(value, str) or value.strip().lower() not in SAMPLING_MODES:
        raise ValueError(f"{where} must be 'software' or 'hardware', got {value!r}")
    return value.strip().lower()


def wave_mode(value: str | None = None) -> str:
    value = os.environ.get(WAVES_ENV, "overlap") if value is None else value
    value = value.strip().lower()
    if value not in ("overlap", "brick"):
        raise ValueError(f"{WAVES_ENV} must be 'overlap' or 'brick', got {value!r}")
    return value


def _probe() -> str | None:
    """None when a CUDA device works through CuPy and NVRTC is found, else why not."""
    try:
        import cupy
    except ImportError:
        return "CuPy is not installed (pip install lfdvr[cuda12] or lfdvr[cuda13])"
    except Exception as exc:  # noqa: BLE001 - a broken CuPy install
        return f"CuPy failed to import ({type(exc).__name__}: {exc})"
    try:
        if cupy.cuda.runtime.getDeviceCount() < 1:
            return "no CUDA device found"
        x = cupy.arange(4, dtype=cupy.float32)
        if float((x * 2).sum()) != 12.0:
            return "the CUDA device returned a wrong result"
    except Exception as exc:  # noqa: BLE001 - any driver error means no device
        return f"no usable CUDA device ({type(exc).__name__}: {exc})"
    if cc.find_libnvrtc() is None:
        return f"libnvrtc not found (pip install nvidia-cuda-nvrtc-cu12, or set {cc.LIBNVRTC_ENV})"
    return None


def unavailable_reason() -> str:
    """Why the backend cannot run here ('' when it can); probed once per process."""
    if "reason" not in _STATE:
        _STATE["reason"] = _probe()
    return _STATE["reason"] or ""


def available() -> bool:
    return not unavailable_reason()


def device_info() -> dict | None:
    """The current device's name, compute capability ("cc"), 3D texture limit, memory and L2
    bytes (for `lfdvr info` and the benchmarks' machine info); None where no device works."""
    if not available():
        return None
    import cupy as cp

    return _device_info(cp)


def describe() -> str:
    """One line about the device (for `lfdvr info`)."""
    import cupy as cp

    info = _device_info(cp)
    lib = cc.nvrtc()
    return (
        f"{info['name']} (compute capability {info['cc']}, {info['memory'] / 1024**3:.0f} GiB, "
        f"L2 {info['l2'] / 1024**2:.0f} MiB), CuPy {cp.__version__}, NVRTC "
        "%d.%d" % lib.version()
    )


# ------------------------------------------------------------ host half
@dataclasses.dataclass
class HostWork:
    """What one render needs on the device, worked out before any allocation."""

    method: str
    sampling: str
    defines: tuple[str, ...]
    needs: dict  # bytes per device allocation (cuda_memory.memory_needs)
    stats: dict  # CPU stages and counts, the CPU backend's keys
    launch: cm.Launch | None = None  # bricked: the launch records
    waves: list | None = None  # bricked: (entry begin, end, pixels) per launch
    leaf_empty: np.ndarray | None = None  # bricked: flags of the in-brick skipping
    leaf: int = 0
    leaf_dims: tuple = (0, 0, 0)
    atlas_shape: tuple | None = None  # bricked + hardware: the texture atlas
    octree: dict | None = None  # octree: _core.octree(...)
    prepared: object = None  # bricked: the CPU's plan (a _core.PreparedBricks)
    apron: int = 0  # bricked: voxels around each pooled brick (1 when shaded)


def _base_stats(sampling: str) -> dict:
    stats = {
        k: 0.0
        for k in (
            "t_ess",
            "t_order",
            "t_lists",
            "t_minimise",
            "t_transfer",
            "t_render",
            "t_composite",
        )
    }
    stats.update(
        samples=0,
        bricks=0,
        nonempty_bricks=0,
        sub_buffers=0,
        sub_buffer_bytes=0,
        pool_bytes=0,
        octree_nodes=0,
        empty_nodes=0,
        sampling=sampling,
    )
    return stats


def _prepared_for(job, prepared):
    """The CPU backend's plan of the job (so the stage split t_ess, t_order, t_lists,
    t_minimise is the CPU's own), checked against the job's volume and brick size."""
    if prepared is None:
        return cpu_backend.CPU.prepare(job)
    nb = tuple(int(v) for v in prepared.brick_grid)
    expect = brick_grid(job.volume.dims, job.brick_size)
    if nb != expect:
        raise ValueError(
            f"the prepared plan has {nb} bricks, but this volume with brick size {job.brick_size} "
            f"has {expect}: it was made for another volume or brick size"
        )
    return prepared


def host_work(job, prepared=None, max_tex3d: int = 2048) -> HostWork:
    """Plans one render and sizes its device memory (no GPU needed)."""
    method, sampling = job.method, sampling_mode(job.sampling)
    hardware = sampling == "hardware"
    data = job.volume.data
    dims = tuple(int(d) for d in job.volume.dims)
    c = job.camera
    views = c.nu * c.nv
    if views > MAX_VIEWS:
        raise ValueError(f"the CUDA backend renders at most {MAX_VIEWS} views, got {views}")
    if hardware and method in ("naive", "octree") and max(dims) > max_tex3d:
        raise ValueError(
            f"volume {dims} exceeds the device's 3D texture limit of {max_tex3d} per axis; "
            "use sampling='software' or method='bricked'"
        )
    shading = bool(job.march.shading)
    defines = cc.variant_defines(data.dtype, shading, hardware)
    stats = _base_stats(sampling)
    work = HostWork(method, sampling, defines, {}, stats)
    t0 = time.perf_counter()
    if method == "naive":
        pass
    elif method == "octree":
        work.octree = _core.octree(volume_args(job.volume), tf_args(job.tf), job.octree_leaf)
        stats["octree_nodes"] = int(work.octree["empty"].size)
        stats["empty_nodes"] = int(work.octree["empty"].sum())
        stats["t_ess"] = time.perf_counter() - t0
    elif method == "bricked":
        work.prepared = _prepared_for(job, prepared)
        plan_stats = work.prepared.stats
        for k in (
            "t_ess",
            "t_order",
            "t_lists",
            "t_minimise",
            "bricks",
            "nonempty_bricks",
            "sub_buffers",
            "sub_buffer_bytes",
        ):
            stats[k] = plan_stats[k]
        t1 = time.perf_counter()
        work.apron = 1 if shading else 0
        work.launch = cm.launch_arrays(work.prepared, work.apron)
        work.waves = cm.make_waves(work.launch, wave_mode())
        leaf_empty = work.prepared.to_dict().get("leaf_empty") if job.leaf_size else None
        if leaf_empty is not None:
            flags = np.ascontiguousarray(leaf_empty, np.uint8)
            work.leaf_empty, work.leaf = flags, int(job.leaf_size)
            work.leaf_dims = (flags.shape[2], flags.shape[1], flags.shape[0])
        if hardware:
            work.atlas_shape = cm.atlas_layout(work.launch, max_tex3d)
        stats["t_launch_arrays"] = time.perf_counter() - t1
        stats["launches"] = len(work.waves)
    else:
        raise ValueError(f"unknown method {method!r}")
    stats["leaf_skip_device"] = work.leaf > 0
    work.needs = cm.memory_needs(
        method,
        dims,
        data.dtype,
        views,
        c.width,
        c.height,
        sampling,
        work.launch,
        work.atlas_shape,
        work.octree["empty"].size if work.octree is not None else 0,
        len(job.tf.table),
        work.leaf_empty.size if work.leaf_empty is not None else 0,
    )
    stats["device_bytes"] = int(sum(work.needs.values()))
    return work


# ---------------------------------------------------------- device half
def _texture(cp, array: np.ndarray, stream):
    """A 3D texture (linear filtering, clamp, unnormalised coordinates) holding `array`
    (z, y, x)."""
    from cupy.cuda import runtime as rt
    from cupy.cuda import texture as tx

    integer = array.dtype.kind == "u"
    kind = rt.cudaChannelFormatKindUnsigned if integer else rt.cudaChannelFormatKindFloat
    desc = tx.ChannelFormatDescriptor(8 * array.dtype.itemsize, 0, 0, 0, kind)
    d, h, w = array.shape
    carr = tx.CUDAarray(desc, w, h, d)
    carr.copy_from(np.ascontiguousarray(array), stream)
    res = tx.ResourceDescriptor(rt.cudaResourceTypeArray, cuArr=carr)
    # Integer texels come back as v / (2^bits - 1) (the kernel scales back): integer
    # formats filter only in the normalised-float read mode.
    read = rt.cudaReadModeNormalizedFloat if integer else rt.cudaReadModeElementType
    tdesc = tx.TextureDescriptor(
        (rt.cudaAddressModeClamp,) * 3, rt.cudaFilterModeLinear, read, normalizedCoords=0
    )
    return tx.TextureObject(res, tdesc), carr


class CupyDevice:
    """The device operations `execute` needs, on one CuPy stream, timed with CUDA events.

    tests/cuda_emu.py implements the same few methods over the serial host
    emulation of the kernels, so `execute` itself is tested without a GPU.
    """

    def __init__(self, cp, module):
        self.cp, self.module = cp, module
        self.stream = cp.cuda.Stream(non_blocking=True)
        self.marks: list = []
        self.keep: list = []  # textures and their arrays, alive until the stream is done
        self.kernels: dict = {}

    def upload(self, host: np.ndarray):
        """A device copy of `host` (records go as raw bytes: CuPy has no structured dtypes)."""
        host = np.ascontiguousarray(host)
        if host.dtype.names is not None or host.ndim == 0:
            host = np.frombuffer(host.tobytes(), np.uint8)
        if host.size == 0:
            host = np.zeros(8, np.uint8)  # a valid pointer for empty arrays
        dev = self.cp.empty(host.shape, host.dtype)
        dev.set(host, stream=self.stream)
        return dev

    def zeros(self, n: int, dtype):
        with self.stream:  # the memset must be ordered with our (non-blocking) stream
            return self.cp.zeros(n, dtype)

    def empty(self, n: int, dtype):
        return self.cp.empty(n, dtype)

    def texture(self, array: np.ndarray) -> np.uint64:
        obj, carr = _texture(self.cp, array, self.stream)
        self.keep += [obj, carr]
        return np.uint64(obj.ptr)

    def pointer(self, arr) -> int:
        return int(arr.data.ptr)

    def launch(self, name: str, grid, block, args):
        if name not in self.kernels:
            self.kernels[name] = self.module.get_function(name)
        with self.stream:  # RawKernel launches on the current stream
            self.kernels[name](tuple(grid), tuple(block), args)

    def mark(self, name: str):
        ev = self.cp.cuda.Event()
        ev.record(self.stream)
        self.marks.append((name, ev))

    def download(self, arr, out: np.ndarray):
        arr.get(stream=self.stream, out=out)

    def finish(self) -> dict[str, float]:
        """Waits for the stream; the durations between marks, in seconds, by the later mark's
        name."""
        self.stream.synchronize()
        out: dict[str, float] = {}
        for (_, a), (name, b) in zip(self.marks, self.marks[1:]):
            out[name] = out.get(name, 0.0) + self.cp.cuda.get_elapsed_time(a, b) / 1e3
        self.keep.clear()
        return out


def _ceil(a: int, b: int) -> int:
    return -(-a // b)


def execute(dev, work: HostWork, job) -> tuple[np.ndarray, dict]:
    """The device half of one render on `dev`: (images, stats additions)."""
    method, hardware, volume, tf = work.method, work.sampling == "hardware", job.volume, job.tf
    data = volume.data
    c = job.camera
    nu, nv, W, H = c.nu, c.nv, c.width, c.height
    views = nu * nv
    params = _core.launch_params(volume_args(volume), tf_args(tf), c, job.march)
    out: dict = {}
    # Host packing (the brick pool or atlas) before the first event: it is part
    # of the working-set transfer, as the CPU's pool copy is, timed on the host.
    th = time.perf_counter()
    host_voxels = data
    if method == "bricked":
        host_voxels = (
            cm.pack_atlas(data, work.launch, work.atlas_shape, cm.texture_dtype(data.dtype))
            if hardware
            else _core.pack_pool(volume_args(volume), work.prepared, work.apron).view(data.dtype)
        )
        out["pool_bytes"] = int(host_voxels.nbytes)
    elif hardware:
        host_voxels = data.astype(cm.texture_dtype(data.dtype), copy=False)
    out["t_pack"] = time.perf_counter() - th

    dev.mark("start")
    P = dev.upload(params)
    table = dev.upload(np.ascontiguousarray(tf.table, np.float32))
    samples = dev.zeros(1, np.uint64)
    dummy = dev.zeros(8, np.uint8)
    if hardware:
        tex, voxels = dev.texture(host_voxels), dummy
    else:
        tex, voxels = np.uint64(0), dev.upload(host_voxels)
    images = dev.empty(views * H * W * 4, np.float32)
    if method in ("naive", "octree"):
        grid, block = (_ceil(W, 16), _ceil(H, 16), views), (16, 16, 1)
        if method == "naive":
            dev.mark("t_upload")
            dev.launch("lfdvr_naive", grid, block, (P, table, voxels, tex, images, samples))
        else:
            flags = dev.upload(np.ascontiguousarray(work.octree["empty"], np.uint8))
            O = dev.upload(cm.octree_record(work.octree, dev.pointer(flags)))
            dev.mark("t_upload")
            dev.launch("lfdvr_octree", grid, block, (P, table, voxels, tex, O, images, samples))
        dev.mark("t_render")
    else:
        L = work.launch
        bricks, entries = dev.upload(L.bricks), dev.upload(L.entries)
        pixel_start, buffers = dev.upload(L.pixel_start), dev.upload(L.buffers)
        vbo = dev.upload(L.view_buffer_offset)
        leaves = dev.upload(work.leaf_empty) if work.leaf else dummy
        lnx, lny, lnz = (np.int32(v) for v in work.leaf_dims)
        sub = dev.zeros(
            max(L.sub_buffer_floats, 4), np.float32
        )  # transparent: bricks composite under
        # ERT across sub-buffers: per view pixel, the frontmost saturated sub-buffer
        # (all ones: none).
        ended = np.uint64(0)
        if float(job.march.ert) < 1.0:
            ended = dev.upload(np.full(views * H * W, 0xFFFFFFFF, np.uint32))
        dev.mark("t_upload")
        for e0, e1, npix in work.waves:
            dev.launch(
                "lfdvr_bricked",
                (_ceil(npix, 256),),
                (256,),
                (
                    P,
                    table,
                    voxels,
                    tex,
                    bricks,
                    entries,
                    pixel_start,
                    np.int64(e0),
                    np.int64(e1),
                    buffers,
                    sub,
                    ended,
                    leaves,
                    np.int32(work.leaf),
                    lnx,
                    lny,
                    lnz,
                    samples,
                ),
            )
        dev.mark("t_render")
        dev.launch(
            "lfdvr_composite",
            (_ceil(W, 16), _ceil(H, 16), views),
            (16, 16, 1),
            (buffers, vbo, sub, np.int32(W), np.int32(H), images),
        )
        dev.mark("t_composite")
    host = np.empty((nv, nu, H, W, 4), np.float32)
    dev.download(images, host.reshape(-1))
    n_samples = np.zeros(1, np.uint64)
    dev.download(samples, n_samples)
    dev.mark("t_download")
    out.update(dev.finish())
    out["t_transfer"] = out["t_pack"] + out["t_upload"]
    out["samples"] = int(n_samples[0])
    return host, out


def _device_info(cp) -> dict:
    dev = cp.cuda.Device()
    props = cp.cuda.runtime.getDeviceProperties(dev.id)
    name = props["name"]
    return {
        "name": name.decode() if isinstance(name, bytes) else str(name),
        "cc": dev.compute_capability,
        "max_tex3d": int(min(props.get("maxTexture3D", (2048,) * 3))),
        "memory": int(props.get("totalGlobalMem", 0)),
        "l2": int(props.get("l2CacheSize", 0)),
    }


def _free_bytes(cp) -> int:
    """Free device memory, counting what CuPy's pool holds but does not use."""
    free, _ = cp.cuda.runtime.memGetInfo()
    return int(free) + int(cp.get_default_memory_pool().free_bytes())


class CudaBackend(Backend):
    name = "cuda"
    sampling_modes = SAMPLING_MODES

    def available(self) -> bool:
        return available()

    def unavailable_reason(self) -> str:
        return unavailable_reason()

    def sampling_mode(self, value=None) -> str:
        return sampling_mode(value)

    def prepare(self, job):
        """The CPU half of the pipeline: a stream plans step t + 1 while the GPU renders step t."""
        return cpu_backend.CPU.prepare(job)

    def run(self, job, prepared=None, progress=None):
        # (progress: a GPU render is over in a blink; nothing to report meanwhile)
        reason = unavailable_reason()
        if reason:
            raise RuntimeError(f"backend='cuda' is not available: {reason}")
        import cupy as cp

        info = _device_info(cp)
        work = host_work(job, prepared, info["max_tex3d"])
        cm.check_fits(
            work.needs, _free_bytes(cp), job.method
        )  # before any allocation of this render
        stats = work.stats
        stats.update(
            device=info["name"], compute_capability=info["cc"], defines=" ".join(work.defines)
        )
        t0 = time.perf_counter()
        module, minfo = cc.cupy_module(work.defines)
        stats.update(
            t_compile=time.perf_counter() - t0, module_cached=minfo["cached"], arch=minfo["arch"]
        )
        images, extra = execute(CupyDevice(cp, module), work, job)
        stats.update(extra)
        return images, stats


CUDA = CudaBackend()
