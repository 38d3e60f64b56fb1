"""Transfer functions: presets (built-in, matplotlib, modality), ranges, immutability."""

import json

import numpy as np
import pytest

import lfdvr
from lfdvr._transfer import TransferSpec, load_transfer_function, percentile_range, preset_names


def _old_formulas():
    # The four built-in tables as they were first defined: they must not change by a bit.
    u = np.linspace(0.0, 1.0, 256)
    tables = {
        "fire": (
            np.stack([np.clip(3 * u, 0, 1), np.clip(3 * u - 1, 0, 1), np.clip(3 * u - 2, 0, 1)], 1),
            np.clip((u - 0.15) / 0.85, 0, 1) ** 1.5 * 0.3,
        ),
        "bone": (
            np.stack([0.9 * u + 0.1, 0.85 * u + 0.1, 0.75 * u + 0.1], 1),
            np.clip((u - 0.3) / 0.7, 0, 1) * 0.5,
        ),
        "cool": (np.stack([u, 1 - u, np.ones_like(u)], 1), np.clip((u - 0.1) / 0.9, 0, 1) * 0.4),
        "grey": (np.stack([u, u, u], 1), u * 0.3),
    }
    return {k: np.column_stack([rgb, a]).astype(np.float32) for k, (rgb, a) in tables.items()}


@pytest.mark.parametrize("name", ["fire", "bone", "cool", "grey"])
def test_builtin_presets_are_bitwise_unchanged(name):
    tf = lfdvr.TransferFunction.preset(name)
    assert tf.table.tobytes() == _old_formulas()[name].tobytes()
    assert tf.value_range == (0.0, 1.0)


def test_gray_is_grey():
    assert (
        lfdvr.TransferFunction.preset("gray").table.tobytes()
        == lfdvr.TransferFunction.preset("grey").table.tobytes()
    )


def test_every_matplotlib_colormap_name_works():
    matplotlib = pytest.importorskip("matplotlib")
    for name in ["viridis", "magma", "inferno", "gray_r", "coolwarm", "turbo"]:
        tf = lfdvr.TransferFunction.preset(name, value_range=(-1, 1))
        expected = matplotlib.colormaps[name](np.linspace(0, 1, 256))[:, :3]
        assert np.allclose(tf.table[:, :3], expected, atol=1e-6)
        assert tf.table[0, 3] == 0 and tf.table[-1, 3] > 0 and tf.value_range == (-1.0, 1.0)
    assert len(list(matplotlib.colormaps)) > 100  # and so the rest


def alpha_at(tf, value):
    lo, hi = tf.value_range
    u = np.clip((value - lo) / (hi - lo), 0, 1) * (len(tf.table) - 1)
    return np.interp(u, np.arange(len(tf.table)), tf.table[:, 3])


def test_ct_presets_are_in_hounsfield_units():
    bone = lfdvr.TransferFunction.preset("ct-bone")
    assert bone.value_range[0] >= 0 and bone.value_range[1] >= 1000
    assert alpha_at(bone, -1000) == 0 and alpha_at(bone, 40) == 0 and alpha_at(bone, 1000) > 0.5
    lung = lfdvr.TransferFunction.preset("ct-lung")
    assert -1000 <= lung.value_range[0] < lung.value_range[1] <= 0
    assert alpha_at(lung, -1000) == 0 and alpha_at(lung, -600) > 0 and alpha_at(lung, 400) == 0
    soft = lfdvr.TransferFunction.preset("ct-soft-tissue")
    assert alpha_at(soft, -1000) == 0 and alpha_at(soft, 40) > 0


def test_relative_modality_presets_take_the_data_range():
    for name in ("mr-default", "ultrasound"):
        assert TransferSpec(name).own_range is None
        assert lfdvr.TransferFunction.preset(name, value_range=(0, 900)).value_range == (0, 900)
    assert TransferSpec("ct-bone").own_range == lfdvr.TransferFunction.preset("ct-bone").value_range


def test_unknown_names_list_the_choices():
    with pytest.raises(ValueError, match="ct-bone.*matplotlib"):
        lfdvr.TransferFunction.preset("nosuch")
    assert {"gray", "ct-lung", "ultrasound"} <= set(preset_names())


def test_percentile_range_ignores_nan_and_a_hot_voxel():
    rng = np.random.default_rng(1)
    data = rng.random((20, 20, 20)).astype(np.float32)
    data[0, 0, 0] = 1e6
    data[1, 1, 1] = np.nan
    data[2, 2, 2] = np.inf
    lo, hi = percentile_range(data)
    assert 0 <= lo < 0.01 and 0.99 < hi <= 1.0
    assert percentile_range(np.full((4, 4, 4), 3, np.uint8)) == (3.0, 4.0)
    assert percentile_range(np.full((4, 4, 4), np.nan, np.float32)) == (0.0, 1.0)
    big = np.arange(2**23, dtype=np.float32)  # subsampled, still right
    assert percentile_range(big)[1] == pytest.approx(0.995 * 2**23, rel=1e-3)


def test_json_range_is_respected_and_an_explicit_range_wins(tmp_path):
    path = tmp_path / "tf.json"
    path.write_text(json.dumps({"table": [[0, 0, 0, 0], [1, 1, 1, 1]], "range": [10, 20]}))
    called = []
    fallback = lambda: called.append(1) or (0.0, 1.0)  # noqa: E731
    assert load_transfer_function(str(path), fallback_range=fallback).value_range == (10, 20)
    assert not called  # the data's range is not even computed
    assert load_transfer_function(str(path), (1, 2)).value_range == (1, 2)
    assert load_transfer_function("fire", fallback_range=fallback).value_range == (0, 1)
    assert called
    path.write_text(json.dumps({"table": [[0, 0, 0, 0], [1, 1, 1, 1]], "range": [5, 5]}))
    with pytest.raises(ValueError, match="lo < hi"):
        TransferSpec(str(path))


def test_transfer_function_is_immutable_and_replace_revalidates():
    tf = lfdvr.TransferFunction.preset("fire")
    with pytest.raises(AttributeError, match="immutable"):
        tf.value_range = (0.5, 0.5)
    with pytest.raises(AttributeError, match="immutable"):
        tf.table = np.full((2, 4), np.nan)
    with pytest.raises(ValueError, match="read-only"):
        tf.table[0, 0] = np.nan
    with pytest.raises(ValueError, match="lo < hi"):
        tf.replace(value_range=(0.5, 0.5))
    with pytest.raises(ValueError, match="finite"):
        tf.replace(table=np.full((2, 4), np.nan))
    wider = tf.replace(value_range=(-1, 2))
    assert wider.value_range == (-1.0, 2.0) and tf.value_range == (0.0, 1.0)
    source = np.ones((3, 4))
    own = lfdvr.TransferFunction(source)
    source[:] = np.nan  # the caller's array is not the table
    assert np.all(own.table == 1)


def test_value_range_must_be_a_float32_interval():
    with pytest.raises(ValueError, match="float32"):
        lfdvr.TransferFunction(np.ones((2, 4)), (-1e300, 1e300))
    with pytest.raises(ValueError, match="float32"):
        lfdvr.TransferFunction(np.ones((2, 4)), (1.0, 1.0 + 1e-12))
