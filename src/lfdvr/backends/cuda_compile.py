"""Kernel sources, variant defines, cache keys, and NVRTC through ctypes.

The CUDA backend compiles `kernels/cuda_entry.cu` (package data) at run time
with NVRTC, one module per variant (sample type x shading x sampling mode),
for the device's architecture, and caches the binary in memory and on disk
under a key of (kernel-source hash, defines, architecture, NVRTC version).

NVRTC is called directly through ctypes rather than through CuPy's
`RawModule(code=...)`: CuPy appends `-ftz=true` (flush denormals) to every
compile, while the software sampling path must round like the CPU build. The
same `Nvrtc` class runs the CI compile check on machines without a GPU or
driver (scripts/nvrtc_check.py, tests/test_nvrtc.py), so CI compiles exactly
the options the backend uses. CuPy only loads the finished cubin.

Nothing here needs a GPU except `cupy_module`.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import glob
import hashlib
import itertools
import os
import tempfile
from pathlib import Path

import numpy as np

KERNEL_DIR = Path(__file__).resolve().parent.parent / "kernels"
ENTRY = "cuda_entry.cu"
KERNELS = ("lfdvr_naive", "lfdvr_octree", "lfdvr_bricked", "lfdvr_composite")

#: numpy dtype name -> the LFDVR_SAMPLE_T spelling of kernels/device.h.
SAMPLE_TYPES = {
    "float32": "float",
    "uint8": "u8",
    "uint16": "u16",
    "int8": "i8",
    "int16": "i16",
    "float16": "Half",
}

#: Options of every compile. No FMA contraction and no flush-to-zero, IEEE
#: division and square root: the software path takes the CPU build's roundings
#: (g++ -ffp-contract=off). The kernel headers are found on the include path.
BASE_OPTIONS = ("--fmad=false", "--ftz=false", "--prec-div=true", "--prec-sqrt=true", "-std=c++17")

CACHE_ENV = "LFDVR_CUDA_CACHE"  # directory of the on-disk module cache ("" disables it)
LIBNVRTC_ENV = "LFDVR_LIBNVRTC"  # path of libnvrtc.so, overriding the search


# ------------------------------------------------------------ sources, keys
def kernel_sources(kernel_dir: Path = KERNEL_DIR) -> dict[str, str]:
    """Every kernel file (headers and .cu), by name."""
    files = sorted(list(kernel_dir.glob("*.h")) + list(kernel_dir.glob("*.cu")))
    return {f.name: f.read_text() for f in files}


def source_hash(sources: dict[str, str] | None = None) -> str:
    """Hash of all kernel files: a header change invalidates every cached module."""
    sources = kernel_sources() if sources is None else sources
    h = hashlib.sha256()
    for name in sorted(sources):
        h.update(name.encode() + b"\0" + sources[name].encode() + b"\0")
    return h.hexdigest()[:16]


def sample_type(dtype) -> str:
    name = np.dtype(dtype).name
    if name not in SAMPLE_TYPES:
        raise ValueError(f"volume dtype must be one of {sorted(SAMPLE_TYPES)}, got {name}")
    return SAMPLE_TYPES[name]


def variant_defines(dtype, shading: bool, texture: bool) -> tuple[str, ...]:
    """The -D options of one kernel variant."""
    return (
        f"-DLFDVR_SAMPLE_T={sample_type(dtype)}",
        f"-DLFDVR_SHADING={int(bool(shading))}",
        f"-DLFDVR_TEXTURE={int(bool(texture))}",
    )


def all_variants() -> list[tuple[str, bool, bool]]:
    """(dtype name, shading, texture) for every variant the backend can ask for."""
    return list(itertools.product(SAMPLE_TYPES, (False, True), (False, True)))


def compile_options(defines: tuple[str, ...], kernel_dir: Path = KERNEL_DIR) -> tuple[str, ...]:
    """Options of one variant, without the architecture."""
    return BASE_OPTIONS + (f"-I{kernel_dir}",) + tuple(defines)


def cache_key(
    defines: tuple[str, ...],
    arch: str,
    src_hash: str | None = None,
    nvrtc_version: tuple[int, int] = (0, 0),
) -> str:
    """Name of a compiled module: kernel sources + defines + target + compiler."""
    src_hash = source_hash() if src_hash is None else src_hash
    text = "\0".join((src_hash, *BASE_OPTIONS, *defines, arch, "{:d}.{:d}".format(*nvrtc_version)))
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def entry_source(kernel_dir: Path = KERNEL_DIR) -> str:
    return (kernel_dir / ENTRY).read_text()


# ---------------------------------------------------------- NVRTC via ctypes
class NvrtcError(RuntimeError):
    """A compile that NVRTC rejected; `.log` holds the compiler's log."""

    def __init__(self, message: str, log: str):
        super().__init__(f"{message}\n{log}")
        self.log = log


