#!/usr/bin/env bash
# The one prepared check for a GPU machine (docs/cuda.md, "GPU check").
#
#   bash scripts/gpu-check.sh            # results under $OUT (default out/gpu-check)
#
# Stages, each under `timeout` and within one overall budget (GPU_CHECK_BUDGET
# seconds, default 480, so the whole check ends well inside 10 minutes):
#   env    device, driver, Python, CuPy, nvcc, ncu
#   build  pip install --no-build-isolation --no-deps (no package registry needed) into a private target
#   nvrtc  scripts/nvrtc_check.py with the machine's own NVRTC
#   tests  the CUDA tests (pytest -k "cuda or nvrtc": CUDA vs CPU parity, host, NVRTC)
#   bench  lfdvr bench --preset gpu --backend cuda: naive, octree, bricked, bricked-paper,
#          256^3 and 512^3 FP32 supernova, 1K^2 and 4K^2 total, 32^2 views, 64^3 bricks
#   ncu    profiling/gpu_ncu.py: L2/L1 hit rates and DRAM bytes per renderer, 2K^2, 32^2 views, 64^3 bricks
#   webgpu the WebGPU backend on the GPU's Vulkan driver (LFDVR_WEBGPU_ADAPTER=hardware): its
#          tests (parity, analytic, non-finite, its own), then profiling/backend_ratios.py with CUDA
#          and WebGPU side by side, naive/octree/bricked, 512^3, 32x32 views, 1K^2 and 4K^2
#
# A GPU machine without a package registry needs the wgpu wheels and the Vulkan loader
# brought along: `scripts/gpu-carry.sh` puts them in .whl/ and .gl/ (both git-ignored
# through .git/info/exclude); this script installs what it finds there and skips the
# webgpu stage, saying why, where no hardware Vulkan adapter appears.
# then prints a summary last. A failed stage does not stop the later ones
# (except a failed build). Files in $OUT: gpu-check.log, nvrtc.json, tests.xml,
# bench/results.json, bench/runs.csv, bench/summary.csv, ncu.json, webgpu-tests.xml,
# backends-1024.json, backends-4096.json, summary.txt.
set -uo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
OUT=${OUT:-$ROOT/out/gpu-check}
mkdir -p "$OUT"
PY=${PYTHON:-python3}
BUDGET=${GPU_CHECK_BUDGET:-480}
RESERVE=15  # seconds kept for the summary
SITE=${LFDVR_SITE:-/tmp/lfdvr-site}
STUDIES=${GPU_CHECK_STUDIES:-gpu-256,gpu-512}  # studies of the gpu preset
NCU_SIZE=${GPU_CHECK_NCU_SIZE:-512}
NCU_TOTAL=${GPU_CHECK_NCU_TOTAL:-2048}
export PY SITE LFDVR_CUDA_CACHE=/tmp/lfdvr-cuda-cache PYTHONUNBUFFERED=1 CMAKE_BUILD_PARALLEL_LEVEL=$(nproc)
LOG=$OUT/gpu-check.log
: >"$LOG"
declare -A RC SECS
ORDER=()

log() { echo "[gpu-check +${SECONDS}s] $*" | tee -a "$LOG"; }

# stage NAME LIMIT CMD...: runs CMD under timeout (the smaller of LIMIT and what the budget has left).
stage() {
  local name=$1 limit=$2
  shift 2
  ORDER+=("$name")
  local left=$((BUDGET - RESERVE - SECONDS))
  ((left < limit)) && limit=$left
  if ((limit < 10)); then
    log "$name: skipped (budget spent)"
    RC[$name]=skip SECS[$name]=0
    return
  fi
  log "$name: start (limit ${limit}s)"
  local t0=$SECONDS
  timeout --kill-after=10 "$limit" "$@" >"$OUT/.stage.log" 2>&1
  local rc=$?
  cat "$OUT/.stage.log" >>"$LOG"
  tail -n 30 "$OUT/.stage.log"
  rm -f "$OUT/.stage.log"
  RC[$name]=$rc SECS[$name]=$((SECONDS - t0))
  ((rc == 124 || rc == 137)) && log "$name: TIMED OUT after ${limit}s"
  log "$name: rc=$rc in ${SECS[$name]}s"
}

