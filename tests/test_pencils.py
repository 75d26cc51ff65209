"""Conformance of every pencil kind with dense linear algebra."""

import pickle

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

from lowrank import lradi, radi
from lowrank.linsolve import available_backends
from lowrank.pencils import LowRankUpdate, Pencil, SaddlePointPencil, SparsePencil

N_V, N_P, RANK = 40, 9, 2
SHIFTS = [0.7, -1.0 + 0.0j, -0.5 + 3.0j, -2.0 - 40.0j]


def _relative(Z, X):
    return np.linalg.norm(Z @ Z.T - X) / np.linalg.norm(X)


def assert_solutions_match_dense(
    pencil, A, E, B, C, *, riccati=True, lyapunov=True, tol=1e-13, maxiter=100
):
    """RADI and LR-ADI on ``pencil`` against dense SciPy solutions for ``A``, ``E``, to 1e-8.

    ``riccati``: both equations by `lowrank.radi`, ``A^T X E + E^T X A - E^T X B B^T X E
    + C^T C = 0`` and its dual; ``lyapunov`` (stable pencils): both Gramians by
    `lowrank.lradi`, ``A P E^T + E P A^T + B B^T = 0`` and ``A^T Q E + E^T Q A + C^T C =
    0``.  SciPy's balancing fails on some of these pencils ("eigenvalues too close to the
    imaginary axis"); unbalanced, the dense solutions have relative residuals of 1e-14.
    """
    if riccati:
        X = sla.solve_continuous_are(A, B, C.T @ C, np.eye(B.shape[1]), e=E, balanced=False)
        Y = sla.solve_continuous_are(A.T, C.T, B @ B.T, np.eye(C.shape[0]), e=E.T, balanced=False)
        for trans, want in ((True, X), (False, Y)):
            result = radi(pencil, B, C, trans=trans, tol=tol, maxiter=maxiter)
            assert result.converged and _relative(result.Z, want) < 1e-8
    if lyapunov:
        E_inv = np.linalg.inv(E)
        P = sla.solve_continuous_lyapunov(E_inv @ A, -E_inv @ B @ B.T @ E_inv.T)
        Q = E_inv.T @ sla.solve_continuous_lyapunov((E_inv @ A).T, -C.T @ C) @ E_inv
        for trans, F, want in ((False, B, P), (True, C.T, Q)):
            result = lradi(pencil, F, trans=trans, tol=tol, maxiter=maxiter)
            assert result.converged and _relative(result.Z, want) < 1e-8


def assert_matches_dense(pencil, A, E, *, seed=2):
    """A pencil without constraints (``project`` the identity) against dense ``A``, ``E``.

    Products and shifted solves (at ``SHIFTS``; real, complex and one-column blocks, both
    directions) to 1e-10, a real shift and block giving a real result.
    """
    assert isinstance(pencil, Pencil) and pencil.n == A.shape[0]
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((pencil.n, 3))
    Xc = X + 1j * rng.standard_normal((pencil.n, 3))
    for trans in (False, True):
        op = lambda M, trans=trans: M.T if trans else M  # noqa: E731
        np.testing.assert_allclose(pencil.apply_A(X, trans), op(A) @ X, atol=1e-12)
        np.testing.assert_allclose(pencil.apply_A(Xc, trans), op(A) @ Xc, atol=1e-12)
        np.testing.assert_allclose(pencil.apply_E(X, trans), op(E) @ X, atol=1e-12)
        for shift in SHIFTS:
            for rhs in (X, Xc, X[:, 0]):
                got = pencil.solve_shifted(shift, rhs, trans)
                want = np.linalg.solve(op(A + shift * E), rhs)
                assert got.shape == rhs.shape
                assert np.iscomplexobj(got) == (complex(shift).imag != 0 or rhs is Xc)
                np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10 * abs(want).max())
    np.testing.assert_array_equal(pencil.project(X), X)
    np.testing.assert_array_equal(pencil.project(X, trans=True), X)


DIRECT = [name for name in available_backends() if name != "krylov"]


