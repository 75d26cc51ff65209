import warnings
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp
from threadpoolctl import threadpool_limits

from lowrank.bt import balanced_truncation
from lowrank.gallery import mac_stokes
from lowrank.hinf import (
    ROUNDING_NOISE,
    HinfConvergenceError,
    UnstableSystemError,
    _Basis,
    dense_hinf_norm,
    hinf_norm,
)
from lowrank.pencils import LowRankUpdate, SaddlePointPencil, SparsePencil
from lowrank.transfer import DenseSystem, DescriptorSystem, SystemSum, sample_one

slycot = pytest.importorskip("slycot")


def oscillators(rng, n, m, p, *, damping=(-2.0, -0.5), descriptor=True):
    """Random stable (A, B, C, D, E): lightly damped modes in a random basis, E != I."""
    blocks = []
    for _ in range(n // 2):
        w = 10 ** rng.uniform(-1, 2)
        blocks.append(w * np.array([[-(10 ** rng.uniform(*damping)), 1], [-1, 0]]))
    if n % 2:
        blocks.append(-rng.uniform(0.1, 10, (1, 1)))
    T = np.eye(n) + 0.5 * rng.standard_normal((n, n)) / np.sqrt(n)
    A = T @ sla.block_diag(*blocks) @ np.linalg.inv(T)
    E = np.eye(n) + 0.3 * rng.standard_normal((n, n)) / np.sqrt(n) if descriptor else None
    if descriptor:
        A = E @ A
    B, C = rng.standard_normal((n, m)), rng.standard_normal((p, n))
    return A, B, C, 0.1 * rng.standard_normal((p, m)), E


def ab13dd(A, B, C, D, E):
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    jobe, E = ("I", np.eye(n)) if E is None else ("G", E)
    with threadpool_limits(1):  # 4x faster than threaded on the loaded 2-core machine
        return slycot.ab13dd("C", jobe, "N", "D", n, m, p, A, E, B, C, D)


def sparse_system(A, B, C, D, E):
    E = sp.identity(A.shape[0]) if E is None else sp.csr_matrix(E)
    return DescriptorSystem(SparsePencil(E, sp.csr_matrix(A), backend="superlu"), B, C, D)


CASES = [
    (7, 1, 1, False),
    (40, 2, 3, True),
    (121, 3, 2, True),
    pytest.param(200, 2, 2, True, marks=pytest.mark.slow),
]


@pytest.mark.parametrize(("n", "m", "p", "descriptor"), CASES)
def test_dense_matches_ab13dd(n, m, p, descriptor):
    rng = np.random.default_rng(n)
    A, B, C, D, E = oscillators(rng, n, m, p, descriptor=descriptor)
    gpeak, fpeak = ab13dd(A, B, C, D, E)
    result = dense_hinf_norm(A, B, C, D, E)
    assert abs(result.norm - gpeak) <= 1e-8 * gpeak
    assert result.norm <= result.upper_bound
    # The value is attained: sigma_max at the reported frequency is the norm.
    G = C @ np.linalg.solve(1j * result.peak_frequency * (np.eye(n) if E is None else E) - A, B)
    assert np.linalg.norm(G + D, 2) == pytest.approx(result.norm, rel=1e-10)
    assert result.peak_frequency == pytest.approx(fpeak, rel=1e-4)


@pytest.mark.parametrize(("n", "m", "p", "descriptor"), CASES[1:3])
def test_large_scale_matches_ab13dd(n, m, p, descriptor):
    rng = np.random.default_rng(n)
    A, B, C, D, E = oscillators(rng, n, m, p, descriptor=descriptor)
    gpeak, _ = ab13dd(A, B, C, D, E)
    result = hinf_norm(sparse_system(A, B, C, D, E), rtol=1e-10)
    assert result.converged
    assert abs(result.norm - gpeak) <= 1e-8 * gpeak
    # A lower bound: the value is attained by the full model at the peak.  (AB13DD itself
    # is accurate to its tol = 1e-10, so it is no bound to compare with.)
    E_ = np.eye(n) if E is None else E
    G_peak = C @ np.linalg.solve(1j * result.peak_frequency * E_ - A, B) + D
    assert np.linalg.norm(G_peak, 2) == pytest.approx(result.norm, rel=1e-10)
    own = result.factorizations - sum(test.factorizations for test in result.stability)
    assert own <= 40  # the norm's; the stability test's discs come on top
    assert np.max(result.values) == result.norm
    # Singular vectors at the peak: G v = norm u.
    s = result.peak_frequency
    G = C @ np.linalg.solve(1j * s * E - A, B) + D
    u, v = result.left_singular_vector, result.right_singular_vector
    np.testing.assert_allclose(G @ v, result.norm * u, atol=1e-8 * result.norm)


@pytest.mark.slow
def test_hard_resonances_with_block_directions():
    # 100 modes with damping ratios down to 1e-3: the greedy alone with one direction per
    # sample stops at a secondary peak here (a known limit of greedy methods: the result is
    # a lower bound); the least damped poles of the stability test as seeds, or two
    # directions (the default), find the norm, and the level set certifies it.
    rng = np.random.default_rng(0)
    A, B, C, D, E = oscillators(rng, 200, 2, 2, damping=(-3, -1))
    gpeak, _ = ab13dd(A, B, C, D, E)
    G = sparse_system(A, B, C, D, E)
    greedy = hinf_norm(G, rtol=1e-10, directions=1, check_stability=False, certify=False)
    assert greedy.norm < 0.9 * gpeak and not greedy.certified
    for directions in (1, 2):
        result = hinf_norm(G, rtol=1e-10, directions=directions)
        assert abs(result.norm - gpeak) <= 1e-8 * gpeak and result.certified


def random_saddle(rng, n, n_p, m, p):
    """Random stable index-2 pencil (E SPD, A = -(SPD) + skew, J full rank), B, C."""
    R = rng.standard_normal((n, n))
    E = np.eye(n) + 0.1 * (R @ R.T) / n
    K = rng.standard_normal((n, n))
    A = -(K @ K.T / n + np.eye(n)) + 3 * (R - R.T) / np.sqrt(n)
    J = rng.standard_normal((n_p, n))
    return E, A, J, rng.standard_normal((n, m)), rng.standard_normal((p, n))


def projected_oracle(E, A, J, B, C, D):
    """Dense realization on an orthonormal basis of ker J."""
    Q = sla.null_space(J)
    return Q.T @ A @ Q, Q.T @ B, C @ Q, D, Q.T @ E @ Q


def test_index2_and_low_rank_difference_match_ab13dd():
    rng = np.random.default_rng(11)
    n, n_p, m, p = 60, 12, 3, 2
    E, A, J, B, C = random_saddle(rng, n, n_p, m, p)
    D = np.zeros((p, m))
    pencil = SaddlePointPencil(
        sp.csr_matrix(E), sp.csr_matrix(A), sp.csr_matrix(J), backend="superlu"
    )
    G = DescriptorSystem(pencil, B, C, D)
    Ar, Br, Cr, Dr, Er = projected_oracle(E, A, J, B, C, D)
    gpeak, _ = ab13dd(Ar, Br, Cr, Dr, Er)
    result = hinf_norm(G, rtol=1e-10)
    assert abs(result.norm - gpeak) <= 1e-8 * gpeak

    # Observer-like rank-p update A - U C (U = 0.5 E Q Q^T C^T keeps it in ker J) and the
    # difference of the two systems, with shared B and C.
    Q = sla.null_space(J)
    U = 0.5 * E @ Q @ (Q.T @ C.T)
    G2 = DescriptorSystem(LowRankUpdate(pencil, U, C.T), B, C, D)
    delta = G - G2
    assert isinstance(delta, SystemSum)
    A2 = A - U @ C
    Ar2 = Q.T @ A2 @ Q
    big = (
        sla.block_diag(Ar, Ar2),
        np.vstack([Br, Br]),
        np.hstack([Cr, -Cr]),
        Dr,
        sla.block_diag(Er, Er),
    )
    gpeak, _ = ab13dd(*big)
    result = hinf_norm(delta, rtol=1e-10)
    assert abs(result.norm - gpeak) <= 1e-8 * gpeak
    assert dense_hinf_norm(*big).norm == pytest.approx(gpeak, rel=1e-8)


def test_round_off_outside_ker_j_adds_no_direction():
    # A vector in the span of the basis plus round-off outside ker J (1e-7 of it, from
    # E^{-1} J^T) passed as a new direction, which Pi mapped back into the span: a basis
    # column of norm 0.03, dependent on the others (W^T E V of condition 1.2e8 here; on a
    # coprime-factor difference of the cylinder wake, E numerically singular).
    rng = np.random.default_rng(11)
    E, A, J, B, C = random_saddle(rng, 60, 12, 2, 2)
    pencil = SaddlePointPencil(
        sp.csr_matrix(E), sp.csr_matrix(A), sp.csr_matrix(J), backend="superlu"
    )
    basis = _Basis(DescriptorSystem(pencil, B, C))
    X = pencil.project(rng.standard_normal((60, 6)), trans=True)
    Y = pencil.project(rng.standard_normal((60, 6)), trans=True)
    basis.extend(X, Y)
    outside = np.linalg.solve(E, J.T @ rng.standard_normal(12))
    outside /= np.linalg.norm(outside)
    basis.extend(X[:, :1] + 1e-7 * outside[:, None], Y[:, :1] + rng.standard_normal((60, 1)))
    for Q in (basis.V, basis.W):
        assert np.linalg.svd(Q, compute_uv=False).min() > 1 - 1e-10
        assert np.linalg.norm(J @ Q) <= 1e-12
    assert np.linalg.cond(basis.reduced()[1]) < 1e3


def test_stacked_states_of_a_sum_take_single_vectors():
    # The Ritz test of the reduced poles applies the stacked pencil to one state (n,):
    # hinf_norm raised in np.vstack on a convection-diffusion model minus its reduction.
    rng = np.random.default_rng(5)
    A, B, C, D, E = oscillators(rng, 12, 2, 2)
    G = sparse_system(A, B, C, D, E) - sparse_system(A[:5, :5], B[:5], C[:, :5], D, E[:5, :5])
    pencil = _Basis(G).pencil
    x = rng.standard_normal(17)
    np.testing.assert_allclose(pencil.apply_A(x), sla.block_diag(A, A[:5, :5]) @ x)
    np.testing.assert_allclose(pencil.apply_E(x), sla.block_diag(E, E[:5, :5]) @ x)
    np.testing.assert_array_equal(pencil.project(x), x)


def test_reduced_peak_at_a_sample_is_interpolated_in_every_direction():
    # The error of balanced truncation of MAC Stokes 8 x 8 (5 inputs, 5 outputs) to order
    # 6.  A sample interpolates two singular directions of G; off them the reduced model
    # peaked at the sample w = 0 (0.13 against 1.25e-5), sampling there again added
    # nothing, and 50 identical iterations ended without convergence.
    E, A, J, B, C = mac_stokes(8)
    pencil = SaddlePointPencil(E, A, J)
    bt = balanced_truncation(pencil, B, C, order=6)
    both = pencil.block_diag(SparsePencil(None, sp.csr_matrix(bt.A)))
    error = DescriptorSystem(both, np.vstack([B, bt.B]), np.hstack([C, -bt.C]))
    result = hinf_norm(error, rtol=1e-8)
    Q = sla.null_space(J.toarray())
    dense = dense_hinf_norm(
        sla.block_diag(Q.T @ A @ Q, bt.A),
        np.vstack([Q.T @ B, bt.B]),
        np.hstack([C @ Q, -bt.C]),
        rtol=1e-10,
    )
    assert result.converged
    assert result.norm == pytest.approx(dense.norm, rel=1e-7)


def test_feedthrough_dominated_norm_is_at_infinity():
    rng = np.random.default_rng(14)
    A, B, C, D, E = oscillators(rng, 20, 2, 2, damping=(-0.5, 0))
    D = 50 * np.eye(2)
    gpeak, _ = ab13dd(A, B, C, D, E)
    for result in (dense_hinf_norm(A, B, C, D, E), hinf_norm(sparse_system(A, B, C, D, E))):
        assert result.norm == pytest.approx(gpeak, rel=1e-8)
        if result.norm == 50.0:
            assert result.peak_frequency == np.inf


def test_sample_sign_convention_and_derivative():
    rng = np.random.default_rng(2)
    A, B, C, D, E = oscillators(rng, 30, 2, 3)
    G = sparse_system(A, B, C, D, E)
    w, h = 1.3, 1e-6
    s = sample_one(G, w, directions=2)
    np.testing.assert_allclose(s.G, C @ np.linalg.solve(1j * w * E - A, B) + D, rtol=1e-10)
    # (i w E - A)^{-1} B v and (i w E - A)^{-H} C^T u up to sign.
    x = np.linalg.solve(1j * w * E - A, B @ s.Vh[0].conj())
    y = np.linalg.solve((1j * w * E - A).conj().T, C.T @ s.U[:, 0])
    np.testing.assert_allclose(np.abs(s.right[0][:, 0]), np.abs(x), rtol=1e-8)
    np.testing.assert_allclose(np.abs(s.left[0][:, 0]), np.abs(y), rtol=1e-8)
    fd = (sample_one(G, w + h).sigma_max - sample_one(G, w - h).sigma_max) / (2 * h)
    assert s.derivative == pytest.approx(fd, rel=1e-5, abs=1e-8)
    assert s.factorizations == 1  # one factorization for B, C^T and the derivative


def test_response_and_difference_evaluation():
    rng = np.random.default_rng(4)
    A, B, C, D, E = oscillators(rng, 20, 2, 2)
    G1 = sparse_system(A, B, C, D, E)
    G2 = sparse_system(A - 0.1 * E, B, C, D, E)
    omegas = np.array([0.0, 0.5, 3.0])
    expected = np.array(
        [
            C @ (np.linalg.solve(1j * w * E - A, B) - np.linalg.solve(1j * w * E - A + 0.1 * E, B))
            for w in omegas
        ]
    )
    np.testing.assert_allclose((G1 - G2).response(omegas), expected, atol=1e-12)
    np.testing.assert_allclose(
        (G1 - G2).sigma_max(omegas), np.linalg.norm(expected, 2, axis=(1, 2)), rtol=1e-10
    )


def test_executor_gives_the_serial_result():
    rng = np.random.default_rng(8)
    A, B, C, D, E = oscillators(rng, 60, 2, 2)
    # without the stability test, whose result the second call would find kept, and the
    # certificate, whose discs reuse the serial samples' factorizations
    options = {"rtol": 1e-8, "check_stability": False, "certify": False}
    serial = hinf_norm(sparse_system(A, B, C, D, E), **options)
    with ProcessPoolExecutor(2) as executor:
        parallel = hinf_norm(sparse_system(A, B, C, D, E), executor=executor, **options)
    assert parallel.norm == serial.norm
    assert parallel.peak_frequency == serial.peak_frequency
    np.testing.assert_array_equal(parallel.frequencies, serial.frequencies)
    assert parallel.factorizations == serial.factorizations


def test_inputs_not_modified_and_result_frozen():
    rng = np.random.default_rng(9)
    A, B, C, D, E = oscillators(rng, 20, 2, 2)
    copies = [M.copy() for M in (A, B, C, D, E)]
    dense = dense_hinf_norm(A, B, C, D, E)
    result = hinf_norm(sparse_system(A, B, C, D, E))
    for M, M0 in zip((A, B, C, D, E), copies, strict=True):
        np.testing.assert_array_equal(M, M0)
    assert result.norm == pytest.approx(dense.norm, rel=1e-6)
    with pytest.raises(AttributeError):
        result.norm = 0.0


def test_unstable_systems_are_rejected():
    rng = np.random.default_rng(10)
    A, B, C, D, E = oscillators(rng, 20, 2, 2)
    A_unstable = A + 2 * np.abs(np.linalg.eigvals(np.linalg.solve(E, A)).real).min() * E
    with pytest.raises(UnstableSystemError, match="not stable"):
        dense_hinf_norm(A_unstable, B, C, D, E)
    with pytest.raises(UnstableSystemError, match="not stable"):
        hinf_norm(sparse_system(A_unstable, B, C, D, E))
    # An L-inf norm is still defined without poles on the axis.
    assert dense_hinf_norm(A_unstable, B, C, D, E, require_stable=False).norm > 0


def test_bad_input():
    rng = np.random.default_rng(12)
    A, B, C, D, E = oscillators(rng, 10, 2, 3)
    G = sparse_system(A, B, C, D, E)
    for rtol in (0, 1, -1e-3, 2.0):
        with pytest.raises(ValueError, match="rtol"):
            hinf_norm(G, rtol=rtol)
        with pytest.raises(ValueError, match="rtol"):
            dense_hinf_norm(A, B, C, D, E, rtol=rtol)
    with pytest.raises(ValueError, match="B has shape"):
        DescriptorSystem(G.pencil, B[:9], C, D)
    with pytest.raises(ValueError, match="C has shape"):
        DescriptorSystem(G.pencil, B, C[:, :9], D)
    with pytest.raises(ValueError, match="D has shape"):
        DescriptorSystem(G.pencil, B, C, D.T)
    with pytest.raises(ValueError, match="same inputs and outputs"):
        G - sparse_system(A, B[:, :1], C, D[:, :1], E)
    with pytest.raises(ValueError, match="B has shape"):
        dense_hinf_norm(A, B[:9], C, D, E)
    with pytest.raises(TypeError, match="dense_hinf_norm"):
        hinf_norm(DenseSystem(A, B, C, D, E))


def test_non_convergence_raises_with_partial_result():
    rng = np.random.default_rng(13)
    A, B, C, D, E = oscillators(rng, 40, 2, 2)
    G = sparse_system(A, B, C, D, E)
    with pytest.raises(HinfConvergenceError) as info:
        hinf_norm(G, rtol=1e-12, maxiter=1, grid_points=2, pole_seeds=0)
    partial = info.value.result
    assert not partial.converged
    assert partial.norm == np.max(partial.values)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        hinf_norm(G, rtol=1e-12, maxiter=1, grid_points=2, pole_seeds=0, warn=True)
    assert any("did not converge" in str(w.message) for w in caught)
    # A sum says how accurate the norm of a difference can be.
    G2 = sparse_system(A - 0.1 * E, B, C, D, E)
    with pytest.raises(HinfConvergenceError, match="sum of 2 terms"):
        hinf_norm(G - G2, rtol=1e-12, maxiter=1, grid_points=2, pole_seeds=0)


@pytest.mark.slow
def test_coprime_factor_difference_of_the_cylinder_wake_as_a_sum():
    # The normalized left coprime factors of the level-0 cylinder wake minus those of its
    # order-40 LQG truncation, as the SystemSum of the two factorizations (norm 1 each,
    # difference 9.8e-5).  With separate bases per term the reduced model was 1e-5 off at
    # its samples (10 % of the norm) and stayed there (grid_points=32: 34 identical
    # iterations); on the stacked states of the terms it is a model of the difference.
    import fem
    from lowrank.lqgbt import coprime_factor_error, lqg_balanced_truncation
    from lowrank.robust import coprime_factors

    model = fem.cylinder_wake(level=0)
    system = model.linearize(model.steady_states().v_inf)
    pencil = SaddlePointPencil(system.E, system.A, system.J)
    B, C = system.B, system.C
    result = lqg_balanced_truncation(pencil, B, C, order=40)
    A_r, B_r, C_r = result.A, result.B, result.C
    p = C.shape[0]
    Y_r = sla.solve_continuous_are(A_r.T, C_r.T, B_r @ B_r.T, np.eye(p), balanced=False)
    L_r = Y_r @ C_r.T
    observer = LowRankUpdate(SparsePencil(None, sp.csr_matrix(A_r)), L_r, C_r.T)
    D = np.hstack([np.zeros((p, B.shape[1])), np.eye(p)])
    reduced = DescriptorSystem(observer, np.hstack([B_r, -L_r]), C_r, D)
    difference = coprime_factors(pencil, B, C, result.pair, check_stability=False) - reduced
    # Both observer pencils are stable (tests/test_bt.py checks them on this model).
    as_sum = hinf_norm(difference, rtol=1e-6, check_stability=False)
    block = hinf_norm(coprime_factor_error(pencil, B, C, result), rtol=1e-6, check_stability=False)
    assert as_sum.converged and block.converged
    assert as_sum.norm == pytest.approx(block.norm, rel=2e-6)


def test_a_difference_at_rounding_level_returns_its_norm_with_that_level():
    # a model minus an orthogonally transformed copy of itself: the norm is rounding noise
    rng = np.random.default_rng(3)
    A, B, C, D, E = oscillators(rng, 30, 2, 2)
    Q, _ = np.linalg.qr(rng.standard_normal((30, 30)))
    G = sparse_system(A, B, C, None, E)
    copy = sparse_system(Q.T @ A @ Q, Q.T @ B, C @ Q, None, Q.T @ E @ Q)
    result = hinf_norm(G - copy)
    assert not result.converged and not result.certified
    assert 0 < result.rounding and result.norm < ROUNDING_NOISE * result.rounding
    assert result.rounding < 1e-12 * hinf_norm(G).norm
