"""Multi-page TIFF stacks (.tif, .tiff) through tifffile: ImageJ hyperstacks, OME-TIFF.

Pages are z slices; an ImageJ ``TZYX`` hyperstack is a time series. Spacing: from
OME-XML ``PhysicalSizeX/Y/Z`` for OME-TIFF (in the file's units, µm by default);
otherwise x and y from the XResolution/YResolution tags (pixels per unit) and z from the
ImageJ ``spacing`` metadata (1 where absent). Every page's strips or tiles must lie
inside the file (an offset of 0 would read the header as pixels).
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import numpy as np

from ._common import ReadError, array_source, geometry_vector, require, reserve, wrap_errors

WHAT = "TIFF"


def _res(p, page, tag):
    t = page.tags.get(tag)
    if t is None:
        return 1.0
    v = t.value
    num, den = v if isinstance(v, tuple) else (v, 1)
    if not num or not den:
        raise ReadError(p, WHAT, f"{tag} = {v} (a zero resolution)")
    return float(den) / float(num)


def _ome_spacing(p, xml):
    """(sx, sy, sz) from OME-XML Pixels, None where a size is absent."""
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as e:
        raise ReadError(p, WHAT, f"bad OME-XML: {e}") from None
    px = next((el for el in root.iter() if el.tag.endswith("}Pixels") or el.tag == "Pixels"), None)
    if px is None:
        return None, None, None
    out = []
    for a in ("PhysicalSizeX", "PhysicalSizeY", "PhysicalSizeZ"):
        v = px.get(a)
        out.append(None if v is None else geometry_vector(p, WHAT, a, [v], n=1, positive=True)[0])
    return tuple(out)


def _check_pages(p, tif):
    size = os.path.getsize(p)
    for i, page in enumerate(tif.pages):
        offsets = getattr(page, "dataoffsets", ()) or ()
        counts = getattr(page, "databytecounts", ()) or ()
        for off, n in zip(offsets, counts):
            if n and (off < 8 or off + n > size):
                raise ReadError(
                    p,
                    WHAT,
                    f"page {i}: strip/tile at byte {off} ({n} bytes) lies outside the "
                    f"{size}-byte file's data (StripOffsets/TileOffsets corrupt)",
                )


#: More pages than any volume stack holds: a chain this long is corrupt.
MAX_PAGES = 1 << 20


def _check_page_chain(p, tif):
    """Walks the pages once, refusing a chain of IFDs that loops back on itself (found by
    fuzzing: tifffile follows such a chain for ever) or that no volume would have."""
    seen = set()
    for i, page in enumerate(tif.pages):
        if page.offset in seen:
            raise ReadError(
                p,
                WHAT,
                f"page {i} repeats the page at byte {page.offset}: the chain "
                "of image file directories loops (corrupt file)",
            )
        seen.add(page.offset)
        if i >= MAX_PAGES:
            raise ReadError(p, WHAT, f"more than {MAX_PAGES} pages (corrupt file)")


#: No codec a TIFF may use expands its data more than this (deflate's limit is ~1032:1).
MAX_EXPANSION = 4096


def _check_declared_size(p, series):
    """The pixels the series declares against the bytes its pages store: uncompressed pages
    must hold them all; compressed ones cannot expand beyond any codec's ratio (found by
    fuzzing: a 307-byte file declaring 852 million rows was allocated, and killed)."""
    need = int(np.prod(series.shape, dtype=np.int64)) * np.dtype(series.dtype).itemsize
    stored = compressed = 0
    for page in series.pages:
        if page is None:
            continue
        n = int(sum(getattr(page, "databytecounts", ()) or ()))
        stored += n
        compressed += n if getattr(page, "compression", 1) != 1 else 0
    if compressed == 0 and stored < need:
        raise ReadError(
            p,
            WHAT,
            f"the pages declare {need} bytes of pixels {tuple(series.shape)} "
            f"but store {stored} (truncated or corrupt)",
        )
    if need > MAX_EXPANSION * max(stored, 1) + (1 << 20):
        raise ReadError(
            p,
            WHAT,
            f"the pages declare {need} bytes of pixels {tuple(series.shape)} "
            f"from {stored} stored bytes: no codec expands that much (corrupt file)",
        )


def open_tiff(path, dataset=None, **_):
    tifffile = require("tifffile", "TIFF")
    p = os.fspath(path)
    with wrap_errors(p, WHAT), tifffile.TiffFile(p) as tif:
        _check_page_chain(p, tif)
        if not tif.series:
            raise ReadError(p, WHAT, "no image series in the file")
        series = tif.series[0]
        axes = series.axes.upper()
        _check_pages(p, tif)
        _check_declared_size(p, series)
        need = int(np.prod(series.shape, dtype=object)) * np.dtype(series.dtype).itemsize
        reserve(p, WHAT, {"pixels": need}, f"the pages declare {tuple(series.shape)} pixels")
        data = series.asarray()
        page = tif.pages[0]
        sx, sy = _res(p, page, "XResolution"), _res(p, page, "YResolution")
        ij = tif.imagej_metadata or {}
        sz = ij.get("spacing", 1.0)
        sz = geometry_vector(p, WHAT, "ImageJ spacing", [sz], n=1, positive=True)[0]
        if tif.is_ome and tif.ome_metadata:
            ox, oy, oz = _ome_spacing(p, tif.ome_metadata)
            sx, sy, sz = ox or sx, oy or sy, oz or sz
    if data.dtype.kind not in "uifb":
        raise ReadError(p, WHAT, f"pixels of type {data.dtype} are not scalar numbers")
    # drop singleton axes other than the spatial ones
    for ax in [a for a in axes if a not in "ZYX" and data.shape[axes.index(a)] == 1]:
        i = axes.index(ax)
        data = data.take(0, axis=i)
        axes = axes[:i] + axes[i + 1 :]
    if len(axes) == 3 and axes[1:] == "YX" and axes[0] != "Z":
        axes = "Z" + axes[1:]  # pages of an unnamed stack (I, Q) are slices
    if len(axes) == 4 and axes[2:] == "YX" and "Z" not in axes[:2]:
        raise ReadError(p, WHAT, f"cannot tell z from the other axis in {axes!r}")
    if "C" in axes or "S" in axes:
        raise ReadError(
            p, WHAT, f"multi-channel stacks ({axes}) are not supported; save one channel per file"
        )
    if axes not in ("ZYX", "TZYX", "ZTYX"):
        raise ReadError(
            p,
            WHAT,
            f"expected a z stack (ZYX) or a TZYX hyperstack, got axes {axes!r} shape {data.shape}",
        )
    if axes == "ZTYX":
        data = np.moveaxis(data, 1, 0)
    return array_source(p, WHAT, data, time_axis=0, spacing=(sx, sy, sz))