def _matrices(seed=0):
    """Non-symmetric A, SPD E, full-rank J (sparse) of a small saddle-point problem."""
    rng = np.random.default_rng(seed)
    A = sp.random(N_V, N_V, density=0.15, random_state=rng) - 4 * sp.identity(N_V)
    G = sp.random(N_V, N_V, density=0.05, random_state=rng)
    E = G @ G.T + sp.identity(N_V)
    J = sp.random(N_P, N_V, density=0.2, random_state=rng) + sp.eye(N_P, N_V)
    U = rng.standard_normal((N_V, RANK))
    V = rng.standard_normal((N_V, RANK))
    return sp.csr_matrix(E), sp.csr_matrix(A), sp.csr_matrix(J), U, V


def _dense_model(kind, E, A, J, U, V):
    """Return dense (E, A, Theta, Pi): Theta an orthonormal basis of the solution space."""
    E = np.eye(N_V) if kind.startswith("identity") else E.toarray()
    A = A.toarray()
    if kind.endswith("update"):
        A = A - U @ V.T
    if kind.startswith("saddle"):
        J = J.toarray()
        Theta = sla.null_space(J)
        Einv_Jt = np.linalg.solve(E, J.T)
        Pi = np.eye(N_V) - Einv_Jt @ np.linalg.solve(J @ Einv_Jt, J)
    else:
        Theta, Pi = np.eye(N_V), np.eye(N_V)
    return E, A, Theta, Pi


def _pencil(kind, E, A, J, U, V, backend):
    if kind.startswith("saddle"):
        parent = SaddlePointPencil(E, A, J, backend=backend)
    else:
        parent = SparsePencil(None if kind.startswith("identity") else E, A, backend=backend)
    return LowRankUpdate(parent, U, V) if kind.endswith("update") else parent


KINDS = ["sparse", "identity", "saddle", "sparse_update", "saddle_update"]


@pytest.mark.parametrize("backend", DIRECT)
@pytest.mark.parametrize("kind", KINDS)
def test_conformance(kind, backend):
    E, A, J, U, V = _matrices()
    pencil = _pencil(kind, E, A, J, U, V, backend)
    Ed, Ad, Theta, Pi = _dense_model(kind, E, A, J, U, V)
    assert isinstance(pencil, Pencil)
    assert pencil.n == N_V
    rng = np.random.default_rng(1)
    X = rng.standard_normal((N_V, 3))
    Xc = X + 1j * rng.standard_normal((N_V, 3))
    for trans in (False, True):
        op = lambda M, trans=trans: M.T if trans else M  # noqa: E731
        np.testing.assert_allclose(pencil.apply_A(X, trans), op(Ad) @ X, atol=1e-12)
        np.testing.assert_allclose(pencil.apply_E(X, trans), op(Ed) @ X, atol=1e-12)
        for shift in SHIFTS:
            M = op(Ad + shift * Ed)
            for rhs in (X, Xc, X[:, 0]):
                got = pencil.solve_shifted(shift, rhs, trans)
                # V = Theta y with Theta^T M Theta y = Theta^T rhs: the solve on ker J
                want = Theta @ np.linalg.solve(Theta.T @ M @ Theta, Theta.T @ rhs)
                assert got.shape == rhs.shape
                np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10 * abs(want).max())
    np.testing.assert_allclose(pencil.project(X), Pi.T @ X, atol=1e-12)
    np.testing.assert_allclose(pencil.project(X, trans=True), Pi @ X, atol=1e-12)
    np.testing.assert_allclose(pencil.project(Xc[:, 0]), Pi.T @ Xc[:, 0], atol=1e-12)


@pytest.mark.parametrize("kind", ["saddle", "saddle_update"])
def test_saddle_solutions_in_kernel(kind):
    E, A, J, U, V = _matrices(2)
    pencil = _pencil(kind, E, A, J, U, V, None)
    X = np.random.default_rng(3).standard_normal((N_V, 2))
    for trans in (False, True):
        Z = pencil.solve_shifted(-1 + 5j, X, trans)
        assert np.linalg.norm(J @ Z) <= 1e-12 * np.linalg.norm(Z)
    assert np.linalg.norm(J @ pencil.project(X, trans=True)) <= 1e-12 * np.linalg.norm(X)


