"""Client rendering: the page draws the light field with WebGPU from the volume the server
sends once (lfdvr/viewer/client_render.py, volume_wire.py, static/gpu_render.js).

The page's pieces are checked against the Python they port (LaunchParams bytes against
the core's, the TF table, the octree's empty flags), its light field pixel by pixel
against the CPU backend's render of the same step, camera and TF, and its fallbacks (no
WebGPU, a software adapter under render="auto", a volume past the adapter's limits, a lost
device) against server frames with the reason shown. The WebGPU tests run in headless
Chromium on SwiftShader (docs/viewer.md, "Browser tests"): small volumes and rigs, as
SwiftShader is a CPU.
"""

from __future__ import annotations

import asyncio
import base64
import dataclasses
import io
import json
import time

import aiohttp
import numpy as np
import pytest
from conftest import CHROMIUM
from PIL import Image
from test_flow import run_async, ws_url
from tolerances import PARITY

import lfdvr
from lfdvr import _core
from lfdvr._params import camera_params, march_params, tf_args, volume_args
from lfdvr.backends import webgpu_compile
from lfdvr.viewer import Steps, volume_wire
from lfdvr.viewer.hub import MAX_IN_FLIGHT
from lfdvr.viewer.protocol import unpack_frame
from lfdvr.viewer.rig import TFEdit

# Headless Chromium with a SwiftShader WebGPU adapter (pixels read back from buffers).
WEBGPU_FLAGS = [
    "--no-sandbox",
    "--enable-unsafe-webgpu",
    "--enable-features=Vulkan",
    "--use-vulkan=swiftshader",
    "--use-webgpu-adapter=swiftshader",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--js-flags=--expose-gc",
]
VIEWS, VIEW_SIZE = (4, 3), (32, 32)
WAIT = 60_000  # ms: SwiftShader is slow on a loaded machine


def client_viewer(scene="supernova", size=24, frames=4, views=VIEWS, **kw):
    steps = Steps.scene(scene, size, frames)
    camera = lfdvr.LightFieldCamera.orbit(steps.get(0), views=views, view_size=VIEW_SIZE)
    options = dict(backend="cpu", playing=False, render="client")
    options.update(kw)
    return lfdvr.view(steps, camera, "fire", **options)


@pytest.fixture(scope="module")
def gpu_browser(browser):
    """Headless Chromium with WebGPU on SwiftShader (from the same Playwright as `browser`:
    one sync Playwright per thread); the tests skip where it finds no adapter."""
    b = browser.browser_type.launch(executable_path=CHROMIUM, args=WEBGPU_FLAGS, headless=True)
    yield b
    b.close()


@pytest.fixture
def gpu_page(gpu_browser):
    context = gpu_browser.new_context(viewport={"width": 1100, "height": 700})
    pg = context.new_page()
    pg.errors = []
    pg.on("pageerror", lambda exc: pg.errors.append(str(exc)))
    yield pg
    context.close()


@pytest.fixture(scope="module")
def viewer():
    handle = client_viewer()
    yield handle
    handle.close()


def rendering(page, handle):
    """The page open on `handle`, once it has drawn its own light field."""
    page.goto(handle.url)
    page.wait_for_function("window.lfv && lfv.side !== 'probing' && lfv.info", timeout=WAIT)
    if page.evaluate("lfv.side") != "client":
        reason = page.evaluate("lfv.sideReason")
        if "no WebGPU adapter" in reason or "no WebGPU" in reason:
            pytest.skip(f"headless Chromium has no WebGPU adapter here: {reason}")
        raise AssertionError(f"the page did not render: {reason}")
    page.wait_for_function("lfv.renders > 0 && !lfv.client.busy", timeout=WAIT)
    return page


def settled(page, renders):
    """Waits for a full render after `renders`, nothing owed."""
    page.wait_for_function(
        f"lfv.renders > {renders} && !lfv.client.busy && !lfv.client.want "
        "&& !lfv.client.refine && lfv.client.then.length === 0 && lfv.lastRender.only === null",
        timeout=WAIT,
    )


