"""Medians, speed-ups, tables and the JSON / CSV files of a benchmark run."""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import os
import statistics

from ..io.writers import atomic_output
from .presets import BRICKED
from .runner import COSTS, COUNTS, DEVICE_COUNTS, DEVICE_STAGES, STAGES

#: The baselines every brick renderer's speed-up is taken against.
BASELINES = ("octree", "naive")

GROUP = (
    "study",
    "dims",
    "dtype",
    "views",
    "view_count",
    "total",
    "view_size",
    "shading",
    "renderer",
    "brick_request",
    "brick",
)


def _key(row: dict) -> tuple:
    return tuple(row.get(k) for k in GROUP)


def summarise(rows: list[dict]) -> list[dict]:
    """One entry per configuration and renderer: medians over orbit steps and repetitions,
    and for the brick renderers the speed-up over octree and naive at the same configuration."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        if "error" not in r:
            groups.setdefault(_key(r), []).append(r)
    out = []
    for key, rs in groups.items():
        s = dict(zip(GROUP, key))
        s["runs"] = len(rs)
        for k in ("t_total",) + STAGES + ("samples_per_s",):
            s[k] = statistics.median(r[k] for r in rs)
        for k in COUNTS + ("samples_per_voxel", "pixels"):
            s[k] = statistics.median(r[k] for r in rs)
        for k in DEVICE_STAGES + DEVICE_COUNTS + COSTS:
            values = [r[k] for r in rs if r.get(k) is not None]
            if values:
                s[k] = statistics.median(values)
            elif k in COSTS:
                s[k] = None
        s["backend"], s["device"] = rs[0].get("backend"), rs[0].get("device")
        out.append(s)
    base = {}
    for s in out:
        if s["renderer"] in BASELINES:
            base[(s["study"], s["views"], s["total"], s["shading"], s["renderer"])] = s["t_total"]
    for s in out:
        for ref in BASELINES:
            t = base.get((s["study"], s["views"], s["total"], s["shading"], ref))
            s[f"speedup_vs_{ref}"] = t / s["t_total"] if t and s["t_total"] > 0 else None
    out.sort(
        key=lambda s: (
            s["study"],
            s["shading"],
            s["total"],
            s["view_count"],
            s["renderer"],
            s["brick"] or 0,
        )
    )
    return out


def errors(rows: list[dict]) -> list[dict]:
    return [r for r in rows if "error" in r]


def headline(summary: list[dict]) -> list[dict]:
    """Per configuration of each study, the fastest brick size of each brick renderer with
    its speed-ups: the numbers the paper and docs/benchmarks.md's targets are about."""
    best: dict[tuple, dict] = {}
    for s in summary:
        if s["renderer"] not in BRICKED:
            continue
        k = (s["study"], s["views"], s["total"], s["shading"], s["renderer"])
        if k not in best or s["t_total"] < best[k]["t_total"]:
            best[k] = s
    return list(best.values())


def shading_cost(summary: list[dict]) -> list[dict]:
    """Per configuration run with shading off and on, each renderer's shaded cost per sample over
    its unshaded one (core-ns per sample; CPU runs only)."""
    flat = {}
    for s in summary:
        if not s["shading"] and s.get("core_ns_per_sample"):
            flat[
                (
                    s["study"],
                    s["dims"],
                    s["views"],
                    s["total"],
                    s["renderer"],
                    s.get("brick_request"),
                )
            ] = s
    out = []
    for s in summary:
        f = flat.get(
            (s["study"], s["dims"], s["views"], s["total"], s["renderer"], s.get("brick_request"))
        )
        if s["shading"] and f and s.get("core_ns_per_sample"):
            out.append(
                {
                    "study": s["study"],
                    "dims": s["dims"],
                    "views": s["views"],
                    "total": s["total"],
                    "renderer": s["renderer"],
                    "brick": s.get("brick"),
                    "flat_core_ns": f["core_ns_per_sample"],
                    "shaded_core_ns": s["core_ns_per_sample"],
                    "shaded_over_flat": s["core_ns_per_sample"] / f["core_ns_per_sample"],
                }
            )
    return out


def _fmt(v, digits=3):
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{digits}g}" if abs(v) < 1000 else f"{v:.0f}"
    return str(v)


#: The columns of the two tables a run prints: times and speed-ups; costs and bandwidths.
TIMES = (
    "study",
    "dims",
    "views",
    "total",
    "shading",
    "renderer",
    "brick_request",
    "brick",
    "t_total",
    "t_render",
    "samples",
    "samples_per_s",
    "sub_buffers",
    "speedup_vs_octree",
    "speedup_vs_naive",
)
COST_COLUMNS = (
    "study",
    "dims",
    "views",
    "total",
    "shading",
    "renderer",
    "brick_request",
    "brick",
    "t_render",
    "core_ns_per_sample",
    "t_ess",
    "ess_gbs",
    "t_transfer",
    "transfer_gbs",
    "t_composite",
    "composite_gbs",
)