@pytest.mark.parametrize("kind", KINDS)
def test_inputs_not_modified(kind):
    E, A, J, U, V = _matrices(4)
    originals = [M.copy() for M in (E, A, J)] + [U.copy(), V.copy()]
    pencil = _pencil(kind, E, A, J, U, V, None)
    X = np.random.default_rng(5).standard_normal((N_V, 2))
    X0 = X.copy()
    for trans in (False, True):
        pencil.solve_shifted(-1 + 2j, X, trans)
        pencil.apply_A(X, trans)
        pencil.apply_E(X, trans)
        pencil.project(X, trans)
    np.testing.assert_array_equal(X, X0)
    for M, M0 in zip((E, A, J), originals[:3], strict=True):
        assert (M != M0).nnz == 0
    np.testing.assert_array_equal(U, originals[3])
    np.testing.assert_array_equal(V, originals[4])


def test_factorization_reused_across_columns_and_transposes():
    E, A, J, U, V = _matrices(6)
    pencil = SaddlePointPencil(E, A, J, backend="superlu")
    X = np.ones((N_V, 4))
    for trans in (False, True, False):
        pencil.solve_shifted(-1 + 1j, X, trans)
        pencil.solve_shifted(-1 + 1j, X[:, 0], trans)
    assert pencil.factorizations == 1
    update = LowRankUpdate(pencil, U, V)
    update.solve_shifted(-1 + 1j, X, True)
    assert update.factorizations == 1
    pencil.solve_shifted(-2.0, X)
    assert pencil.factorizations == 2