def _candidates() -> list[str]:
    """Places libnvrtc may be, best first (the first that loads wins)."""
    out = []
    if os.environ.get(LIBNVRTC_ENV):
        return [os.environ[LIBNVRTC_ENV]]
    try:  # what CuPy >= 14 itself loads
        from cuda import pathfinder

        out.append(pathfinder.load_nvidia_dynamic_lib("nvrtc").abs_path)
    except Exception:  # noqa: BLE001 - not installed, or finds nothing
        pass
    for mod in ("nvidia.cuda_nvrtc", "nvidia.cu13", "nvidia.cu12"):
        try:
            pkg = __import__(mod, fromlist=["__path__"])
        except ImportError:
            continue
        for base in pkg.__path__:
            hits = sorted(glob.glob(os.path.join(base, "lib", "libnvrtc.so*")))
            out += [h for h in hits if "builtins" not in h and ".alt." not in h]
    found = ctypes.util.find_library("nvrtc")
    if found:
        out.append(found)
    for home in (os.environ.get("CUDA_HOME"), os.environ.get("CUDA_PATH"), "/usr/local/cuda"):
        if home:
            out += sorted(glob.glob(os.path.join(home, "lib64", "libnvrtc.so*")))
    return [p for p in out if "builtins" not in p]


def find_libnvrtc() -> str | None:
    """libnvrtc.so: $LFDVR_LIBNVRTC, CuPy's (cuda-pathfinder), the nvidia-cuda-nvrtc wheels,
    the loader's path, then $CUDA_HOME/lib64."""
    for path in _candidates():
        try:
            ctypes.CDLL(path)
        except OSError:
            continue
        return path
    return None


class Nvrtc:
    """Minimal ctypes binding: compile a source to PTX or a cubin, or raise with the log."""

    def __init__(self, path: str | None = None):
        path = path or find_libnvrtc()
        if path is None:
            raise OSError(
                f"libnvrtc not found: pip install nvidia-cuda-nvrtc-cu12 (or set {LIBNVRTC_ENV})"
            )
        self.path = path
        self.lib = ctypes.CDLL(path)
        self.lib.nvrtcGetErrorString.restype = ctypes.c_char_p

    def _check(self, rc: int, what: str):
        if rc != 0:
            raise RuntimeError(f"{what} failed: {self.lib.nvrtcGetErrorString(rc).decode()}")

    def version(self) -> tuple[int, int]:
        a, b = ctypes.c_int(), ctypes.c_int()
        self._check(self.lib.nvrtcVersion(ctypes.byref(a), ctypes.byref(b)), "nvrtcVersion")
        return a.value, b.value

    def supported_archs(self) -> list[int]:
        """Compute capabilities this NVRTC can target (e.g. 80, 90)."""
        n = ctypes.c_int()
        self._check(
            self.lib.nvrtcGetNumSupportedArchs(ctypes.byref(n)), "nvrtcGetNumSupportedArchs"
        )
        arr = (ctypes.c_int * n.value)()
        self._check(self.lib.nvrtcGetSupportedArchs(arr), "nvrtcGetSupportedArchs")
        return list(arr)

    def compile(
        self, source: str, options, name: str = ENTRY, cubin: bool = False
    ) -> tuple[bytes, str]:
        """(PTX or cubin bytes, log); raises NvrtcError with the log when rejected."""
        lib = self.lib
        prog = ctypes.c_void_p()
        self._check(
            lib.nvrtcCreateProgram(
                ctypes.byref(prog), source.encode(), name.encode(), 0, None, None
            ),
            "nvrtcCreateProgram",
        )
        try:
            opts = [o.encode() for o in options]
            arr = (ctypes.c_char_p * len(opts))(*opts)
            rc = lib.nvrtcCompileProgram(prog, len(opts), arr)
            n = ctypes.c_size_t()
            lib.nvrtcGetProgramLogSize(prog, ctypes.byref(n))
            buf = ctypes.create_string_buffer(n.value)
            lib.nvrtcGetProgramLog(prog, buf)
            log = buf.value.decode(errors="replace")
            if rc != 0:
                raise NvrtcError(
                    f"NVRTC rejected {name} ({lib.nvrtcGetErrorString(rc).decode()})", log
                )
            get_size, get = (
                (lib.nvrtcGetCUBINSize, lib.nvrtcGetCUBIN)
                if cubin
                else (lib.nvrtcGetPTXSize, lib.nvrtcGetPTX)
            )
            self._check(get_size(prog, ctypes.byref(n)), "get size")
            out = ctypes.create_string_buffer(n.value)
            self._check(get(prog, out), "get output")
            return out.raw, log
        finally:
            lib.nvrtcDestroyProgram(ctypes.byref(prog))


def arch_option(arch: str, cubin: bool) -> str:
    """sm_90 or 90 -> a cubin target (sm_90) or PTX target (compute_90)."""
    num = str(arch).split("_")[-1]
    return f"--gpu-architecture={'sm' if cubin else 'compute'}_{num}"


