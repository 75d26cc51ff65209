"""The second-order pencil against dense linear algebra on its explicit first-order form."""

import pickle
import tracemalloc

import numpy as np
import pytest
import scipy.sparse as sp
from test_pencils import assert_matches_dense, assert_solutions_match_dense

from lowrank import Pencil, SecondOrderPencil, lradi
from lowrank.errors import UnstableSystemError
from lowrank.hinf import dense_hinf_norm, hinf_norm
from lowrank.linsolve import available_backends
from lowrank.stability import stability
from lowrank.transfer import DescriptorSystem

NX, M_IN, P_OUT = 40, 2, 3
ALPHA, BETA = 0.5, 0.05  # Rayleigh damping D = ALPHA M + BETA K (RADI: 57-71 steps)
NEGATIVE = 2.0  # the unstable case's stiffness -NEGATIVE on position 0
DIRECT = [name for name in available_backends() if name != "krylov"]


def _planted():
    """The eigenvalue of x'' + (ALPHA - BETA NEGATIVE) x' - NEGATIVE x = 0 right of the axis."""
    damping = ALPHA - BETA * NEGATIVE
    return (-damping + np.sqrt(damping**2 + 4 * NEGATIVE)) / 2


def _matrices(seed=0, unstable=False, unsymmetric=False):
    """Sparse M, D, K: M and K SPD, D Rayleigh.

    ``unstable`` gives position 0 the mass 1 and the stiffness -NEGATIVE, decoupled in
    column 0 of M and K and coupled to the other positions through row 0 of K, so the
    first-order form has the eigenvalue `_planted` (and K is unsymmetric).
    ``unsymmetric`` adds a gyroscopic (skew) part to D and a circulatory one to K.
    """
    rng = np.random.default_rng(seed)
    G = sp.random(NX, NX, density=0.08, random_state=rng)
    M = sp.lil_matrix(G @ G.T + sp.identity(NX))
    H = sp.random(NX, NX, density=0.08, random_state=rng)
    K = sp.lil_matrix(H @ H.T + 4 * sp.identity(NX))
    if unstable:
        M[0, :], M[:, 0], M[0, 0] = 0, 0, 1
        K[:, 0], K[0, 0] = 0, -NEGATIVE
    D = ALPHA * M + BETA * K
    if unsymmetric:
        S = sp.random(NX, NX, density=0.05, random_state=rng)
        D = D + S - S.T
        K = K + 0.3 * sp.random(NX, NX, density=0.05, random_state=rng)
    return tuple(sp.csr_matrix(X) for X in (M, D, K))


def _inputs(seed=1):
    rng = np.random.default_rng(seed)
    return (
        rng.standard_normal((NX, M_IN)),
        rng.standard_normal((P_OUT, NX)),
        rng.standard_normal((P_OUT, NX)),
    )


def _dense(matrices):
    """Dense E = diag(I, M) and A = [[0, I], [-K, -D]] of the first-order form."""
    M, D, K = (X.toarray() for X in matrices)
    eye, zero = np.eye(NX), np.zeros((NX, NX))
    return np.block([[eye, zero], [zero, M]]), np.block([[zero, eye], [-K, -D]])


@pytest.mark.parametrize("backend", DIRECT)
def test_conformance(backend):
    matrices = _matrices(unsymmetric=True)
    pencil = SecondOrderPencil(*matrices, backend=backend)
    E, A = _dense(matrices)
    assert isinstance(pencil, Pencil) and pencil.n == 2 * NX and pencil.n_x == NX
    assert_matches_dense(pencil, A, E)


