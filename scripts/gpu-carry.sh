#!/usr/bin/env bash
# Prepares what scripts/gpu-check.sh needs on a GPU machine that reaches no package
# registry: the wgpu wheels for its Python (default 3.12, x86-64 Linux) in .whl/, and
# Debian's Vulkan loader in .gl/. Both folders are ignored by git (.git/info/exclude).
#
#   ./scripts/gpu-carry.sh [PYTHON_VERSION]
set -euo pipefail
cd "$(dirname "$0")/.."
PYV=${1:-3.12}
for d in .whl .gl; do
  grep -qx "/$d/" .git/info/exclude 2>/dev/null || echo "/$d/" >>.git/info/exclude
done
mkdir -p .whl .gl
plat=()
for p in manylinux_2_28_x86_64 manylinux_2_27_x86_64 manylinux_2_17_x86_64 manylinux2014_x86_64 \
  manylinux1_x86_64 linux_x86_64; do plat+=(--platform "$p"); done
# wgpu and what it imports (cffi's C part, pycparser, rendercanvas); numpy is there already.
for pkg in wgpu cffi pycparser rendercanvas; do
  python3 -m pip download -q --no-deps --only-binary=:all: --python-version "$PYV" \
    --implementation cp "${plat[@]}" -d .whl "$pkg" || python3 -m pip download -q --no-deps \
    --only-binary=:all: -d .whl "$pkg"
done
if command -v apt-get >/dev/null; then
  o=(-oAPT::Architecture=amd64 -oAPT::Architectures=amd64 -oDir::State::Lists=/tmp/amd64-lists)
  mkdir -p /tmp/amd64-lists/partial
  apt-get "${o[@]}" update -qq
  (cd .gl && apt-get "${o[@]}" download libvulkan1)
fi
ls -la .whl .gl
