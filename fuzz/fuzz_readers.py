"""Coverage-guided fuzzing of every single-file reader (atheris, libFuzzer's engine).

    python fuzz/fuzz_readers.py -max_total_time=600 -rss_limit_mb=2048 fuzz/corpus/readers

The first byte of an input picks the format; the rest is the file. Seeds are the valid
small files of tests/io/fuzz_corpus.py (written into the corpus folder on the first run).
The only acceptable outcomes are a clean read or lfdvr.io.ReadError: any other
exception is a finding, and libFuzzer stops with the input that caused it; a crash,
a hang (-timeout) or a memory blow-up (-rss_limit_mb) are findings too.
"""

from __future__ import annotations

import os
import sys
import tempfile
import warnings

import atheris

with atheris.instrument_imports():
    import numpy as np

    from lfdvr.io import ReadError, read_volume

    # Every reader module inside the instrumented block: they are imported lazily
    # by format otherwise, and their branches would not guide the fuzzer.
    from lfdvr.io.readers import (  # noqa: F401
        _common,
        dicom,
        hdf5,
        metaimage,
        nifti,
        npy,
        nrrd,
        tiff,
        vti,
    )

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests", "io"))

#: The formats a single file holds, by the first byte of the input.
SUFFIXES = [".nii", ".nii.gz", ".nrrd", ".mha", ".vti", ".tif", ".npy", ".npz", ".h5", ".dcm"]
WORK = tempfile.mkdtemp(prefix="lfdvr-fuzz-")


def seed_corpus(folder: str) -> None:
    """The valid seed files of the mutation corpus, each prefixed with its format's byte."""
    import fuzz_corpus

    os.makedirs(folder, exist_ok=True)
    if os.listdir(folder):
        return
    seeds = fuzz_corpus._seeds(tempfile.mkdtemp(prefix="lfdvr-seeds-"))
    for name, path in seeds.items():
        if not os.path.isfile(path):
            continue
        suffix = next(
            (s for s in sorted(SUFFIXES, key=len, reverse=True) if path.endswith(s)), None
        )
        if suffix is None:
            continue
        with open(path, "rb") as f:
            raw = f.read()
        with open(os.path.join(folder, f"seed-{name}"), "wb") as f:
            f.write(bytes([SUFFIXES.index(suffix)]) + raw)


def one_input(data: bytes) -> None:
    if len(data) < 2:
        return
    suffix = SUFFIXES[data[0] % len(SUFFIXES)]
    path = os.path.join(WORK, "input" + suffix)
    with open(path, "wb") as f:
        f.write(data[1:])
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            vol = read_volume(path)
    except ReadError:
        return
    except ImportError:
        return  # a reader whose library is not installed
    # A clean read must be a valid volume: finite geometry, the data it declares.
    assert vol.data.ndim == 3 and min(vol.data.shape) >= 2
    assert (
        np.all(np.isfinite(vol.spacing))
        and np.all(vol.spacing > 0)
        and np.all(np.isfinite(vol.origin))
    )


def main(argv) -> None:
    corpus = next((a for a in argv[1:] if not a.startswith("-")), None)
    if corpus and (os.path.isdir(corpus) or not os.path.exists(corpus)):  # not a single input
        seed_corpus(corpus)
    atheris.Setup(argv, one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    main(sys.argv)
