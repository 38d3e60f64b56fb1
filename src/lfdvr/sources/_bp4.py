"""A BP4 file's step index, checked against the files it points into before a step is read.

As with BP5 (_bp5.py), ADIOS2's BP4 reader waits for bytes that are not there instead of
failing, holding the interpreter: a truncated BP4 file would freeze the process. So each
step is checked first, from the index (``md.idx``, ADIOS2's BP4 layout):

- a 64-byte header (byte 36: 0 little-endian; byte 37: the BP version, 4; byte 38: 1
  while a writer is active), then one 64-byte record per step and writer group: the
  step, the rank, the positions in ``md.0`` of the step's process-group index, variable
  index and attribute index, the position where its metadata end, a timestamp;
- a process-group index in ``md.0``: a u64 count and a u64 length, then per group a u16
  length and the entry: the name (u16 length, bytes), a Fortran flag byte, the process
  id (u32), the time-step name (u16 length, bytes), the time step (u32) and the group's
  position in its data file (u64);
- in ``data.N`` each group starts with ``[PGI`` and a u64 length counted from that
  length field on.

A step is readable when its metadata lie inside ``md.0`` and each of its groups lies
whole inside a data file.
"""

from __future__ import annotations

import os
import struct

from ._bp5 import read_index
from ._common import SourceError

HEADER = 64
RECORD = 64
FORMAT = "ADIOS2 BP file"


def is_bp4(path) -> bool:
    """Whether `path` is a BP4 folder: an md.idx whose header says version 4 (BP5 has an
    mmd.0 beside it)."""
    p = os.fspath(path)
    index = os.path.join(p, "md.idx")
    if not os.path.isfile(index) or os.path.isfile(os.path.join(p, "mmd.0")):
        return False
    try:
        with open(index, "rb") as f:
            head = f.read(HEADER)
    except OSError:
        return False
    return len(head) == HEADER and head[37] == 4


class BP4Index:
    def __init__(self, path):
        self.path = os.fspath(path)
        self._endian = "<"
        self.steps: list[tuple[int, int]] = []  # per step: (process-group index, metadata end)
        self.active = True
        self.refresh()
        self.check_metadata()

    def _fail(self, problem: str):
        raise SourceError(self.path, FORMAT, problem)

    def refresh(self):
        """Reads the index again (its records are a few per step)."""
        buf = read_index(self.path, self._fail)
        self._endian = e = "<" if buf[36] == 0 else ">"
        self.active = buf[38] == 1
        whole = (len(buf) - HEADER) // RECORD
        if not self.active and HEADER + whole * RECORD != len(buf):
            self._fail(f"its index md.idx ends inside a record ({len(buf)} bytes): truncated")
        steps: dict[int, tuple[int, int]] = {}
        for r in range(whole):
            step, _, pg, _, _, end = struct.unpack_from(e + "6Q", buf, HEADER + r * RECORD)
            steps.setdefault(step, (pg, end))
        self.steps = [steps[s] for s in sorted(steps)]

    def _read(self, name: str, pos: int, size: int) -> bytes:
        try:
            with open(os.path.join(self.path, name), "rb") as f:
                f.seek(pos)
                return f.read(size)
        except OSError:
            self._fail(f"{name} is missing")
            raise  # not reached

    def _data_files(self) -> dict[str, int]:
        try:
            names = [n for n in os.listdir(self.path) if n.startswith("data.")]
        except OSError as exc:
            self._fail(f"its folder cannot be listed: {exc.strerror or exc}")
        if not names:
            self._fail("it has no data file (data.0)")
        return {n: os.path.getsize(os.path.join(self.path, n)) for n in sorted(names)}

    def check_metadata(self):
        """Refuses an index whose steps' metadata are not all in md.0."""
        try:
            md = os.path.getsize(os.path.join(self.path, "md.0"))
        except OSError:
            self._fail("md.0 is missing")
        for step, (_, end) in enumerate(self.steps):
            if end > md:
                self._fail(
                    f"md.0 is truncated: step {step}'s metadata end at byte {end}, "
                    f"the file has {md}"
                )

    def check_step(self, step: int, needs=None):
        """Refuses a step whose bytes are not all in the files (`needs`, the bytes per
        writer, is BP5's: BP4's groups carry their own lengths)."""
        if step >= len(self.steps):
            self.refresh()
        if step >= len(self.steps):
            return  # not in the index yet: ADIOS2 read it from a newer one
        self.check_metadata()
        pg = self.steps[step][0]
        e = self._endian
        head = self._read("md.0", pg, 16)
        if len(head) < 16:
            self._fail(f"md.0 is truncated inside step {step}'s index")
        count, length = struct.unpack(e + "2Q", head)
        body = self._read("md.0", pg + 16, length)
        if len(body) < length or count > length:
            self._fail(f"md.0 is truncated inside step {step}'s index")
        files = self._data_files()
        pos = 0
        for _ in range(count):
            try:
                (n,) = struct.unpack_from(e + "H", body, pos)
                entry = body[pos + 2 : pos + 2 + n]
                (name_len,) = struct.unpack_from(e + "H", entry, 0)
                q = 2 + name_len + 1 + 4
                (step_len,) = struct.unpack_from(e + "H", entry, q)
                q += 2 + step_len + 4
                (offset,) = struct.unpack_from(e + "Q", entry, q)
            except struct.error:
                self._fail(f"md.0 has a malformed group index for step {step}")
            pos += 2 + n
            self._check_group(step, offset, files)

    def _check_group(self, step: int, offset: int, files: dict[str, int]):
        """A process group at `offset` of a data file: whole in one of them."""
        e = self._endian
        for name, have in files.items():
            if offset + 12 > have:
                continue
            head = self._read(name, offset, 12)
            if head[:4] != b"[PGI":
                continue
            (length,) = struct.unpack_from(e + "Q", head, 4)
            if offset + 4 + length <= have:
                return
            self._fail(
                f"{name} is truncated: step {step}'s data reach byte {offset + 4 + length}, "
                f"the file has {have}"
            )
        self._fail(
            f"the data files are truncated: step {step}'s group at byte {offset} is in none of "
            f"{', '.join(f'{n} ({s} bytes)' for n, s in files.items())}"
        )