def light_field(page, views=VIEWS) -> np.ndarray:
    data = base64.b64decode(page.evaluate("lfv.readLightField()"))
    nu, nv = views
    W, H = VIEW_SIZE
    return np.frombuffer(data, np.float32)[: nv * nu * H * W * 4].reshape(nv, nu, H, W, 4)


def server_follows(handle, page):
    """Waits until the server holds the page's camera and TF (its messages applied)."""
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        local = page.evaluate("JSON.stringify(lfv.client.local)")
        local = json.loads(local)
        s = handle.server
        if s.orbit.state() == local["camera"] and s.tf_edit.preset == local["tf"]["preset"]:
            return
        time.sleep(0.05)
    raise AssertionError(f"the server did not follow the page: {local} vs {s.orbit.state()}")


def server_render(handle, page, method="bricked"):
    """The CPU backend's render of the step the page shows, with the server's camera and TF."""
    server_follows(handle, page)
    s = handle.server
    volume = s.steps.get(page.evaluate("lfv.header.step"))
    options = {**s.renderer.options, "backend": "cpu", "method": method}
    return lfdvr.render(volume, s.orbit.camera(), s.tf_edit.transfer_function(), **options).images


# --- the wire format and the server's side (no browser) -------------------------------------
@pytest.mark.parametrize("dtype", volume_wire.DTYPES)
def test_a_volume_message_round_trips(dtype):
    rng = np.random.default_rng(1)
    data = (rng.random((5, 6, 7)) * 100).astype(dtype)
    if dtype.startswith("float"):
        data[0, 0, :3] = [np.nan, np.inf, -np.inf]
    direction = [[0, 1, 0], [1, 0, 0], [0, 0, -1]]
    vol = lfdvr.Volume(data.astype(data.dtype.newbyteorder(">")), (0.5, 1, 2), (1, 2, 3), direction)
    for shuffle in (True, False):
        msg = volume_wire.pack_volume(vol, shuffle=shuffle, volume=7, step=3)
        header, back = volume_wire.unpack_volume(msg)
        assert msg[:4] == volume_wire.MAGIC and header["volume"] == 7 and header["step"] == 3
        assert header["shape"] == [5, 6, 7] and header["dtype"] == dtype
        assert header["shuffle"] == int(shuffle and data.itemsize > 1)
        np.testing.assert_array_equal(back.data.view(np.uint8), data.view(np.uint8))
        np.testing.assert_array_equal(back.direction, direction)
        assert back.spacing.tolist() == [0.5, 1, 2] and back.origin.tolist() == [1, 2, 3]


def test_the_kernels_are_served_as_the_backend_compiles_them(viewer):
    async def go():
        base = viewer.url.split("?")[0].rstrip("/")
        async with aiohttp.ClientSession() as http:
            for dtype, shading in (("float32", "plain"), ("uint8", "shaded")):
                async with http.get(f"{base}/kernels/{dtype}/{shading}.wgsl") as r:
                    assert r.status == 200
                    assert await r.text() == webgpu_compile.module_source(
                        dtype, shading == "shaded"
                    )
            for bad in ("float64/plain", "float32/bright", "..%2F..%2Fetc/plain"):
                async with http.get(f"{base}/kernels/{bad}.wgsl") as r:
                    assert r.status == 404, bad

    run_async(go())


def test_the_kernels_need_the_token_like_the_page():
    handle = client_viewer(frames=1, token="s3cret")
    try:

        async def go():
            base = handle.url.split("?")[0].rstrip("/")
            async with aiohttp.ClientSession() as http:
                async with http.get(f"{base}/kernels/float32/plain.wgsl") as r:
                    assert r.status == 403
                async with http.get(f"{base}/kernels/float32/plain.wgsl?token=s3cret") as r:
                    assert r.status == 200

        run_async(go())
    finally:
        handle.close()