def test_first_order_inputs_and_outputs():
    pencil = SecondOrderPencil(*_matrices(3))
    B, C1, C2 = _inputs(4)
    B_f, C_f = pencil.first_order(B, C1, C2)
    np.testing.assert_array_equal(B_f, np.vstack([np.zeros((NX, M_IN)), B]))
    np.testing.assert_array_equal(C_f, np.hstack([C1, C2]))
    B_f, C_f = pencil.first_order(sp.csr_matrix(B), C1)
    np.testing.assert_array_equal(B_f[NX:], B)
    np.testing.assert_array_equal(C_f, np.hstack([C1, np.zeros_like(C1)]))
    with pytest.raises(
        ValueError, match=rf"B has shape \({2 * NX}, {M_IN}\), expected \({NX}, m\)"
    ):
        pencil.first_order(B_f, C1)
    with pytest.raises(ValueError, match=rf"C2 has shape \({P_OUT}, {NX - 1}\), expected"):
        pencil.first_order(B, C1, C2[:, 1:])
    with pytest.raises(ValueError, match=r"C1 \(2, 40\) and C2 \(3, 40\) must have equal"):
        pencil.first_order(B, C1[:2], C2)
    with pytest.raises(ValueError, match="B must be a real array"):
        pencil.first_order(1j * B, C1)
    with pytest.raises(ValueError, match="C1 has non-finite entries"):
        pencil.first_order(B, np.full_like(C1, np.nan))


def test_one_factorization_per_shift_and_lru_cache():
    pencil = SecondOrderPencil(*_matrices(5, unsymmetric=True), backend="superlu", cache_size=2)
    assert pencil.factorizations == 1  # the check of M
    X = np.ones((2 * NX, 4))
    for trans in (False, True, False):
        pencil.solve_shifted(-1 + 1j, X, trans)
        pencil.solve_shifted(complex(-1, 1), X[:, 0], trans)
    assert pencil.factorizations == 2
    pencil.solve_shifted(-2.0, X)
    pencil.solve_shifted(-2.0 + 0j, X, trans=True)
    assert pencil.factorizations == 3
    pencil.solve_shifted(-3.0, X)  # evicts -1 + 1j
    pencil.solve_shifted(-2.0, X)
    assert pencil.factorizations == 4
    pencil.solve_shifted(-1 + 1j, X)
    assert pencil.factorizations == 5


@pytest.mark.parametrize("unstable", [False, True])
def test_radi_matches_dense_riccati(unstable):
    matrices = _matrices(6, unstable)
    pencil = SecondOrderPencil(*matrices)
    E, A = _dense(matrices)
    assert (np.linalg.eigvals(np.linalg.solve(E, A)).real.max() > 0) == unstable
    B, C = pencil.first_order(*_inputs(7))
    assert_solutions_match_dense(pencil, A, E, B, C, lyapunov=False)


def test_lradi_matches_dense_lyapunov_and_refuses_the_unstable_case():
    matrices = _matrices(8)
    pencil = SecondOrderPencil(*matrices)
    E, A = _dense(matrices)
    B, C = pencil.first_order(*_inputs(9))
    assert_solutions_match_dense(pencil, A, E, B, C, riccati=False)
    unstable = SecondOrderPencil(*_matrices(8, unstable=True))
    with pytest.raises(UnstableSystemError):
        lradi(unstable, B)


def test_stability_finds_the_planted_eigenvalue():
    assert stability(SecondOrderPencil(*_matrices(10))).stable
    checked = stability(SecondOrderPencil(*_matrices(10, unstable=True)))
    assert not checked.stable
    assert checked.eigenvalues[0] == pytest.approx(_planted(), rel=1e-6)


def test_hinf_norm_matches_dense():
    matrices = _matrices(11, unsymmetric=True)
    pencil = SecondOrderPencil(*matrices)
    E, A = _dense(matrices)
    B, C = pencil.first_order(*_inputs(12))
    G = DescriptorSystem(pencil, B, C)
    omegas = np.array([0.0, 0.3, 2.0, 50.0])
    want = np.array([C @ np.linalg.solve(1j * w * E - A, B) for w in omegas])
    np.testing.assert_allclose(G.response(omegas), want, rtol=1e-10)
    norm = hinf_norm(G, rtol=1e-10)
    exact = dense_hinf_norm(A, B, C, None, E, rtol=1e-12)
    assert norm.norm == pytest.approx(exact.norm, rel=1e-8)


