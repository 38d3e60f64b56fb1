"""Make `lfdvr.io` importable without the compiled core.

If `import lfdvr` works (an installed build, or src on the path with the core
built), nothing changes. Otherwise the pure-Python modules under src/lfdvr are
loaded through a bare package object, so these tests never need the C++ core.
"""

import sys
import types
from pathlib import Path

SRC = Path(__file__).resolve().parents[2] / "src"


def _drop():
    for k in [k for k in sys.modules if k == "lfdvr" or k.startswith("lfdvr.")]:
        del sys.modules[k]


def _ensure_importable():
    try:
        import lfdvr._volume

        return
    except ImportError:
        _drop()
    if str(SRC) not in sys.path:
        sys.path.insert(0, str(SRC))
    try:
        import lfdvr._volume  # noqa: F401

        return
    except ImportError:
        _drop()
    pkg = types.ModuleType("lfdvr")
    pkg.__path__ = [str(SRC / "lfdvr")]
    sys.modules["lfdvr"] = pkg


_ensure_importable()
