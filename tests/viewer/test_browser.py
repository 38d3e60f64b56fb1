"""The page in real headless Chromium: it shows the light field, switches views on the
client, and its playback and TF controls reach the stream."""

from __future__ import annotations

import os

import pytest
from conftest import small_viewer

CANVAS_DIGEST = """() => {
  const c = document.getElementById('view');
  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
  let sum = 0, hash = 0;
  for (let i = 0; i < d.length; i++) {
    if (i % 4 !== 3) sum += d[i];
    hash = (hash * 31 + d[i]) | 0;
  }
  return [sum, hash];
}"""


@pytest.fixture(scope="module")
def viewer():
    handle = small_viewer()
    yield handle
    handle.close()


def opened(page, viewer):
    page.goto(viewer.url)
    page.wait_for_function("window.lfv && lfv.frames > 0 && lfv.state", timeout=30_000)
    return page


def frame_id(page):
    return page.evaluate("lfv.header.frame")


def wait_for_frame_after(page, fid, condition="true"):
    page.wait_for_function(f"lfv.header.frame > {fid} && ({condition})", timeout=30_000)


def test_the_page_shows_a_light_field(page, viewer):
    opened(page, viewer)
    total, _ = page.evaluate(CANVAS_DIGEST)
    assert total > 0, "the canvas is black"
    header = page.evaluate("lfv.header")
    assert header["views"] == [8, 1] and header["layout"] == {
        "order": "quilt",
        "cols": 4,
        "rows": 2,
    }
    assert "light fields/s" in page.inner_text("#overlay")
    assert not page.errors
    folder = os.environ.get("LFDVR_TEST_ARTIFACTS", os.path.join("out", "test-artifacts"))
    os.makedirs(folder, exist_ok=True)
    page.screenshot(path=os.path.join(folder, "viewer.png"))


def test_moving_the_pointer_shows_another_view_without_a_server_frame(page, viewer):
    opened(page, viewer)
    box = page.locator("#view").bounding_box()
    page.mouse.move(box["x"] + box["width"] * 0.9, box["y"] + box["height"] / 2)
    page.wait_for_function("lfv.view[0] === 7")
    frames, fid, right = page.evaluate("lfv.frames"), frame_id(page), page.evaluate(CANVAS_DIGEST)
    page.mouse.move(box["x"] + box["width"] * 0.05, box["y"] + box["height"] / 2)
    page.wait_for_function("lfv.view[0] === 0")
    left = page.evaluate(CANVAS_DIGEST)
    assert left != right, "the leftmost and rightmost views look the same"
    assert page.evaluate("lfv.frames") == frames and frame_id(page) == fid
    assert page.evaluate("lfv.switchMs") is not None
    page.keyboard.press("ArrowRight")
    assert page.evaluate("lfv.view[0]") == 1
    assert page.evaluate(CANVAS_DIGEST) not in (left, right)


def test_a_tf_change_shows_different_pixels_in_a_later_frame(page, viewer):
    opened(page, viewer)
    before, fid = page.evaluate(CANVAS_DIGEST), frame_id(page)
    page.select_option("#preset", "cool")
    wait_for_frame_after(page, fid, "lfv.state.tf.preset === 'cool'")
    page.wait_for_function(f"lfv.header.frame > {fid} && lfv.header.full")
    assert page.evaluate(CANVAS_DIGEST) != before
    page.select_option("#preset", "fire")
    page.wait_for_function("lfv.state.tf.preset === 'fire'")


def test_play_pause_step_and_scrub(page, viewer):
    opened(page, viewer)
    assert page.evaluate("lfv.state.playing") is False
    page.click("#play")
    start = page.evaluate("lfv.header.step")
    page.wait_for_function(f"lfv.header.step !== {start} && lfv.state.playing", timeout=30_000)
    page.click("#play")  # pause
    page.wait_for_function("lfv.state.playing === false")
    page.evaluate("""() => { const s = document.getElementById('scrub');
        s.value = 5; s.dispatchEvent(new Event('input'));
        s.dispatchEvent(new Event('change')); }""")
    page.wait_for_function("lfv.header.step === 5 && lfv.state.step === 5", timeout=30_000)
    assert "step 5 / 7" in page.inner_text("#steplabel")
    page.click("#next")
    page.wait_for_function("lfv.header.step === 6", timeout=30_000)
    page.click("#prev")
    page.wait_for_function("lfv.header.step === 5", timeout=30_000)
    assert page.evaluate("lfv.state.playing") is False


def test_dragging_orbits_at_reduced_size_then_refines(page, viewer):
    opened(page, viewer)
    fid, azimuth = frame_id(page), page.evaluate("lfv.state.camera.azimuth")
    box = page.locator("#view").bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    page.evaluate(
        "window.lfvReduced = false; window.lfvCheck = setInterval(() => "
        "{ if (lfv.header && !lfv.header.full) window.lfvReduced = true; }, 5)"
    )
    for k in range(1, 8):
        page.mouse.move(x + 12 * k, y)
        page.wait_for_timeout(40)
    page.wait_for_function("window.lfvReduced", timeout=30_000)
    page.mouse.up()
    page.wait_for_function(f"lfv.header.frame > {fid} && lfv.header.full", timeout=30_000)
    assert page.evaluate("lfv.state.camera.azimuth") != azimuth
