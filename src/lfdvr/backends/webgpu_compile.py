"""The WebGPU backend's WGSL modules: one per variant (voxel type, shading), put together
from the kernel files under lfdvr/kernels/ and the launch records generated from the
compiled core's layout table, so that no record layout is written twice.

Everything here is text and numpy: it runs without a GPU (tests check the generated
records against `_core.record_layouts()`), and lfdvr/backends/webgpu.py compiles it.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np

from .. import _core
from .._records import DEVICE_RECORDS

KERNEL_DIR = Path(__file__).resolve().parent.parent / "kernels"

#: The WGSL files of a module in the order they are joined; each names its C++ twin.
SOURCES = ("sample.wgsl", "march.wgsl", "octree.wgsl", "pixel.wgsl", "composite.wgsl")
ENTRY = "webgpu_entry.wgsl"

#: Voxel types by numpy dtype name: the VOXEL_KIND constant, and bytes per voxel.
VOXEL_KINDS = {"float32": 0, "uint8": 1, "uint16": 2, "int8": 3, "int16": 4, "float16": 5}
KIND_NAMES = ("KIND_F32", "KIND_U8", "KIND_U16", "KIND_I8", "KIND_I16", "KIND_F16")

#: The records the kernels read, by their C++ name (kernels/cuda_launch.h, composite.h, octree.h).
RECORDS = DEVICE_RECORDS

_SCALARS = {
    "<i4": ("i32", 1),
    "<f4": ("f32", 1),
    "<u4": ("u32", 1),
    "<i8": ("u32", 2),
    "<u8": ("u32", 2),
}


def voxel_kind(dtype) -> int:
    name = np.dtype(dtype).name
    if name not in VOXEL_KINDS:
        raise ValueError(f"volume dtype must be one of {sorted(VOXEL_KINDS)}, got {name}")
    return VOXEL_KINDS[name]


def wgsl_struct(name: str, size: int, fields) -> str:
    """A WGSL struct with the C++ record's byte layout. 64-bit fields become their low
    word (`name`) and high word (`name_hi`): WGSL has no 64-bit integers, and the host
    checks that every high word is 0. Gaps and the tail are padded with u32 words."""
    lines, pos, pads = [], 0, 0
    for fname, fmt, offset, shape, _path in fields:
        if fmt not in _SCALARS or offset % 4:
            raise ValueError(f"{name}.{fname}: {fmt} at {offset} has no WGSL layout")
        while pos < offset:
            lines.append(f"    _pad{pads}: u32,")
            pads, pos = pads + 1, pos + 4
        scalar, words = _SCALARS[fmt]
        count = math.prod(shape) if shape else 1
        if count == 1 and words == 1:
            lines.append(f"    {fname}: {scalar},")
        elif count == 1:
            lines.append(f"    {fname}: u32,")
            lines.append(f"    {fname}_hi: u32,")
        else:
            lines.append(f"    {fname}: array<{scalar}, {count * words}>,")
        pos = offset + 4 * words * count
    while pos < size:
        lines.append(f"    _pad{pads}: u32,")
        pads, pos = pads + 1, pos + 4
    return f"struct {name} {{\n" + "\n".join(lines) + "\n}\n"


def records_wgsl() -> str:
    layouts = _core.record_layouts()
    return "\n".join(wgsl_struct(n, *layouts[n]) for n in RECORDS)


def kernel_sources() -> dict[str, str]:
    return {f: (KERNEL_DIR / f).read_text() for f in (*SOURCES, ENTRY)}


#: Software sampling: the CPU's formula on the voxel words.
SOFTWARE_TRILINEAR = """
fn trilinear(q: vec3<f32>) -> f32 { return trilinear_software(q); }
"""

#: Hardware sampling: the texture unit's trilinear filter. Texel centres sit at integer + 0.5,
#: so voxel q is texel coordinate q + blk.tex; normalised (unorm) texels are scaled back.
HARDWARE_TRILINEAR = """
@group(0) @binding(15) var volume_texture: texture_3d<f32>;
@group(0) @binding(16) var volume_sampler: sampler;

fn trilinear(q: vec3<f32>) -> f32 {
    let size = vec3<f32>(textureDimensions(volume_texture));
    let t = textureSampleLevel(volume_texture, volume_sampler, (q + blk.tex) / size, 0.0);
    return TEXTURE_SCALE * t.r;
}
"""

#: Texture formats of hardware sampling by voxel type (as the CUDA backend's texture_dtype:
#: 8- and 16-bit unsigned voxels as normalised texels, the rest widened to float32), with
#: the factor that undoes the normalisation.
TEXTURE_FORMATS = {"uint8": ("r8unorm", 255.0), "uint16": ("r16unorm", 65535.0)}
FLOAT_TEXTURE = ("r32float", 1.0)


def texture_format(dtype_name: str, unorm16: bool = True) -> tuple[str, float]:
    """The texture format of a voxel type and its scale; uint16 falls back to float32 (exact)
    where the adapter has no 16-bit normalised formats."""
    fmt = TEXTURE_FORMATS.get(dtype_name, FLOAT_TEXTURE)
    if fmt[0] == "r16unorm" and not unorm16:
        return FLOAT_TEXTURE
    return fmt


@functools.cache
def module_source(
    dtype_name: str, shading: bool, hardware: bool = False, scale: float = 1.0
) -> str:
    """The WGSL source of one variant (`scale`: the hardware texels' normalisation)."""
    kind = voxel_kind(dtype_name)
    prelude = [f"const {k}: u32 = {i}u;" for i, k in enumerate(KIND_NAMES)]
    prelude += [
        f"const VOXEL_KIND: u32 = {kind}u;",
        f"const SHADING: bool = {'true' if shading else 'false'};",
        f"const TEXTURE_SCALE: f32 = {float(scale)!r};",
    ]
    src = kernel_sources()
    sampler = HARDWARE_TRILINEAR if hardware else SOFTWARE_TRILINEAR
    parts = ["\n".join(prelude), records_wgsl(), src[ENTRY], sampler] + [src[f] for f in SOURCES]
    return "\n\n".join(parts)


def pack_voxels(data: np.ndarray) -> np.ndarray:
    """Voxels as the 32-bit words the kernels read (little end first), padded to whole
    words; float16 as its raw bits."""
    flat = np.ascontiguousarray(data).reshape(-1)
    if flat.dtype.itemsize == 4:
        return flat.view(np.uint32)
    per = 4 // flat.dtype.itemsize
    n = -(-flat.size // per) * per
    raw = flat.view(np.uint8 if per == 4 else np.uint16)
    if n != flat.size:
        raw = np.concatenate([raw, np.zeros(n - flat.size, raw.dtype)])
    return raw.astype(raw.dtype.newbyteorder("<"), copy=False).view(np.uint32)
