#!/usr/bin/env python3
"""Cache hit rates and DRAM traffic of each CUDA renderer, from Nsight Compute.

    python profiling/gpu_ncu.py --size 512 --total 2048 --views 32 --brick-size 64 \\
        --out results/ncu.json
    python profiling/gpu_ncu.py --show results/ncu.json      # the table of an earlier run

Runs every renderer of `lfdvr bench` (the same names, volume, rig and transfer
function; lfdvr.bench.runner) once under `ncu` (one process each; the volume
is built once and handed to them as an .npz) and reads, for every
lfdvr kernel launch of that render, lts__t_sector_hit_rate.pct (L2),
l1tex__t_sector_hit_rate.pct (L1/TEX) and dram__bytes_read.sum, with
lts__t_sectors.sum and l1tex__t_sectors.sum as weights. A renderer's hit
rate is the sector-weighted mean over its launches (the bricked renderer has
one launch per brick wave plus the compositor, reported apart too); DRAM
bytes are summed. ncu flushes caches and locks clocks: hit rates only, never
durations (`lfdvr bench --preset gpu --backend cuda` times with CUDA events, outside ncu).

The render is preceded by an unprofiled warm-up (module compile, first
allocations): the child process profiles only between
cudaProfilerStart/Stop (ncu --profile-from-start off).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from lfdvr.bench.presets import RENDERERS
from lfdvr.bench.runner import VolumeSource, render_kwargs, rig, save_volume, transfer_function

HIT_L2 = "lts__t_sector_hit_rate.pct"
HIT_L1 = "l1tex__t_sector_hit_rate.pct"
DRAM = "dram__bytes_read.sum"
W_L2 = "lts__t_sectors.sum"
W_L1 = "l1tex__t_sectors.sum"
METRICS = (HIT_L2, HIT_L1, DRAM, W_L2, W_L1)
REQUIRED = (HIT_L2, HIT_L1, DRAM)
UNITS = {
    "byte": 1,
    "kbyte": 1e3,
    "mbyte": 1e6,
    "gbyte": 1e9,
    "tbyte": 1e12,
    "kibyte": 1024,
    "mibyte": 1024**2,
    "gibyte": 1024**3,
    "%": 1,
    "sector": 1,
    "": 1,
}


# ------------------------------------------------------------------- child
def child(args) -> int:
    """One render under ncu: warm-up unprofiled, then the profiled render."""
    import cupy  # optional: only the child under ncu needs it

    import lfdvr

    vol = VolumeSource(path=args.volume).get()
    cam = rig(vol, 0, (args.views, args.views), args.total)
    tf = transfer_function(vol)
    kw = dict(render_kwargs(args.renderer, args.brick_size), backend="cuda", sampling=args.sampling)
    lfdvr.render(vol, cam, tf, **kw)
    cupy.cuda.runtime.deviceSynchronize()
    cupy.cuda.profiler.start()
    lf = lfdvr.render(vol, cam, tf, **kw)
    cupy.cuda.runtime.deviceSynchronize()
    cupy.cuda.profiler.stop()
    keep = ("samples", "launches", "nonempty_bricks", "sub_buffers", "device", "sampling")
    print("LFDVR_STATS " + json.dumps({k: lf.stats[k] for k in keep if k in lf.stats}), flush=True)
    return 0


# ------------------------------------------------------------------ parent
def _number(text: str) -> float | None:
    text = (text or "").strip().replace(",", "")
    if text in ("", "n/a", "N/A"):
        return None
    try:
        return float(text)
    except ValueError:
        return None


def parse_ncu_csv(text: str) -> list[dict]:
    """Launch records {kernel, metric: value (base units)} from ncu --csv output.

    Reads both layouts: --page raw (one row per launch, a metric per column, a
    units row under the header) and --page details (one row per launch and
    metric: "Metric Name", "Metric Unit", "Metric Value")."""
    lines = text.splitlines()
    start = next(
        (i for i, ln in enumerate(lines) if '"Kernel Name"' in ln or ln.startswith("ID,")), None
    )
    if start is None:
        return []
    rows = list(csv.reader(io.StringIO("\n".join(lines[start:]))))
    header = rows[0]
    col = {name: i for i, name in enumerate(header)}
    launches: dict[str, dict] = {}
    if "Metric Name" in col:  # details page
        for r in rows[1:]:
            if len(r) < len(header):
                continue
            rec = launches.setdefault(r[col["ID"]], {"kernel": r[col["Kernel Name"]]})
            v = _number(r[col["Metric Value"]])
            if v is not None:
                rec[r[col["Metric Name"]]] = v * UNITS.get(
                    r[col.get("Metric Unit", -1)].strip().lower(), 1
                )
        return list(launches.values())
    # The units row has an empty ID; launches have numeric IDs (0 included).
    units = rows[1] if len(rows) > 1 and _number(rows[1][col.get("ID", 0)]) is None else None
    body = rows[2:] if units else rows[1:]
    out = []
    for r in body:
        if len(r) < len(header):
            continue
        rec = {"kernel": r[col["Kernel Name"]]}
        for m in METRICS:
            if m in col:
                v = _number(r[col[m]])
                scale = UNITS.get(units[col[m]].strip().lower(), 1) if units else 1
                if v is not None:
                    rec[m] = v * scale
        out.append(rec)
    return out


def aggregate(launches: list[dict]) -> dict:
    """Sector-weighted hit rates (plain means where the weights are missing), summed DRAM bytes."""

    def rate(key, weight):
        pairs = [(r[key], r.get(weight)) for r in launches if key in r]
        if not pairs:
            return None
        if all(w is not None for _, w in pairs) and sum(w for _, w in pairs) > 0:
            return sum(v * w for v, w in pairs) / sum(w for _, w in pairs)
        return sum(v for v, _ in pairs) / len(pairs)

    return {
        "launches": len(launches),
        "l2_hit_pct": rate(HIT_L2, W_L2),
        "l1_hit_pct": rate(HIT_L1, W_L1),
        "dram_read_bytes": sum(r.get(DRAM, 0.0) for r in launches),
        "weighted": all(W_L2 in r and W_L1 in r for r in launches),
    }


def ncu_command(ncu: str, metrics, log: Path, args, renderer: str, with_units: bool) -> list[str]:
    cmd = [
        ncu,
        "--csv",
        "--page",
        "raw",
        "--metrics",
        ",".join(metrics),
        "--kernel-name",
        "regex:^lfdvr_",
        "--profile-from-start",
        "off",
        "--target-processes",
        "all",
        "--cache-control",
        args.cache_control,
        "--launch-count",
        str(args.max_launches),
        "--log-file",
        str(log),
    ]
    if with_units:
        cmd += ["--print-units", "base"]
    cmd += [
        sys.executable,
        str(Path(__file__).resolve()),
        "--child",
        "--renderer",
        renderer,
        "--volume",
        args.volume,
        "--total",
        str(args.total),
        "--views",
        str(args.views),
        "--brick-size",
        str(args.brick_size),
    ]
    if args.sampling:
        cmd += ["--sampling", args.sampling]
    return cmd


def profile(ncu: str, renderer: str, args, workdir: Path) -> dict:
    """One renderer under ncu; falls back to fewer options if this ncu rejects some."""
    attempts = [(METRICS, True), (METRICS, False), (REQUIRED, False)]
    notes = []
    for metrics, units in attempts:
        log = workdir / f"ncu_{renderer}.csv"
        log.unlink(missing_ok=True)
        cmd = ncu_command(ncu, metrics, log, args, renderer, units)
        t0 = time.perf_counter()
        # A session of its own, so a timeout ends ncu and the profiled python together.
        proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
        )
        try:
            stdout, stderr = proc.communicate(timeout=args.timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
            return {
                "renderer": renderer,
                "error": f"ncu timed out after {args.timeout} s",
                "notes": notes,
            }
        res = subprocess.CompletedProcess(cmd, proc.returncode, stdout, stderr)
        text = log.read_text(errors="replace") if log.is_file() else ""
        launches = parse_ncu_csv(text)
        stats_line = next(
            (ln for ln in res.stdout.splitlines() if ln.startswith("LFDVR_STATS ")), None
        )
        if res.returncode == 0 and launches and all(m in launches[0] for m in REQUIRED):
            render = [
                r
                for r in launches
                if r["kernel"].startswith("lfdvr_") and "composite" not in r["kernel"]
            ]
            comp = [r for r in launches if "composite" in r["kernel"]]
            out = {
                "renderer": renderer,
                "seconds": time.perf_counter() - t0,
                "metrics": list(metrics),
                "all": aggregate(launches),
                "render": aggregate(render),
                "notes": notes,
                "truncated": len(launches) >= args.max_launches,
                "csv": text[-200000:],
                "render_stats": json.loads(stats_line[len("LFDVR_STATS ") :])
                if stats_line
                else None,
            }
            if comp:
                out["composite"] = aggregate(comp)
            return out
        notes.append(
            f"ncu rc={res.returncode} with metrics={len(metrics)} units={units}: "
            + (res.stderr or res.stdout)[-600:]
        )
    return {"renderer": renderer, "error": "ncu gave no usable metrics", "notes": notes}


def _pct(v) -> str:
    return f"{v:9.2f}" if v is not None else f"{'-':>9}"


def table(rows: list[dict]) -> str:
    head = f"{'renderer':13} {'launches':>8} {'L2 hit %':>9} {'L1 hit %':>9} {'DRAM read MB':>13}"
    lines = [head, "-" * len(head)]
    for r in rows:
        if "error" in r:
            lines.append(f"{r['renderer']:13} ERROR {r['error']}")
            continue
        a = r["all"]
        lines.append(
            f"{r['renderer']:13} {a['launches']:>8} "
            f"{_pct(a['l2_hit_pct'])} {_pct(a['l1_hit_pct'])} "
            f"{a['dram_read_bytes'] / 1e6:13.1f}"
            + ("  (first launches only)" if r["truncated"] else "")
        )
    return "\n".join(lines)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--renderers", nargs="+", default=list(RENDERERS), choices=list(RENDERERS))
    p.add_argument("--size", type=int, default=512, help="supernova voxels per side (512)")
    p.add_argument("--total", type=int, default=2048, help="total resolution, square (2048)")
    p.add_argument("--views", type=int, default=32, help="views per axis (32)")
    p.add_argument("--brick-size", type=int, default=64)
    p.add_argument("--sampling", default=None, choices=["software", "hardware"])
    p.add_argument(
        "--cache-control",
        default="all",
        choices=["all", "none"],
        help="ncu's cache flush before each profiled launch (default all)",
    )
    p.add_argument(
        "--max-launches", type=int, default=1000, help="profile at most this many launches"
    )
    p.add_argument("--timeout", type=float, default=150.0, help="seconds per renderer")
    p.add_argument("--ncu", default=shutil.which("ncu") or "ncu")
    p.add_argument("--out", default=None, help="JSON results file")
    p.add_argument("--show", metavar="JSON", help="print the table of an earlier run and stop")
    # Internal: the run under ncu.
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--renderer", default="naive", choices=list(RENDERERS), help=argparse.SUPPRESS)
    p.add_argument("--volume", help=argparse.SUPPRESS)
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    if args.child:
        return child(args)
    if args.show:
        print(table(json.loads(Path(args.show).read_text())["rows"]))
        return 0
    for name in ("size", "total", "views", "brick_size", "max_launches"):
        if getattr(args, name) < 1:
            print(f"gpu_ncu: --{name.replace('_', '-')} must be at least 1", file=sys.stderr)
            return 2
    if not (os.path.isfile(args.ncu) or shutil.which(args.ncu)):
        print(f"gpu_ncu: ncu not found ({args.ncu})", file=sys.stderr)
        return 2
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    rows = []
    with tempfile.TemporaryDirectory(prefix="lfdvr-ncu-") as workdir:
        args.volume = save_volume(
            VolumeSource(size=args.size).get(), os.path.join(workdir, "volume.npz")
        )
        for renderer in args.renderers:
            print(f"  ncu {renderer} ...", flush=True)
            rows.append(profile(args.ncu, renderer, args, Path(workdir)))
            if args.out:
                Path(args.out).write_text(json.dumps({"args": vars(args), "rows": rows}, indent=1))
    print(table(rows))
    return 0 if all("error" not in r for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
