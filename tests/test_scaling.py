"""benchmarks.scaling: backend choice, memory sampling, exponents, and a level-0 run."""

import json
import mmap
import time

import numpy as np
import pytest

from benchmarks import scaling
from lowrank.linsolve import DEFAULT_BACKEND


def test_backend_follows_the_memory_estimate():
    small, large = 5_000, 5_000_000
    assert scaling.choose_backend(small, 20.0)[0] is None  # direct fits
    direct = scaling.estimate_memory_gb(large, "direct")
    krylov = scaling.estimate_memory_gb(large, "krylov")
    assert krylov < direct
    assert scaling.choose_backend(large, (krylov + direct) / 2)[0] == "krylov"
    backend, estimate = scaling.choose_backend(large, krylov / 2)
    assert backend is False and estimate == pytest.approx(krylov)
    assert scaling.choose_backend(large, 1.0, forced="pardiso")[0] == "pardiso"


def test_peak_memory_sees_a_temporary_allocation():
    with scaling.PeakMemory(interval=0.005) as memory:
        before = scaling.PeakMemory.rss_mb()
        # 40 MB of fresh pages, touched: an anonymous mapping, because a numpy array can
        # land in heap memory that is still resident from earlier tests
        block = mmap.mmap(-1, 40 * 2**20)
        block.write(b"\1" * len(block))
        during = scaling.PeakMemory.rss_mb()
        time.sleep(0.1)  # sampled every 5 ms: it must live a few intervals to be seen
        block.close()
    assert during - before > 30
    assert memory.peak_mb >= during


def _record(level, n, seconds):
    return {
        "level": level,
        "n_v": n,
        "n_p": 0,
        "backend": "pardiso",
        "stages": {name: {"seconds": t, "peak_mem_mb": 1.0} for name, t in seconds.items()},
    }


def test_exponents_are_fitted_per_stage():
    n = np.array([1e3, 2e3, 4e3, 8e3])
    records = [
        _record(k, int(nk), {"mesh": 1e-3 * nk, "lqg": 1e-6 * nk**1.5}) for k, nk in enumerate(n)
    ]
    exponents = scaling.fit_exponents(records)
    assert exponents["mesh"] == pytest.approx(1.0)
    assert exponents["lqg"] == pytest.approx(1.5)
    assert "delta" not in exponents
    text = scaling.table(records, exponents)
    assert "| exponent | | | 1.00 | 1.50 |" in text


@pytest.mark.slow
def test_level0_study_writes_json_and_png_and_a_rerun_keeps_it(tmp_path):
    out = tmp_path / "scaling.json"
    argv = ["--level", "0", "--out", str(out), "--tol", "1e-8"]
    scaling.main(argv)
    data = json.loads(out.read_text())
    (level,) = data["levels"]
    assert set(level["stages"]) == {"mesh", "assembly", "steady", "lqg", "hinf", "delta"}
    assert max(level["stages"]["lqg"]["rel_residual"]) <= 1e-8
    assert level["stages"]["delta"]["norm"] > 0
    assert out.with_suffix(".png").stat().st_size > 0
    scaling.main(argv)  # the level is in the file: nothing is recomputed
    assert json.loads(out.read_text()) == data


def test_stage_checkpoints_round_trip_and_keys(tmp_path, monkeypatch):
    monkeypatch.setenv("WAKECONTROL_CACHE", str(tmp_path))
    store = scaling.checkpoints(3, ell=8, tol=1e-10)
    assert store.get("lqg") is None and len(store) == 0
    store["lqg"] = ({"Z": [1.0, 2.0]}, {"seconds": 5.0})
    assert store["lqg"] == ({"Z": [1.0, 2.0]}, {"seconds": 5.0}) and list(store) == ["lqg"]
    assert scaling.checkpoints(3, ell=8, tol=1e-8).get("lqg") is None  # other options
    assert "lqg" in scaling.checkpoints(3, tol=1e-10, ell=8)  # the same options
    store.clear()
    assert "lqg" not in store and not store.directory.exists()


@pytest.mark.slow
def test_a_level_that_fails_late_resumes_its_riccati_stages(monkeypatch):
    options = dict(
        ell=8,
        picard=10,
        gamma_factor=1.05,
        with_gamma=False,
        backend=None,
        tol=1e-8,
        maxiter=600,
    )

    def fail(*args, **kwargs):
        raise MemoryError("delta stage killed")

    with monkeypatch.context() as patch:
        patch.setattr(scaling, "hinf_norm", fail)
        with pytest.raises(MemoryError):
            scaling.run_level(0, **options)
    store = scaling.checkpoints(0, **{**options, "backend": DEFAULT_BACKEND})
    lqg, hinf = store["lqg"][1], store["hinf"][1]
    with monkeypatch.context() as patch:
        patch.setattr(scaling, "riccati_pair", fail)  # a Riccati solve now would fail
        record = scaling.run_level(0, **options)
    assert record["stages"]["lqg"] == lqg and record["stages"]["hinf"] == hinf
    assert record["stages"]["delta"]["norm"] > 0
    assert not store.directory.exists()  # cleared once the level is done
