"""Robust control against dense computations (scipy CARE, dense H-inf norms)."""

import dataclasses

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.optimize import brentq

from lowrank.hinf import dense_hinf_norm
from lowrank.pencils import SparsePencil
from lowrank.residuals import riccati_residual
from lowrank.robust import (
    Controller,
    central_controller,
    closed_loop_eigenvalues,
    coprime_perturbation,
    full_order_central_controller,
    mcfarlane_glover_controller,
    optimal_gamma,
    riccati_pair,
    robust_controller,
    robustness_margin,
)


def unstable_plant(n=14, m=2, p=3, seed=3):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A -= np.eye(n) * (np.linalg.eigvals(A).real.max() - 0.5)
    return A, rng.standard_normal((n, m)), rng.standard_normal((p, n))


def dense_pair(A, B, C, beta):
    X = sla.solve_continuous_are(A, np.sqrt(beta) * B, C.T @ C, np.eye(B.shape[1]))
    Y = sla.solve_continuous_are(A.T, np.sqrt(beta) * C.T, B @ B.T, np.eye(C.shape[0]))
    return X, Y


def dense_rho(A, B, C, gamma):
    X, Y = dense_pair(A, B, C, 1 - gamma**-2)
    return np.abs(np.linalg.eigvals(X @ Y)).max()


@pytest.fixture(scope="module")
def plant():
    A, B, C = unstable_plant()
    return A, B, C, SparsePencil(None, sp.csr_matrix(A))


@pytest.fixture(scope="module")
def gamma_result(plant):
    A, B, C, pencil = plant
    return optimal_gamma(pencil, B, C, rtol=1e-8)


def test_gamma_matches_dense(plant, gamma_result):
    A, B, C, _ = plant
    dense = brentq(lambda g: dense_rho(A, B, C, g) / g**2 - 1, 1.001, 100, xtol=1e-12)
    X2, Y2 = dense_pair(A, B, C, 1.0)
    mg = np.sqrt(1 + np.abs(np.linalg.eigvals(X2 @ Y2)).max())
    assert gamma_result.gamma == pytest.approx(dense, rel=1e-6)
    assert gamma_result.gamma_mg == pytest.approx(mg, rel=1e-6)
    assert gamma_result.pair.rho < gamma_result.gamma**2


def test_gamma_search_loose_then_refined(plant):
    A, B, C, pencil = plant
    dense = brentq(lambda g: dense_rho(A, B, C, g) / g**2 - 1, 1.001, 100, xtol=1e-12)
    memo = {}
    result = optimal_gamma(pencil, B, C, rtol=1e-4, pairs=memo)
    assert dense <= result.gamma <= dense * (1 + 1e-4)
    # the search pairs are loose, the returned one is refined (also in the memo)
    assert result.lqg.control.rel_residual > 1e-10
    assert result.pair.control.rel_residual <= 1e-10 and result.pair.filter.rel_residual <= 1e-12
    assert memo[result.gamma] is result.pair and result.pair.rho < result.gamma**2
    # secant steps bracket it: LQG, gamma_MG and three more (Brent from 2 % steps took 6)
    assert len(result.evaluations) <= 5


def test_gamma_search_starts_at_a_pair_the_caller_needs(plant):
    A, B, C, pencil = plant
    dense = brentq(lambda g: dense_rho(A, B, C, g) / g**2 - 1, 1.001, 100, xtol=1e-12)
    memo = {}
    result = optimal_gamma(pencil, B, C, rtol=1e-4, first=1.2, pairs=memo)
    assert dense <= result.gamma <= dense * (1 + 1e-4)
    assert 1.2 * result.gamma_mg in memo and len(result.evaluations) <= 5
    with pytest.raises(ValueError, match="first"):
        optimal_gamma(pencil, B, C, first=0.0)
    with pytest.raises(ValueError, match="must exceed 1"):
        optimal_gamma(pencil, B, C, first=0.3, pairs=memo)  # 0.3 gamma_MG < 1