def test_the_info_message_carries_the_records_and_the_rig(viewer):
    info = viewer.server.info()["render"]
    assert info["mode"] == "client" and info["method"] == "octree"
    layouts = _core.record_layouts()
    for name in ("LaunchParams", "OctreeParams"):
        size, fields = info["records"][name]
        assert size == layouts[name][0]
        assert fields == [list(f[:3]) for f in layouts[name][1]]
    assert set(info["tf_tables"]) == set(viewer.server.tf_edit.presets) >= {"fire", "bone"}
    table = np.frombuffer(base64.b64decode(info["tf_tables"]["bone"]), "<f4").reshape(-1, 4)
    np.testing.assert_array_equal(table, lfdvr.TransferFunction.preset("bone").table)
    assert json.loads(json.dumps(info)) == info


async def _raw_client(handle, steps_wanted: int, ack: bool):
    """A WebSocket client that renders (says so) and counts what arrives."""
    got, frames_after = [], 0
    async with aiohttp.ClientSession() as http:
        async with http.ws_connect(ws_url(handle), max_msg_size=0) as ws:
            await ws.send_str(json.dumps({"type": "render", "side": "client"}))
            await ws.send_str(json.dumps({"type": "play"}))
            deadline = time.monotonic() + 30
            while len(got) < steps_wanted and time.monotonic() < deadline:
                try:
                    msg = await ws.receive(timeout=1.5 if not ack else 10)
                except asyncio.TimeoutError:
                    break
                if msg.type != aiohttp.WSMsgType.BINARY:
                    continue
                if msg.data[:4] == volume_wire.MAGIC:
                    header, _ = volume_wire.unpack_volume(msg.data)
                    got.append(header)
                    if ack:
                        await ws.send_str(json.dumps({"type": "ack", "frame": header["volume"]}))
                elif got:
                    frames_after += 1
                else:
                    header, _ = unpack_frame(msg.data)  # the frame a new page sees at once
                    await ws.send_str(json.dumps({"type": "ack", "frame": header["frame"]}))
            await ws.send_str(json.dumps({"type": "pause"}))
    return got, frames_after


def test_volumes_flow_by_acknowledgement_and_no_frames_are_rendered():
    handle = client_viewer(frames=6)
    try:
        got, frames = run_async(_raw_client(handle, 50, ack=False))
        assert 1 <= len(got) <= MAX_IN_FLIGHT, "more volumes than the window in flight"
        assert frames == 0
        got, frames = run_async(_raw_client(handle, 12, ack=True))
        assert len(got) == 12 and frames == 0
        assert len({h["volume"] for h in got}) == 12
        assert all(h["steps"] == 6 and h["codec"] == "deflate" for h in got)
        published = handle.server.hub.published
        run_async(_raw_client(handle, 6, ack=True))
        # (the one frame a joining page is offered before it says it renders, at most)
        assert handle.server.hub.published <= published + 1
    finally:
        handle.close()


