"""The page's WebGL2 lenticular interleave against an independent numpy implementation.

A synthetic quilt whose tiles are flat colours encoding their index is interleaved
in headless Chromium; for every sub-pixel read back with readPixels, the tile it
came from must be the one numpy predicts from the calibration formula.
"""

from __future__ import annotations

import base64
import io

import numpy as np
import pytest
from conftest import small_viewer

LEVEL = 3  # tile k has the colour (3k, 3k, 3k): 85 tiles fit in 8 bits

# Calibrations shaped like a Looking Glass Portrait's and Go's (visual.json layout).
PORTRAIT = {
    "pitch": {"value": 52.58},
    "slope": {"value": -7.22},
    "center": {"value": 0.177},
    "DPI": {"value": 324.0},
    "screenW": {"value": 1536.0},
    "screenH": {"value": 2048.0},
    "invView": {"value": 1.0},
    "flipImageX": {"value": 0.0},
    "flipImageY": {"value": 0.0},
    "viewCone": {"value": 40.0},
}
GO = {
    "pitch": {"value": 80.7},
    "slope": {"value": -6.45},
    "center": {"value": 0.42},
    "DPI": {"value": 491.0},
    "screenW": {"value": 1440.0},
    "screenH": {"value": 2560.0},
    "invView": {"value": 1.0},
    "flipImageX": {"value": 0.0},
    "flipImageY": {"value": 0.0},
    "viewCone": {"value": 40.0},
}
CASES = [("portrait", PORTRAIT, (8, 6)), ("go", GO, (11, 6))]

INTERLEAVE = """async ([quiltUrl, doc, cols, rows]) => {
  const { Lenticular, parseCalibration } = await import(location.origin + '/static/lenticular.js');
  const cal = parseCalibration(doc);
  const img = new Image();
  img.src = quiltUrl;
  await img.decode();
  const canvas = document.createElement('canvas');
  canvas.width = cal.screenW; canvas.height = cal.screenH;
  const lent = new Lenticular(canvas);
  lent.setCalibration(cal);
  lent.setQuilt(await createImageBitmap(img), cols, rows, cols * rows);
  lent.draw();
  const gl = lent.gl, px = new Uint8Array(canvas.width * canvas.height * 4);
  gl.readPixels(0, 0, canvas.width, canvas.height, gl.RGBA, gl.UNSIGNED_BYTE, px);
  let s = '';
  for (let i = 0; i < px.length; i += 0x8000)
    s += String.fromCharCode.apply(null, px.subarray(i, i + 0x8000));
  return btoa(s);
}"""


def quilt_png(cols, rows, tile=(24, 32)) -> str:
    """A quilt whose tile k (0 bottom-left, left to right, then up) is flat grey 3k."""
    from PIL import Image

    W, H = tile
    q = np.zeros((rows * H, cols * W, 3), np.uint8)
    for k in range(cols * rows):
        top = (rows - 1 - k // cols) * H
        q[top : top + H, (k % cols) * W : (k % cols + 1) * W] = LEVEL * k
    buf = io.BytesIO()
    Image.fromarray(q).save(buf, format="PNG")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def predicted_tiles(cal: dict, n: int):
    """numpy, float64, from the formula: the view of every (row from the bottom, x, channel)
    and how far (in views) each lies from a view boundary."""
    v = lambda k: float(cal[k]["value"])  # noqa: E731
    W, H = int(v("screenW")), int(v("screenH"))
    pitch = v("pitch") * v("screenW") / v("DPI") * np.cos(np.arctan(1.0 / v("slope")))
    tilt = v("screenH") / (v("screenW") * v("slope"))
    subp = 1.0 / (3.0 * v("screenW"))
    if v("flipImageX") > 0.5:
        tilt, subp = -tilt, -subp
    x = (np.arange(W) + 0.5) / W
    y = (np.arange(H) + 0.5) / H
    across = (x[:, None] + np.arange(3)[None, :] * subp) * pitch  # (W, 3)
    down = y * tilt * pitch - v("center")  # (H,)
    t = across[None, :, :] + down[:, None, None]
    t -= np.floor(t)  # the phase
    if v("invView") > 0.5:
        np.subtract(1.0, t, out=t)
    t *= n
    views = np.minimum(t.astype(np.int64), n - 1)  # floor: t >= 0
    edge = np.abs(t - np.rint(t))  # distance to the nearest boundary, in views
    return views, edge


@pytest.fixture(scope="module")
def viewer():
    handle = small_viewer()
    yield handle
    handle.close()


# flipImageX changes which tile a sub-pixel takes; flipImageY only where in the tile it
# samples (invisible with flat tiles), so it rides along with flipImageX here.
@pytest.mark.parametrize("flip", [0.0, 1.0], ids=["unflipped", "flipped"])
@pytest.mark.parametrize("name, calibration, tiles", CASES, ids=[c[0] for c in CASES])
def test_the_shader_picks_the_tile_numpy_predicts(page, viewer, name, calibration, tiles, flip):
    cal = {**calibration, "flipImageX": {"value": flip}, "flipImageY": {"value": flip}}
    cols, rows = tiles
    n = cols * rows
    page.goto(viewer.url)
    raw = base64.b64decode(page.evaluate(INTERLEAVE, [quilt_png(cols, rows), cal, cols, rows]))
    W, H = int(cal["screenW"]["value"]), int(cal["screenH"]["value"])
    pixels = np.frombuffer(raw, np.uint8).reshape(H, W, 4)  # readPixels: bottom row first
    got = pixels[..., :3].astype(int)
    assert np.all(got % LEVEL == 0), "a sub-pixel mixes tiles (filtering across a tile edge)"
    got //= LEVEL
    want, edge = predicted_tiles(cal, n)
    # float32 in the shader against float64 here: within 0.02 views of a boundary either
    # neighbour is right (the phase wraps from view n-1 to view 0).
    clear = edge > 0.02
    assert clear.mean() > 0.95
    wrong = clear & (got != want)
    assert not wrong.any(), (
        f"{wrong.sum()} sub-pixels picked the wrong tile, first at {np.argwhere(wrong)[0].tolist()}"
    )
    near = ~clear
    ok = (np.abs(got - want) <= 1) | (np.abs(got - want) == n - 1)
    assert ok[near].all()
    assert len(np.unique(got)) == n  # every view appears
