"""Streams cannot hang: every BaseException from any stage ends the stream with the error,
and a break, an exception, a KeyboardInterrupt or close() ends every thread promptly,
even while the source is blocked inside next().

Each consumer runs under a watchdog (a thread joined with a timeout), and every source
that blocks does so for a bounded time, so a regression fails instead of hanging CI.

The threads and hand-offs are the stream's, whatever backend renders the steps, so these
run on the CPU (tests/test_stream.py and test_stream_copy.py stream on every backend).
"""

import _thread
import asyncio
import threading
import time

import numpy as np
import pytest

import lfdvr
from lfdvr import _stream as stream_module

#: A hang detector, not a timing: a healthy stream ends in milliseconds.
WATCHDOG = 20.0
#: Bound on how long a test source blocks, so that an abandoned thread always exits.
BLOCK = 30.0
#: How soon a stopped stream must be gone: the design target is "well under 1 s"
#: (measured about 0.1 s, most of it the wait before a blocked source is abandoned);
#: the old pipeline stalled for 5 s.
PROMPT = 1.0
MODES = ["lossless", "latest"]


class CustomStop(BaseException):
    """A BaseException that is none of the standard ones."""


KINDS = [KeyboardInterrupt, SystemExit, GeneratorExit, asyncio.CancelledError, CustomStop]


@pytest.fixture(scope="module")
def scene():
    vol = lfdvr.Volume(np.linspace(0, 1, 6**3, dtype=np.float32).reshape(6, 6, 6))
    cam = lfdvr.LightFieldCamera.orbit(vol, views=(2, 1), view_size=(4, 4))
    return vol, lfdvr.Renderer(cam, lfdvr.TransferFunction.preset("fire"))


def stream_threads():
    return {t for t in threading.enumerate() if t.name.startswith("lfdvr-stream")}


def under_watchdog(consume):
    """Runs consume() in a thread; returns what it returned or raised. Fails if it hangs."""
    outcome = {}

    def run():
        try:
            outcome["value"] = consume()
        except BaseException as exc:  # noqa: BLE001 - the test inspects it
            outcome["error"] = exc

    t = threading.Thread(target=run, daemon=True, name="test-consumer")
    t.start()
    t.join(WATCHDOG)
    assert not t.is_alive(), f"the stream hung for {WATCHDOG} s"
    return outcome


def assert_threads_end(threads, within=PROMPT):
    deadline = time.monotonic() + within
    for t in threads:
        t.join(max(0.0, deadline - time.monotonic()))
    alive = [t.name for t in threads if t.is_alive()]
    assert not alive, f"threads still running: {alive}"


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("kind", KINDS, ids=lambda k: k.__name__)
def test_every_base_exception_from_the_source_ends_the_stream(scene, kind, mode):
    vol, r = scene
    before = stream_threads()

    def source():
        yield vol
        yield vol
        raise kind("source stopped")

    def consume():
        return [f.index for f in r.stream(source(), mode=mode)]

    outcome = under_watchdog(consume)
    err = outcome.get("error")
    if kind in (KeyboardInterrupt, SystemExit):
        assert type(err) is kind  # raised as itself, so Ctrl-C and sys.exit() still work
    else:
        assert isinstance(err, lfdvr.StepError), outcome
        assert type(err.error) is kind and err.__cause__ is err.error
        assert (err.index, err.stage) == (2, "source")
    assert_threads_end(stream_threads() - before)


@pytest.mark.parametrize("mode", MODES)
def test_a_failure_at_the_first_step_ends_the_stream(scene, mode):
    _, r = scene

    def source():
        raise CustomStop("nothing to stream")
        yield  # a generator

    err = under_watchdog(lambda: list(r.stream(source(), mode=mode))).get("error")
    assert isinstance(err, lfdvr.StepError) and (err.index, err.stage) == (0, "source")


