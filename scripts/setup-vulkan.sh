#!/usr/bin/env bash
# Installs Mesa's Vulkan drivers (Debian's mesa-vulkan-drivers): on a machine without a
# GPU, lavapipe, a software Vulkan device on which the WebGPU backend's tests run.
# Quick when present; elsewhere the tests of backend "webgpu" skip without an adapter.
set -euo pipefail
if ls /usr/share/vulkan/icd.d/lvp_icd*.json >/dev/null 2>&1; then
  exit 0
fi
if [ "$(id -u)" -ne 0 ] || ! command -v apt-get >/dev/null; then
  echo "setup-vulkan: install a Vulkan driver yourself (Debian/Ubuntu: apt-get install mesa-vulkan-drivers); the WebGPU tests need an adapter" >&2
  exit 0
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends mesa-vulkan-drivers >/dev/null
echo "setup-vulkan: $(ls /usr/share/vulkan/icd.d/)"
