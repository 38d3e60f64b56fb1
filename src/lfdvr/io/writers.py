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

Every file is complete or absent. It is written under a hidden temporary name in
its own folder (``.{stem}.{random}.tmp{ext}``), flushed to disk (``fsync``) and
only then renamed to its name, so a reader never sees half a file and a failed
write (a full disk, an encoder that fails) leaves whatever was at that name
before untouched and removes the temporary file; so does Ctrl-C. A symlink at
the final name is replaced by the new file: the file it pointed to is never
written. A failure is a :class:`WriteError` (an ``OSError``) naming the file and
the reason.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import secrets
import subprocess
import tempfile
from fractions import Fraction

import numpy as np

from .quilts import quilt_filename, quilt_layout, tile_origin

__all__ = [
    "WriteError",
    "atomic_output",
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


class WriteError(OSError):
    """An output file that could not be written; the message names the file and why
    (``errno`` and ``filename`` as the failure gave them). Whatever was at that name
    before is left as it was."""

    def __str__(self):
        return str(self.args[0]) if self.args else "cannot write the file"


def _write_error(path, exc: BaseException) -> WriteError:
    if isinstance(exc, WriteError):
        return exc
    reason = (getattr(exc, "strerror", None) or str(exc) or type(exc).__name__).strip()
    err = WriteError(f"cannot write {os.fspath(path)}: {reason}")
    err.errno, err.filename = getattr(exc, "errno", None), os.fspath(path)
    return err


class _AtomicFile:
    """A file being written under a temporary name beside `path` (see the module's
    docstring): `file` (binary, open) and `tmp` (its name) to write through,
    `commit()` to flush it and rename it to `path`, `abort()` to remove it."""

    def __init__(self, path):
        self.path = os.fspath(path)
        self.folder, name = os.path.split(os.path.abspath(self.path))
        try:
            os.makedirs(self.folder, exist_ok=True)
            if os.path.isdir(self.path) and not os.path.islink(self.path):
                raise IsADirectoryError(0, "a folder of that name is in the way")
        except OSError as exc:
            raise _write_error(self.path, exc) from None
        stem, ext = os.path.splitext(name)
        flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
        for _ in range(100):
            tmp = os.path.join(self.folder, f".{stem}.{secrets.token_hex(4)}.tmp{ext}")
            try:
                fd = os.open(tmp, flags, 0o666)  # O_EXCL: never through an existing link
                break
            except FileExistsError:
                continue
            except OSError as exc:
                raise _write_error(self.path, exc) from None
        else:
            raise WriteError(f"cannot write {self.path}: no free temporary name beside it")
        self.tmp = tmp
        self.file = os.fdopen(fd, "wb")

    def commit(self):
        """Flush the bytes to disk, then rename the file into place (replacing a link)."""
        try:
            self.file.flush()
            os.fsync(self.file.fileno())
            self.file.close()
            os.replace(self.tmp, self.path)
        except BaseException as exc:
            self.abort()
            if isinstance(exc, OSError):
                raise _write_error(self.path, exc) from None
            raise
        with contextlib.suppress(OSError):  # the rename itself, where the folder allows
            fd = os.open(self.folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
            try:
                os.fsync(fd)
            finally:
                os.close(fd)

    def abort(self):
        with contextlib.suppress(OSError):  # a full disk refuses the buffer's last bytes
            self.file.close()
        with contextlib.suppress(OSError):
            os.unlink(self.tmp)


@contextlib.contextmanager
def atomic_output(path):
    """``with atomic_output(path) as out:`` write through ``out.file`` (or the name
    ``out.tmp``); on leaving the block the file takes its name, complete and flushed to
    disk. An exception (Ctrl-C included) removes it instead; an ``OSError`` comes out
    as a :class:`WriteError` naming ``path``."""
    out = _AtomicFile(path)
    try:
        yield out
    except OSError as exc:
        out.abort()
        raise _write_error(out.path, exc) from exc
    except BaseException:
        out.abort()
        raise
    out.commit()


def _save_png(arr8, path, pnginfo=None, exif=None):
    from PIL import Image

    img = Image.fromarray(np.ascontiguousarray(arr8))  # RGBA or RGB from the shape
    kw = {}
    if pnginfo is not None:
        kw["pnginfo"] = pnginfo
    if exif is not None:
        kw["exif"] = exif
    with atomic_output(path) as out:
        img.save(out.file, format="PNG", **kw)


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
    _save_png(to_uint8(grid(images), background), os.fspath(path))
    return os.fspath(path)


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
        top, left = tile_origin(k, cols, rws, W, H)
        out[top : top + H, left : left + W] = a[0, k]
    return out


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

    The video takes its name only when ffmpeg has finished it with exit status 0, the
    container is complete (an MP4 has its index) and its bytes are on disk; otherwise
    ``write`` or ``close`` raise :class:`WriteError` with ffmpeg's last message, and the
    partial video is removed. Leaving the ``with`` block by an exception, or ``abort()``,
    stops ffmpeg and removes it too.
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
        if (
            isinstance(quality, bool)
            or not isinstance(quality, (int, float))
            or not (1 <= quality <= 10)
        ):
            raise ValueError(f"quality must be a number from 1 to 10, got {quality!r}")
        self._ffmpeg = imageio_ffmpeg
        self.path, self.fps, self.quality = os.fspath(path), float(fps), quality
        self.columns, self.rows, self.background = columns, rows, background
        self.frames = 0
        self._out: _AtomicFile | None = None
        self._proc: subprocess.Popen | None = None
        self._log = None
        self._expected = None
        if size is not None:
            self._start(*size)

    @staticmethod
    def _even(w, h):
        return w + w % 2, h + h % 2

    def _start(self, w, h):
        size = self._even(w, h)
        crf = int((1 - self.quality / 10.0) * 51)  # imageio-ffmpeg's mapping of quality
        self._out = _AtomicFile(self.path)
        cmd = [
            self._ffmpeg.get_ffmpeg_exe(),
            "-y",
            "-f",
            "rawvideo",
            "-vcodec",
            "rawvideo",
            "-s",
            f"{size[0]}x{size[1]}",
            "-pix_fmt",
            "rgb24",
            "-r",
            str(Fraction(self.fps).limit_denominator()),
            "-i",
            "-",
            "-an",
            "-vcodec",
            "libx264",
            "-pix_fmt",
            "yuv420p",
            "-crf",
            str(crf),
            "-v",
            "warning",
            self._out.tmp,
        ]
        try:
            self._log = tempfile.TemporaryFile()
            # Its own session: Ctrl-C reaches Python, which then stops it (abort).
            self._proc = subprocess.Popen(
                cmd,
                stdin=subprocess.PIPE,
                stdout=subprocess.DEVNULL,
                stderr=self._log,
                start_new_session=True,
            )
        except BaseException as exc:
            self.abort()
            if isinstance(exc, OSError):
                raise _write_error(self.path, exc) from exc
            raise
        self._expected = size

    def _ffmpeg_says(self) -> str:
        """ffmpeg's last words, for an error message: its last lines that speak of an
        error (else its last lines), without their "[muxer @ 0x...]" prefixes."""
        if self._log is None:
            return ""
        try:
            self._log.seek(0, os.SEEK_END)
            self._log.seek(max(0, self._log.tell() - 4096))
            text = self._log.read().decode("utf-8", "replace")
        except OSError:
            return ""
        lines = []
        for line in text.splitlines():
            line = re.sub(r"^(\[[^\]]*\]\s*)+", "", line.strip())
            if line and line not in lines:
                lines.append(line)
        errors = [line for line in lines if "error" in line.lower()]
        return " / ".join((errors or lines)[-2:])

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
        if self._proc is None:
            if self.frames:
                raise ValueError(f"{self.path}: the video is closed")
            self._start(w, h)
        if (img.shape[1], img.shape[0]) != self._expected:
            raise ValueError(
                f"frame {self.frames} is a {w}x{h} quilt, the video is "
                f"{self._expected[0]}x{self._expected[1]}"
            )
        try:
            self._proc.stdin.write(np.ascontiguousarray(img).data)
        except OSError as exc:  # ffmpeg is gone (a full disk, a crash): say why
            self._proc.wait()
            said = self._ffmpeg_says() or getattr(exc, "strerror", None) or str(exc)
            self.abort()
            raise WriteError(f"cannot write {self.path}: ffmpeg stopped: {said}") from None
        self.frames += 1

    def close(self):
        """Finish the file (waits for the encoder); a video without frames is an error
        (and leaves no file)."""
        if self.frames == 0:
            self.abort()
            raise ValueError("write_quilt_video: no frames")
        if self._proc is None:
            return  # closed already
        try:
            with contextlib.suppress(OSError):  # a gone ffmpeg: its status says why
                self._proc.stdin.close()
            rc = self._proc.wait()
            if rc != 0:
                raise WriteError(
                    f"cannot write {self.path}: ffmpeg failed (exit status {rc}): "
                    f"{self._ffmpeg_says() or 'no message'}"
                )
            problem = _container_problem(self._out.tmp)
            if problem:
                raise WriteError(f"cannot write {self.path}: {problem}")
            self._out.commit()  # removes the file itself if it fails
        except BaseException:
            self.abort()
            raise
        self._proc = self._out = None
        self._log.close()
        self._log = None

    def abort(self):
        """Stop the encoder and remove the partial video (the previous file stays)."""
        proc, self._proc = self._proc, None
        if proc is not None:
            with contextlib.suppress(OSError):
                proc.kill()
            with contextlib.suppress(OSError):
                proc.stdin.close()
            with contextlib.suppress(Exception):
                proc.wait(timeout=10)
        out, self._out = self._out, None
        if out is not None:
            out.abort()
        log, self._log = self._log, None
        if log is not None:
            log.close()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:  # the original error matters; the partial video goes
            self.abort()
        return False

    def __del__(self):
        with contextlib.suppress(Exception):
            self.abort()


def _container_problem(path) -> str | None:
    """Why an MP4/MOV file is incomplete (its top-level boxes do not tile it, or it has
    no index, the moov box, or no media data), or None. Other containers: None."""
    if os.path.splitext(path)[1].lower() not in (".mp4", ".m4v", ".mov"):
        return None
    try:
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            pos, boxes = 0, set()
            while pos + 8 <= size:
                f.seek(pos)
                head = f.read(16)
                n, kind = int.from_bytes(head[:4], "big"), head[4:8]
                if n == 1 and len(head) == 16:
                    n = int.from_bytes(head[8:16], "big")
                elif n == 0:
                    n = size - pos
                if n < 8 or pos + n > size:
                    return f"the video is cut off at byte {size} (a box of {n} bytes at {pos})"
                boxes.add(kind)
                pos += n
    except OSError as exc:
        return f"the finished video cannot be read back: {exc.strerror or exc}"
    if b"moov" not in boxes:
        return "the video has no index (moov box): the encoder did not finish it"
    if b"mdat" not in boxes:
        return "the video has no media data (mdat box)"
    return None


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
    with atomic_output(path) as out, OpenEXR.File(header, {name: a}) as f:
        try:
            f.write(out.tmp)
        except (RuntimeError, ValueError) as exc:  # OpenEXR's own errors
            raise _write_error(path, exc) from exc
    return os.fspath(path)


def write_npy(images, path) -> str:
    """The float32 premultiplied light field (nv, nu, H, W, 4) as ``.npy``."""
    data = np.asarray(getattr(images, "images", images), dtype=np.float32)
    with atomic_output(path) as out:
        np.save(out.file, data)
    return os.fspath(path)
