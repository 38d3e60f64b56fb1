"""Light field -> one JPEG atlas of its views (the payload of a frame)."""

from __future__ import annotations

import io

import numpy as np

from ..io.quilts import tile_origin


def layout(views, quilt: tuple[int, int] | None) -> dict:
    """Where each view sits in the atlas.

    "grid": view (i, j) at column i, row j from the top (docs/conventions.md's order);
    "quilt": a horizontal rig as a Looking Glass quilt, tile 0 bottom-left.
    """
    nu, nv = views
    if quilt is not None:
        return {"order": "quilt", "cols": quilt[0], "rows": quilt[1]}
    return {"order": "grid", "cols": nu, "rows": nv}


def quality_for(pixels: int, full: bool) -> int:
    """JPEG quality: high for small atlases, lower for large ones and while dragging."""
    if not full:
        return 70
    if pixels <= 1 << 20:
        return 90
    if pixels <= 4 << 20:
        return 85
    return 80


def atlas(images: np.ndarray, lay: dict) -> np.ndarray:
    """uint8 RGB atlas (rows*H, cols*W, 3) of premultiplied float views (nv, nu, H, W, 4),
    composited over black (premultiplied colour over black is the colour itself)."""
    nv, nu, H, W, _ = images.shape
    rgb = np.empty((nv, nu, H, W, 3), np.float32)
    np.clip(images[..., :3], 0.0, 1.0, out=rgb)
    rgb *= 255.0
    rgb += 0.5
    views = rgb.astype(np.uint8)
    if lay["order"] == "grid":
        return np.ascontiguousarray(views.transpose(0, 2, 1, 3, 4).reshape(nv * H, nu * W, 3))
    cols, rows = lay["cols"], lay["rows"]
    out = np.zeros((rows * H, cols * W, 3), np.uint8)
    for k in range(nu):
        top, left = tile_origin(k, cols, rows, W, H)
        out[top : top + H, left : left + W] = views[0, k]
    return out


def encode_jpeg(rgb: np.ndarray, quality: int) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(rgb, "RGB").save(
        buf, format="JPEG", quality=quality, subsampling=0 if quality >= 90 else 2
    )
    return buf.getvalue()


def histogram(data: np.ndarray, bins: int = 64) -> tuple[list[int], tuple[float, float]]:
    """Counts of the finite values of one step over its own range (for the TF editor)."""
    flat = np.asarray(data).ravel()
    if flat.size > 1 << 21:  # a strided sample is enough for a display histogram
        flat = flat[:: flat.size >> 20]
    if flat.dtype.kind == "f":
        flat = flat[np.isfinite(flat)]
    if flat.size == 0:
        return [0] * bins, (0.0, 1.0)
    lo, hi = float(flat.min()), float(flat.max())
    if hi <= lo:
        hi = lo + 1.0
    counts, _ = np.histogram(flat, bins=bins, range=(lo, hi))
    return counts.tolist(), (lo, hi)
