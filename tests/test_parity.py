"""Every renderer on every backend equals the CPU's naive ray caster, on random and
adversarial inputs (property-based) and in every kernel variant; texture sampling stays
within its bound; the plans they use pass the exact checker."""

import numpy as np
import pytest
from hypothesis import given, note
from hypothesis import strategies as st
from small_scene import small_scene
from strategies import BRICK_SIZES, RENDERERS, rigs, smooth_volume, transfer_functions, volumes
from tolerances import PARITY, ert_bound, hardware_bound

import lfdvr
from lfdvr._render import make_job
from lfdvr.backends import webgpu
from lfdvr.plan import check_plan, make_plan


@st.composite
def scenes(draw):
    vol, scale = draw(volumes())
    tf = draw(transfer_functions(scale))
    cam = draw(rigs(vol))
    brick = draw(st.sampled_from(BRICK_SIZES))
    shading = draw(
        st.sampled_from([None, True, lfdvr.Shading(ka=0.1, kd=0.9, ks=0.6, shininess=3.0)])
    )
    step = draw(st.sampled_from([None, 0.37, 0.8]))
    jitter = draw(st.booleans())
    return vol, tf, cam, brick, shading, step, jitter


def render_all(backend, vol, tf, cam, brick, shading, step, jitter, ert=1.0):
    return {
        name: backend.render(
            vol, cam, tf, brick_size=brick, shading=shading, step=step, ert=ert, jitter=jitter, **kw
        )
        for name, kw in RENDERERS.items()
    }


def cpu_render(name, vol, tf, cam, brick, shading, step, jitter, ert=1.0):
    return lfdvr.render(
        vol,
        cam,
        tf,
        brick_size=brick,
        shading=shading,
        step=step,
        ert=ert,
        jitter=jitter,
        **RENDERERS[name],
    )


def unsaturated(lf) -> bool:
    return float(lf.images[..., 3].max()) < 0.999


@given(scenes())
def test_renderers_agree_without_ert(backend, scene):
    vol, tf, cam, brick, shading, step, jitter = scene
    note(f"{vol!r} {tf!r} {cam!r} brick={brick} shading={shading} step={step} jitter={jitter}")
    ref = cpu_render("naive", *scene)
    assert np.isfinite(ref.images).all()
    lf = render_all(backend, *scene)
    for name, out in lf.items():
        assert out.stats["backend"] == backend.name
        assert np.isfinite(out.images).all(), f"{name}: a pixel was not written"
        np.testing.assert_allclose(out.images, ref.images, atol=PARITY, rtol=0, err_msg=name)
    # Skipping only drops samples. (Bricked may take more than naive: a ray that
    # saturates to A = 1 stops in naive but goes on in a later sub-buffer.)
    assert lf["octree"].stats["samples"] <= lf["naive"].stats["samples"]
    assert lf["bricked"].stats["samples"] <= lf["bricked-paper"].stats["samples"]
    if backend.name != "cpu" and (backend.exact_samples or unsaturated(ref)):
        # Same positions, same ownership tests: the very same samples as the CPU.
        for name, out in lf.items():
            assert out.stats["samples"] == cpu_render(name, *scene).stats["samples"], name


@given(scenes(), st.sampled_from([0.5, 0.9, 0.99]))
def test_renderers_agree_with_ert(backend, scene, ert):
    ref = cpu_render("naive", *scene, ert=ert)
    for name, out in render_all(backend, *scene, ert=ert).items():
        np.testing.assert_allclose(
            out.images, ref.images, atol=ert_bound(ert), rtol=0, err_msg=name
        )


# Signed types span negative values, as CT's Hounsfield units do.
SCALES = {"uint8": (255, 0), "uint16": (4000, 0), "int8": (120, -60), "int16": (3000, -1000)}


@pytest.mark.parametrize("dtype", ["float32", "float16", "uint8", "uint16", "int8", "int16"])
@pytest.mark.parametrize("shading", [None, True])
def test_every_kernel_variant_agrees(backend, dtype, shading):
    # Each (voxel type, shading) pair is a kernel of its own on a GPU backend, which
    # the random cases above need not all draw. Many bricks (4 voxels), many views.
    vol, cam, tf = small_scene(16, t=0.4, step=11, views=(4, 3), view_size=(10, 8))
    scale, shift = SCALES.get(dtype, (1.0, 0.0))
    vol = lfdvr.Volume(
        (vol.data * scale + shift).astype(dtype), spacing=vol.spacing, origin=vol.origin
    )
    tf = lfdvr.TransferFunction(tf.table, (shift, shift + scale))
    ref = lfdvr.render(vol, cam, tf, method="naive", shading=shading).images
    assert ref[..., 3].max() > 0.2
    for name, kw in RENDERERS.items():
        out = backend.render(vol, cam, tf, brick_size=4, shading=shading, **kw)
        assert np.isfinite(out.images).all(), f"{name}: a pixel was not written"
        np.testing.assert_allclose(out.images, ref, atol=PARITY, rtol=0, err_msg=name)


@pytest.mark.parametrize("dtype", [np.float32, np.uint8, np.uint16, np.float16])
@pytest.mark.parametrize("method", ["naive", "octree", "bricked"])
def test_hardware_sampling_within_its_bound(backend, dtype, method, record_property):
    # sampling="hardware": the texture unit's filter, within the bound that its 1/256
    # weight step allows (tolerances.hardware_bound, docs/cuda.md).
    if "hardware" not in backend.sampling_modes:
        pytest.skip(f"{backend.name} samples in software only")
    if backend.name == "webgpu":
        try:
            webgpu.gpu().texture_format(np.dtype(dtype).name)
        except ValueError as exc:
            pytest.skip(str(exc))
    vol = smooth_volume(dtype)
    scale = np.iinfo(dtype).max if np.dtype(dtype).kind == "u" else 1.0
    table = np.array(
        [[0.9, 0.2, 0.1, 0.0], [0.8, 0.6, 0.2, 0.15], [0.3, 0.7, 0.9, 0.3], [1.0, 1.0, 1.0, 0.45]]
    )
    tf = lfdvr.TransferFunction(table, (0.1 * scale, 0.9 * scale))
    cam = lfdvr.LightFieldCamera.orbit(vol, step=13, views=(4, 3), view_size=(16, 12))
    kw = dict(method=method, brick_size=5)
    hw = backend.render(vol, cam, tf, sampling="hardware", **kw)
    sw = lfdvr.render(vol, cam, tf, backend="cpu", **kw)
    assert hw.stats["sampling"] == "hardware"
    bound = hardware_bound(vol, tf, make_job(vol, cam, tf, **kw))
    err = float(np.abs(hw.images - sw.images).max())
    record_property("hardware_error", f"{err:.3g}")  # the GPU check's summary prints these
    record_property("hardware_bound", f"{bound:.3g}")
    assert bound < 0.2, "the bound is meaningless for this case: make the volume smoother"
    assert err <= bound
    # The texture path really ran.
    if backend.name == "cuda":
        assert "LFDVR_TEXTURE=1" in hw.stats["defines"]
    elif backend.name == "webgpu":
        # (a software render on a software adapter is bitwise the CPU's)
        assert err > 0 or not webgpu.is_software(webgpu.gpu().adapter)


@given(scenes())
def test_minimised_plans_pass_the_checker(scene):
    vol, tf, cam, brick, shading, step, _ = scene
    plan = make_plan(vol, cam, tf, brick)
    bad, report = check_plan(vol, cam, plan, step=step)
    assert bad == 0, report