# --- the page's ports, against the Python they port (any Chromium; no WebGPU needed) ----------
def test_the_pages_launch_params_equal_the_cores(page, viewer):
    page.goto(viewer.url)
    page.wait_for_function("window.lfv && lfv.info")
    layout = viewer.server.info()["render"]["records"]["LaunchParams"]
    rigs = [
        (dict(azimuth=0, elevation=15, zoom=1, cone=40), (4, 3), (32, 32), None, {}),
        (dict(azimuth=123.5, elevation=-40, zoom=2.5, cone=10), (8, 1), (48, 64), None, {}),
        (
            dict(azimuth=359, elevation=80, zoom=0.3, cone=0),
            (1, 1),
            (17, 9),
            [[0, 1, 0], [-1, 0, 0], [0, 0, 1]],
            dict(step=0.01, ref_step=0.02, ert=0.9, jitter=True, shading=True),
        ),
    ]
    rng = np.random.default_rng(3)
    ups = [(0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (0.6, 0.0, 0.8)]  # +y, RAS superior, oblique
    for (orbit_state, views, size, direction, opts), up in zip(rigs, ups):
        data = rng.random((6, 7, 8), np.float32)
        vol = lfdvr.Volume(data, (0.3, 0.5, 0.7), (-1.5, 2.0, 0.25), direction)
        orbit = dataclasses.replace(
            viewer.server.orbit, views=views, view_size=size, up=up, **orbit_state
        )
        cam = orbit.camera()
        tf = lfdvr.TransferFunction.preset("fire", (-0.25, 1.5))
        march = march_params(vol, **opts)
        want = _core.launch_params(volume_args(vol), tf_args(tf), camera_params(cam, vol), march)
        shade = lfdvr._params.shading_values(opts.get("shading"))
        options = {
            "step": opts.get("step"),
            "ref_step": opts.get("ref_step"),
            "ert": opts.get("ert", 1.0),
            "jitter": opts.get("jitter", False),
            "shading": None
            if shade is None
            else {k: getattr(shade, k) for k in ("ka", "kd", "ks", "shininess")},
        }
        got = page.evaluate(
            """async ([rig, orbit, views, size, vol, options, layout]) => {
              const m = await import('./static/camera.js');
              const cam = m.cameraParams(m.orbitCamera(rig, orbit, views, size), vol);
              const values = m.launchValues(cam, vol, {n: 256, range: [-0.25, 1.5]},
                                            m.marchParams(vol.spacing, options));
              return Array.from(new Uint8Array(m.fillRecord(layout, values)));
            }""",
            [
                orbit.rig(),
                orbit_state,
                list(views),
                list(size),
                volume_wire.volume_header(vol),
                options,
                layout,
            ],
        )
        got = np.array(got, np.uint8)
        assert got.size == want.size
        fields = layout[1]
        for name, fmt, offset in fields:
            a = got[offset : offset + 4].view(fmt)[0]
            b = want[offset : offset + 4].view(fmt)[0]
            if fmt == "<f4":
                assert abs(float(a) - float(b)) <= 1e-6 * max(abs(float(b)), 1e-30), (name, a, b)
            else:
                assert a == b, (name, a, b)


def test_the_pages_tf_table_and_octree_flags_equal_the_cores(page, viewer):
    page.goto(viewer.url)
    page.wait_for_function("window.lfv && lfv.info")
    base = viewer.server.info()["render"]["tf_tables"]["fire"]
    points = [[0, 0], [0.2, 0.0], [0.35, 0.8], [0.35, 0.1], [0.7, 0.0], [1, 0.6]]
    edit = TFEdit("fire", (0.1, 0.9), points=points)
    want = edit.transfer_function().table
    got = page.evaluate(
        """async ([b64, points]) => {
          const m = await import('./static/camera.js');
          const s = atob(b64), bytes = new Uint8Array(s.length);
          for (let i = 0; i < s.length; i++) bytes[i] = s.charCodeAt(i);
          return Array.from(m.tfTable(new Float32Array(bytes.buffer), points, true));
        }""",
        [base, points],
    )
    np.testing.assert_allclose(np.array(got, np.float32).reshape(-1, 4), want, rtol=1e-6, atol=0)

    rng = np.random.default_rng(5)

    def ramp(shape, lo, hi, dtype):  # along x, with noise: leaves of narrow value ranges
        x = np.linspace(0.0, 1.0, shape[2])[None, None, :] + 0.02 * rng.random(shape)
        return (lo + (hi - lo) * x).astype(dtype)

    cases = [
        ("float32", ramp((19, 26, 33), 0, 1, np.float32), (0.3, 0.7)),
        ("uint8", ramp((17, 9, 40), 0, 250, np.uint8), (100.0, 160.0)),
        ("int16", ramp((9, 18, 50), -1000, 1000, np.int16), (-200.0, 50.0)),
        ("float16", ramp((12, 12, 30), 0, 1, np.float16), (0.45, 0.55)),
    ]
    cases[0][1][3:5, 2:9, 1:20] = np.nan  # non-finite voxels are left out of the ranges
    cases[3][1][0, 0, 0] = np.inf
    for dtype, data, rng_ in cases:
        vol = lfdvr.Volume(data)
        tf = TFEdit("fire", rng_, points=[[0, 0], [0.5, 0], [0.6, 0.9], [0.65, 0], [1, 0]])
        table = tf.transfer_function().table
        want = _core.octree(volume_args(vol), _core.TFArgs(table, *rng_), 8)["empty"]
        b64 = base64.b64encode(volume_wire.voxel_bytes(vol)).decode()
        got = page.evaluate(
            """async ([b64, shape, dtype, table, range]) => {
              const m = await import('./static/gpu_render.js');
              const s = atob(b64), bytes = new Uint8Array(s.length);
              for (let i = 0; i < s.length; i++) bytes[i] = s.charCodeAt(i);
              const T = {float32: Float32Array, uint8: Uint8Array, int16: Int16Array,
                         float16: Uint16Array}[dtype];
              const o = m.octreeRanges(shape, new T(bytes.buffer), dtype, 8);
              const flags = m.classify(o, new Float32Array(table), range);
              return Array.from(flags.slice(0, o.lo.length));
            }""",
            [b64, list(data.shape), dtype, table.ravel().tolist(), list(rng_)],
        )
        np.testing.assert_array_equal(np.array(got, np.uint8), want, err_msg=dtype)
        assert 0 < want.sum() < want.size, f"{dtype}: the case tests nothing"


# --- the page renders (WebGPU) --------------------------------------------------------------
def test_the_pages_light_field_equals_the_servers_render(gpu_page, viewer):
    page = rendering(gpu_page, viewer)
    assert (
        page.evaluate("lfv.renderTimings.gpu") is None or page.evaluate("lfv.renderTimings.gpu") > 0
    )
    np.testing.assert_allclose(light_field(page), server_render(viewer, page), atol=PARITY, rtol=0)
    # Another step: its volume arrives and is drawn.
    n = page.evaluate("lfv.renders")
    page.click("#next")
    page.wait_for_function("lfv.header.step === 1", timeout=WAIT)
    settled(page, n)
    np.testing.assert_allclose(light_field(page), server_render(viewer, page), atol=PARITY, rtol=0)
    overlay = page.inner_text("#overlay")
    assert "page renders (WebGPU octree)" in overlay and "light fields/s" in overlay
    assert "on the wire" in overlay
    assert not page.errors


def test_shaded_uint8_and_naive_equal_the_servers_render(gpu_page):
    handle = client_viewer(scene="heart", size=24, frames=1, shading=True, method="naive")
    try:
        page = rendering(gpu_page, handle)
        assert handle.server.steps.get(0).data.dtype == np.uint8
        assert handle.server.info()["render"]["method"] == "naive"
        np.testing.assert_allclose(
            light_field(page), server_render(handle, page, "naive"), atol=PARITY, rtol=0
        )
    finally:
        handle.close()


def test_a_tf_edit_an_orbit_and_parallax_change_the_picture_with_no_server_frame(gpu_page, viewer):
    page = rendering(gpu_page, viewer)
    server = viewer.server
    frames, published = page.evaluate("lfv.frames"), server.hub.published
    before = light_field(page)

    n = page.evaluate("lfv.renders")
    page.select_option("#preset", "cool")
    settled(page, n)
    after_tf = light_field(page)
    assert np.abs(after_tf - before).max() > 0.05, "the TF edit did not change the picture"
    assert page.evaluate("lfv.editToPixelsMs") > 0

    n = page.evaluate("lfv.renders")
    page.evaluate(
        """() => { const s = document.getElementById('azimuth');
           s.value = 40; s.dispatchEvent(new Event('input'));
           s.dispatchEvent(new Event('change')); }"""
    )
    settled(page, n)
    after_orbit = light_field(page)
    assert np.abs(after_orbit - after_tf).max() > 0.05, "the orbit did not change the picture"

    digest = "() => { const d = document.getElementById('view').getContext('2d')" + (
        ".getImageData(0, 0, 32, 32).data; let h = 0; for (const v of d) h = (h * 31 + v) | 0; "
        "return h; }"
    )
    box = page.locator("#view").bounding_box()
    page.mouse.move(box["x"] + box["width"] * 0.95, box["y"] + box["height"] * 0.05)
    page.wait_for_function("lfv.view[0] === 3 && lfv.view[1] === 0")
    right = page.evaluate(digest)
    page.mouse.move(box["x"] + box["width"] * 0.05, box["y"] + box["height"] * 0.05)
    page.wait_for_function("lfv.view[0] === 0")
    assert page.evaluate(digest) != right, "parallax: the leftmost and rightmost views look alike"

    assert page.evaluate("lfv.frames") == frames, "a server frame was drawn"
    assert server.hub.published == published, "the server rendered a frame"
    # The server followed (other pages and server frames stay in step) ...
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and (
        server.tf_edit.preset != "cool" or server.orbit.azimuth != 40
    ):
        time.sleep(0.05)
    assert server.tf_edit.preset == "cool" and server.orbit.azimuth == 40
    # ... and the page's picture is the server's render of its new camera and TF.
    np.testing.assert_allclose(after_orbit, server_render(viewer, page), atol=PARITY, rtol=0)
    page.select_option("#preset", "fire")
    page.evaluate(
        """() => { const s = document.getElementById('azimuth');
           s.value = 0; s.dispatchEvent(new Event('change')); }"""
    )
    assert not page.errors


def test_dragging_draws_the_view_shown_first_then_every_view(gpu_page, viewer):
    page = rendering(gpu_page, viewer)
    box = page.locator("#view").bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x, y)
    page.evaluate(
        "window.lfvOnly = []; window.lfvCheck = setInterval(() => "
        "{ if (lfv.lastRender) lfvOnly.push([lfv.lastRender.only, lfv.lastRender.viewSize]); }, 5)"
    )
    page.mouse.down()
    for k in range(1, 5):
        page.mouse.move(x + 8 * k, y)
        page.wait_for_timeout(60)
    page.mouse.up()
    settled(page, 0)
    only = page.evaluate("clearInterval(lfvCheck), lfvOnly")
    shown = page.evaluate("lfv.view[1] * 4 + lfv.view[0]")
    W, H = viewer.server.orbit.view_size
    reduced = [size for view, size in only if view == shown and size[0] < W and size[1] < H]
    assert reduced, "no reduced render of the view shown alone"
    first = [max(8, int(W * 0.25 + 0.5)), max(8, int(H * 0.25 + 0.5))]
    assert reduced[0] == first, "the first preview is at a quarter of the view size"
    assert only[-1] == [None, [W, H]], "the whole light field at full size after the drag"
    np.testing.assert_allclose(light_field(page), server_render(viewer, page), atol=PARITY, rtol=0)
    page.evaluate(
        """() => { const s = document.getElementById('azimuth');
           s.value = 0; s.dispatchEvent(new Event('change')); }"""
    )


