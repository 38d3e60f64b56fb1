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

Adapters: ``LFDVR_WEBGPU_ADAPTER`` picks one by ``hardware``, ``software`` or a part of
its name. `backend="webgpu"` takes a hardware adapter where there is one, else a software
one; `backend="auto"` takes only hardware (see lfdvr.backends.select). Sampling is
"software" (the CPU's trilinear formula on voxels in storage buffers) or "hardware" (a
3D texture's linear filter). See docs/webgpu.md.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import sys
import tempfile
import time

import numpy as np

from . import cpu as cpu_backend
from . import cuda
from . import webgpu_compile as wc
from . import webgpu_launch as launch
from ._base import Backend

ADAPTER_ENV = "LFDVR_WEBGPU_ADAPTER"
SOFTWARE_TYPES = ("CPU",)  # adapter_type of software devices (lavapipe, SwiftShader, WARP)
MAX_VIEWS = 65535  # the ray casters' and the compositor's dispatch z
MIN_BYTES = 512  # the smallest buffer: more than the largest record (OctreeParams)

#: The bindings of group 0 each renderer's kernel reads besides the image (binding 3;
#: webgpu_entry.wgsl); group 1 is the wave record.
BINDINGS = {
    "naive": (0, 1, 2, 4),
    "octree": (0, 1, 2, 4, 5, 6),
    "bricked": (0, 1, 2, 4, 7, 8, 9, 10, 11, 12, 13),
}
TEXTURE_BINDINGS = (15, 16)  # hardware sampling: the texture and its sampler, for binding 2
#: Parts of a render that are split into batches of views rather than checked whole.
BATCHED = ("images", "sub-buffers")
STORAGE_BINDINGS_NEEDED = 10  # the bricked kernel's storage buffers

_STATE: dict = {}


# ------------------------------------------------------------------ adapters
def _wgpu():
    import wgpu

    if "instance" not in _STATE:
        _STATE["instance"] = True
        try:  # Vulkan, Metal, D3D12 only: OpenGL's compute is partial, and probing it is slow
            from wgpu.backends.wgpu_native.extras import set_instance_extras

            set_instance_extras(backends=["Primary"])
        except Exception:  # noqa: BLE001 - another wgpu build: its default instance then
            pass
    return wgpu


@contextlib.contextmanager
def _driver_messages():
    """Drivers print to the process's stderr (fd 2) while adapters are probed; Mesa's note
    that XDG_RUNTIME_DIR is unset (it concerns windows, not compute) is dropped, anything
    else is passed on."""
    try:
        saved = os.dup(2)
    except OSError:
        yield
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            for line in tmp.read().decode(errors="replace").splitlines():
                if "XDG_RUNTIME_DIR" not in line:
                    print(line, file=sys.stderr)


def adapters() -> list:
    """Every compute-capable adapter wgpu finds (OpenGL ones left out), best first."""
    if "adapters" not in _STATE:
        try:
            wgpu = _wgpu()
            with _driver_messages():
                found = wgpu.gpu.enumerate_adapters_sync()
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
    `hardware_only`), or None (`unavailable_reason` says why)."""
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
            "max-texture-dimension-3d",
        )
        if lim["max-storage-buffers-per-shader-stage"] < STORAGE_BINDINGS_NEEDED:
            have = lim["max-storage-buffers-per-shader-stage"]
            raise RuntimeError(
                f"{describe_adapter(adapter)} binds {have} storage buffers per shader stage; "
                f"the brick kernel needs {STORAGE_BINDINGS_NEEDED}"
            )
        self.timestamps = "timestamp-query" in adapter.features
        # Hardware sampling of float volumes filters r32float textures; uint16 volumes use
        # 16-bit normalised texels where the adapter has them.
        optional = ("timestamp-query", "float32-filterable", "texture-format16bit-norm")
        features = [f for f in optional if f in adapter.features]
        self.features = set(features)
        with _driver_messages():
            self.device = adapter.request_device_sync(
                required_limits={k: lim[k] for k in want}, required_features=features
            )
        self.limits = {k: int(self.device.limits[k]) for k in want}
        self.name = describe_adapter(adapter)
        self.pipelines: dict = {}

    def pipeline(self, dtype_name: str, shading: bool, entry: str, hardware: bool = False):
        key = (dtype_name, bool(shading), bool(hardware), entry)
        if key not in self.pipelines:
            mod = self.module(dtype_name, shading, hardware)
            self.pipelines[key] = self.device.create_compute_pipeline(
                layout="auto", compute={"module": mod, "entry_point": entry}
            )
        return self.pipelines[key]

    def module(self, dtype_name: str, shading: bool, hardware: bool = False):
        key = ("module", dtype_name, bool(shading), bool(hardware))
        if key not in self.pipelines:
            scale = self.texture_format(dtype_name)[1] if hardware else 1.0
            src = wc.module_source(dtype_name, bool(shading), bool(hardware), scale)
            self.pipelines[key] = self.device.create_shader_module(code=src)
        return self.pipelines[key]

    def texture_format(self, dtype_name: str) -> tuple[str, float]:
        """The 3D texture format of hardware sampling for a voxel type, and its scale; a
        ValueError where this adapter cannot filter it."""
        fmt = wc.texture_format(dtype_name, "texture-format16bit-norm" in self.features)
        if fmt[0] == "r32float" and "float32-filterable" not in self.features:
            raise ValueError(
                f"sampling='hardware' of {dtype_name} volumes needs filterable float32 "
                f"textures, which {self.name} does not have; use sampling='software'"
            )
        return fmt

    def texture(self, array: np.ndarray, fmt: str):
        """A 3D texture holding `array` (z, y, x) in format `fmt`, and its linear sampler."""
        u = self.wgpu.TextureUsage
        d, h, w = array.shape
        tex = self.device.create_texture(
            size=(w, h, d), dimension="3d", format=fmt, usage=u.TEXTURE_BINDING | u.COPY_DST
        )
        data = np.ascontiguousarray(array)
        self.device.queue.write_texture(
            {"texture": tex},
            data,
            {"offset": 0, "bytes_per_row": w * data.itemsize, "rows_per_image": h},
            (w, h, d),
        )
        sampler = self.device.create_sampler(
            mag_filter="linear",
            min_filter="linear",
            address_mode_u="clamp-to-edge",
            address_mode_v="clamp-to-edge",
            address_mode_w="clamp-to-edge",
        )
        return tex.create_view(), sampler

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

    def binding_cap(self) -> int:
        """The most bytes one buffer binding holds."""
        return min(self.limits["max-storage-buffer-binding-size"], self.limits["max-buffer-size"])

    def bindings(self, method: str, hardware: bool = False) -> tuple[int, ...]:
        b = BINDINGS[method]
        return tuple(k for k in b if k != 2) + TEXTURE_BINDINGS if hardware else b

    def check_size(self, nbytes: int, name: str):
        cap = self.binding_cap()
        if nbytes > cap:
            raise MemoryError(
                f"WebGPU render: the {name} needs {nbytes / 2**20:.1f} MiB in one buffer, but "
                f"{self.name} binds at most {cap / 2**20:.1f} MiB; use fewer views or pixels, "
                "a smaller volume, or backend='cpu'"
            )

    def bind_group(self, pipeline, group: int, buffers: dict):
        layout = pipeline.get_bind_group_layout(group)
        buffer_type = self.wgpu.GPUBuffer
        entries = [
            {"binding": b, "resource": {"buffer": r} if isinstance(r, buffer_type) else r}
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


class WebGpuBackend(Backend):
    name = "webgpu"
    sampling_modes = ("software", "hardware")

    def available(self) -> bool:
        return not unavailable_reason()

    def unavailable_reason(self) -> str:
        return unavailable_reason()

    def sampling_mode(self, value=None) -> str:
        """ "software" (default: the CPU's formula) or "hardware" (3D texture filtering)."""
        if value is None:
            return "software"
        if value in self.sampling_modes:
            return value
        raise ValueError(f"sampling must be None, 'software' or 'hardware', got {value!r}")

    def default_brick_size(self, volume) -> int:
        """64 cells, or the largest power of two the volume's longest axis holds: each wave of
        bricks is a dispatch and compositing walks every sub-buffer of a view, so fewer,
        larger bricks than the CPU's cache rule gives (docs/webgpu.md, "Timing")."""
        longest = max(volume.dims) - 1
        size = 16
        while size < 64 and 2 * size <= longest:
            size *= 2
        return size

    def prepare(self, job):
        """The CPU half of the pipeline: a stream plans step t + 1 while step t renders."""
        return cpu_backend.CPU.prepare(job)

    def run(self, job, prepared=None, progress=None):
        job = dataclasses.replace(job, sampling=self.sampling_mode(job.sampling))
        hardware = job.sampling == "hardware"
        views = job.camera.nu * job.camera.nv
        if views > MAX_VIEWS:
            raise ValueError(f"the WebGPU backend renders at most {MAX_VIEWS} views, got {views}")
        g = gpu()
        if hardware:
            g.texture_format(job.volume.data.dtype.name)  # one the adapter can filter
        work = cuda.host_work(job, prepared, g.limits["max-texture-dimension-3d"])
        # Before any device work of this render: what cannot be split must fit one binding;
        # the light field and sub-buffers go in batches of views (one view must fit).
        for part, nbytes in work.needs.items():
            if part not in BATCHED and "texture" not in part:  # textures: their own limits
                g.check_size(nbytes, part)
        launch.view_batches(work, job.camera, g.binding_cap())
        stats = work.stats
        stats.update(device=g.name, sampling=job.sampling)
        t0 = time.perf_counter()
        entries = (
            ("lfdvr_bricked", "lfdvr_composite")
            if job.method == "bricked"
            else (f"lfdvr_{job.method}",)
        )
        for entry in entries:  # compiled once per process and variant
            g.pipeline(job.volume.data.dtype.name, bool(job.march.shading), entry, hardware)
        stats["t_compile"] = time.perf_counter() - t0
        images, extra = launch.execute(g, work, job)
        stats.update(extra)
        return images, stats


WEBGPU = WebGpuBackend()
