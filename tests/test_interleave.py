"""lfdvr.lenticular (the Looking Glass interleave) against a second, deliberately plain
implementation: a per-pixel loop over a small screen that reads the calibration itself and
writes every rule out the long way (a tent for the linear filter, all views for the
Gaussian). Quilts of flat tiles, tile k holding the value k, show which views each
sub-pixel took and with which weights."""

from __future__ import annotations

import functools
import json
import math
import os

import numpy as np
import pytest
from calibration import wrap

from lfdvr import lenticular as L
from lfdvr.cli import main
from lfdvr.io.devices import DISPLAYS, NAMES, display, display_for_serial

W, H = 96, 64  # a small screen keeps the loop quick
EDGE = 0.05  # the tests' edge fade (wider than the default, to reach more pixels)


# Shaped like each display's visual.json (pitch, slope, center and DPI of the kind they
# carry), on a small screen.
PORTRAIT = wrap(
    dict(
        pitch=52.58,
        slope=-7.22,
        center=0.177,
        DPI=324.0,
        screenW=W,
        screenH=H,
        invView=1.0,
        flipImageX=0.0,
        flipImageY=0.0,
        viewCone=40.0,
        serial="LKG-PORT-0001",
    )
)
GO = wrap(
    dict(
        pitch=80.7,
        slope=-6.45,
        center=0.42,
        DPI=491.0,
        screenW=W,
        screenH=H,
        invView=1.0,
        flipImageX=0.0,
        flipImageY=0.0,
        flipSubp=0.0,
        viewCone=40.0,
        serial="LKG-E00123",
        subpixelCells=[],
        CellPatternMode=0.0,
    )
)
CELLS = [  # four cells unlike each other, in display pixels
    dict(ROffsetX=0.0, ROffsetY=0.0, GOffsetX=0.3333, GOffsetY=0.0, BOffsetX=0.6667, BOffsetY=0.0),
    dict(ROffsetX=0.6667, ROffsetY=0.0, GOffsetX=0.3333, GOffsetY=0.0, BOffsetX=0.0, BOffsetY=0.0),
    dict(
        ROffsetX=0.0, ROffsetY=0.5, GOffsetX=0.3333, GOffsetY=-0.5, BOffsetX=0.6667, BOffsetY=0.25
    ),
    dict(ROffsetX=0.1, ROffsetY=0.2, GOffsetX=0.5, GOffsetY=-0.2, BOffsetX=0.9, BOffsetY=0.1),
]
SPATIAL = wrap(
    dict(
        pitch=41.2,
        slope=-9.7,
        center=0.63,
        DPI=283.0,
        screenW=W,
        screenH=H,
        invView=1.0,
        flipImageX=0.0,
        flipImageY=0.0,
        flipSubp=0.0,
        viewCone=40.0,
        serial="LKG-H01234",
        subpixelCells=CELLS,
        CellPatternMode=1.0,
    )
)


def with_(doc, **values):
    return {**doc, **wrap(values)}


# (id, calibration, columns, rows)
CASES = [("portrait", PORTRAIT, 8, 6), ("go", GO, 11, 6)] + [
    (f"spatial-mode{m}", with_(SPATIAL, CellPatternMode=float(m)), 11, 6) for m in range(5)
]


# --- the second implementation --------------------------------------------------------------


