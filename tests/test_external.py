"""The external FEniCS cylinder-wake model (data conventions, steady states, linearization)
and the parts of the peers benchmark that run without the peers."""

import time

import numpy as np
import pytest
import scipy.sparse as sp

from benchmarks import external, peers
from benchmarks._peers import pymess_runner

NO_DATA = f"{external.DATA_FILE} not found (../shared/data or $WAKECONTROL_EXTERNAL_DATA)"


@pytest.fixture(scope="module")
def model():
    if external.data_path() is None:
        pytest.skip(NO_DATA)
    return external.load_quadratic_model()


def _blocks(M, model):
    M = sp.csr_matrix(M)
    x, y = model.xinds, model.yinds
    return M[x][:, x], M[x][:, y], M[y][:, x], M[y][:, y]


def test_file_steady_state_is_at_re_one(model):
    # The momentum residual is affine in nu; v_ss_nse solves the equations at Re = 1.
    nu = external.FILE_VISCOSITY
    assert model.relative_residual(model.v_ss_nse, model.p_ss_nse, nu) < 1e-10
    assert model.relative_residual(model.v_ss_nse, model.p_ss_nse, nu / 2) > 1e-2


def test_file_viscous_matrix_is_stiffness_times_file_viscosity(model):
    # For w = sin(pi (x - 1)) sin(pi y / 0.41) e_x on [1, 2] x [0, 0.41] (zero elsewhere,
    # away from the cylinder): w^T M w = int |w|^2 and w^T A w = FILE_VISCOSITY int |grad w|^2.
    x, y = model.coords.T
    inside = (x >= 1) & (x <= 2)
    w = np.zeros(model.n)
    w[model.xinds] = np.where(inside, np.sin(np.pi * (x - 1)) * np.sin(np.pi * y / 0.41), 0)
    area = 0.41 / 4
    assert np.isclose(w @ (model.M @ w), area, rtol=1e-2)
    stiffness = area * np.pi**2 * (1 + 1 / 0.41**2)
    assert np.isclose(w @ (model.A @ w), external.FILE_VISCOSITY * stiffness, rtol=1e-2)


def test_divergence_sign(model):
    # The stored steady states satisfy J v = +fp_div (the info string says -fp_div).
    scale = np.linalg.norm(model.fp_div)
    assert np.linalg.norm(model.J @ model.v_ss_nse - model.fp_div) < 1e-10 * scale
    assert np.linalg.norm(model.J @ model.v_ss_nse + model.fp_div) > scale


def test_roles_of_L1_L2_and_H(model):
    # L1 = (g.grad) v acts on each component alike; L2 = (v.grad) g has x-rows only
    # (the lifted inflow g points in x); H(w kron a) = (a.grad) w: second factor convects.
    xx, xy, yx, yy = _blocks(model.L1, model)
    assert abs(xx).sum() > 0 and abs(xy).sum() == 0 and abs(yx).sum() == 0
    assert abs(xx - yy).sum() <= 1e-14 * abs(xx).sum()
    xx, xy, yx, yy = _blocks(model.L2, model)
    assert abs(xx).sum() > 0 and abs(yx).sum() == 0 and abs(yy).sum() == 0
    a = np.random.default_rng(1).standard_normal(model.n)
    xx, xy, yx, yy = _blocks(model.oseen_operator(a), model)
    assert abs(xy).sum() <= 1e-14 * abs(xx).sum()
    assert abs(xx - yy).sum() <= 1e-12 * abs(xx).sum()
    w = np.random.default_rng(2).standard_normal(model.n)
    assert np.allclose(model.oseen_operator(a) @ w, model.convection(w, a))


