"""The distributed render under `mpirun -n 2` and `-n 3 --oversubscribe`: each case runs
mpi_checks.py on every rank, with a timeout, and must print OK."""

import subprocess
import sys
from pathlib import Path

import pytest
from mpi_run import MPIRUN, mpi_env, needs_mpi

HERE = Path(__file__).parent

pytestmark = needs_mpi


def mpirun(n, case, timeout=120):
    env = mpi_env()
    cmd = [
        MPIRUN,
        "-n",
        str(n),
        "--oversubscribe",
        sys.executable,
        str(HERE / "mpi_checks.py"),
        case,
    ]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env, cwd=HERE)


@pytest.mark.parametrize("n", [2, 3])
@pytest.mark.parametrize("case", ["sort_last", "insitu", "stream", "error", "agreement"])
def test_case(n, case):
    run = mpirun(n, case)
    assert run.returncode == 0 and f"OK {case}" in run.stdout, (
        run.stdout[-3000:] + run.stderr[-3000:]
    )


def test_a_stalled_rank_aborts_the_job_in_bounded_time():
    run = mpirun(
        2, "stall", timeout=60
    )  # the stalled rank sleeps 120 s: only the abort ends it sooner
    assert run.returncode != 0
    assert "did not finish stage" in run.stderr, run.stderr[-3000:]


def test_the_command_line_writes_what_a_single_process_writes(tmp_path):
    # `mpirun -n 2 lfdvr render ... --distributed`: rank 0 writes the same files, the same light
    # field to the compositing tolerance, as `lfdvr render` without MPI.
    import numpy as np

    args = [
        "render",
        "--scene",
        "supernova",
        "--size",
        "24",
        "--frames",
        "2",
        "--views",
        "4x3",
        "--view-size",
        "12x10",
        "--formats",
        "npy,grid",
        "--shading",
    ]
    single = subprocess.run(
        [sys.executable, "-m", "lfdvr.cli", *args, "--out", str(tmp_path / "one")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert single.returncode == 0, single.stderr
    env = mpi_env()
    run = subprocess.run(
        [
            MPIRUN,
            "-n",
            "2",
            "--oversubscribe",
            sys.executable,
            "-m",
            "lfdvr.cli",
            *args,
            "--out",
            str(tmp_path / "two"),
            "--distributed",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert run.stdout.count("rendered 2 step(s)") == 1  # rank 0 alone reports
    one = sorted(p.name for p in (tmp_path / "one").iterdir())
    assert one == sorted(p.name for p in (tmp_path / "two").iterdir()) and len(one) == 4
    for name in one:
        if name.endswith(".npy"):
            np.testing.assert_allclose(
                np.load(tmp_path / "two" / name), np.load(tmp_path / "one" / name), atol=1e-5
            )


def test_the_command_line_refuses_distributed_options_it_cannot_honour(tmp_path):
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "lfdvr.cli",
            "render",
            "--scene",
            "supernova",
            "--size",
            "16",
            "--method",
            "octree",
            "--distributed",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 2 and "--distributed renders with the bricked renderer" in run.stderr
