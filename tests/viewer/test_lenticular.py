"""The page's WebGL2 lenticular interleave against numpy.

A synthetic quilt whose tiles are flat colours encoding their index is interleaved
in headless Chromium; for every sub-pixel read back with readPixels, the tile it
came from must be the one numpy predicts from the calibration formula (written out here
for the classic panels), and every sub-pixel's value the one lfdvr.lenticular gives (for
sub-pixel cells, each CellPatternMode, each view filter, dimming, the edge fade and focus).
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

INTERLEAVE = """async ([quiltUrl, doc, cols, rows, options]) => {
  const { Lenticular, parseCalibration } = await import(location.origin + '/static/lenticular.js');
  const cal = parseCalibration(doc);
  const img = new Image();
  img.src = quiltUrl;
  await img.decode();
  const canvas = document.createElement('canvas');
  canvas.width = cal.screenW; canvas.height = cal.screenH;
  const lent = new Lenticular(canvas);
  lent.setCalibration(cal, options);
  lent.setQuilt(await createImageBitmap(img), cols, rows, cols * rows);
  lent.draw();
  const gl = lent.gl, px = new Uint8Array(canvas.width * canvas.height * 4);
  gl.readPixels(0, 0, canvas.width, canvas.height, gl.RGBA, gl.UNSIGNED_BYTE, px);
  let s = '';
  for (let i = 0; i < px.length; i += 0x8000)
    s += String.fromCharCode.apply(null, px.subarray(i, i + 0x8000));
  return btoa(s);
}"""


def flat_quilt(cols, rows, tile=(24, 32)) -> np.ndarray:
    """A quilt whose tile k (0 bottom-left, left to right, then up) is flat grey 3k."""
    W, H = tile
    q = np.zeros((rows * H, cols * W, 3), np.uint8)
    for k in range(cols * rows):
        top = (rows - 1 - k // cols) * H
        q[top : top + H, (k % cols) * W : (k % cols + 1) * W] = LEVEL * k
    return q


def quilt_png(cols, rows, tile=(24, 32), quilt=None) -> str:
    from PIL import Image

    q = flat_quilt(cols, rows, tile) if quilt is None else quilt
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
    options = {"filter": "nearest", "edgeFade": 0}
    url = quilt_png(cols, rows)
    raw = base64.b64decode(page.evaluate(INTERLEAVE, [url, cal, cols, rows, options]))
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


# --- against lfdvr.lenticular: sub-pixel cells, the filters, dimming, edge fade, focus -----

SMALL = (96, 64)  # screenW, screenH: small screens keep these quick
CELLS = [  # four cells unlike each other, in display pixels
    dict(ROffsetX=0.0, ROffsetY=0.0, GOffsetX=0.3333, GOffsetY=0.0, BOffsetX=0.6667, BOffsetY=0.0),
    dict(ROffsetX=0.6667, ROffsetY=0.0, GOffsetX=0.3333, GOffsetY=0.0, BOffsetX=0.0, BOffsetY=0.0),
    dict(ROffsetX=0.0, ROffsetY=0.5, GOffsetX=0.3333, GOffsetY=-0.5, BOffsetX=0.6667, BOffsetY=0.2),
    dict(ROffsetX=0.1, ROffsetY=0.2, GOffsetX=0.5, GOffsetY=-0.2, BOffsetX=0.9, BOffsetY=0.1),
]
SPATIAL = {  # shaped like a 16" Spatial Display's (portrait) visual.json
    **{k: {"value": v} for k, v in dict(pitch=41.2, slope=-9.7, center=0.63, DPI=283.0).items()},
    "invView": {"value": 1.0},
    "flipImageX": {"value": 0.0},
    "flipImageY": {"value": 0.0},
    "flipSubp": {"value": 0.0},
    "viewCone": {"value": 40.0},
    "serial": "LKG-H01234",
    "subpixelCells": CELLS,
}


def small(doc, **values):
    w, h = SMALL
    values = {"screenW": float(w), "screenH": float(h), **values}
    return {**doc, **{k: {"value": v} for k, v in values.items()}}


SMALL_CASES = [("portrait", small(PORTRAIT), (8, 6)), ("go", small(GO, flipSubp=1.0), (11, 6))]
SMALL_CASES += [
    (f"spatial-mode{m}", small(SPATIAL, CellPatternMode=float(m)), (11, 6)) for m in range(5)
]


def readback(page, viewer, quilt, cal, cols, rows, options):
    page.goto(viewer.url)
    url = quilt_png(cols, rows, quilt=quilt)
    raw = base64.b64decode(page.evaluate(INTERLEAVE, [url, cal, cols, rows, options]))
    W, H = int(cal["screenW"]["value"]), int(cal["screenH"]["value"])
    px = np.frombuffer(raw, np.uint8).reshape(H, W, 4)[::-1]  # readPixels: bottom row first
    assert not page.errors, page.errors
    return px[..., :3].astype(np.float64)


@pytest.mark.parametrize("filt", ["nearest", "linear", "gaussian"])
@pytest.mark.parametrize("name, calibration, tiles", SMALL_CASES, ids=[c[0] for c in SMALL_CASES])
def test_the_shader_matches_lenticular_py(page, viewer, name, calibration, tiles, filt):
    from lfdvr import lenticular

    cols, rows = tiles
    n = cols * rows
    dimming = name != "portrait"
    options = {"filter": filt, "dimming": dimming, "edgeFade": 0.05}
    quilt = flat_quilt(cols, rows)
    got = readback(page, viewer, quilt, calibration, cols, rows, options)
    want = lenticular.interleave(
        quilt.astype(np.float32), calibration, cols, rows, filt, dimming=dimming, edge_fade=0.05
    )
    # float32 in the shader against float64: within 0.02 views of where the view jumps (a
    # boundary for nearest, the cone's wrap from the last view to the first for every
    # filter), either side is right.
    t = lenticular.view_map(calibration, cols, rows, "nearest").t * n
    jumps = np.abs(t - np.rint(t)) if filt == "nearest" else np.minimum(t, n - t)
    clear = jumps > 0.02
    assert clear.mean() > 0.9
    err = np.abs(got - want)
    assert err[clear].max() <= 1.0, (
        f"{(err[clear] > 1).sum()} sub-pixels differ, first at "
        f"{np.argwhere(clear & (err > 1))[0].tolist()}"
    )


@pytest.mark.parametrize("focus", [0.0, 0.15])
def test_the_shader_samples_and_focuses_as_lenticular_py(page, viewer, focus):
    from lfdvr import lenticular

    cols, rows = 4, 3
    y, x = np.mgrid[0 : rows * 32, 0 : cols * 24]
    quilt = np.stack([(7 * x) % 256, (5 * y) % 256, (3 * x + 2 * y) % 256], -1).astype(np.uint8)
    cal = small(PORTRAIT, flipImageY=1.0)
    options = {"filter": "linear", "dimming": False, "edgeFade": 0.01, "focus": focus}
    got = readback(page, viewer, quilt, cal, cols, rows, options)
    want = lenticular.interleave(
        quilt.astype(np.float32), cal, cols, rows, "linear", focus=focus, dimming=False
    )
    t = lenticular.view_map(cal, cols, rows, "nearest").t * cols * rows
    clear = np.minimum(t, cols * rows - t) > 0.02
    err = np.abs(got - want)[clear]
    assert np.percentile(err, 99) <= 1.0 and err.max() <= 3.0  # texture filtering's rounding


def test_parse_calibration_passes_the_new_fields_to_the_page(page, viewer):
    from lfdvr.viewer.calibration import parse_calibration

    doc = small(SPATIAL, CellPatternMode=3.0)
    flat = parse_calibration(doc)
    assert flat["CellPatternMode"] == 3 and len(flat["subpixelCells"]) == 4
    assert flat["serial"] == "LKG-H01234" and flat["flipSubp"] == 0
    page.goto(viewer.url)
    js = page.evaluate(
        """async ([doc, flat]) => {
          const m = await import(location.origin + '/static/lenticular.js');
          return [m.parseCalibration(doc), m.parseCalibration(flat), m.defaultOptions(flat)];
        }""",
        [doc, flat],
    )
    assert js[0] == js[1]
    assert js[0]["CellPatternMode"] == 3 and js[0]["subpixelCells"] == flat["subpixelCells"]
    assert js[2]["dimming"] is True and js[2]["filter"] == "linear"
