"""`lfdvr render --distributed` under `mpirun -n 2` where the ranks run different commands
(MPMD: `mpirun -n 1 A : -n 1 B`): before rendering the ranks agree on their input, so a
difference is an error on every rank within seconds naming it, never a wrong picture or a
hang; `--stall-timeout` bounds the wait for a rank that is slow to arrive."""

import subprocess
import sys
import time

import numpy as np
import pytest
from mpi_run import MPIRUN, mpi_env, needs_mpi

pytestmark = needs_mpi

LFDVR = [sys.executable, "-m", "lfdvr.cli"]
DISAGREE = "the ranks disagree on their input before rendering"
#: Every run must end within this (the agreement itself takes well under a second).
LIMIT = 30


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("volumes")
    z, y, x = np.mgrid[0:24, 0:22, 0:20].astype(np.float32)
    base = 0.5 + 0.25 * np.sin(x / 4) * np.cos(y / 5) + 0.25 * np.sin(z / 6)
    other = 0.5 + 0.25 * np.cos(x / 3) * np.sin(y / 4) + 0.25 * np.cos(z / 5)
    arrays = {
        "base": base,
        "other": other,  # another volume of the same shape
        "half": 0.5 * base,  # the same volume, half-scaled
        "small": base[:16, :16, :16],  # another shape
    }
    for name, data in arrays.items():
        np.save(folder / f"{name}.npy", np.ascontiguousarray(data, np.float32))
    return folder


def args(folder, out, volume="base", *extra):
    return [
        "render",
        str(folder / f"{volume}.npy"),
        "--views",
        "3x2",
        "--view-size",
        "12x10",
        "--tf",
        "fire",
        "--range",
        "0",
        "1",
        "--formats",
        "npy",
        "--distributed",
        "--overwrite",
        "--out",
        str(out),
        *extra,
    ]


def mpmd(a, b, timeout=LIMIT + 15):
    """`mpirun -n 1 lfdvr A : -n 1 lfdvr B`, bounded; (run, seconds)."""
    cmd = [MPIRUN, "--oversubscribe", "-n", "1", *LFDVR, *a, ":", "-n", "1", *LFDVR, *b]
    t0 = time.monotonic()
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=mpi_env())
    return run, time.monotonic() - t0


def differing(message: str) -> list[str]:
    """The fields the message names as differing: `...rendering (a, b differ): ...`."""
    head = message.split(DISAGREE + " (", 1)[1].split("):", 1)[0]
    return head.rsplit(" differ", 1)[0].split(", ")


CASES = {
    # name: (rank 1's volume, rank 1's extra arguments, the fields that differ)
    "another volume of the same shape": ("other", [], ["data"]),
    "half-scaled data": ("half", [], ["data"]),
    "another --tf": ("base", ["--tf", "grey"], ["tf table"]),
    "another shape": ("small", [], ["shape", "camera", "data"]),
    "other --views": ("base", ["--views", "4x2"], ["views", "camera"]),
    "another --view-size": ("base", ["--view-size", "14x10"], ["view size", "camera"]),
}


@pytest.mark.parametrize("case", list(CASES))
def test_ranks_that_differ_stop_together_naming_the_difference(inputs, tmp_path, case):
    volume, extra, fields = CASES[case]
    run, seconds = mpmd(
        args(inputs, tmp_path), args(inputs, tmp_path, volume, *extra, "--stall-timeout", "300")
    )
    log = run.stdout[-3000:] + run.stderr[-3000:]
    assert run.returncode != 0 and seconds < LIMIT, log
    lines = [line for line in run.stderr.splitlines() if DISAGREE in line]
    assert len(lines) == 2, log  # both ranks, each its one error line
    assert lines[0] == lines[1] and lines[0].startswith("lfdvr: error: "), log
    assert differing(lines[0]) == fields, lines[0]
    assert "rank 0: " in lines[0] and "rank 1: " in lines[0], lines[0]
    assert "Traceback" not in run.stderr, log
    assert not list(tmp_path.glob("*.npy"))  # nothing rendered, nothing written


def test_a_different_number_of_steps_is_refused_before_the_first(tmp_path):
    # Step 0 of both is the same picture; the rank with fewer steps would leave the other
    # waiting in step 2's collectives.
    scene = ["render", "--scene", "supernova", "--size", "16", "--views", "2x2"]
    common = ["--view-size", "8x8", "--formats", "npy", "--distributed", "--out", str(tmp_path)]
    run, seconds = mpmd([*scene, *common, "--frames", "2"], [*scene, *common, "--frames", "3"])
    log = run.stdout[-3000:] + run.stderr[-3000:]
    assert run.returncode != 0 and seconds < LIMIT, log
    lines = [line for line in run.stderr.splitlines() if DISAGREE in line]
    assert len(lines) == 2 and differing(lines[0]) == ["steps"], log
    assert "rank 0: 2" in lines[0] and "rank 1: 3" in lines[0], lines[0]


def test_ranks_that_agree_render_what_one_process_renders(inputs, tmp_path):
    single = subprocess.run(
        [*LFDVR, *[a for a in args(inputs, tmp_path / "one") if a != "--distributed"]],
        capture_output=True,
        text=True,
        timeout=LIMIT,
    )
    assert single.returncode == 0, single.stderr[-3000:]
    # MPMD with the same command on both sides (the timeout differs: it is no input).
    two = args(inputs, tmp_path / "two")
    run, _ = mpmd(two, [*two, "--stall-timeout", "60"])
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert DISAGREE not in run.stderr
    np.testing.assert_allclose(
        np.load(tmp_path / "two" / "base.npy"), np.load(tmp_path / "one" / "base.npy"), atol=1e-5
    )


def test_the_stall_timeout_bounds_the_wait_for_a_slow_rank(tmp_path):
    # Rank 1 prepares a 288^3 scene (about 1.5 s on one core); rank 0's 16^3 is ready at
    # once and gives up after --stall-timeout, aborting the job with the stage it waited at.
    common = ["--views", "2x1", "--view-size", "8x8", "--formats", "npy", "--distributed"]
    common += ["--out", str(tmp_path), "--stall-timeout", "0.25"]
    scene = ["render", "--scene", "supernova", "--frames", "1"]
    run, seconds = mpmd([*scene, "--size", "16", *common], [*scene, "--size", "288", *common])
    log = run.stdout[-3000:] + run.stderr[-3000:]
    assert run.returncode != 0 and seconds < LIMIT, log
    assert "did not finish stage 'setup' within 0.25 s" in run.stderr, log
