#!/usr/bin/env bash
# Sets everything up and runs the main job: the built-in time-varying supernova
# rendered to a Looking Glass quilt video, a still quilt and a grid image in out/
# (replacing those of an earlier run).
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
.venv/bin/lfdvr demo --out out --overwrite "$@"
