"""Writers for rendered light fields: per-view PNGs, grid images, Looking Glass quilts
(PNG with metadata, MP4 video), float EXR and ``.npy``.

Input images are what ``lfdvr.render`` returns: float32 *premultiplied* RGBA with
shape ``(nv, nu, H, W, 4)`` (rows x columns of views), values 0..1. Anything with an
``.images`` attribute (a rendered light field) is accepted too; a 4D ``(n, H, W, 4)``
stack is read as one row of ``n`` views and a 3D ``(H, W, 4)`` image as one view.

8-bit conversion. With ``background=None`` (the default of every PNG writer) the
PNG keeps its alpha: colours are converted to *straight* (un-premultiplied) alpha, as
PNG requires. With ``background=(r, g, b)`` (0..1) the image is composited over that
colour (``rgb + (1 - a) * bg``) and written opaque RGB. Video cannot carry alpha: it
composites over black unless told otherwise. Values are clipped to [0, 1] and rounded.
EXR and ``.npy`` keep the float premultiplied data unchanged (EXR's own convention).
"""

from __future__ import annotations

import json
import os

import numpy as np

__all__ = [
    "grid",
    "quilt",
    "quilt_filename",
    "quilt_layout",
    "QuiltVideoWriter",
    "parse_color",
    "read_quilt_metadata",
    "to_uint8",
    "write_exr",
    "write_grid",
    "write_npy",
    "write_quilt",
    "write_quilt_video",
    "write_views",
]

# Looking Glass devices: views -> (columns, rows)
KNOWN_QUILTS = {45: (5, 9), 48: (8, 6), 49: (7, 7), 66: (11, 6), 72: (8, 9), 40: (8, 5)}

EXIF_IFD = 0x8769
USER_COMMENT = 0x9286


def _as_grid(images) -> np.ndarray:
    """(nv, nu, H, W, C) float32 from a light field, a stack of views or one image."""
    images = getattr(images, "images", images)
    a = np.asarray(images, dtype=np.float32)
    if a.ndim == 3:
        a = a[None, None]
    elif a.ndim == 4:
        a = a[None]
    if a.ndim != 5 or a.shape[-1] not in (3, 4):
        raise ValueError(f"images must be (nv, nu, H, W, 4) RGBA, got shape {np.shape(images)}")
    return a


def to_uint8(rgba, background=None) -> np.ndarray:
    """8-bit image(s) from premultiplied float RGBA (..., 4).

    ``background=None``: straight-alpha RGBA (..., 4); otherwise composited over the
    RGB colour ``background`` (0..1) into opaque RGB (..., 3).
    """
    a = np.asarray(rgba, dtype=np.float32)
    if a.shape[-1] == 3:
        a = np.concatenate([a, np.ones(a.shape[:-1] + (1,), np.float32)], axis=-1)
    rgb, alpha = a[..., :3], np.clip(a[..., 3:4], 0.0, 1.0)
    if background is None:
        with np.errstate(divide="ignore", invalid="ignore"):
            straight = np.where(alpha > 0, rgb / np.maximum(alpha, 1e-12), 0.0)
        out = np.concatenate([straight, alpha], axis=-1)
    else:
        bg = np.asarray(background, dtype=np.float32).reshape(-1)[:3]
        if bg.size == 1:
            bg = np.repeat(bg, 3)
        out = rgb + (1.0 - alpha) * bg
    return np.rint(np.clip(out, 0.0, 1.0) * 255.0).astype(np.uint8)


def grid(images) -> np.ndarray:
    """The light field as one image (nv*H, nu*W, C): view (j, i) at row j (j = 0 on top),
    column i (i = 0 on the left)."""
    a = _as_grid(images)
    nv, nu, H, W, C = a.shape
    return a.transpose(0, 2, 1, 3, 4).reshape(nv * H, nu * W, C)


def _save_png(arr8, path, pnginfo=None, exif=None):
    from PIL import Image

    img = Image.fromarray(np.ascontiguousarray(arr8))  # RGBA or RGB from the shape
    kw = {}
    if pnginfo is not None:
        kw["pnginfo"] = pnginfo
    if exif is not None:
        kw["exif"] = exif
    img.save(path, format="PNG", **kw)


def _mkdir_for(path):
    d = os.path.dirname(os.fspath(path))
    if d:
        os.makedirs(d, exist_ok=True)


