"""Balanced truncation from low-rank Gramians against dense SciPy, ODE and index 2."""

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp
from test_residuals import dense_care, dense_lyap, ode_problem, reduced, saddle_problem

from lowrank import (
    ConvergenceError,
    Index1Pencil,
    SaddlePointPencil,
    SparsePencil,
    UnstableSystemError,
    balanced_truncation,
    lqg_balanced_truncation,
)
from lowrank.bt import _chooser
from lowrank.gallery import mac_stokes, power_network
from lowrank.hinf import dense_hinf_norm, hinf_norm
from lowrank.lqgbt import coprime_factor_error
from lowrank.transfer import DescriptorSystem

EPS = np.finfo(float).eps


def dense_hsv(A, E, B, C):
    """Hankel singular values: square roots of the eigenvalues of P E^T Q E."""
    P, Q = dense_lyap(A, E, B, False), dense_lyap(A, E, C.T, True)
    lam = np.linalg.eigvals(P @ E.T @ Q @ E)
    return np.sqrt(np.sort(np.abs(lam))[::-1])


def dense_error(A, E, B, C, result):
    """||G - G_r||_Hinf of a small dense ODE (E nonsingular) by Hamiltonian level sets."""
    k = result.order
    return dense_hinf_norm(
        sla.block_diag(A, result.A),
        np.vstack([B, result.B]),
        np.hstack([C, -result.C]),
        E=sla.block_diag(E, np.eye(k)),
        rtol=1e-10,
    ).norm


def sparse_error(pencil, B, C, result):
    """||G - G_r||_Hinf by `hinf_norm` on the block-diagonal pencil of G and G_r."""
    both = pencil.block_diag(SparsePencil(None, sp.csr_matrix(result.A)))
    error = DescriptorSystem(both, np.vstack([B, result.B]), np.hstack([C, -result.C]))
    return hinf_norm(error, rtol=1e-8).norm


def check_error(error, result, model):
    """sigma_{k+1} <= ||G - G_r|| <= 2 (sigma_{k+1} + ...), both numbers in the message."""
    hsv, k = result.hsv, result.order
    message = (
        f"{model}, order {k}: ||G - G_r||_Hinf = {error:.6e}, bound {result.bound:.6e}, "
        f"sigma_(k+1) = {hsv[k]:.6e}"
    )
    assert error <= result.bound * (1 + 1e-8), message
    assert error >= hsv[k] * (1 - 1e-6), message


@pytest.mark.parametrize("with_E", [False, True])
@pytest.mark.parametrize("seed", [0, 1])
def test_hankel_singular_values_match_dense_scipy(with_E, seed):
    pencil, A, E, _, B, C = ode_problem(60, with_E=with_E, seed=seed)
    result = balanced_truncation(pencil, B, C, order=6)
    dense = dense_hsv(A, E, B, C)
    hsv = result.hsv
    assert np.all(np.diff(hsv) <= 0)
    # Errors of 1e-12 sigma_1 (gramian_tol) where the dense oracle is accurate; it resolves
    # sigma only to about sqrt(eps) sigma_1, taking square roots of eigenvalues of
    # P E^T Q E (measured: 2.6e-12 sigma_1 above 1e-4 sigma_1, 1.5e-8 sigma_1 below).
    large = dense[: hsv.size] > 1e-4 * dense[0]
    assert large.sum() >= 8
    error = np.abs(hsv - dense[: hsv.size]) / dense[0]
    assert error[large].max() <= 1e-10, error
    assert error.max() <= 3 * np.sqrt(EPS), error


@pytest.mark.parametrize("order", [3, 8])
def test_reduced_model_is_balanced_and_meets_the_bound(order):
    pencil, A, E, _, B, C = ode_problem(60, seed=2)
    result = balanced_truncation(pencil, B, C, order=order)
    assert result.A.shape == (order, order)
    assert result.B.shape == (order, 2) and result.C.shape == (3, order)
    assert result.bound == pytest.approx(2 * result.hsv[order:].sum(), rel=1e-14)
    # both reduced Gramians are diag(sigma_1..sigma_k)
    S = np.diag(result.hsv[:order])
    P_r = sla.solve_continuous_lyapunov(result.A, -result.B @ result.B.T)
    Q_r = sla.solve_continuous_lyapunov(result.A.T, -result.C.T @ result.C)
    np.testing.assert_allclose(P_r, S, rtol=0, atol=1e-8 * result.hsv[0])
    np.testing.assert_allclose(Q_r, S, rtol=0, atol=1e-8 * result.hsv[0])
    check_error(dense_error(A, E, B, C, result), result, "random ODE n = 60")


