"""The generators of lowrank.gallery against their definitions."""

import hashlib

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp
from test_pencils import assert_matches_dense, assert_solutions_match_dense

from benchmarks import peers
from lowrank import Index1Pencil, SecondOrderPencil, radi
from lowrank.gallery import fdm_convection_diffusion, mac_stokes, power_network, triple_chain


def _kernel_basis(J):
    return sla.null_space(J.toarray())


@pytest.mark.parametrize("n", [3, 7])
def test_sizes_and_full_row_rank(n):
    E, A, J, B, C = mac_stokes(n, m=3, p=2)
    n_v = 2 * n * (n - 1)
    assert E.shape == A.shape == (n_v, n_v)
    assert J.shape == (n * n - 1, n_v)
    assert B.shape == (n_v, 3) and C.shape == (2, n_v)
    assert np.linalg.matrix_rank(J.toarray()) == n * n - 1
    np.testing.assert_array_equal(E.toarray(), np.eye(n_v))
    # no stored zeros: they would be false edges of the graph an elimination order sees
    assert np.all(J.data != 0) and np.all(A.data != 0)
    assert np.all(J.getnnz(axis=1) <= 4) and J.getnnz(axis=1).min() == 2


def test_documented_size_at_100_cells():
    E, A, J, B, C = mac_stokes(100)
    assert A.shape == (19_800, 19_800) and J.shape == (9_999, 19_800)
    assert B.shape == (19_800, 5) and C.shape == (5, 19_800)


def test_stokes_operator_negative_definite_on_kernel():
    nu = 0.3
    E, A, J, _, _ = mac_stokes(12, nu=nu)
    assert abs(A - A.T).max() == 0
    Q = _kernel_basis(J)
    assert Q.shape[1] == A.shape[0] - J.shape[0]
    eigenvalues = np.linalg.eigvalsh(Q.T @ A.toarray() @ Q)
    # the Stokes eigenvalue nearest 0 on the unit square is -52.34 nu (the discrete one
    # -51.07 nu at 12 cells, -52.02 nu at 24)
    assert eigenvalues.max() < 0
    assert abs(eigenvalues.max() / nu + 52.34) < 0.03 * 52.34


@pytest.mark.parametrize("convection", ["central", "upwind"])
def test_oseen_operator_stable_on_kernel(convection):
    def wind(x, y):
        return np.sin(np.pi * x) * np.cos(np.pi * y), -np.cos(np.pi * x) * np.sin(np.pi * y)

    E, A, J, _, _ = mac_stokes(6, nu=0.05, wind=wind, convection=convection)
    Q = _kernel_basis(J)
    assert np.linalg.eigvals(Q.T @ A.toarray() @ Q).real.max() < 0
    assert abs(A - A.T).max() > 0


def _interior(n, points):
    x, y = points
    h = 1 / n
    return (x > 1.5 * h) & (x < 1 - 1.5 * h) & (y > 1.5 * h) & (y < 1 - 1.5 * h)


@pytest.mark.parametrize(("convection", "order"), [("central", 2), ("upwind", 1)])
def test_stencils_are_consistent(convection, order):
    """Away from the walls ``A f`` approximates ``nu lap f - (w . grad) f`` to the order."""
    nu, w = 0.5, (1.0, -2.0)

    def field(x, y):
        return np.sin(2 * x + 1) * np.cos(3 * y)

    def exact(x, y):
        laplacian = -13 * field(x, y)
        grad = (2 * np.cos(2 * x + 1) * np.cos(3 * y), -3 * np.sin(2 * x + 1) * np.sin(3 * y))
        return nu * laplacian - w[0] * grad[0] - w[1] * grad[1]

    errors = []
    for n in (16, 32):
        _, A, _, _, _ = mac_stokes(n, nu=nu, wind=lambda x, y: w, convection=convection)
        h = 1 / n
        faces, centres = np.arange(1, n) * h, (np.arange(n) + 0.5) * h
        u = [c.ravel() for c in np.meshgrid(faces, centres)]
        v = [c.ravel() for c in np.meshgrid(centres, faces)]
        values = np.concatenate([field(*u), field(*v)])
        got = A @ values
        inside = np.concatenate([_interior(n, u), _interior(n, v)])
        want = np.concatenate([exact(*u), exact(*v)])
        errors.append(np.abs(got - want)[inside].max())
    assert errors[0] / errors[1] > 2**order * 0.8


