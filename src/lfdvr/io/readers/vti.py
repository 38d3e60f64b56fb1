"""VTK XML image data (.vti): a small parser, no VTK needed.

Reads ``ImageData`` with ``WholeExtent``, ``Origin``, ``Spacing`` and ``Direction``
(nine numbers, row by row; its columns are the world directions of x, y, z; VTK has no
anatomical convention, so the world is taken as it is), one or more ``Piece``s, and a
scalar ``DataArray`` of ``PointData`` (or, when there is none, ``CellData``, placed at
the cell centres) in any of VTK's encodings: ``ascii``, inline ``binary`` (base64) and
``appended`` (``raw`` or ``base64``), with ``UInt32``/``UInt64`` headers, uncompressed
or ``vtkZLibDataCompressor``. Every data block must declare exactly the bytes that the
array's type and extent need; compressed blocks are inflated to their declared size and
no further.
"""

from __future__ import annotations

import base64
import binascii
import math
import os
import re
import xml.etree.ElementTree as ET

import numpy as np

from ._common import (
    ReadError,
    array_source,
    check_dims,
    inflate,
    nbytes_of,
    reserve,
    split_axes,
    wrap_errors,
)

WHAT = "VTI"

VTK_TYPES = {
    "Int8": "i1",
    "UInt8": "u1",
    "Int16": "i2",
    "UInt16": "u2",
    "Int32": "i4",
    "UInt32": "u4",
    "Int64": "i8",
    "UInt64": "u8",
    "Float32": "f4",
    "Float64": "f8",
    "Char": "i1",
    "UnsignedChar": "u1",
    "Short": "i2",
    "UnsignedShort": "u2",
    "Int": "i4",
    "UnsignedInt": "u4",
    "Float": "f4",
    "Double": "f8",
}


