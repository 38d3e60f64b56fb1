"""The WebGPU backend's own checks (its renders, texture sampling and streams are in
every backend-fixture test): the records generated from the core's layout table, the
voxel packing, broken kernels that the parity checks must catch, limits, adapter choice
and the command line."""

from __future__ import annotations

import re

import numpy as np
import pytest
from backends import skip_reason
from small_scene import small_scene
from tolerances import PARITY

import lfdvr
from lfdvr import _core, scenes
from lfdvr.backends import select, webgpu
from lfdvr.backends import webgpu_compile as wc
from lfdvr.backends import webgpu_launch as wl

needs_adapter = pytest.mark.skipif(bool(skip_reason("webgpu")), reason=skip_reason("webgpu"))


def struct_bytes(src: str, name: str) -> int:
    body = re.search(rf"struct {name} {{(.*?)}}", src, re.S).group(1)
    total = 0
    for line in body.strip().splitlines():
        m = re.match(r"\s*\w+: (?:array<\w+, (\d+)>|\w+),", line)
        assert m, line
        total += 4 * int(m.group(1) or 1)
    return total


def test_generated_records_have_the_cores_layout():
    src = wc.records_wgsl()
    for name, (size, fields) in _core.record_layouts().items():
        if name in wc.RECORDS:
            assert struct_bytes(src, name) == size, name
            for fname, *_ in fields:
                assert re.search(rf"\b{fname}: ", src), (name, fname)


def test_every_wgsl_file_names_its_cpp_twin():
    for f in wc.SOURCES:
        text = (wc.KERNEL_DIR / f).read_text()
        twin = f.replace(".wgsl", ".h")
        assert (wc.KERNEL_DIR / twin).exists() and twin in text, f