def target_for(cc: int, supported: list[int]) -> tuple[str, bool]:
    """(architecture, cubin?) to compile for a device of compute capability `cc`.

    A cubin of the device's own capability when NVRTC knows it; else a cubin of
    the highest known capability of the same major (SASS runs on later minors);
    else PTX of the highest known one, which the driver compiles at load.
    """
    cc = int(cc)
    if cc in supported:
        return f"sm_{cc}", True
    older = [a for a in supported if a < cc]
    if not older:
        raise RuntimeError(
            f"NVRTC supports none of the archs up to compute capability {cc}: {supported}"
        )
    best = max(older)
    if best // 10 == cc // 10:
        return f"sm_{best}", True
    return f"compute_{best}", False


def parse_resources(log: str) -> dict[str, dict[str, int]]:
    """Registers, spill bytes and stack frame per kernel from a `--ptxas-options=-v` log."""
    out: dict[str, dict[str, int]] = {}
    current = None
    for line in log.splitlines():
        if "Compiling entry function" in line:
            current = line.split("'")[1]
            out[current] = {"registers": -1, "spill_stores": 0, "spill_loads": 0, "stack": 0}
        elif current and "bytes stack frame" in line:
            words = line.replace(",", " ").split()
            nums = [int(w) for w in words if w.isdigit()]
            if len(nums) >= 3:
                out[current].update(stack=nums[0], spill_stores=nums[1], spill_loads=nums[2])
        elif current and "Used" in line and "registers" in line:
            out[current]["registers"] = int(line.split("Used")[1].split("registers")[0])
    return out


def compile_variant(
    nvrtc: Nvrtc, defines: tuple[str, ...], arch: str, cubin: bool, verbose: bool = False
) -> tuple[bytes, str]:
    """One variant of the entry source for one target: (binary, log)."""
    opts = compile_options(defines) + (arch_option(arch, cubin),)
    if verbose and cubin:
        opts += ("--ptxas-options=-v",)
    return nvrtc.compile(entry_source(), opts, cubin=cubin)


# ------------------------------------------------------------- module cache
def cache_dir() -> Path | None:
    """$LFDVR_CUDA_CACHE, else $XDG_CACHE_HOME/lfdvr/cuda or ~/.cache/lfdvr/cuda; None when
    disabled."""
    env = os.environ.get(CACHE_ENV)
    if env is not None:
        return Path(env) if env else None
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "lfdvr" / "cuda"


def cached_binary(
    nvrtc: Nvrtc, defines: tuple[str, ...], cc: int, directory: Path | None = None
) -> tuple[Path, dict]:
    """The file of a compiled variant for compute capability `cc`, compiling it on a miss.

    Returns (path, info) with info = {key, arch, cubin, cached, log}. Files are
    written atomically (temporary file, then rename), so processes may share
    the directory; when it is missing or not writable, a private temporary
    directory is used instead.
    """
    arch, cubin = target_for(cc, nvrtc.supported_archs())
    key = cache_key(defines, arch, nvrtc_version=nvrtc.version())
    name = key + (".cubin" if cubin else ".ptx")
    info = {"key": key, "arch": arch, "cubin": cubin, "cached": True, "log": ""}
    directory = cache_dir() if directory is None else directory
    dirs = [Path(directory)] if directory is not None else []
    dirs.append(Path(tempfile.gettempdir()) / f"lfdvr-cuda-{os.getuid()}")
    for d in dirs:
        if (d / name).is_file() and (d / name).stat().st_size > 0:
            return d / name, info
    binary, log = compile_variant(nvrtc, defines, arch, cubin)
    info.update(cached=False, log=log)
    for d in dirs:
        try:
            d.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=d, suffix=".part")
            with os.fdopen(fd, "wb") as f:
                f.write(binary)
            os.replace(tmp, d / name)
            return d / name, info
        except OSError:
            continue
    raise OSError(
        f"no writable directory for the compiled CUDA module (tried {[str(d) for d in dirs]})"
    )


# ---------------------------------------------------------------- CuPy path
_MODULES: dict[tuple, tuple] = {}
_NVRTC: list = []


def nvrtc() -> Nvrtc:
    """The process's NVRTC (loaded once)."""
    if not _NVRTC:
        _NVRTC.append(Nvrtc())
    return _NVRTC[0]


def cupy_module(defines: tuple[str, ...]):
    """(RawModule, info) of one variant for the current device, cached per process and on disk."""
    import cupy

    dev = cupy.cuda.Device()
    key = (dev.id, source_hash(), tuple(defines))
    hit = _MODULES.get(key)
    if hit is None:
        path, info = cached_binary(nvrtc(), tuple(defines), int(dev.compute_capability))
        mod = cupy.RawModule(path=str(path))
        for name in KERNELS:  # loads the module now: a bad binary fails here, not mid-render
            mod.get_function(name)
        hit = _MODULES[key] = (mod, info)
    return hit