def test_tol_gives_the_smallest_order_whose_bound_is_below_it():
    pencil, A, E, _, B, C = ode_problem(60, seed=3)
    hsv = balanced_truncation(pencil, B, C, order=1).hsv
    tol = 2 * hsv[5:].sum() * 1.001  # order 5 meets it, order 4 does not
    result = balanced_truncation(pencil, B, C, tol=tol)
    assert result.order == 5
    assert result.bound <= tol < 2 * hsv[4:].sum()
    check_error(dense_error(A, E, B, C, result), result, "random ODE n = 60, tol")


@pytest.mark.parametrize("order", [4, 8])
def test_index2_saddle_point_problem_meets_the_bound(order):
    pencil, A, E, Theta, B, C, _ = saddle_problem(90, 20)
    result = balanced_truncation(pencil, B, C, order=order)
    Ar, Er, Br, Cr = reduced(A, E, Theta, B, C)
    np.testing.assert_allclose(result.hsv[:order], dense_hsv(Ar, Er, Br, Cr)[:order], rtol=1e-8)
    error = sparse_error(pencil, B, C, result)
    assert error == pytest.approx(dense_error(Ar, Er, Br, Cr, result), rel=1e-6)
    check_error(error, result, "saddle_problem(90, 20)")


@pytest.fixture(scope="module")
def mac():
    E, A, J, B, C = mac_stokes(8)
    Theta = sla.null_space(J.toarray())
    return SaddlePointPencil(E, A, J), B, C, reduced(A.toarray(), E.toarray(), Theta, B, C)


@pytest.mark.parametrize("order", [2, 6])
def test_mac_stokes_meets_the_bound_by_hinf_norm(mac, order):
    pencil, B, C, (Ar, Er, Br, Cr) = mac
    result = balanced_truncation(pencil, B, C, order=order)
    check_error(sparse_error(pencil, B, C, result), result, "MAC Stokes 8 x 8 (hinf_norm)")


@pytest.mark.slow
def test_mac_stokes_64_meets_the_bound_by_hinf_norm():
    # 8,064 velocities, 44 s: the error, 1.31e-6 at w = 0, lies between sigma_9 = 1.06e-6
    # and the bound 6.67e-6 (the dense Gramians on ker J give the same to 1e-10)
    E, A, J, B, C = mac_stokes(64)
    pencil = SaddlePointPencil(E, A, J)
    result = balanced_truncation(pencil, B, C, order=8)
    check_error(sparse_error(pencil, B, C, result), result, "MAC Stokes 64 x 64 (hinf_norm)")


@pytest.mark.parametrize("order", [2, 4, 6])
def test_mac_stokes_meets_the_bound_on_ker_j(mac, order):
    pencil, B, C, (Ar, Er, Br, Cr) = mac
    result = balanced_truncation(pencil, B, C, order=order)
    np.testing.assert_allclose(
        result.hsv[: order + 1], dense_hsv(Ar, Er, Br, Cr)[: order + 1], rtol=1e-8
    )
    check_error(dense_error(Ar, Er, Br, Cr, result), result, "MAC Stokes 8 x 8 (dense on ker J)")


