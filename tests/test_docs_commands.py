"""Every `lfdvr ...` command and every Python block shown in README.md, CONTRIBUTING.md and
docs/*.md runs.

Commands run as written, in a fresh folder holding the files they name (FIXTURES; a stream
source's writer is started beside the command, and stopped after it), with
documented small-size flags appended so that the suite stays quick: `--preview` for
`lfdvr render`, `--size`/`--steps` for `lfdvr demo`, the bench's own size flags for
`lfdvr bench` (and only the first study of its preset). A `$ lfdvr ...` line followed by
output must print that output. Python blocks run as written. A command naming a file that
has no fixture fails: add one here.
"""

from __future__ import annotations

import json
import os
import pathlib
import re
import shlex
import shutil
import subprocess
import sys

import numpy as np
import pytest
from calibration import write_calibration

ROOT = pathlib.Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", ROOT / "CONTRIBUTING.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.S | re.M)
INLINE = re.compile(r"(?<!`)`(lfdvr [^`]+)`")
SMALL = {
    "render": ["--preview"],
    "demo": ["--size", "16", "--steps", "2"],
    "bench": [
        "--size",
        "16",
        "--steps",
        "1",
        "--repeats",
        "1",
        "--no-peer",
        "--no-stream",
        "--no-plots",
        "--out",
        "bench-out",
    ],
}


def _blocks(text):
    for m in FENCE.finditer(text):
        yield m.group(1), m.group(2), text[: m.start()].count("\n") + 1


def _commands():
    """(doc, line, command, expected output lines or None)."""
    for doc in DOCS:
        text = doc.read_text()
        for lang, body, line in _blocks(text):
            if lang == "python":
                continue
            lines = body.splitlines()
            prompts = any(raw.startswith("$ ") for raw in lines)  # then the rest is output
            for k, raw in enumerate(lines):
                prompt = raw.startswith("$ ")
                if prompts and not prompt:
                    continue
                cmd = raw[2:] if prompt else raw
                cmd = re.sub(r"^\.venv/bin/", "", cmd.strip())
                if not cmd.startswith("lfdvr "):
                    continue
                cmd = cmd.split("  #")[0].strip()  # a comment after two spaces
                expected = None
                if prompt:
                    expected = []
                    for out in lines[k + 1 :]:
                        if out.startswith("$ "):
                            break
                        expected.append(out)
                yield doc.name, line + k + 1, cmd, expected
        prose = FENCE.sub("", text)
        for m in INLINE.finditer(prose):
            yield (
                doc.name,
                text[: text.find(m.group(0))].count("\n") + 1,
                " ".join(m.group(1).split()),
                None,
            )


def _python_blocks():
    for doc in DOCS:
        for lang, body, line in _blocks(doc.read_text()):
            if lang == "python":
                yield doc.name, line, body


# --- the files that commands name -------------------------------------------------------------


def _nifti(path, shape=(20, 16, 12), frames=None):
    nib = pytest.importorskip("nibabel")
    rng = np.random.default_rng(0)
    z, y, x = np.meshgrid(*(np.linspace(-1, 1, n) for n in shape[::-1]), indexing="ij")
    blob = np.exp(-3 * (x * x + y * y + z * z)).transpose(2, 1, 0)  # stored (x, y, z)
    data = (1000 * blob + 20 * rng.random(blob.shape)).astype(np.int16)
    if frames:
        data = np.stack([data] * frames, axis=-1)
    nib.save(nib.Nifti1Image(data, np.diag([1.5, 1.5, 2.0, 1.0])), str(path))


def _nrrd_frames(folder, pattern):
    nrrd = pytest.importorskip("nrrd")
    folder.mkdir(exist_ok=True)
    rng = np.random.default_rng(1)
    for i in range(3):
        nrrd.write(str(folder / (pattern % i)), rng.random((10, 10, 10)).astype(np.float32))


