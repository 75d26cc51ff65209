"""Low-rank residual norms against dense residuals; shared problem builders."""

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp
from threadpoolctl import threadpool_limits

from lowrank.pencils import SaddlePointPencil, SparsePencil
from lowrank.residuals import factored_norm, lyapunov_residual, riccati_residual


@pytest.fixture(autouse=True)
def _one_blas_thread():
    # small dense kernels on a loaded 2-core machine are far faster single-threaded
    with threadpool_limits(1):
        yield


def ode_problem(n=120, *, with_E=True, unstable=0.0, m=2, p=3, seed=0):
    """Sparse non-symmetric A (convection-diffusion-like), SPD-ish E, random B, C.

    ``unstable > 0`` moves the spectrum right by that much times E (a few unstable modes).
    """
    rng = np.random.default_rng(seed)
    h = n / 10
    A = sp.diags(
        [-2 * h * np.ones(n), 1.4 * h * np.ones(n - 1), 0.6 * h * np.ones(n - 1)], [0, 1, -1]
    ) + 0.5 * sp.random(n, n, density=0.02, random_state=rng)
    if with_E:
        G = sp.random(n, n, density=0.01, random_state=rng)
        E = sp.diags(1 + rng.random(n)) + 0.1 * (G @ G.T)
    else:
        E = sp.identity(n)
    A = A - 3 * E + unstable * E
    B = rng.standard_normal((n, m))
    C = rng.standard_normal((p, n))
    pencil = SparsePencil(sp.csr_matrix(E) if with_E else None, sp.csr_matrix(A))
    return pencil, A.toarray(), E.toarray(), np.eye(n), B, C


def saddle_problem(n=90, n_p=20, *, unstable=0.0, m=2, p=3, seed=0):
    """Small Oseen-like saddle-point problem: SPD E, non-symmetric A, full-rank sparse J.

    Returns the pencil, dense A, E, an orthonormal basis Theta of ker J, B, C and J.
    """
    rng = np.random.default_rng(seed)
    h = n / 10
    K = sp.diags([2 * h * np.ones(n), -h * np.ones(n - 1), -h * np.ones(n - 1)], [0, 1, -1])
    N = sp.diags([0.4 * h * np.ones(n - 1), -0.4 * h * np.ones(n - 1)], [1, -1])
    G = sp.random(n, n, density=0.02, random_state=rng)
    E = sp.diags(1 + rng.random(n)) + 0.1 * (G @ G.T)
    A = -K - N - 1.0 * E + 0.3 * sp.random(n, n, density=0.03, random_state=rng)
    A = A + unstable * E
    J = sp.random(n_p, n, density=0.1, random_state=rng) + sp.eye(n_p, n, k=3)
    pencil = SaddlePointPencil(sp.csr_matrix(E), sp.csr_matrix(A), sp.csr_matrix(J))
    Theta = sla.null_space(J.toarray())
    B = rng.standard_normal((n, m))
    C = rng.standard_normal((p, n))
    return pencil, A.toarray(), E.toarray(), Theta, B, C, J.toarray()


def reduced(A, E, Theta, B, C):
    """Matrices of the equation on ker J in the basis Theta (identity Theta for ODEs)."""
    return Theta.T @ A @ Theta, Theta.T @ E @ Theta, Theta.T @ B, C @ Theta


def dense_care(A, E, B, C, beta, trans):
    """Dense oracle in the solver's convention (through the standard form E^-1 A)."""
    Ei = np.linalg.inv(E)
    m, p = B.shape[1], C.shape[0]
    if trans:
        Y = sla.solve_continuous_are(Ei @ A, Ei @ B, C.T @ C, np.eye(m) / beta)
        return Ei.T @ Y @ Ei
    Y = sla.solve_continuous_are((A @ Ei).T, (C @ Ei).T, B @ B.T, np.eye(p) / beta)
    return Ei @ Y @ Ei.T


def dense_lyap(A, E, B, trans):
    """Dense Lyapunov oracle: A X E^T + E X A^T + B B^T = 0 or its transpose form."""
    Ei = np.linalg.inv(E)
    if trans:
        return Ei.T @ sla.solve_continuous_lyapunov((Ei @ A).T, -B @ B.T) @ Ei
    return Ei @ sla.solve_continuous_lyapunov(A @ Ei, -B @ B.T) @ Ei.T


