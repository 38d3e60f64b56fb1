#!/usr/bin/env python3
"""The live viewer end to end: a supernova stream rendered, encoded, sent and drawn in
headless Chromium on this machine.

    python profiling/viewer_bench.py                   # 96^3, 8x6 views of 128^2, CPU
    python profiling/viewer_bench.py --backend cuda --out results/viewer_gpu.json
    python profiling/viewer_bench.py --compare         # the page's WebGPU render vs server frames

Reports light fields drawn per second in the browser, the latency from the end of
the render on the server to the pixels drawn in the page (both on one clock:
loopback), the per-stage times the frames carry, and the client's view-switch
time (pointer event to the new view drawn, no server round trip). The steps are
generated before the measurement, so the source costs nothing.
Goals: >= 4 light fields/s, latency <= 100 ms, view switch <= 16 ms.

`--compare` measures both sides on one page, one after the other: first the page
rendering with WebGPU (render="client": the volume on the wire), then the same page
switched to server frames; each side's light fields per second, latency from the step
leaving the source to its pixels, bytes per step on the wire, and the time from a TF
edit to its pixels (for the page: to the view shown, and to every view). Chromium runs
with WebGPU on (SwiftShader where there is no GPU: a CPU implementation, so the page's
figures are then ratios to this CPU, not a GPU's).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

import lfdvr
from lfdvr.viewer import Steps

# WebGPU in headless Chromium: the GPU where there is one, else SwiftShader (docs/viewer.md).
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
]
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


def pair(text):
    a, b = text.lower().split("x")
    return int(a), int(b)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=96)
    ap.add_argument("--steps", type=int, default=12, help="time steps of the supernova (looped)")
    ap.add_argument("--views", type=pair, default=(8, 6))
    ap.add_argument("--view-size", type=pair, default=(128, 128))
    ap.add_argument("--backend", default="cpu", choices=["cpu", "cuda", "auto"])
    ap.add_argument("--seconds", type=float, default=20.0, help="length of the measurement")
    ap.add_argument("--switches", type=int, default=60, help="pointer moves for the view switch")
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    ap.add_argument("--out", help="write the results as JSON here")
    ap.add_argument(
        "--compare",
        action="store_true",
        help="the page's WebGPU render and server frames side by side on one page",
    )
    ap.add_argument("--edits", type=int, default=3, help="TF edits timed per side (--compare)")
    ap.add_argument(
        "--gpu-flags",
        default=" ".join(WEBGPU_FLAGS),
        help="Chromium's flags for --compare (default: WebGPU on SwiftShader)",
    )
    args = ap.parse_args(argv)
    if args.compare:
        return compare(args, argv)

    from playwright.sync_api import sync_playwright

    steps = Steps.scene("supernova", args.size, args.steps)
    for i in range(args.steps):  # generated up front: the bench measures delivery, not the source
        steps.get(i)
    camera = lfdvr.LightFieldCamera.orbit(steps.get(0), views=args.views, view_size=args.view_size)
    handle = lfdvr.view(steps, camera, "fire", backend=args.backend, render="server")
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=args.chromium, args=FLAGS)
            page = browser.new_page(viewport={"width": 1200, "height": 800})
            page.goto(handle.url)
            page.wait_for_function("window.lfv && lfv.frames >= 3", timeout=120_000)
            page.evaluate(
                "lfv.latencies.length = 0; window.benchStart = [lfv.frames, performance.now()]"
            )
            headers = []
            t_end = time.monotonic() + args.seconds
            last = None
            while time.monotonic() < t_end:
                h = page.evaluate("lfv.header")
                if h["frame"] != last:
                    headers.append(h)
                    last = h["frame"]
                page.wait_for_timeout(50)
            frames, elapsed, latencies, dropped = page.evaluate(
                "[lfv.frames - benchStart[0], performance.now() - benchStart[1], lfv.latencies,"
                " lfv.clientDropped]"
            )
            page.click("#play")  # pause: the view switches below then race no frames
            page.wait_for_function("lfv.state.playing === false")
            box = page.locator("#view").bounding_box()
            nu, nv = args.views
            switches = []
            for k in range(args.switches):
                i, j = k % nu, (k // nu) % nv
                page.mouse.move(
                    box["x"] + (i + 0.5) * box["width"] / nu,
                    box["y"] + (j + 0.5) * box["height"] / nv,
                )
                ms = page.evaluate("lfv.switchMs")
                if ms is not None:
                    switches.append(ms)
            browser.close()
    finally:
        handle.close()

    def median(key):
        vals = [h["timings"][key] for h in headers if key in h["timings"]]
        return round(statistics.median(vals), 1) if vals else None

    result = {
        "date": time.strftime("%Y-%m-%d"),
        "command": "python profiling/viewer_bench.py "
        + " ".join(sys.argv[1:] if argv is None else argv),
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "backend": args.backend,
        "size": args.size,
        "views": list(args.views),
        "view_size": list(args.view_size),
        "light_fields_per_s": round(1000 * frames / elapsed, 2),
        "latency_ms_median": round(statistics.median(latencies), 1) if latencies else None,
        "latency_ms_p90": round(sorted(latencies)[int(0.9 * (len(latencies) - 1))], 1)
        if latencies
        else None,
        "view_switch_ms_median": round(statistics.median(switches), 2) if switches else None,
        "view_switch_ms_max": round(max(switches), 2) if switches else None,
        "stages_ms_median": {k: median(k) for k in ("ingest", "prepare", "render", "encode")},
        "frames": frames,
        "client_dropped_frames": dropped,
        "pipeline_dropped_steps": headers[-1]["dropped"] if headers else None,
    }
    print(json.dumps(result, indent=2))
    goals = [
        ("light fields/s >= 4", result["light_fields_per_s"] >= 4),
        ("latency <= 100 ms", (result["latency_ms_median"] or 1e9) <= 100),
        ("view switch <= 16 ms", (result["view_switch_ms_median"] or 1e9) <= 16),
    ]
    for name, ok in goals:
        print(f"  {'met' if ok else 'NOT met'}: {name}")
    if args.out:
        write_json(args.out, result)
    return 0


def write_json(path: str, result: dict) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as f:
        json.dump(result, f, indent=2)


# --- client (WebGPU in the page) vs server frames -----------------------------------------------
# A preset chosen in the page, timed to its pixels: the page's own render (every view), or
# the first full server frame rendered after the edit reached the server.
EDIT_JS = """async ([preset, side]) => {
  const t0 = performance.now(), epoch = (performance.timeOrigin + t0) / 1000;
  const sel = document.getElementById('preset');
  sel.value = preset; sel.dispatchEvent(new Event('change'));
  const until = (ok) => new Promise((done, fail) => {
    const poll = () => (ok() ? done(performance.now() - t0)
      : performance.now() - t0 > 600000 ? fail(new Error('no pixels in 10 minutes'))
      : requestAnimationFrame(poll));
    poll();
  });
  if (side === 'client') {
    const c = lfv.client;
    const first = await until(() => lfv.editToPixelsMs != null && lfv.lastRender
                                    && lfv.lastRender.at > t0);
    const all = await until(() => !c.busy && !c.want && !c.refine && c.then.length === 0
                                  && lfv.lastRender.only === null && lfv.lastRender.at > t0);
    return [first, all];
  }
  const f0 = lfv.frames;
  const ms = await until(() => lfv.frames > f0 && lfv.header.full && lfv.state.tf.preset === preset
    && lfv.header.done - (lfv.header.timings.render + (lfv.header.timings.prepare || 0)) / 1000
       > epoch);
  return [ms, ms];
}"""


DRAG_WAIT_JS = """([side, f0]) => {
  const t0 = window.benchT0;
  if (t0 == null) return null;
  const r = lfv.lastRender;
  if (side === 'client') return r && r.at > t0 ? r.at - t0 : null;
  const epoch = (performance.timeOrigin + t0) / 1000, h = lfv.header;
  const started = h.done - (h.timings.render + (h.timings.prepare || 0)) / 1000;
  return lfv.frames > f0 && started > epoch ? lfv.drawn[lfv.drawn.length - 1] - t0 : null;
}"""


#: The page's renderer has nothing left to draw.
IDLE_JS = (
    "!lfv.client.busy && !lfv.client.want && !lfv.client.refine && lfv.client.then.length === 0"
)


def _drags(page, side, n, what):
    """A drag in `n` moves, each timed from its pointer event to the first pixels drawn
    with it (the page: the view shown; the server: a frame at the reduced size it renders
    while a drag lasts). `what`: "tf" drags an opacity point of the TF editor up, "orbit"
    drags across the view (the rig turns)."""
    target = "#tf" if what == "tf" else "#view"
    page.evaluate(
        f"window.benchT0 = null; document.querySelector('{target}').addEventListener("
        "'pointermove', () => { window.benchT0 = performance.now(); }, {capture: true})"
    )
    box = page.locator(target).bounding_box()
    if what == "tf":
        x, a = page.evaluate("lfv.state.tf.points[3]")
        px, py = box["x"] + x * box["width"], box["y"] + (1 - a) * box["height"]
        step = (0, -4)
    else:
        px, py = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        step = (4, 0)
    page.mouse.move(px, py)
    page.mouse.down()
    times = []
    for k in range(1, n + 1):
        print(f"  {side}: {what} drag {k} of {n}", file=sys.stderr, flush=True)
        f0 = page.evaluate("lfv.frames")
        page.evaluate("window.benchT0 = null")
        page.mouse.move(px + step[0] * k, py + step[1] * k)
        handle = page.wait_for_function(DRAG_WAIT_JS, arg=[side, f0], timeout=120_000)
        times.append(handle.json_value())
    page.mouse.up()
    page.wait_for_timeout(1000)
    return times


def _side(page, side, seconds, edits, presets):
    print(f"measuring the {side} side", file=sys.stderr, flush=True)
    """One side's figures, measured on the open page (playing, then paused for the edits)."""
    count = "lfv.renders" if side == "client" else "lfv.frames"
    page.evaluate("lfv.fromSource.length = 0")
    page.evaluate("lfv.state.playing || lfv.send({type: 'play'})")
    page.wait_for_function("lfv.state.playing", timeout=120_000, polling=250)
    n0, t0 = page.evaluate(f"[{count}, performance.now()]")
    sizes = []
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        sizes.append(
            page.evaluate("lfv.volumeBytes" if side == "client" else "lfv.frameBytes || null")
        )
        page.wait_for_timeout(200)
    n1, t1, latencies = page.evaluate(f"[{count}, performance.now(), lfv.fromSource.slice()]")
    page.evaluate("lfv.send({type: 'pause'})")
    page.wait_for_function("lfv.state.playing === false", timeout=120_000, polling=250)
    page.wait_for_timeout(500)
    first, full = [], []
    for k in range(edits):
        print(f"  {side}: TF preset {k + 1} of {edits}", file=sys.stderr, flush=True)
        a, b = page.evaluate(EDIT_JS, [presets[k % len(presets)], side])
        first.append(a)
        full.append(b)
    drags = _drags(page, side, edits, "tf")
    page.wait_for_function(IDLE_JS if side == "client" else "true", timeout=600_000, polling=250)
    orbits = _drags(page, side, edits, "orbit")
    sizes = [v for v in sizes if v]

    def med(vals):
        return round(statistics.median(vals), 1) if vals else None

    return {
        "light_fields_per_s": round(1000 * (n1 - n0) / (t1 - t0), 3),
        "light_fields": n1 - n0,
        "latency_ms_median": med(latencies),
        "bytes_per_step_median": int(statistics.median(sizes)) if sizes else None,
        "preset_to_pixels_ms_median": med(first),
        "preset_to_all_views_ms_median": med(full),
        "tf_drag_to_pixels_ms_median": med(drags),
        "orbit_drag_to_pixels_ms_median": med(orbits),
    }


