"""The streaming pipeline's overlap, measured: pipelined vs step after step, same work.

Two sources of the same per-step cost:

* "cpu": the supernova simulated on the fly (numpy, a real CPU cost per
  step, like a simulation in flight or a decoder), competing with the
  renderer for the cores;
* "wait": precomputed steps delivered after a sleep of the same duration,
  like a reader waiting on a disk, a network or a probe.

Sequential: get step t, render it, get step t + 1, ... Pipelined:
`Renderer.stream` gets and plans step t + 1 while step t renders. Each runs
`repeats` times, interleaved; the best wall time of each is compared.

The simulated source runs on one core, as a producer thread does: numpy's
BLAS is limited to one thread (threadpoolctl) during the measurement. With
BLAS on every core the source leaves no core for the overlap to use.
"""

from __future__ import annotations

import contextlib
import time

from .. import _core, scenes
from .._camera import LightFieldCamera  # noqa: F401
from .._stream import Renderer
from .._transfer import TransferFunction
from .runner import rig


def _times(steps: int) -> list[float]:
    return [0.2 + 0.6 * k / max(steps - 1, 1) for k in range(steps)]


def _simulated(size: int, steps: int):
    for t in _times(steps):
        yield scenes.supernova(size, t=t)


def _waiting(volumes, delay: float):
    for v in volumes:
        time.sleep(delay)
        yield v


def _race(renderer, make_source, steps: int, repeats: int) -> tuple[float, float]:
    sequential, pipelined = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for v in make_source():
            renderer.render(v)
        sequential.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        n = sum(1 for _ in renderer.stream(make_source(), mode="lossless"))
        pipelined.append(time.perf_counter() - t0)
        if n != steps:
            raise RuntimeError(f"lossless stream delivered {n} of {steps} steps")
    return min(sequential), min(pipelined)


def _one_blas_thread():
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # the measurement still runs, with BLAS as it is
        return contextlib.nullcontext(), "default"
    return threadpool_limits(limits=1, user_api="blas"), 1


def measure(size=192, steps=8, views=(8, 8), total=256, repeats=2, backend="cpu") -> dict:
    limit, blas_threads = _one_blas_thread()
    with limit:
        result = _measure(size, steps, views, total, repeats, backend)
    result["source_blas_threads"] = blas_threads
    return result


def _measure(size, steps, views, total, repeats, backend) -> dict:
    first = scenes.supernova(size, t=0.2)
    camera = rig(first, 3, views, total)
    renderer = Renderer(camera, TransferFunction.preset("fire"), backend=backend)
    renderer.render(first)  # warm-up: first-call costs are in no stage
    # Each stage alone: the source's cost per step and the renders'.
    t0 = time.perf_counter()
    for _ in _simulated(size, steps):
        pass
    t_source = time.perf_counter() - t0
    volumes = list(_simulated(size, steps))  # for the waiting source
    t0 = time.perf_counter()
    for v in volumes:
        renderer.render(v)
    t_render = time.perf_counter() - t0
    delay = t_source / steps
    cpu_seq, cpu_pipe = _race(renderer, lambda: _simulated(size, steps), steps, repeats)
    wait_seq, wait_pipe = _race(renderer, lambda: _waiting(volumes, delay), steps, repeats)
    cores = _core.max_threads()
    return {
        "size": size,
        "steps": steps,
        "views": f"{views[0]}x{views[1]}",
        "total": total,
        "threads": cores,
        "source_seconds": t_source,
        "render_seconds": t_render,
        "cpu_sequential_seconds": cpu_seq,
        "cpu_pipelined_seconds": cpu_pipe,
        "cpu_speedup": cpu_seq / cpu_pipe,
        "wait_sequential_seconds": wait_seq,
        "wait_pipelined_seconds": wait_pipe,
        "wait_speedup": wait_seq / wait_pipe,
        # Perfect overlap of a waiting source hides the shorter stage behind the longer;
        # a CPU source can only use what the renderer's threads leave of the cores.
        "wait_ideal_speedup": (t_source + t_render) / max(t_source, t_render),
        "cpu_ideal_speedup": (t_source + t_render) / max(t_source, t_render + t_source / cores),
    }