def _example4d(path):
    nib_testing = pytest.importorskip("nibabel.testing")
    shutil.copy(os.path.join(nib_testing.data_path, "example4d.nii.gz"), path)


def _quilt_png(path, cols=8, rows=6, tile=(42, 56)):
    # A small quilt whose tiles are flat greys, tile 0 (bottom left) the darkest.
    from PIL import Image

    q = np.zeros((rows * tile[1], cols * tile[0], 3), np.uint8)
    for k in range(cols * rows):
        top = (rows - 1 - k // cols) * tile[1]
        q[top : top + tile[1], (k % cols) * tile[0] : (k % cols + 1) * tile[0]] = 5 * k
    Image.fromarray(q).save(path)


def _tf_json(path):
    path.write_text(json.dumps({"table": [[0, 0, 0, 0], [1, 0.8, 0.6, 0.4]], "range": [0, 1000]}))


# A stream source's command attaches to a writer that runs beside it: the example, started
# in the background (small and bounded in time) and stopped when the test ends.
BACKGROUND: list[subprocess.Popen] = []
SST_WRITER = ["--background", "--size", "16", "--rate", "10"]  # docs/sources.md's gs.bp
BP5_WRITER = ["--file", "--out", "run.bp", "--size", "16", "--steps", "3", "--rate", "0"]
SENDER = ["--background", "--size", "16", "--seconds", "120"]


def _example(folder, module, name, *args):
    """Runs examples/NAME with `args` to its end, or beside the test with --background."""
    pytest.importorskip(module)
    background = "--background" in args
    args = [a for a in args if a != "--background"]
    cmd = [sys.executable, str(ROOT / "examples" / name), *args]
    if not background:
        subprocess.run(cmd, cwd=folder, check=True, capture_output=True, timeout=120)
        return
    with open(folder / f"{name}.log", "w") as log:
        BACKGROUND.append(subprocess.Popen(cmd, cwd=folder, stdout=log, stderr=log))


@pytest.fixture(autouse=True)
def _stop_background():
    yield
    while BACKGROUND:
        proc = BACKGROUND.pop()
        if proc.poll() is None:
            proc.kill()
        proc.wait()


FIXTURES = {
    "scan.nii.gz": lambda d: _nifti(d / "scan.nii.gz"),
    "example4d.nii.gz": lambda d: _example4d(d / "example4d.nii.gz"),
    "frames/*.nrrd": lambda d: _nrrd_frames(d / "frames", "f_%02d.nrrd"),
    "step_%03d.nrrd": lambda d: _nrrd_frames(d, "step_%03d.nrrd"),
    "tf.json": lambda d: _tf_json(d / "tf.json"),
    "visual.json": lambda d: write_calibration(d / "visual.json"),
    "scan_qs8x6a0.75.png": lambda d: _quilt_png(d / "scan_qs8x6a0.75.png"),
    "adios2:gs.bp": lambda d: _example(d, "adios2", "gray_scott_adios2.py", *SST_WRITER),
    "adios2:run.bp": lambda d: _example(d, "adios2", "gray_scott_adios2.py", *BP5_WRITER),
    "igtl://127.0.0.1:18944": lambda d: _example(d, "pyigtl", "igtl_sender.py", *SENDER),
    "igtl://127.0.0.1:18944/Phantom": lambda d: _example(d, "pyigtl", "igtl_sender.py", *SENDER),
}
FILE_LIKE = re.compile(
    r"\.(nii|nii\.gz|nrrd|nhdr|mha|mhd|h5|hdf5|zarr|tiff?|vti|npy|npz|dcm|json|csv)$"
)


def _prepare(cmd, folder):
    words = shlex.split(cmd)
    for word in words:
        if word in FIXTURES:
            FIXTURES[word](folder)
        elif FILE_LIKE.search(word):
            pytest.fail(f"{cmd!r} names {word!r}, which has no fixture in {__file__}")
    return words


def _needs_gpu(words):
    return "cuda" in words and "--backend" in words


def _run(args, folder, timeout=600):
    return subprocess.run(
        [sys.executable, "-m", "lfdvr.cli", *args],
        cwd=folder,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _unique(commands):
    seen = {}
    for doc, line, cmd, expected in commands:  # the same command shown twice runs once
        key = cmd + (
            " --preset quick" if cmd.startswith("lfdvr bench") and "--preset" not in cmd else ""
        )
        seen.setdefault((key, expected is None), (doc, line, cmd, expected))
    return list(seen.values())


COMMANDS = _unique(_commands())


def test_the_docs_show_commands_and_python():
    assert len(COMMANDS) >= 10 and len(list(_python_blocks())) >= 3
    shown = {c for _, _, c, _ in COMMANDS}
    assert any("--device portrait" in c for c in shown) and any("--quilt" in c for c in shown)


@pytest.mark.parametrize(
    "doc, line, cmd, expected", COMMANDS, ids=[f"{d}:{n}:{c[:60]}" for d, n, c, _ in COMMANDS]
)
def test_documented_command_runs(doc, line, cmd, expected, tmp_path, monkeypatch, request):
    words = _prepare(cmd, tmp_path)
    if words[1] == "bridge" or "--cast" in words:  # a stand-in for Bridge (tests/test_bridge.py)
        from test_bridge import serve_stand_in

        url, stop = serve_stand_in()
        request.addfinalizer(stop)
        monkeypatch.setenv("LFDVR_BRIDGE_URL", url)
    if _needs_gpu(words):
        from lfdvr.backends import cuda

        if not cuda.available():
            pytest.skip("needs a CUDA device")
    args = words[1:]
    if expected is not None:  # an example with its output: run exactly, compare the output
        done = _run(args, tmp_path)
        shown = "\n".join(expected).strip()
        assert shown == (done.stdout + done.stderr).strip(), f"{doc}:{line}: {cmd}"
        return
    if args[0] == "view":
        return _serves(args, tmp_path, f"{doc}:{line}: {cmd}")
    args += SMALL.get(args[0], [])
    if args[0] == "bench" and "--studies" not in args:
        from lfdvr.bench.presets import preset

        name = args[args.index("--preset") + 1] if "--preset" in args else "quick"
        args += ["--studies", preset(name)[0].name]  # one study of the preset is enough
    done = _run(args, tmp_path)
    assert done.returncode == 0, f"{doc}:{line}: {cmd}\n{done.stdout}\n{done.stderr}"


def _serves(args, folder, what):
    """`lfdvr view ...` runs until stopped: it must print its URL, answer it, and stop on Ctrl-C.
    Its output goes to a file, so that a chatty server never blocks on a full pipe."""
    import signal
    import time
    import urllib.request

    log = folder / "view.log"
    with open(log, "w") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "lfdvr.cli", *args],
            cwd=folder,
            stdout=out,
            stderr=subprocess.STDOUT,
            text=True,
        )
    try:
        deadline = time.monotonic() + 120
        url = None
        while url is None and time.monotonic() < deadline and proc.poll() is None:
            url = next((w for w in log.read_text().split() if w.startswith("http://")), None)
            time.sleep(0.1)
        assert url, f"{what}: no URL\n{log.read_text()}"
        with urllib.request.urlopen(url, timeout=30) as page:
            assert page.status == 200 and b"<html" in page.read(2000).lower(), what
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) in (0, 130, -signal.SIGINT), f"{what}\n{log.read_text()}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


PYTHON = list(_python_blocks())


@pytest.mark.parametrize("doc, line, code", PYTHON, ids=[f"{d}:{n}" for d, n, _ in PYTHON])
def test_documented_python_runs(doc, line, code, tmp_path):
    for name in FIXTURES:
        if name in code:
            FIXTURES[name](tmp_path)
    script = tmp_path / "snippet.py"
    script.write_text(code)
    done = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, f"{doc}:{line}\n{done.stdout}\n{done.stderr}"