def test_bad_input():
    E, A, J, U, V = _matrices(7)
    with pytest.raises(ValueError, match="square"):
        SparsePencil(None, A[:, :-1])
    with pytest.raises(ValueError, match="E has shape"):
        SparsePencil(E[:-1, :-1], A)
    with pytest.raises(ValueError, match="J has shape"):
        SaddlePointPencil(E, A, J[:, :-1])
    with pytest.raises(TypeError, match="sparse"):
        SparsePencil(None, A.toarray())
    bad = A.copy()
    bad.data[0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        SparsePencil(E, bad)
    redundant = sp.vstack([J, J[:1]])  # rank deficient: [[E, J^T], [J, 0]] singular
    with pytest.raises(ValueError, match=r"\[\[E, J\^T\], \[J, 0\]\] is singular"):
        SaddlePointPencil(E, A, redundant)
    pencil = SaddlePointPencil(E, A, J)
    with pytest.raises(ValueError, match="shape"):
        pencil.solve_shifted(-1.0, np.ones(N_V + 1))
    with pytest.raises(ValueError, match="non-finite"):
        pencil.solve_shifted(-1.0, np.full(N_V, np.inf))
    with pytest.raises(ValueError, match="shift must be finite"):
        pencil.solve_shifted(complex(np.nan, 1.0), np.ones(N_V))
    with pytest.raises(ValueError, match="equal shapes"):
        LowRankUpdate(pencil, U, V[:, :1])
    with pytest.raises(ValueError, match="unknown backend"):
        SparsePencil(E, A, backend="nonsense")


def test_singular_shift_raises():
    E, A, J, U, V = _matrices(8)
    pencil = SparsePencil(None, sp.csr_matrix(np.diag(np.arange(1.0, N_V + 1))))
    with pytest.raises(np.linalg.LinAlgError, match="singular"):
        pencil.solve_shifted(-3.0, np.ones(N_V))


# ----------------------------------------------------------------------------------------
# A pencil written against the protocol only


class DensePencil:
    """Dense ``E``, ``A`` and one scipy LU per shift: nothing but the protocol."""

    def __init__(self, E, A):
        self.E, self.A = E, A
        self.n = A.shape[0]
        self.factorizations = 0
        self._lu = {}

    def apply_A(self, X, trans=False):
        return (self.A.T if trans else self.A) @ X

    def apply_E(self, X, trans=False):
        return (self.E.T if trans else self.E) @ X

    def solve_shifted(self, shift, X, trans=False):
        # the protocol: a real shift (also as a complex number) solves in real arithmetic
        key = complex(shift) if complex(shift).imag else complex(shift).real
        if key not in self._lu:
            self._lu[key] = sla.lu_factor(self.A + key * self.E)
            self.factorizations += 1
        return sla.lu_solve(self._lu[key], X, trans=1 if trans else 0)

    def project(self, X, trans=False):
        return X


class WithoutFactorizations:
    """The protocol as declared before ``factorizations`` was a member."""

    def __init__(self, E, A):
        self._dense = DensePencil(E, A)
        self.n = self._dense.n

    def __getattr__(self, name):
        if name == "factorizations":
            raise AttributeError(name)
        return getattr(self._dense, name)


def _stable_descriptor(n=30, seed=11):
    """Dense SPD ``E`` and ``A = -(SPD) + skew``: every eigenvalue of (E, A) is stable."""
    rng = np.random.default_rng(seed)
    G, H, S = rng.standard_normal((3, n, n)) / np.sqrt(n)
    E = np.eye(n) + G @ G.T
    A = -(np.eye(n) + H @ H.T) + 3 * (S - S.T)
    B = rng.standard_normal((n, 2))
    C = rng.standard_normal((3, n))
    return E, A, B, C


def test_user_pencil_runs_the_solvers():
    from lowrank import lradi, radi
    from lowrank.hinf import hinf_norm
    from lowrank.stability import stability
    from lowrank.transfer import DescriptorSystem

    E, A, B, C = _stable_descriptor()
    ours = DensePencil(E, A)
    assert isinstance(ours, Pencil)
    reference = SparsePencil(sp.csr_matrix(E), sp.csr_matrix(A), backend="superlu")

    def gram(result):
        return result.Z @ result.Z.T

    for solve in (
        lambda p: lradi(p, B, tol=1e-11),
        lambda p: radi(p, B, C, tol=1e-11),
        lambda p: radi(p, B, C, trans=True, tol=1e-11),
    ):
        got, want = solve(ours), solve(reference)
        assert got.converged and got.factorizations > 0
        scale = np.abs(gram(want)).max()
        np.testing.assert_allclose(gram(got), gram(want), atol=1e-8 * scale)
    checked = stability(ours)
    assert checked.stable and checked.factorizations > 0
    np.testing.assert_allclose(checked.eigenvalues, stability(reference).eigenvalues, rtol=1e-8)
    # Rayleigh quotients of Ritz vectors to the test's tol = 1e-4 (5e-6 measured)
    exact = sla.eigvals(A, E)
    assert checked.eigenvalues[0].real == pytest.approx(exact.real.max(), rel=2e-5)
    norm = hinf_norm(DescriptorSystem(ours, B, C), rtol=1e-8)
    want = hinf_norm(DescriptorSystem(reference, B, C), rtol=1e-8)
    assert norm.norm == pytest.approx(want.norm, rel=1e-7)
    assert norm.factorizations > 0


def test_a_pencil_without_factorizations_is_refused():
    from lowrank.transfer import DescriptorSystem

    E, A, B, C = _stable_descriptor(8)
    old = WithoutFactorizations(E, A)
    assert not isinstance(old, Pencil)
    with pytest.raises(TypeError, match="'factorizations'"):
        DescriptorSystem(old, B, C)


# ----------------------------------------------------------------------------------------
# Pickling and block diagonals


@pytest.mark.parametrize("backend", DIRECT)
@pytest.mark.parametrize("kind", KINDS)
def test_pickle_keeps_matrices_not_factorizations(kind, backend):
    E, A, J, U, V = _matrices(9)
    pencil = _pencil(kind, E, A, J, U, V, backend)
    pencil.cache_size = 3
    X = np.random.default_rng(10).standard_normal((N_V, 2))
    want = pencil.solve_shifted(-1 + 2j, X, True)  # a factorization in the pencil
    again = pickle.loads(pickle.dumps(pencil))
    assert type(again) is type(pencil) and again is not pencil
    assert again.fingerprint == pencil.fingerprint
    assert again.factorizations == 0 and again.cache_size == 3
    root = again.parent if kind.endswith("update") else again
    assert root.backend == (pencil.parent if kind.endswith("update") else pencil).backend
    np.testing.assert_allclose(again.solve_shifted(-1 + 2j, X, True), want, rtol=1e-12)


def test_cache_size_changes_only_before_factorizations():
    E, A, J, U, V = _matrices(12)
    pencil = SparsePencil(E, A, backend="superlu")
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="positive integer"):
            pencil.cache_size = bad
    pencil.solve_shifted(-1.0, np.ones(N_V))
    with pytest.raises(ValueError, match="after factorizations"):
        pencil.cache_size = 1
    assert pencil.cache_size == 8


