"""benchmarks.peers: each problem's harness on small models, ours always, peers if installed.

pyMOR is not installed in the development venv by default: its rows are tested only
where it imports; PyM.E.S.S. lives in its own venv and is tested (slow) only when
``WAKECONTROL_PYMESS_PYTHON`` names its python.
"""

import os
import stat

import numpy as np
import pytest

from benchmarks import peers

TOL = 1e-10
SMALL = {
    "mac": lambda pymess: peers.bench_mac(tol=TOL, cells=8, pymess=pymess),
    "chain": lambda pymess: peers.bench_chain(tol=TOL, n=10, pymess=pymess),
    "index1": lambda pymess: peers.bench_index1(tol=TOL, buses=60, pymess=pymess),
}
# pyMOR's RADI divides by x^H E y = 0 on the infinite eigenvalues of the unreduced DAE
PYMOR_DAE_WARNING = "ignore:divide by zero encountered in scalar divide:RuntimeWarning"


@pytest.fixture
def no_pymor(monkeypatch):
    monkeypatch.setattr(peers, "have_pymor", lambda: False)


@pytest.mark.parametrize("problem", sorted(SMALL))
def test_ours_alone_with_skip_records(problem, no_pymor, capsys):
    res = SMALL[problem](None)
    row, tighter = res["rows"]
    assert row["solver"] == "wakecontrol radi"
    assert row["rel_residual"] <= TOL * 10, row
    assert row["rank"] > 0 and row["cpu_seconds"] > 0
    assert tighter["solver"] == f"wakecontrol radi, tol {TOL / peers.TIGHTER:.0e}"
    assert tighter["rel_residual"] <= TOL / peers.TIGHTER * 10, tighter
    skipped = {skip["peer"] for skip in res["skipped"]}
    assert {"pyMOR", "PyM.E.S.S."} <= skipped
    out = capsys.readouterr().out
    assert f"{problem}: pyMOR not installed" in out and "skipped" in out
    table = peers.markdown_table({"problems": [res]})
    assert "| wakecontrol radi |" in table and "not run: not installed" in table


def test_index1_says_why_no_kron_reduction(no_pymor):
    res = SMALL["index1"](None)
    reasons = {skip["peer"]: skip["reason"] for skip in res["skipped"]}
    assert "dense" in reasons["pyMOR (Kron-reduced ODE)"]


@pytest.mark.filterwarnings(PYMOR_DAE_WARNING)
@pytest.mark.parametrize("problem", sorted(SMALL))
def test_pymor_solves_the_same_equation(problem):
    pytest.importorskip("pymor")
    res = SMALL[problem](None)
    ours, _, pymor = res["rows"]
    assert pymor["solver"].startswith("pyMOR 2026.1 RADIRiccatiSolver")
    # recomputed by our residual on our pencil: the projection of C^T (mac), the first-order
    # form (chain) and the unreduced DAE (index1) gave pyMOR the same equation, which
    # another equation's solution would miss by far more than 1e-6.  How close pyMOR
    # gets is its own: on the chain (n = 10) its RADI met 1e-10 where the peers were
    # recorded, and stopped at 3.1e-9 after its 500 steps with NumPy 2.4.6 and SciPy
    # 1.17.1 (pyMOR 2026.1.0 and 2026.1.1 alike)
    assert pymor["rel_residual"] <= 1e-6, pymor
    assert ours["rel_residual"] <= TOL * 10, ours


def test_unreduced_blocks():
    import scipy.sparse as sp

    rng = np.random.default_rng(0)
    A11, A12, A21, A22 = (
        sp.csr_matrix(rng.standard_normal(s)) for s in ((3, 3), (3, 2), (2, 3), (2, 2))
    )
    E11 = sp.identity(3)
    B, C = rng.standard_normal((3, 2)), rng.standard_normal((1, 3))
    A, E, Bu, Cu = peers._unreduced([[A11, A12], [A21, A22]], E11, B, C)
    np.testing.assert_array_equal(A.toarray()[3:, :3], A21.toarray())
    np.testing.assert_array_equal(E.toarray(), np.diag([1.0, 1, 1, 0, 0]))
    np.testing.assert_array_equal(Bu, np.vstack([B, np.zeros((2, 2))]))
    np.testing.assert_array_equal(Cu, np.hstack([C, np.zeros((1, 2))]))


def _bt_small():
    return peers.bench_bt(n0=12, cells=8, chain_n=4, order=4, gramian_tol=1e-12)


def test_bt_ours_meets_its_bound(no_pymor):
    for res in _bt_small():
        checked, unchecked = res["rows"]
        assert unchecked["solver"] == "wakecontrol balanced_truncation (check_stability=False)"
        for row in (checked, unchecked):
            assert row["order"] == 4
            assert row["hinf_converged"], row
            assert 0 < row["hinf_error"] <= row["bound"] * (1 + 1e-6), (res["model"], row)
        # the stability test changes the cost, not the reduced model
        assert unchecked["bound"] == checked["bound"]
        assert unchecked["hinf_error"] == pytest.approx(checked["hinf_error"], rel=1e-6)
        assert res["skipped"] == [{"peer": "pyMOR", "reason": peers.NOT_INSTALLED}]