def dense_central(A, B, C, gamma):
    beta = 1 - gamma**-2
    X, Y = dense_pair(A, B, C, beta)
    Z = np.linalg.inv(np.eye(len(A)) - Y @ X / gamma**2)
    return A - beta * Y @ C.T @ C - B @ B.T @ X @ Z, beta * Y @ C.T, -B.T @ X @ Z


def loop_matrix(A, B, C, A_K, B_K, C_K):
    return np.block([[A, B @ C_K], [B_K @ C, A_K]])


def test_central_controller_matches_dense(plant, gamma_result):
    A, B, C, pencil = plant
    gamma = 1.2 * gamma_result.gamma
    pair = riccati_pair(pencil, B, C, gamma=gamma)
    K = central_controller(pencil, B, C, pair)
    dense_loop = loop_matrix(A, B, C, *dense_central(A, B, C, gamma))
    dense = np.sort_complex(np.linalg.eigvals(dense_loop))
    ours = np.sort_complex(np.linalg.eigvals(loop_matrix(A, B, C, K.A, K.B, K.C)))
    assert K.order == len(A)
    np.testing.assert_allclose(ours, dense, rtol=1e-6, atol=1e-8)
    assert ours.real.max() < 0
    lam = closed_loop_eigenvalues(pencil, B, C, K, k=4)
    assert lam.eigenvalues[0].real == pytest.approx(ours.real.max(), rel=1e-6)


def test_robust_controller_is_the_central_controller_of_the_search(plant):
    A, B, C, pencil = plant
    memo = {}
    result = robust_controller(pencil, B, C, gamma_factor=1.05, pairs=memo)
    search = optimal_gamma(pencil, B, C, first=1.05)
    assert result.gamma.gamma == pytest.approx(search.gamma, rel=1e-12)
    assert result.gamma.gamma_mg == pytest.approx(search.gamma_mg, rel=1e-12)
    gamma_K = 1.05 * max(search.gamma_mg, search.gamma)
    assert result.pair.gamma == pytest.approx(gamma_K, rel=1e-12)
    # the controller's pair is the search's first one, continued: no pair solved anew
    assert memo[result.pair.gamma] is result.pair and len(memo) == len(result.gamma.evaluations)
    assert result.pair.control.rel_residual <= 1e-10
    assert result.pair.filter.rel_residual <= 1e-12
    K = result.controller
    dense_loop = loop_matrix(A, B, C, *dense_central(A, B, C, result.pair.gamma))
    dense = np.sort_complex(np.linalg.eigvals(dense_loop))
    ours = np.sort_complex(np.linalg.eigvals(loop_matrix(A, B, C, K.A, K.B, K.C)))
    assert K.order == len(A)
    np.testing.assert_allclose(ours, dense, rtol=1e-6, atol=1e-8)
    # a second design from the memo reuses the pair, and its search the stored pairs:
    # estimates from refined pairs that differ in the last digits solve nothing anew
    stored = dict(memo)
    again = robust_controller(pencil, B, C, pairs=memo, order=2)
    assert again.pair is result.pair
    assert memo.keys() == stored.keys()
    assert again.gamma.gamma == pytest.approx(result.gamma.gamma, rel=1e-4)
    reduced = central_controller(pencil, B, C, result.pair, order=2)
    np.testing.assert_array_equal(again.controller.A, reduced.A)


@pytest.mark.parametrize("factor", [1.0, 0.9, np.inf, np.nan, True, "1.1"])
def test_robust_controller_refuses_a_factor_not_above_one(plant, factor):
    _, B, C, pencil = plant
    with pytest.raises(ValueError, match="gamma_factor must be a finite number larger than 1"):
        robust_controller(pencil, B, C, gamma_factor=factor)


