"""Failing together: after each stage every rank agrees whether any rank raised.

A rank that raises inside a stage still reaches the stage's end, where all
ranks reduce an error flag (non-blocking, polled against a deadline). If any
rank failed, each one raises the same `DistributedError`, naming the ranks
and their errors, so that every process exits with a clear message instead of
the others waiting forever in the next collective. A rank that does not
reach the agreement within `timeout` seconds (stuck, or killed) makes the
waiting ranks abort the whole job (`MPI_Abort`) after saying why.
"""

from __future__ import annotations

import contextlib
import sys
import time
import traceback

import numpy as np


class DistributedError(RuntimeError):
    """A stage of a distributed render failed on at least one rank (raised on every rank)."""


def _mpi():
    try:
        from mpi4py import MPI
    except ImportError as e:  # pragma: no cover - the message is the point
        raise ImportError(
            "lfdvr's distributed rendering needs mpi4py: pip install 'lfdvr[mpi]'"
        ) from e
    return MPI


class Guard:
    """Stages of one communicator's work, each ended by an agreement on errors."""

    def __init__(self, comm, timeout: float = 300.0):
        if not timeout > 0:
            raise ValueError(f"timeout must be positive seconds, got {timeout!r}")
        self.comm, self.timeout = comm, float(timeout)

    def _wait(self, request, stage: str):
        deadline = time.monotonic() + self.timeout
        pause = 1e-4
        while not request.Test():
            if time.monotonic() > deadline:
                sys.stderr.write(
                    f"lfdvr.distributed: rank {self.comm.Get_rank()}: another rank did not "
                    f"finish stage '{stage}' within {self.timeout:g} s; aborting the job\n"
                )
                sys.stderr.flush()
                self.comm.Abort(3)
            time.sleep(pause)
            pause = min(2 * pause, 0.01)

    def agree(self, stage: str, error: BaseException | None):
        """Every rank calls this at the end of `stage` with its exception (or None); raises
        DistributedError on every rank when any rank failed."""
        MPI = _mpi()
        flag = np.array([0 if error is None else 1], np.int32)
        total = np.zeros(1, np.int32)
        self._wait(self.comm.Iallreduce(flag, total, op=MPI.SUM), stage)
        if total[0] == 0:
            return
        mine = None if error is None else f"{type(error).__name__}: {error}"
        messages = self.comm.allgather(mine)  # every rank is here: this cannot block
        failed = [f"rank {r}: {m}" for r, m in enumerate(messages) if m is not None]
        raise DistributedError(
            f"stage '{stage}' failed on {len(failed)} of {self.comm.Get_size()} "
            "ranks: " + "; ".join(failed)
        ) from error

    @contextlib.contextmanager
    def stage(self, name: str):
        """`with guard.stage("render"): ...`: the body's exception, if any, is agreed on."""
        try:
            yield
        except Exception as e:  # noqa: BLE001 - every error is reported by every rank
            if not isinstance(e, DistributedError):
                traceback.print_exc(file=sys.stderr)
            self.agree(name, e)
            raise  # pragma: no cover - agree raised
        self.agree(name, None)