def compare(args, argv) -> int:
    from playwright.sync_api import sync_playwright

    steps = Steps.scene("supernova", args.size, args.steps)
    for i in range(args.steps):
        steps.get(i)
    camera = lfdvr.LightFieldCamera.orbit(steps.get(0), views=args.views, view_size=args.view_size)
    handle = lfdvr.view(steps, camera, "fire", backend=args.backend, render="client", playing=False)
    presets = ["cool", "bone", "fire"]
    try:
        with sync_playwright() as p:
            flags = args.gpu_flags.split()
            browser = p.chromium.launch(executable_path=args.chromium, args=flags, headless=True)
            page = browser.new_page(viewport={"width": 1200, "height": 800})
            page.goto(handle.url)
            page.wait_for_function(
                "window.lfv && lfv.side !== 'probing' && lfv.info", timeout=120_000
            )
            if page.evaluate("lfv.side") != "client":
                print(f"the page does not render: {page.evaluate('lfv.sideReason')}")
                return 1
            page.wait_for_function("lfv.renders > 0", timeout=600_000)
            adapter = page.evaluate("lfv.adapter")
            client = _side(page, "client", args.seconds, args.edits, presets)
            # (switched once the page's last render is done: a device destroyed in the middle
            # of a long dispatch holds a software adapter's GPU process up)
            page.wait_for_function(IDLE_JS, timeout=600_000, polling=250)
            page.evaluate("lfv.client.fallback('benchmark: server frames now')")
            page.wait_for_function("lfv.frames > 0", timeout=120_000)
            server = _side(page, "server", args.seconds, args.edits, presets)
            browser.close()
    finally:
        handle.close()
    result = {
        "date": time.strftime("%Y-%m-%d"),
        "command": "python profiling/viewer_bench.py "
        + " ".join(sys.argv[1:] if argv is None else argv),
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "adapter": adapter,
        "server_backend": args.backend,
        "size": args.size,
        "views": list(args.views),
        "view_size": list(args.view_size),
        "client": client,
        "server": server,
    }
    print(json.dumps(result, indent=2))
    rows = [
        ("light fields/s", "light_fields_per_s"),
        ("latency, source to pixels (ms)", "latency_ms_median"),
        ("bytes per step on the wire", "bytes_per_step_median"),
        ("TF preset to pixels (ms)", "preset_to_pixels_ms_median"),
        ("TF preset to every view (ms)", "preset_to_all_views_ms_median"),
        ("TF drag to pixels (ms)", "tf_drag_to_pixels_ms_median"),
        ("orbit drag to pixels (ms)", "orbit_drag_to_pixels_ms_median"),
    ]
    print(f"\n{'':34}{'client (' + adapter + ')':>40}{'server (' + args.backend + ')':>20}")
    for name, key in rows:
        print(f"{name:34}{str(client[key]):>40}{str(server[key]):>20}")
    if args.out:
        write_json(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
