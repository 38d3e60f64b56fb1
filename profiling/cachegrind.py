"""Last-level cache misses of the naive, octree and bricked CPU renderers under cachegrind.

    python profiling/cachegrind.py --size 128 --views 8x8 --total 256x256 --brick-size 32 \
        --out results/cg
    python profiling/cachegrind.py --renderers octree bricked bricked-paper

The renderers are those of `lfdvr bench` (the same names, volume source, rig
and transfer function: lfdvr.bench.runner).

Each renderer runs on one thread (OMP_NUM_THREADS=1) under
``valgrind --tool=cachegrind`` with a fixed simulated cache (48 KiB 12-way D1,
2 MiB 16-way LL, 64-byte lines), so the counts are deterministic and do not
depend on the host's caches or on other load.

Only the render is counted. A baseline run does everything except the render
(interpreter start, imports, volume load, camera, job set-up) and its counts
are subtracted. Valgrind 3.19's cachegrind has no client requests to switch
collection on and off, and the render runs inside a nanobind lambda, so
subtraction is the reliable way; the counts are exactly reproducible, so the
difference is too. Two more runs stop after the empty-space pass (octree
build; the brick planner's ESS, order, lists and sub-buffers), which splits
each call into "ESS" (a full pass over a fresh volume: what every time step of
a stream pays) and "render" (the rest: for bricked, building the working-set
pool of non-empty bricks, the CPU's stand-in for the transfer, the brick
marches and the composite).

The volume is generated once here and handed to the runs as an .npz file, so
the baseline that is subtracted stays small next to the render.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import shutil
import subprocess
import sys
import tempfile

from lfdvr.bench.machine import git_commit
from lfdvr.bench.presets import BRICKED, RENDERERS
from lfdvr.bench.runner import VolumeSource, render_kwargs, rig, save_volume, transfer_function

# The simulated cache: fixed so that runs on different machines compare.
LL_BYTES = 2097152
CACHE_ARGS = ["--cache-sim=yes", "--D1=49152,12,64", f"--LL={LL_BYTES},16,64"]
DEFAULT_RENDERERS = ("naive", "octree", "bricked")
BASELINE = "none"  # the child that does everything but the render


def _pair(text: str) -> tuple[int, int]:
    parts = text.lower().split("x")
    if len(parts) == 1:
        parts = parts * 2
    try:
        a, b = (int(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected N or NxM, got {text!r}") from None
    return a, b


def child(args) -> None:
    """One run under valgrind: set up, then the stages of renderer `args.child` that
    `args.stage` names (all, or only the empty-space pass)."""
    from lfdvr import _core
    from lfdvr._params import tf_args, volume_args
    from lfdvr._render import make_job, prepare_job, run_job

    vol = VolumeSource(path=args.volume).get()
    cam = rig(vol, 0, args.views, args.total)
    tf = transfer_function(vol)
    renderer = "bricked" if args.child == BASELINE else args.child
    # The job (validation, backend import, _core load) is built in the baseline too.
    job = make_job(vol, cam, tf, **render_kwargs(renderer, args.brick_size))
    stats = {}
    if args.child == BASELINE:
        pass
    elif renderer in BRICKED:
        prepared = prepare_job(job)  # ESS, render order, lists, sub-buffers
        if args.stage != "ess":
            stats = run_job(job, prepared).stats
    elif renderer == "octree" and args.stage == "ess":
        # What render_octree does before it marches: build and classify the octree.
        _core.octree(volume_args(vol), tf_args(tf), job.octree_leaf)
    else:
        stats = run_job(job).stats
    with open(args.stats, "w") as f:
        json.dump({k: v for k, v in stats.items() if isinstance(v, (int, float, str))}, f)


def read_summary(path: str) -> dict[str, int]:
    """The totals of a cachegrind.out file: its 'events:' names and 'summary:' counts."""
    events = summary = None
    with open(path) as f:
        for line in f:
            if line.startswith("desc:") and "LL cache" in line and f"{LL_BYTES} B" not in line:
                # Valgrind falls back to the host's caches when an option is rejected.
                raise RuntimeError(f"{path}: simulated LL is not the one asked for: {line.strip()}")
            if line.startswith("events:"):
                events = line.split()[1:]
            elif line.startswith("summary:"):
                summary = [int(v) for v in line.split()[1:]]
    if events is None or summary is None or len(events) != len(summary):
        raise RuntimeError(f"{path}: no 'events:'/'summary:' lines of matching length")
    return dict(zip(events, summary))


def read_functions(path: str) -> collections.Counter:
    """Last-level data misses (DLmr + DLmw) per function name of a cachegrind.out file.

    Stripped code (the release-built _core, numpy) has no names: it is '???'.
    """
    per_fn = collections.Counter()
    fn, cols = None, None
    with open(path) as f:
        for line in f:
            if line.startswith("events:"):
                events = line.split()[1:]
                cols = (events.index("DLmr") + 1, events.index("DLmw") + 1)
            elif line.startswith("fn="):
                fn = line[3:].strip()
            elif fn and cols and line[:1].isdigit():
                v = line.split()  # line number, then the counts (trailing zeros left out)
                per_fn[fn] += sum(int(v[c]) for c in cols if c < len(v))
    return per_fn


def stage_by_function(after: str, before: str, top: int = 6) -> dict[str, int]:
    """The functions whose LL misses grew most from run `before` to run `after`."""
    d = read_functions(after)
    d.subtract(read_functions(before))
    return dict(d.most_common(top))


def run_under_cachegrind(
    args, renderer: str, workdir: str, stage: str = "all"
) -> tuple[dict, dict]:
    what = renderer if stage == "all" else f"{renderer}-{stage}"
    out = os.path.join(workdir, f"cachegrind.out.{what}")
    stats = os.path.join(workdir, f"stats.{what}.json")
    cmd = [
        "valgrind",
        "--tool=cachegrind",
        *CACHE_ARGS,
        f"--cachegrind-out-file={out}",
        sys.executable,
        os.path.abspath(__file__),
        "--child",
        renderer,
        "--stage",
        stage,
        "--volume",
        args.volume,
        "--views",
        "x".join(map(str, args.views)),
        "--total",
        "x".join(map(str, args.total)),
        "--brick-size",
        str(args.brick_size),
        "--stats",
        stats,
    ]
    # One thread: the simulated cache is one core's; fixed hash seed: same dict layouts.
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONHASHSEED="0")
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(
            f"cachegrind run '{what}' failed ({proc.returncode}):\n{proc.stderr[-3000:]}"
        )
    with open(stats) as f:
        return read_summary(out), json.load(f)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--renderers",
        nargs="+",
        default=list(DEFAULT_RENDERERS),
        choices=list(RENDERERS),
        help=f"renderers to count ({' '.join(DEFAULT_RENDERERS)})",
    )
    p.add_argument("--size", type=int, default=128, help="supernova voxels per side (128)")
    p.add_argument("--time", type=float, default=0.5, help="supernova time step t (0.5)")
    p.add_argument("--views", type=_pair, default=(8, 8), help="columns x rows (8x8)")
    p.add_argument("--total", type=_pair, default=(256, 256), help="total resolution (256x256)")
    p.add_argument(
        "--brick-size",
        type=int,
        default=32,
        help="brick edge in cells (32: the largest power of two whose brick, apron "
        "included, fits in half the simulated 2 MiB LL, as default_brick_size "
        "picks for a 2 MiB L2)",
    )
    p.add_argument("--out", help="folder for results.json and the cachegrind.out files")
    # Internal: the run under valgrind.
    p.add_argument("--child", choices=[BASELINE, *RENDERERS], help=argparse.SUPPRESS)
    p.add_argument("--stage", default="all", choices=["all", "ess"], help=argparse.SUPPRESS)
    p.add_argument("--volume", help=argparse.SUPPRESS)
    p.add_argument("--stats", help=argparse.SUPPRESS)
    return p


def main(argv=None) -> int:
    p = parser()
    args = p.parse_args(argv)
    if args.child:
        child(args)
        return 0
    if min(args.size, args.brick_size, *args.views, *args.total) < 1:
        p.error("--size, --brick-size, --views and --total must be positive")
    if shutil.which("valgrind") is None:
        print("valgrind not found: install it (Debian: apt-get install valgrind)", file=sys.stderr)
        return 2

    workdir = args.out or tempfile.mkdtemp(prefix="lfdvr-cachegrind-")
    os.makedirs(workdir, exist_ok=True)
    args.volume = save_volume(
        VolumeSource(t=args.time, size=args.size).get(), os.path.join(workdir, "volume.npz")
    )

    base, _ = run_under_cachegrind(args, BASELINE, workdir)
    ess = {
        m: run_under_cachegrind(args, m, workdir, "ess")[0]
        for m in args.renderers
        if m == "octree" or m in BRICKED
    }
    pixels = args.total[0] * args.total[1]

    def ll(counts, minus):
        return (counts["DLmr"] + counts["DLmw"]) - (minus["DLmr"] + minus["DLmw"])

    rows = {}
    for m in args.renderers:
        counts, stats = run_under_cachegrind(args, m, workdir)
        d = {k: counts[k] - base.get(k, 0) for k in counts}
        total = ll(counts, base)
        ess_ll = ll(ess[m], base) if m in ess else 0
        march = total - ess_ll
        # Timings taken under valgrind mean nothing; keep the counts.
        counts_only = {k: v for k, v in stats.items() if not k.startswith("t_")}
        before = os.path.join(
            workdir, f"cachegrind.out.{m}-ess" if m in ess else f"cachegrind.out.{BASELINE}"
        )
        by_fn = stage_by_function(os.path.join(workdir, f"cachegrind.out.{m}"), before)
        rows[m] = dict(
            samples=stats["samples"],
            Ir=d["Ir"],
            D1_misses=d["D1mr"] + d["D1mw"],
            LL_misses=total,
            LL_misses_ess=ess_ll,
            LL_misses_render=march,
            LL_render_per_sample=march / max(stats["samples"], 1),
            LL_per_pixel=total / pixels,
            render_by_function=by_fn,
            raw=counts,
            render_stats=counts_only,
        )
    ref = rows.get("bricked")
    for r in rows.values():
        r["LL_vs_bricked"] = r["LL_misses"] / max(ref["LL_misses"], 1) if ref else None
        r["LL_render_vs_bricked"] = (
            r["LL_misses_render"] / max(ref["LL_misses_render"], 1) if ref else None
        )

    print(
        f"supernova {args.size}^3 t={args.time} float32, {args.views[0]}x{args.views[1]} views, "
        f"{args.total[0]}x{args.total[1]} total, brick {args.brick_size}, 1 thread, "
        f"simulated D1 48 KiB / LL 2 MiB (baseline subtracted)"
    )
    print(
        f"{'renderer':13} {'samples':>10} {'Ir (M)':>8} {'LL miss':>9} {'ESS':>8} {'render':>9} "
        f"{'render/smp':>10} {'LL/pixel':>8} {'total/brk':>9} {'render/brk':>10}"
    )
    for m, r in rows.items():
        print(
            f"{m:13} {r['samples']:>10} {r['Ir'] / 1e6:>8.1f} {r['LL_misses']:>9} "
            f"{r['LL_misses_ess']:>8} {r['LL_misses_render']:>9} "
            f"{r['LL_render_per_sample']:>10.4f} {r['LL_per_pixel']:>8.2f} "
            f"{_ratio(r['LL_vs_bricked']):>9} {_ratio(r['LL_render_vs_bricked']):>10}"
        )
    for m, r in rows.items():
        parts = ", ".join(f"{fn[:40]} {n}" for fn, n in r["render_by_function"].items() if n > 0)
        print(f"{m} render stage by function: {parts}")
    print(
        f"baseline (no render): Ir {base['Ir'] / 1e6:.1f} M, "
        f"LL misses {base['DLmr'] + base['DLmw']}"
    )
    result = dict(
        config=dict(
            scene="supernova",
            size=args.size,
            t=args.time,
            views=args.views,
            total=args.total,
            brick_size=args.brick_size,
            threads=1,
            cache=CACHE_ARGS,
            valgrind=_valgrind_version(),
            source=git_commit() or "unknown",
        ),
        baseline=base,
        ess=ess,
        renderers=rows,
    )
    path = os.path.join(workdir, "results.json")
    with open(path, "w") as f:
        json.dump(result, f, indent=1)
    print(f"wrote {path}")
    return 0


def _ratio(v) -> str:
    return "-" if v is None else f"{v:.2f}"


def _valgrind_version() -> str:
    return subprocess.run(["valgrind", "--version"], capture_output=True, text=True).stdout.strip()


if __name__ == "__main__":
    sys.exit(main())
