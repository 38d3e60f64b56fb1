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
"""

from __future__ import annotations

import dataclasses
import queue
import threading
import time
from collections.abc import Iterator
from typing import Literal

from .camera import LightFieldCamera
from ._render import LightField, make_job, prepare_job, run_job
from .sources import iter_volumes
from .transfer import TransferFunction
from .volume import Volume

Mode = Literal["lossless", "latest"]


class StepError(RuntimeError):
    """A time step failed; `index` is its position in the source, `stage` where it failed."""

    def __init__(self, index: int, stage: str, error: BaseException):
        super().__init__(f"step {index} failed in {stage}: {type(error).__name__}: {error}")
        self.index, self.stage, self.error = index, stage, error


@dataclasses.dataclass
class Frame:
    """One rendered time step."""

    index: int              # position of the step in the source
    timestamp: float        # time.time() when the step left the source
    light_field: LightField
    timings: dict           # seconds: ingest, prepare, render, latency (source to delivery)
    dropped: int = 0        # steps dropped ("latest") since the previous frame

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


_DONE = object()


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

    def render(self, volume: Volume) -> LightField:
        job = self._job(volume)
        return run_job(job, prepare_job(job))

    def stream(self, source, *, mode: Mode = "lossless", queue_size: int = 2,
               **source_options) -> Iterator[Frame]:
        """Frames of every step of `source` (see sources.iter_volumes), in order."""
        if mode not in ("lossless", "latest"):
            raise ValueError(f"mode must be 'lossless' or 'latest', got {mode!r}")
        if not isinstance(queue_size, int) or queue_size < 1:
            raise ValueError(f"queue_size must be a positive integer, got {queue_size!r}")
        volumes = iter_volumes(source, **source_options)
        return _Pipeline(self, volumes, mode, queue_size).frames()


def _probe_volume() -> Volume:
    import numpy as np

    return Volume(np.zeros((2, 2, 2), np.float32))


class _Pipeline:
    def __init__(self, renderer: Renderer, volumes: Iterator[Volume], mode: str, queue_size: int):
        self.renderer, self.volumes, self.mode = renderer, volumes, mode
        self.stop = threading.Event()
        self.ingested = queue.Queue(maxsize=1 if mode == "latest" else queue_size)
        self.prepared = queue.Queue(maxsize=1)
        self.done = queue.Queue(maxsize=queue_size)
        self.dropped = 0
        self.dropped_lock = threading.Lock()
        self.threads = [threading.Thread(target=f, daemon=True, name=f"lfdvr-{f.__name__}")
                        for f in (self._ingest, self._prepare, self._render)]

    def frames(self) -> Iterator[Frame]:
        for t in self.threads:
            t.start()
        try:
            while True:
                item = self.done.get()
                if item is _DONE:
                    return
                if isinstance(item, _Failure):
                    raise StepError(item.index, item.stage, item.error) from item.error
                yield item
        finally:
            self.stop.set()
            for q in (self.ingested, self.prepared, self.done):
                _drain(q)
            for t in self.threads:
                t.join(timeout=5)

    def _put(self, q: queue.Queue, item) -> bool:
        """Blocking put that gives up when the consumer has gone."""
        while not self.stop.is_set():
            try:
                q.put(item, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def _get(self, q: queue.Queue):
        """Blocking get that gives up (returns _DONE) when the consumer has gone."""
        while not self.stop.is_set():
            try:
                return q.get(timeout=0.05)
            except queue.Empty:
                continue
        return _DONE

    def _ingest(self):
        index = 0
        while not self.stop.is_set():
            t0 = time.perf_counter()
            try:
                volume = next(self.volumes)
            except StopIteration:
                self._put(self.ingested, _DONE)
                return
            except Exception as exc:  # noqa: BLE001 - reported with its step index
                self._put(self.ingested, _Failure(index, "source", exc))
                return
            item = (index, time.time(), volume, {"ingest": time.perf_counter() - t0})
            if self.mode == "latest":
                self._replace_latest(item)
            elif not self._put(self.ingested, item):
                return
            index += 1

    def _replace_latest(self, item):
        # A waiting step that a newer one replaces is dropped.
        while True:
            try:
                self.ingested.put_nowait(item)
                return
            except queue.Full:
                try:
                    self.ingested.get_nowait()
                    with self.dropped_lock:
                        self.dropped += 1
                except queue.Empty:
                    pass

    def _prepare(self):
        # One core for planning: it overlaps a render that uses them all, and
        # a second full OpenMP team would preempt the render's at its barriers.
        from . import _core

        _core.set_threads(1)
        while not self.stop.is_set():
            item = self._get(self.ingested)
            if item is _DONE or isinstance(item, _Failure):
                self._put(self.prepared, item)
                return
            index, stamp, volume, timings = item
            try:
                t0 = time.perf_counter()
                job = self.renderer._job(volume)
                plan = prepare_job(job)
                timings["prepare"] = time.perf_counter() - t0
            except Exception as exc:  # noqa: BLE001
                self._put(self.prepared, _Failure(index, "prepare", exc))
                return
            with self.dropped_lock:
                dropped, self.dropped = self.dropped, 0
            if not self._put(self.prepared, (index, stamp, job, plan, timings, dropped)):
                return

    def _render(self):
        while not self.stop.is_set():
            item = self._get(self.prepared)
            if item is _DONE or isinstance(item, _Failure):
                self._put(self.done, item)
                return
            index, stamp, job, plan, timings, dropped = item
            try:
                t0 = time.perf_counter()
                lf = run_job(job, plan)
                timings["render"] = time.perf_counter() - t0
            except Exception as exc:  # noqa: BLE001
                self._put(self.done, _Failure(index, "render", exc))
                return
            timings["latency"] = time.time() - stamp
            if not self._put(self.done, Frame(index, stamp, lf, timings, dropped)):
                return


def _drain(q: queue.Queue):
    try:
        while True:
            q.get_nowait()
    except queue.Empty:
        pass
