#!/usr/bin/env bash
# Sets everything up and runs the tests (CPU; the CUDA kernels run on the
# emulated device, and tests/test_nvrtc.py compiles every variant with NVRTC;
# the WebGPU backend runs on lavapipe; the tests that need a GPU skip without one).
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
./scripts/setup-browser.sh  # Chromium for the viewer's browser tests
./scripts/setup-vulkan.sh   # a software Vulkan device (lavapipe) for the WebGPU backend's tests
.venv/bin/python -m pytest -q "$@"
