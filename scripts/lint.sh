#!/usr/bin/env bash
# The lint step of CI: ruff's rules, ruff format, clang-format over the C++ and CUDA
# sources, and mypy on the public API, with the tools of the lint extra in .venv
# (./scripts/setup.sh installs them; this script installs nothing). Every check runs;
# the exit status is non-zero when any of them found a violation.
set -uo pipefail
cd "$(dirname "$0")/.."
shopt -s nullglob
bin=.venv/bin
status=0

check() {
  echo "== $*"
  "$@" || status=1
}

check "$bin/ruff" check .
check "$bin/ruff" format --check .
cxx=(src/core/*.h src/core/*.cpp src/core/*.inc src/lfdvr/kernels/*.h src/lfdvr/kernels/*.cu
  tests/cuda_emulator.cpp)
check "$bin/clang-format" --dry-run --Werror "${cxx[@]}"
check "$bin/mypy"

if [ "$status" -ne 0 ]; then
  echo "lint: violations found (fix with ruff check --fix, ruff format, clang-format -i)" >&2
fi
exit "$status"
