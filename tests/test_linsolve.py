"""Shifted-solve backends against dense linear algebra."""

import numpy as np
import pytest
import scipy.sparse as sp

from lowrank import factored_norm, radi, riccati_residual
from lowrank.errors import KrylovConvergenceError
from lowrank.gallery import mac_stokes
from lowrank.linsolve import (
    DEFAULT_BACKEND,
    DirectSolver,
    Krylov,
    Pardiso,
    ShiftedSolver,
    SuperLU,
    available_backends,
    get_backend,
    shifted_solver,
)
from lowrank.pencils import SaddlePointPencil

DIRECT = [name for name in available_backends() if name != "krylov"]
N = 50


def _family(seed=0):
    """Non-symmetric K0 with a non-symmetric pattern, K1 with a different pattern."""
    rng = np.random.default_rng(seed)
    K0 = sp.random(N, N, density=0.1, random_state=rng) + 3 * sp.identity(N)
    K1 = sp.random(N, N, density=0.05, random_state=rng) + sp.identity(N)
    return sp.csr_matrix(K0), sp.csr_matrix(K1)


@pytest.mark.parametrize("backend", DIRECT)
def test_direct_solves_match_dense(backend):
    K0, K1 = _family()
    solver = ShiftedSolver(K0, K1, backend=backend)
    rng = np.random.default_rng(1)
    X = rng.standard_normal((N, 3))
    for shift in (0.0, 2.5, -1 + 4j, 0.3 - 100j):
        K = (K0 + shift * K1).toarray()
        for trans in (False, True):
            Kt = K.T if trans else K
            for rhs in (X, X + 1j * X[::-1], X[:, 1]):
                got = solver.solve(shift, rhs, trans)
                np.testing.assert_allclose(got, np.linalg.solve(Kt, rhs), rtol=1e-11, atol=1e-13)
                assert np.iscomplexobj(got) == (np.iscomplexobj(rhs) or complex(shift).imag != 0)
    np.testing.assert_allclose(solver.matrix(-1 + 4j).toarray(), (K0 + (-1 + 4j) * K1).toarray())


def test_superlu_one_factorization_per_shift():
    K0, K1 = _family(2)
    solver = ShiftedSolver(K0, K1, backend="superlu", cache_size=2)
    X = np.ones((N, 2))
    for trans in (False, True, False):
        solver.solve(-1 + 1j, X, trans)
        solver.solve(-1 + 1j, X[:, 0] + 1j, trans)
    assert solver.factorizations == 1
    solver.solve(-2.0, X)
    solver.solve(-3.0, X)  # evicts -1 + 1j (least recently used)
    solver.solve(-2.0, X)
    assert solver.factorizations == 3
    solver.solve(-1 + 1j, X)
    assert solver.factorizations == 4


@pytest.mark.skipif("pardiso" not in available_backends(), reason="py-mkl-pardiso missing")
def test_pardiso_reuses_analysis():
    K0, K1 = _family(3)
    solver = ShiftedSolver(K0, K1, backend="pardiso", cache_size=2)
    X = np.ones(N)
    shifts = [-1 + 1j * k for k in range(6)]
    for shift in shifts:
        for trans in (False, True):
            V = solver.solve(shift, X, trans)
            K = (K0 + shift * K1).toarray()
            np.testing.assert_allclose((K.T if trans else K) @ V, X, atol=1e-12)
    # a transposed solve needs its own numerical factorization with this binding,
    # but evicted factorizations are recycled: at most cache_size symbolic analyses
    # per arithmetic (the first shift is real)
    assert solver.factorizations == 2 * len(shifts)
    assert solver.analyses <= 2 * solver.cache_size


@pytest.mark.skipif("pardiso" not in available_backends(), reason="py-mkl-pardiso missing")
def test_pardiso_cache_grows_only_for_recurring_shifts():
    K0, K1 = _family(3)
    solver = ShiftedSolver(K0, K1, backend="pardiso", cache_size=4)
    X = np.ones(N)
    shifts = [-1 + 1j * k for k in range(1, 7)]

    def check(shift):
        V = solver.solve(shift, X)
        np.testing.assert_allclose((K0 + shift * K1) @ V, X, atol=1e-12)

    for shift in shifts:  # new shifts: each refactors the one factorization
        check(shift)
    assert solver.analyses == 1 and len(solver._cache) == 1
    for shift in shifts[-3:]:  # two of these recur after their eviction: kept now
        check(shift)
    assert solver.analyses == 3 and len(solver._cache) == 3
    factorizations = solver.factorizations
    for shift in shifts[-3:]:
        check(shift)
    assert solver.factorizations == factorizations


