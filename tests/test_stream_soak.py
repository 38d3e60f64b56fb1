"""A long stream of tiny steps keeps its memory and its thread count flat.

3,000 steps per mode by default; `LFDVR_SOAK_STEPS=20000` runs the long soak
(about a minute per mode on a 2-core machine; numbers in docs/reliability.md).
"""

import os
import threading
import time

import numpy as np
import pytest

import lfdvr

STEPS = int(os.environ.get("LFDVR_SOAK_STEPS", "3000"))
WARMUP = max(200, STEPS // 10)
SAMPLE_EVERY = 100
#: Allowed RSS growth after warm-up: 30 MB, or 2 kB a step for a shorter soak. A
#: leaked frame (its light field, stats and timings) is about 6 kB a step here, so a
#: leak of one frame a step fails even the 3,000-step soak; measured growth is 0.0 MB.
RSS_GROWTH_MB = 30.0
RSS_GROWTH_PER_STEP_KB = 2.0

pytestmark = pytest.mark.skipif(
    not os.path.exists("/proc/self/status"), reason="reads VmRSS and Threads from /proc/self/status"
)


def proc_status(field: str) -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise KeyError(field)


def rss_mb() -> float:
    return proc_status("VmRSS") / 1024


def os_threads() -> int:
    return proc_status("Threads")


@pytest.mark.parametrize("mode", ["lossless", "latest"])
def test_a_long_stream_of_tiny_steps_keeps_memory_and_threads_flat(mode):
    vol = lfdvr.Volume(np.zeros((2, 2, 2), np.float32))
    cam = lfdvr.LightFieldCamera.orbit(vol, views=(1, 1), view_size=(2, 2))
    r = lfdvr.Renderer(cam, lfdvr.TransferFunction.preset("fire"))
    buf = np.zeros((2, 2, 2), np.float32)

    def source():  # one reused buffer: every step goes through the copy on ingest
        for k in range(STEPS):
            buf[:] = (k % 10) / 10
            yield buf
            if mode == "latest":
                time.sleep(0.0002)  # a live source: some steps are dropped, most are not

    py_before, os_before = threading.active_count(), os_threads()
    delivered = dropped = last = 0
    samples = []  # (step, RSS MB, OS threads, Python threads) after warm-up
    for f in r.stream(source(), mode=mode):
        delivered += 1
        dropped += f.dropped
        last = f.index
        if f.index >= WARMUP and (not samples or f.index - samples[-1][0] >= SAMPLE_EVERY):
            samples.append((f.index, rss_mb(), os_threads(), threading.active_count()))
    assert last == STEPS - 1
    assert delivered + dropped == STEPS
    if mode == "lossless":
        assert delivered == STEPS and dropped == 0
    if mode == "latest" and len(samples) < 2:
        pytest.skip("the source outran the display: too few frames delivered to sample")
    growth = max(s[1] for s in samples) - samples[0][1]
    print(
        f"\nsoak {mode}: {STEPS} steps, {delivered} delivered, {dropped} dropped, "
        f"RSS {samples[0][1]:.1f} -> {samples[-1][1]:.1f} MB (max growth {growth:.1f} MB), "
        f"OS threads {sorted({s[2] for s in samples})}, "
        f"Python threads {sorted({s[3] for s in samples})}"
    )
    bound = min(RSS_GROWTH_MB, max(4.0, RSS_GROWTH_PER_STEP_KB * (STEPS - WARMUP) / 1024))
    assert growth < bound, f"RSS grew {growth:.1f} MB in {STEPS - WARMUP} steps (bound {bound:.1f})"
    # Flat: never more threads than at warm-up (fewer once the source is exhausted
    # and the stages finish one after the other).
    assert max(s[2] for s in samples) == samples[0][2], "threads were added during the stream"
    assert max(s[3] for s in samples) == py_before + 3  # ingest, prepare, render
    assert threading.active_count() == py_before
    # The stage threads' OpenMP teams go with them (a moment after their master thread).
    deadline = time.monotonic() + 5.0
    while os_threads() > os_before and time.monotonic() < deadline:
        time.sleep(0.02)
    assert os_threads() <= os_before