def test_margins_match_dense(plant, gamma_result):
    A, B, C, pencil = plant
    gamma = 1.2 * gamma_result.gamma
    pair = riccati_pair(pencil, B, C, gamma=gamma)
    K = central_controller(pencil, B, C, pair)
    margin, _ = robustness_margin(pencil, B, C, K, pair, rtol=1e-8)
    A_K, B_K, C_K = dense_central(A, B, C, gamma)
    X, Y = dense_pair(A, B, C, pair.beta)
    n, m, p = len(A), B.shape[1], C.shape[0]
    B_w = np.vstack([pair.beta * Y @ C.T, B_K])
    C_out = np.block([[np.zeros((m, n)), C_K], [C, np.zeros((p, n))]])
    D = np.vstack([np.zeros((m, p)), np.eye(p)])
    dense = dense_hinf_norm(loop_matrix(A, B, C, A_K, B_K, C_K), B_w, C_out, D).norm
    assert 1 / margin == pytest.approx(dense, rel=1e-6)


@pytest.fixture(scope="module")
def descriptor_plant():
    """The plant of `unstable_plant` written with a non-identity SPD mass matrix."""
    A, B, C = unstable_plant()
    rng = np.random.default_rng(11)
    G = rng.standard_normal(A.shape)
    E = np.eye(len(A)) + 0.1 * G @ G.T
    return A @ E, B, C @ E, E  # x' = A x + B u, y = C x for x = E z


def test_full_order_controller_matches_dense(descriptor_plant):
    """Descriptor plant E z' = (A E) z + B u, y = (C E) z: the ODE x' = A x + B u for x = E z."""
    A, B, C = unstable_plant()
    AE, _, CE, E = descriptor_plant
    pencil = SparsePencil(sp.csr_matrix(E), sp.csr_matrix(AE))
    gamma = 1.2 * optimal_gamma(SparsePencil(None, sp.csr_matrix(A)), B, C, rtol=1e-8).gamma
    pair = riccati_pair(pencil, B, CE, gamma=gamma)
    K = full_order_central_controller(pencil, B, CE, pair)
    assert K.order == len(A)
    A_K, B_K, C_K = dense_central(A, B, C, gamma)
    dense = np.sort_complex(np.linalg.eigvals(loop_matrix(A, B, C, A_K, B_K, C_K)))
    lam = closed_loop_eigenvalues(pencil, B, CE, K, k=6).eigenvalues
    assert lam[0].real == pytest.approx(dense.real.max(), rel=1e-6)
    assert max(np.abs(dense - value).min() / abs(value) for value in lam) <= 1e-6
    # the controller's transfer function is coordinate-free
    omegas = np.array([0.3, 2.0])
    dense_K = [C_K @ np.linalg.solve(1j * w * np.eye(len(A)) - A_K, B_K) for w in omegas]
    np.testing.assert_allclose(K.transfer_function().response(omegas), dense_K, rtol=1e-8)
    margin, _ = robustness_margin(pencil, B, CE, K, pair, rtol=1e-8)
    dense_margin, _ = robustness_margin(
        SparsePencil(None, sp.csr_matrix(A)),
        B,
        C,
        Controller(A_K, B_K, C_K),
        riccati_pair(SparsePencil(None, sp.csr_matrix(A)), B, C, gamma=gamma),
        rtol=1e-8,
    )
    assert margin == pytest.approx(dense_margin, rel=1e-6)


@pytest.mark.parametrize("factor", [1.05, 1.5])
@pytest.mark.parametrize("seed", [3, 5, 7])
def test_central_controller_attains_its_claimed_margin(seed, factor):
    """(3) with 1/epsilon = gamma: margin >= 1/gamma w.r.t. the factors (14) of the pair."""
    A, B, C = unstable_plant(seed=seed)
    pencil = SparsePencil(None, sp.csr_matrix(A))
    gamma = factor * optimal_gamma(pencil, B, C, rtol=1e-8).gamma
    pair = riccati_pair(pencil, B, C, gamma=gamma)
    margin, _ = robustness_margin(pencil, B, C, central_controller(pencil, B, C, pair), pair)
    assert margin >= (1 - 1e-6) / gamma