@pytest.mark.parametrize("first", ["sparse", "identity", "saddle"])
@pytest.mark.parametrize("second", ["sparse", "saddle"])
def test_block_diag(first, second):
    E, A, J, U, V = _matrices(13)
    E2, A2, J2, _, _ = _matrices(14)
    one = _pencil(first, E, A, J, U, V, "superlu")
    two = _pencil(second, E2, A2, J2, U, V, "superlu")
    both = one.block_diag(two, backend="superlu")
    constrained = "saddle" in (first, second)
    assert type(both) is (SaddlePointPencil if constrained else SparsePencil)
    assert both.n == 2 * N_V
    X = np.random.default_rng(15).standard_normal((2 * N_V, 2))
    for trans in (False, True):
        got = both.solve_shifted(-1 + 3j, X, trans)
        np.testing.assert_allclose(got[:N_V], one.solve_shifted(-1 + 3j, X[:N_V], trans))
        np.testing.assert_allclose(got[N_V:], two.solve_shifted(-1 + 3j, X[N_V:], trans))
    np.testing.assert_allclose(both.project(X)[N_V:], two.project(X[N_V:]))
    if constrained:
        assert both.n_p == sum(p.n_p for p in (one, two) if hasattr(p, "n_p"))
    with pytest.raises(TypeError, match="block_diag needs a SparsePencil"):
        one.block_diag(LowRankUpdate(two, U, V))


def test_descriptor_system_rebuilds_the_pencil_with_one_factorization():
    from lowrank.transfer import DescriptorSystem

    E, A, J, U, V = _matrices(16)
    B, C = U, V.T
    system = DescriptorSystem(LowRankUpdate(SaddlePointPencil(E, A, J), U, V), B, C)
    rebuild, args = system.__reduce__()
    copy = rebuild(*pickle.loads(pickle.dumps(args)))
    assert copy.pencil is not system.pencil and copy.pencil.cache_size == 1
    assert copy.pencil.fingerprint == system.pencil.fingerprint
    assert rebuild(*args) is copy  # a worker keeps the system of a token


def _every_pencil_class():
    """``{name: (pencil, its stored matrices by attribute)}``, one of each class."""
    from lowrank import Index1Pencil, SecondOrderPencil

    E, A, J, U, V = _matrices(7)
    sparse = SparsePencil(E, A)
    identity = SparsePencil(None, A)
    saddle = SaddlePointPencil(E, A, J)
    update = LowRankUpdate(sparse, U, V)
    n2 = 6
    A22 = sp.csr_matrix(sp.random(n2, n2, density=0.3, random_state=1) - 4 * sp.identity(n2))
    A12 = sp.csr_matrix(sp.random(N_V, n2, density=0.1, random_state=2))
    index1 = Index1Pencil(None, A, A12, A12.T, A22)
    second = SecondOrderPencil(E, None, E)
    pencils = {
        "sparse": (sparse, ("A", "E")),
        "identity": (identity, ("A", "E")),
        "saddle": (saddle, ("A", "E", "J")),
        "update": (update, ("U", "V")),
        "index1": (index1, ("E11", "A11", "A12", "A21", "A22")),
        "second_order": (second, ("M", "D", "K")),
    }
    return pencils, (E, A, J, U, V)


def _stored_arrays(M):
    return (M.data, M.indices, M.indptr) if sp.issparse(M) else (M,)


def test_pencil_matrices_are_read_only():
    """An in-place change would leave the fingerprint and the factorizations stale."""
    pencils, inputs = _every_pencil_class()
    for name, (pencil, attributes) in pencils.items():
        for attribute in attributes:
            for array in _stored_arrays(getattr(pencil, attribute)):
                assert not array.flags.writeable, (name, attribute)
                with pytest.raises(ValueError, match="read-only"):
                    array[:1] = 0
        assert "read-only" in type(pencil).__doc__, name
    # the pencils hold copies: the caller's matrices stay writeable
    for M in inputs:
        assert all(array.flags.writeable for array in _stored_arrays(M))


def test_a_tested_pencil_cannot_be_changed_in_place():
    from lowrank.stability import stability

    E, A, _, _, _ = _matrices(8)
    pencil = SparsePencil(E, A)
    before = pencil.fingerprint
    assert stability(pencil).stable
    with pytest.raises(ValueError, match="read-only"):
        pencil.A.data[:] = -pencil.A.data
    assert pencil.fingerprint == before == SparsePencil(E, A).fingerprint
    assert stability(SparsePencil(E, -A)).stable is False
