"""Steps of an ADIOS2 variable, from an SST stream or a BP file as it is written.

The wheel's Python bindings hold the interpreter inside every call, so nothing here
waits inside ADIOS2: steps are polled (`begin_step` with no timeout) with sleeps between
the polls, the SST contact file is awaited before the engine opens, and each BP5 step is
checked against its files before it is read (see _bp5.py, _bp4.py).
"""

from __future__ import annotations

import os
import re
import threading
import time

import numpy as np

from .. import _memory
from .._volume import Volume
from ..io.readers._common import nbytes_of
from ._bp4 import BP4Index, is_bp4
from ._bp5 import BP5Index, is_bp5
from ._common import POLL, SourceError, StreamSource, as_samples, check_timeout, require

ENGINES = {"SST": "SST", "BP5": "BP5", "BP4": "BP4", "BPFILE": "BPFile"}
#: SST parameters lfdvr sets unless given: the WAN (TCP) transport works on any network.
SST_DEFAULTS = {"DataTransport": "WAN"}
#: How long (s) the SST reader's own open waits once the contact file is there; the wait
#: for the contact file itself is lfdvr's (it does not hold the interpreter).
SST_OPEN_SECONDS = 10
_TYPES = {
    "char": np.int8,
    "int8_t": np.int8,
    "uint8_t": np.uint8,
    "int16_t": np.int16,
    "uint16_t": np.uint16,
    "int32_t": np.int32,
    "uint32_t": np.uint32,
    "int64_t": np.int64,
    "uint64_t": np.uint64,
    "float": np.float32,
    "double": np.float64,
}
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def adios_message(exc: BaseException) -> str:
    """ADIOS2's exception text without its colours, time stamp and component tags."""
    text = _ANSI.sub("", str(exc))
    text = re.sub(r"^\s*\[[^\]]*\d{4}\]\s*", "", text)  # [Tue Dec 22 05:05:49 2026]
    text = text.replace("[ADIOS2 EXCEPTION]", "").strip()
    text = re.sub(r"^(<[^>]*>\s*)+:\s*", "", text)  # <Engine> <SstReader> <Open> :
    return " ".join(text.split()) or type(exc).__name__


def engine_of(path: str, engine: str | None) -> str:
    """The engine for `path`: the given one, or a BP file when `path` exists, else SST."""
    if engine is None:
        return "BPFile" if os.path.exists(path) else "SST"
    name = ENGINES.get(str(engine).upper())
    if name is None:
        raise ValueError(f"engine must be one of SST, BP5, BP4, BPFile, got {engine!r}")
    return name


def _params(params) -> dict[str, str]:
    if params is None:
        return {}
    if not isinstance(params, dict):
        raise TypeError(f"params must be a dict of engine parameters, got {params!r}")
    return {str(k): str(v) for k, v in params.items()}


def _iteration(name: str) -> tuple[int, str]:
    """openPMD's iteration number of a name (/data/ITERATION/meshes/...), for sorting."""
    m = re.match(r"^/?data/(\d+)/", name)
    return (int(m.group(1)) if m else -1, name)


def _check_box(box, shape):
    """((x0, x1), (y0, y1), (z0, z1)) as ints, half-open, at least 2 voxels each, inside
    `shape` (nz, ny, nx) when given."""
    try:
        b = tuple((int(a0), int(a1)) for a0, a1 in box)
    except (TypeError, ValueError):
        raise ValueError(f"box must be ((x0, x1), (y0, y1), (z0, z1)), got {box!r}") from None
    if len(b) != 3:
        raise ValueError(f"box must be ((x0, x1), (y0, y1), (z0, z1)), got {box!r}")
    for axis, (a0, a1) in zip("xyz", b):
        if a0 < 0 or a1 - a0 < 2:
            raise ValueError(f"box {b}: {axis} must run over 2 voxels or more from 0 up")
    if shape is not None:
        nz, ny, nx = shape
        for axis, (_, a1), n in zip("xyz", b, (nx, ny, nz)):
            if a1 > n:
                raise ValueError(f"box {b} reaches past the variable's {axis} size {n}")
    return b


