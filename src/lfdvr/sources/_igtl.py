"""Volumes from OpenIGTLink IMAGE messages (a scanner, PLUS, 3D Slicer's OpenIGTLink IF).

lfdvr is the client: it connects to the sender's server socket, reads messages (pyigtl
decodes them) and keeps the IMAGE messages of one device. A sender that stops is waited
for and reconnected to; a message that is not an image of that device is skipped. An
image's body is checked against the header's CRC-64 (pyigtl does not check it): a
mismatch means the sender and lfdvr no longer agree on the bytes, and is an error rather
than a picture of the wrong voxels. A CRC of 0 is a sender that computes none.
"""

from __future__ import annotations

import socket
import struct
import time

import numpy as np

from .. import _memory
from .._volume import Volume
from ..io.readers._common import ReadError, split_axes
from ._common import SourceError, StreamSource, as_samples, check_timeout, require

FORMAT = "OpenIGTLink stream"
DEFAULT_PORT = 18944
HEADER_SIZE = 58
#: Seconds between connection attempts while the sender is away.
RECONNECT = 0.2
#: Seconds a message may stall half-way before the sender counts as gone.
STALL = 10.0
#: OpenIGTLink's LPS world to lfdvr's RAS.
LPS_TO_RAS = np.diag([-1.0, -1.0, 1.0, 1.0])


class _Gone(Exception):
    """The sender closed the connection or stopped sending mid-message."""


class IGTLSource(StreamSource):
    """Volumes of the IMAGE messages of one device; see lfdvr.sources.igtl."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        *,
        device: str | None = None,
        timeout: float | None = None,
        mode: str = "latest",
    ):
        super().__init__(mode)
        self._pyigtl = require("pyigtl", "receiving OpenIGTLink images")
        if not isinstance(port, int) or not 0 < port < 65536:
            raise ValueError(f"port must be an integer in 1..65535, got {port!r}")
        self.host, self.port = str(host), port
        self.device = device
        self.timeout = check_timeout(timeout)
        self.path = f"igtl://{self.host}:{self.port}"
        self.connections = 0  # connections made (a sender's restart adds one)
        self.skipped = 0  # messages that were not images of the device
        self.received = 0  # images of the device
        self._sock: socket.socket | None = None

    def _fail(self, problem: str):
        raise SourceError(self.path, FORMAT, problem)

    # -- the connection --------------------------------------------------------------------
    def _connect(self) -> bool:
        try:
            sock = socket.create_connection((self.host, self.port), timeout=1.0)
        except OSError:
            return False
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.settimeout(0.1)
        self._sock = sock
        self.connections += 1
        return True

    def _drop(self):
        sock, self._sock = self._sock, None
        if sock is not None:
            try:
                sock.close()
            except OSError:
                pass

    def _recv_into(self, view: memoryview, started: bool) -> bool:
        """Fills `view`; False when nothing at all came in one poll (only when not
        `started`); _Gone when the sender closed or stalled mid-message."""
        assert self._sock is not None
        got, last = 0, time.monotonic()
        while got < len(view):
            if self._closed.is_set():
                raise _Gone
            try:
                n = self._sock.recv_into(view[got:])
            except TimeoutError:
                if not started and got == 0:
                    return False
                if time.monotonic() - last > STALL:
                    raise _Gone from None
                continue
            except OSError:
                raise _Gone from None
            if n == 0:
                raise _Gone
            got += n
            last = time.monotonic()
        return True

    def _message(self):
        """(header fields, body) of the next message, None when none came in one poll."""
        header = bytearray(HEADER_SIZE)
        if not self._recv_into(memoryview(header), started=False):
            return None
        fields = self._pyigtl.MessageBase.parse_header(bytes(header))
        fields["crc"] = struct.unpack_from(">Q", header, HEADER_SIZE - 8)[0]
        if fields["header_version"] not in (1, 2):
            self._fail(
                f"the sender speaks no OpenIGTLink (header version {fields['header_version']})"
            )
        size = int(fields["body_size"])
        free = _memory.available()
        if free is not None and size > free:
            self._fail(
                f"a {fields['message_type']} message of {size / 2**30:.3g} GiB; "
                f"{free / 2**30:.3g} GiB are available"
            )
        body = bytearray(size)  # this message's own buffer: the voxels stay in it
        self._recv_into(memoryview(body), started=True)
        return fields, body

    # -- one step --------------------------------------------------------------------------
    def _next_volume(self):
        deadline = None if self.timeout is None else time.monotonic() + self.timeout
        while not self._closed.is_set():
            if deadline is not None and time.monotonic() > deadline:
                self.end_reason = "timeout"
                return None
            if self._sock is None and not self._connect():
                self._wait(RECONNECT)
                continue
            try:
                item = self._message()
            except _Gone:
                self._drop()  # the sender stopped: wait for it to come back
                continue
            if item is None:
                continue
            fields, body = item
            name = fields["device_name"]
            if fields["message_type"] != "IMAGE" or self.device not in (None, name):
                self.skipped += 1
                continue
            if self.device is None:
                self.device = name  # the first image's device, from now on
            self._check_crc(fields, body)
            volume = self._volume(fields, body)
            self.received += 1
            return volume, float(fields["timestamp"]), self.received - 1
        return None

    def _check_crc(self, fields, body):
        if fields["crc"] == 0:
            return
        from pyigtl.messages import CRC64

        computed = CRC64(body)
        if computed != fields["crc"]:
            self._fail(
                f"an IMAGE message of {fields['device_name']!r} fails its CRC-64 check (sent "
                f"{fields['crc']:#018x}, its {len(body)} bytes give {computed:#018x}): the "
                "stream is corrupt or out of step"
            )

    def _volume(self, fields, body) -> Volume:
        name = fields["device_name"]
        msg = self._pyigtl.ImageMessage()
        try:
            try:
                msg.unpack(fields, memoryview(body))
            except AttributeError:  # metadata text: pyigtl decodes bytes
                msg.unpack(fields, bytes(body))
        except Exception as exc:  # noqa: BLE001 - struct, reshape, unknown scalar type...
            self._fail(f"an IMAGE message of {name!r} cannot be decoded: {exc}")
        image = np.asarray(msg.image)
        if image.ndim == 4:
            self._fail(
                f"the IMAGE of {name!r} has {image.shape[3]} components per voxel; "
                "a volume has one (send a scalar image)"
            )
        if image.ndim != 3 or min(image.shape) < 2:
            nk, nj, ni = (list(image.shape) + [1, 1, 1])[:3]
            self._fail(
                f"the IMAGE of {name!r} is {ni}x{nj}x{nk} voxels; a volume needs 2 per axis "
                "(a 2D image or a single slice cannot be rendered as one)"
            )
        m = np.asarray(msg.ijk_to_world_matrix, dtype=np.float64)
        if msg.world_coordinate_system == "lps":
            m = LPS_TO_RAS @ m
        try:
            spacing, direction = split_axes(self.path, FORMAT, m[:3, :3])
            return Volume(as_samples(image), spacing, m[:3, 3], direction, oriented=True)
        except ReadError as exc:
            self._fail(f"the IMAGE of {name!r}: {exc.problem}")
        except (ValueError, TypeError) as exc:
            self._fail(f"the IMAGE of {name!r}: {exc}")
        raise AssertionError  # not reached

    def _release(self):
        self._drop()
