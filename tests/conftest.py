"""Test-session setup shared by all test modules.

- One BLAS thread, the benchmarks' default (see benchmarks/_threads.py).
- A private disk cache (``WAKECONTROL_CACHE``) for the session, so tests never read
  results cached by earlier runs or by the benchmarks, and meshes and steady states are
  built once per session.
- The level-0 cylinder wake and its steady states, built once.
"""

import os

os.environ.setdefault("MKL_NUM_THREADS", "1")  # before py-mkl-pardiso loads (static MKL)

import pytest  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

import fem  # noqa: E402


@pytest.fixture(scope="session", autouse=True)
def one_blas_thread():
    with threadpool_limits(1):
        yield


@pytest.fixture(scope="session", autouse=True)
def _session_cache(tmp_path_factory):
    old = os.environ.get("WAKECONTROL_CACHE")
    os.environ["WAKECONTROL_CACHE"] = str(tmp_path_factory.mktemp("cache"))
    yield
    if old is None:
        del os.environ["WAKECONTROL_CACHE"]
    else:
        os.environ["WAKECONTROL_CACHE"] = old


@pytest.fixture(scope="session")
def model():
    """The cylinder wake at level 0 (about 5,000 velocity unknowns), default flow."""
    return fem.cylinder_wake(0)


@pytest.fixture(scope="session")
def states(model):
    """Stokes, 10 Picard iterates and the Newton steady state of `model`."""
    return model.steady_states(picard_steps=10)
