"""One memory guard for every stage that allocates in proportion to its input.

Big buffers are mapped lazily, so an oversized allocation is not refused by
the system: the process is killed half-way (or, under an address-space
limit, dies of std::bad_alloc). Every stage therefore adds up what it will
touch and asks `reserve` first, which compares it with what this process
may still use, less what concurrent renders have reserved, and raises a
MemoryError naming the parts and what to lower.

What the process may use is the least of: MemAvailable (/proc/meminfo),
the cgroup's limit less its usage (v2 and v1), and the address-space limit
(RLIMIT_AS) less the process's current size, with a margin.
"""

from __future__ import annotations

import contextlib
import resource
import threading

#: Fraction of what is available that one process may reserve in all.
MARGIN = 0.9

_lock = threading.Lock()
_reserved = 0


def _meminfo_available() -> int | None:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _read_int(path: str) -> int | None:
    try:
        with open(path) as f:
            text = f.read().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None  # "max": no limit


def _cgroup_available() -> int | None:
    for limit, usage in (
        ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
        (
            "/sys/fs/cgroup/memory/memory.limit_in_bytes",
            "/sys/fs/cgroup/memory/memory.usage_in_bytes",
        ),
    ):
        lim, use = _read_int(limit), _read_int(usage)
        if (
            lim is not None and use is not None and lim < 1 << 60
        ):  # v1 says "no limit" with a huge number
            return max(lim - use, 0)
    return None


def _address_space_available() -> int | None:
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft == resource.RLIM_INFINITY:
        return None
    try:
        with open("/proc/self/status") as f:
            size = next(int(line.split()[1]) * 1024 for line in f if line.startswith("VmSize:"))
    except (OSError, StopIteration, ValueError):
        return None
    return max(soft - size, 0)


def available() -> int | None:
    """Bytes this process may still use (before the margin and reservations), or None if unknown."""
    known = [
        v
        for v in (_meminfo_available(), _cgroup_available(), _address_space_available())
        if v is not None
    ]
    return min(known) if known else None


def _gib(n: int) -> str:
    return f"{n / 1024**3:.2f} GiB" if n >= 1024**3 / 10 else f"{n / 1024**2:.1f} MiB"


@contextlib.contextmanager
def reserve(needs: dict[str, int], what: str, advice: str):
    """Holds `needs` (bytes by part) for the duration of the block, or raises MemoryError
    naming `what` needs them, its parts, and `advice` (what to lower)."""
    global _reserved
    total = int(sum(needs.values()))
    with _lock:
        free = available()
        if free is not None and total > MARGIN * free - _reserved:
            parts = ", ".join(
                f"{k} {_gib(v)}" for k, v in sorted(needs.items(), key=lambda kv: -kv[1]) if v
            )
            others = f" ({_gib(_reserved)} of it held by other renders)" if _reserved else ""
            raise MemoryError(
                f"{what} needs {_gib(total)} ({parts}) but {_gib(int(free))} of memory is "
                f"available{others}; {advice}"
            )
        _reserved += total
    try:
        yield
    finally:
        with _lock:
            _reserved -= total


def check(needs: dict[str, int], what: str, advice: str) -> None:
    """`reserve` for an allocation that is made at once and then owned by the caller."""
    with reserve(needs, what, advice):
        pass
