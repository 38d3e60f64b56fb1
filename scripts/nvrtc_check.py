#!/usr/bin/env python3
"""CI check: every CUDA kernel variant compiles with NVRTC, no GPU needed.

    python scripts/nvrtc_check.py                 # sm_80 and sm_90 cubins, all 24 variants
    python scripts/nvrtc_check.py --arch sm_90 --ptx --json out.json

Compiles src/lfdvr/kernels/cuda_entry.cu with exactly the options the CUDA
backend uses at run time (lfdvr.backends.cuda_compile), for every variant
(sample type x shading x software/texture sampling) and architecture, using
libnvrtc from the nvidia-cuda-nvrtc-cu12 wheel through ctypes. Cubins go
through ptxas, whose report gives registers, spills and stack per kernel.
Prints a table; exits 1 if any compile fails (printing NVRTC's log), 2 if
NVRTC cannot be found.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import importlib.util
import json
import os
import sys
import time
from pathlib import Path


def _load_cuda_compile():
    """lfdvr/backends/cuda_compile.py by path: it needs only numpy, not the compiled core,
    so the check runs from a bare checkout too."""
    path = Path(__file__).resolve().parent.parent / "src" / "lfdvr" / "backends" / "cuda_compile.py"
    spec = importlib.util.spec_from_file_location("lfdvr_cuda_compile", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


cc = _load_cuda_compile()

SHORT = {
    "lfdvr_naive": "naive",
    "lfdvr_octree": "octree",
    "lfdvr_bricked": "bricked",
    "lfdvr_composite": "composite",
}


def compile_one(nvrtc, dtype, shading, texture, arch, cubin):
    defines = cc.variant_defines(dtype, shading, texture)
    t0 = time.perf_counter()
    try:
        binary, log = cc.compile_variant(nvrtc, defines, arch, cubin, verbose=True)
        error = None
    except cc.NvrtcError as exc:
        binary, log, error = b"", exc.log, str(exc).splitlines()[0]
    row = {
        "dtype": dtype,
        "shading": shading,
        "sampling": "texture" if texture else "software",
        "arch": arch,
        "output": "cubin" if cubin else "ptx",
        "seconds": time.perf_counter() - t0,
        "bytes": len(binary),
        "ok": error is None,
        "error": error,
        "log": log,
        "kernels": cc.parse_resources(log),
    }
    warnings = [ln for ln in log.splitlines() if "warning" in ln.lower()]
    row["warnings"] = warnings
    return row


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--arch", action="append", help="sm_XX (repeatable; default sm_80 and sm_90)")
    p.add_argument(
        "--ptx", action="store_true", help="PTX only (faster; no ptxas, no register report)"
    )
    p.add_argument(
        "--jobs", type=int, default=min(2, os.cpu_count() or 1), help="parallel compiles"
    )
    p.add_argument("--json", help="write every result (logs included) to this file")
    args = p.parse_args(argv)
    archs = args.arch or ["sm_80", "sm_90"]
    try:
        nvrtc = cc.Nvrtc()
    except OSError as exc:
        print(f"nvrtc_check: {exc}", file=sys.stderr)
        return 2
    major, minor = nvrtc.version()
    print(f"NVRTC {major:d}.{minor:d} ({nvrtc.path}); kernel sources {cc.source_hash()}")
    supported = nvrtc.supported_archs()
    for a in archs:
        if int(a.split("_")[-1]) not in supported:
            print(
                f"nvrtc_check: this NVRTC cannot target {a} (supports {supported})", file=sys.stderr
            )
            return 2
    jobs = [(d, s, t, a, not args.ptx) for a in archs for (d, s, t) in cc.all_variants()]
    t0 = time.perf_counter()
    with cf.ThreadPoolExecutor(max(1, args.jobs)) as pool:  # ctypes releases the GIL in NVRTC
        rows = list(pool.map(lambda j: compile_one(nvrtc, *j), jobs))
    wall = time.perf_counter() - t0

    head = f"{'arch':6} {'dtype':8} {'shade':5} {'sampling':8} {'s':>5}  "
    head += "  ".join(f"{SHORT[k]:>13}" for k in cc.KERNELS)
    print(head + "\n" + "-" * len(head))
    for r in rows:
        cells = []
        for k in cc.KERNELS:
            res = r["kernels"].get(k)
            if not r["ok"]:
                cells.append(f"{'FAIL':>13}")
            elif res is None:
                cells.append(f"{'ok':>13}")
            else:
                spill = res["spill_stores"] + res["spill_loads"]
                cells.append(
                    f"{res['registers']:>4} reg {('spill ' + str(spill)) if spill else '':>5}"
                )
        print(
            f"{r['arch']:6} {r['dtype']:8} {'on' if r['shading'] else 'off':5} {r['sampling']:8} "
            f"{r['seconds']:5.2f}  " + "  ".join(cells)
        )
    failed = [r for r in rows if not r["ok"]]
    missing = [
        r
        for r in rows
        if r["ok"] and r["output"] == "cubin" and set(r["kernels"]) != set(cc.KERNELS)
    ]
    warned = [r for r in rows if r["warnings"]]
    for r in failed:
        print(
            f"\nFAILED {r['arch']} {r['dtype']} shading={r['shading']} {r['sampling']}: "
            f"{r['error']}\n{r['log']}",
            file=sys.stderr,
        )
    for r in missing:
        print(
            f"\nMISSING KERNELS {r['arch']} {r['dtype']} {r['sampling']}: "
            f"got {sorted(r['kernels'])}",
            file=sys.stderr,
        )
    for r in warned[:3]:
        print(
            f"\nwarnings ({r['arch']} {r['dtype']} {r['sampling']}):\n" + "\n".join(r["warnings"])
        )
    if args.json:
        Path(args.json).write_text(
            json.dumps({"nvrtc": nvrtc.version(), "wall_seconds": wall, "results": rows}, indent=1)
        )
    print(
        f"\n{len(rows) - len(failed)}/{len(rows)} compiled in {wall:.1f} s "
        f"({args.jobs} job{'s' if args.jobs > 1 else ''}); {len(warned)} with warnings"
    )
    return 1 if failed or missing else 0


if __name__ == "__main__":
    sys.exit(main())
