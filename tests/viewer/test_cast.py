"""The page's Looking Glass controls: "show on Looking Glass" renders the light field as a
quilt and hands it to Bridge (a stand-in on loopback), or says why it cannot; the view
filter, focus and dimming controls reach the interleave."""

from __future__ import annotations

import pytest
from conftest import small_viewer
from test_bridge import CALIBRATION, StandIn

from lfdvr.io.writers import read_quilt_metadata


def opened(page, handle):
    page.goto(handle.url)
    page.wait_for_function("window.lfv && lfv.frames > 0 && lfv.state", timeout=30_000)


def test_the_cast_button_shows_the_quilt_through_bridge(page, bridge_url):
    handle = small_viewer()
    try:
        opened(page, handle)
        assert page.is_visible("#cast")
        page.click("#cast")
        page.wait_for_function(
            "document.getElementById('caststatus').textContent.startsWith('shown')",
            timeout=30_000,
        )
        entry = dict(StandIn.log)["insert_playlist_entry"]
        assert (entry["cols"], entry["rows"], entry["view_count"]) == (4, 2, 8)
        assert entry["aspect"] == pytest.approx(48 / 64)
        meta = read_quilt_metadata(entry["uri"])  # the file Bridge was given, complete
        assert (meta["LKGColumns"], meta["LKGRows"], meta["LKGNumViews"]) == (4, 2, 8)
        assert [c for c, _ in StandIn.log][-1] == "play_playlist"
        assert not page.is_disabled("#cast")
    finally:
        handle.close()


def test_without_bridge_the_page_says_so(page, monkeypatch):
    monkeypatch.setenv("LFDVR_BRIDGE_URL", "http://127.0.0.1:9")  # nothing listens there
    handle = small_viewer()
    try:
        opened(page, handle)
        page.click("#cast")
        page.wait_for_function("lfv.lastError && lfv.lastError.request === 'cast'")
        assert "Bridge" in page.inner_text("#error")
        assert not page.is_disabled("#cast")
        assert handle.server.caster.casts == 0
    finally:
        handle.close()


def test_a_grid_rig_has_no_cast_button_and_the_server_refuses_a_cast(page):
    import lfdvr
    from lfdvr.viewer import Steps

    steps = Steps.scene("supernova", 16, 1)
    cam = lfdvr.LightFieldCamera.orbit(steps.get(0), views=(3, 2), view_size=(24, 24))
    handle = lfdvr.view(steps, cam, backend="cpu", playing=False)
    try:
        opened(page, handle)
        assert not page.is_visible("#cast")
        page.evaluate("lfv.send({type: 'cast'})")
        page.wait_for_function("lfv.lastError && lfv.lastError.request === 'cast'")
        assert "needs a quilt" in page.inner_text("#error")
    finally:
        handle.close()


def test_the_interleave_controls_reach_the_shader(page):
    calibration = {**CALIBRATION, "screenW": {"value": 256.0}, "screenH": {"value": 320.0}}
    handle = small_viewer(calibration=calibration)
    try:
        opened(page, handle)
        assert page.is_visible("#lkgopts")

        def shown_with(filt, focus, toggle_dimming):
            # Set in the side panel, then shown full-window (which covers the panel).
            page.select_option("#mode", "view")
            page.select_option("#lkgfilter", filt)
            page.eval_on_selector("#lkgfocus", f"e => {{ e.value = {focus}; e.oninput(); }}")
            if toggle_dimming:
                page.click("#lkgdimming")
            page.select_option("#mode", "lkg")
            page.wait_for_function("lfv.lenticular && lfv.lenticular.uniforms")
            return page.evaluate("lfv.lenticular.uniforms")

        u = shown_with("", 0, False)
        assert u["filterMode"] == 1 and u["focus"] == 0  # the display's default: linear
        dimmed = u["dimming"]
        u = shown_with("gaussian", 0.02, True)
        assert u["filterMode"] == 2 and u["focus"] == pytest.approx(0.02)
        assert u["dimming"] == 1 - dimmed
        assert shown_with("", 0.02, False)["filterMode"] == 1  # the display's own again
        assert not page.errors
    finally:
        handle.close()
