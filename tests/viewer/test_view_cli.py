"""`lfdvr view` from the command line: several INPUT paths (a glob the shell expanded) are
a sequence, a calibration implies its display, and every transfer-function preset is in
`--help` and the page's menu (a CT preset in its own Hounsfield units, as lfdvr render)."""

from __future__ import annotations

import json
import types

import numpy as np
import pytest
from conftest import small_viewer

import lfdvr.viewer as viewer_pkg
from lfdvr._transfer import ALIASES, preset_names
from lfdvr.cli import main
from lfdvr.viewer.rig import PRESETS

EVERY_PRESET = [n for n in preset_names() if n not in ALIASES]


@pytest.fixture
def served(monkeypatch):
    """Runs `lfdvr view ...` up to serving: what it would serve, then Ctrl-C."""
    seen = {}

    def fake_view(steps, camera, tf, **kw):
        seen.update(steps=steps, camera=camera, tf=tf, **kw)
        player = types.SimpleNamespace(set_fps=lambda fps: None)
        server = types.SimpleNamespace(player=player)
        return types.SimpleNamespace(server=server, url="http://x/", close=lambda: None)

    def interrupt(seconds):
        raise KeyboardInterrupt

    monkeypatch.setattr(viewer_pkg, "view", fake_view)
    monkeypatch.setattr("time.sleep", interrupt)
    return seen


def test_several_input_paths_are_a_sequence(tmp_path, served):
    files = []
    for i in range(3):
        files.append(str(tmp_path / f"f_{i:02d}.npy"))
        np.save(files[-1], np.full((6, 6, 6), float(i), np.float32))
    assert main(["view", *files, "--no-browser"]) == 130  # served until Ctrl-C
    steps = served["steps"]
    assert [float(steps.get(i).data.max()) for i in range(3)] == [0.0, 1.0, 2.0]


def _calibration(path, serial):
    values = dict(pitch=52.58, slope=-7.2, center=0.56, DPI=324.0, screenW=1536.0)
    values.update(screenH=2048.0, flipImageX=0.0, flipImageY=0.0, invView=1.0, viewCone=40.0)
    doc = {k: {"value": v} for k, v in values.items()}
    doc["serial"] = serial
    path.write_text(json.dumps(doc))
    return str(path)


def test_a_calibration_implies_its_display(tmp_path, served):
    cal = _calibration(tmp_path / "visual.json", "LKG-E01234")  # a Go
    assert main(["view", "--scene", "heart", "--size", "12", "--calibration", cal]) == 130
    assert served["quilt"] == (11, 6) and served["camera"].views == (66, 1)
    assert served["calibration"]["serial"] == "LKG-E01234"


def test_an_explicit_rig_wins_over_the_calibration(tmp_path, served):
    cal = _calibration(tmp_path / "visual.json", "LKG-E01234")
    argv = ["view", "--scene", "heart", "--size", "12", "--calibration", cal, "--quilt", "4x2"]
    assert main(argv) == 130
    assert served["quilt"] == (4, 2)


def test_a_calibration_and_another_device_are_refused(tmp_path, served, capsys):
    cal = _calibration(tmp_path / "visual.json", "LKG-E01234")
    argv = ["view", "--scene", "heart", "--calibration", cal, "--device", "portrait"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(
        f"lfdvr: error: --calibration {cal} is of a Looking Glass Go (serial LKG-E01234), "
        "--device portrait is a Looking Glass Portrait"
    )
    assert "steps" not in served


@pytest.mark.parametrize("command", ["render", "view"])
def test_help_lists_every_preset(command, capsys):
    assert main([command, "--help"]) == 0
    text = "".join(capsys.readouterr().out.split())  # argparse wraps at hyphens too
    for name in EVERY_PRESET:
        assert name in text, name


def test_the_pages_menu_has_every_preset_and_a_ct_preset_keeps_its_units():
    assert list(PRESETS) == EVERY_PRESET
    handle = small_viewer()
    try:
        server = handle.server
        assert server.info()["presets"] == EVERY_PRESET
        data_range = server.tf_edit.value_range
        server.apply("tf", {"preset": "ct-bone"})
        assert server.tf_edit.value_range == (100.0, 2000.0)  # Hounsfield units
        server.apply("tf", {"preset": "ct-lung", "range": [-900.0, -200.0]})
        assert server.tf_edit.value_range == (-900.0, -200.0)  # a range given wins
        server.apply("tf", {"preset": "fire"})
        assert server.tf_edit.value_range == (-900.0, -200.0)  # fire has none of its own
        assert data_range != (100.0, 2000.0)
    finally:
        handle.close()


def test_a_starting_preset_outside_the_menu_is_added_to_it():
    pytest.importorskip("matplotlib")
    import lfdvr
    from lfdvr.viewer import Steps

    steps = Steps.scene("heart", 16, 1)
    cam = lfdvr.LightFieldCamera.orbit(steps.get(0), views=(4, 1), view_size=(16, 16))
    h = lfdvr.view(steps, cam, "viridis", backend="cpu", playing=False)
    try:
        assert h.server.info()["presets"] == EVERY_PRESET + ["viridis"]
    finally:
        h.close()
    h = lfdvr.view(steps, cam, "ct-soft-tissue", backend="cpu", playing=False)
    try:
        assert h.server.tf_edit.value_range == (-300.0, 1500.0)
    finally:
        h.close()


def test_the_page_menu_shows_every_preset(page):
    handle = small_viewer()
    try:
        page.goto(handle.url)
        page.wait_for_function("window.lfv && lfv.state", timeout=30_000)
        shown = page.eval_on_selector_all("#preset option", "os => os.map(o => o.value)")
        assert shown == EVERY_PRESET
    finally:
        handle.close()