class _Ctx:
    def __init__(self, path, root, appended, app_encoding):
        self.path = path
        self.order = "<" if root.get("byte_order", "LittleEndian") == "LittleEndian" else ">"
        ht = root.get("header_type", "UInt32")
        if ht not in ("UInt32", "UInt64"):
            raise ReadError(path, WHAT, f"unsupported header_type {ht!r}")
        self.hdt = np.dtype(self.order + VTK_TYPES[ht])
        comp = root.get("compressor")
        if comp not in (None, "", "vtkZLibDataCompressor"):
            raise ReadError(path, WHAT, f"unsupported compressor {comp!r} (only zlib)")
        self.compressed = bool(comp)
        self.appended = appended
        self.app_encoding = app_encoding

    def fail(self, msg):
        raise ReadError(self.path, WHAT, msg)

    def _header(self, buf: bytes):
        """Decode a binary block's header: (header length in bytes, payload lengths)."""
        h = self.hdt.itemsize
        if not self.compressed:
            if len(buf) < h:
                self.fail("truncated data block header")
            return h, [int(np.frombuffer(buf[:h], self.hdt)[0])], None
        if len(buf) < 3 * h:
            self.fail("truncated compressed block header")
        nb, bs, last = (int(v) for v in np.frombuffer(buf[: 3 * h], self.hdt))
        hl = (3 + nb) * h
        if nb < 1 or len(buf) < hl:
            self.fail(f"truncated or corrupt compressed block header ({nb} blocks)")
        sizes = [bs] * nb
        if last:
            sizes[-1] = last
        return hl, sizes, [int(v) for v in np.frombuffer(buf[3 * h : hl], self.hdt)]

    def _payload(self, buf: bytes, hl, sizes, csizes, expected):
        """The uncompressed bytes of a block whose header is hl bytes long: exactly
        `expected` bytes (the array's type times its count), never decompressing more."""
        if sum(sizes) != expected:
            self.fail(
                f"a data block declares {sum(sizes)} bytes; the array's type and size need "
                f"{expected}"
            )
        body = buf[hl:]
        if csizes is None:
            if len(body) < sizes[0]:
                self.fail(f"data block truncated: {len(body)} of {sizes[0]} bytes")
            return body[: sizes[0]]
        out, p = [], 0
        for c, n in zip(csizes, sizes):
            if p + c > len(body):
                self.fail("compressed data truncated")
            out.append(inflate(self.path, WHAT, body[p : p + c], n))
            p += c
        return b"".join(out)

    def _b64(self, text: str) -> bytes:
        try:
            return base64.b64decode(text, validate=False)
        except (binascii.Error, ValueError) as e:
            self.fail(f"bad base64 data: {e}")

    def decode_base64(self, text: str, expected: int) -> bytes:
        text = "".join(text.split())
        h = self.hdt.itemsize
        if self.compressed:
            first = self._b64(text[: 4 * math.ceil(3 * h / 3)])  # enough for nblocks
            nb = int(np.frombuffer(first[:h], self.hdt)[0])
            hc = 4 * math.ceil((3 + nb) * h / 3)
            hdr = self._b64(text[:hc])
            hl, sizes, csizes = self._header(hdr)
            return self._payload(hdr[:hl] + self._b64(text[hc:]), hl, sizes, csizes, expected)
        hc = 4 * math.ceil(h / 3)
        if "=" in text[:hc]:  # header encoded on its own
            buf = self._b64(text[:hc])[:h] + self._b64(text[hc:])
        else:
            buf = self._b64(text)
        hl, sizes, csizes = self._header(buf)
        return self._payload(buf, hl, sizes, csizes, expected)

    def read_array(self, el, count, next_offset):
        name = el.get("Name", "?")
        tname = el.get("type")
        if tname not in VTK_TYPES:
            self.fail(f"DataArray {name!r} has unsupported type {tname!r}")
        dt = np.dtype(self.order + VTK_TYPES[tname])
        fmt = el.get("format", "ascii")
        if fmt == "ascii":
            reserve(self.path, WHAT, {"words": len(el.text or "") * 8 + count * 80})
            words = (el.text or "").split()
            if len(words) != count:
                self.fail(f"DataArray {name!r} holds {len(words)} values, the extent needs {count}")
            try:
                arr = np.array(words, dtype=np.float64).astype(dt.newbyteorder("="))
            except (ValueError, OverflowError) as e:
                self.fail(f"DataArray {name!r}: bad ascii data: {e}")
        elif fmt == "binary":
            arr = np.frombuffer(self.decode_base64(el.text or "", count * dt.itemsize), dtype=dt)
        elif fmt == "appended":
            if self.appended is None:
                self.fail(f"DataArray {name!r} is appended but there is no AppendedData")
            off = int(el.get("offset", "0"))
            block = self.appended[off:next_offset]
            if self.app_encoding == "base64":
                raw = self.decode_base64(block.decode("ascii", "replace"), count * dt.itemsize)
            else:
                hl, sizes, csizes = self._header(block)
                raw = self._payload(block, hl, sizes, csizes, count * dt.itemsize)
            arr = np.frombuffer(raw, dtype=dt)
        else:
            self.fail(f"DataArray {name!r} has unknown format {fmt!r}")
        if arr.size < count:
            self.fail(f"DataArray {name!r} is truncated: {arr.size} of {count} values")
        return arr[:count]


def _split_appended(raw: bytes, path):
    """(XML text without the appended payload, payload bytes or None, encoding)."""
    i = raw.find(b"<AppendedData")
    if i < 0:
        return raw, None, None
    j = raw.find(b">", i)
    tag = raw[i : j + 1].decode("latin-1")
    m = re.search(r'encoding\s*=\s*"(\w+)"', tag)
    enc = m.group(1) if m else "raw"
    k = raw.find(b"_", j)
    if j < 0 or k < 0:
        raise ReadError(path, WHAT, "AppendedData without its '_' marker (truncated?)")
    end = raw.rfind(b"</AppendedData>")
    payload = raw[k + 1 : end] if end > k else raw[k + 1 :]
    return raw[:i] + b"</VTKFile>", payload, enc


def _floats(s, n, what, path):
    try:
        v = [float(x) for x in s.split()]
    except (AttributeError, ValueError):
        raise ReadError(path, WHAT, f"bad {what} {s!r}") from None
    if len(v) != n:
        raise ReadError(path, WHAT, f"{what} needs {n} numbers, got {s!r}")
    return v


def _ints(s, n, what, path):
    try:
        v = [int(x) for x in s.split()]
    except (AttributeError, ValueError):
        raise ReadError(path, WHAT, f"bad {what} {s!r}") from None
    if len(v) != n:
        raise ReadError(path, WHAT, f"{what} needs {n} numbers, got {s!r}")
    return v


def open_vti(path, dataset=None, **_):
    path = os.fspath(path)
    with wrap_errors(path, WHAT):
        return _open_vti(path, dataset)