class ADIOS2Source(StreamSource):
    """Volumes of one 3D variable, one per ADIOS2 step; see lfdvr.sources.adios2."""

    def __init__(
        self,
        path,
        variable: str,
        *,
        engine: str | None = None,
        params: dict | None = None,
        timeout: float | None = None,
        mode: str = "lossless",
        spacing=None,
        origin=None,
        box=None,
    ):
        super().__init__(mode)
        self._adios2 = require("adios2", "reading ADIOS2 streams")
        if not isinstance(variable, str) or not variable:
            raise TypeError(f"variable must be a variable's name, got {variable!r}")
        self.path = os.fspath(path)
        self.variable = variable
        self.engine = engine_of(self.path, engine)
        self.params = _params(params)
        self.timeout = check_timeout(timeout)
        self._spacing = None if spacing is None else spacing
        self._origin = None if origin is None else origin
        if box is not None and not callable(box):
            _check_box(box, None)
        self.box = box
        self.grid: dict | None = None  # the whole variable's shape, spacing, origin (last step)
        self._stream = None
        self._io = None
        self._index: BP5Index | BP4Index | None = None
        self._opened = False
        self._lock = threading.RLock()
        self.format = "ADIOS2 SST stream" if self.engine == "SST" else "ADIOS2 BP file"

    def _fail(self, problem: str):
        raise SourceError(self.path, self.format, problem)

    # -- opening ---------------------------------------------------------------------------
    def _deadline(self) -> float | None:
        return None if self.timeout is None else time.monotonic() + self.timeout

    def _await(self, ready, what: str) -> bool:
        """Polls `ready()` until true; False when closed; a SourceError after the timeout."""
        deadline = self._deadline()
        while not ready():
            if deadline is not None and time.monotonic() > deadline:
                self._fail(f"{what} within {self.timeout:g} s")
            if not self._wait(0.05):
                return False
        return True

    def _open(self) -> bool:
        adios2 = self._adios2
        params = dict(self.params)
        if self.engine == "SST":
            contact = self.path + ".sst"
            if not self._await(
                lambda: os.path.exists(contact), f"no SST writer appeared (no {contact!r})"
            ):
                return False
            for key, value in SST_DEFAULTS.items():
                params.setdefault(key, value)
            params.setdefault("OpenTimeoutSecs", str(SST_OPEN_SECONDS))
        else:
            if not self._await(lambda: os.path.exists(self.path), "no such file appeared"):
                return False
            params.setdefault("OpenTimeoutSecs", "5")
            bp5 = os.path.isdir(self.path) and is_bp5(self.path)
            if (bp5 or is_bp4(self.path)) and "SelectSteps" not in params:
                index = os.path.join(self.path, "md.idx")
                t0 = time.monotonic()  # a writer that has just begun writes the header soon
                while os.path.getsize(index) < 64 and time.monotonic() - t0 < 2.0:
                    if not self._wait(0.05):
                        return False
                self._index = BP5Index(self.path) if bp5 else BP4Index(self.path)
            elif not os.path.isdir(self.path) and self.engine in ("BP5", "BPFile"):
                self._fail("not a BP4/BP5 folder (a BP file is a folder holding md.idx)")
        try:
            with self._lock:
                if self._closed.is_set():
                    return False
                self._ad = adios2.Adios()
                io = self._ad.declare_io(f"lfdvr:{self.path}")
                io.set_engine(self.engine)
                io.set_parameters(params)
                self._stream = adios2.Stream(io, self.path, "r")
                self._io = io
        except Exception as exc:  # noqa: BLE001 - ADIOS2 raises RuntimeError, ValueError...
            message = adios_message(exc)
            if "did not find active Writer" in message:
                self._fail(
                    f"no writer is running: its contact file {self.path + '.sst'!r} is left "
                    "from one that ended (remove it, or start the writer)"
                )
            self._fail(f"ADIOS2 could not open it: {message}")
        self._opened = True
        return True

    # -- one step --------------------------------------------------------------------------
    def _next_volume(self):
        if not self._opened and not self._open():
            return None
        bindings = self._adios2.bindings
        deadline = self._deadline()
        while True:
            with self._lock:  # close() from another thread waits for this poll or read
                if self._closed.is_set() or self._stream is None:
                    return None
                try:
                    status = self._stream.begin_step(timeout=0.0)
                except Exception as exc:  # noqa: BLE001
                    self._fail(f"ADIOS2 failed to begin a step: {adios_message(exc)}")
                if status == bindings.StepStatus.OK:
                    try:
                        return self._read_step()
                    finally:
                        try:
                            self._stream.end_step()
                        except Exception:  # noqa: BLE001 - the step is released either way
                            pass
            if status == bindings.StepStatus.EndOfStream:
                self.end_reason = "end of stream"
                return None
            if status == bindings.StepStatus.OtherError:
                self.end_reason = "writer gone"  # an SST writer that died or left
                return None
            if deadline is not None and time.monotonic() > deadline:
                self.end_reason = "timeout"
                return None
            if not self._wait(POLL):
                return None

    def _find(self):
        """The variable of this step: the exact name, else the one openPMD mesh record
        (…/meshes/NAME) of that name."""
        io = self._io
        var = io.inquire_variable(self.variable)
        if var is not None:
            return self.variable, var
        names = sorted(io.available_variables())
        suffix = "/meshes/" + self.variable.strip("/")
        matches = sorted((n for n in names if n.endswith(suffix)), key=_iteration)
        if matches:  # openPMD: the newest iteration of the step
            return matches[-1], io.inquire_variable(matches[-1])
        shown = ", ".join(names[:12]) + (", ..." if len(names) > 12 else "")
        step = self._stream.current_step()
        self._fail(
            f"no variable {self.variable!r} in step {step}"
            + (f"; it has {shown}" if names else "; it has no variables")
        )
        raise AssertionError  # not reached

    def _read_step(self):
        step = self._stream.current_step()
        name, var = self._find()
        shape = [int(n) for n in var.shape()]
        kind = var.type()
        if kind not in _TYPES:
            self._fail(f"{name!r} holds {kind} values; a volume needs real numbers")
        if len(shape) != 3:
            if shape:
                what = f"{len(shape)}D, shape {tuple(shape)}"
            else:
                what = "a single value" if var.single_value() else "a local array (no shape)"
            self._fail(f"{name!r} is {what}; a volume is a 3D array (nz, ny, nx)")
        if min(shape) < 2:
            self._fail(f"{name!r} has shape {tuple(shape)}; a volume needs 2 voxels per axis")
        dtype = np.dtype(_TYPES[kind])
        box = self.box(tuple(shape)) if callable(self.box) else self.box
        if box is not None:
            try:
                box = _check_box(box, shape)
            except ValueError as exc:
                self._fail(f"step {step} of {name!r}: {exc}")
            (x0, x1), (y0, y1), (z0, z1) = box
            start, count = [z0, y0, x0], [z1 - z0, y1 - y0, x1 - x0]
        else:
            start, count = [0, 0, 0], shape
        need = nbytes_of(count, dtype)
        free = _memory.available()
        if free is not None and need > free:
            self._fail(
                f"step {step} of {name!r} needs {need / 2**30:.3g} GiB; "
                f"{free / 2**30:.3g} GiB are available"
            )
        if self._index is not None:
            self._index.check_step(step, self._needs(name, dtype))
        data = np.empty(count, dtype)  # this step's own array: the stream uses it as is
        try:
            if box is None:
                self._stream.read_in_buffer(var, data)
            else:  # an ADIOS2 selection: only the box is read
                self._stream.read_in_buffer(var, data, start, count)
        except Exception as exc:  # noqa: BLE001
            self._fail(f"step {step} of {name!r} could not be read: {adios_message(exc)}")
        spacing, origin = self._geometry(name)
        spacing = np.asarray(spacing, np.float64)
        origin = np.asarray(origin, np.float64)
        self.grid = {"shape": tuple(shape), "spacing": spacing, "origin": origin}
        try:
            corner = origin + np.array(start[::-1], np.float64) * spacing
            volume = Volume(as_samples(data), spacing, corner)
        except (ValueError, TypeError) as exc:
            self._fail(f"step {step} of {name!r}: {exc}")
        return volume, self._time(name, step), int(step)

    def _needs(self, name: str, dtype) -> dict[int, int]:
        needs: dict[int, int] = {}
        try:
            blocks = self._stream.all_blocks_info(name)
        except Exception:  # noqa: BLE001 - no block list: only the index is checked
            return needs
        for block in blocks[0] if blocks else []:
            count = [int(c) for c in str(block.get("Count", "")).split(",") if c.strip()]
            rank = int(block.get("WriterID", 0))
            needs[rank] = needs.get(rank, 0) + nbytes_of(count, dtype)
        return needs

    # -- geometry and time -----------------------------------------------------------------
    def _attribute(self, name: str):
        attr = self._io.inquire_attribute(name)
        if attr is None:
            return None
        if attr.type() == "string":
            data = attr.data_string()
            return list(data) if isinstance(data, (list, tuple)) else [data]
        return np.asarray(attr.data())

    def _vector(self, name: str, value, what: str) -> np.ndarray:
        try:
            v = np.asarray(value, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            self._fail(f"attribute {name!r} ({what}) is not numbers: {value!r}")
        if v.size != 3:
            self._fail(f"attribute {name!r} ({what}) has {v.size} values, not 3")
        return v

    def _geometry(self, name: str):
        """(spacing, origin), both (x, y, z): the caller's, `<var>/spacing` and
        `<var>/origin` (x, y, z), or openPMD's mesh attributes (in the order of the
        array's axes when dataOrder is C, the default: reversed to x, y, z)."""
        spacing = origin = None
        for key, slot in (("spacing", 0), ("origin", 1)):
            value = self._attribute(f"{name}/{key}")
            if value is not None:
                v = self._vector(f"{name}/{key}", value, key + ", x y z")
                if slot == 0:
                    spacing = v
                else:
                    origin = v
        if spacing is None or origin is None:
            pmd = self._openpmd(name)
            spacing = pmd[0] if spacing is None else spacing
            origin = pmd[1] if origin is None else origin
        if self._spacing is not None:
            spacing = self._spacing
        if self._origin is not None:
            origin = self._origin
        return (
            (1.0, 1.0, 1.0) if spacing is None else spacing,
            (0.0, 0.0, 0.0) if origin is None else origin,
        )

    def _openpmd(self, name: str):
        """openPMD mesh geometry of `name` or of its record (a component's parent)."""
        parts = name.rstrip("/").split("/")
        for base in ("/".join(parts), "/".join(parts[:-1])):
            grid = self._attribute(f"{base}/gridSpacing")
            if grid is None:
                continue
            offset = self._attribute(f"{base}/gridGlobalOffset")
            unit = self._attribute(f"{base}/gridUnitSI")
            order = self._attribute(f"{base}/dataOrder")
            scale = 1.0 if unit is None else float(np.asarray(unit, np.float64).reshape(-1)[0])
            flip = order is None or str(order[0]).upper() != "F"
            spacing = self._vector(f"{base}/gridSpacing", grid, "openPMD") * scale
            origin = None
            if offset is not None:
                origin = self._vector(f"{base}/gridGlobalOffset", offset, "openPMD") * scale
            if flip:  # C order: slowest axis (z) first
                spacing = spacing[::-1]
                origin = None if origin is None else origin[::-1]
            return spacing, origin
        return None, None

    def _time(self, name: str, step: int) -> float:
        """A `time` variable or attribute (of the variable, or its openPMD iteration),
        else the step index."""
        io = self._io
        var = io.inquire_variable("time")
        if var is not None and var.type() in _TYPES and not var.shape():
            try:
                return float(np.asarray(self._stream.read(var)).reshape(-1)[0])
            except Exception:  # noqa: BLE001 - a time that cannot be read: the step
                pass
        candidates = [f"{name}/time", "time"]
        m = re.match(r"^(/?data/\d+)/", name)
        if m:
            candidates.insert(0, f"{m.group(1)}/time")
        for key in candidates:
            value = self._attribute(key)
            if value is None:
                continue
            try:
                t = float(np.asarray(value, np.float64).reshape(-1)[0])
            except (TypeError, ValueError, IndexError):
                continue
            unit = self._attribute(key + "UnitSI")
            if unit is not None:
                t *= float(np.asarray(unit, np.float64).reshape(-1)[0])
            return t
        return float(step)

    def _release(self):
        with self._lock:
            stream, self._stream = self._stream, None
            if stream is not None:
                try:
                    stream.close()
                except Exception:  # noqa: BLE001 - a writer that went away: nothing to free
                    pass
