"""A BP5 file's step index, checked against the files it points into before a step is read.

ADIOS2's file transport waits for bytes that are not there yet (a writer may still be
flushing them) instead of failing, and the Python bindings hold the interpreter while it
waits: a truncated BP5 file would freeze the process. So each step is checked first,
from the index (``md.idx``, ADIOS2's BP5 layout):

- a 64-byte header (byte 36: 0 little-endian; byte 37: the BP version, 5; byte 39: 1
  while a writer is active), then records of one id byte and a u64 length:
- ``w`` (the writers): writer count, aggregator count, subfile count, then one subfile
  index per writer;
- ``s`` (a step): its metadata position and size in ``md.0``, the flush count F, then per
  writer F (position, size) pairs and the position of its last chunk in its ``data.N``.

``mmd.0`` (the formats of the metadata) is a run of records: a u64 id length, a u64 info
length, the id, the info. A step is readable when ``mmd.0`` ends on a whole record, its
metadata lies inside ``md.0`` and every chunk starts inside its data file, with room
after the last one for the variable's blocks of that writer (their raw size: a lower
bound for uncompressed data).
"""

from __future__ import annotations

import os
import struct

from ._common import SourceError

HEADER = 64
FORMAT = "ADIOS2 BP file"


def is_bp5(path) -> bool:
    """Whether `path` is a BP5 folder (an mmd.0 beside md.idx; BP4 has none), even one
    whose index is cut short."""
    p = os.fspath(path)
    return os.path.isfile(os.path.join(p, "md.idx")) and os.path.isfile(os.path.join(p, "mmd.0"))


def read_index(path, fail) -> bytes:
    """A BP4 or BP5 folder's md.idx, whole; `fail(problem)` where it cannot be read or is
    shorter than its 64-byte header."""
    try:
        with open(os.path.join(os.fspath(path), "md.idx"), "rb") as f:
            buf = f.read()
    except OSError as exc:
        fail(f"its index md.idx cannot be read: {exc.strerror or exc}")
    if len(buf) < HEADER:
        fail(f"its index md.idx has {len(buf)} bytes, less than its 64-byte header")
    return buf


class BP5Index:
    def __init__(self, path):
        self.path = os.fspath(path)
        self._pos = HEADER
        self._endian = "<"
        self._writers: tuple[int, ...] = ()  # subfile of each writer rank
        self.steps: list[tuple[int, int, int, tuple, tuple[int, ...]]] = []
        self.active = True
        self.refresh()
        self.check_metadata()

    def _fail(self, problem: str):
        raise SourceError(self.path, FORMAT, problem)

    def refresh(self):
        """Reads the records added since the last call."""
        buf = read_index(self.path, self._fail)
        self._endian = "<" if buf[36] == 0 else ">"
        self.active = buf[39] == 1
        e = self._endian
        pos = self._pos
        while pos + 9 <= len(buf):
            rid = buf[pos]
            (length,) = struct.unpack_from(e + "Q", buf, pos + 1)
            body = pos + 9
            if body + length > len(buf):
                break  # a record still being written, or a truncated index (below)
            if rid == ord("w"):
                if length < 24:
                    self._fail(f"its index md.idx has a writer record of {length} bytes")
                count = struct.unpack_from(e + "Q", buf, body)[0]
                if 24 + 8 * count != length:
                    self._fail("its index md.idx has a writer record of the wrong length")
                self._writers = struct.unpack_from(f"{e}{count}Q", buf, body + 24)
            elif rid == ord("s"):
                md_pos, md_size, flushes = struct.unpack_from(e + "3Q", buf, body)
                n = len(self._writers) * (2 * flushes + 1)
                if not self._writers or 24 + 8 * n != length:
                    self._fail(
                        f"its index md.idx has a malformed record for step {len(self.steps)}"
                    )
                chunks = struct.unpack_from(f"{e}{n}Q", buf, body + 24)
                self.steps.append((md_pos, md_size, flushes, chunks, self._writers))
            else:
                self._fail(f"its index md.idx has an unknown record {rid!r} at byte {pos}")
            pos = body + length
        self._pos = pos
        if pos < len(buf) and not self.active:
            self._fail(
                f"its index md.idx ends inside a record (byte {pos} of {len(buf)}): truncated"
            )

    def _size(self, name: str) -> int:
        try:
            return os.path.getsize(os.path.join(self.path, name))
        except OSError:
            self._fail(f"{name} is missing")
            raise  # not reached

    def check_metadata(self):
        """Refuses an index whose steps' metadata are not all in md.0, or an mmd.0 that
        ends inside a record (ADIOS2 would wait for the first and crash on the second)."""
        md = self._size("md.0")
        for step, (md_pos, md_size, *_) in enumerate(self.steps):
            if md_pos + md_size > md:
                self._fail(
                    f"md.0 is truncated: step {step}'s metadata end at byte "
                    f"{md_pos + md_size}, the file has {md}"
                )
        try:
            with open(os.path.join(self.path, "mmd.0"), "rb") as f:
                mmd = f.read()
        except OSError:
            self._fail("mmd.0 is missing")
        pos, e = 0, self._endian
        while pos + 16 <= len(mmd):
            id_len, info_len = struct.unpack_from(e + "2Q", mmd, pos)
            pos += 16 + id_len + info_len
        if (pos != len(mmd) and not self.active) or (self.steps and not mmd):
            self._fail(
                f"mmd.0 is truncated: it ends inside a record ({len(mmd)} bytes, the record "
                f"needs {max(pos, 16)})"
            )

    def check_step(self, step: int, needs: dict[int, int] | None = None):
        """Refuses a step whose bytes are not all in the files. `needs`: the bytes each
        writer rank holds of the variable to be read."""
        if step >= len(self.steps):
            self.refresh()
            self.check_metadata()
        if step >= len(self.steps):
            return  # not in the index yet: ADIOS2 read it from a newer one
        md_pos, md_size, flushes, chunks, writers = self.steps[step]
        sizes: dict[int, int] = {}
        per = 2 * flushes + 1
        for rank, subfile in enumerate(writers):
            name = f"data.{subfile}"
            if subfile not in sizes:
                sizes[subfile] = self._size(name)
            have = sizes[subfile]
            entry = chunks[rank * per : (rank + 1) * per]
            flushed = 0
            for f in range(flushes):
                pos, size = entry[2 * f], entry[2 * f + 1]
                flushed += size
                if pos + size > have:
                    self._fail(self._short(step, name, pos + size, have))
            last = entry[-1]
            need = last + max(0, (needs or {}).get(rank, 0) - flushed)
            if need > have or last > have:
                self._fail(self._short(step, name, max(need, last), have))

    @staticmethod
    def _short(step: int, name: str, end: int, have: int) -> str:
        return (
            f"{name} is truncated: step {step}'s data reach byte {end}, the file has {have} "
            "(or the data are compressed by an operator this ADIOS2 lacks)"
        )