def write_views(images, folder, prefix="view", *, background=None) -> list[str]:
    """One PNG per view, ``{folder}/{prefix}_{j}_{i}.png`` (row j, column i, zero-padded).
    Returns the paths in row-major order."""
    a = _as_grid(images)
    nv, nu = a.shape[:2]
    os.makedirs(folder, exist_ok=True)
    dj, di = len(str(nv - 1)), len(str(nu - 1))
    paths = []
    for j in range(nv):
        for i in range(nu):
            p = os.path.join(os.fspath(folder), f"{prefix}_{j:0{dj}d}_{i:0{di}d}.png")
            _save_png(to_uint8(a[j, i], background), p)
            paths.append(p)
    return paths


def write_grid(images, path, *, background=None) -> str:
    """The light field as one PNG grid: rows are camera rows (j = 0 on top)."""
    _mkdir_for(path)
    _save_png(to_uint8(grid(images), background), os.fspath(path))
    return os.fspath(path)


def quilt_layout(nviews, columns=None, rows=None, aspect=None) -> tuple[int, int]:
    """(columns, rows) of a quilt for ``nviews`` views.

    Explicit values win (one may be derived from the other). Otherwise the Looking
    Glass grids (48 -> 8x6, 66 -> 11x6, 45 -> 5x9, 49 -> 7x7, 72 -> 8x9, 40 -> 8x5), else
    the exact factorisation whose quilt is closest to square for view aspect
    ``aspect`` (W/H, default 1).
    """
    n = int(nviews)
    if n < 1:
        raise ValueError("a quilt needs at least one view")
    if columns is not None or rows is not None:
        if columns is None:
            columns = -(-n // int(rows))
        if rows is None:
            rows = -(-n // int(columns))
        columns, rows = int(columns), int(rows)
        if columns < 1 or rows < 1 or columns * rows < n:
            raise ValueError(f"a {columns}x{rows} quilt cannot hold {n} views")
        return columns, rows
    if n in KNOWN_QUILTS:
        return KNOWN_QUILTS[n]
    asp = 1.0 if aspect is None else float(aspect)
    best = None
    for c in range(1, n + 1):
        if n % c:
            continue
        r = n // c
        score = abs(np.log(c * asp / r))
        if best is None or score < best[0] - 1e-12:
            best = (score, c, r)
    return best[1], best[2]


def quilt(images, columns=None, rows=None) -> np.ndarray:
    """A Looking Glass quilt (rows*H, columns*W, 4) from a horizontal-only rig.

    ``images`` is (1, nu, H, W, 4) (or a stack (nu, H, W, 4)). Tile 0 is the
    bottom-left tile and holds the leftmost view (i = 0); tiles fill left to right,
    then upward. Tiles beyond the view count stay transparent. The data stay
    premultiplied float.
    """
    a = _as_grid(images)
    nv, nu, H, W, C = a.shape
    if nv != 1:
        raise ValueError(
            f"a quilt needs a horizontal-only rig (views = (nu, 1)); got {nu}x{nv} views. "
            "Use write_grid for 2D light fields."
        )
    cols, rws = quilt_layout(nu, columns, rows, aspect=W / H)
    out = np.zeros((rws * H, cols * W, C), dtype=np.float32)
    for k in range(nu):
        c, r_up = k % cols, k // cols
        top = (rws - 1 - r_up) * H
        out[top : top + H, c * W : (c + 1) * W] = a[0, k]
    return out


def _fmt_aspect(aspect) -> str:
    s = f"{float(aspect):.4f}".rstrip("0").rstrip(".")
    return s or "0"


def quilt_filename(stem, columns, rows, aspect, ext=".png") -> str:
    """``{stem}_qs{columns}x{rows}a{aspect}{ext}``, aspect compact (0.75, 1, 1.7778)."""
    return f"{os.fspath(stem)}_qs{int(columns)}x{int(rows)}a{_fmt_aspect(aspect)}{ext}"


def _lkg_metadata(nviews, columns, rows, aspect) -> dict:
    return {
        "LKGNumViews": int(nviews),
        "LKGRows": int(rows),
        "LKGColumns": int(columns),
        "LKGAspect": float(aspect),
        "LKGType": "quilt",
    }


def write_quilt(images, path_stem, aspect=None, *, columns=None, rows=None, background=None) -> str:
    """Write a quilt PNG named by the Looking Glass convention; returns its path.

    The file is ``{path_stem}_qs{cols}x{rows}a{aspect}.png`` (aspect = view W/H by
    default). LKG metadata (LKGNumViews, LKGRows, LKGColumns, LKGAspect, LKGType) go as
    JSON into the EXIF UserComment (and into a PNG text chunk ``LKGMetadata``).
    """
    from PIL import Image, PngImagePlugin

    a = _as_grid(images)
    nu, H, W = a.shape[1], a.shape[2], a.shape[3]
    q = quilt(a, columns, rows)
    cols, rws = quilt_layout(nu, columns, rows, aspect=W / H)
    aspect = W / H if aspect is None else float(aspect)
    stem = os.fspath(path_stem)
    if stem.lower().endswith(".png"):
        stem = stem[:-4]
    path = quilt_filename(stem, cols, rws, aspect)
    meta = json.dumps(_lkg_metadata(nu, cols, rws, aspect))
    exif = Image.Exif()
    exif.get_ifd(EXIF_IFD)[USER_COMMENT] = b"ASCII\x00\x00\x00" + meta.encode("ascii")
    info = PngImagePlugin.PngInfo()
    info.add_text("LKGMetadata", meta)
    _mkdir_for(path)
    _save_png(to_uint8(q, background), path, pnginfo=info, exif=exif.tobytes())
    return path


def read_quilt_metadata(path) -> dict:
    """The LKG JSON metadata of a quilt PNG (from EXIF UserComment, else its text chunk)."""
    from PIL import Image

    with Image.open(path) as img:
        uc = img.getexif().get_ifd(EXIF_IFD).get(USER_COMMENT)
        if uc is None:
            txt = img.info.get("LKGMetadata")
            if txt is None:
                raise ValueError(f"{os.fspath(path)!r} carries no Looking Glass metadata")
            return json.loads(txt)
    if isinstance(uc, bytes):
        uc = uc[8:] if uc[:8] in (b"ASCII\x00\x00\x00", b"UNICODE\x00", b"\x00" * 8) else uc
        uc = uc.decode("utf-8", "replace")
    return json.loads(uc.strip("\x00 "))


def write_quilt_video(
    frames,
    path,
    fps=30,
    *,
    columns=None,
    rows=None,
    background=(0.0, 0.0, 0.0),
    quality=8,
    size=None,
) -> str:
    """An H.264 MP4 of quilts, one per frame (each frame: a light field as for ``quilt``).

    Video has no alpha: frames are composited over ``background`` (black). Odd quilt
    sizes are padded by one pixel at the right/top (x264 needs even sizes), which keeps
    tile 0 at the bottom-left corner. Needs imageio-ffmpeg (lfdvr[video]).

    ``size`` (quilt width, height in pixels) starts the encoder before the first
    frame is pulled. Pass it when ``frames`` comes from a running ``Renderer.stream``:
    starting a process forks, and a fork while another thread is inside a
    multi-threaded OpenBLAS call (numpy in a source) deadlocks in OpenBLAS's
    fork handler.
    """
    with QuiltVideoWriter(
        path, fps, columns=columns, rows=rows, background=background, quality=quality, size=size
    ) as video:
        for fr in frames:
            video.write(fr)
    return os.fspath(path)


class QuiltVideoWriter:
    """An H.264 MP4 of quilts written one frame at a time (see ``write_quilt_video``):
    ``write(light_field)`` per frame, then ``close()`` (or use it as a context manager).

    With ``size`` (quilt width, height) the encoder starts at once, before any render
    thread runs; without it, at the first frame. ``fps`` is any positive number.
    """

    def __init__(
        self,
        path,
        fps=30,
        *,
        columns=None,
        rows=None,
        background=(0.0, 0.0, 0.0),
        quality=8,
        size=None,
    ):
        try:
            import imageio_ffmpeg
        except ImportError as e:
            raise ImportError(
                "writing quilt video needs imageio-ffmpeg: pip install lfdvr[video]"
            ) from e
        if background is None:
            raise ValueError("video cannot keep alpha: pass a background colour")
        if (
            isinstance(fps, bool)
            or not isinstance(fps, (int, float, np.integer, np.floating))
            or not np.isfinite(fps)
            or fps <= 0
        ):
            raise ValueError(f"fps must be a positive number, got {fps!r}")
        self._ffmpeg = imageio_ffmpeg
        self.path, self.fps, self.quality = os.fspath(path), float(fps), quality
        self.columns, self.rows, self.background = columns, rows, background
        self.frames = 0
        self._encoder = None
        self._expected = None
        _mkdir_for(self.path)
        if size is not None:
            self._start(*size)

    @staticmethod
    def _even(w, h):
        return w + w % 2, h + h % 2

    def _start(self, w, h):
        enc = self._ffmpeg.write_frames(
            self.path,
            self._even(w, h),
            fps=self.fps,
            codec="libx264",
            quality=self.quality,
            macro_block_size=1,
            pix_fmt_in="rgb24",
            pix_fmt_out="yuv420p",
        )
        enc.send(None)  # runs ffmpeg now
        self._encoder, self._expected = enc, self._even(w, h)

    def write(self, frame):
        """Append one light field (horizontal-only rig) as a quilt frame."""
        img = to_uint8(quilt(frame, self.columns, self.rows), self.background)
        h, w = img.shape[:2]
        ph, pw = h % 2, w % 2
        if ph or pw:
            bg8 = to_uint8(np.zeros((1, 1, 4), np.float32), self.background)[0, 0]
            pad = np.empty((h + ph, w + pw, 3), np.uint8)
            pad[...] = bg8
            pad[ph:, :w] = img
            img = pad
        if self._encoder is None:
            self._start(w, h)
        if (img.shape[1], img.shape[0]) != self._expected:
            raise ValueError(
                f"frame {self.frames} is a {w}x{h} quilt, the video is "
                f"{self._expected[0]}x{self._expected[1]}"
            )
        self._encoder.send(np.ascontiguousarray(img))
        self.frames += 1

    def close(self):
        """Finish the file (waits for the encoder); a video without frames is an error."""
        if self._encoder is not None:
            enc, self._encoder = self._encoder, None
            enc.close()
        if self.frames == 0:
            raise ValueError("write_quilt_video: no frames")

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        elif self._encoder is not None:
            enc, self._encoder = self._encoder, None
            try:
                enc.close()
            except Exception:  # the original error matters more than the encoder's
                pass
        return False


def parse_color(text):
    """A background colour from text: a name ("black", "white"), "#rrggbb", "r,g,b" in 0..1,
    or "none"/"transparent" (None: PNGs keep their alpha)."""
    t = str(text).strip().lower()
    if t in ("none", "transparent"):
        return None
    if "," in t:
        try:
            rgb = tuple(float(v) for v in t.split(","))
        except ValueError:
            rgb = ()
        if len(rgb) != 3 or not all(0.0 <= v <= 1.0 for v in rgb):
            raise ValueError(f"colour {text!r}: give r,g,b as three numbers in [0, 1]")
        return rgb
    from PIL import ImageColor

    try:
        rgb = ImageColor.getrgb(t)
    except ValueError:
        raise ValueError(
            f"unknown colour {text!r}: give a name (black, white), #rrggbb, "
            "r,g,b in [0, 1], or none"
        ) from None
    return tuple(c / 255.0 for c in rgb[:3])


def write_exr(image, path, *, half=False) -> str:
    """A float RGBA OpenEXR file (premultiplied, as EXR expects), ZIP-compressed.

    ``image`` is (H, W, 4) or (H, W, 3); a light field (nv, nu, H, W, 4) is written as
    its grid image. ``half=True`` stores float16. Needs the ``OpenEXR`` package
    (lfdvr[exr]).
    """
    try:
        import OpenEXR
    except ImportError as e:
        raise ImportError("writing EXR needs the OpenEXR package: pip install lfdvr[exr]") from e
    a = np.asarray(getattr(image, "images", image), dtype=np.float32)
    if a.ndim != 3:
        a = grid(a)
    if a.ndim != 3 or a.shape[-1] not in (3, 4):
        raise ValueError(f"image must be (H, W, 4) or (H, W, 3), got {a.shape}")
    a = np.ascontiguousarray(a.astype(np.float16) if half else a)
    name = "RGBA" if a.shape[-1] == 4 else "RGB"
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    _mkdir_for(path)
    with OpenEXR.File(header, {name: a}) as f:
        f.write(os.fspath(path))
    return os.fspath(path)


def write_npy(images, path) -> str:
    """The float32 premultiplied light field (nv, nu, H, W, 4) as ``.npy``."""
    _mkdir_for(path)
    np.save(os.fspath(path), np.asarray(getattr(images, "images", images), dtype=np.float32))
    return os.fspath(path)
