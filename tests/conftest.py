import os
import signal

import backends
import numpy as np
import pytest
from hypothesis import HealthCheck, settings

import lfdvr
from lfdvr import _core

# CI runs a fixed, derandomised set of examples; `HYPOTHESIS_PROFILE=dev` explores more.
settings.register_profile(
    "ci",
    derandomize=True,
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.register_profile(
    "dev",
    max_examples=400,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

# A shell starts a background job (`cmd &`, nohup) with Ctrl-C ignored, and
# the servers and streams that the tests stop with SIGINT would inherit it:
# Ctrl-C is Python's own here, as in a terminal.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


@pytest.fixture
def bridge_url(monkeypatch):
    """A Looking Glass Bridge stand-in on loopback (test_bridge.StandIn), as lfdvr's Bridge URL."""
    from test_bridge import serve_stand_in

    url, stop = serve_stand_in()
    monkeypatch.setenv("LFDVR_BRIDGE_URL", url)
    yield url
    stop()


# ------------------------------------------------------------- test variants
@pytest.fixture(scope="session")
def emulator_builds(tmp_path_factory):
    """Emulator builds of the CUDA kernels, one per (dtype, shading), shared by the session."""
    import cuda_emu

    if cuda_emu.compiler() is None:
        return None  # the emulated backend is skipped (backends.skip_reason)
    return cuda_emu.Builds(tmp_path_factory.mktemp("cuda-emu"))


@pytest.fixture(scope="session", params=backends.BACKENDS)
def backend(request, emulator_builds):
    """Each backend in turn (tests/backends.py); one that cannot run here is skipped."""
    return backends.under_test(request.param, emulator_builds)


@pytest.fixture(scope="module", params=_core.simd_isas())
def isa(request):
    """Each SIMD instruction set this CPU has ("none": the scalar loops), restored afterwards."""
    before = lfdvr.simd_isa()
    lfdvr.set_simd(request.param)
    yield request.param
    lfdvr.set_simd(before)