def test_unstable_pencil_is_refused():
    pencil, _, _, _, B, C = ode_problem(60, unstable=4.0)
    with pytest.raises(UnstableSystemError):
        balanced_truncation(pencil, B, C, order=2)


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({}, "exactly one of order and tol"),
        ({"order": 2, "tol": 1e-3}, "exactly one of order and tol"),
        ({"order": 0}, "order must be a positive integer"),
        ({"order": 2.0}, "order must be a positive integer"),
        ({"tol": 0.0}, "tol must be a positive finite bound"),
        ({"tol": np.inf}, "tol must be a positive finite bound"),
        ({"order": 2, "gramian_tol": 1.0}, "gramian_tol must be a relative tolerance"),
    ],
)
def test_bad_options_are_refused(options, match):
    pencil, _, _, _, B, C = ode_problem(30)
    with pytest.raises(ValueError, match=match):
        balanced_truncation(pencil, B, C, **options)


def test_order_above_the_resolved_values_and_unreachable_tol_are_refused():
    pencil, _, _, _, B, C = ode_problem(30)
    hsv = balanced_truncation(pencil, B, C, order=1).hsv
    resolved = int(np.sum(hsv > 1e-12 * hsv[0]))
    with pytest.raises(ValueError, match=rf"order must lie in \[1, {resolved}\]"):
        balanced_truncation(pencil, B, C, order=resolved + 1)
    # a tol below the bound of every resolved order; whether the factors of a given
    # model carry an unresolved value is up to the shifts, so the values are given here
    choose = _chooser(None, 1e-300, 1e-12)
    with pytest.raises(ValueError, match="has an error bound <= tol"):
        choose(np.array([1.0, 1e-6, 1e-13]))


def test_transposed_c_is_refused():
    pencil, _, _, _, B, C = ode_problem(30)
    with pytest.raises(ValueError, match=r"C has shape \(30, 3\)"):
        balanced_truncation(pencil, B, C.T, order=2)


def test_lradi_options_reach_both_solves():
    pencil, _, _, _, B, C = ode_problem(30)
    with pytest.raises(ConvergenceError, match="LR-ADI stopped after 2 steps"):
        balanced_truncation(pencil, B, C, order=2, maxiter=2)
    loose = balanced_truncation(pencil, B, C, order=2, gramian_tol=1e-4)
    for solve in (loose.controllability, loose.observability):
        assert solve.converged and solve.residuals[-1] <= 1e-4
    assert loose.observability.trans and not loose.controllability.trans


@pytest.mark.parametrize("name", ["B", "C"])
def test_zero_input_or_output_is_refused(name):
    # lradi on B = 0 failed with "no initial projection shift", naming no cause
    pencil, _, _, _, B, C = ode_problem(30)
    factors = {"B": B, "C": C, name: np.zeros_like(B if name == "B" else C)}
    with pytest.raises(ValueError, match=f"{name} is zero: the transfer function is zero"):
        balanced_truncation(pencil, factors["B"], factors["C"], order=1)


# ----------------------------------------------------------------------------------------
# LQG balanced truncation of unstable plants


def _psd_factor(X):
    """Z with Z Z^T = X for a symmetric positive semidefinite X (rounding clipped)."""
    w, V = np.linalg.eigh((X + X.T) / 2)
    return V * np.sqrt(np.clip(w, 0, None))


def dense_sigma(A, E, B, C):
    """LQG characteristic values: singular values of Zx^T E Zy, X, Y from SciPy CAREs.

    The square roots of the eigenvalues of E^T X E Y would resolve them only to about
    sqrt(eps) sigma_1 (their errors are eps sigma_1^2).
    """
    X, Y = dense_care(A, E, B, C, 1.0, True), dense_care(A, E, B, C, 1.0, False)
    return sla.svdvals(_psd_factor(X).T @ E @ _psd_factor(Y))


def _normalized_factors(A, B, C):
    """Dense (left, right) normalized coprime factors of the ODE (A, B, C), as (A, B, C, D).

    Left ``[N M] = C (sI - A + L C)^{-1} [B, -L] + [0, I]``, ``L = Y C^T``; right
    ``[N; M] = [C; -F] (sI - A + B F)^{-1} B + [0; I]``, ``F = B^T X``.
    """
    m, p = B.shape[1], C.shape[0]
    Y = sla.solve_continuous_are(A.T, C.T, B @ B.T, np.eye(p), balanced=False)
    X = sla.solve_continuous_are(A, B, C.T @ C, np.eye(m), balanced=False)
    L, F = Y @ C.T, B.T @ X
    left = (A - L @ C, np.hstack([B, -L]), C, np.hstack([np.zeros((p, m)), np.eye(p)]))
    right = (A - B @ F, B, np.vstack([C, -F]), np.vstack([np.zeros((p, m)), np.eye(m)]))
    return left, right