def test_divergence_exact_for_quadratic_flow():
    n = 8
    _, _, J, _, _ = mac_stokes(n)
    h = 1 / n
    faces, centres = np.arange(1, n) * h, (np.arange(n) + 0.5) * h
    x, y = (c.ravel() for c in np.meshgrid(faces, centres))
    velocity = np.concatenate([x * (1 - x) * (1 + y), np.zeros(n * (n - 1))])
    cx, cy = (c.ravel() for c in np.meshgrid(centres, centres))
    np.testing.assert_allclose(J @ velocity, ((1 - 2 * cx) * (1 + cy))[1:], atol=1e-12)


def test_inputs_and_outputs_are_localized():
    n = 20
    E, A, J, B, C = mac_stokes(n)
    n_u = n * (n - 1)
    assert np.all(B[n_u:] == 0) and np.all(C[:, :n_u] == 0)
    assert np.all((B != 0).sum(axis=0) > 0) and np.all((B != 0).sum(axis=0) < n_u / 10)
    np.testing.assert_allclose(C.sum(axis=1), 1)
    assert np.all((B != 0).sum(axis=1) <= 1)  # disjoint patches
    np.testing.assert_array_equal(mac_stokes(n)[3], B)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_cells": 2}, "n_cells"),
        ({"n_cells": 5.0}, "n_cells"),
        ({"n_cells": 5, "nu": 0}, "nu"),
        ({"n_cells": 5, "convection": "quick"}, "convection"),
        ({"n_cells": 5, "m": 0}, "m must"),
    ],
)
def test_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        mac_stokes(**kwargs)
    with pytest.raises(TypeError, match="wind"):
        mac_stokes(5, wind=(1.0, 0.0))


# sha256 of (indptr, indices as int64, data, B, C): the matrices benchmarks/recorded/peers.json
# rests on, which benchmarks.peers takes from the gallery
FDM_DIGESTS = {
    3: "84df13bd015d75f4b27bf1c9a741cbd2345b40aabca2059686bdf5a1478b2c9c",
    7: "45d18024eb96a776c54f6d9b9aab587daa81d5884465a0b815fb718845ca2475",
}


@pytest.mark.parametrize("n0", sorted(FDM_DIGESTS))
def test_fdm_matrices_are_those_recorded(n0):
    assert peers.fdm_convection_diffusion is fdm_convection_diffusion
    A, B, C = fdm_convection_diffusion(n0)
    assert A.shape == (n0 * n0, n0 * n0) and B.shape == (n0 * n0, 2) and C.shape == (2, n0 * n0)
    A = sp.csr_matrix(A)
    A.sort_indices()
    digest = hashlib.sha256()
    for X in (A.indptr.astype(np.int64), A.indices.astype(np.int64), A.data, B, C):
        digest.update(np.ascontiguousarray(X).tobytes())
    assert digest.hexdigest() == FDM_DIGESTS[n0]


def _springs_stiffness(n, masses, stiffness, common_stiffness):
    """K assembled spring by spring (node -1 the wall), independently of the generator."""
    size = 3 * n + 1
    springs = [(-1, size - 1, common_stiffness)]
    for chain, k in enumerate(stiffness):
        nodes = [-1, *range(chain * n, (chain + 1) * n), size - 1]
        springs += [(i, j, k) for i, j in zip(nodes[:-1], nodes[1:], strict=True)]
    K = np.zeros((size, size))
    for i, j, k in springs:
        for a, b, sign in ((i, i, 1), (j, j, 1), (i, j, -1), (j, i, -1)):
            if a >= 0 and b >= 0:
                K[a, b] += sign * k
    return K


