"""Every CUDA kernel variant compiles with NVRTC (no GPU needed), a broken
kernel is rejected with the compiler's log, and compiled modules are cached
on disk under their key. Skips only where libnvrtc is not installed
(`pip install lfdvr[nvrtc]`); CI installs it."""

import concurrent.futures as cf
import re
import shutil

import pytest

from lfdvr.backends import cuda_compile as cc

try:
    NVRTC = cc.Nvrtc()
except OSError as exc:  # pragma: no cover - CI has the wheel
    pytestmark = pytest.mark.skip(reason=str(exc))
    NVRTC = None


def test_every_variant_compiles():
    def ptx(variant):
        binary, _ = cc.compile_variant(
            NVRTC, cc.variant_defines(*variant), "compute_90", cubin=False
        )
        return binary

    variants = cc.all_variants()
    assert len(variants) == 24
    with cf.ThreadPoolExecutor(2) as pool:
        outputs = list(pool.map(ptx, variants))
    for variant, text in zip(variants, outputs):
        for kernel in cc.KERNELS:
            assert f".entry {kernel}(".encode() in text, (variant, kernel)
        # Textures only where asked for; software sampling reads global memory.
        assert (b"tex.3d" in text) == variant[2], variant


def test_cubins_report_resources():
    _, log = cc.compile_variant(
        NVRTC, cc.variant_defines("uint8", True, False), "sm_80", cubin=True, verbose=True
    )
    res = cc.parse_resources(log)
    assert set(res) == set(cc.KERNELS)
    assert all(r["registers"] > 0 for r in res.values())


def broken_copy(tmp_path, name, old, new):
    kdir = tmp_path / "kernels"
    shutil.copytree(cc.KERNEL_DIR, kdir)
    text = (kdir / name).read_text()
    assert old in text
    (kdir / name).write_text(text.replace(old, new, 1))
    return kdir


@pytest.mark.parametrize(
    "name, old, new, texture, message",
    [
        # A type error in a shared header (the CPU build compiles it too, but NVRTC must say so
        # here).
        ("sample.h", "float fx = q.x - (float)i", "float fx = q - (float)i", False, "sample.h"),
        # A syntax error in the CUDA entry file.
        ("cuda_entry.cu", "int taken = 0;", "int taken = 0", False, "cuda_entry.cu"),
        # An undeclared name in a texture-only branch (compiled only with -DLFDVR_TEXTURE=1).
        (
            "cuda_entry.cu",
            "b.scale = TexScale<Voxel>::value;",
            "b.scale = TexScale<Voxel>::valeu;",
            True,
            "valeu",
        ),
    ],
)
def test_a_broken_kernel_is_rejected_with_the_log(tmp_path, name, old, new, texture, message):
    kdir = broken_copy(tmp_path, name, old, new)
    opts = cc.compile_options(cc.variant_defines("float32", False, texture), kernel_dir=kdir)
    with pytest.raises(cc.NvrtcError) as err:
        NVRTC.compile(cc.entry_source(kdir), opts + (cc.arch_option("sm_90", False),))
    assert "error" in err.value.log and message in err.value.log


def test_modules_are_cached_on_disk_by_key(tmp_path):
    defines = cc.variant_defines("float32", False, False)
    path, info = cc.cached_binary(NVRTC, defines, 90, directory=tmp_path)
    assert not info["cached"] and info["arch"] == "sm_90" and info["cubin"]
    assert (
        path.parent == tmp_path
        and path.name == info["key"] + ".cubin"
        and path.stat().st_size > 1000
    )
    again, info2 = cc.cached_binary(NVRTC, defines, 90, directory=tmp_path)
    assert again == path and info2["cached"]
    # A 9.x device this NVRTC does not know runs the sm_90 cubin: the same file.
    assert 91 not in NVRTC.supported_archs()
    assert cc.cached_binary(NVRTC, defines, 91, directory=tmp_path)[0] == path
    other, info3 = cc.cached_binary(
        NVRTC, cc.variant_defines("float32", True, False), 90, directory=tmp_path
    )
    assert other != path and not info3["cached"]
    assert sorted(p.suffix for p in tmp_path.iterdir()) == [
        ".cubin",
        ".cubin",
    ]  # no temporary files left


def test_an_unwritable_cache_falls_back_to_a_temporary_directory(tmp_path):
    blocked = tmp_path / "file"
    blocked.write_text("not a directory")
    path, _ = cc.cached_binary(
        NVRTC, cc.variant_defines("uint16", False, False), 80, directory=blocked / "cache"
    )
    assert path.is_file() and blocked not in path.parents


def layout_probe(records) -> str:
    """A kernel per launch record that stores into each field in turn (volatile: one
    store each, in order), and a static_assert of each record's size: NVRTC's PTX then
    gives every field's offset as the device compiler lays it out."""
    lines = ['#include "cuda_launch.h"', "using namespace lfdvr;"]
    for name, (size, fields) in records.items():
        lines.append(f'static_assert(sizeof({name}) == {size}, "{name} size");')
        lines.append(f'extern "C" __global__ void probe_{name}({name}* p) {{')
        for i, (_field, fmt, _, shape, member) in enumerate(fields):
            ctype = "long long" if fmt[-1] == "8" else "int"
            lines.append(f"    *(volatile {ctype}*)&p->{member}{'[0]' * len(shape)} = {i};")
        lines.append("}")
    return "\n".join(lines)


def probed_offsets(ptx: str) -> dict[str, list[int]]:
    """{record: offsets of its probe's stores, in order} from the PTX."""
    out = {}
    for name, body in re.findall(r"\.entry probe_(\w+)\((.*?)\n}", ptx, re.S):
        out[name] = [
            int(o or 0)
            for o in re.findall(r"st\.volatile\.global\.\w+\s+\[%rd\d+(?:\+(\d+))?\]", body)
        ]
    return out


def test_launch_records_have_the_host_layout_on_the_device():
    # The core (g++) writes the records the kernels (NVRTC) read: every
    # record's size and every field's offset must be the same for both.
    from lfdvr import _core
    from lfdvr._records import DEVICE_RECORDS

    records = {k: v for k, v in _core.record_layouts().items() if k in DEVICE_RECORDS}
    ptx, _ = NVRTC.compile(
        layout_probe(records),
        cc.compile_options(cc.variant_defines("float32", False, False)),
        name="layout_probe.cu",
    )
    found = probed_offsets(ptx.decode())
    assert set(found) == set(records)
    for name, (_, fields) in records.items():
        assert found[name] == [offset for _, _, offset, _, _ in fields], name
    assert sum(len(f) for _, f in records.values()) > 60
    # A record of another size on the device is rejected.
    wrong = {"LaunchParams": (records["LaunchParams"][0] + 4, records["LaunchParams"][1])}
    with pytest.raises(cc.NvrtcError, match="LaunchParams size"):
        NVRTC.compile(
            layout_probe(wrong),
            cc.compile_options(cc.variant_defines("float32", False, False)),
            name="layout_probe.cu",
        )