def dense_coprime_errors(A, E, B, C, result):
    """H-inf errors of the left and the right normalized coprime factors, dense."""
    E_inv = np.linalg.inv(E)
    full = _normalized_factors(E_inv @ A, E_inv @ B, C)
    red = _normalized_factors(result.A, result.B, result.C)
    errors = []
    for (A1, B1, C1, D1), (A2, B2, C2, D2) in zip(full, red, strict=True):
        difference = (sla.block_diag(A1, A2), np.vstack([B1, B2]), np.hstack([C1, -C2]), D1 - D2)
        errors.append(dense_hinf_norm(*difference, rtol=1e-10).norm)
    return errors


def check_lqg_error(error, result, model):
    """mu_{k+1} <= error <= 2 (mu_{k+1} + ...), mu = sigma / sqrt(1 + sigma^2)."""
    k = result.order
    mu = result.sigma / np.sqrt(1 + result.sigma**2)
    message = (
        f"{model}, order {k}: coprime factor error {error:.6e}, bound {result.bound:.6e}, "
        f"mu_(k+1) = {mu[k]:.6e}"
    )
    assert result.bound == pytest.approx(2 * mu[k:].sum(), rel=1e-14)
    assert error <= result.bound * (1 + 1e-8), message
    assert error >= mu[k] * (1 - 1e-6), message


@pytest.mark.parametrize("with_E", [False, True])
def test_lqg_characteristic_values_match_dense_scipy(with_E):
    pencil, A, E, _, B, C = ode_problem(60, with_E=with_E, unstable=3.3, seed=2)
    assert sla.eigvals(A, E).real.max() > 0.3  # unstable: no Gramians
    result = lqg_balanced_truncation(pencil, B, C, order=4)
    sigma, dense = result.sigma, dense_sigma(A, E, B, C)
    assert np.all(np.diff(sigma) <= 0)
    large = dense > 1e-4 * dense[0]
    assert large.sum() >= 8
    np.testing.assert_allclose(sigma[: dense.size][large], dense[large], rtol=1e-8)
    # the reduced model's own LQG solutions are both diag(sigma_1..sigma_k)
    S = np.diag(sigma[:4])
    X_r = sla.solve_continuous_are(result.A, result.B, result.C.T @ result.C, np.eye(2))
    Y_r = sla.solve_continuous_are(result.A.T, result.C.T, result.B @ result.B.T, np.eye(3))
    np.testing.assert_allclose(X_r, S, rtol=0, atol=1e-8 * sigma[0])
    np.testing.assert_allclose(Y_r, S, rtol=0, atol=1e-8 * sigma[0])


# orders whose bounds are below 2: every order meets a bound of 2 or more (the normalized
# factors have H-inf norm 1)
@pytest.mark.parametrize("order", [10, 15])
def test_lqg_bound_holds_on_an_unstable_ode(order):
    pencil, A, E, _, B, C = ode_problem(60, unstable=3.3, seed=2)
    result = lqg_balanced_truncation(pencil, B, C, order=order)
    assert result.bound < 0.5
    assert result.A.shape == (order, order)
    assert result.B.shape == (order, 2) and result.C.shape == (3, order)
    left, right = dense_coprime_errors(A, E, B, C, result)
    system = coprime_factor_error(pencil, B, C, result)
    assert len(system.terms) == 1  # on the block-diagonal observer pencil
    error = hinf_norm(system, rtol=1e-8).norm
    assert error == pytest.approx(left, rel=1e-6)
    check_lqg_error(error, result, "random unstable ODE n = 60 (left factors)")
    check_lqg_error(right, result, "random unstable ODE n = 60 (right factors)")


