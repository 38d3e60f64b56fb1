"""Time steps for the viewer: random access where the source allows, and the player
that feeds the render stream (play, pause, seek, re-render on a settings change)."""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable, Iterator

import numpy as np

from .._sources import iter_volumes
from .._volume import Volume

CACHE_BYTES = 1 << 30  # steps held for scrubbing; older ones are evicted first


class Steps:
    """Volumes by index. Random-access sources regenerate evicted steps; a live
    iterator's evicted steps are gone (seeking to them is an error)."""

    def __init__(
        self,
        *,
        get: Callable[[int], Volume] | None = None,
        count: int | None = None,
        iterator: Iterator[Volume] | None = None,
        times=None,
        cache_bytes: int = CACHE_BYTES,
    ):
        self._get, self._iterator, self._times = get, iterator, times
        self._count = count if get is not None else 0
        self.finished = get is not None
        self._cache: collections.OrderedDict[int, Volume] = collections.OrderedDict()
        self._cache_bytes, self._held = cache_bytes, 0
        self._lock = threading.Lock()

    @classmethod
    def from_source(cls, source, **options) -> Steps:
        """Steps of a Volume, a 3D/4D array, a list of Volumes, a path or any iterable."""
        if isinstance(source, Volume):
            return cls(get=lambda i: source, count=1)
        if isinstance(source, np.ndarray) and source.ndim == 4:
            vols = iter_volumes(source, **options)
            items = list(vols)
            return cls(get=items.__getitem__, count=len(items))
        if isinstance(source, (list, tuple)) and all(isinstance(v, Volume) for v in source):
            if not source:
                raise ValueError("the source has no time steps")
            return cls(get=lambda i: source[i], count=len(source))
        # A stream source's `times` grows as its steps are read (lfdvr.sources).
        times = getattr(source, "times", None) if getattr(source, "fresh_arrays", False) else None
        return cls(iterator=iter_volumes(source, **options), times=times)

    @classmethod
    def scene(cls, name: str, size: int, frames: int) -> Steps:
        from .. import scenes

        if frames < 1:
            raise ValueError(f"frames must be at least 1, got {frames}")
        if name not in scenes.names():
            raise ValueError(f"unknown scene {name!r}; valid names: {', '.join(scenes.names())}")
        ts = np.linspace(0.0, 1.0, frames) if frames > 1 else np.zeros(1)
        if name == "marschner_lobb":  # a static scene
            return cls(get=lambda i: scenes.get(name, size=size), count=frames, times=ts)
        return cls(
            get=lambda i: scenes.get(name, size=size, t=float(ts[i])), count=frames, times=ts
        )

    def count(self) -> int:
        """Steps known so far (all of them for a random-access source)."""
        return self._count

    def first(self) -> int:
        """The oldest step still reachable."""
        if self._get is not None:
            return 0
        with self._lock:
            return min(self._cache) if self._cache else 0

    def time_of(self, i: int) -> float:
        return float(self._times[i]) if self._times is not None else float(i)

    def get(self, i: int) -> Volume:
        with self._lock:
            if i in self._cache:
                self._cache.move_to_end(i)
                return self._cache[i]
        if self._get is not None:
            if not 0 <= i < self._count:
                raise IndexError(f"step {i} is outside 0..{self._count - 1}")
            vol = self._get(i)
        else:
            vol = self._pull(i)
        self._keep(i, vol)
        return vol

    def _pull(self, i: int) -> Volume:
        # Runs in the stream's ingest thread: a live source may block here.
        while self._count <= i:
            if self.finished:
                raise IndexError(f"the source ended after {self._count} steps")
            try:
                vol = next(self._iterator)
            except StopIteration:
                self.finished = True
                if self._count == 0:
                    raise ValueError("the source has no time steps") from None
                continue
            self._keep(self._count, vol)
            self._count += 1
        with self._lock:
            if i not in self._cache:
                raise IndexError(
                    f"step {i} is no longer held (cache of {self._cache_bytes >> 20} MiB)"
                )
            return self._cache[i]

    def _keep(self, i: int, vol: Volume):
        with self._lock:
            if i in self._cache:
                return
            self._cache[i] = vol
            self._held += vol.data.nbytes
            while self._held > self._cache_bytes and len(self._cache) > 1:
                _, old = self._cache.popitem(last=False)
                self._held -= old.data.nbytes