def plain(doc, cols, rows, filt, edge=EDGE):
    """Dense weights (H, W, 3, N) and the view position t (H, W, 3), rows from the top; the
    dimming factor of each sub-pixel (H, W, 3) and the edge fade of each pixel (H, W, 1)."""

    def val(name, default=None):
        v = doc.get(name, default)
        return v["value"] if isinstance(v, dict) else v

    sw, sh = int(val("screenW")), int(val("screenH"))
    n = cols * rows
    flip = val("flipImageX", 0) > 0.5
    pitch = val("pitch") * sw / val("DPI") * math.cos(math.atan(1 / val("slope")))
    tilt = sh / (sw * val("slope")) * (-1 if flip else 1)
    subp = 1 / (3 * sw) * (-1 if flip else 1)
    cells = val("subpixelCells", []) or []
    mode = int(val("CellPatternMode", 0) or 0)
    weights = np.zeros((sh, sw, 3, n))
    ts = np.zeros((sh, sw, 3))
    dim = np.ones((sh, sw, 3))
    fade = np.ones((sh, sw, 1))
    sigma = 0.01

    def smooth(a, b, x):
        s = min(max((x - a) / (b - a), 0.0), 1.0)
        return s * s * (3 - 2 * s)

    for row in range(sh):
        y = sh - 1 - row  # from the bottom
        for x in range(sw):
            u, v = (x + 0.5) / sw, (y + 0.5) / sh
            if mode == 0:
                cell = 0
            elif mode == 1:
                cell = 0 if x % 2 == y % 2 else 1
            elif mode == 2:
                cell = y % 4
            elif mode == 3:
                cell = (y + 2 * (x % 2)) % 4
            else:
                cell = x % 2
            for c in range(3):
                if cells:
                    cl = cells[cell % len(cells)]
                    name = "RGB"[c]
                    ox = cl[name + "OffsetX"] / sw * (-1 if flip else 1)
                    xc, yc = u + ox, v + cl[name + "OffsetY"] / sh
                else:
                    k = 2 - c if val("flipSubp", 0) > 0.5 else c
                    xc, yc = u + k * subp, v
                phase = (xc + yc * tilt) * pitch - val("center")
                phase -= math.floor(phase)
                t = 1 - phase if val("invView", 0) > 0.5 else phase
                ts[row, x, c] = t
                w = weights[row, x, c]
                if filt == "nearest":
                    w[min(int(t * n), n - 1)] = 1
                elif filt == "linear":  # a tent around each view's centre
                    pos = min(max(t * n, 0.5), n - 0.5)
                    for k in range(n):
                        w[k] = max(0.0, 1 - abs(pos - (k + 0.5)))
                else:  # every view, however far
                    for k in range(n):
                        w[k] = math.exp(-((t - (k + 0.5) / n) ** 2) / (2 * sigma * sigma))
                    w /= w.sum()
                dim[row, x, c] = min(smooth(0.05, 0.2, t), 1 - smooth(0.8, 0.95, t))
            fu = min(smooth(0, edge, u), smooth(0, edge, 1 - u))
            fade[row, x] = fu * min(smooth(0, edge, v), smooth(0, edge, 1 - v))
    return weights, ts, dim, fade


@functools.cache
def plain_case(name, filt):
    doc, cols, rows = {c[0]: c[1:] for c in CASES}[name]
    return plain(doc, cols, rows, filt)


def dense(vm: L.ViewMap, n):
    out = np.zeros(vm.views.shape[:3] + (n,))
    idx = np.indices(vm.views.shape)
    np.add.at(out, (idx[0], idx[1], idx[2], vm.views), vm.weights)
    return out


