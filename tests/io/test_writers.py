"""Writers: PNG views and grids, Looking Glass quilts (tile order, name, EXIF), video, EXR."""

import json
import os

import numpy as np
import pytest
from PIL import Image

from lfdvr.io import (
    grid,
    quilt,
    quilt_layout,
    read_quilt_metadata,
    to_uint8,
    write_exr,
    write_grid,
    write_npy,
    write_quilt,
    write_quilt_video,
    write_views,
)


def coded_views(nv, nu, H=4, W=3, alpha=1.0):
    """Views of distinct flat colours: R encodes the column i, G the row j (premultiplied)."""
    a = np.zeros((nv, nu, H, W, 4), np.float32)
    for j in range(nv):
        for i in range(nu):
            a[j, i, ..., 0] = (i + 1) / 100.0 * alpha * 2
            a[j, i, ..., 1] = (j + 1) / 10.0 * alpha
            a[j, i, ..., 2] = 0.5 * alpha
            a[j, i, ..., 3] = alpha
    return a


def view_id(tile8):
    """(i, j) of the coded view a uint8 RGB(A) tile came from."""
    r, g = int(tile8[0, 0, 0]), int(tile8[0, 0, 1])
    return round(r / 255 * 50) - 1, round(g / 255 * 10) - 1


def test_to_uint8_straight_alpha_and_background():
    px = np.array([[[0.25, 0.125, 0.0, 0.5]]], np.float32)  # premultiplied
    np.testing.assert_array_equal(to_uint8(px)[0, 0], [128, 64, 0, 128])
    np.testing.assert_array_equal(to_uint8(px, background=(1, 1, 1))[0, 0], [191, 159, 128])
    np.testing.assert_array_equal(to_uint8(np.zeros((1, 1, 4)))[0, 0], [0, 0, 0, 0])


def test_write_views_and_grid(tmp_path):
    a = coded_views(2, 3)
    paths = write_views(a, tmp_path / "v", prefix="lf")
    assert [os.path.basename(p) for p in paths] == [
        f"lf_{j}_{i}.png" for j in range(2) for i in range(3)
    ]
    img = np.asarray(Image.open(paths[4]))  # j = 1, i = 1
    assert img.shape == (4, 3, 4) and view_id(img) == (1, 1)
    p = write_grid(a, tmp_path / "g.png")
    g = np.asarray(Image.open(p))
    assert g.shape == (2 * 4, 3 * 3, 4)
    for j in range(2):
        for i in range(3):
            assert view_id(g[j * 4 : (j + 1) * 4, i * 3 : (i + 1) * 3]) == (i, j)  # row 0 on top
    np.testing.assert_array_equal(grid(a)[4:8, 3:6], a[1, 1])


@pytest.mark.parametrize("n, layout", [(48, (8, 6)), (66, (11, 6)), (49, (7, 7)), (45, (5, 9))])
def test_quilt_layouts(n, layout):
    assert quilt_layout(n) == layout


def test_quilt_layout_explicit_and_fallback():
    assert quilt_layout(12, columns=4, rows=3) == (4, 3)
    assert quilt_layout(10, columns=4) == (4, 3)
    with pytest.raises(ValueError, match="cannot hold"):
        quilt_layout(10, columns=3, rows=3)
    assert quilt_layout(12, aspect=0.75) == (4, 3)  # 4*0.75/3 = 1: a square quilt


def test_quilt_tile_order_bottom_left_first():
    a = coded_views(1, 48)
    H, W = a.shape[2:4]
    q = to_uint8(quilt(a))
    assert q.shape == (6 * H, 8 * W, 4)
    for k in range(48):
        col, row_up = k % 8, k // 8
        y0 = (6 - 1 - row_up) * H  # row_up = 0 is the bottom row
        assert view_id(q[y0 : y0 + H, col * W : (col + 1) * W]) == (k, 0), k
    # tile 0 (bottom-left) is the leftmost view, tile 47 (top-right) the rightmost
    assert view_id(q[-H:, :W])[0] == 0 and view_id(q[:H, -W:])[0] == 47


def test_quilt_rejects_2d_rigs_and_pads_empty_tiles():
    with pytest.raises(ValueError, match="horizontal-only"):
        quilt(coded_views(2, 4))
    q = quilt(coded_views(1, 5), columns=3, rows=2)
    H, W = 4, 3
    assert q.shape == (2 * H, 3 * W, 4)
    assert np.all(q[:H, 2 * W :] == 0)  # tile 5 (top-right) is empty