def test_lqg_tol_gives_the_smallest_order_whose_bound_is_below_it():
    pencil, A, E, _, B, C = ode_problem(60, unstable=3.3, seed=2)
    sigma = lqg_balanced_truncation(pencil, B, C, order=1).sigma
    mu = sigma / np.sqrt(1 + sigma**2)
    tol = 2 * mu[12:].sum() * 1.001  # order 12 meets it, order 11 does not
    result = lqg_balanced_truncation(pencil, B, C, tol=tol)
    assert result.order == 12
    assert result.bound <= tol < 2 * mu[11:].sum()


@pytest.mark.parametrize("order", [12, 20])
def test_lqg_index2_unstable_saddle_point_problem(order):
    pencil, A, E, Theta, B, C, _ = saddle_problem(90, 20, unstable=3.0)
    Ar, Er, Br, Cr = reduced(A, E, Theta, B, C)
    assert sla.eigvals(Ar, Er).real.max() > 0.2
    result = lqg_balanced_truncation(pencil, B, C, order=order)
    assert result.bound < 0.5
    np.testing.assert_allclose(
        result.sigma[: order + 1], dense_sigma(Ar, Er, Br, Cr)[: order + 1], rtol=1e-8
    )
    left, right = dense_coprime_errors(Ar, Er, Br, Cr, result)
    error = hinf_norm(coprime_factor_error(pencil, B, C, result), rtol=1e-8).norm
    assert error == pytest.approx(left, rel=1e-6)
    check_lqg_error(error, result, "unstable saddle_problem(90, 20)")
    check_lqg_error(right, result, "unstable saddle_problem(90, 20) (right factors)")


def test_lqg_unstable_mac_oseen_meets_the_bound():
    # A vortex wind; the MAC cavity stays stable at such grids, so the reaction 70 u
    # (above the slowest Stokes decay rate, 52 nu) gives one unstable real mode
    def wind(x, y):
        return 10 * np.sin(np.pi * x) * np.cos(np.pi * y), -10 * np.cos(np.pi * x) * np.sin(
            np.pi * y
        )

    E, A, J, B, C = mac_stokes(8, wind=wind)
    A = sp.csr_matrix(A + 70.0 * E)
    Theta = sla.null_space(J.toarray())
    Ar, Er, Br, Cr = reduced(A.toarray(), E.toarray(), Theta, B, C)
    assert np.sum(np.linalg.eigvals(Ar).real > 0) == 1
    pencil = SaddlePointPencil(E, A, J)
    result = lqg_balanced_truncation(pencil, B, C, order=4)
    assert result.bound < 2e-3
    np.testing.assert_allclose(result.sigma[:5], dense_sigma(Ar, Er, Br, Cr)[:5], rtol=1e-8)
    error = hinf_norm(coprime_factor_error(pencil, B, C, result), rtol=1e-8).norm
    assert error == pytest.approx(dense_coprime_errors(Ar, Er, Br, Cr, result)[0], rel=1e-6)
    check_lqg_error(error, result, "unstable MAC Oseen 8 x 8")


def test_lqg_index1_power_network_meets_the_bound():
    # an Index1Pencil has no block_diag: the error is the SystemSum of the two factorizations
    *blocks, B, C = power_network(30, seed=2)
    E11, A11, A12, A21, A22 = (X.toarray() for X in blocks)
    S = A11 - A12 @ np.linalg.solve(A22, A21)
    pencil = Index1Pencil(*blocks)
    result = lqg_balanced_truncation(pencil, B, C, order=12)
    assert result.bound < 0.5
    np.testing.assert_allclose(result.sigma[:13], dense_sigma(S, E11, B, C)[:13], rtol=1e-8)
    error = coprime_factor_error(pencil, B, C, result)
    assert len(error.terms) == 2
    norm = hinf_norm(error, rtol=1e-8).norm
    left, right = dense_coprime_errors(S, E11, B, C, result)
    assert norm == pytest.approx(left, rel=1e-6)
    check_lqg_error(norm, result, "power network, 30 buses")
    check_lqg_error(right, result, "power network, 30 buses (right factors)")


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({}, "exactly one of order and tol"),
        ({"order": 2, "tol": 1e-3}, "exactly one of order and tol"),
        ({"order": 0}, "order must be a positive integer"),
        ({"tol": -1.0}, "tol must be a positive finite bound"),
        ({"order": 2, "riccati_tol": 0.0}, "riccati_tol must be a relative tolerance"),
        ({"order": 10_000}, r"order must lie in \[1, \d+\] \(the LQG characteristic values"),
        ({"tol": 1e-300}, r"no order up to \d+ .* has an error bound <= tol"),
    ],
)
def test_lqg_bad_options_are_refused(options, match):
    pencil, _, _, _, B, C = ode_problem(30, unstable=3.3)
    with pytest.raises(ValueError, match=match):
        lqg_balanced_truncation(pencil, B, C, **options)
    with pytest.raises(ValueError, match="C is zero"):
        lqg_balanced_truncation(pencil, B, 0 * C, order=1)


