"""One camera default for every entry point: an oriented head phantom, stored mirrored in
each format that carries orientation, shows the same picture (from the front, head up)
from `lfdvr render`, from `lfdvr view` (read back from the page) and from `lfdvr.view`."""

from __future__ import annotations

import base64
import importlib.util
import io
import os
import re
import subprocess
import sys
import time

import numpy as np
import pytest
from PIL import Image

import lfdvr
from lfdvr._transfer import percentile_range
from lfdvr.cli import main
from lfdvr.io import read_volume
from lfdvr.viewer import encode

pytestmark = pytest.mark.timeout(600)

_spec = importlib.util.spec_from_file_location(
    "geometry_writers", os.path.join(os.path.dirname(__file__), "..", "io", "test_geometry.py")
)
geometry = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(geometry)  # the reference libraries' writers of oriented files

FORMATS = ["nifti", "nrrd", "metaimage", "vti", "hdf5", "dicom"]
SPACING = np.array([1.0, 1.1, 1.3])
ORIGIN = np.array([-10.0, 5.0, 2.0])  # of the RAS image's voxel 0
VIEWS, VIEW_SIZE = (5, 3), (40, 48)
LFDVR = os.path.join(os.path.dirname(sys.executable), "lfdvr")  # the installed command


def head(parts=("head", "cap", "nose", "ear")):
    """(z, y, x) int16 values of a head in RAS index order: a dim skull, a bright cap on top
    (superior, +z), a nose in front (anterior, +y) and an ear on the patient's right (+x)."""
    nz, ny, nx = 24, 22, 20
    k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    x, y, z = (i - 9.5) / 7.0, (j - 10.5) / 8.0, (k - 11.5) / 9.0
    out = np.zeros((nz, ny, nx), np.float64)

    def ball(cx, cy, cz, r):
        return (x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2 < r * r

    if "head" in parts:
        out[x**2 + y**2 + z**2 < 0.8] = 300
    if "cap" in parts:
        out[ball(0.0, 0.0, 0.95, 0.3)] = 1000
    if "nose" in parts:
        out[ball(0.0, 0.95, 0.0, 0.22)] = 700
    if "ear" in parts:
        out[ball(0.95, 0.0, 0.0, 0.25)] = 550
    return out.astype(np.int16)


def stored_mirrored(data):
    """The RAS image stored LAS-like (i runs towards -x): what a reader must turn back."""
    origin = ORIGIN + (data.shape[2] - 1) * SPACING[0] * np.eye(3)[0]
    return np.ascontiguousarray(data[:, :, ::-1]), origin, np.diag([-1.0, 1.0, 1.0])


def written(tmp_path, fmt, data=None):
    name, write = geometry.WRITERS[fmt]
    path = str(tmp_path / f"{fmt}-{name}")
    d, origin, direction = stored_mirrored(head() if data is None else data)
    write(path, d, SPACING, origin, direction)
    return path


def the_tf(volume):
    return lfdvr.TransferFunction.preset("fire", percentile_range(volume.data))


def reference(volume, views=VIEWS, view_size=VIEW_SIZE, camera=None):
    tf = the_tf(volume)
    cam = camera or lfdvr.LightFieldCamera.orbit(volume, views=views, view_size=view_size, tf=tf)
    return lfdvr.Renderer(cam, tf, backend="cpu").render(volume).images, cam


def page_atlas(page, url):
    """The page's whole light field (its quilt / all-views mode), RGB as drawn."""
    page.goto(url)
    page.wait_for_function("window.lfv && lfv.frames > 0 && lfv.state", timeout=60_000)
    page.select_option("#mode", "quilt")
    png = page.evaluate("document.getElementById('view').toDataURL('image/png')")
    rgb = Image.open(io.BytesIO(base64.b64decode(png.split(",", 1)[1]))).convert("RGB")
    return np.asarray(rgb)


def assert_same_jpeg_picture(got, images):
    """`got` (the page's RGB) shows `images` through the viewer's JPEG frames."""
    want = encode.atlas(images, encode.layout((images.shape[1], images.shape[0]), None))
    assert got.shape == want.shape
    diff = np.abs(got.astype(np.int16) - want.astype(np.int16))
    assert diff.mean() < 2.0, diff.mean()
    assert (diff > 32).mean() < 0.01, (diff > 32).mean()


def centroid(alpha):
    ys, xs = np.nonzero(alpha > 0.05)
    return xs.mean() / alpha.shape[1], ys.mean() / alpha.shape[0]


def test_the_default_view_is_from_the_front_head_up(tmp_path):
    vol = read_volume(written(tmp_path, "nifti"))
    assert vol.oriented
    _, cam = reference(vol)
    middle = (VIEWS[1] // 2, VIEWS[0] // 2)
    parts = {}
    for part in ("cap", "ear", "nose"):  # each alone, in RAS storage at the same place
        one = lfdvr.Volume(head((part,)), SPACING, ORIGIN, np.eye(3))
        images = lfdvr.Renderer(cam, the_tf(vol), backend="cpu").render(one).images
        parts[part] = centroid(images[middle][..., 3])
    assert parts["cap"][1] < 0.3, "the top of the head is not at the top of the view"
    # From the front the patient's right is on the viewer's left.
    assert parts["ear"][0] < 0.3, "the patient's right is not on the left: seen from behind?"
    assert 0.4 < parts["nose"][0] < 0.6, "the nose is not in the middle: not from the front?"


@pytest.mark.parametrize("fmt", FORMATS)
def test_render_and_both_viewers_show_the_same_picture(tmp_path, page, fmt):
    path = written(tmp_path, fmt)
    vol = read_volume(path)
    assert vol.oriented
    want, _ = reference(vol)

    # lfdvr render
    out = str(tmp_path / "out")
    rig = ["--views", "x".join(map(str, VIEWS)), "--view-size", "x".join(map(str, VIEW_SIZE))]
    assert main(["render", path, *rig, "--backend", "cpu", "--formats", "npy", "--out", out]) == 0
    (npy,) = [f for f in os.listdir(out) if f.endswith(".npy")]
    rendered = np.load(os.path.join(out, npy))
    np.testing.assert_allclose(rendered, want, atol=1e-5)

    # lfdvr view, in its own process, read back from the page
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [LFDVR, "view", path, *rig, "--backend", "cpu"] + ["--render", "server", "--no-browser"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    try:
        url, lines, deadline = None, [], time.monotonic() + 120
        while url is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line and proc.poll() is not None:
                break
            lines.append(line)
            found = re.search(r"http://\S+", line)
            url = found.group(0) if found else None
        assert url, "lfdvr view printed no address:\n" + "".join(lines)
        assert_same_jpeg_picture(page_atlas(page, url), want)
    finally:
        proc.terminate()
        proc.wait(30)

    # lfdvr.view with its default camera: LightFieldCamera.orbit's
    handle = lfdvr.view(vol, backend="cpu", render="server", playing=False)
    try:
        default, _ = reference(vol, views=(8, 6), view_size=(128, 128))
        assert_same_jpeg_picture(page_atlas(page, handle.url), default)
    finally:
        handle.close()