def test_mcfarlane_glover_attains_its_margin(plant, gamma_result):
    """With respect to the normalized (LQG) coprime factors the margin is 1/gamma."""
    A, B, C, pencil = plant
    gamma = 1.1 * gamma_result.gamma_mg
    K = mcfarlane_glover_controller(pencil, B, C, gamma_result.lqg, gamma)
    margin, _ = robustness_margin(pencil, B, C, K, gamma_result.lqg, rtol=1e-8)
    assert margin >= (1 - 1e-6) / gamma


def test_coprime_perturbation_matches_dense(plant, gamma_result):
    A, B, C, pencil = plant
    rng = np.random.default_rng(7)
    A_exact = A + 0.05 * rng.standard_normal(A.shape)
    pair = gamma_result.pair
    Delta = coprime_perturbation(pencil, SparsePencil(None, sp.csr_matrix(A_exact)), B, C, pair)
    from lowrank.hinf import hinf_norm

    ours = hinf_norm(Delta, rtol=1e-8).norm
    X, Y = dense_pair(A, B, C, pair.beta)
    L = pair.beta * Y @ C.T
    B_NM = np.hstack([B, -L])
    A_diff = sla.block_diag(A_exact - L @ C, A - L @ C)
    dense = dense_hinf_norm(
        A_diff, np.vstack([B_NM, B_NM]), np.hstack([C, -C]), np.zeros((C.shape[0], B_NM.shape[1]))
    ).norm
    assert dense > 0.01  # 0.089: the two realizations differ, the comparison tests Delta
    assert ours == pytest.approx(dense, rel=1e-6)


def test_bad_input(plant, gamma_result):
    A, B, C, pencil = plant
    with pytest.raises(ValueError, match="below the optimum"):
        below = riccati_pair(pencil, B, C, gamma=0.9 * gamma_result.gamma)
        central_controller(pencil, B, C, below)
    with pytest.raises(ValueError, match="larger than 1"):
        riccati_pair(pencil, B, C, gamma=0.5)
    with pytest.raises(ValueError, match="do not fit"):
        Controller(np.eye(2), np.ones((3, 1)), np.ones((1, 2)))
    unstable = SparsePencil(None, sp.csr_matrix(A + 50 * np.eye(len(A))))
    with pytest.raises(ValueError, match="not stable"):
        coprime_perturbation(pencil, unstable, B, C, gamma_result.pair)


def test_full_order_controller_on_a_saddle_point_plant():
    """Index-2 plant against the dense central controller of its ODE on ker J."""
    from test_residuals import reduced, saddle_problem

    pencil, A, E, Theta, B, C, _ = saddle_problem(60, 12, unstable=1.5, m=2, p=3)
    Ar, Er, Br, Cr = reduced(A, E, Theta, B, C)
    A_ode, C_ode = Ar @ np.linalg.inv(Er), Cr @ np.linalg.inv(Er)  # x = Er z
    ode = SparsePencil(None, sp.csr_matrix(A_ode))
    gamma = 1.2 * optimal_gamma(ode, Br, C_ode, rtol=1e-8).gamma
    K = full_order_central_controller(pencil, B, C, riccati_pair(pencil, B, C, gamma=gamma))
    A_K, B_K, C_K = dense_central(A_ode, Br, C_ode, gamma)
    dense = np.linalg.eigvals(loop_matrix(A_ode, Br, C_ode, A_K, B_K, C_K))
    lam = closed_loop_eigenvalues(pencil, B, C, K, k=4).eigenvalues
    assert dense.real.max() < 0
    assert lam[0].real == pytest.approx(dense.real.max(), rel=1e-6)
    pair = riccati_pair(pencil, B, C, gamma=gamma)
    margin, _ = robustness_margin(pencil, B, C, K, pair, rtol=1e-8)
    dense_margin, _ = robustness_margin(
        ode,
        Br,
        C_ode,
        Controller(A_K, B_K, C_K),
        riccati_pair(ode, Br, C_ode, gamma=gamma),
        rtol=1e-8,
    )
    assert margin == pytest.approx(dense_margin, rel=1e-6)