def dense_riccati_residual(A, E, B, C, X, beta, trans):
    if trans:
        R = A.T @ X @ E + E.T @ X @ A - beta * E.T @ X @ B @ B.T @ X @ E + C.T @ C
        return np.linalg.norm(R) / np.linalg.norm(C.T @ C)
    R = A @ X @ E.T + E @ X @ A.T - beta * E @ X @ C.T @ C @ X @ E.T + B @ B.T
    return np.linalg.norm(R) / np.linalg.norm(B @ B.T)


def lift(Theta, Xr):
    return Theta @ Xr @ Theta.T


def rel_err(X, Y):
    return np.linalg.norm(X - Y) / np.linalg.norm(Y)


@pytest.mark.parametrize("trans", [False, True])
@pytest.mark.parametrize("with_E", [False, True])
def test_lyapunov_residual_matches_dense(trans, with_E):
    pencil, A, E, _, B, _ = ode_problem(60, with_E=with_E)
    Z = np.random.default_rng(1).standard_normal((60, 7))
    X = Z @ Z.T
    if trans:
        R = A.T @ X @ E + E.T @ X @ A + B @ B.T
    else:
        R = A @ X @ E.T + E @ X @ A.T + B @ B.T
    expected = np.linalg.norm(R) / np.linalg.norm(B @ B.T)
    assert lyapunov_residual(pencil, Z, B, trans=trans) == pytest.approx(expected, rel=1e-10)
    expected2 = np.max(np.abs(np.linalg.eigvalsh(R)))
    got2 = lyapunov_residual(pencil, Z, B, trans=trans, ord=2, relative=False)
    assert got2 == pytest.approx(expected2, rel=1e-10)


@pytest.mark.parametrize("trans", [False, True])
@pytest.mark.parametrize("beta", [1.0, 0.4])
def test_riccati_residual_matches_dense(trans, beta):
    pencil, A, E, _, B, C = ode_problem(60, m=3, p=1)
    Z = np.random.default_rng(2).standard_normal((60, 5))
    expected = dense_riccati_residual(A, E, B, C, Z @ Z.T, beta, trans)
    got = riccati_residual(pencil, Z, B, C, beta=beta, trans=trans)
    assert got == pytest.approx(expected, rel=1e-10)


@pytest.mark.parametrize("trans", [False, True])
def test_saddle_point_residual_is_projected(trans):
    pencil, A, E, Theta, B, C, _ = saddle_problem(50, 10)
    Zr = np.random.default_rng(3).standard_normal((Theta.shape[1], 4))
    Z = Theta @ Zr
    X = Z @ Z.T
    Jm = pencil.J.toarray()
    Einv_Jt = np.linalg.solve(E, Jm.T)
    Pi = np.eye(len(E)) - Einv_Jt @ np.linalg.solve(Jm @ Einv_Jt, Jm)
    if trans:
        R = A.T @ X @ E + E.T @ X @ A - 0.7 * E.T @ X @ B @ B.T @ X @ E + C.T @ C
        const = C.T @ C
    else:
        R = A @ X @ E.T + E @ X @ A.T - 0.7 * E @ X @ C.T @ C @ X @ E.T + B @ B.T
        const = B @ B.T
    expected = np.linalg.norm(Pi.T @ R @ Pi) / np.linalg.norm(Pi.T @ const @ Pi)
    got = riccati_residual(pencil, Z, B, C, beta=0.7, trans=trans)
    assert got == pytest.approx(expected, rel=1e-8)


def test_factored_norm_and_bad_ord():
    rng = np.random.default_rng(4)
    U = rng.standard_normal((40, 6))
    M = rng.standard_normal((6, 6))
    M = M + M.T
    assert factored_norm(U, M) == pytest.approx(np.linalg.norm(U @ M @ U.T), rel=1e-12)
    assert factored_norm(U, M, ord=2) == pytest.approx(np.linalg.norm(U @ M @ U.T, 2), rel=1e-12)
    with pytest.raises(ValueError, match="ord"):
        factored_norm(U, M, ord=1)


def _residual_problem():
    pencil, _, _, _, B, C = ode_problem(60, m=3, p=2)
    Z = np.random.default_rng(5).standard_normal((60, 5))
    return pencil, Z, B, C


