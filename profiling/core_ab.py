"""Two builds of the core module timed against each other, render by render.

    python profiling/core_ab.py A.so B.so --size 256 --views 16 --total 1024 --rounds 9
    python profiling/core_ab.py A.so B.so --quilt --rounds 5          # the VTK peer's quilt rig

Each round runs one child process per build, alternating which goes first;
a child loads its `_core` module file in place of the installed one, renders
each configuration once untimed and then `--repeats` times, and reports the
render stage's thread CPU time per sample (one OpenMP thread: CPU time moves
less than wall time on a machine shared with other work). The summary is the
median over rounds of B's time over A's, per configuration, and checks that
both builds took the same samples and gave the same images (their hashes).
Copy a build's module out of build/ (or site-packages) before rebuilding.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import tempfile


def child(args) -> None:
    spec = importlib.util.spec_from_file_location("lfdvr._core", args.child)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["lfdvr._core"] = mod
    spec.loader.exec_module(mod)
    import time

    import lfdvr
    from lfdvr.bench.runner import VolumeSource, render_kwargs, rig, transfer_function

    vol = VolumeSource(path=args.volume).get()
    tf = transfer_function(vol)
    if args.quilt:
        from lfdvr.bench.vtk_peer import looking_glass_portrait_rig

        cams = [looking_glass_portrait_rig(vol)]
    else:
        cams = [rig(vol, p, (args.views, args.views), args.total) for p in args.positions]
    out = []
    for shading in args.shading:
        for ci, cam in enumerate(cams):
            kw = dict(render_kwargs(args.renderer, args.brick), shading=True if shading else None)
            if args.quilt:
                from lfdvr.bench.vtk_peer import VTK_ERT

                kw["ert"] = VTK_ERT
            lf = lfdvr.render(vol, cam, tf, **kw)  # warm-up (buffers, pages)
            times = []
            for _ in range(args.repeats):
                t0 = time.thread_time()  # the render runs on this thread (one OpenMP thread)
                lf = lfdvr.render(vol, cam, tf, **kw)
                times.append(time.thread_time() - t0)
            samples = int(lf.stats["samples"])
            out.append(
                dict(
                    config=f"shading={int(shading)} cam={ci}",
                    ns=1e9 * min(times) / samples,
                    samples=samples,
                    image=hashlib.sha1(lf.images.tobytes()).hexdigest()[:12],
                )
            )
    print(json.dumps(out))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("a", nargs="?")
    ap.add_argument("b", nargs="?")
    ap.add_argument("--child")
    ap.add_argument("--volume")
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--scene", default="supernova")
    ap.add_argument("--views", type=int, default=16)
    ap.add_argument("--total", type=int, default=1024)
    ap.add_argument("--positions", type=int, nargs="+", default=[0])
    ap.add_argument("--brick", default=64, type=lambda s: s if s == "auto" else int(s))
    ap.add_argument("--renderer", default="bricked")
    ap.add_argument("--shading", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--quilt", action="store_true")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    if args.child:
        return child(args)

    from lfdvr.bench.runner import VolumeSource, save_volume

    tmp = tempfile.mkdtemp(prefix="core_ab_")
    volume = os.path.join(tmp, "volume.npz")
    save_volume(VolumeSource(scene=args.scene, size=args.size).get(), volume)
    common = [
        "--volume", volume, "--views", str(args.views), "--total", str(args.total),
        "--brick", str(args.brick), "--renderer", args.renderer, "--repeats", str(args.repeats),
        "--positions", *map(str, args.positions), "--shading", *map(str, args.shading),
    ]  # fmt: skip
    if args.quilt:
        common.append("--quilt")
    env = dict(os.environ, OMP_NUM_THREADS="1")
    ratios: dict[str, list[float]] = {}
    seen: dict[str, dict] = {}
    for r in range(args.rounds):
        res = {}
        for build in (args.a, args.b) if r % 2 == 0 else (args.b, args.a):
            cmd = [sys.executable, __file__, "--child", build, *common]
            res[build] = json.loads(
                subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
            )
        for ra, rb in zip(res[args.a], res[args.b]):
            c = ra["config"]
            ratios.setdefault(c, []).append(rb["ns"] / ra["ns"])
            same = ra["samples"] == rb["samples"] and ra["image"] == rb["image"]
            seen[c] = dict(a_ns=ra["ns"], b_ns=rb["ns"], same=same, samples=ra["samples"])
            note = "" if same else "  (images or samples differ)"
            ab = f"A {ra['ns']:.2f} B {rb['ns']:.2f} ns/sample, B/A {rb['ns'] / ra['ns']:.3f}"
            print(f"round {r}: {c}: {ab}{note}", flush=True)
    for c, v in ratios.items():
        print(f"{c}: B/A median {statistics.median(v):.3f} over {len(v)} rounds "
              f"(min {min(v):.3f}, max {max(v):.3f}); samples {seen[c]['samples']}, "
              f"{'same images' if seen[c]['same'] else 'IMAGES DIFFER'}")  # fmt: skip


if __name__ == "__main__":
    main()
