"""What the stream sources share: their error, the newest-step slot of "latest" mode and
the base class (an iterator of Volumes that can be closed from any thread)."""

from __future__ import annotations

import atexit
import importlib
import os
import threading
import time
import weakref
from collections.abc import Iterator

import numpy as np

from .._volume import SAMPLE_DTYPES, Volume
from ..io.readers import ReadError

MODES = ("lossless", "latest")
#: Seconds between two polls of a source that has nothing new (the waits hold no lock).
POLL = 0.01


class SourceError(ReadError):
    """A stream that cannot be read as volumes: no such variable, not 3D, not numbers, a
    truncated file, no writer behind a contact file, a message that is not an image.

    A ``ReadError`` (so a ``ValueError``); ``path``, ``format`` and ``problem`` are kept,
    and the message names all three: ``cannot read <format> '<path>': <problem>``.
    """

    def __init__(self, path, format: str, problem: str):
        self.path = os.fspath(path)
        self.format = format
        self.problem = problem
        ValueError.__init__(self, f"cannot read {format} {self.path!r}: {problem}")


def require(module: str, what: str):
    """Import an optional library, or ImportError naming the extra that installs it."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise ImportError(
            f"{what} needs the '{module}' package: pip install 'lfdvr[streams]' "
            f"(or pip install {module})"
        ) from exc


def check_mode(mode: str) -> str:
    if mode not in MODES:
        raise ValueError(f"mode must be 'lossless' or 'latest', got {mode!r}")
    return mode


def check_timeout(timeout) -> float | None:
    if timeout is None:
        return None
    try:
        value = float(timeout)
    except (TypeError, ValueError):
        raise TypeError(f"timeout must be a number of seconds or None, got {timeout!r}") from None
    if not value > 0 or not np.isfinite(value):
        raise ValueError(f"timeout must be a positive number of seconds, got {timeout!r}")
    return value


def as_samples(data: np.ndarray) -> np.ndarray:
    """`data` as the render core samples it: integers wider than 16 bits become float32
    (exact up to 2**24); the sample dtypes and float64 are left to Volume()."""
    if data.dtype.type in SAMPLE_DTYPES or data.dtype == np.float64:
        return data
    if data.dtype.kind in "iu":
        return data.astype(np.float32)
    return data


class _Latest:
    """The newest item a producer thread has made, waiting for the consumer; a newer item
    replaces it (counted in `dropped`). The producer ends it with `finish` (a reason) or
    `fail` (an exception raised to the consumer)."""

    def __init__(self):
        self._cond = threading.Condition()
        self._item = None
        self._has = False
        self._end: tuple[str, BaseException | None] | None = None
        self.dropped = 0

    def put(self, item):
        with self._cond:
            if self._has:
                self.dropped += 1
            self._item, self._has = item, True
            self._cond.notify_all()

    def finish(self, reason: str, error: BaseException | None = None):
        with self._cond:
            if self._end is None:
                self._end = (reason, error)
            self._cond.notify_all()

    def take(self, closed: threading.Event):
        """The newest item; None once the producer has finished (an item made before
        that is still delivered) or the source was closed. Raises the producer's error."""
        with self._cond:
            while not self._has and self._end is None and not closed.is_set():
                self._cond.wait(0.1)
            if self._has:
                item, self._item, self._has = self._item, None, False
                return item
            if self._end is not None and self._end[1] is not None:
                raise self._end[1]
            return None

    @property
    def reason(self) -> str | None:
        return None if self._end is None else self._end[0]


#: The sources not yet closed: closed at exit, so that their connections end in order.
_OPEN: weakref.WeakSet = weakref.WeakSet()


@atexit.register
def _close_all():
    for source in list(_OPEN):
        try:
            source.close()
        except Exception:  # noqa: BLE001 - at exit, each closes as far as it can
            pass


class StreamSource(Iterator[Volume]):
    """An iterator of the Volumes a live stream delivers, one per step, in order.

    Each step is read into an array of its own (``fresh_arrays``), so that
    ``Renderer.stream`` and ``lfdvr.view`` use it without a copy. ``times[i]`` is the
    stream's time of the i-th Volume delivered and ``steps[i]`` its step in the stream
    (counting the steps dropped before it); ``end_reason`` says why the stream ended
    (None while it runs). ``close()`` (from any thread; also ``with source:``) ends it.
    """

    #: every step is a new array, never changed afterwards: iter_volumes need not copy it
    fresh_arrays = True

    def __init__(self, mode: str):
        self.mode = check_mode(mode)
        self.times: list[float] = []
        self.steps: list[int] = []
        self.end_reason: str | None = None
        self._closed = threading.Event()
        self._done = False
        self._latest: _Latest | None = None
        self._thread: threading.Thread | None = None
        self._release_lock = threading.Lock()
        self._released = False
        _OPEN.add(self)

    # -- what a subclass provides --------------------------------------------------------
    def _next_volume(self) -> tuple[Volume, float, int] | None:
        """The next step, its time and its number, None when the stream ends."""
        raise NotImplementedError

    def _release(self):
        """Free the connection (called once, in the thread that reads)."""

    # -- the iterator --------------------------------------------------------------------
    @property
    def dropped(self) -> int:
        """Steps read from the stream but replaced by a newer one before delivery ("latest")."""
        return self._latest.dropped if self._latest is not None else 0

    def __iter__(self) -> StreamSource:
        return self

    def __next__(self) -> Volume:
        if self._done or self._closed.is_set():
            raise StopIteration
        try:
            if self.mode == "latest":
                item = self._take_latest()
            else:
                item = self._next_volume()
        except BaseException:
            self._end()
            raise
        if item is None:
            self._end()
            raise StopIteration
        volume, t, step = item
        self.times.append(float(t))
        self.steps.append(int(step))
        return volume

    def _take_latest(self):
        if self._latest is None:
            self._latest = _Latest()
            self._thread = threading.Thread(
                target=self._produce, daemon=True, name=f"lfdvr-{type(self).__name__}"
            )
            self._thread.start()
        item = self._latest.take(self._closed)
        if item is None and self.end_reason is None:
            self.end_reason = self._latest.reason or "closed"
        return item

    def _produce(self):
        latest = self._latest
        assert latest is not None
        try:
            while not self._closed.is_set():
                item = self._next_volume()
                if item is None:
                    latest.finish(self.end_reason or "end of stream")
                    return
                latest.put(item)
        except BaseException as exc:  # noqa: BLE001 - handed to the consumer
            latest.finish("error", exc)
        finally:
            self._release_once()

    def _end(self):
        self._done = True
        if self._thread is None:
            self._release_once()

    def _release_once(self):
        with self._release_lock:
            if self._released:
                return
            self._released = True
        self._release()

    def close(self):
        """Ends the stream: the iterator stops, the connection is released."""
        if self.end_reason is None:
            self.end_reason = "closed"
        self._closed.set()
        self._done = True
        if self._thread is None:
            self._release_once()
        elif self._thread is not threading.current_thread():
            self._thread.join(2.0)

    def __enter__(self) -> StreamSource:
        return self

    def __exit__(self, *exc_info):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - at interpreter exit anything may be gone
            pass

    def _wait(self, seconds: float) -> bool:
        """Sleeps (holding nothing); False once the source is closed."""
        if self._closed.is_set():
            return False
        time.sleep(seconds)
        return not self._closed.is_set()