def table(summary: list[dict], columns=TIMES) -> str:
    cells = [[c for c in columns]] + [[_fmt(s.get(c)) for c in columns] for s in summary]
    widths = [max(len(row[i]) for row in cells) for i in range(len(columns))]
    lines = ["  ".join(v.rjust(w) for v, w in zip(row, widths)) for row in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def document(machine: dict, preset: str, studies, rows, summary, peer=None, stream=None) -> dict:
    """Everything a run measured, as results.json holds it."""
    return {
        "machine": machine,
        "preset": preset,
        "studies": [dataclasses.asdict(s) for s in studies],
        "summary": summary,
        "headline": headline(summary),
        "shading_cost": shading_cost(summary),
        "peer": peer,
        "stream": stream,
        "runs": rows,
    }


def text(doc: dict) -> list[str]:
    """The lines a run prints at its end (`main` prints them again from a results.json)."""
    m, summary = doc["machine"], doc["summary"]
    lines = ["", table(summary), ""]
    lines.append(
        f"per-sample cost (core-ns = render time x {m.get('omp_threads')} threads / samples, "
        "CPU only) and stage bandwidths (GB/s, bytes read + written)"
    )
    lines += [table(summary, COST_COLUMNS), ""]
    lines.append(
        f"memory copy: {_fmt(m.get('copy_gbs'))} GB/s read + written "
        f"({m.get('copy_method', 'not measured')})"
    )
    for r in errors(doc["runs"]):
        lines.append(
            f"failed: {r['study']} {r['views']} {r['total']}² {r['renderer']} "
            f"brick {r['brick_request']}: {r['error']}"
        )
    peer, s = doc.get("peer"), doc.get("stream")
    if peer and "error" not in peer:
        lines.append(
            f"peer: VTK {peer['vtk_version']} fixed-point caster {peer['vtk_seconds_total']:.2f} s "
            f"({peer['vtk_threads']} threads) vs lfdvr {peer['lfdvr_method']} "
            f"{peer['lfdvr_seconds_total']:.2f} s for {peer['views']} views of "
            f"{peer['view_size'][0]}x{peer['view_size'][1]}: {peer['vtk_over_lfdvr']:.1f}x"
        )
    elif peer:
        lines.append(f"peer: skipped ({peer['error']})")
    if s:
        lines.append(
            f"stream: {s['steps']} steps of a {s['size']}^3 supernova, "
            f"{s['views']} views at {s['total']}²: "
            f"simulated source {s['cpu_sequential_seconds']:.2f} s step after step, "
            f"{s['cpu_pipelined_seconds']:.2f} s pipelined: {s['cpu_speedup']:.2f}x (bound on "
            f"{s['threads']} cores {s['cpu_ideal_speedup']:.2f}x); waiting source "
            f"{s['wait_sequential_seconds']:.2f} s vs {s['wait_pipelined_seconds']:.2f} s: "
            f"{s['wait_speedup']:.2f}x (ideal {s['wait_ideal_speedup']:.2f}x)"
        )
    for h in doc["headline"]:
        parts = [
            f"{h['study']} {h['dims']} {h['views']} views {h['total']}² shading "
            f"{'on' if h['shading'] else 'off'}: {h['renderer']} (brick {h['brick']}) "
            f"{h['t_total']:.3g} s"
        ]
        if h.get("core_ns_per_sample"):
            parts[0] += f", {h['core_ns_per_sample']:.3g} core-ns/sample"
        for ref in BASELINES:
            if h.get(f"speedup_vs_{ref}"):
                parts.append(f"{h[f'speedup_vs_{ref}']:.2f}x {ref}")
        lines.append("; ".join(parts))
    for c in shading_cost(summary):
        brick = f" (brick {c['brick']})" if c["brick"] else ""
        lines.append(
            f"shading cost {c['study']} {c['dims']} {c['views']} views {c['total']}²: "
            f"{c['renderer']}{brick} "
            f"{c['shaded_core_ns']:.3g} core-ns/sample shaded vs {c['flat_core_ns']:.3g} flat: "
            f"{c['shaded_over_flat']:.2f}x"
        )
    return lines


def write(out_dir: str, doc: dict) -> dict[str, str]:
    """results.json (everything), runs.csv and summary.csv; returns the paths."""
    os.makedirs(out_dir, exist_ok=True)
    paths = {
        "json": os.path.join(out_dir, "results.json"),
        "runs": os.path.join(out_dir, "runs.csv"),
        "summary": os.path.join(out_dir, "summary.csv"),
    }
    # Each file complete under its name or not there (a full disk, Ctrl-C): atomic_output.
    with atomic_output(paths["json"]) as out:
        out.file.write(json.dumps(doc, indent=1, default=str).encode())
    for name, data in (("runs", doc["runs"]), ("summary", doc["summary"])):
        fields = []
        for r in data:
            fields += [k for k in r if k not in fields]
        text = io.StringIO(newline="")
        w = csv.DictWriter(text, fieldnames=fields)
        w.writeheader()
        w.writerows(data)
        with atomic_output(paths[name]) as out:
            out.file.write(text.getvalue().encode())
    return paths


def main(argv=None) -> int:
    """Prints the tables of a results.json again."""
    p = argparse.ArgumentParser(prog="python -m lfdvr.bench", description=main.__doc__)
    p.add_argument("results", help="results.json of an `lfdvr bench` run")
    args = p.parse_args(argv)
    with open(args.results) as f:
        print("\n".join(text(json.load(f))))
    return 0