# --- fallbacks ------------------------------------------------------------------------------
def test_without_webgpu_the_page_falls_back_to_server_frames_and_says_why(page, viewer):
    page.goto(viewer.url)
    page.wait_for_function("window.lfv && lfv.side === 'server' && lfv.frames > 0", timeout=WAIT)
    reason = page.evaluate("lfv.sideReason")
    assert "WebGPU" in reason
    page.wait_for_function(
        "document.getElementById('overlay').textContent.includes('server renders')"
    )
    assert reason in page.inner_text("#overlay")
    # Server frames follow the page's edits as before.
    fid = page.evaluate("lfv.header.frame")
    page.select_option("#preset", "bone")
    page.wait_for_function(f"lfv.header.frame > {fid} && lfv.state.tf.preset === 'bone'")
    page.select_option("#preset", "fire")
    page.wait_for_function("lfv.state.tf.preset === 'fire'", timeout=WAIT)
    assert not page.errors


def test_auto_takes_server_frames_where_the_only_adapter_is_software(gpu_page):
    handle = client_viewer(frames=1, render="auto")
    try:
        page = gpu_page
        page.goto(handle.url)
        page.wait_for_function(
            "window.lfv && lfv.side === 'server' && lfv.frames > 0", timeout=WAIT
        )
        reason = page.evaluate("lfv.sideReason")
        if "no WebGPU" in reason:
            pytest.skip(f"headless Chromium has no WebGPU adapter here: {reason}")
        assert "software WebGPU adapter" in reason and "render='client'" in reason
    finally:
        handle.close()