def _open_vti(path, dataset):
    with open(path, "rb") as f:
        raw = f.read()
    xml, appended, enc = _split_appended(raw, path)
    root = ET.fromstring(xml)
    if root.tag != "VTKFile" or root.get("type") != "ImageData":
        raise ReadError(path, WHAT, f"not VTK XML ImageData (VTKFile type={root.get('type')!r})")
    ctx = _Ctx(path, root, appended, enc)
    img = root.find("ImageData")
    if img is None:
        ctx.fail("no ImageData element")
    we = _ints(img.get("WholeExtent"), 6, "WholeExtent", path)
    spacing = _floats(img.get("Spacing") or "1 1 1", 3, "Spacing", path)
    origin = _floats(img.get("Origin") or "0 0 0", 3, "Origin", path)
    direction = None
    if img.get("Direction") is not None:
        m = np.asarray(_floats(img.get("Direction"), 9, "Direction", path)).reshape(3, 3)
        direction = split_axes(path, WHAT, m)[1]
    pieces = img.findall("Piece")
    if not pieces:
        ctx.fail("no Piece element")
    offsets = sorted(
        {
            int(e.get("offset"))
            for e in root.iter("DataArray")
            if e.get("format") == "appended" and e.get("offset") is not None
        }
    )

    # choose the array: point data first, then cell data
    def pick(section):
        sec = pieces[0].find(section)
        if sec is None:
            return None
        arrays = [a for a in sec.findall("DataArray") if int(a.get("NumberOfComponents", "1")) == 1]
        names = [a.get("Name") for a in arrays]
        if dataset is not None:
            return dataset if dataset in names else None
        if sec.get("Scalars") in names:
            return sec.get("Scalars")
        if len(names) == 1:
            return names[0]
        if names:
            ctx.fail(f"{section} holds several arrays {names}; pass dataset= one of them")
        return None

    section, name = "PointData", pick("PointData")
    if name is None:
        section, name = "CellData", pick("CellData")
    if name is None:
        what = f"no scalar array {dataset!r}" if dataset else "no scalar point or cell data"
        ctx.fail(what)
    cell = section == "CellData"
    dims = [we[1] - we[0] + 1, we[3] - we[2] + 1, we[5] - we[4] + 1]
    check_dims(path, WHAT, dims)
    if cell:
        dims = [max(d - 1, 1) for d in dims]
        origin = [o + 0.5 * s for o, s in zip(origin, spacing)]
    start = np.asarray([e * s for e, s in zip(we[0::2], spacing)])
    origin = np.asarray(origin) + (start if direction is None else direction @ start)
    out = None
    for piece in pieces:
        ext = _ints(piece.get("Extent"), 6, "Piece Extent", path)
        pd = [ext[1] - ext[0] + 1, ext[3] - ext[2] + 1, ext[5] - ext[4] + 1]
        check_dims(path, WHAT, pd)
        if any(a < b or c > d for a, b, c, d in zip(ext[0::2], we[0::2], ext[1::2], we[1::2])):
            ctx.fail(f"Piece Extent {ext} lies outside WholeExtent {we}")
        if cell:
            pd = [max(d - 1, 1) for d in pd]
        sec = piece.find(section)
        el = (
            None
            if sec is None
            else next((a for a in sec.findall("DataArray") if a.get("Name") == name), None)
        )
        if el is None:
            ctx.fail(f"a Piece lacks the array {name!r}")
        nxt = None
        if el.get("format") == "appended":
            off = int(el.get("offset", "0"))
            nxt = next((o for o in offsets if o > off), None)
        vals = ctx.read_array(el, int(np.prod(pd)), nxt).reshape(pd[2], pd[1], pd[0])
        if len(pieces) == 1:
            out = vals
            break
        if out is None:
            reserve(path, WHAT, {"volume": nbytes_of(dims, vals.dtype)}, f"WholeExtent {we}")
            out = np.zeros(dims[::-1], dtype=vals.dtype)
        i0, j0, k0 = ext[0] - we[0], ext[2] - we[2], ext[4] - we[4]
        out[k0 : k0 + pd[2], j0 : j0 + pd[1], i0 : i0 + pd[0]] = vals
    if out.shape != tuple(dims[::-1]):
        ctx.fail(f"piece extent {out.shape[::-1]} does not match WholeExtent {dims}")
    return array_source(path, WHAT, out, spacing=spacing, origin=tuple(origin), direction=direction)