def test_write_quilt_name_and_exif(tmp_path):
    a = coded_views(1, 48, H=4, W=3)
    p = write_quilt(a, tmp_path / "scene")
    assert os.path.basename(p) == "scene_qs8x6a0.75.png"
    with Image.open(p) as img:
        assert img.size == (8 * 3, 6 * 4)
        uc = img.getexif().get_ifd(0x8769)[0x9286]  # EXIF IFD, UserComment
        q = np.asarray(img)
    meta = json.loads(uc[8:].decode() if isinstance(uc, bytes) else uc)
    assert meta == {
        "LKGNumViews": 48,
        "LKGRows": 6,
        "LKGColumns": 8,
        "LKGAspect": 0.75,
        "LKGType": "quilt",
    }
    assert read_quilt_metadata(p) == meta
    assert view_id(q[-4:, :3]) == (0, 0)  # bottom-left tile: leftmost view
    p2 = write_quilt(
        coded_views(1, 66, H=5, W=4), tmp_path / "go", columns=11, rows=6, aspect=0.5625
    )
    assert os.path.basename(p2) == "go_qs11x6a0.5625.png"
    p3 = write_quilt(coded_views(1, 4, H=2, W=2), str(tmp_path / "sq.png"))
    assert os.path.basename(p3) == "sq_qs2x2a1.png"


def test_write_quilt_video(tmp_path):
    iio = pytest.importorskip("imageio.v2")
    pytest.importorskip("imageio_ffmpeg")
    frames = [coded_views(1, 6, H=16, W=12) * (0.5 + 0.1 * t) for t in range(4)]
    p = write_quilt_video(iter(frames), tmp_path / "movie_qs3x2a0.75.mp4", fps=10)
    assert os.path.getsize(p) > 0
    r = iio.get_reader(p)
    got = [f for f in r]
    r.close()
    assert len(got) == 4
    assert got[0].shape == (2 * 16, 3 * 12, 3)
    with pytest.raises(ValueError, match="no frames"):
        write_quilt_video([], tmp_path / "empty.mp4")


def test_quilt_video_encoder_started_before_the_frames(tmp_path):
    """With size, ffmpeg runs before the first frame is pulled (no fork during a stream)."""
    iio = pytest.importorskip("imageio.v2")
    pytest.importorskip("imageio_ffmpeg")
    import subprocess

    started = []
    real_popen = subprocess.Popen

    def popen(*a, **kw):
        started.append(a[0][0] if a and isinstance(a[0], (list, tuple)) else a)
        return real_popen(*a, **kw)

    def frames():
        assert started, "the encoder must start before the first frame is pulled"
        for t in range(3):
            yield coded_views(1, 6, H=16, W=12) * (0.5 + 0.1 * t)

    subprocess.Popen = popen
    try:
        p = write_quilt_video(frames(), tmp_path / "m_qs3x2a0.75.mp4", fps=10, size=(36, 32))
    finally:
        subprocess.Popen = real_popen
    r = iio.get_reader(p)
    assert len([f for f in r]) == 3
    r.close()
    with pytest.raises(ValueError, match="the video is 40x32"):
        write_quilt_video(frames(), tmp_path / "bad.mp4", size=(40, 32))


def test_write_exr_roundtrip(tmp_path):
    OpenEXR = pytest.importorskip("OpenEXR")
    img = np.random.default_rng(1).random((5, 7, 4)).astype(np.float32)
    p = write_exr(img, tmp_path / "a.exr")
    with OpenEXR.File(str(p)) as f:
        back = f.channels()["RGBA"].pixels
    np.testing.assert_array_equal(back, img)
    lf = coded_views(2, 3)
    with OpenEXR.File(str(write_exr(lf, tmp_path / "g.exr"))) as f:
        np.testing.assert_array_equal(f.channels()["RGBA"].pixels, grid(lf))


def test_write_npy(tmp_path):
    a = coded_views(2, 2)
    np.testing.assert_array_equal(np.load(write_npy(a, tmp_path / "lf.npy")), a)


@pytest.mark.parametrize("cols, rows, aspect", [(8, 6, 0.75), (11, 6, 0.5625), (7, 7, 1.0)])
def test_a_quilts_name_gives_back_its_layout_and_aspect(cols, rows, aspect):
    from lfdvr.io.quilts import parse_quilt_name, quilt_filename

    for ext in (".png", ".mp4"):
        name = quilt_filename("/tmp/scan", cols, rows, aspect, ext)
        assert parse_quilt_name(name) == (cols, rows, aspect)
    assert parse_quilt_name("scan_qs8x6.png") == (8, 6, None)
    assert parse_quilt_name("scan.png") is None


def test_every_tile_of_a_quilt_is_where_its_view_is():
    from lfdvr.io.quilts import tile_origin

    views = np.random.default_rng(0).random((1, 7, 3, 4, 4)).astype(np.float32)
    q = quilt(views, 3, 3)  # 7 views in 3x3 tiles: the top row is part empty
    tops, lefts = tile_origin(np.arange(7), 3, 3, 4, 3)
    for k in range(7):
        np.testing.assert_array_equal(
            q[tops[k] : tops[k] + 3, lefts[k] : lefts[k] + 4], views[0, k]
        )
    assert tile_origin(0, 3, 3, 4, 3) == (6, 0) and tile_origin(0, 3, 3, 4, 3, 10) == (7, 0)