def test_bt_pymor_same_reduced_model():
    pytest.importorskip("pymor")
    for res in _bt_small():
        ours, _, pymor = res["rows"]
        assert pymor["order"] == ours["order"] == 4
        # the same square-root method on Gramians to 1e-12: the same bound and error
        assert pymor["bound"] == pytest.approx(ours["bound"], rel=1e-5), res["model"]
        assert pymor["hinf_error"] == pytest.approx(ours["hinf_error"], rel=1e-5), res["model"]
        assert pymor["hinf_error"] <= pymor["bound"] * (1 + 1e-6)


def test_best_peer_table_leaves_out_unconverged_peers(no_pymor):
    res = SMALL["mac"](None)
    ours = res["rows"][0]
    peer = {**ours, "solver": "peer", "cpu_seconds": 2 * ours["cpu_seconds"]}
    res["rows"].append(peer)
    table = peers.best_peer_table({"problems": [res]})
    assert "| mac | wakecontrol radi |" in table and "| 2.00 |" in table
    peer["converged"] = False
    assert "| mac |" not in peers.best_peer_table({"problems": [res]})
    assert "not converged by its own test" in peers.markdown_table({"problems": [res]})


def test_problem_table_is_the_cli_choice():
    with pytest.raises(SystemExit):
        peers.main(["--problems", "nonsense"])
    assert set(peers.PROBLEMS) == {"external", "fdm", "mac", "chain", "index1", "bt", "small"}


def test_run_pymess_refuses_unknown_kind():
    with pytest.raises(ValueError, match="kind must be one of"):
        peers.run_pymess("python", "dae3", {}, np.zeros((2, 1)), np.zeros((1, 2)), tol=TOL)


def _script(path, code):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"#!/bin/sh\n{code}\n")
    path.chmod(path.stat().st_mode | stat.S_IEXEC)
    return path


def test_python310_skips_a_shim_that_does_not_run(tmp_path, monkeypatch):
    # a pyenv shim is on PATH whether or not 3.10 is selected, and then exits with 127
    works = _script(tmp_path / ".pyenv/versions/3.10.9/bin/python", "exit 0")
    _script(tmp_path / "shims/python3.10", "exit 127")
    monkeypatch.setattr(peers.Path, "home", lambda: tmp_path)
    monkeypatch.setenv("PATH", str(tmp_path / "shims"))
    assert peers._python310() == str(works)
    monkeypatch.setattr(peers.Path, "home", lambda: tmp_path / "nowhere")
    assert peers._python310() is None


@pytest.mark.slow
@pytest.mark.parametrize("problem", sorted(SMALL))
def test_pymess_rows(problem, no_pymor):
    if not os.environ.get("WAKECONTROL_PYMESS_PYTHON"):
        pytest.skip("WAKECONTROL_PYMESS_PYTHON (the pymess venv's python) is not set")
    pymess = peers.pymess_python()
    assert pymess is not None, "WAKECONTROL_PYMESS_PYTHON does not import pymess"
    sizes = {"mac": 12, "chain": 40, "index1": 300}
    build = {
        "mac": lambda: peers.bench_mac(tol=TOL, cells=sizes["mac"], pymess=pymess),
        "chain": lambda: peers.bench_chain(tol=TOL, n=sizes["chain"], pymess=pymess),
        "index1": lambda: peers.bench_index1(tol=TOL, buses=sizes["index1"], pymess=pymess),
    }
    *ours, row = build[problem]()["rows"]
    assert row["solver"].startswith("PyM.E.S.S. 1.0 lrnm"), row
    assert row["ok"], row.get("message")
    assert row["rank"] > 0
    if row["converged"]:  # its own 2-norm test met: ours then agrees to a few digits
        assert row["rel_residual"] <= 1e-6, row


@pytest.fixture
def fake_pymess(tmp_path, monkeypatch):
    """A PyM.E.S.S. python that records its arguments; no problem is solved."""
    calls = tmp_path / "calls"
    python = _script(tmp_path / "venv/bin/python", f'echo "$@" >> {calls}')
    monkeypatch.setenv("WAKECONTROL_PYMESS_PYTHON", str(python))
    monkeypatch.setattr(peers, "have_pymor", lambda: False)
    monkeypatch.setattr(peers, "_warm_up", lambda: None)
    seen = []
    monkeypatch.setitem(peers.PROBLEMS, "small", lambda args: seen.append(args.pymess) or [])
    return python, calls, seen


def test_pymess_python_runs_only_when_requested(fake_pymess, tmp_path, capsys):
    python, calls, seen = fake_pymess
    argv = ["--problems", "small", "--out", str(tmp_path / "peers.json")]
    peers.main(argv)
    assert not calls.exists() and seen == [None]
    assert f"PyM.E.S.S.: {peers.NOT_REQUESTED}" in capsys.readouterr().out
    peers.main([*argv, "--pymess"])
    assert calls.read_text() == "-c import pymess\n" and seen == [None, str(python)]
    out = capsys.readouterr().out
    assert f"PyM.E.S.S.: running {python} -c 'import pymess'" in out
    assert f"PyM.E.S.S.: {python};" in out


def test_pymess_requested_but_missing_is_a_usage_error(fake_pymess, tmp_path, capsys):
    python, calls, seen = fake_pymess
    python.write_text("#!/bin/sh\nexit 1\n")  # pymess does not import
    with pytest.raises(SystemExit) as stop:
        peers.main(["--problems", "small", "--pymess", "--out", str(tmp_path / "peers.json")])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert f"--pymess: no python that imports pymess at {python}; create it with --setup" in err
    assert seen == [] and not (tmp_path / "peers.json").exists()
