"""The instruction set of the CPU renderers' SIMD paths (`lfdvr.set_simd`)."""

from __future__ import annotations

import os

from . import _core

ENV = "LFDVR_SIMD"


def set_simd(isa: str) -> str:
    """Choose the CPU renderers' SIMD instruction set; returns the set now in use.

    "auto" (the default: the best this CPU has), "avx512", "avx2" or "none"
    (the scalar loops). Images are bitwise the same with every choice. A
    render already running keeps the set it started with. The environment
    variable LFDVR_SIMD sets it for a whole process.
    """
    _core.set_simd(isa)  # ValueError naming the choices this CPU has
    return _core.simd_isa()


def simd_isa() -> str:
    """The SIMD instruction set the CPU renderers use now ("avx512", "avx2" or "none")."""
    return _core.simd_isa()


def simd_isas() -> list[str]:
    """The instruction sets this CPU can run, "none" (the scalar loops) first."""
    return list(_core.simd_isas())


if os.environ.get(ENV):
    try:
        set_simd(os.environ[ENV])
    except ValueError as exc:
        raise ValueError(f"{ENV}={os.environ[ENV]!r}: {exc}") from None
