"""`lfdvr bench`: the paper's experiments, side by side, with machine info, tables and plots.

    from lfdvr.bench import run_bench
    result = run_bench("quick", out="out/bench-quick")

See docs/benchmarks.md for the presets and the latest results.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import signal
import threading
import time

from ..backends import cuda
from . import presets, report, vtk_peer
from .machine import machine_info
from .presets import PRESETS, RENDERERS, Study
from .runner import VolumeSource, run_studies
from .stream_overlap import measure as measure_stream

__all__ = ["PRESETS", "RENDERERS", "Study", "run_bench"]


def run_bench(
    preset: str = "quick",
    out: str | None = None,
    backend: str = "cpu",
    scene: str = "supernova",
    path: str | None = None,
    dataset: str | None = None,
    size: int | None = None,
    steps: int | None = None,
    repeats: int | None = None,
    studies: list[str] | None = None,
    views: tuple[int, int] | None = None,
    totals: tuple[int, ...] | None = None,
    peer: bool = True,
    stream: bool = True,
    plots: bool = True,
    progress: bool = True,
    argv=None,
    log=print,
) -> dict:
    """Runs a preset's studies (optionally overridden), writes results under `out`, returns them.

    `size`, `steps`, `repeats`, `views` ((nu, nv)) and `totals` replace every study's own.
    Stopped by Ctrl-C or SIGTERM (a `timeout`), it writes the runs it finished, then stops.
    """
    chosen = _studies(
        preset,
        studies,
        steps=steps,
        repeats=repeats,
        views=None if views is None else (tuple(views),),
        totals=None if totals is None else tuple(totals),
    )
    if backend == "cuda" and not cuda.available():
        raise RuntimeError(f"backend 'cuda' is not available here: {cuda.unavailable_reason()}")
    out = out or os.path.join("out", f"bench-{preset}")
    machine = machine_info(argv)
    log(
        f"lfdvr bench --preset {preset}: {sum(s.run_count() for s in chosen)} renders on {backend} "
        f"({machine['cpu']}, {machine['omp_threads']} threads); results in {out}/"
    )

    t0 = time.perf_counter()
    source = VolumeSource(scene=scene, path=path, dataset=dataset, size=size)
    rows: list[dict] = []
    peer_result = stream_result = None
    interrupted = False
    try:
        with _sigterm_interrupts():
            run_studies(chosen, source, backend=backend, progress=progress, log=log, rows=rows)
            if peer and presets.PEERS[preset]:
                peer_result = _peer(preset, out, log)
            if stream and presets.STREAMS[preset]:
                log("stream: pipelined vs step after step ...")
                stream_result = measure_stream(backend=backend, **presets.STREAMS[preset])
    except KeyboardInterrupt:
        interrupted = True
    machine["wall_seconds"] = time.perf_counter() - t0
    machine["interrupted"] = interrupted
    summary = report.summarise(rows)
    doc = report.document(machine, preset, chosen, rows, summary, peer_result, stream_result)
    paths = report.write(out, doc)
    if interrupted:
        log(f"interrupted: wrote the {len(rows)} runs that finished to {paths['json']}")
        raise KeyboardInterrupt
    figures = []
    if plots:
        from .plots import all_figures  # matplotlib: optional

        figures = all_figures(summary, out)
    for line in report.text(doc):
        log(line)
    log(f"wrote {', '.join(list(paths.values()) + figures)} in {machine['wall_seconds']:.0f} s")
    return {
        "machine": machine,
        "rows": rows,
        "summary": summary,
        "peer": peer_result,
        "stream": stream_result,
        "paths": paths,
        "figures": figures,
        "failed": report.errors(rows),
    }


def _studies(preset: str, names: list[str] | None, **over) -> tuple[Study, ...]:
    """The preset's studies, only those named, with the given fields replaced."""
    chosen = presets.preset(preset)
    if names:
        unknown = set(names) - {s.name for s in chosen}
        if unknown:
            raise ValueError(
                f"preset {preset!r} has no studies {sorted(unknown)}; "
                f"it has {[s.name for s in chosen]}"
            )
        chosen = tuple(s for s in chosen if s.name in names)
    over = {k: v for k, v in over.items() if v is not None}
    numbers = {
        "steps": [over.get("steps")],
        "repeats": [over.get("repeats")],
        "views": list(over["views"][0]) if "views" in over else [],
        "totals": list(over.get("totals", ())),
    }
    for k, values in numbers.items():
        if k in over and not (values and all(_positive(v) for v in values)):
            raise ValueError(f"{k} must be positive integers, got {over[k]!r}")
    if "views" in over and len(over["views"][0]) != 2:
        raise ValueError(f"views must be (columns, rows), got {over['views'][0]!r}")
    return tuple(dataclasses.replace(s, **over) for s in chosen)


def _positive(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 1


@contextlib.contextmanager
def _sigterm_interrupts():
    """SIGTERM (what `timeout` sends) raises KeyboardInterrupt, so the finished runs are written."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _peer(preset: str, out: str, log) -> dict:
    reason = vtk_peer.available()
    if reason:
        return {"error": reason}
    log("peer: VTK fixed-point ray caster, one view after another ...")
    try:
        return vtk_peer.bench_quilt(out=os.path.join(out, "quilts"), **presets.PEERS[preset])
    except (RuntimeError, MemoryError) as exc:
        return {"error": f"{type(exc).__name__}: {exc}"}
