"""The index-1 pencil against dense linear algebra on its Schur-complement ODE."""

import pickle
import tracemalloc

import numpy as np
import pytest
import scipy.sparse as sp
from test_pencils import assert_matches_dense, assert_solutions_match_dense

from lowrank import Index1Pencil, Pencil, lradi
from lowrank.errors import UnstableSystemError
from lowrank.hinf import dense_hinf_norm, hinf_norm
from lowrank.linsolve import available_backends
from lowrank.stability import stability

N1, N2, M, P = 60, 20, 2, 3
PLANTED = 0.5  # the unstable case's eigenvalue, exactly
DIRECT = [name for name in available_backends() if name != "krylov"]


def _blocks(seed=0, unstable=False):
    """Sparse E11, A11, A12, A21, A22 with A22 = diag(A22a, A22b) well conditioned.

    The Schur complement is stable; ``unstable`` plants the eigenvalue `PLANTED` with
    eigenvector e_0 (column 0 of A11 is PLANTED e_0, of A21 zero, of E11 e_0), coupled
    to the other states through row 0 of A11 and A12.
    """
    rng = np.random.default_rng(seed)
    G = sp.random(N1, N1, density=0.05, random_state=rng)
    E11 = sp.lil_matrix(G @ G.T + sp.identity(N1))
    A11 = sp.lil_matrix(sp.random(N1, N1, density=0.1, random_state=rng) - 6 * sp.identity(N1))
    A12 = sp.random(N1, N2, density=0.1, random_state=rng)
    A21 = sp.lil_matrix(sp.random(N2, N1, density=0.1, random_state=rng))
    half = [sp.random(N2 // 2, N2 // 2, density=0.2, random_state=rng) for _ in range(2)]
    A22 = sp.block_diag([H - 4 * sp.identity(N2 // 2) for H in half])
    if unstable:
        E11[0, :], E11[:, 0], E11[0, 0] = 0, 0, 1
        A11[:, 0], A11[0, 0] = 0, PLANTED
        A21[:, 0] = 0
    return tuple(sp.csr_matrix(M) for M in (E11, A11, A12, A21, A22))


def _inputs(seed=1, feedthrough=False):
    """Full ``B = [B1; B2]``, ``C = [C1, C2]``; D = 0 unless ``feedthrough``.

    Without feedthrough B2 lives on the first half of x2 and C2 on the second, which
    A22 does not couple: both reductions are nontrivial and D = -C2 A22^{-1} B2 = 0.
    """
    rng = np.random.default_rng(seed)
    B = rng.standard_normal((N1 + N2, M))
    C = rng.standard_normal((P, N1 + N2))
    if not feedthrough:
        B[N1 + N2 // 2 :] = 0
        C[:, N1 : N1 + N2 // 2] = 0
    return B, C


def _dense_ode(blocks, B, C):
    """Dense (E11, S, B_hat, C_hat, D) of the Schur-complement ODE."""
    E11, A11, A12, A21, A22 = (M.toarray() for M in blocks)
    A22_inv = np.linalg.inv(A22)
    S = A11 - A12 @ A22_inv @ A21
    B_hat = B[:N1] - A12 @ A22_inv @ B[N1:]
    C_hat = C[:, :N1] - C[:, N1:] @ A22_inv @ A21
    return E11, S, B_hat, C_hat, -C[:, N1:] @ A22_inv @ B[N1:]


@pytest.mark.parametrize("backend", DIRECT)
def test_conformance(backend):
    blocks = _blocks()
    pencil = Index1Pencil(*blocks, backend=backend)
    E, S, _, _, _ = _dense_ode(blocks, *_inputs())
    assert isinstance(pencil, Pencil) and pencil.n == N1 and pencil.n2 == N2
    assert_matches_dense(pencil, S, E)


def test_one_factorization_per_shift_and_one_of_A22():
    pencil = Index1Pencil(*_blocks(3), backend="superlu")
    assert pencil.factorizations == 1  # A22, kept for every product with S
    X = np.ones((N1, 4))
    for trans in (False, True, False):
        pencil.solve_shifted(-1 + 1j, X, trans)
        pencil.solve_shifted(-1 + 1j, X[:, 0], trans)
        pencil.apply_A(X, trans)
    assert pencil.factorizations == 2
    pencil.solve_shifted(-2.0, X)
    assert pencil.factorizations == 3


def test_system_reduces_B_and_C_and_refuses_a_feedthrough():
    blocks = _blocks(4)
    pencil = Index1Pencil(*blocks)
    B, C = _inputs(5)
    _, _, B_want, C_want, D = _dense_ode(blocks, B, C)
    assert np.abs(B_want - B[:N1]).max() > 0.1 and np.abs(C_want - C[:, :N1]).max() > 0.1
    assert np.abs(D).max() < 1e-14
    B_hat, C_hat = pencil.system(B, C)
    np.testing.assert_allclose(B_hat, B_want, atol=1e-12)
    np.testing.assert_allclose(C_hat, C_want, atol=1e-12)
    B, C = _inputs(5, feedthrough=True)
    with pytest.raises(ValueError, match=r"feedthrough D = -C2 A22\^-1 B2 with max \|D\|"):
        pencil.system(B, C)
    for zero in (B[N1:], C[:, N1:]):  # B2 = 0 or C2 = 0: no feedthrough
        zero[...] = 0
        pencil.system(B, C)
    with pytest.raises(ValueError, match=rf"B has shape \({N1}, {M}\), expected \({N1 + N2}, m\)"):
        pencil.system(B[:N1], C)
    with pytest.raises(ValueError, match=rf"C has shape \({P}, {N1}\), expected \(p, {N1 + N2}\)"):
        pencil.system(B, C[:, :N1])
    with pytest.raises(ValueError, match="B must be a real array"):
        pencil.system(1j * B, C)


@pytest.mark.parametrize("unstable", [False, True])
def test_radi_matches_dense_riccati(unstable):
    blocks = _blocks(6, unstable)
    pencil = Index1Pencil(*blocks)
    B, C = _inputs(7)
    E, S, B_hat, C_hat, _ = _dense_ode(blocks, B, C)
    assert (np.linalg.eigvals(np.linalg.solve(E, S)).real.max() > 0) == unstable
    B_red, C_red = pencil.system(B, C)
    np.testing.assert_allclose(B_red, B_hat, rtol=1e-12)
    np.testing.assert_allclose(C_red, C_hat, rtol=1e-12)
    assert_solutions_match_dense(pencil, S, E, B_red, C_red, lyapunov=False)


def test_lradi_matches_dense_lyapunov_and_refuses_the_unstable_case():
    blocks = _blocks(8)
    pencil = Index1Pencil(*blocks)
    B, C = _inputs(9)
    E, S, _, _, _ = _dense_ode(blocks, B, C)
    B_red, C_red = pencil.system(B, C)
    assert_solutions_match_dense(pencil, S, E, B_red, C_red, riccati=False)
    unstable = Index1Pencil(*_blocks(8, unstable=True))
    with pytest.raises(UnstableSystemError):
        lradi(unstable, unstable.system(B, C)[0])


def test_stability_finds_the_planted_eigenvalue():
    assert stability(Index1Pencil(*_blocks(10))).stable
    checked = stability(Index1Pencil(*_blocks(10, unstable=True)))
    assert not checked.stable
    assert checked.eigenvalues[0] == pytest.approx(PLANTED, rel=1e-6)


def test_hinf_norm_and_response_of_the_full_system():
    blocks = _blocks(11)
    pencil = Index1Pencil(*blocks)
    B, C = _inputs(12, feedthrough=True)
    E, S, B_hat, C_hat, D = _dense_ode(blocks, B, C)
    assert np.abs(D).max() > 0.1
    G = pencil.descriptor_system(B, C)
    # the transfer function of the full singular pencil, solved densely
    E_full = sp.block_diag([blocks[0], sp.csr_matrix((N2, N2))]).toarray()
    A_full = sp.bmat([[blocks[1], blocks[2]], [blocks[3], blocks[4]]]).toarray()
    omegas = np.array([0.0, 0.3, 2.0, 50.0])
    want = np.array([C @ np.linalg.solve(1j * w * E_full - A_full, B) for w in omegas])
    np.testing.assert_allclose(G.response(omegas), want, rtol=1e-10)
    norm = hinf_norm(G, rtol=1e-10)
    exact = dense_hinf_norm(S, B_hat, C_hat, D, E, rtol=1e-12)
    assert norm.norm == pytest.approx(exact.norm, rel=1e-8)


def _banded(n, offsets, diagonal, seed):
    rng = np.random.default_rng(seed)
    diagonals = [rng.uniform(-1, 1, n - abs(k)) for k in offsets]
    return sp.diags(diagonals, offsets) + diagonal * sp.identity(n)


def test_shifted_solves_form_no_dense_matrix():
    n1, n2 = 3000, 600
    # local coupling: random couplings fill SuperLU's factors (4.5e6 entries, 13 s here)
    rows = np.arange(n1)
    values = np.random.default_rng(13).uniform(-1, 1, n1)
    coupling = sp.csr_matrix((values, (rows, rows * n2 // n1)), shape=(n1, n2))
    pencil = Index1Pencil(
        None,
        _banded(n1, (-2, -1, 1, 2), -6.0, 14),
        coupling,
        coupling.T,
        _banded(n2, (-1, 1), -4.0, 15),
        backend="superlu",
    )
    X = np.random.default_rng(16).standard_normal((n1, 2))
    B = np.zeros((n1 + n2, 2))
    C = B.T
    dense_bytes = n1 * n1 * 8

    def peak(work):
        tracemalloc.start()
        try:
            work()
            return tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()

    # the measurement sees a dense n1 x n1 matrix, and the pencil's operations stay far below
    assert peak(lambda: pencil.A11.toarray()) >= dense_bytes
    for work in (
        lambda: pencil.solve_shifted(-1 + 2j, X),
        lambda: pencil.solve_shifted(-0.5, X, trans=True),
        lambda: pencil.apply_A(X),
        lambda: pencil.apply_A(X, trans=True),
        lambda: pencil.system(B, C),
    ):
        assert peak(work) < dense_bytes / 20


@pytest.mark.parametrize("backend", DIRECT)
def test_pickle_keeps_matrices_not_factorizations(backend):
    from lowrank.transfer import DescriptorSystem

    pencil = Index1Pencil(*_blocks(17), backend=backend, cache_size=3)
    X = np.random.default_rng(18).standard_normal((N1, 2))
    want = pencil.solve_shifted(-1 + 2j, X, True)
    again = pickle.loads(pickle.dumps(pencil))
    assert type(again) is Index1Pencil and again is not pencil
    assert again.fingerprint == pencil.fingerprint and again.backend == pencil.backend
    assert again.factorizations == 1 and again.cache_size == 3  # A22's
    np.testing.assert_allclose(again.solve_shifted(-1 + 2j, X, True), want, rtol=1e-12)
    # a worker's copy keeps one shifted factorization, although A22 is factorized
    rebuild, args = DescriptorSystem(pencil, *pencil.system(*_inputs(19))).__reduce__()
    assert rebuild(*pickle.loads(pickle.dumps(args))).pencil.cache_size == 1
    changed = list(_blocks(17))
    changed[4] = changed[4] * 2
    assert Index1Pencil(*changed).fingerprint != pencil.fingerprint


def test_bad_input():
    E11, A11, A12, A21, A22 = _blocks(20)
    singular = sp.lil_matrix(A22)
    singular[:, 0] = 0
    with pytest.raises(ValueError, match="A22 is singular: the system is not of index 1"):
        Index1Pencil(E11, A11, A12, A21, sp.csr_matrix(singular))
    with pytest.raises(ValueError, match="needs a direct backend .* got 'krylov'"):
        Index1Pencil(E11, A11, A12, A21, A22, backend="krylov")
    with pytest.raises(ValueError, match="A11 must be square"):
        Index1Pencil(E11, A11[:, :-1], A12, A21, A22)
    with pytest.raises(ValueError, match=rf"A12 has shape \({N1}, {N2 - 1}\)"):
        Index1Pencil(E11, A11, A12[:, :-1], A21, A22)
    with pytest.raises(ValueError, match="A22 is empty"):
        Index1Pencil(E11, A11, A12[:, :0], A21[:0], A22[:0, :0])
    with pytest.raises(TypeError, match="A21 must be a scipy.sparse matrix"):
        Index1Pencil(E11, A11, A12, A21.toarray(), A22)
    pencil = Index1Pencil(E11, A11, A12, A21, A22)
    with pytest.raises(ValueError, match="shape"):
        pencil.solve_shifted(-1.0, np.ones(N1 + N2))
    with pytest.raises(ValueError, match="shift must be finite"):
        pencil.solve_shifted(complex(np.nan, 1.0), np.ones(N1))