def flat_quilt(cols, rows, tile=(12, 10), channels=3, dtype=np.float32, scale=1.0):
    """Tile k (0 bottom-left, left to right, then up) holds the value scale * k."""
    tw, th = tile
    q = np.zeros((rows * th, cols * tw, channels), dtype)
    for k in range(cols * rows):
        top = (rows - 1 - k // cols) * th
        q[top : top + th, (k % cols) * tw : (k % cols + 1) * tw, :3] = scale * k
    if channels == 4:
        q[..., 3] = 1 if dtype != np.uint8 else 255
    return q


def settled(t, n, filt):
    """Sub-pixels away from where float rounding could choose differently: a view boundary
    (nearest) or the cone's wrap from the last view to the first (every filter)."""
    tn = t * n
    near_wrap = (t < 1e-9) | (t > 1 - 1e-9)
    if filt == "nearest":
        return ~near_wrap & (np.abs(tn - np.rint(tn)) > 1e-7)
    return ~near_wrap


# --- the view map ---------------------------------------------------------------------------


@pytest.mark.parametrize("filt", L.FILTERS)
@pytest.mark.parametrize("name, doc, cols, rows", CASES, ids=[c[0] for c in CASES])
def test_view_map_matches_the_plain_implementation(name, doc, cols, rows, filt):
    n = cols * rows
    want, t, dim, _ = plain_case(name, filt)
    vm = L.view_map(doc, cols, rows, filt, dimming=True)
    assert vm.views.shape[:3] == (H, W, 3)
    np.testing.assert_allclose(vm.t, t, atol=1e-12)
    np.testing.assert_allclose(vm.weights.sum(-1), 1.0, atol=1e-12)
    got = dense(vm, n)
    ok = settled(t, n, filt)
    assert ok.mean() > 0.99
    # the Gaussian here weighs every view; lenticular's only those within 4 sigma
    atol = 1e-3 if filt == "gaussian" else 1e-9
    np.testing.assert_allclose(got[ok], want[ok], atol=atol)
    np.testing.assert_allclose(vm.dimming, dim, atol=1e-12)
    assert len(np.unique(vm.views[vm.weights > 0.5])) > n // 2  # views spread over the cone


@pytest.mark.parametrize("filt", L.FILTERS)
@pytest.mark.parametrize("name, doc, cols, rows", CASES, ids=[c[0] for c in CASES])
def test_interleave_of_flat_tiles_matches_the_plain_implementation(name, doc, cols, rows, filt):
    n = cols * rows
    dimming = name != "portrait"
    want_w, t, dim, fade = plain_case(name, filt)
    want = (want_w * np.arange(n)).sum(-1) * (dim if dimming else 1) * fade
    quilt = flat_quilt(cols, rows)
    got = L.interleave(quilt, doc, cols, rows, filt, dimming=dimming, edge_fade=EDGE)
    assert got.shape == (H, W, 3) and got.dtype == np.float32
    ok = settled(t, n, filt)
    atol = 2e-3 * n if filt == "gaussian" else 1e-4
    np.testing.assert_allclose(got[ok], want[ok], atol=atol)


def test_each_cell_pattern_picks_its_cells():
    # with cells that differ, each pattern gives another mapping
    maps = [
        L.view_map(with_(SPATIAL, CellPatternMode=float(m)), 11, 6, "nearest") for m in range(5)
    ]
    for a in range(5):
        for b in range(a + 1, 5):
            assert (maps[a].views != maps[b].views).any(), (a, b)


@pytest.mark.parametrize("mode", range(5))
def test_cells_at_thirds_reproduce_the_classic_stripe(mode):
    stripe = dict(
        ROffsetX=0.0, ROffsetY=0.0, GOffsetX=1 / 3, GOffsetY=0.0, BOffsetX=2 / 3, BOffsetY=0.0
    )
    for flip in (0.0, 1.0):
        base = with_(SPATIAL, subpixelCells=[], flipImageX=flip)
        cells = with_(SPATIAL, subpixelCells=[stripe] * 4, CellPatternMode=float(mode))
        cells = with_(cells, flipImageX=flip)
        np.testing.assert_allclose(L.view_map(cells, 11, 6).t, L.view_map(base, 11, 6).t, 1e-12)


def test_flip_subp_reverses_the_subpixels():
    plain_map = L.view_map(PORTRAIT, 8, 6).t
    flipped = L.view_map(with_(PORTRAIT, flipSubp=1.0), 8, 6).t
    np.testing.assert_allclose(flipped, plain_map[..., ::-1], atol=1e-12)
    # and against the second implementation
    t = plain(with_(PORTRAIT, flipSubp=1.0), 8, 6, "nearest")[1]
    np.testing.assert_allclose(flipped, t, atol=1e-12)


def test_flip_x_and_inv_view_against_the_plain_implementation():
    doc = with_(GO, flipImageX=1.0, invView=0.0)
    want, t = plain(doc, 11, 6, "linear")[:2]
    got = dense(L.view_map(doc, 11, 6, "linear"), 66)
    ok = settled(t, 66, "linear")
    np.testing.assert_allclose(got[ok], want[ok], atol=1e-9)


# --- sampling, focus, dimming ---------------------------------------------------------------


def plain_sample(quilt, cols, rows, k, s, v):
    """Bilinear between texel centres of tile k at tile coordinates (s, v), v up, clamped."""
    th, tw = quilt.shape[0] // rows, quilt.shape[1] // cols
    top = quilt.shape[0] - (k // cols + 1) * th
    left = (k % cols) * tw
    tile = quilt[top : top + th, left : left + tw].astype(np.float64)
    x = min(max(s * tw - 0.5, 0), tw - 1)
    y = min(max((1 - v) * th - 0.5, 0), th - 1)
    x0, y0 = int(math.floor(x)), int(math.floor(y))
    x1, y1 = min(x0 + 1, tw - 1), min(y0 + 1, th - 1)
    ax, ay = x - x0, y - y0
    return (
        tile[y0, x0] * (1 - ax) * (1 - ay)
        + tile[y0, x1] * ax * (1 - ay)
        + tile[y1, x0] * (1 - ax) * ay
        + tile[y1, x1] * ax * ay
    )


@pytest.mark.parametrize("focus", [0.0, 0.08, -0.2])
@pytest.mark.parametrize("flip", [0.0, 1.0])
def test_sampling_and_focus_against_the_plain_implementation(focus, flip):
    rng = np.random.default_rng(3)
    cols, rows, n = 4, 3, 12
    quilt = rng.random((3 * 17, 4 * 23, 3)).astype(np.float32)  # tiles of 23x17
    doc = with_(PORTRAIT, flipImageX=flip, flipImageY=flip)
    weights = plain(doc, cols, rows, "linear")[0]
    got = L.interleave(quilt, doc, cols, rows, "linear", focus=focus, dimming=False, edge_fade=0)
    for row, x in [(0, 0), (5, 17), (31, 50), (63, 95), (40, 3), (10, 90)]:
        y = H - 1 - row
        u, v = (x + 0.5) / W, (y + 0.5) / H
        if flip:
            u, v = 1 - u, 1 - v
        for c in range(3):
            want = sum(
                w * plain_sample(quilt, cols, rows, k, u + focus * (2 * (k + 0.5) / n - 1), v)[c]
                for k, w in enumerate(weights[row, x, c])
                if w
            )
            assert got[row, x, c] == pytest.approx(want, abs=1e-5), (row, x, c)


def test_nearest_sampling_reads_one_texel():
    rng = np.random.default_rng(4)
    quilt = rng.integers(0, 256, (2 * 16, 4 * 20, 3), dtype=np.uint8)
    got = L.interleave(quilt, PORTRAIT, 4, 2, "nearest", edge_fade=0, sampling="nearest")
    assert got.dtype == np.uint8
    assert np.isin(got[..., 0], quilt[..., 0]).all()


def test_a_quilt_with_unused_pixels_keeps_tiles_at_the_bottom_left():
    q = flat_quilt(5, 9, tile=(8, 6))
    padded = np.full((9 * 6 + 3, 5 * 8 + 4, 3), 99.0, np.float32)  # 3 rows on top, 4 columns
    padded[3:, :40] = q
    a = L.interleave(padded, GO, 5, 9, "linear", edge_fade=0, dimming=False)
    b = L.interleave(q, GO, 5, 9, "linear", edge_fade=0, dimming=False)
    np.testing.assert_allclose(a, b)


def test_rgba_quilts_interleave_alpha_too():
    q = flat_quilt(8, 6, channels=4, dtype=np.uint8, scale=5)
    out = L.interleave(q, PORTRAIT, 8, 6, edge_fade=0)
    assert out.shape == (H, W, 4) and out.dtype == np.uint8
    assert (out[..., 3] == 255).all()


def test_dimming_defaults_on_gen3_panels():
    assert L.default_dimming(GO) and L.default_dimming(SPATIAL)
    assert not L.default_dimming(PORTRAIT)
    assert L.default_dimming(with_(PORTRAIT, serial="LKG-ABCDEF", subpixelCells=CELLS))
    q = flat_quilt(11, 6)
    dimmed = L.interleave(q, GO, 11, 6, edge_fade=0)
    np.testing.assert_array_equal(dimmed, L.interleave(q, GO, 11, 6, edge_fade=0, dimming=True))
    assert not np.array_equal(dimmed, L.interleave(q, GO, 11, 6, edge_fade=0, dimming=False))


@pytest.mark.timeout(120)  # whole arrays: about 3 s on two cores; a loop per pixel takes minutes
def test_a_portrait_screen_interleaves():
    cal = with_(PORTRAIT, screenW=1536.0, screenH=2048.0)
    q = np.random.default_rng(0).integers(0, 256, (3360, 3360, 3), dtype=np.uint8)
    out = L.interleave(q, cal, 8, 6)
    assert out.shape == (2048, 1536, 3)


# --- calibrations ---------------------------------------------------------------------------


def test_calibration_reads_wrapped_and_plain_values():
    a = L.Calibration.from_json(SPATIAL)
    plain_doc = {k: v["value"] if isinstance(v, dict) else v for k, v in SPATIAL.items()}
    b = L.Calibration.from_json(json.dumps(plain_doc))
    assert a == b
    assert a.screen_w == W and a.cell_pattern == 1 and len(a.subpixel_cells) == 4
    assert a.display is DISPLAYS["16-spatial"] and a.generation == 3
    assert L.Calibration.from_json(a.to_json()) == a
    assert L.Calibration.from_json(a.flat()) == a


@pytest.mark.parametrize(
    "change, message",
    [
        ({"pitch": None}, "lacks 'pitch'"),
        ({"pitch": {"value": "wide"}}, "'pitch' must be a finite number"),
        ({"slope": {"value": 0}}, "slope must not be zero"),
        ({"screenW": {"value": 0}}, "'screenW' must be a positive whole number"),
        ({"screenH": {"value": 10.5}}, "'screenH' must be a positive whole number"),
        ({"DPI": {"value": -3}}, "dpi must be positive"),
        ({"center": {"val": 1}}, "without a 'value'"),
        ({"CellPatternMode": {"value": 7}}, "'CellPatternMode' must be one of 0-4"),
        ({"subpixelCells": {"value": 3}}, "'subpixelCells' must be a list"),
        ({"subpixelCells": [{"ROffsetX": 0}]}, "subpixelCells[0].ROffsetY"),
        ({"subpixelCells": ["x"]}, "'subpixelCells[0]' must be an object"),
        ({"serial": 12}, "'serial' must be a string"),
    ],
)
def test_bad_calibrations_say_what_is_wrong(change, message):
    doc = {**SPATIAL, **change}
    doc = {k: v for k, v in doc.items() if v is not None}
    with pytest.raises(ValueError, match=None) as info:
        L.Calibration.from_json(doc)
    assert message in str(info.value)


def test_calibration_files_that_are_not_calibrations(tmp_path):
    for text, message in [("not json", "not valid JSON"), ("[1, 2]", "must be a JSON object")]:
        p = tmp_path / "visual.json"
        p.write_text(text)
        with pytest.raises(ValueError) as info:
            L.Calibration.load(p)
        assert str(p) in str(info.value) and message in str(info.value)


# --- the display table ----------------------------------------------------------------------

TABLE = {  # serial prefix: (name, columns, rows, quilt size), as Looking Glass software sets them
    "LKG-2K": ("8.9", 5, 9, (4096, 4096)),
    "LKG-4K": ("15.6", 5, 9, (4096, 4096)),
    "LKG-8K": ("32-gen1", 5, 9, (8192, 8192)),
    "LKG-P": ("portrait", 8, 6, (3360, 3360)),
    "LKG-F": ("kiosk", 8, 6, (3360, 3360)),
    "LKG-A": ("16", 5, 9, (4096, 4096)),
    "LKG-B": ("32", 5, 9, (8192, 8192)),
    "LKG-D": ("65", 8, 9, (8192, 8192)),
    "LKG-E": ("go", 11, 6, (4092, 4092)),
    "LKG-H": ("16-spatial", 11, 6, (5995, 6000)),
    "LKG-J": ("16-spatial-landscape", 7, 7, (5999, 5999)),
    "LKG-K": ("32-spatial", 11, 6, (8184, 8184)),
    "LKG-L": ("32-spatial-landscape", 7, 7, (8190, 8190)),
}


@pytest.mark.parametrize("prefix", TABLE)
def test_the_display_table(prefix):
    name, cols, rows, size = TABLE[prefix]
    d = display_for_serial(prefix + "-00123")
    assert d is display(name)
    assert (d.name, d.columns, d.rows, d.quilt_size, d.serial_prefix) == (
        name,
        cols,
        rows,
        size,
        prefix,
    )


def test_display_names_and_aliases():
    assert set(NAMES) == {v[0] for v in TABLE.values()}
    assert display("16-gen1") is display("15.6") and display("16-SPATIAL") is display("16-spatial")
    assert display("portrait").aspect == 0.75 and display("go").aspect == 0.5625
    assert display_for_serial("XYZ") is None and display_for_serial(None) is None
    with pytest.raises(ValueError, match="portrait"):
        display("nosuch")


# --- the command ----------------------------------------------------------------------------


def write_quilt_png(path, cols, rows, metadata=None):
    from PIL import Image

    q = flat_quilt(cols, rows, tile=(12, 10), dtype=np.uint8, scale=3)
    img = Image.fromarray(q)
    if metadata is None:
        img.save(path)
    else:
        exif = Image.Exif()
        exif.get_ifd(0x8769)[0x9286] = b"ASCII\x00\x00\x00" + json.dumps(metadata).encode()
        img.save(path, exif=exif.tobytes())
    return q


def test_the_interleave_command(tmp_path, capsys):
    from PIL import Image

    q = write_quilt_png(tmp_path / "scan_qs11x6a0.5625.png", 11, 6)
    (tmp_path / "visual.json").write_text(json.dumps(GO))
    out = tmp_path / "screens" / "screen.png"
    argv = ["interleave", str(tmp_path / "scan_qs11x6a0.5625.png"), "--calibration"]
    argv += [str(tmp_path / "visual.json"), "--filter", "gaussian", "--focus", "0.1"]
    assert main(argv + ["-o", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    img = np.asarray(Image.open(out))
    assert img.shape == (H, W, 3)
    np.testing.assert_array_equal(img, L.interleave(q, GO, 11, 6, "gaussian", focus=0.1))
    assert sorted(p.name for p in out.parent.iterdir()) == ["screen.png"]  # no temporary left
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o666 & ~umask
    # it does not overwrite without --overwrite
    assert main(argv + ["-o", str(out)]) == 2
    assert "exists" in capsys.readouterr().err
    assert main(argv + ["-o", str(out), "--overwrite", "--no-dimming"]) == 0
    img = np.asarray(Image.open(out))
    want = L.interleave(q, GO, 11, 6, "gaussian", focus=0.1, dimming=False)
    np.testing.assert_array_equal(img, want)


def test_the_command_reads_the_layout_from_metadata_or_flags(tmp_path, capsys):
    from PIL import Image

    (tmp_path / "visual.json").write_text(json.dumps(PORTRAIT))
    cal = ["--calibration", str(tmp_path / "visual.json")]
    q = write_quilt_png(tmp_path / "meta.png", 4, 3, {"LKGColumns": 4, "LKGRows": 3})
    assert (
        main(["interleave", str(tmp_path / "meta.png"), *cal, "-o", str(tmp_path / "a.png")]) == 0
    )
    np.testing.assert_array_equal(
        np.asarray(Image.open(tmp_path / "a.png")), L.interleave(q, PORTRAIT, 4, 3)
    )
    q = write_quilt_png(tmp_path / "bare.png", 4, 3)
    args = ["interleave", str(tmp_path / "bare.png"), *cal, "-o", str(tmp_path / "b.png")]
    assert main(args) == 2
    assert "--columns" in capsys.readouterr().err
    assert main(args + ["--columns", "4", "--rows", "3", "--filter", "nearest"]) == 0
    np.testing.assert_array_equal(
        np.asarray(Image.open(tmp_path / "b.png")), L.interleave(q, PORTRAIT, 4, 3, "nearest")
    )


def test_the_command_refuses_a_bad_calibration_in_one_line(tmp_path, capsys):
    write_quilt_png(tmp_path / "q_qs4x3a0.75.png", 4, 3)
    (tmp_path / "visual.json").write_text(json.dumps({**PORTRAIT, "pitch": {"value": "x"}}))
    args = ["interleave", str(tmp_path / "q_qs4x3a0.75.png"), "--calibration"]
    args += [str(tmp_path / "visual.json"), "-o", str(tmp_path / "s.png")]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'pitch' must be a finite number" in err
    assert "visual.json" in err
    assert not (tmp_path / "s.png").exists()


def test_the_docs_list_the_display_table():
    import pathlib
    import re

    text = (pathlib.Path(__file__).resolve().parents[1] / "docs" / "cli.md").read_text()
    rows = re.findall(r"^\| `([^`]+)`[^|]*\| [^|]+ \| (LKG-\w+) \| (\d+)×(\d+) at", text, re.M)
    assert len(rows) == len(NAMES)
    for name, prefix, cols, rows_ in rows:
        d = display(name)
        assert (d.serial_prefix, d.columns, d.rows) == (prefix, int(cols), int(rows_))


def test_an_interrupted_write_leaves_nothing(tmp_path, monkeypatch):
    from PIL import Image

    from lfdvr.cli.interleave import write_png

    def interrupted(self, *a, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(Image.Image, "save", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_png(np.zeros((4, 4, 3), np.uint8), str(tmp_path / "screen.png"))
    assert list(tmp_path.iterdir()) == []