@pytest.mark.parametrize("stage", ["prepare", "render"])
@pytest.mark.parametrize(
    "kind", [KeyboardInterrupt, SystemExit, CustomStop, ValueError], ids=lambda k: k.__name__
)
def test_a_base_exception_in_a_stage_thread_reaches_the_consumer(scene, monkeypatch, stage, kind):
    vol, r = scene
    before = stream_threads()
    name = {"prepare": "prepare_job", "render": "run_job"}[stage]
    real = getattr(stream_module, name)
    calls = []

    def failing(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise kind("stage stopped")
        return real(*args, **kwargs)

    monkeypatch.setattr(stream_module, name, failing)
    outcome = under_watchdog(lambda: [f.index for f in r.stream([vol] * 5)])
    err = outcome.get("error")
    if kind in (KeyboardInterrupt, SystemExit):
        assert type(err) is kind
    else:
        assert isinstance(err, lfdvr.StepError) and type(err.error) is kind
        assert (err.index, err.stage) == (1, stage)
    assert_threads_end(stream_threads() - before)


def endless(vol):
    """Yields `vol` for ever."""
    while True:
        yield vol


def blocking_source(vol, released: threading.Event, pulled: list, first: int = 2):
    """Yields `first` steps, then blocks inside next() until released (at most BLOCK s)."""
    for k in range(first):
        pulled.append(k)
        yield vol
    released.wait(BLOCK)
    pulled.append(first)
    yield vol
    pulled.append(first + 1)  # reached only if the stream asked for another step
    yield vol


@pytest.mark.parametrize("mode", MODES)
def test_break_while_the_source_blocks_returns_at_once(scene, mode):
    vol, r = scene
    before = stream_threads()
    released, pulled = threading.Event(), []
    waiting = {}

    def consume():
        for f in r.stream(blocking_source(vol, released, pulled), mode=mode):
            if f.index == 1:
                time.sleep(0.05)  # let the source enter its blocking wait
                waiting["threads"] = stream_threads() - before
                waiting["t0"] = time.perf_counter()
                break
        return time.perf_counter() - waiting["t0"]

    outcome = under_watchdog(consume)
    assert "value" in outcome, outcome
    assert outcome["value"] < PROMPT
    mine = waiting["threads"]
    workers = [t for t in mine if not t.name.endswith("-ingest")]
    assert len(workers) == 2 and not any(t.is_alive() for t in workers)
    # The ingest thread is abandoned inside the source; once the source returns it
    # exits without delivering or pulling another step.
    released.set()
    assert_threads_end(mine)
    assert pulled == [0, 1, 2]


@pytest.mark.parametrize("mode", MODES)
def test_close_from_another_thread_ends_a_waiting_consumer(scene, mode):
    vol, r = scene
    before = stream_threads()
    released, pulled = threading.Event(), []
    s = r.stream(blocking_source(vol, released, pulled), mode=mode)
    got = []
    two = threading.Event()

    def consume():
        for f in s:
            got.append(f.index)
            if f.index == 1:  # "latest" may drop step 0
                two.set()
        return time.perf_counter()

    t0 = {}

    def close_when_waiting():
        two.wait(WATCHDOG)
        time.sleep(0.05)  # the consumer is now waiting for step 2, the source blocked
        t0["t"] = time.perf_counter()
        s.close()

    closer = threading.Thread(target=close_when_waiting)
    closer.start()
    outcome = under_watchdog(consume)
    closer.join(WATCHDOG)
    assert "value" in outcome, outcome
    assert got in ([0, 1], [1])
    assert outcome["value"] - t0["t"] < PROMPT
    assert next(s, None) is None  # a closed stream stays ended
    released.set()
    assert_threads_end(stream_threads() - before)
    assert pulled == [0, 1, 2]


def test_close_and_with_end_an_endless_stream(scene):
    vol, r = scene
    before = stream_threads()

    def consume():
        with r.stream(endless(vol)) as frames:
            for f in frames:
                if f.index == 3:
                    break
        s = r.stream(endless(vol), mode="latest")
        n = len([f.index for f, _ in zip(s, range(3))])
        s.close()
        return n

    assert under_watchdog(consume).get("value") == 3
    assert_threads_end(stream_threads() - before)


def test_a_stream_closed_before_it_starts_yields_nothing(scene):
    vol, r = scene
    before = stream_threads()
    s = r.stream([vol, vol])
    s.close()
    assert list(s) == []
    assert not (stream_threads() - before)


@pytest.mark.parametrize("mode", MODES)
def test_an_exception_in_the_loop_body_stops_the_stream(scene, mode):
    vol, r = scene
    before = stream_threads()

    def consume():
        for f in r.stream(endless(vol), mode=mode):
            if f.index >= 2:  # "latest" may drop step 2
                raise ValueError("consumer failed")

    err = under_watchdog(consume).get("error")
    assert isinstance(err, ValueError)
    assert_threads_end(stream_threads() - before)


def test_keyboard_interrupt_while_waiting_for_a_frame_stops_the_stream(scene):
    # Ctrl-C reaches the main thread, which is waiting inside next() for a step
    # that a blocked source will not deliver.
    vol, r = scene
    before = stream_threads()
    released, pulled = threading.Event(), []
    two = threading.Event()
    sent = {}

    def interrupt_when_waiting():
        if two.wait(WATCHDOG):
            time.sleep(0.05)
            sent["t"] = time.perf_counter()
            _thread.interrupt_main()

    interrupter = threading.Thread(target=interrupt_when_waiting)
    interrupter.start()
    got = []
    try:
        with pytest.raises(KeyboardInterrupt):
            for f in r.stream(blocking_source(vol, released, pulled)):
                got.append(f.index)
                if len(got) == 2:
                    two.set()
        stopped = time.perf_counter()
    finally:
        two.set()
        released.set()
        interrupter.join(WATCHDOG)
    assert got == [0, 1]
    assert stopped - sent["t"] < PROMPT
    assert_threads_end(stream_threads() - before)


def test_many_short_streams_leave_no_threads(scene):
    vol, r = scene
    before = stream_threads()
    n_before = threading.active_count()
    for k in range(40):
        for f in r.stream(iter([vol] * 5), mode=MODES[k % 2]):
            if f.index == k % 3:
                break
    assert_threads_end(stream_threads() - before)
    assert threading.active_count() == n_before
