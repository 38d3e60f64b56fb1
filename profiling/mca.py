"""Static analysis of the CPU's hot loops with llvm-mca (Debian's `llvm` package).

    python profiling/mca.py                        # the host's core model (-mcpu=native)
    python profiling/mca.py --mcpu znver3 --avx512-mcpu icelake-server --timeline

Compiles src/core/simd_run.cpp to assembly as CMakeLists.txt builds it, with
LFDVR_MCA defined: simd_kernels.inc then marks the bodies of the listing
vector (`list_samples`: W samples tested) and of the packet step
(`sample_packet_as`, flat and shaded: W lanes take one sample each) with
llvm-mca's region comments. Each region, as the compiler laid it out
(the first copy where it was duplicated; blocks marked rare are placed
elsewhere, so the region is the common path), is analysed as a loop body of
its instruction set's core model: the AVX2 regions with --mcpu, the AVX-512
ones with --avx512-mcpu (skipped where that model has no AVX-512). Prints,
per region: instructions, simulated cycles per iteration, the block's
reciprocal throughput (the bound from execution ports alone), uops per cycle
and llvm-mca's bottleneck analysis. A simulated cycle count well above the
port bound means dependency chains; equal to it, ports.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# As CMakeLists.txt compiles the module (its -O3, -ffp-contract=off, -fno-math-errno, x86-64-v2).
FLAGS = [
    "-std=c++17", "-O3", "-DNDEBUG", "-ffp-contract=off", "-fno-math-errno", "-march=x86-64-v2",
    "-fopenmp", "-fPIC",
]  # fmt: skip


def compile_asm(cxx: str, out: str) -> None:
    src = os.path.join(ROOT, "src", "core", "simd_run.cpp")
    inc = [
        "-I" + os.path.join(ROOT, "src", "lfdvr", "kernels"),
        "-I" + os.path.join(ROOT, "src", "core"),
    ]
    subprocess.run([cxx, *FLAGS, "-DLFDVR_MCA", *inc, "-S", src, "-o", out], check=True)


def regions(asm: str) -> dict[str, str]:
    """Each marked region's first copy, as text llvm-mca reads."""
    out: dict[str, str] = {}
    lines = asm.splitlines()
    begin = re.compile(r"#\s*LLVM-MCA-BEGIN\s+(\S+)")
    for i, line in enumerate(lines):
        m = begin.search(line)
        if not m or m.group(1) in out:
            continue
        name = m.group(1)
        for j in range(i + 1, len(lines)):
            if re.search(r"#\s*LLVM-MCA-END\s+" + re.escape(name) + r"\b", lines[j]):
                body = [
                    ln
                    for ln in lines[i + 1 : j]
                    if not ln.lstrip().startswith(("#", ".loc", ".cfi"))
                ]
                out[name] = (
                    f"# LLVM-MCA-BEGIN {name}\n" + "\n".join(body) + f"\n# LLVM-MCA-END {name}\n"
                )
                break
    return out


def summary(report: str) -> dict[str, str]:
    keys = (
        "Instructions",
        "Total Cycles",
        "Total uOps",
        "uOps Per Cycle",
        "IPC",
        "Block RThroughput",
    )
    got = {}
    for k in keys:
        m = re.search(rf"^{re.escape(k)}:\s+(\S+)", report, re.M)
        if m:
            got[k] = m.group(1)
    m = re.search(r"^Iterations:\s+(\d+)", report, re.M)
    got["Iterations"] = m.group(1) if m else "100"
    return got


def bottlenecks(report: str) -> str:
    m = re.search(
        r"(Cycles with backend pressure increase.*?)(?:\n\n|Critical sequence)", report, re.S
    )
    return m.group(1).strip() if m else "(no bottleneck analysis: no backend pressure)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument(
        "--mcpu", default="native", help="core model of the AVX2 regions (default: this CPU)"
    )
    ap.add_argument(
        "--avx512-mcpu", default="icelake-server", help="core model of the AVX-512 regions"
    )
    ap.add_argument("--cxx", default=os.environ.get("CXX", "g++"))
    ap.add_argument("--mca", default=shutil.which("llvm-mca") or "llvm-mca")
    ap.add_argument("--timeline", action="store_true", help="also print llvm-mca's full report")
    ap.add_argument("--keep", help="write the assembly and regions into this folder")
    args = ap.parse_args()
    if not shutil.which(args.mca):
        sys.exit("llvm-mca not found: apt-get install llvm (Debian), or pass --mca")
    work = args.keep or tempfile.mkdtemp(prefix="lfdvr_mca_")
    os.makedirs(work, exist_ok=True)
    asm_path = os.path.join(work, "simd_run.s")
    compile_asm(args.cxx, asm_path)
    with open(asm_path) as f:
        found = regions(f.read())
    if not found:
        sys.exit("no LLVM-MCA regions in the assembly")
    version = subprocess.run([args.mca, "--version"], capture_output=True, text=True).stdout
    version = next((ln.strip() for ln in version.splitlines() if "version" in ln.lower()), "?")
    print(
        f"llvm-mca: {version}; compiler: {args.cxx}; "
        f"AVX2 model {args.mcpu}, AVX-512 model {args.avx512_mcpu}"
    )
    for name, text in found.items():
        mcpu = args.avx512_mcpu if name.startswith("avx512") else args.mcpu
        path = os.path.join(work, name + ".s")
        with open(path, "w") as f:
            f.write(text)
        cmd = [args.mca, f"-mcpu={mcpu}", "-bottleneck-analysis", path]
        if args.timeline:
            cmd.insert(2, "-timeline")
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            print(f"\n{name} ({mcpu}): llvm-mca failed: {res.stderr.strip().splitlines()[-1:]}")
            continue
        s = summary(res.stdout)
        n = int(s["Iterations"])
        per = float(s.get("Total Cycles", "nan")) / n
        instr = int(s.get("Instructions", "0")) // n
        print(
            f"\n{name} ({mcpu}): {instr} instructions, {per:.1f} cycles per iteration simulated, "
            f"port bound {s.get('Block RThroughput')} cycles, "
            f"{s.get('uOps Per Cycle')} uops/cycle, IPC {s.get('IPC')}"
        )
        print("  " + bottlenecks(res.stdout).replace("\n", "\n  "))
        if args.timeline:
            print(res.stdout)


if __name__ == "__main__":
    main()
