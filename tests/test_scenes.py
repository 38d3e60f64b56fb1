"""Procedural scenes: determinism, ranges, geometry, time dependence, speed."""

import sys
import types
from pathlib import Path

import numpy as np
import pytest

SRC = Path(__file__).resolve().parents[1] / "src"


def _import_scenes():
    """lfdvr.scenes, without the compiled core if the package cannot be imported."""
    try:
        from lfdvr import scenes

        return scenes
    except ImportError:
        for k in [k for k in sys.modules if k == "lfdvr" or k.startswith("lfdvr.")]:
            del sys.modules[k]
    if str(SRC) not in sys.path:
        sys.path.insert(0, str(SRC))
    try:
        from lfdvr import scenes

        return scenes
    except ImportError:
        for k in [k for k in sys.modules if k == "lfdvr" or k.startswith("lfdvr.")]:
            del sys.modules[k]
    pkg = types.ModuleType("lfdvr")
    pkg.__path__ = [str(SRC / "lfdvr")]
    sys.modules["lfdvr"] = pkg
    from lfdvr import scenes

    return scenes


scenes = _import_scenes()


@pytest.mark.parametrize("name", ["supernova", "heart", "vortex", "marschner_lobb"])
def test_scene_basic(name):
    v = scenes.get(name, size=24)
    assert v.data.shape == (24, 24, 24)
    assert np.all(np.isfinite(v.data.astype(np.float64)))
    # centred at 0, longest axis spans [-1, 1]
    np.testing.assert_allclose(v.center, 0, atol=1e-12)
    np.testing.assert_allclose(v.extent, 2.0)
    again = scenes.get(name, size=24)
    np.testing.assert_array_equal(v.data, again.data)  # deterministic
    assert v.data.max() > v.data.min()


def test_dtypes_and_ranges():
    s = scenes.supernova(32, t=0.3)
    assert s.data.dtype == np.float32 and s.data.min() >= 0 and s.data.max() <= 1
    assert scenes.supernova(16, dtype=np.uint8).data.dtype == np.uint8
    assert scenes.supernova(16, dtype=np.float16).data.dtype == np.float16
    h = scenes.heart(32)
    assert h.data.dtype == np.uint8 and h.data.max() > 100
    assert scenes.vortex(32).data.dtype == np.float32
    m = scenes.marschner_lobb()
    assert m.data.shape == (41, 41, 41) and m.data.dtype == np.float32
    assert 0 <= m.data.min() and m.data.max() <= 1


def test_non_cubic_sizes():
    v = scenes.supernova((32, 24, 16))
    assert v.data.shape == (16, 24, 32)
    np.testing.assert_allclose(v.spacing, 2 / 31)
    np.testing.assert_allclose(v.center, 0, atol=1e-12)
    m = scenes.marschner_lobb((21, 11, 5))
    np.testing.assert_allclose(m.spacing, (2 / 20, 2 / 10, 2 / 4))
    np.testing.assert_allclose(m.origin, -1)
    with pytest.raises(ValueError):
        scenes.vortex((1, 8, 8))


def test_marschner_lobb_formula():
    m = scenes.marschner_lobb(41)
    x = y = z = np.linspace(-1, 1, 41)
    k, j, i = 7, 20, 33
    r = np.hypot(x[i], y[j])
    ref = (
        1 - np.sin(np.pi * z[k] / 2) + 0.25 * (1 + np.cos(12 * np.pi * np.cos(np.pi * r / 2)))
    ) / 2.5
    assert m.data[k, j, i] == pytest.approx(ref, abs=1e-6)


def test_time_dependence():
    def radius(v):
        d = v.data.astype(np.float64)
        nz, ny, nx = d.shape
        zz, yy, xx = np.meshgrid(
            *[v.origin[a] + v.spacing[a] * np.arange(n) for a, n in ((2, nz), (1, ny), (0, nx))],
            indexing="ij",
        )
        r = np.sqrt(xx**2 + yy**2 + zz**2)
        return (d * r).sum() / d.sum()

    s0, s1 = scenes.supernova(40, t=0.0), scenes.supernova(40, t=1.0)
    assert radius(s1) > radius(s0) + 0.2  # the shell expands
    h0, h5, h1 = (scenes.heart(32, t=t).data for t in (0.0, 0.5, 1.0))
    np.testing.assert_array_equal(h0, h1)  # period 1
    assert np.mean(h0 != h5) > 0.01
    v0, v1 = scenes.vortex(32, t=0.0), scenes.vortex(32, t=1.0)
    cy = [
        (v.data.sum(axis=(0, 2)) * (v.origin[1] + v.spacing[1] * np.arange(32))).sum()
        / v.data.sum()
        for v in (v0, v1)
    ]
    assert cy[1] > cy[0] + 0.5  # the ring travels along +y
    seq = list(scenes.supernova_sequence(16, 3))
    assert len(seq) == 3
    np.testing.assert_array_equal(seq[2].data, scenes.supernova(16, t=1.0).data)


def test_get_unknown_lists_names():
    with pytest.raises(ValueError, match="heart.*marschner_lobb.*supernova.*vortex"):
        scenes.get("teapot")
    assert set(scenes.SCENES) == {"supernova", "heart", "vortex", "marschner_lobb"}


def test_supernova_large_smoke():
    # docs/conventions.md: tests never assert timings; 256^3 takes ~0.6 s (see the report / bench)
    v = scenes.supernova(96, t=0.5)
    assert v.data.shape == (96, 96, 96) and float(v.data.max()) > 0.5