@pytest.mark.parametrize(
    ("name", "bad", "message"),
    [
        ("B", lambda B: B.T, r"B has shape \(3, 60\), expected \(60, m\)"),
        ("B", lambda B: B.ravel(), r"B has shape \(180,\), expected \(60, m\)"),
        ("B", lambda B: B[:-1], r"B has shape \(59, 3\), expected \(60, m\)"),
        ("C", lambda C: C.T, r"C has shape \(60, 2\), expected \(p, 60\)"),
        ("C", lambda C: C.ravel(), r"C has shape \(120,\), expected \(p, 60\)"),
        ("Z", lambda Z: Z.T, r"Z has shape \(5, 60\), expected \(60, r\)"),
        ("Z", lambda Z: Z.ravel(), r"Z has shape \(300,\), expected \(60, r\)"),
        ("Z", lambda Z: Z[..., None], r"Z has shape \(60, 5, 1\), expected \(60, r\)"),
    ],
)
def test_riccati_residual_refuses_factors_of_the_wrong_shape(name, bad, message):
    # a reshape turned each of these into a plausible residual instead of an error
    pencil, Z, B, C = _residual_problem()
    args = {"Z": Z, "B": B, "C": C}
    args[name] = bad(args[name])
    with pytest.raises(ValueError, match=message):
        riccati_residual(pencil, args["Z"], args["B"], args["C"])


def test_lyapunov_residual_refuses_factors_of_the_wrong_shape():
    pencil, Z, B, _ = _residual_problem()
    with pytest.raises(ValueError, match=r"B has shape \(3, 60\), expected \(60, m\)"):
        lyapunov_residual(pencil, Z, B.T)
    with pytest.raises(ValueError, match=r"Z has shape \(5, 60\), expected \(60, r\)"):
        lyapunov_residual(pencil, Z.T, B)


def test_one_dimensional_b_and_c_are_one_column_and_one_row():
    pencil, Z, B, C = _residual_problem()
    assert riccati_residual(pencil, Z, B[:, 0], C[0]) == riccati_residual(
        pencil, Z, B[:, :1], C[:1]
    )
    assert lyapunov_residual(pencil, Z, B[:, 0]) == lyapunov_residual(pencil, Z, B[:, :1])


@pytest.mark.parametrize("name", ["Z", "B", "C"])
@pytest.mark.parametrize("kind", ["complex", "nan", "inf"])
def test_riccati_residual_refuses_complex_and_non_finite_factors(name, kind):
    # a complex Z lost its imaginary part with only a ComplexWarning
    pencil, Z, B, C = _residual_problem()
    args = {"Z": Z, "B": B, "C": C}
    bad = args[name].astype(complex if kind == "complex" else float)
    bad[0, 0] = {"complex": 1j, "nan": np.nan, "inf": np.inf}[kind]
    args[name] = bad
    message = "must be real" if kind == "complex" else "non-finite"
    with pytest.raises(ValueError, match=f"{name} .*{message}"):
        riccati_residual(pencil, args["Z"], args["B"], args["C"])


@pytest.mark.parametrize("beta", [-0.5, 1.5, np.nan, np.inf, "1"])
def test_riccati_residual_refuses_beta_outside_0_1(beta):
    pencil, Z, B, C = _residual_problem()
    with pytest.raises(ValueError, match=r"beta must .*\[0, 1\]"):
        riccati_residual(pencil, Z, B, C, beta=beta)


@pytest.mark.parametrize("ord", [1, "2", None, True])
def test_residuals_refuse_an_unknown_norm(ord):
    pencil, Z, B, C = _residual_problem()
    with pytest.raises(ValueError, match="ord must be 'fro' or 2"):
        riccati_residual(pencil, Z, B, C, ord=ord)
    with pytest.raises(ValueError, match="ord must be 'fro' or 2"):
        lyapunov_residual(pencil, Z[:, :0], B, ord=ord)
    with pytest.raises(ValueError, match="ord must be 'fro' or 2"):
        factored_norm(Z[:, :0], np.zeros((0, 0)), ord=ord)  # was 0.0 for an empty factor


def test_relative_residual_of_a_zero_constant_term_is_refused():
    pencil, Z, B, C = _residual_problem()
    with pytest.raises(ValueError, match="constant term is zero"):
        lyapunov_residual(pencil, Z, np.zeros_like(B))
    assert lyapunov_residual(pencil, Z, np.zeros_like(B), relative=False) > 0
