"""The volume wire format of the viewer's client-render mode: one step's voxels, sent once.

A volume message is a binary WebSocket message:

    b"LFVV"  uint32 little-endian header length  JSON header (UTF-8)  payload

The header describes the step (``volume``: its id, acknowledged like a frame id;
``step``, ``steps``, ``first``, ``time``, ``stamp``, ``done``) and its voxels
(``shape`` as [nz, ny, nx], ``dtype`` a numpy name, ``spacing``, ``origin``,
``direction`` as three rows, ``bytes`` the raw size, ``codec`` "deflate" or "raw",
``shuffle`` 1 when the bytes are split into planes). The payload is the voxels in C
order (x fastest), little-endian; with ``shuffle`` the k-th byte of every voxel comes
first for k = 0, then k = 1, ... (the planes of a smooth float field compress 13-17 %
better, and faster); compressed with zlib's deflate (RFC 1950: what the browser's
``DecompressionStream('deflate')`` reads) unless the codec is "raw". docs/viewer.md
has the whole format.
"""

from __future__ import annotations

import json
import struct
import zlib

import numpy as np

from .._volume import Volume

MAGIC = b"LFVV"
#: The voxel types a page renders (the WGSL kernels' VOXEL_KIND; numpy names).
DTYPES = ("float32", "uint8", "uint16", "int8", "int16", "float16")
#: zlib level: 1 packs a 96^3 float32 step (3.4 MiB) in about 70 ms here; 6 saves under
#: 1 % more.
LEVEL = 1


def voxel_bytes(volume: Volume) -> bytes:
    """The voxels as the wire carries them: C order, little-endian."""
    data = np.ascontiguousarray(volume.data)
    if data.dtype.name not in DTYPES:
        raise ValueError(f"volume dtype must be one of {DTYPES}, got {data.dtype.name}")
    return data.astype(data.dtype.newbyteorder("<"), copy=False).tobytes()


def volume_header(volume: Volume, /, **fields) -> dict:
    nz, ny, nx = volume.data.shape
    return {
        **fields,
        "shape": [int(nz), int(ny), int(nx)],
        "dtype": volume.data.dtype.name,
        "spacing": [float(v) for v in volume.spacing],
        "origin": [float(v) for v in volume.origin],
        "direction": np.asarray(volume.direction, np.float64).tolist(),
    }


def shuffled(raw: bytes, itemsize: int) -> bytes:
    """The bytes of `itemsize`-byte voxels as planes: byte 0 of each voxel, then byte 1..."""
    if itemsize == 1:
        return raw
    return np.frombuffer(raw, np.uint8).reshape(-1, itemsize).T.tobytes()


def unshuffled(planes: bytes, itemsize: int) -> bytes:
    if itemsize == 1:
        return planes
    return np.frombuffer(planes, np.uint8).reshape(itemsize, -1).T.tobytes()


def pack_volume(volume: Volume, /, level: int = LEVEL, shuffle: bool = True, **fields) -> bytes:
    """One volume message: `fields` (the step's id, index, time...) join the header."""
    raw = voxel_bytes(volume)
    itemsize = volume.data.dtype.itemsize
    shuffle = bool(shuffle) and itemsize > 1
    body = shuffled(raw, itemsize) if shuffle else raw
    payload = zlib.compress(body, level) if level > 0 else body
    header = volume_header(volume, **fields)
    header.update(bytes=len(raw), codec="deflate" if level > 0 else "raw", shuffle=int(shuffle))
    head = json.dumps(header, separators=(",", ":")).encode()
    return MAGIC + struct.pack("<I", len(head)) + head + payload


def unpack_volume(data: bytes) -> tuple[dict, Volume]:
    """The inverse of pack_volume (for tests and Python clients)."""
    if data[:4] != MAGIC:
        raise ValueError("not a volume message (bad magic)")
    (n,) = struct.unpack_from("<I", data, 4)
    header = json.loads(data[8 : 8 + n])
    payload = data[8 + n :]
    raw = zlib.decompress(payload) if header["codec"] == "deflate" else payload
    dtype = np.dtype(header["dtype"]).newbyteorder("<")
    if header.get("shuffle"):
        raw = unshuffled(raw, dtype.itemsize)
    if len(raw) != header["bytes"]:
        raise ValueError(f"volume payload of {len(raw)} bytes, header says {header['bytes']}")
    data3 = np.frombuffer(raw, dtype).reshape(header["shape"]).astype(dtype.newbyteorder("="))
    volume = Volume(data3, header["spacing"], header["origin"], direction=header["direction"])
    return header, volume
