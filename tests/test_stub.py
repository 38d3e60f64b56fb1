"""The committed type stub of the compiled core (src/lfdvr/_core.pyi) is what
nanobind's stubgen makes of the module built now: a change of the core's
Python surface shows in review. Regenerate it with
`python -m nanobind.stubgen -m lfdvr._core -o src/lfdvr/_core.pyi`."""

import subprocess
import sys
from pathlib import Path

import pytest

STUB = Path(__file__).resolve().parent.parent / "src" / "lfdvr" / "_core.pyi"


def test_core_stub_is_current(tmp_path):
    pytest.importorskip("nanobind.stubgen")
    out = tmp_path / "_core.pyi"
    res = subprocess.run(
        [sys.executable, "-m", "nanobind.stubgen", "-q", "-m", "lfdvr._core", "-o", str(out)],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    assert out.read_text() == STUB.read_text(), (
        "the core's Python surface changed: regenerate src/lfdvr/_core.pyi "
        "(see this module's docstring)"
    )
