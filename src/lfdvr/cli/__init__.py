"""The `lfdvr` command line (`main`): its arguments (args), one module per command (render,
view, interleave, bridge, demo; commands holds info and bench and dispatches), stream inputs
(sources) and the progress bars. Nothing else in the package imports from here."""

from __future__ import annotations


def main(argv=None) -> int:
    """Runs `lfdvr ARGS...` (default: sys.argv); returns the exit status."""
    from .commands import main as run

    return run(argv)