@pytest.mark.parametrize("dtype", ["uint8", "int8", "uint16", "int16", "float16", "float32"])
def test_voxels_pack_into_little_endian_words(dtype):
    rng = np.random.default_rng(5)
    a = (rng.random(13) * 100 - 20).astype(dtype)
    words = wc.pack_voxels(a)
    assert words.dtype == np.uint32 and words.size == -(-a.nbytes // 4)
    back = words.view(np.uint8)[: a.nbytes].view(a.dtype)
    np.testing.assert_array_equal(back, a)


def saturating_scene():
    tf = lfdvr.TransferFunction.ramp(opacity=0.9, threshold=0.05)
    return small_scene(24, t=0.6, view_size=(20, 16), tf=tf)


@needs_adapter
@pytest.mark.parametrize(
    "file, good, bad, method, ert",
    [
        # Corner order of the trilinear reconstruction.
        (
            "sample.wgsl",
            "let c100 = load_voxel(p + 1u);",
            "let c100 = load_voxel(p + sy);",
            "naive",
            1,
        ),
        # The address of a brick's pixel in its sub-buffer.
        (
            "webgpu_entry.wgsl",
            "4u * (u32(y - sb.y0) * u32(sb.x1 - sb.x0)",
            "4u * (u32(y - sb.y0) * u32(sb.x1 - sb.x0 + 1)",
            "bricked",
            1,
        ),
        # The ERT map's pixel (views sharing one entry).
        (
            "webgpu_entry.wgsl",
            "let pixel = ((u32(e.view) - W.view0) * u32(P.height)",
            "let pixel = ((0u) * u32(P.height)",
            "bricked",
            0.5,
        ),
        # The octree's node test.
        ("octree.wgsl", "if (node_empty(lv,", "if (!node_empty(lv,", "octree", 1),
    ],
)
def test_a_broken_kernel_fails_parity(monkeypatch, file, good, bad, method, ert):
    vol, cam, tf = saturating_scene()
    kw = dict(method=method, ert=ert, brick_size=8)
    ref = lfdvr.render(vol, cam, tf, backend="cpu", **kw).images
    tol = PARITY if ert == 1 else (1 - ert) + PARITY
    ok = lfdvr.render(vol, cam, tf, backend="webgpu", **kw).images
    np.testing.assert_allclose(ok, ref, atol=tol, rtol=0)
    sources = wc.kernel_sources()
    assert good in sources[file], "the mutation no longer applies: update the test"
    broken = dict(sources, **{file: sources[file].replace(good, bad)})
    g = webgpu.gpu()
    saved = dict(g.pipelines)
    monkeypatch.setattr(wc, "kernel_sources", lambda: broken)
    wc.module_source.cache_clear()
    g.pipelines.clear()
    try:
        wrong = lfdvr.render(vol, cam, tf, backend="webgpu", **kw).images
    finally:
        monkeypatch.undo()
        wc.module_source.cache_clear()
        g.pipelines.clear()
        g.pipelines.update(saved)
    assert np.abs(wrong - ref).max() > tol, "the broken kernel was not caught"


@needs_adapter
def test_a_light_field_past_the_binding_limit_is_a_memory_error_before_work():
    g = webgpu.gpu()
    cap = g.limits["max-storage-buffer-binding-size"]
    side = int(np.sqrt(cap / 16)) + 64  # one view whose pixels exceed one binding
    vol = scenes.supernova(8, t=0.5)
    cam = lfdvr.LightFieldCamera.orbit(vol, step=0, views=(1, 1), view_size=(side, side))
    tf = lfdvr.TransferFunction.preset("fire")
    with pytest.raises(MemoryError, match="light field's view need"):
        lfdvr.render(vol, cam, tf, method="naive", backend="webgpu")


@needs_adapter
@pytest.mark.parametrize("method", ["naive", "octree", "bricked"])
def test_a_light_field_past_one_binding_renders_in_batches_of_views(monkeypatch, method):
    vol, cam, tf = saturating_scene()
    kw = dict(method=method, brick_size=8, ert=0.95, jitter=True, shading=True)
    ref = lfdvr.render(vol, cam, tf, backend="cpu", **kw)
    per_view = cam.view_size[0] * cam.view_size[1] * 16
    # Bindings of two and a half views for the light field and the sub-buffers: batches.
    batches = wl.view_batches
    monkeypatch.setattr(wl, "view_batches", lambda w, c, cap: batches(w, c, int(per_view * 2.5)))
    out = lfdvr.render(vol, cam, tf, backend="webgpu", **kw)
    assert out.stats["view_batches"] >= 3
    np.testing.assert_allclose(out.images, ref.images, atol=(1 - 0.95) + PARITY, rtol=0)
    assert out.stats["samples"] <= ref.stats["samples"] * 1.5


@needs_adapter
def test_adapter_choice():
    sw = webgpu.choose_adapter("software")
    if sw is not None:
        assert webgpu.is_software(sw)
    assert webgpu.choose_adapter("no such adapter at all") is None
    reason = webgpu._choose("no such adapter at all", False)[1]
    assert "LFDVR_WEBGPU_ADAPTER" in reason and "found:" in reason
    hardware = [a for a in webgpu.adapters() if not webgpu.is_software(a)]
    auto = select("auto")
    if not hardware and auto.name != "cuda":
        assert auto.name == "cpu"  # auto never takes a software adapter


def test_unknown_backend_names_every_backend():
    with pytest.raises(ValueError, match="webgpu"):
        select("metal")


@needs_adapter
def test_cli_quilt_equals_the_cpus(tmp_path):
    from PIL import Image

    from lfdvr.cli import main

    quilts = {}
    for backend in ("cpu", "webgpu"):
        out = tmp_path / backend
        args = ["render", "--scene", "supernova", "--size", "32", "--backend", backend]
        args += ["--quilt", "4x3", "--view-size", "24x32", "--formats", "quilt", "--out", str(out)]
        assert main(args) == 0
        (png,) = sorted(out.glob("*.png"))
        quilts[backend] = np.asarray(Image.open(png), np.int16)
    assert quilts["cpu"].shape == quilts["webgpu"].shape
    assert np.abs(quilts["cpu"] - quilts["webgpu"]).max() <= 1  # 8-bit rounding of equal floats
    assert quilts["cpu"].max() > 0
