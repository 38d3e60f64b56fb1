"""Outputs are complete or absent: written under a temporary name, flushed, renamed into
place; a failed writer (a full disk, ffmpeg failing, Ctrl-C) leaves the previous file as
it was, no partial file and no temporary file, and `lfdvr render` exits non-zero with one
line naming the file and why; a symlink at the final name is replaced, never written
through."""

from __future__ import annotations

import errno
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from lfdvr.cli import main
from lfdvr.io import writers
from lfdvr.io.writers import WriteError, write_grid, write_npy, write_quilt

NO_SPACE = os.strerror(errno.ENOSPC)  # "No space left on device"


def rgba(n=2, h=8, w=6, seed=0):
    return np.random.default_rng(seed).random((1, n, h, w, 4), dtype=np.float32)


def leftovers(folder) -> list[str]:
    """Temporary files the writers left behind (hidden .NAME.XXXX.tmp.EXT)."""
    return sorted(
        os.path.relpath(os.path.join(d, f), folder)
        for d, _, files in os.walk(folder)
        for f in files
        if ".tmp" in f
    )


def render_args(out, *extra, name="lf", formats="grid"):
    return [
        "render",
        "--scene",
        "supernova",
        "--size",
        "16",
        "--views",
        "4x1",
        "--view-size",
        "16x16",
        "--formats",
        formats,
        "--out",
        str(out),
        "--name",
        name,
        *extra,
    ]


