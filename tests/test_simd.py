"""The CPU's SIMD sample runs and ray packets give bitwise the scalar kernel's images and sample
counts.

The SIMD code repeats the scalar kernel's operations in its order (no fused
multiply-adds), so equality is exact, not a tolerance; any reordering,
masking slip or lane mix-up shows as a difference here.
"""

import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, note
from hypothesis import strategies as st
from strategies import BRICK_SIZES, RENDERERS, rigs, transfer_functions, volumes
from tolerances import PARITY

import lfdvr
from lfdvr import _core, scenes

# Each instruction set this CPU has, against the scalar loops ("none").
ISAS = [isa for isa in _core.simd_isas() if isa != "none"]
pytestmark = pytest.mark.skipif(not ISAS, reason="this CPU has no AVX2: only the scalar path runs")


def render_with(isa, *args, **kw):
    try:
        _core.set_simd(isa)
        return lfdvr.render(*args, **kw)
    finally:
        _core.set_simd("auto")


def assert_simd_is_scalar(*args, **kw):
    scalar = render_with("none", *args, **kw)
    for isa in ISAS:
        simd = render_with(isa, *args, **kw)
        assert simd.stats["samples"] == scalar.stats["samples"], isa
        np.testing.assert_array_equal(simd.images, scalar.images, err_msg=isa)
    return scalar


def test_simd_choice():
    assert _core.simd_isa() == ISAS[-1]  # the best by default
    with pytest.raises(ValueError, match="not available"):
        _core.set_simd("sse9")
    assert _core.simd_isa() == ISAS[-1]


@st.composite
def float_scenes(draw):
    vol, scale = draw(volumes())
    vol = lfdvr.Volume(
        np.asarray(vol.data, dtype=np.float32), spacing=vol.spacing, origin=vol.origin
    )
    tf = draw(transfer_functions(scale))
    cam = draw(rigs(vol))
    brick = draw(st.sampled_from(BRICK_SIZES))
    # None: the default step (opacity exponent 1/2, the sqrt path); ref_step = step: exponent 1.
    same_ref = draw(st.booleans())
    ert = draw(st.sampled_from([1.0, 0.9, 0.3]))
    renderer = draw(st.sampled_from(sorted(RENDERERS)))
    jitter = draw(st.booleans())
    # Shading off, the defaults, or coefficients of their own (shininess 0 and 1 included).
    shading = draw(
        st.sampled_from(
            [
                None,
                True,
                lfdvr.Shading(0.1, 0.8, 0.6, 1.0),
                lfdvr.Shading(0.3, 0.5, 1.0, 0.0),
                lfdvr.Shading(0.0, 1.0, 0.2, 7.5),
            ]
        )
    )
    return vol, tf, cam, brick, same_ref, ert, renderer, jitter, shading


@given(float_scenes())
def test_simd_is_bitwise_scalar(scene):
    vol, tf, cam, brick, same_ref, ert, renderer, jitter, shading = scene
    note(
        f"{vol!r} {tf!r} {cam!r} brick={brick} same_ref={same_ref} ert={ert} {renderer} "
        f"jitter={jitter} shading={shading}"
    )
    step = float(min(vol.spacing)) * 0.5
    kw = dict(
        step=step,
        ref_step=step if same_ref else None,
        ert=ert,
        brick_size=brick,
        jitter=jitter,
        shading=shading,
        **RENDERERS[renderer],
    )
    assert_simd_is_scalar(vol, cam, tf, **kw)


@pytest.mark.parametrize("renderer", sorted(RENDERERS))
def test_simd_on_a_shell_with_nan_voxels(renderer):
    # A scene with long runs, empty leaves inside bricks, packets of eight
    # full lanes and partial ones, and NaN/Inf voxels in the visible shell.
    vol = scenes.supernova(48, t=0.5)
    data = np.array(vol.data)
    data[24, 10:14, 5] = np.nan
    data[20, 30, 8:12] = np.inf
    vol = lfdvr.Volume(data)
    tf = lfdvr.TransferFunction.preset("fire", (0.0, 1.0))
    cam = lfdvr.LightFieldCamera.orbit(vol, step=3, views=(3, 2), view_size=(37, 29))
    for ert in (1.0, 0.95):
        for shading in (None, True):  # shaded: NaN/Inf voxels in the gradient stencils too
            scalar = assert_simd_is_scalar(
                vol, cam, tf, ert=ert, brick_size=16, shading=shading, **RENDERERS[renderer]
            )
            assert scalar.stats["samples"] > 10_000


