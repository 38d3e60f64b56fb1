#!/usr/bin/env python3
"""The live viewer end to end: a supernova stream rendered, encoded, sent and drawn in
headless Chromium on this machine.

    python bench/viewer_bench.py                      # 96^3, 8x6 views of 128^2, CPU
    python bench/viewer_bench.py --backend cuda --out results/viewer_gpu.json

Reports light fields drawn per second in the browser, the latency from the end of
the render on the server to the pixels drawn in the page (both on one clock:
loopback), the per-stage times the frames carry, and the client's view-switch
time (pointer event to the new view drawn, no server round trip). The steps are
generated before the measurement, so the source costs nothing.
Goals: >= 4 light fields/s, latency <= 100 ms, view switch <= 16 ms.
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
    args = ap.parse_args(argv)

    from playwright.sync_api import sync_playwright

    steps = Steps.scene("supernova", args.size, args.steps)
    for i in range(args.steps):  # generated up front: the bench measures delivery, not the source
        steps.get(i)
    camera = lfdvr.LightFieldCamera.orbit(steps.get(0), views=args.views, view_size=args.view_size)
    handle = lfdvr.view(steps, camera, "fire", backend=args.backend)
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
        "command": "python bench/viewer_bench.py "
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
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            json.dump(result, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