def test_convection_jacobian_is_exact_derivative(model):
    rng = np.random.default_rng(0)
    v, w = rng.standard_normal((2, model.n))
    h = 1e-3  # central differences are exact for a quadratic, up to rounding
    fd = (model.convection(v + h * w, v + h * w) - model.convection(v - h * w, v - h * w)) / (
        2 * h
    )
    Dw = model.convection_jacobian(v) @ w
    assert np.linalg.norm(fd - Dw) <= 1e-10 * np.linalg.norm(Dw)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    path = tmp_path_factory.mktemp("cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("WAKECONTROL_CACHE", str(path))
        yield path


@pytest.fixture(scope="module")
def ext(cache):
    if external.data_path() is None:
        pytest.skip(NO_DATA)
    return external.external_model(NU)


NU = 0.02  # a fast steady state (Re = 5); nu = 1e-3 (Re = 100) is in the slow tests


def test_steady_state(model, ext):
    assert ext.ss_residual < 1e-10
    assert np.isclose(ext.ss_residual, model.relative_residual(ext.v_ss, ext.p_ss, NU))
    assert ext.info["newton_steps"] >= 1


def test_linearization_matches_finite_differences(model, ext):
    assert external.finite_difference_check(model, ext.v_ss, NU) < 1e-7
    # Our convention E w' = A w + J^T p: -A w is the derivative of the file's residual.
    w = np.random.default_rng(3).standard_normal(model.n)
    h = 1e-6
    p = np.zeros(model.n_p)
    plus, _ = model.residual(ext.v_ss + h * w, p, NU)
    minus, _ = model.residual(ext.v_ss - h * w, p, NU)
    Aw = ext.A @ w
    assert np.linalg.norm((plus - minus) / (2 * h) + Aw) < 1e-6 * np.linalg.norm(Aw)


def test_cache_roundtrip(ext, cache):
    assert ext.info["cached"] is None
    assert list(cache.rglob("*.npz"))
    again = external.external_model(NU)
    assert again.info["cached"] is not None
    for name in ("E", "A", "J"):
        assert abs(getattr(ext, name) - getattr(again, name)).max() == 0
    assert np.array_equal(ext.v_ss, again.v_ss)
    assert ext.B.shape == (ext.n, 6) and ext.C.shape == (8, ext.n)
    with pytest.raises(ValueError, match="read-only"):
        again.v_ss[0] = 1.0


def test_bad_viscosity():
    with pytest.raises(ValueError, match="positive"):
        external.steady_state(model, -1.0)
    with pytest.raises(ValueError, match="positive"):
        external.external_model(0.0)


@pytest.mark.slow
def test_rightmost_eigenvalues_stable_at_low_reynolds(ext):
    lam = external.rightmost_eigenvalues(ext.E, ext.A, ext.J, shifts=(0.5,), k=6)
    assert lam.real.max() < 0


@pytest.mark.slow
def test_unstable_at_re_100(model):
    # Uses (and fills) the user's cache: the steady state at Re = 100 is reused by others.
    ext = external.external_model(1e-3)
    assert ext.ss_residual < 1e-10
    assert model.relative_residual(ext.v_ss, ext.p_ss, 1e-3) < 1e-10
    assert external.finite_difference_check(model, ext.v_ss, 1e-3) < 1e-7
    lam = external.rightmost_eigenvalues(ext.E, ext.A, ext.J)
    unstable = lam[lam.real > 0]
    assert unstable.size >= 2 and np.all(np.abs(unstable.imag) > 0)


def test_fdm_operator_is_second_order_accurate():
    errors = []
    for n0 in (20, 40):
        A, B, C = peers.fdm_convection_diffusion(n0)
        assert A.shape == (n0 * n0, n0 * n0) and B.shape == (n0 * n0, 2)
        assert C.shape == (2, n0 * n0)
        t = np.arange(1, n0 + 1) / (n0 + 1)
        X, Y = (g.ravel() for g in np.meshgrid(t, t))
        u = np.sin(np.pi * X) * np.sin(np.pi * Y)
        exact = (
            -2 * np.pi**2 * u
            - 10 * X * np.pi * np.cos(np.pi * X) * np.sin(np.pi * Y)
            - 100 * Y * np.pi * np.sin(np.pi * X) * np.cos(np.pi * Y)
        )
        errors.append(np.abs(A @ u - exact).max())
    assert errors[1] < errors[0] / 3.5  # h^2: a factor ~4 per halving of h


def test_fdm_operator_is_stable():
    A, _, _ = peers.fdm_convection_diffusion(12)
    assert np.linalg.eigvals(A.toarray()).real.max() < 0


def test_pymess_exchange_roundtrip(tmp_path):
    rng = np.random.default_rng(4)
    M = sp.random(30, 20, density=0.2, random_state=rng, format="csr")
    arrays = {}
    peers._put_sparse(arrays, "A", M)
    np.savez(tmp_path / "x.npz", **arrays)
    with np.load(tmp_path / "x.npz") as z:
        back = pymess_runner._sparse(z, "A")
    assert back.shape == M.shape and abs(back - M).max() == 0


def test_missing_peer_is_reported(tmp_path, monkeypatch):
    monkeypatch.setenv("WAKECONTROL_PYMESS_PYTHON", str(tmp_path / "no" / "python"))
    assert peers.pymess_python() is None


def test_peer_that_runs_too_long_is_stopped(tmp_path):
    slow = tmp_path / "python"
    slow.write_text("#!/bin/sh\nsleep 30\n")
    slow.chmod(0o755)
    A, B, C = peers.fdm_convection_diffusion(4)
    start = time.perf_counter()
    row = peers.run_pymess(str(slow), kind="std", E=A, A=A, B=B, C=C, tol=1e-10, timeout=1)
    assert time.perf_counter() - start < 10
    assert not row["ok"] and row["status"] == "stopped after 1 s"
    row.pop("Z")
    table = peers.markdown_table(
        {"problems": [{"problem": "fdm", "n": 16, "m": 2, "p": 2, "rows": [row]}]}
    )
    assert "| stopped after 1 s |" in table