@pytest.mark.parametrize("renderer", sorted(RENDERERS))
def test_simd_shading_on_an_anisotropic_grid(renderer):
    # Unequal spacings (the gradient's divisors differ per axis), a voxel-wide
    # slab at the domain's edge (the clamped stencil), a flat region (|g| = 0: n.l = 1).
    vol = scenes.supernova((30, 26, 34), t=0.3)
    data = np.array(vol.data)
    data[:, :, :3] = 0.55
    data[:, 0, :] = 0.8
    vol = lfdvr.Volume(data, spacing=(0.7, 1.3, 1.0), origin=(-3.0, 2.0, 1.0))
    tf = lfdvr.TransferFunction.preset("fire", (0.0, 1.0))
    cam = lfdvr.LightFieldCamera.orbit(vol, step=7, views=(3, 3), view_size=(31, 27))
    scalar = assert_simd_is_scalar(vol, cam, tf, shading=True, brick_size=8, **RENDERERS[renderer])
    flat = render_with("none", vol, cam, tf, brick_size=8, **RENDERERS[renderer])
    assert not np.array_equal(scalar.images, flat.images)  # the shading did something


@pytest.mark.parametrize("renderer", sorted(RENDERERS))
@pytest.mark.parametrize("step", [0.3, 0.75, 2.0, 3.7])
def test_simd_takes_any_step(renderer, step):
    # Steps whose opacity exponent (step / reference step) is neither 1 nor 1/2:
    # the correction is unit_pow on both paths, so they run SIMD, bitwise.
    rng = np.random.default_rng(11)
    vol = lfdvr.Volume(rng.random((14, 11, 12), dtype=np.float32), spacing=(1.0, 0.9, 1.2))
    tf = lfdvr.TransferFunction.preset("fire", (0.1, 0.9))
    cam = lfdvr.LightFieldCamera.orbit(vol, step=2, views=(3, 2), view_size=(10, 8))
    for shading in (None, True):
        scalar = assert_simd_is_scalar(
            vol, cam, tf, step=step * 0.9, brick_size=5, shading=shading, **RENDERERS[renderer]
        )
        assert scalar.images[..., 3].max() > 0.3


@pytest.mark.parametrize("brick", [64, 72, 128])
def test_simd_leaf_tests_in_a_register_and_from_the_flags(brick):
    # The listing tests a sample's leaf in a register where its brick spans at
    # most 8 leaves along each axis (64: 8, aligned), else by loading its flag
    # (72 spans 10, 128 spans 16): both list march_leaves' samples.
    rng = np.random.default_rng(7)
    n = 140
    z, y, x = np.mgrid[:n, :n, :n].astype(np.float32) / (n - 1) - 0.5
    r = np.sqrt(x * x + y * y + z * z)
    data = np.where(np.abs(r - 0.3) < 0.06, rng.random((n, n, n), dtype=np.float32), 0.0).astype(
        np.float32
    )
    vol = lfdvr.Volume(data)
    tf = lfdvr.TransferFunction.preset("fire", (0.0, 1.0))
    cam = lfdvr.LightFieldCamera.orbit(vol, step=3, views=(3, 2), view_size=(24, 20))
    scalar = assert_simd_is_scalar(vol, cam, tf, brick_size=brick)
    paper = lfdvr.render(vol, cam, tf, brick_size=brick, leaf_skip=False)
    assert (
        0 < scalar.stats["samples"] < 0.8 * paper.stats["samples"]
    )  # the empty leaves were skipped


def test_simd_rays_longer_than_a_packet_list():
    # A step of 1/1000 voxel (the smallest allowed) gives a diagonal ray ~19 000
    # samples in a brick: more than a packet lists (kMaxListed, 16 384), so those
    # rays are marched one by one.
    rng = np.random.default_rng(5)
    vol = lfdvr.Volume(rng.random((12, 12, 12)).astype(np.float32))
    tf = lfdvr.TransferFunction.preset("fire", (0.0, 1.0))
    cam = lfdvr.LightFieldCamera.orbit(vol, step=4, views=(2, 1), view_size=(6, 5), zoom=2.5)
    scalar = assert_simd_is_scalar(vol, cam, tf, step=1 / 1000, brick_size=16)
    assert scalar.stats["samples"] > 16_384 * 10
    # Both paths march those rays with the same code; the naive renderer does not.
    naive = lfdvr.render(vol, cam, tf, step=1 / 1000, method="naive")
    assert naive.stats["samples"] == scalar.stats["samples"]
    np.testing.assert_allclose(scalar.images, naive.images, atol=PARITY)


def test_simd_from_the_environment():
    code = "import lfdvr; print(lfdvr.simd_isa())"
    env = dict(os.environ, LFDVR_SIMD="none")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "none", out.stderr
    env["LFDVR_SIMD"] = "sse9"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert (
        out.returncode != 0 and "LFDVR_SIMD='sse9'" in out.stderr and "not available" in out.stderr
    )


