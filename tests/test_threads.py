"""The libraries run with the caller's BLAS threads; the benchmarks set them in ``main``.

Each check runs in a fresh interpreter started with two BLAS threads (the test session
itself runs with one, tests/conftest.py).  A profile hook reads the thread count of every
loaded BLAS library at each call, so a limit set and undone inside a library call is
seen, not only one left behind.
"""

import concurrent.futures as cf
import importlib
import json
import multiprocessing
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from threadpoolctl import threadpool_info

import benchmarks
from benchmarks._threads import HELP, VARIABLES, limit_threads, limit_worker_threads

# Two threads must be distinguishable from one: OpenBLAS uses at most one per core.
pytestmark = pytest.mark.skipif(os.cpu_count() < 2, reason="needs at least two cores")

PRELUDE = """
import json, os, sys, threading

import numpy  # both BLAS libraries loaded before the starting limit
import scipy.linalg
from threadpoolctl import ThreadpoolController, threadpool_info, threadpool_limits

VARIABLES = {variables!r}
blas = ThreadpoolController().select(user_api="blas").lib_controllers
seen = set()


def watch(frame, event, arg):
    if event in ("call", "c_call"):
        seen.add(tuple(lib.get_num_threads() for lib in blas))


def start():  # the caller's setting, two threads kept for the process
    threadpool_limits(2, user_api="blas")
    return state()


def state():
    info = threadpool_info()
    counts = {{i["filepath"]: i["num_threads"] for i in info if i["user_api"] == "blas"}}
    return {{"blas": counts, "environment": {{v: os.environ.get(v) for v in VARIABLES}}}}


def report(before, after):
    print(json.dumps({{"before": before, "after": after, "seen": sorted(seen)}}))
"""

IMPORTS = """
import importlib
import pkgutil

before = start()
import benchmarks
import fem
import lowrank

for module in pkgutil.iter_modules(benchmarks.__path__):
    importlib.import_module(f"benchmarks.{module.name}")
report(before, state())
"""

LIBRARY = """
import numpy as np

import fem
import lowrank
from lowrank.gallery import mac_stokes
from fem import timestepping
from lowrank.eigs import rightmost_eigenvalues
from lowrank.hinf import dense_hinf_norm, hinf_norm
from lowrank.linsolve import available_backends
from lowrank.transfer import DescriptorSystem

before = start()
threading.setprofile(watch)
sys.setprofile(watch)
E, A, J, B, C = mac_stokes(6)
for backend in available_backends():
    pencil = lowrank.SaddlePointPencil(E, A, J, backend=backend)
    pencil.solve_shifted(-1.0, B, trans=False)
    lowrank.radi(pencil, B, C, trans=True, tol=1e-8)
pencil = lowrank.SaddlePointPencil(E, A, J)
rightmost_eigenvalues(pencil, k=3, shifts=(0.0,), return_eigenvectors=False)
hinf_norm(DescriptorSystem(pencil, B, C), rtol=1e-4)
rng = np.random.default_rng(0)
dense_hinf_norm(-3 * np.eye(8) + 0.3 * rng.standard_normal((8, 8)), B[:8], C[:, :8])
model = fem.cylinder_wake(0)
states = model.steady_states(picard_steps=1)
model.linearize(states.v_inf)
v0 = states.v_inf + timestepping.perturbation(model, size=1e-5)
timestepping.simulate(model, v0, T=0.04, dt=0.02)

sys.setprofile(None)
threading.setprofile(None)
report(before, state())
"""


def _run(script, tmp_path, env=None):
    environment = {k: v for k, v in os.environ.items() if k not in VARIABLES}
    environment["WAKECONTROL_CACHE"] = str(tmp_path)  # nothing read from earlier runs
    environment.update(env or {})
    code = textwrap.dedent(PRELUDE.format(variables=VARIABLES)) + textwrap.dedent(script)
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=environment, timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_importing_benchmarks_keeps_the_callers_threads(tmp_path):
    out = _run(IMPORTS, tmp_path)
    assert out["before"]["blas"], "no BLAS library found by threadpoolctl"
    assert set(out["before"]["blas"].values()) == {2}
    assert out["after"] == out["before"]


def test_library_keeps_the_callers_threads(tmp_path):
    out = _run(LIBRARY, tmp_path)
    assert out["before"]["blas"], "no BLAS library found by threadpoolctl"
    assert set(out["before"]["blas"].values()) == {2}
    assert out["after"] == out["before"]
    assert out["seen"] == [[2] * len(out["before"]["blas"])]


SCRIPTS = [name for name in benchmarks.SCRIPTS if name != "report"]


def _worker_info():  # in a fresh worker: load both BLAS libraries first
    import scipy.linalg  # noqa: F401

    return threadpool_info()


def _blas_threads(info=None):
    info = threadpool_info() if info is None else info
    return {i["num_threads"] for i in info if i["user_api"] == "blas"}


def test_every_script_has_the_threads_option(capsys):
    scripts = {
        path.stem
        for path in Path(benchmarks.__file__).parent.glob("*.py")
        # models generates matrices for the others; report renders docs from JSON
        if not path.stem.startswith("_") and path.stem not in ("models", "report")
    }
    assert scripts == set(SCRIPTS)
    for name in SCRIPTS:
        module = importlib.import_module(f"benchmarks.{name}")
        with pytest.raises(SystemExit) as stop:
            module.main(["--help"])
        assert stop.value.code == 0
        text = " ".join(capsys.readouterr().out.split())
        assert f"--threads N {HELP}" in text, name
        with pytest.raises(SystemExit) as stop:
            module.main(["--threads", "0"])
        assert stop.value.code == 2
        assert "--threads takes an integer >= 1, got '0'" in capsys.readouterr().err, name


def test_limit_threads_reaches_children_and_is_undone(monkeypatch):
    for name in VARIABLES:
        monkeypatch.delenv(name, raising=False)
    before = _blas_threads()
    assert before == {1}  # tests/conftest.py
    spawn = multiprocessing.get_context("spawn")
    with limit_threads(2):
        assert _blas_threads() == {2}
        assert all(os.environ[name] == "2" for name in VARIABLES)
        with cf.ProcessPoolExecutor(1, mp_context=spawn) as pool:
            assert _blas_threads(pool.submit(_worker_info).result()) == {2}
    assert _blas_threads() == before
    assert not any(name in os.environ for name in VARIABLES)
    pool = cf.ProcessPoolExecutor(
        1, mp_context=spawn, initializer=limit_worker_threads, initargs=(1,)
    )
    with pool:  # a fresh worker would start with one thread per core
        assert _blas_threads(pool.submit(_worker_info).result()) == {1}
    assert _blas_threads() == before
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="BLAS threads must be an integer >= 1"):
            with limit_threads(bad):
                pass


def test_threads_beyond_the_cores_are_refused(capsys, monkeypatch):
    from benchmarks import _threads

    many = str(_threads.cores() + 1)
    for name in SCRIPTS:
        module = importlib.import_module(f"benchmarks.{name}")
        with pytest.raises(SystemExit) as stop:
            module.main(["--threads", many])
        assert stop.value.code == 2, name
        err = capsys.readouterr().err
        assert f"--threads takes at most {_threads.cores()} (the cores of this machine" in err
    monkeypatch.delattr(_threads.os, "sched_getaffinity", raising=False)
    monkeypatch.setattr(_threads.os, "cpu_count", lambda: None)
    assert _threads.cores() == 1  # an unknown count: one core
