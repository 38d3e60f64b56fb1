"""Streaming: one light field per time step, with the paper's stages overlapped.

Three stages run in their own threads, joined by bounded queues:

  ingest  (pull the next volume from the source: a reader, a simulation)
  prepare (ESS, render order, per-view lists, sub-buffer minimisation; CPU)
  render  (working-set transfer, brick-major render, composite; the device)

so that step t + 1 is read and planned while step t renders. The compiled
core releases the GIL, so the stages really run at once.

Delivery modes: "lossless" renders every step, and a full queue blocks the
source (back-pressure); "latest" never blocks the source: a step that is
still waiting when a newer one arrives is dropped, and the next frame says
how many were. Memory stays bounded in both.

The pipeline cannot deadlock: every stage hands any exception (BaseException
included) to the consumer, every wait ends when the stream stops, and the
stream stops when the consumer breaks, raises, is interrupted or calls
close(). A source blocked inside next() cannot be interrupted from outside:
its thread is a daemon that is abandoned, and it delivers nothing afterwards.
"""

from __future__ import annotations

import collections
import dataclasses
import itertools
import threading
import time
from collections.abc import Iterator
from typing import Literal

import numpy as np

from ._camera import LightFieldCamera
from ._render import LightField, make_job, prepare_job, run_job
from ._sources import iter_volumes
from ._transfer import TransferFunction
from ._volume import Volume

Mode = Literal["lossless", "latest"]

#: Longest single wait (s) of a stage; waits also end at once when the stream stops.
_TICK = 0.1
#: How long close() waits (s) for a step that is being planned or rendered (the
#: compiled core cannot be interrupted mid-step); a longer one finishes in the
#: background, and its result is discarded.
_JOIN_WORKERS = 2.0
#: How long close() waits (s) for the ingest thread before abandoning it inside the source.
_JOIN_SOURCE = 0.1


class StepError(RuntimeError):
    """A time step failed; `index` is its position in the source, `stage` where it failed."""

    def __init__(self, index: int, stage: str, error: BaseException):
        super().__init__(f"step {index} failed in {stage}: {type(error).__name__}: {error}")
        self.index, self.stage, self.error = index, stage, error


@dataclasses.dataclass
class Frame:
    """One rendered time step."""

    index: int  # position of the step in the source
    timestamp: float  # time.time() when the step left the source
    light_field: LightField
    timings: dict  # seconds: ingest, prepare, render, latency (source to delivery)
    dropped: int = 0  # steps dropped ("latest") since the previous frame

    @property
    def images(self):
        return self.light_field.images


@dataclasses.dataclass(frozen=True)
class _Settings:
    camera: LightFieldCamera
    tf: TransferFunction
    options: dict


@dataclasses.dataclass
class _Failure:
    index: int
    stage: str
    error: BaseException


_DONE = object()  # the source is exhausted
_STOPPED = object()  # what a wait returns once the stream has stopped