def test_changing_the_set_during_renders_changes_no_image():
    # Each render reads the set once: a change from another thread takes
    # effect from the next render, never inside one (it used to corrupt images).
    import threading

    vol = scenes.supernova(40, t=0.5)
    cam = lfdvr.LightFieldCamera.orbit(vol, step=3, views=(4, 3), view_size=(24, 20))
    tf = lfdvr.TransferFunction.preset("fire")
    refs = {m: lfdvr.render(vol, cam, tf, brick_size=8, **kw).images for m, kw in RENDERERS.items()}
    stop = threading.Event()

    def toggle():
        sets = _core.simd_isas()
        i = 0
        while not stop.is_set():
            lfdvr.set_simd(sets[i % len(sets)])
            i += 1

    t = threading.Thread(target=toggle)
    t.start()
    try:
        for _ in range(3):
            for m, kw in RENDERERS.items():
                np.testing.assert_array_equal(
                    lfdvr.render(vol, cam, tf, brick_size=8, **kw).images, refs[m], err_msg=m
                )
    finally:
        stop.set()
        t.join()
        lfdvr.set_simd("auto")


# The shaded packets read a sample's gradient stencil once: the cell's four
# rows from x - 1 to x + 2 (the centre and both x-shifted values) and the two
# outer rows each y- or z-shifted value adds, wherever each shifted position
# lies in the neighbouring cell. Lanes where one does not (the domain's faces,
# where the positions are clamped, and rounding edges, where q + 1 rounds onto
# the next integer) take the full trilinear value instead. A packet whose
# lanes all have their y- and z-shifted cells as neighbours reads those eight
# rows from one copy of the cells' indices; a packet with a lane at a face or
# a rounding edge reads them per shifted value. These scenes take random
# voxels, so that any voxel read from a wrong row or column shows, on either
# path.


def _random_volume(shape, seed, **kw):
    rng = np.random.default_rng(seed)
    return lfdvr.Volume(rng.random(shape, dtype=np.float32), **kw)


def _faint_tf():
    # Every value visible and no ray saturated: each sample's gradient reaches the image.
    table = np.array([[0.2, 0.5, 0.9, 0.02], [0.9, 0.6, 0.1, 0.06], [1.0, 1.0, 0.4, 0.03]])
    return lfdvr.TransferFunction(table, value_range=(0.0, 1.0))


@pytest.mark.parametrize("brick", [8, 16, 64])
def test_simd_shaded_stencil_inside_and_at_the_faces(brick):
    # Most samples' stencils lie inside the domain (the shared rows); the rays
    # cross all six faces too, where a stencil is clamped (the fallback lanes).
    vol = _random_volume((23, 21, 26), 3, spacing=(1.0, 1.0, 1.0))
    cam = lfdvr.LightFieldCamera.orbit(vol, step=5, views=(3, 2), view_size=(33, 29))
    scalar = assert_simd_is_scalar(vol, cam, _faint_tf(), shading=True, brick_size=brick)
    assert scalar.stats["samples"] > 50_000
    flat = render_with("none", vol, cam, _faint_tf(), brick_size=brick)
    assert np.abs(scalar.images - flat.images).max() > 0.05  # the gradient shows


@pytest.mark.parametrize("spacing", [(1.0, 1.0, 1.0), (0.7, 1.3, 1.1)])
def test_simd_shaded_stencil_at_rounding_edges(spacing):
    # Rays along -z whose x and y index coordinates lie just below 4 and 8:
    # there q + 1 rounds up onto the next integer (5, 9), so the +x and +y
    # shifted values' cells are two cells over, not the neighbours, in every
    # sample. The central pixel's ray is exactly axis-parallel; its
    # neighbours (a very narrow window) drift by less than a voxel.
    sx, sy, sz = spacing
    vol = _random_volume((30, 14, 12), 9, spacing=spacing)
    qx, qy = np.nextafter(np.float32(4), np.float32(0)), np.nextafter(np.float32(8), np.float32(0))
    for x, y in ((qx, qy), (qy, qx), (np.float32(5.25), qx)):
        at = (float(x) * sx, float(y) * sy)
        cam = lfdvr.LightFieldCamera(
            (*at, 80.0 * sz), (*at, 10.0 * sz), views=(1, 1), view_size=(5, 3), fov_y=0.002
        )
        for renderer in ("bricked", "naive"):
            scalar = assert_simd_is_scalar(
                vol, cam, _faint_tf(), shading=True, brick_size=8, **RENDERERS[renderer]
            )
            assert scalar.stats["samples"] > 5 * 50