def run_cli(args, timeout=120):
    """`lfdvr ARGS` in its own process: (exit status, stdout, stderr)."""
    p = subprocess.run(
        [sys.executable, "-m", "lfdvr.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    return p.returncode, p.stdout, p.stderr


def error_lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.startswith("lfdvr: error:")]


class FullAfter:
    """A binary file that takes `room` bytes and then fails as a full disk does."""

    def __init__(self, f, room):
        self.f, self.room = f, room

    def write(self, data):
        n = len(memoryview(data).cast("B"))
        if n > self.room:
            self.f.write(bytes(memoryview(data).cast("B")[: self.room]))
            self.room = 0
            raise OSError(errno.ENOSPC, NO_SPACE)
        self.room -= n
        return self.f.write(data)

    def __getattr__(self, name):
        return getattr(self.f, name)


@pytest.fixture
def disk_fills(monkeypatch):
    """disk_fills(after_files=k, room=b): the k+1-th file written has room for b bytes."""

    def arm(after_files=0, room=100):
        count = {"files": 0}

        class Filling(writers._AtomicFile):
            def __init__(self, path):
                super().__init__(path)
                if count["files"] >= after_files:
                    self.file = FullAfter(self.file, room)
                count["files"] += 1

        monkeypatch.setattr(writers, "_AtomicFile", Filling)

    return arm


# -- the writers ------------------------------------------------------------------------


def test_a_file_is_renamed_into_place_only_when_complete(tmp_path, disk_fills):
    path = tmp_path / "g.png"
    write_grid(rgba(seed=1), path)
    before = path.read_bytes()
    disk_fills(room=50)
    with pytest.raises(WriteError) as info:
        write_grid(rgba(seed=2), path)
    assert str(info.value) == f"cannot write {path}: {NO_SPACE}"
    assert info.value.errno == errno.ENOSPC and isinstance(info.value, OSError)
    assert path.read_bytes() == before
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("writer", ["grid", "npy", "quilt"])
def test_a_failed_first_write_leaves_no_file(tmp_path, disk_fills, writer):
    disk_fills(room=10)
    with pytest.raises(WriteError, match=NO_SPACE):
        if writer == "grid":
            write_grid(rgba(), tmp_path / "g.png")
        elif writer == "npy":
            write_npy(rgba(), tmp_path / "g.npy")
        else:
            write_quilt(rgba(), tmp_path / "q")
    assert list(tmp_path.iterdir()) == []


def test_benchmark_results_are_complete_or_the_previous_ones(tmp_path, disk_fills):
    from lfdvr.bench import report

    doc = {"runs": [{"renderer": "bricked", "seconds": 1.5}], "summary": [{"ratio": 3.0}]}
    paths = report.write(str(tmp_path), doc)
    before = {k: open(p, "rb").read() for k, p in paths.items()}
    bigger = {"runs": doc["runs"] * 50, "summary": doc["summary"] * 50, "note": "x" * 4000}
    disk_fills(after_files=1, room=100)  # results.json is written, runs.csv fills the disk
    with pytest.raises(WriteError, match=NO_SPACE):
        report.write(str(tmp_path), bigger)
    assert open(paths["runs"], "rb").read() == before["runs"]
    assert open(paths["summary"], "rb").read() == before["summary"]
    assert leftovers(tmp_path) == []


def test_a_symlink_at_the_final_name_is_replaced_not_written_through(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    out = tmp_path / "out"
    out.mkdir()
    (out / "g.png").symlink_to(victim)
    (out / "d.npy").symlink_to(tmp_path / "missing")  # a dangling link: not created
    write_grid(rgba(), out / "g.png")
    write_npy(rgba(), out / "d.npy")
    assert victim.read_text() == "keep me"
    assert not (tmp_path / "missing").exists()
    for name in ("g.png", "d.npy"):
        assert not (out / name).is_symlink() and (out / name).is_file()
    assert np.load(out / "d.npy").shape == (1, 2, 8, 6, 4)


def test_a_folder_at_the_final_name_is_an_error_naming_it(tmp_path):
    (tmp_path / "g.png").mkdir()
    with pytest.raises(WriteError, match="g.png: a folder of that name"):
        write_grid(rgba(), tmp_path / "g.png")
    assert leftovers(tmp_path) == []


def test_ctrl_c_while_writing_removes_the_temporary_file(tmp_path, monkeypatch):
    path = tmp_path / "g.png"
    write_grid(rgba(seed=1), path)
    before = path.read_bytes()

    class Interrupted(writers._AtomicFile):
        def __init__(self, p):
            super().__init__(p)
            self.file = FullAfter(self.file, 20)
            self.file.write = self._interrupt

        def _interrupt(self, data):
            raise KeyboardInterrupt

    monkeypatch.setattr(writers, "_AtomicFile", Interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_grid(rgba(seed=2), path)
    assert path.read_bytes() == before and leftovers(tmp_path) == []


# -- the video writer: ffmpeg's failures ------------------------------------------------


def fake_ffmpeg(tmp_path, body: str) -> str:
    """An executable standing in for ffmpeg; `body` runs with `out` its output path."""
    script = tmp_path / "ffmpeg"
    script.write_text(
        f"#!{sys.executable}\n"
        + textwrap.dedent(
            """\
            import sys
            out = sys.argv[-1]
            data = sys.stdin.buffer.read()
            """
        )
        + textwrap.dedent(body)
    )
    script.chmod(0o755)
    return str(script)


FFMPEG_FAILURES = {
    "fails at the trailer": (
        """\
        open(out, "wb").write(b"\\0\\0\\0\\x08ftyp" + b"\\0\\0\\0\\x10mdat" + data[:8])
        sys.stderr.write("[out#0/mp4] Error writing trailer: No space left on device\\n")
        sys.exit(228)
        """,
        "ffmpeg failed (exit status 228): Error writing trailer: No space left",
    ),
    "exits 0 without an index": (
        """\
        open(out, "wb").write(b"\\0\\0\\0\\x08ftyp" + b"\\0\\0\\0\\x10mdat" + data[:8])
        """,
        "no index (moov box)",
    ),
    "exits 0 with a cut-off file": (
        """\
        open(out, "wb").write(b"\\0\\0\\0\\x08ftyp" + b"\\0\\0\\x10\\x00mdat" + data[:8])
        """,
        "the video is cut off",
    ),
}


@pytest.mark.parametrize("case", FFMPEG_FAILURES, ids=list(FFMPEG_FAILURES))
def test_a_video_ffmpeg_did_not_finish_is_an_error_and_the_previous_one_stays(
    tmp_path, monkeypatch, case
):
    pytest.importorskip("imageio_ffmpeg")
    body, reason = FFMPEG_FAILURES[case]
    path = tmp_path / "v.mp4"
    path.write_bytes(b"the previous video")
    monkeypatch.setattr("imageio_ffmpeg.get_ffmpeg_exe", lambda: fake_ffmpeg(tmp_path, body))
    with pytest.raises(WriteError) as info:
        writers.write_quilt_video([rgba(4, 8, 8)] * 2, path, fps=5)
    assert str(info.value).startswith(f"cannot write {path}: ") and reason in str(info.value)
    assert path.read_bytes() == b"the previous video"
    assert leftovers(tmp_path) == []


def test_ffmpeg_gone_mid_video_is_an_error_naming_the_file(tmp_path, monkeypatch):
    pytest.importorskip("imageio_ffmpeg")
    body = 'sys.stderr.write("av_interleaved_write_frame(): No space left on device\\n")\n'
    script = fake_ffmpeg(tmp_path, "")
    # Exits at once, before reading its input: the next frame meets a closed pipe.
    with open(script, "w") as f:
        f.write(f"#!{sys.executable}\nimport sys\n{body}sys.exit(1)\n")
    monkeypatch.setattr("imageio_ffmpeg.get_ffmpeg_exe", lambda: script)
    video = writers.QuiltVideoWriter(tmp_path / "v.mp4", 5, size=(256, 256))
    time.sleep(0.5)
    with pytest.raises(WriteError, match="v.mp4: ffmpeg .*No space left on device"):
        for _ in range(50):  # the pipe's buffer takes the first frames
            video.write(rgba(4, 128, 128))
        video.close()
    assert leftovers(tmp_path) == [] and not (tmp_path / "v.mp4").exists()


def test_a_video_left_by_an_exception_is_removed_and_ffmpeg_stopped(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    path = tmp_path / "v.mp4"
    path.write_bytes(b"previous")
    with pytest.raises(RuntimeError, match="render failed"):
        with writers.QuiltVideoWriter(path, 5, size=(16, 16)) as video:
            video.write(rgba(4, 8, 8))
            proc = video._proc
            raise RuntimeError("render failed")
    assert proc.poll() is not None
    assert path.read_bytes() == b"previous" and leftovers(tmp_path) == []


def test_a_real_video_is_complete(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    path = tmp_path / "v.mp4"
    path.symlink_to(tmp_path / "elsewhere.mp4")
    writers.write_quilt_video([rgba(4, 8, 8, seed=k) for k in range(3)], path, fps=5)
    assert not path.is_symlink() and not (tmp_path / "elsewhere.mp4").exists()
    assert writers._container_problem(str(path)) is None
    assert leftovers(tmp_path) == []


# -- lfdvr render ---------------------------------------------------------------------


def test_render_failing_mid_run_leaves_no_partial_file(tmp_path, disk_fills, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "lf_0001_grid.png").write_bytes(b"previous step 1")
    disk_fills(after_files=1, room=30)  # step 0 is written, step 1 fails
    rc = main(render_args(out, "--frames", "3", "--overwrite"))
    err = capsys.readouterr().err
    assert rc != 0
    assert error_lines(err) == [f"lfdvr: error: cannot write {out}/lf_0001_grid.png: {NO_SPACE}"]
    from PIL import Image

    with Image.open(out / "lf_0000_grid.png") as img:
        img.load()  # complete
    assert (out / "lf_0001_grid.png").read_bytes() == b"previous step 1"
    assert not (out / "lf_0002_grid.png").exists()
    assert leftovers(out) == []


def test_render_through_a_planted_symlink_replaces_the_link(tmp_path):
    victim = tmp_path / "victim"
    victim.write_bytes(b"not yours")
    out = tmp_path / "out"
    out.mkdir()
    (out / "lf_grid.png").symlink_to(victim)
    (out / "lf.npy").symlink_to(victim)
    assert main(render_args(out, "--overwrite", formats="grid,npy")) == 0
    assert victim.read_bytes() == b"not yours"
    assert not (out / "lf_grid.png").is_symlink()
    assert np.load(out / "lf.npy").shape == (1, 4, 16, 16, 4)


def test_ctrl_c_during_a_video_render_leaves_the_previous_video(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    out = tmp_path / "out"
    out.mkdir()
    video = out / "lf_qs2x2a1.mp4"
    video.write_bytes(b"previous video")
    args = render_args(out, "--frames", "400", "--overwrite", formats="mp4")
    proc = subprocess.Popen(
        [sys.executable, "-m", "lfdvr.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while not leftovers(out):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no temporary video appeared"
            time.sleep(0.05)
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "interrupted" in err
    assert video.read_bytes() == b"previous video"
    assert leftovers(out) == []


# -- a real full disk -------------------------------------------------------------------


@pytest.fixture
def tiny_disk(tmp_path):
    """A 512 KiB tmpfs (root only); `fill(leave)` leaves about `leave` bytes free."""
    if os.geteuid() != 0 or not shutil.which("mount"):
        pytest.skip("a real full disk needs root to mount a tmpfs (the simulated ones run)")
    disk = tmp_path / "disk"
    disk.mkdir()
    p = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=512k", "tmpfs", str(disk)],
        capture_output=True,
        text=True,
    )
    if p.returncode != 0:
        pytest.skip(f"mounting a tmpfs is not permitted here: {p.stderr.strip()}")

    def fill(leave):
        st = os.statvfs(disk)
        free = st.f_bavail * st.f_frsize
        with open(disk / "filler", "wb") as f:
            f.write(b"\0" * max(0, free - leave))

    try:
        yield disk, fill
    finally:
        if subprocess.run(["umount", str(disk)], capture_output=True).returncode != 0:
            subprocess.run(["umount", "-l", str(disk)], capture_output=True)


@pytest.mark.parametrize("formats", ["grid", "npy", "quilt", "mp4"])
def test_a_render_to_a_full_disk_fails_and_keeps_the_previous_output(tiny_disk, formats):
    if formats == "mp4":
        pytest.importorskip("imageio_ffmpeg")
    disk, fill = tiny_disk
    out = disk / "out"
    rc, _, err = run_cli(render_args(out, "--frames", "4", formats=formats))  # the same names
    assert rc == 0, err
    previous = {p.name: p.read_bytes() for p in out.iterdir()}
    assert previous
    fill(leave=2048)  # tmpfs counts whole pages: nothing is left
    args = render_args(out, "--frames", "4", "--overwrite", formats=formats)
    args[args.index("--view-size") + 1] = "64x64"
    args[args.index("--size") + 1] = "32"
    rc, _, err = run_cli(args)
    assert rc != 0, err
    lines = error_lines(err)
    assert len(lines) == 1, err
    assert lines[0].startswith(f"lfdvr: error: cannot write {out}/lf_") and NO_SPACE in lines[0]
    for name, data in previous.items():
        assert (out / name).read_bytes() == data, name
    assert leftovers(out) == []
