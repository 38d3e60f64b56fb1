#!/usr/bin/env bash
# Creates .venv (if missing) and installs lfdvr with its test, reader/writer, NVRTC, benchmark
# (matplotlib, VTK), MPI, stream-source (ADIOS2, OpenIGTLink) and lint (ruff, mypy,
# clang-format, pre-commit) extras.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
# Build requirements first, so the editable build can reuse build/ between runs (setuptools
# >= 70.1, whose bdist_wheel builds a dependency that ships no wheel: crcmod, for pyigtl).
.venv/bin/python -m pip install -q "scikit-build-core>=0.10" "nanobind>=2.0" "setuptools>=70.1" wheel
.venv/bin/python -m pip install -q --no-build-isolation -e ".[test,io,nvrtc,bench,mpi,streams,lint]"