def test_shifted_solves_form_no_first_order_matrix(monkeypatch):
    n_x = 2000
    rng = np.random.default_rng(13)
    offsets = (-2, -1, 0, 1, 2)
    band = [rng.uniform(-0.1, 0.1, n_x - abs(k)) for k in offsets]
    M = sp.diags(band, offsets) + sp.identity(n_x)
    K = sp.diags([-np.ones(n_x - 1), 2 * np.ones(n_x), -np.ones(n_x - 1)], (-1, 0, 1))
    X = rng.standard_normal((2 * n_x, 2))
    dense_bytes = (2 * n_x) ** 2 * 8

    def refuse(*args, **kwargs):
        raise AssertionError("a 2 n_x x 2 n_x sparse matrix was assembled")

    for name in ("bmat", "block_diag", "hstack", "vstack", "block_array"):
        monkeypatch.setattr(sp, name, refuse)

    def peak(work):
        tracemalloc.start()
        try:
            work()
            return tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()

    # the measurement sees a dense n_x x n_x matrix, a quarter of the first-order one
    assert peak(lambda: M.toarray()) >= dense_bytes / 4
    pencil = None

    def build():
        nonlocal pencil
        pencil = SecondOrderPencil(M, 0.01 * M + 0.01 * K, K, backend="superlu")

    # traced peaks of 0.1-2.1 MB here: 1.6 % of the dense first-order matrix at most
    assert peak(build) < dense_bytes / 40
    for work in (
        lambda: pencil.solve_shifted(-1 + 2j, X),
        lambda: pencil.solve_shifted(-0.5, X, trans=True),
        lambda: pencil.apply_A(X),
        lambda: pencil.apply_A(X, trans=True),
        lambda: pencil.apply_E(X),
    ):
        assert peak(work) < dense_bytes / 40


@pytest.mark.parametrize("backend", DIRECT)
def test_pickle_keeps_matrices_not_factorizations(backend):
    pencil = SecondOrderPencil(*_matrices(17), backend=backend, cache_size=3)
    X = np.random.default_rng(18).standard_normal((2 * NX, 2))
    want = pencil.solve_shifted(-1 + 2j, X, True)
    again = pickle.loads(pickle.dumps(pencil))
    assert type(again) is SecondOrderPencil and again is not pencil
    assert again.fingerprint == pencil.fingerprint and again.backend == pencil.backend
    assert again.factorizations == 1 and again.cache_size == 3  # the check of M
    np.testing.assert_allclose(again.solve_shifted(-1 + 2j, X, True), want, rtol=1e-12)
    rebuild, args = DescriptorSystem(pencil, *pencil.first_order(*_inputs(19))).__reduce__()
    assert rebuild(*pickle.loads(pickle.dumps(args))).pencil.cache_size == 1
    with pytest.raises(ValueError, match="cache_size cannot change after factorizations"):
        again.cache_size = 2
    M, D, K = _matrices(17)
    assert SecondOrderPencil(M, D, 2 * K).fingerprint != pencil.fingerprint
    assert SecondOrderPencil(M, None, K).fingerprint != pencil.fingerprint


def test_bad_input():
    M, D, K = _matrices(20)
    singular = sp.lil_matrix(M)
    singular[:, 0], singular[0, :] = 0, 0
    with pytest.raises(ValueError, match=r"M is singular: E = diag\(I, M\) must be invertible"):
        SecondOrderPencil(sp.csr_matrix(singular), D, K)
    with pytest.raises(ValueError, match="needs a direct backend .* got 'krylov'"):
        SecondOrderPencil(M, D, K, backend="krylov")
    with pytest.raises(ValueError, match="M must be square"):
        SecondOrderPencil(M[:, :-1], D, K)
    with pytest.raises(ValueError, match=rf"K has shape \({NX}, {NX - 1}\)"):
        SecondOrderPencil(M, D, K[:, :-1])
    with pytest.raises(TypeError, match="D must be a scipy.sparse matrix"):
        SecondOrderPencil(M, D.toarray(), K)
    pencil = SecondOrderPencil(M, D, K)
    with pytest.raises(ValueError, match=rf"X has shape \({NX}, 2\), expected \({2 * NX},\)"):
        pencil.solve_shifted(-1.0, np.ones((NX, 2)))
    with pytest.raises(ValueError, match="shift must be finite"):
        pencil.solve_shifted(complex(np.nan, 1.0), np.ones(2 * NX))