@pytest.mark.parametrize("gamma", [-np.inf, np.nan, 1.0, 0.5, -3.0, "5", True])
def test_gamma_must_be_inf_or_above_one(plant, gamma):
    # gamma = -inf gave the LQG pair labelled -inf
    _, B, C, pencil = plant
    with pytest.raises(ValueError, match=r"gamma must be (\+inf .*larger than 1|a real number)"):
        riccati_pair(pencil, B, C, gamma=gamma)


@pytest.mark.parametrize("name", ["tol", "filter_tol"])
@pytest.mark.parametrize("value", [1.0, 0.0, -1e-3, np.nan, np.inf])
def test_riccati_pair_refuses_tolerances_outside_0_1(plant, name, value):
    _, B, C, pencil = plant
    with pytest.raises(ValueError, match=rf"{name} must be a relative tolerance"):
        riccati_pair(pencil, B, C, gamma=5.0, **{name: value})


@pytest.mark.parametrize("name", ["rtol", "tol", "search_tol", "filter_tol"])
@pytest.mark.parametrize("value", [1.0, 0.0, -1e-3, np.nan, np.inf])
def test_optimal_gamma_refuses_tolerances_outside_0_1(plant, name, value):
    # tol >= 1 made every control equation of the search X = 0 (search_tol = max(., tol))
    _, B, C, pencil = plant
    with pytest.raises(ValueError, match=rf"{name} must be a relative tolerance"):
        optimal_gamma(pencil, B, C, **{name: value})


@pytest.mark.parametrize("name", ["max_pairs", "secant_steps"])
@pytest.mark.parametrize("value", [0, -1, 2.5, None])
def test_optimal_gamma_counts_must_be_positive_integers(plant, name, value):
    _, B, C, pencil = plant
    with pytest.raises(ValueError, match=f"{name} must be a positive integer"):
        optimal_gamma(pencil, B, C, **{name: value})


@pytest.mark.parametrize("first", [np.inf, np.nan, -1.0])
def test_optimal_gamma_refuses_a_first_factor_that_is_not_finite_and_positive(plant, first):
    _, B, C, pencil = plant
    with pytest.raises(ValueError, match="first must be a positive finite number"):
        optimal_gamma(pencil, B, C, first=first)


def test_a_pair_of_another_plant_is_refused(plant, gamma_result):
    A, B, C, pencil = plant
    gamma = 1.2 * gamma_result.gamma
    other = SparsePencil(None, sp.csr_matrix(A + 0.3 * np.eye(len(A))))  # same shapes
    foreign = riccati_pair(other, B, C, gamma=gamma)
    for build in (central_controller, full_order_central_controller):
        with pytest.raises(ValueError, match="another plant"):
            build(pencil, B, C, foreign)
    with pytest.raises(ValueError, match="another plant"):
        central_controller(pencil, 2 * B, C, riccati_pair(pencil, B, C, gamma=gamma))
    with pytest.raises(ValueError, match="another plant"):
        coprime_perturbation(pencil, other, B, C, foreign)
    # the plant's own pair passes, and so does a copy of its pencil
    twin = SparsePencil(None, sp.csr_matrix(A))
    assert central_controller(twin, B, C, riccati_pair(pencil, B, C, gamma=gamma)).order > 0


def test_optimal_gamma_refuses_a_memo_of_another_plant(plant):
    A, B, C, pencil = plant
    other = SparsePencil(None, sp.csr_matrix(A + 0.3 * np.eye(len(A))))
    memo = {}
    optimal_gamma(other, B, C, rtol=1e-3, pairs=memo)
    with pytest.raises(ValueError, match="another plant"):
        optimal_gamma(pencil, B, C, rtol=1e-3, pairs=memo)