def test_a_volume_past_the_adapters_limits_falls_back(gpu_page, viewer):
    page = rendering(gpu_page, viewer)
    frames = page.evaluate("lfv.frames")
    page.evaluate(
        """async () => { const m = await import('./static/gpu_render.js');
           m.GpuRenderer.prototype.cap = () => 4096; }"""
    )
    page.click("#next")
    page.wait_for_function(f"lfv.side === 'server' && lfv.frames > {frames}", timeout=WAIT)
    reason = page.evaluate("lfv.sideReason")
    assert "the volume needs" in reason and "binds at most" in reason
    assert "server renders" in page.inner_text("#overlay")


def test_a_lost_device_falls_back(gpu_page, viewer):
    page = rendering(gpu_page, viewer)
    frames = page.evaluate("lfv.frames")
    page.evaluate("lfv.client.gpu.device.destroy()")
    page.wait_for_function("lfv.side === 'server'", timeout=WAIT)
    assert "device was lost" in page.evaluate("lfv.sideReason")
    page.click("#next")  # the server renders for this page now
    page.wait_for_function(f"lfv.frames > {frames}", timeout=WAIT)


def test_the_render_option_on_the_command_line_and_in_python():
    from lfdvr.cli.commands import build_parser

    parser = build_parser()
    args = parser.parse_args(["view", "--scene", "supernova", "--render", "client"])
    assert args.render == "client"
    assert parser.parse_args(["view", "--scene", "supernova"]).render == "auto"
    with pytest.raises(SystemExit):
        parser.parse_args(["view", "--scene", "supernova", "--render", "gpu"])
    with pytest.raises(ValueError, match="render must be one of"):
        lfdvr.view(lfdvr.Volume(np.zeros((4, 4, 4), np.float32)), render="gpu")


