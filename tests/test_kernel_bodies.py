"""One per-piece body for every backend: a brick's piece of a ray (where its sub-buffer
pixel lies, the early-termination skip, the march over what the pixel holds and the
write-back with the ended map) is written once, in src/lfdvr/kernels/pixel.h, and both
the CPU backend (src/core/cpu_render.cpp, scalar and SIMD paths) and the CUDA kernels
(cuda_entry.cu, emulated in tests/test_cuda_host.py) call it; neither keeps a copy. The
backend fixture's parity tests then hold the two to the same pictures, so a change to
the body changes both."""

from __future__ import annotations

import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[1]
PIXEL_H = ROOT / "src" / "lfdvr" / "kernels" / "pixel.h"
BACKENDS = {
    "cpu": ROOT / "src" / "core" / "cpu_render.cpp",
    "cuda": ROOT / "src" / "lfdvr" / "kernels" / "cuda_entry.cu",
}
BODY = ("ended_index", "piece_done", "piece_finish", "march_piece")


def code(path: pathlib.Path) -> str:
    """The source without its comments."""
    text = re.sub(r"/\*.*?\*/", "", path.read_text(), flags=re.S)
    return re.sub(r"//[^\n]*", "", text)


def definitions(text: str, name: str) -> int:
    return len(re.findall(rf"LFDVR_HD\s+[\w:<>]+\s+{name}\s*\(", text))


def test_the_piece_body_is_defined_once_in_the_shared_header():
    shared = code(PIXEL_H)
    for name in BODY:
        assert definitions(shared, name) == 1, f"{name} is not defined once in pixel.h"
    for backend, path in BACKENDS.items():
        for name in BODY:
            assert definitions(code(path), name) == 0, f"{backend} defines its own {name}"


def test_both_backends_call_it():
    calls = {"cpu": BODY, "cuda": ("ended_index", "piece_done", "march_piece")}
    for backend, names in calls.items():
        text = code(BACKENDS[backend])
        for name in names:
            assert re.search(rf"\b{name}\s*\(", text), f"{backend} does not call {name}"


def test_no_backend_keeps_its_own_skip_or_write_back():
    """The rules themselves appear nowhere else: no test of a sub-buffer pixel's alpha
    against the ERT threshold, no write to the ended map."""
    for backend, path in BACKENDS.items():
        text = code(path)
        assert not re.search(r"\[3\]\s*>=", text), f"{backend} tests a pixel's alpha itself"
        assert "atomicMin" not in text, f"{backend} lowers the ended map itself"
        writes = r"\bended\w*\s*\[[^\]]*\]\s*=(?!=)|\*\s*[\w.>-]*ended\s*=(?!=)"
        assert not re.search(writes, text), f"{backend} writes the ended map itself"
    assert "atomicMin" in code(PIXEL_H)