def test_central_controller_drops_directions_its_pair_does_not_resolve():
    # A plant with a stable, non-normal block that B and C do not reach (X and Y vanish
    # there), and a pair whose factors err by 3e-5 along it: X and Y by 9e-10, relative
    # residuals ~1e-8, one spurious characteristic value 3.5e-10 sigma_1.  Balanced
    # truncation at the default threshold keeps it, and the reduced plant gets the
    # eigenvalue +99 there (the off-diagonal 100 seen through S_k^{-1/2} factors), which
    # the controller can neither move nor see; the cylinder wake's Robin slits did the same
    # at level 2 (l = 6, orders 83-89).
    A0, B0, C0 = unstable_plant()
    n0 = A0.shape[0]
    A = sla.block_diag(A0, [[-1.0, 100.0], [0.0, -1.0]])
    B = np.vstack([B0, np.zeros((2, B0.shape[1]))])
    C = np.hstack([C0, np.zeros((C0.shape[0], 2))])
    pencil = SparsePencil(None, sp.csr_matrix(A))
    exact = riccati_pair(pencil, B, C, gamma=4.0, tol=1e-12)
    error_c, error_o = np.zeros((n0 + 2, 1)), np.zeros((n0 + 2, 1))
    error_c[n0], error_o[n0:] = 3e-5, 3e-5
    pair = dataclasses.replace(
        exact,
        control=dataclasses.replace(exact.control, Z=np.hstack([exact.Zc, error_c])),
        filter=dataclasses.replace(exact.filter, Z=np.hstack([exact.Zo, error_o])),
    )
    for Z, trans in ((pair.Zc, True), (pair.Zo, False)):
        assert riccati_residual(pencil, Z, B, C, beta=pair.beta, trans=trans) < 1e-7
    sigma = sla.svdvals(pair.Zc.T @ pair.Zo)
    assert np.sum(sigma > 1e-10 * sigma[0]) == n0 + 1  # the spurious one is above it
    full = full_order_central_controller(pencil, B, C, pair)
    assert closed_loop_eigenvalues(pencil, B, C, full, k=3).eigenvalues[0].real < 0

    K = central_controller(pencil, B, C, pair)
    assert K.order == n0
    assert np.linalg.eigvals(loop_matrix(A, B, C, K.A, K.B, K.C)).real.max() < 0
    with pytest.raises(ValueError, match=f"reduced loop of order {n0 + 1} is unstable"):
        central_controller(pencil, B, C, pair, order=n0 + 1)


def test_controllers_are_verified_on_their_design_loop(plant, gamma_result, monkeypatch):
    import lowrank.robust as robust
    from lowrank.errors import UnstableSystemError

    A, B, C, pencil = plant
    pair = riccati_pair(pencil, B, C, gamma=1.2 * gamma_result.gamma)
    # a reduced plant whose inputs act with the wrong sign: its controller passes the
    # reduced-loop test and destabilizes the plant
    balanced = robust._balanced_plant

    def reversed_inputs(*args):
        A_r, B_r, C_r, S = balanced(*args)
        return A_r, -B_r, C_r, S

    monkeypatch.setattr(robust, "_balanced_plant", reversed_inputs)
    with pytest.raises(UnstableSystemError, match="central controller with its plant"):
        central_controller(pencil, B, C, pair)


def test_optimal_gamma_refuses_a_gamma_farther_than_rtol(plant):
    A, B, C, pencil = plant
    # with control equations this loose the pairs near the root do not stay feasible at
    # tol, and the next feasible one evaluated was the McFarlane-Glover pair (1.3 % high)
    with pytest.raises(np.linalg.LinAlgError, match="within rtol"):
        optimal_gamma(pencil, B, C, rtol=1e-6, search_tol=1e-2)
