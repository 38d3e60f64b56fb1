"""The viewer attached to a running ADIOS2 writer (an SST stream on loopback), in headless
Chromium: the page shows the steps as they are written, with the stream's own times,
and each frame it shows left the stream moments before."""

from __future__ import annotations

import importlib.util
import pathlib
import subprocess
import sys
import time

import pytest

import lfdvr

pytestmark = [
    pytest.mark.timeout(120),
    pytest.mark.skipif(
        importlib.util.find_spec("adios2") is None,
        reason="adios2 is not installed (pip install 'lfdvr[streams]')",
    ),
]
PEERS = pathlib.Path(__file__).resolve().parents[1] / "stream_peers.py"


def test_the_page_shows_an_sst_stream_while_it_is_written(page, tmp_path):
    from lfdvr.viewer import Steps

    steps = 60
    args = ["adios2", "gs.bp", "--steps", str(steps), "--sleep", "0.1", "--shape", "16", "16", "16"]
    with open(tmp_path / "writer.log", "w") as log:
        writer = subprocess.Popen(
            [sys.executable, str(PEERS), *args], cwd=tmp_path, stdout=log, stderr=log
        )
    handle = None
    try:
        source = lfdvr.sources.adios2(tmp_path / "gs.bp", "U", timeout=30, mode="latest")
        timeline = Steps.from_source(source)
        camera = lfdvr.LightFieldCamera.orbit(timeline.get(0), views=(8, 1), view_size=(48, 64))
        handle = lfdvr.view(timeline, camera, "fire", quilt=(4, 2), backend="cpu", render="server")
        page.goto(handle.url)
        page.wait_for_function("window.lfv && lfv.frames > 0 && lfv.header", timeout=30_000)
        first = page.evaluate("lfv.header.step")
        page.wait_for_function(f"lfv.header.step >= {first + 3}", timeout=30_000)
        header = page.evaluate("lfv.header")
        seen = time.time()
        # The stream's time of the step shown (the writer writes time = 0.25 * step).
        assert header["time"] == pytest.approx(0.25 * source.steps[header["step"]])
        assert seen - header["stamp"] < 5.0  # it left the stream moments ago
        assert "light fields/s" in page.inner_text("#overlay") and not page.errors
    finally:
        if handle is not None:
            handle.close()
        writer.kill()
        writer.wait()