env_info() {
  nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.sm,clocks.mem --format=csv || true
  "$PY" --version
  "$PY" -c "import numpy, cupy; print('numpy', numpy.__version__, 'cupy', cupy.__version__)" || true
  command -v nvcc >/dev/null && nvcc --version | tail -n 2
  command -v ncu >/dev/null && ncu --version | tail -n 1
  echo "cores $(nproc)"
}

build() {
  if [[ -n ${LFDVR_SKIP_BUILD:-} ]]; then  # dry runs of this script on a machine with lfdvr installed
    echo "build skipped (LFDVR_SKIP_BUILD)"
  else
    rm -rf "$SITE"
    "$PY" -m pip install --no-build-isolation --no-deps --no-index --no-cache-dir --target "$SITE" . || return 1
  fi
  PYTHONPATH=$SITE "$PY" -c "
import lfdvr, lfdvr._core as c
from lfdvr.backends import cuda
print('lfdvr', lfdvr.__version__, 'from', lfdvr.__file__, '| OpenMP threads', c.max_threads())
print('cuda backend:', cuda.describe() if cuda.available() else 'UNAVAILABLE: ' + cuda.unavailable_reason())"
}
export -f env_info build

# The Vulkan loader and wgpu, where they were brought along (scripts/gpu-carry.sh).
webgpu_setup() {
  if compgen -G "$ROOT/.gl/*.deb" >/dev/null; then
    for f in "$ROOT"/.gl/*.deb; do dpkg -x "$f" /; done
    ldconfig
  fi
  if compgen -G "$ROOT/.whl/*.whl" >/dev/null; then
    "$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
      --target "$SITE" "$ROOT"/.whl/*.whl
  fi
  local icd=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
  [[ -f $icd && -z ${VK_DRIVER_FILES:-} ]] && export VK_DRIVER_FILES=$icd
  "$PY" -c "
import sys
from lfdvr.backends import webgpu
a = webgpu.choose_adapter('hardware')
print('\n'.join(webgpu.report()))
sys.exit(0 if a is not None else 1)"
}

webgpu_stage() {
  if ! webgpu_setup >>"$LOG" 2>&1; then
    tail -n 5 "$LOG"
    log "webgpu: no hardware adapter (wgpu or the Vulkan loader missing?): skipped"
    return
  fi
  export LFDVR_WEBGPU_ADAPTER=hardware
  stage webgpu-tests 100 "$PY" -m pytest -q -p no:cacheprovider -rs --junitxml="$OUT/webgpu-tests.xml" \
    -k webgpu tests/test_parity.py tests/test_analytic.py tests/test_nonfinite.py tests/test_webgpu.py
  local backends=webgpu
  "$PY" -c "import sys; from lfdvr.backends import cuda; sys.exit(0 if cuda.available() else 1)" \
    && backends=cuda,webgpu
  for total in 1024 4096; do
    stage "webgpu-bench-$total" 90 "$PY" profiling/backend_ratios.py --backends "$backends" --size 512 \
      --views 32x32 --total "${total}x${total}" --repeats 3 --out "$OUT/backends-$total.json"
  done
  unset LFDVR_WEBGPU_ADAPTER
}

log "output in $OUT; budget ${BUDGET}s"
stage env 30 bash -c env_info
stage build 200 bash -c build
if [[ ${RC[build]} != 0 ]]; then
  log "build failed: the later stages need the package"
else
  export PYTHONPATH=$SITE${LFDVR_SKIP_BUILD:+${PYTHONPATH:+:$PYTHONPATH}}
  stage nvrtc 60 "$PY" scripts/nvrtc_check.py --jobs 8 --json "$OUT/nvrtc.json"
  # -k selects by test and file name, so CUDA cases of any test file run too; a test file
  # that needs a library this machine lacks must not stop the others.
  stage tests 150 "$PY" -m pytest -q -p no:cacheprovider -rs --continue-on-collection-errors \
    --junitxml="$OUT/tests.xml" -k "cuda or nvrtc" tests
  if "$PY" -c "import sys; from lfdvr.backends import cuda; sys.exit(0 if cuda.available() else 1)"; then
    # SIGTERM from timeout makes lfdvr bench write the runs it finished.
    stage bench 180 "$PY" -m lfdvr.cli bench --preset gpu --backend cuda --studies "$STUDIES" \
      --no-peer --no-plots --out "$OUT/bench"
    stage ncu 120 "$PY" profiling/gpu_ncu.py --size "$NCU_SIZE" --total "$NCU_TOTAL" --views 32 --brick-size 64 \
      --timeout 30 --out "$OUT/ncu.json"
  else
    log "no working CUDA device: bench and ncu skipped"
  fi
  webgpu_stage
fi

# ------------------------------------------------------------ summary, last
{
  for s in "${ORDER[@]}"; do printf '%s=%s:%s\n' "$s" "${RC[$s]}" "${SECS[$s]}"; done
} >"$OUT/.stages"
{
  "$PY" - "$OUT" <<'PYEOF'
import json, sys, xml.etree.ElementTree as ET
from pathlib import Path

out = Path(sys.argv[1])
print("\n================ lfdvr GPU check: summary ================")
print(f"results: {out}")
log = (out / "gpu-check.log").read_text(errors="replace").splitlines()
gpu = next((ln for ln in log if "NVIDIA" in ln or "H100" in ln or "H200" in ln), "?")
print(f"device: {gpu.strip()}")
print(f"{'stage':8} {'rc':>5} {'s':>5}")
for line in (out / ".stages").read_text().split():
    name, rest = line.split("=", 1)
    rc, secs = rest.split(":")
    flag = "" if rc == "0" else ("  TIMED OUT" if rc in ("124", "137") else "  FAILED" if rc != "skip" else "")
    print(f"{name:8} {rc:>5} {secs:>5}{flag}")
if (out / "tests.xml").is_file():
    root = ET.parse(out / "tests.xml").getroot()
    suite = root if root.tag == "testsuite" else root.find("testsuite")
    a = {k: int(suite.get(k, 0)) for k in ("tests", "failures", "errors", "skipped")}
    print(f"\ntests: {a['tests']} run, {a['failures']} failed, {a['errors']} errors, {a['skipped']} skipped")
    for case in suite.iter("testcase"):
        for bad in list(case.findall("failure")) + list(case.findall("error")):
            print(f"  FAIL {case.get('classname')}::{case.get('name')}: {(bad.get('message') or '')[:160]}")
    hw = [(c.get("name"), {p.get("name"): p.get("value") for p in c.iter("property")}) for c in suite.iter("testcase")]
    hw = [(n, p) for n, p in hw if "hardware_error" in p]
    if hw:
        print("hardware sampling, max |texture - software| (bound): "
              + ", ".join(f"{n.split('[')[-1].rstrip(']')} {p['hardware_error']} ({p['hardware_bound']})" for n, p in hw))
PYEOF
  # The bench's and ncu's own tables, from their files.
  [[ -f $OUT/bench/results.json ]] && "$PY" -m lfdvr.bench "$OUT/bench/results.json"
  [[ -f $OUT/ncu.json ]] && { echo; echo "ncu (hit rates only, never durations)"; "$PY" profiling/gpu_ncu.py --show "$OUT/ncu.json"; }
  for f in "$OUT"/backends-*.json; do
    [[ -f $f ]] && "$PY" -c "
import json, sys
d = json.load(open(sys.argv[1]))
a = d['args']
print(f\"\nbackends side by side: {a['size']}^3, {a['views']} views, total {a.get('total')}\")
for r in d['rows']:
    dev = r['device_render_seconds']
    print(f\"  {r['method']:8} {r['backend']:7} {r['seconds']:8.3f} s {r['ratio_to_first']:6.2f}x\"
          + (f'  device {dev:.3f} s' if dev is not None else '') + f\"  {r['device']}\")" "$f"
  done
} 2>&1 | tee "$OUT/summary.txt"
rm -f "$OUT/.stages"