class Player:
    """The generator the render stream pulls from, steered from the server.

    Playing: yields the next step as soon as fewer than `credits` steps are in
    the pipeline (so the source is never read faster than the renderer draws),
    at most `fps` per second when set. Paused: yields the current step again
    only when asked to (`rerender`), e.g. after a camera or TF change.
    """

    def __init__(self, steps: Steps, credits: int = 2, playing: bool = True):
        self.steps = steps
        self.credits = credits
        self.playing = playing
        self.current = 0
        self.fps = 0.0
        self._pending = True  # render the first step even when paused
        self._in_flight = 0
        self._last_yield = 0.0
        self._closed = False
        self._cond = threading.Condition()
        # (step, seconds to get its volume) of each yield, in order
        self.yielded: collections.deque[tuple[int, float]] = collections.deque()

    # -- steering (any thread) -------------------------------------------------
    def _notify(self, **changes):
        with self._cond:
            for k, v in changes.items():
                setattr(self, k, v)
            self._cond.notify_all()

    def play(self):
        self._notify(playing=True)

    def pause(self):
        self._notify(playing=False)

    def seek(self, step: int):
        first, count = self.steps.first(), self.steps.count()
        if not first <= step < max(count, 1):
            raise ValueError(f"step {step} is outside {first}..{count - 1}")
        self._notify(current=step, _pending=True)

    def rerender(self):
        """Render the current step again (when paused; a playing stream picks changes up)."""
        with self._cond:
            if not self.playing:
                self._pending = True
                self._cond.notify_all()

    def set_fps(self, fps: float):
        self._notify(fps=fps)

    def delivered(self, seq: int) -> tuple[int, float]:
        """A frame for the `seq`-th yield arrived (earlier unanswered ones were dropped);
        returns its step and the seconds its volume took to get (the ingest stage; the
        stream's own ingest time also counts the player's waiting)."""
        with self._cond:
            item = None
            while self.yielded and self._seq_base <= seq:
                item = self.yielded.popleft()
                self._seq_base += 1
                self._in_flight -= 1
            self._cond.notify_all()
        return (self.current, 0.0) if item is None else item

    def close(self):
        self._notify(_closed=True)

    # -- the source of the stream (its ingest thread) ----------------------------
    def volumes(self, render_current: bool = True) -> Iterator[Volume]:
        """The steps to render; `render_current=False` after a failed step waits for the
        next play, seek or change instead of retrying it."""
        with self._cond:
            self._seq_base = 0
            self.yielded.clear()
            self._in_flight = 0
            self._pending = render_current
        while True:
            with self._cond:
                while not self._closed:
                    if self._pending:
                        break
                    if self.playing and self._in_flight < self.credits:
                        wait = (
                            self._last_yield + 1.0 / self.fps - time.perf_counter()
                            if self.fps > 0
                            else 0.0
                        )
                        if wait <= 0:
                            self.current = self._next_step()
                            break
                        self._cond.wait(wait)
                        continue
                    self._cond.wait(0.5)
                if self._closed:
                    return
                self._pending = False
                self._last_yield = time.perf_counter()
                step = self.current
            t0 = time.perf_counter()
            try:
                volume = self.steps.get(step)
            except IndexError:
                if not self.steps.finished:
                    raise
                self._notify(current=self.steps.first(), _pending=True)  # a live source ended
                continue
            with self._cond:
                self._in_flight += 1
                self.yielded.append((step, time.perf_counter() - t0))
            yield volume

    def _next_step(self) -> int:
        nxt = self.current + 1
        if nxt < self.steps.count() or not self.steps.finished:
            return nxt
        return self.steps.first()  # loop the recording