@pytest.mark.parametrize("n", [2, 5])
def test_triple_chain_against_its_springs(n):
    masses, stiffness = (1.5, 2.0, 0.5), (3.0, 7.0, 11.0)
    M, D, K, B, C1 = triple_chain(
        n,
        masses=masses,
        stiffness=stiffness,
        alpha=0.2,
        beta=0.03,
        viscosity=4.0,
        common_mass=6.0,
        common_stiffness=9.0,
        inputs=[0, 3 * n],
        outputs=[n - 1, 2 * n, 5],
    )
    size = 3 * n + 1
    assert all(sp.isspmatrix_csr(X) and X.shape == (size, size) for X in (M, D, K))
    np.testing.assert_array_equal(M.toarray(), np.diag([*np.repeat(masses, n), 6.0]))
    K_springs = _springs_stiffness(n, stiffness=stiffness, masses=masses, common_stiffness=9.0)
    np.testing.assert_allclose(K.toarray(), K_springs, rtol=0, atol=1e-14)
    dampers = np.zeros(size)
    dampers[[0, n - 1, 2 * n]] = 4.0
    np.testing.assert_allclose(
        D.toarray(), 0.2 * M.toarray() + 0.03 * K_springs + np.diag(dampers), atol=1e-14
    )
    np.testing.assert_array_equal(B, np.eye(size)[:, [0, 3 * n]])
    np.testing.assert_array_equal(C1, np.eye(size)[[n - 1, 2 * n, 5]])


def _first_order(M, D, K):
    M, D, K = (X.toarray() for X in (M, D, K))
    eye, zero = np.eye(len(M)), np.zeros_like(M)
    return np.block([[eye, zero], [zero, M]]), np.block([[zero, eye], [-K, -D]])


def test_triple_chain_published_values_definite_and_stable():
    n = 10
    M, D, K, B, C1 = triple_chain(n)
    size = 3 * n + 1
    for X in (M, D, K):
        assert abs(X - X.T).max() == 0
        assert np.linalg.eigvalsh(X.toarray()).min() > 0
    np.testing.assert_array_equal(M.diagonal(), [*[1.0] * n, *[2.0] * n, *[3.0] * n, 10.0])
    assert K[size - 1, size - 1] == 10 + 20 + 1 + 50
    assert D[0, 0] == 0.01 * 1 + 0.01 * 20 + 5  # Rayleigh terms plus the damper
    np.testing.assert_array_equal(B, np.ones((size, 1)))
    np.testing.assert_array_equal(C1, np.ones((1, size)))
    E, A = _first_order(M, D, K)
    assert sla.eigvals(A, E).real.max() < 0


def _triple_chain_first_order(n=10):
    M, D, K, B, C1 = triple_chain(n, inputs=[0, 15], outputs=[9, 20, 30])
    pencil = SecondOrderPencil(M, D, K)
    return (pencil, *pencil.first_order(B, C1), *_first_order(M, D, K))


def test_triple_chain_radi_filter_matches_dense_riccati():
    pencil, Bf, Cf, E, A = _triple_chain_first_order()
    # A Y E^T + E Y A^T - E Y C^T C Y E^T + B B^T = 0
    Y = sla.solve_continuous_are(A.T, Cf.T, Bf @ Bf.T, np.eye(3), e=E.T, balanced=False)
    # the lightest mode decays as exp(-0.012 t): 571 steps, more than the default 300
    result = radi(pencil, Bf, Cf, trans=False, tol=1e-12, maxiter=1000)
    assert result.converged
    assert np.linalg.norm(result.Z @ result.Z.T - Y) / np.linalg.norm(Y) < 1e-8


