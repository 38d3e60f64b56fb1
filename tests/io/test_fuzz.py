"""Fuzz corpus: a few hundred mutated files across every reader, read in subprocesses under
a 2 GiB address-space limit and a timeout. Only a clean read or a ReadError naming the
file is allowed: no crash, hang, out-of-memory or other exception."""

import json
import os
import subprocess
import sys

import pytest

for lib in ("nibabel", "nrrd", "h5py", "zarr", "tifffile", "pydicom"):
    pytest.importorskip(lib)

import fuzz_corpus  # noqa: E402

LIMIT_MB = 2048
BATCHES = 2
TIMEOUT_S = 120


def run_batch(paths):
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", PYTHONWARNINGS="ignore")
    script = os.path.join(os.path.dirname(__file__), "fuzz_corpus.py")
    try:
        proc = subprocess.run(
            [sys.executable, script, str(LIMIT_MB), *paths],
            env=env,
            capture_output=True,
            text=True,
            timeout=TIMEOUT_S,
        )
        out, rc = proc.stdout, proc.returncode
    except subprocess.TimeoutExpired as e:
        out = e.stdout.decode() if isinstance(e.stdout, bytes) else (e.stdout or "")
        rc = "timeout"
    records = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    done = [r for r in records if r["outcome"] != "start"]
    if len(done) < len(paths):  # a crash or hang: the last started file is the culprit
        started = [r["path"] for r in records if r["outcome"] == "start"]
        culprit = started[-1] if started else paths[0]
        done.append({"path": culprit, "outcome": f"died (rc={rc})", "message": proc_err(out)})
    return done


def proc_err(out):
    return out[-500:]


def test_fuzz_corpus_only_read_errors(tmp_path):
    paths = fuzz_corpus.build(str(tmp_path))
    assert len(paths) >= 300
    results = []
    for b in range(BATCHES):
        results += run_batch(paths[b::BATCHES])
    bad = [r for r in results if r["outcome"] not in ("ok", "ReadError")]
    unnamed = [
        r
        for r in results
        if r["outcome"] == "ReadError" and os.path.basename(r["path"]) not in r["message"]
    ]
    counts = {}
    for r in results:
        counts[r["outcome"]] = counts.get(r["outcome"], 0) + 1
    print(f"fuzz corpus: {len(paths)} mutants, outcomes {counts}")
    assert not bad, "\n\n".join(f"{r['path']}: {r['outcome']}\n{r['message']}" for r in bad[:5])
    assert not unnamed, "\n".join(f"{r['path']}: {r['message']}" for r in unnamed[:5])
    assert len(results) == len(paths)