@pytest.mark.skipif("pardiso" not in available_backends(), reason="py-mkl-pardiso missing")
def test_pardiso_two_level_only_without_zero_diagonal():
    K0, K1 = _family(5)
    n_p = 5
    J = sp.random(n_p, N, density=0.3, random_state=np.random.default_rng(6)) + sp.eye(n_p, N)
    bordered = sp.bmat([[K0, J.T], [J, None]], format="csr")
    mass = sp.bmat([[K1, None], [None, sp.csr_matrix((n_p, n_p))]], format="csr")
    for K0_, K1_, two_level in ((K0, K1, 1), (bordered, mass, 0)):
        solver = ShiftedSolver(K0_, K1_, backend="pardiso")
        X = np.ones(K0_.shape[0])
        V = solver.solve(-1 + 2j, X)
        np.testing.assert_allclose((K0_ + (-1 + 2j) * K1_) @ V, X, atol=1e-12)
        fact = next(iter(solver._cache.values()))[0]
        assert fact.solver.get_iparm()[23] == two_level


def _saddle(rng, convection):
    """Bordered ``[[F, J^T], [J, 0]]`` with F's stored pattern fixed, values ``convection``."""
    n_p = 6
    F = sp.random(N, N, density=0.08, random_state=np.random.default_rng(9)) + 4 * sp.identity(N)
    F = sp.csr_matrix(F)
    F.data = F.data * (1 + convection * rng.standard_normal(F.nnz))
    F.data[: N // 3] *= convection != 0  # stored zeros while there is no convection
    J = sp.csr_matrix(sp.eye(n_p, N) + sp.eye(n_p, N, k=n_p))
    return sp.bmat([[F, J.T], [J, sp.csr_matrix((n_p, n_p))]], format="csr")


@pytest.mark.parametrize("backend", DIRECT)
def test_direct_solver_refactors_on_the_stored_pattern(backend):
    """Later matrices are nonzero where the first stores zeros; one PARDISO analysis."""
    rng = np.random.default_rng(10)
    first = _saddle(rng, 0.0)
    assert (first.data == 0).any()
    solver = DirectSolver(first, backend=backend)
    X = rng.standard_normal((first.shape[0], 2))
    analyses = solver.analyses  # the stages PARDISO tried on the first matrix
    for step in range(4):
        K = first if step == 0 else _saddle(rng, 0.3)
        if step:
            solver.refactor(K)
        V = solver.solve(X)
        np.testing.assert_allclose(V, np.linalg.solve(K.toarray(), X), rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(
            solver.solve(X[:, 0], trans=True),
            np.linalg.solve(K.toarray().T, X[:, 0]),
            rtol=1e-10,
            atol=1e-12,
        )
    assert solver.method.startswith(backend)
    if backend == "pardiso":  # K^T too is refactorized numerically on that analysis
        assert solver.analyses == analyses
    else:
        assert solver.factorizations == 4


@pytest.mark.parametrize("backend", DIRECT)
def test_non_finite_right_hand_side_is_refused_without_fallback(backend):
    K0, K1 = _family(12)
    solver = ShiftedSolver(K0, K1, backend=backend)
    X = np.ones(N)
    X[3] = np.inf
    with pytest.raises(ValueError, match="1 non-finite entries"):
        solver.solve(1.0, X)
    assert solver.method == (backend if backend == "superlu" else "pardiso")
    assert solver.factorizations == 0


def test_refactor_refuses_entries_outside_the_pattern():
    K0, K1 = _family(11)
    solver = DirectSolver(K0, backend="superlu")
    outside = sp.csr_matrix(K0 + sp.csr_matrix(([1.0], ([0], [N - 1])), shape=(N, N)))
    if K0[0, N - 1] == 0 and K0[N - 1, 0] == 0:
        with pytest.raises(ValueError, match=rf"entry \(0, {N - 1}\) lies outside"):
            solver.refactor(outside)
    shifted = ShiftedSolver(K0, K1, backend="superlu")
    with pytest.raises(ValueError, match="needs K1 exactly when"):
        shifted.refactor(K0)
    shifted.refactor(2 * K0, K1)
    np.testing.assert_allclose(
        shifted.solve(1.0, np.ones(N)), np.linalg.solve((2 * K0 + K1).toarray(), np.ones(N))
    )


@pytest.mark.parametrize("backend", DIRECT)
def test_singular_matrix_raises(backend):
    K0 = sp.csr_matrix(np.diag(np.r_[np.ones(N - 1), 0.0]))
    solver = ShiftedSolver(K0, backend=backend)
    with pytest.raises(np.linalg.LinAlgError, match="singular"):
        solver.solve(0.0, np.ones(N))
    # a singular shift, on which every fallback failed too, leaves the backend as it was
    K1 = sp.csr_matrix(np.diag(np.r_[np.zeros(N - 1), 1.0]))
    solver = ShiftedSolver(K0, K1, backend=backend)
    with pytest.raises(np.linalg.LinAlgError, match="singular"):
        solver.solve(0.0, np.ones(N))
    assert solver.method == backend
    np.testing.assert_allclose(solver.solve(2.0, np.ones(N)), np.r_[np.ones(N - 1), 0.5])
    assert solver.method == backend


def _mac_bordered(n):
    E, A, J, B, _ = mac_stokes(n)
    zero = sp.csr_matrix((J.shape[0], J.shape[0]))
    K0 = sp.bmat([[A, J.T], [J, zero]], format="csr")
    K1 = sp.bmat([[E, None], [None, zero]], format="csr")
    return K0, K1, np.vstack([B, np.zeros((J.shape[0], B.shape[1]))])


@pytest.mark.skipif("pardiso" not in available_backends(), reason="py-mkl-pardiso missing")
def test_pardiso_falls_back_to_superlu_once():
    """PARDISO's own METIS order perturbs 1023 pivots at 32 x 32 MAC cells; solves fail."""
    K0, K1, X = _mac_bordered(32)
    solver = ShiftedSolver(K0, K1, backend=Pardiso(iparm={4: 0}))
    reference = ShiftedSolver(K0, K1, backend="superlu")
    for shift in (-1 + 10j, -2.0):
        for trans in (False, True):
            want = reference.solve(shift, X, trans)
            assert np.linalg.norm(solver.solve(shift, X, trans) - want) <= 1e-10 * np.linalg.norm(
                want
            )
    assert solver.method == "superlu"
    # two failed PARDISO factorizations (both of its orders), then one SuperLU per shift
    assert solver.factorizations == 2 + 2


def test_cache_memory_limit_keeps_newest():
    K0, K1 = _family(4)
    solver = ShiftedSolver(K0, K1, backend="superlu", cache_size=8, cache_mb=1e-6)
    for shift in (1.0, 2.0, 3.0):
        solver.solve(shift, np.ones(N))
    assert len(solver._cache) == 1
    solver.solve(3.0, np.ones(N))
    assert solver.factorizations == 3


def test_backend_selection():
    assert DEFAULT_BACKEND in available_backends()
    assert isinstance(get_backend("superlu"), SuperLU)
    custom = SuperLU(permc_spec="COLAMD")
    assert get_backend(custom) is custom
    assert isinstance(get_backend("krylov"), Krylov)
    with pytest.raises(ValueError, match="unknown backend"):
        get_backend("umfpack")
    with pytest.raises(ValueError, match="direct backend"):
        ShiftedSolver(*_family(), backend="krylov")
    if "pardiso" in available_backends():
        assert isinstance(get_backend("pardiso"), Pardiso)


@pytest.fixture(scope="module")
def channel():
    from benchmarks.linsolve import channel_problem

    return channel_problem(refine=2)


@pytest.mark.skipif("pardiso" not in available_backends(), reason="py-mkl-pardiso missing")
def test_pardiso_ordering_avoids_zero_pivots(channel):
    K0, K1 = channel.bordered()
    nv = channel.A.shape[0]
    X = np.random.default_rng(7).standard_normal((K0.shape[0], 3))
    perturbed = {}
    for name, backend in (("ours", Pardiso()), ("pardiso's", Pardiso(iparm={4: 0}))):
        solver = ShiftedSolver(K0, K1, backend=backend)
        for shift in (-1 + 10j, -2.0):
            V = solver.solve(shift, X)
            np.testing.assert_allclose((K0 + shift * K1) @ V, X, atol=1e-11)
        fact = next(iter(solver._cache.values()))[0]
        perturbed[name] = fact.solver.get_iparm()[13], solver.refinements
        assert solver.method == "pardiso, matched order"  # no fallback on these matrices
    order = ShiftedSolver(K0, K1)._pattern.ordering()
    assert sorted(order) == list(range(K0.shape[0]))
    # every pressure is eliminated after at least one of its velocities
    position = np.argsort(order)
    J = sp.csr_matrix(K0[nv:, :nv])
    first = [position[J.indices[J.indptr[q] : J.indptr[q + 1]]].min() for q in range(J.shape[0])]
    assert np.all(position[nv:] > first)
    assert perturbed["ours"] == (0, 0)
    assert perturbed["pardiso's"][0] > 0 and perturbed["pardiso's"][1] > 0


def test_default_backend_solves_mac_stokes():
    """The MAC divergence makes exact zero pivots of a matched order, see _Pattern.ordering.

    At 10 cells (the smallest grid where PARDISO's solves on the matched order failed
    their check, at 4 of these shifts) the default backend must solve as SuperLU does.
    """
    E, A, J, B, _ = mac_stokes(10)
    pencil = SaddlePointPencil(E, A, J)
    reference = SaddlePointPencil(E, A, J, backend="superlu")
    for shift in (-1 + 1j, -0.1 + 100j, -10 + 1j, -100 + 100j, -1.0):
        for trans in (False, True):
            want = reference.solve_shifted(shift, B, trans)
            got = pencil.solve_shifted(shift, B, trans)
            assert np.linalg.norm(got - want) <= 1e-10 * np.linalg.norm(want)
    if DEFAULT_BACKEND == "pardiso":
        # the first factorization chose the complete order, later shifts used it
        assert pencil._solver.method == "pardiso, complete order"
        assert pencil._solver.factorizations == 10 + 1
        assert pencil._solver.refinements == 0
        fact = next(iter(pencil._solver._cache.values()))[0]
        assert fact.solver.get_iparm()[13] == 0


def test_default_backend_radi_on_mac_stokes():
    """29 cells: the smallest grid where the control RADI failed on the matched order."""
    E, A, J, B, C = mac_stokes(29)
    solutions = {}
    for backend in (DEFAULT_BACKEND, "superlu"):
        pencil = SaddlePointPencil(E, A, J, backend=backend)
        result = radi(pencil, B, C, trans=True, tol=1e-10)
        assert result.converged
        residual = riccati_residual(pencil, result.Z, B, C, trans=True)
        solutions[backend] = result, residual
    (ours, res), (superlu, res_superlu) = solutions.values()
    assert res <= 1e-10 and res_superlu <= 1e-10
    # solves equal to rounding can still pick different late shifts where two
    # candidates nearly tie (measured: 15 equal shifts, then -2427 against -582, final
    # residuals 3.1e-11 and 8.7e-11; on another BLAS 17 against 18 steps), so the
    # step counts may differ by one and the factors agree to the tolerance
    assert abs(ours.iterations - superlu.iterations) <= 1
    Z = np.hstack([ours.Z, superlu.Z])
    signs = np.diag(np.r_[np.ones(ours.Z.shape[1]), -np.ones(superlu.Z.shape[1])])
    assert factored_norm(Z, signs) <= 1e-8 * factored_norm(superlu.Z, np.eye(superlu.Z.shape[1]))


@pytest.mark.parametrize("schur", ["lsc", "pcd", "al"])
def test_krylov_oseen_matches_direct(channel, schur):
    p = channel
    K0, K1 = p.bordered()
    options = {
        "lsc": {},
        "pcd": {"Mp": p.Mp, "Lp": p.Lp, "Fp": p.Fp},
        "al": {"Mp": p.Mp, "Lp": p.Lp, "gamma": 0.1, "nu": 1e-2},
    }[schur]
    solver = shifted_solver(K0, K1, backend=Krylov(rtol=1e-10, **options), nv=p.A.shape[0])
    direct = shifted_solver(K0, K1, backend="superlu")
    x = np.random.default_rng(5).standard_normal(K0.shape[0])
    for shift in (-1 + 10j, -1 + 1000j):
        for trans in (False, True):
            V = solver.solve(shift, x, trans)
            ref = direct.solve(shift, x, trans)
            assert np.linalg.norm(V - ref) <= 1e-7 * np.linalg.norm(ref)
    assert solver.factorizations == 4
    assert all(0 < k < solver.options.maxiter for k in solver.iterations)


def test_krylov_augmented_lagrangian_needs_pressure_matrices(channel):
    K0, K1 = channel.bordered()
    with pytest.raises(ValueError, match="Mp and Lp"):
        Krylov(gamma=0.1).solver(K0, K1, nv=channel.A.shape[0])


def test_krylov_pencil_and_not_converged(channel):
    p = channel
    pencil = SaddlePointPencil(p.E, p.A, p.J, backend=Krylov(rtol=1e-11))
    reference = SaddlePointPencil(p.E, p.A, p.J, backend="superlu")
    X = np.random.default_rng(6).standard_normal((p.A.shape[0], 2))
    np.testing.assert_allclose(pencil.project(X), reference.project(X), atol=1e-8)
    V = pencil.solve_shifted(-1 + 100j, X)
    np.testing.assert_allclose(V, reference.solve_shifted(-1 + 100j, X), atol=1e-8)
    K0, K1 = p.bordered()
    weak = Krylov(rtol=1e-12, maxiter=3, restart=3).solver(K0, K1, nv=p.A.shape[0])
    with pytest.raises(KrylovConvergenceError, match="residual") as info:
        weak.solve(-1 + 10j, np.ones(K0.shape[0]))
    assert info.value.residual > 1e-12
    assert info.value.result.shape[0] == p.A.shape[0] + p.J.shape[0]


@pytest.mark.slow
def test_backends_agree_on_the_fenics_model():
    from benchmarks.linsolve import fenics_problem

    p = fenics_problem()
    X = np.random.default_rng(7).standard_normal((p.A.shape[0], 2))
    pencils = {
        name: SaddlePointPencil(p.E, p.A, p.J, backend=name)
        for name in available_backends()
        if name != "krylov"
    }
    pencils["krylov"] = SaddlePointPencil(p.E, p.A, p.J, backend=Krylov(rtol=1e-12))
    reference = pencils.pop("superlu")
    for shift in (-1 + 100j, -1 + 1000j):
        for trans in (False, True):
            want = reference.solve_shifted(shift, X, trans)
            assert np.linalg.norm(p.J @ want) <= 1e-12 * np.linalg.norm(want)
            for pencil in pencils.values():
                got = pencil.solve_shifted(shift, X, trans)
                assert np.linalg.norm(got - want) <= 1e-8 * np.linalg.norm(want)


def test_krylov_augmented_lagrangian_on_the_cylinder_wake():
    """LSC needs about 240 iterations here at level 0 and grows with the mesh, AL about 26."""
    from benchmarks.linsolve import cylinder_problem

    p = cylinder_problem(0)
    K0, K1 = p.bordered()
    nv = p.A.shape[0]
    x = np.random.default_rng(8).standard_normal(K0.shape[0])
    x[nv:] = 0
    al = Krylov(rtol=1e-10, Mp=p.Mp, Lp=p.Lp, gamma=0.1, nu=1e-3)
    solver = al.solver(K0, K1, nv=nv)
    direct = ShiftedSolver(K0, K1)
    for shift, trans in ((-1 + 10j, False), (-0.05 + 11.5j, True)):
        V = solver.solve(shift, x, trans)
        ref = direct.solve(shift, x, trans)
        assert np.linalg.norm(V - ref) <= 1e-8 * np.linalg.norm(ref)
    assert max(solver.iterations) <= 40


class _Refusing:
    """A direct backend whose factorizations always fail: ShiftedSolver moves on to SuperLU."""

    name = "refusing"
    transposes = True
    orders = False

    def factor(self, K, reuse=None, ordering=None):
        raise np.linalg.LinAlgError("no factorization here")


def test_a_fallback_that_solves_is_logged_as_information(caplog):
    K0, K1 = _family(3)
    solver = ShiftedSolver(K0, K1, backend=_Refusing())
    X = np.random.default_rng(4).standard_normal((N, 2))
    with caplog.at_level("INFO", logger="lowrank.linsolve"):
        V = solver.solve(-1 + 2j, X)
        solver.solve(-3.0, X)
    np.testing.assert_allclose((K0 + (-1 + 2j) * K1) @ V, X, atol=1e-12)
    assert solver.method == "superlu"
    (record,) = caplog.records  # once, when the solver moved on
    assert record.levelname == "INFO"
    message = record.getMessage()
    assert "set aside refusing (no factorization here); solved with superlu" in message
    assert "results are unaffected: every solve is checked and refined" in message