def test_triple_chain_radi_control_with_given_shifts_matches_dense_riccati():
    pencil, Bf, Cf, E, A = _triple_chain_first_order()
    X = sla.solve_continuous_are(A, Bf, Cf.T @ Cf, np.eye(2), e=E, balanced=False)
    # the pencil's own eigenvalues (one of each pair) as cyclic shifts: 246 steps
    eigenvalues = sla.eigvals(A, E)
    result = radi(
        pencil,
        Bf,
        Cf,
        trans=True,
        tol=1e-12,
        shifts=eigenvalues[eigenvalues.imag >= 0],
        maxiter=1000,
    )
    assert result.converged
    assert np.linalg.norm(result.Z @ result.Z.T - X) / np.linalg.norm(X) < 1e-8


def test_triple_chain_radi_control_matches_dense_riccati():
    # the first residual C_f^T = [C1^T; 0] spans positions only, on which the first-order
    # A = [[0, I], [-K, -D]] projects to zero: RADI found no shift ("no shift in the open
    # left half-plane") until its fallback widened the basis by A
    pencil, Bf, Cf, E, A = _triple_chain_first_order()
    # A^T X E + E^T X A - E^T X B B^T X E + C^T C = 0
    X = sla.solve_continuous_are(A, Bf, Cf.T @ Cf, np.eye(2), e=E, balanced=False)
    result = radi(pencil, Bf, Cf, trans=True, tol=1e-12, maxiter=1000)
    assert result.converged
    assert np.linalg.norm(result.Z @ result.Z.T - X) / np.linalg.norm(X) < 1e-8


def test_triple_chain_lradi_gramians_match_dense_lyapunov():
    # one input and one position output, blocks of one column: LR-ADI found no initial
    # shift for the observability Gramian (the pencil vanishes on the positions), and the
    # controllability one stalled at 4e-7 after 2,000 steps on one-block shift spans
    M, D, K, B, C1 = triple_chain(10)
    pencil = SecondOrderPencil(M, D, K)
    Bf, Cf = pencil.first_order(B, C1)
    assert_solutions_match_dense(
        pencil, *_first_order(M, D, K)[::-1], Bf, Cf, riccati=False, tol=1e-10, maxiter=1000
    )


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n": 1}, "n must be an integer >= 2"),
        ({"n": 4.0}, "n must be an integer >= 2"),
        ({"masses": (1, 2)}, "masses must be three positive numbers"),
        ({"stiffness": (1, -2, 3)}, "stiffness must be three positive numbers"),
        ({"common_mass": 0}, "common_mass must be positive"),
        ({"alpha": -0.1}, "alpha must be nonnegative"),
        ({"viscosity": np.nan}, "viscosity must be nonnegative"),
        ({"inputs": [13]}, r"inputs must be a nonempty sequence of mass indices in \[0, 13\)"),
        ({"outputs": [-1]}, "outputs must be a nonempty sequence"),
        ({"outputs": []}, "outputs must be a nonempty sequence"),
    ],
)
def test_triple_chain_refuses_bad_input(kwargs, match):
    kwargs = {"n": 4, **kwargs}
    with pytest.raises(ValueError, match=match):
        triple_chain(**kwargs)


def _power_dense(n_buses, **kwargs):
    """Dense blocks, B, C and the Schur-complement ODE (E11, S) of power_network."""
    *blocks, B, C = power_network(n_buses, **kwargs)
    E11, A11, A12, A21, A22 = (X.toarray() for X in blocks)
    return blocks, B, C, E11, A11 - A12 @ np.linalg.solve(A22, A21)


