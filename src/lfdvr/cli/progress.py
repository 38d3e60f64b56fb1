"""Progress of long command-line work: a tqdm bar on a terminal, plain log lines otherwise
(a CI log, a file, a pipe), so that a long render is never silent."""

from __future__ import annotations

import sys
import time

LOG_EVERY_S = 5.0  # seconds between log lines when stderr is not a terminal


def _is_terminal(stream) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


def log(message: str, stream=None):
    """One line on stderr, prefixed with 'lfdvr: '."""
    stream = stream or sys.stderr
    print(f"lfdvr: {message}", file=stream, flush=True)


class Progress:
    """Counts steps of `desc` up to `total` (None: unknown): `update(n)`, then `close()`.

    On a terminal it is a tqdm bar; elsewhere it writes "lfdvr: desc 3/20 (15%), 4.1 s"
    lines, the first and last always and at most one every LOG_EVERY_S seconds between.
    """

    def __init__(self, total=None, desc="work", unit="step", stream=None):
        self.total, self.desc, self.unit = total, desc, unit
        self.stream = stream or sys.stderr
        self.n = self._logged = 0
        self.t0 = self._last = time.perf_counter()
        self._bar = None
        if _is_terminal(self.stream):
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=desc, unit=unit, file=self.stream, leave=False)

    def update(self, n: int = 1):
        self.n += n
        if self._bar is not None:
            self._bar.update(n)
            return
        now = time.perf_counter()
        if self.n == n or now - self._last >= LOG_EVERY_S or self.n == self.total:
            self._last = now
            self._line()

    def _line(self):
        self._logged = self.n
        done = f"{self.n}/{self.total}" if self.total else f"{self.n}"
        share = f" ({100 * self.n / self.total:.0f}%)" if self.total else ""
        units = self.unit if self.unit == "%" else self.unit + "s"
        log(
            f"{self.desc} {done} {units}{share}, {time.perf_counter() - self.t0:.1f} s", self.stream
        )

    def close(self):
        if self._bar is not None:
            self._bar.close()
        elif self.n != self._logged:
            self._line()  # the last count, when it was not logged yet

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def progress(iterable, total=None, desc="work", unit="step", stream=None):
    """`iterable`'s items, counted by a `Progress`."""
    with Progress(total, desc, unit, stream) as bar:
        for item in iterable:
            yield item
            bar.update(1)