def test_lqg_radi_options_reach_both_solves():
    pencil, _, _, _, B, C = ode_problem(30, unstable=3.3)
    with pytest.raises(ConvergenceError, match="2 steps"):
        lqg_balanced_truncation(pencil, B, C, order=2, maxiter=2)
    loose = lqg_balanced_truncation(pencil, B, C, order=2, riccati_tol=1e-4, filter_tol=1e-5)
    assert loose.pair.control.rel_residual <= 1e-4 < loose.pair.control.residuals[0]
    assert loose.pair.filter.rel_residual <= 1e-5


def test_lqg_sweep_over_orders_reuses_the_pair():
    pencil, _, _, _, B, C = ode_problem(30, unstable=3.3)
    first = lqg_balanced_truncation(pencil, B, C, order=2)
    again = lqg_balanced_truncation(pencil, B, C, order=4, pair=first.pair)
    assert again.pair is first.pair  # nothing solved
    fresh = lqg_balanced_truncation(pencil, B, C, order=4)
    np.testing.assert_allclose(again.sigma[:4], fresh.sigma[:4], rtol=1e-8)
    # a looser pair is continued to the tolerance asked
    loose = lqg_balanced_truncation(pencil, B, C, order=2, riccati_tol=1e-4, filter_tol=1e-5)
    tight = lqg_balanced_truncation(pencil, B, C, order=2, pair=loose.pair)
    assert tight.pair.control.rel_residual <= 1e-10 < loose.pair.control.rel_residual
    with pytest.raises(ValueError, match="another|resume"):
        lqg_balanced_truncation(pencil, B, 2 * C, order=2, pair=first.pair)


def test_coprime_factor_error_refuses_another_plant():
    pencil, _, _, _, B, C = ode_problem(30, unstable=3.3)
    result = lqg_balanced_truncation(pencil, B, C, order=2)
    with pytest.raises(ValueError, match="filter solution .* was solved for another plant"):
        coprime_factor_error(pencil, B, 2 * C, result)


@pytest.mark.slow
def test_lqg_cylinder_wake_level_0_meets_the_bound(capsys):
    """The unstable cylinder wake (level 0, Re = 100) at orders 5, 10, 20, 40: a table."""
    import fem

    model = fem.cylinder_wake(level=0)
    system = model.linearize(model.steady_states().v_inf)
    pencil = SaddlePointPencil(system.E, system.A, system.J)
    B, C = system.B, system.C
    rows, pair = [], None
    for order in (5, 10, 20, 40):
        result = lqg_balanced_truncation(pencil, B, C, order=order, pair=pair)
        pair = result.pair
        error = hinf_norm(coprime_factor_error(pencil, B, C, result), rtol=1e-6)
        check_lqg_error(error.norm, result, "cylinder wake level 0")
        mu = result.sigma[order] / np.sqrt(1 + result.sigma[order] ** 2)
        rows.append(f"| {order} | {mu:.2e} | {error.norm:.2e} | {result.bound:.2e} |")
    with capsys.disabled():
        print(f"\ncylinder wake level 0, n = {pencil.n}, sigma_1 = {result.sigma[0]:.4g}")
        print("| k | mu_(k+1) | error | bound |\n|---|---|---|---|\n" + "\n".join(rows))
