"""Every renderer on every backend equals the CPU's naive ray caster, on random and
adversarial inputs (property-based); the plans they use pass the exact checker."""

import numpy as np
from hypothesis import given, note
from hypothesis import strategies as st
from strategies import BRICK_SIZES, RENDERERS, rigs, transfer_functions, volumes
from tolerances import PARITY, ert_bound

import lfdvr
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


@given(scenes())
def test_minimised_plans_pass_the_checker(scene):
    vol, tf, cam, brick, shading, step, _ = scene
    plan = make_plan(vol, cam, tf, brick)
    bad, report = check_plan(vol, cam, plan, step=step)
    assert bad == 0, report