class Renderer:
    """Holds a camera, a transfer function and render options; renders volumes or streams.

    Setting `camera`, `tf` or `options` takes effect from the next step that
    has not yet started its prepare stage (a step already planned keeps the
    settings it was planned with).
    """

    def __init__(self, camera: LightFieldCamera, tf: TransferFunction, **options):
        make_job(_probe_volume(), camera, tf, **options)  # validate up front
        self._settings = _Settings(camera, tf, dict(options))
        self._lock = threading.Lock()

    @property
    def camera(self) -> LightFieldCamera:
        return self._settings.camera

    @camera.setter
    def camera(self, camera: LightFieldCamera):
        self._update(camera=camera)

    @property
    def tf(self) -> TransferFunction:
        return self._settings.tf

    @tf.setter
    def tf(self, tf: TransferFunction):
        self._update(tf=tf)

    @property
    def options(self) -> dict:
        return dict(self._settings.options)

    def set_options(self, **options):
        self._update(options={**self._settings.options, **options})

    def _update(self, **changes):
        with self._lock:
            new = dataclasses.replace(self._settings, **changes)
            make_job(_probe_volume(), new.camera, new.tf, **new.options)
            self._settings = new

    def _job(self, volume: Volume):
        s = self._settings  # one snapshot per step
        return make_job(volume, s.camera, s.tf, **s.options)

    def render(self, volume: Volume, progress=None) -> LightField:
        """One volume's light field; `progress` as in lfdvr.render (the fraction done, 0..1)."""
        job = self._job(volume)
        return run_job(job, prepare_job(job), progress=progress)

    def stream(
        self,
        source,
        *,
        mode: Mode = "lossless",
        queue_size: int = 2,
        copy: bool = True,
        **source_options,
    ) -> Stream:
        """Frames of every step of `source` (see sources.iter_volumes), in order.

        `copy=True` (the default) copies each step's voxels as it leaves the
        source, so a source may refill one buffer for every step
        (`buf[:] = ...; yield buf`) and every frame still shows its own step.
        `copy=False` saves that copy: the caller then promises not to change an
        array or Volume once it has been yielded. Steps read from files are
        never copied.

        The stream ends, and its threads with it, when the loop breaks or
        raises, on a KeyboardInterrupt, or on `close()` (from any thread; also
        `with renderer.stream(...) as frames:`). An exception in a stage is
        raised in the loop as StepError; KeyboardInterrupt and SystemExit from
        the source are raised as themselves.
        """
        if mode not in ("lossless", "latest"):
            raise ValueError(f"mode must be 'lossless' or 'latest', got {mode!r}")
        if not isinstance(queue_size, int) or queue_size < 1:
            raise ValueError(f"queue_size must be a positive integer, got {queue_size!r}")
        if not isinstance(copy, bool):
            raise TypeError(f"copy must be True or False, got {copy!r}")
        volumes = iter_volumes(source, copy=copy, **source_options)
        return Stream(_Pipeline(self, volumes, mode, queue_size))


def _probe_volume() -> Volume:
    return Volume(np.zeros((2, 2, 2), np.float32))


class Stream:
    """An iterator of Frames that can be closed from any thread (see Renderer.stream)."""

    def __init__(self, pipeline: _Pipeline):
        self._pipeline = pipeline
        self._frames = pipeline.frames()

    def __iter__(self) -> Stream:
        return self

    def __next__(self) -> Frame:
        return next(self._frames)

    def close(self):
        """Stops the stream: the loop ends at its next step, and the stage threads exit."""
        self._pipeline.close()

    def __enter__(self) -> Stream:
        return self

    def __exit__(self, *exc_info):
        self.close()


class _Stop:
    """The stream's stop flag; setting it wakes every wait of every channel at once."""

    def __init__(self):
        self._event = threading.Event()
        self._conditions: list[threading.Condition] = []

    def is_set(self) -> bool:
        return self._event.is_set()

    def watch(self, condition: threading.Condition):
        self._conditions.append(condition)

    def set(self):
        self._event.set()
        for c in self._conditions:
            with c:
                c.notify_all()


class _Channel:
    """A bounded FIFO between two stages whose waits are bounded and end when the stream stops."""

    def __init__(self, maxsize: int, stop: _Stop):
        self._items: collections.deque = collections.deque()
        self._maxsize, self._stop = maxsize, stop
        self._cond = threading.Condition()
        stop.watch(self._cond)

    def put(self, item) -> bool:
        """Waits for room; False (the item not delivered) once the stream has stopped."""
        with self._cond:
            while len(self._items) >= self._maxsize and not self._stop.is_set():
                self._cond.wait(_TICK)
            if self._stop.is_set():
                return False
            self._items.append(item)
            self._cond.notify_all()
            return True

    def put_latest(self, item) -> int:
        """Never waits: drops the oldest waiting items to make room; returns how many."""
        with self._cond:
            if self._stop.is_set():
                return 0
            dropped = 0
            while len(self._items) >= self._maxsize:
                self._items.popleft()
                dropped += 1
            self._items.append(item)
            self._cond.notify_all()
            return dropped

    def get(self, producer: threading.Thread | None = None):
        """The next item, or _STOPPED once the stream has stopped. A producer
        thread that ends without a word (it cannot, short of a bug) is an error,
        not a hang."""
        with self._cond:
            while not self._items and not self._stop.is_set():
                if (
                    producer is not None
                    and producer.ident is not None
                    and not producer.is_alive()
                    and not self._items
                ):
                    raise RuntimeError(f"lfdvr stream: {producer.name} ended without a result")
                self._cond.wait(_TICK)
            if self._stop.is_set():
                return _STOPPED
            item = self._items.popleft()
            self._cond.notify_all()
            return item

    def clear(self):
        with self._cond:
            self._items.clear()  # frees the steps in flight


_stream_ids = itertools.count(1)