@pytest.mark.parametrize("n_buses", [3, 12, 40])
def test_power_network_shapes_index_one_and_stability(n_buses):
    blocks, B, C, E, S = _power_dense(n_buses, seed=3, m=1, p=1)
    n_g = max(1, n_buses // 3)
    E11, A11, A12, A21, A22 = blocks
    assert all(sp.isspmatrix_csr(X) for X in blocks)
    assert E11.shape == A11.shape == (2 * n_g, 2 * n_g)
    assert A12.shape == (2 * n_g, n_buses) and A21.shape == (n_buses, 2 * n_g)
    assert A22.shape == (n_buses, n_buses)
    assert B.shape == (2 * n_g, 1) and C.shape == (1, 2 * n_g)
    # index 1: A22 symmetric negative definite, so nonsingular
    assert abs(A22 - A22.T).max() == 0
    assert np.linalg.eigvalsh(A22.toarray()).max() < 0
    eigenvalues = sla.eigvals(S, E)
    assert np.all(np.isfinite(eigenvalues)) and eigenvalues.real.max() < 0
    # the Schur complement is the swing system [[0, I], [-K, -D]] with K the Kron
    # reduction of the grounded network, symmetric positive definite, and D diagonal
    np.testing.assert_allclose(S[:n_g], np.hstack([np.zeros((n_g, n_g)), np.eye(n_g)]))
    K = -S[n_g:, :n_g]
    np.testing.assert_allclose(K, K.T, atol=1e-12 * abs(K).max())
    assert np.linalg.eigvalsh(K).min() > 0
    damping = -S[n_g:, n_g:]
    np.testing.assert_array_equal(damping, np.diag(np.diag(damping)))
    assert np.diag(damping).min() > 0


def test_power_network_is_a_grounded_connected_laplacian():
    n_buses = 30
    *blocks, B, C = power_network(n_buses, seed=5)
    E11, A11, A12, A21, A22 = blocks
    n_g = n_buses // 3
    # the network's own Laplacian: -A22 less the generator susceptances at their buses
    lines = -(A22 + sp.diags(np.asarray(A21[:, :n_g].sum(axis=1)).ravel())).toarray()
    sums = lines.sum(axis=1)
    assert sums[0] > 0 and np.allclose(sums[1:], 0, atol=1e-12)  # only bus 0 is grounded
    off = lines - np.diag(np.diag(lines))
    assert off.max() <= 0
    # connected: the Laplacian without the ground has a one-dimensional kernel
    ungrounded = lines - np.diag(sums)
    assert np.sum(np.linalg.eigvalsh(ungrounded) < 1e-9) == 1
    assert np.count_nonzero(off) // 2 == n_buses + n_buses // 4  # ring plus chords
    # one generator per chosen bus, fed by its own susceptance
    assert np.all(A21.getnnz(axis=1)[A21.getnnz(axis=1) > 0] == 1)
    assert A21.nnz == n_g
    np.testing.assert_array_equal(power_network(n_buses, seed=5)[2].toarray(), A12.toarray())
    assert (power_network(n_buses, seed=6)[4] != A22).nnz > 0


def test_power_network_pencil_matches_dense():
    blocks, B, C, E, S = _power_dense(24, seed=1)
    assert_matches_dense(Index1Pencil(*blocks), S, E)


def test_power_network_riccati_and_lyapunov_match_dense():
    blocks, B, C, E, S = _power_dense(30, seed=2)
    pencil = Index1Pencil(*blocks)
    # B and C act on the differential states only: they are the ODE's B_hat and C_hat
    B_hat, C_hat = pencil.system(
        np.vstack([B, np.zeros((pencil.n2, B.shape[1]))]),
        np.hstack([C, np.zeros((C.shape[0], pencil.n2))]),
    )
    np.testing.assert_array_equal(B_hat, B)
    np.testing.assert_array_equal(C_hat, C)

    assert_solutions_match_dense(pencil, S, E, B, C, tol=1e-12, maxiter=1000)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_buses": 2}, "n_buses must be an integer >= 3"),
        ({"n_buses": 9.0}, "n_buses must be an integer >= 3"),
        ({"damping": 0}, "damping must be positive"),
        ({"m": 4}, r"m must be an integer in \[1, 3\]"),
        ({"p": 0}, r"p must be an integer in \[1, 3\]"),
    ],
)
def test_power_network_refuses_bad_input(kwargs, match):
    kwargs = {"n_buses": 9, **kwargs}
    with pytest.raises(ValueError, match=match):
        power_network(**kwargs)