def test_the_looking_glass_mode_interleaves_the_pages_own_quilt(gpu_page):
    values = dict(pitch=52.58, slope=-7.2, center=0.56, DPI=324.0, screenW=96.0, screenH=128.0)
    values.update(flipImageX=0.0, flipImageY=0.0, invView=1.0, viewCone=40.0)
    calibration = {k: {"value": v} for k, v in values.items()}
    handle = client_viewer(frames=1, views=(8, 1), quilt=(4, 2), calibration=calibration)
    try:
        page = rendering(gpu_page, handle)
        page.select_option("#mode", "lkg")
        page.wait_for_function("lfv.lenticular !== null", timeout=WAIT)
        page.wait_for_timeout(200)
        shot = page.locator("#lkg").screenshot()
        pixels = np.asarray(Image.open(io.BytesIO(shot)).convert("RGB"))
        assert pixels.std() > 1.0, "the Looking Glass canvas is flat"
        assert page.evaluate("lfv.frames") <= 1 and not page.errors
    finally:
        handle.close()


def test_a_long_stream_leaves_the_pages_and_the_servers_memory_flat(gpu_page):
    from test_flow import rss_bytes

    handle = client_viewer(frames=8, views=(2, 1))
    try:
        page = rendering(gpu_page, handle)
        heap = "(gc(), performance.memory.usedJSHeapSize)"

        def stream(volumes):
            n = page.evaluate("lfv.volumes")
            page.evaluate("lfv.send({type: 'play'})")
            page.wait_for_function(f"lfv.volumes >= {n + volumes}", timeout=120_000)
            page.evaluate("lfv.send({type: 'pause'})")
            page.wait_for_function("lfv.state.playing === false && !lfv.client.busy")

        stream(20)
        page_before, server_before = page.evaluate(heap), rss_bytes()
        buffers = page.evaluate("Object.keys(lfv.client.gpu.buffers).length")
        stream(150)
        page_after, server_after = page.evaluate(heap), rss_bytes()
        assert page.evaluate("Object.keys(lfv.client.gpu.buffers).length") == buffers
        assert page_after - page_before < 4 << 20, (page_before, page_after)
        assert server_after - server_before < 30 << 20, (server_before, server_after)
        assert page.evaluate("lfv.frames") <= 1 and not page.errors
    finally:
        handle.close()