class _Pipeline:
    def __init__(self, renderer: Renderer, volumes: Iterator[Volume], mode: str, queue_size: int):
        self.renderer, self.volumes, self.mode = renderer, volumes, mode
        self.stop = _Stop()
        self.ingested = _Channel(1 if mode == "latest" else queue_size, self.stop)
        self.prepared = _Channel(1, self.stop)
        self.done = _Channel(queue_size, self.stop)
        self.dropped = 0
        self.dropped_lock = threading.Lock()
        sid = next(_stream_ids)
        self.ingest_thread, self.prepare_thread, self.render_thread = self.threads = [
            threading.Thread(target=f, daemon=True, name=f"lfdvr-stream{sid}-{name}")
            for f, name in (
                (self._ingest, "ingest"),
                (self._prepare, "prepare"),
                (self._render, "render"),
            )
        ]
        self._start_lock = threading.Lock()

    def frames(self) -> Iterator[Frame]:
        with self._start_lock:
            if self.stop.is_set():  # closed before the first step
                return
            for t in self.threads:
                t.start()
        try:
            while True:
                item = self.done.get(self.render_thread)
                if item is _DONE or item is _STOPPED:
                    return
                if isinstance(item, _Failure):
                    if isinstance(item.error, (KeyboardInterrupt, SystemExit)):
                        raise item.error
                    raise StepError(item.index, item.stage, item.error) from item.error
                yield item
        finally:
            self.close()

    def close(self):
        with self._start_lock:
            if self.stop.is_set():
                return  # closed already (the first close waits for the threads)
            self.stop.set()
        for ch in (self.ingested, self.prepared, self.done):
            ch.clear()
        me = threading.current_thread()
        for t, wait in (
            (self.prepare_thread, _JOIN_WORKERS),
            (self.render_thread, _JOIN_WORKERS),
            (self.ingest_thread, _JOIN_SOURCE),
        ):
            if t is not me and t.ident is not None:
                t.join(wait)  # the ingest thread may stay inside a blocked source: abandoned

    def _ingest(self):
        index = 0
        try:
            while not self.stop.is_set():
                t0 = time.perf_counter()
                try:
                    volume = next(self.volumes)  # may block for ever in user code
                except StopIteration:
                    self.ingested.put(_DONE)
                    return
                if self.stop.is_set():
                    return  # stopped while inside the source: deliver nothing
                item = (index, time.time(), volume, {"ingest": time.perf_counter() - t0})
                if self.mode == "latest":
                    dropped = self.ingested.put_latest(item)
                    if dropped:
                        with self.dropped_lock:
                            self.dropped += dropped
                elif not self.ingested.put(item):
                    return
                index += 1
        except BaseException as exc:  # noqa: BLE001 - KeyboardInterrupt, GeneratorExit too
            self.ingested.put(_Failure(index, "source", exc))

    def _prepare(self):
        index = 0
        try:
            # One core for planning: it overlaps a render that uses them all, and
            # a second full OpenMP team would preempt the render's at its barriers.
            from . import _core

            _core.set_threads(1)
            while True:
                item = self.ingested.get(self.ingest_thread)
                if item is _STOPPED:
                    return
                if item is _DONE or isinstance(item, _Failure):
                    self.prepared.put(item)
                    return
                index, stamp, volume, timings = item
                t0 = time.perf_counter()
                job = self.renderer._job(volume)
                plan = prepare_job(job)
                timings["prepare"] = time.perf_counter() - t0
                with self.dropped_lock:
                    dropped, self.dropped = self.dropped, 0
                if not self.prepared.put((index, stamp, job, plan, timings, dropped)):
                    return
        except BaseException as exc:  # noqa: BLE001
            self.prepared.put(_Failure(index, "prepare", exc))

    def _render(self):
        index = 0
        try:
            while True:
                item = self.prepared.get(self.prepare_thread)
                if item is _STOPPED:
                    return
                if item is _DONE or isinstance(item, _Failure):
                    self.done.put(item)
                    return
                index, stamp, job, plan, timings, dropped = item
                t0 = time.perf_counter()
                lf = run_job(job, plan)
                timings["render"] = time.perf_counter() - t0
                timings["latency"] = time.time() - stamp
                if not self.done.put(Frame(index, stamp, lf, timings, dropped)):
                    return
        except BaseException as exc:  # noqa: BLE001
            self.done.put(_Failure(index, "render", exc))
