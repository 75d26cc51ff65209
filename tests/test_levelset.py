"""The level-set certificate of H-inf norms (lowrank.levelset) on hard spectra."""

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

from lowrank.errors import UncertifiedError
from lowrank.gallery import clustered_modes
from lowrank.hinf import dense_hinf_norm, hinf_norm
from lowrank.levelset import hamiltonian_operator, level_crossings
from lowrank.pencils import SaddlePointPencil, SparsePencil
from lowrank.transfer import DescriptorSystem, SystemSum


def _sigma(E, A, B, C, D, w):
    return np.linalg.svd(C @ np.linalg.solve(1j * w * E - A, B) + D, compute_uv=False)


def test_the_operator_is_the_shift_and_invert_of_the_dense_hamiltonian_pencil():
    E, A, B, C = clustered_modes(4, n=24, m=2, p=3, descriptor=True)
    E, A = E.toarray(), A.toarray()
    D = np.random.default_rng(0).standard_normal((3, 2)) / 10
    first = DescriptorSystem(SparsePencil(sp.csr_matrix(E), sp.csr_matrix(A)), B, C, D)
    half = DescriptorSystem(SparsePencil(sp.csr_matrix(E), sp.csr_matrix(A)), B / 2, C)
    G = first - half  # a sum: C (sE - A)^{-1} B / 2 + D
    gamma, w = 3.0, 950.0
    n, (p, m) = 24, D.shape
    Gamma = np.block([[gamma * np.eye(p), D], [D.T, gamma * np.eye(m)]])
    U = np.block([[np.zeros((n, p)), B / 2], [C.T, np.zeros((n, m))]])
    V = np.block([[C, np.zeros((p, n))], [np.zeros((m, n)), B.T / 2]])
    KA = sla.block_diag(A, A.T) - U @ np.linalg.solve(Gamma, V)
    KE = sla.block_diag(E, -E.T)
    # the sum's realization stacks both terms: compare through the eigenvalues, on the
    # axis and at a point right of it (the far disc's)
    dense = sla.eigvals(KA, KE)
    for offset in (0.0, 700.0):
        T = hamiltonian_operator(G, gamma, w, offset)
        theta = np.linalg.eigvals(T @ np.eye(T.shape[0], dtype=complex))
        found = offset + 1j * w + 1 / theta[np.abs(theta) > 1e-12]
        for z in dense:  # the dense pencil's eigenvalues are among the stacked ones
            assert np.abs(found - z).min() <= 1e-7 * abs(z)
    # on the axis, a singular value of G equals gamma
    on_axis = found[np.abs(found.real) <= 1e-9 * np.abs(found)]
    assert on_axis.size
    for y in on_axis.imag:
        sigma = _sigma(E, A, B / 2, C, D, y)
        assert np.abs(sigma - gamma).min() <= 1e-6 * gamma


def test_level_crossings_of_a_saddle_point_system_match_dense_evaluations():
    from lowrank.gallery import mac_stokes

    E, A, J, B, C = mac_stokes(8, m=2, p=3)
    pencil = SaddlePointPencil(sp.csr_matrix(E), sp.csr_matrix(A), sp.csr_matrix(J))
    G = SystemSum(DescriptorSystem(pencil, B, C).terms)
    top = G.sigma_max([0.0])[0]
    crossings = level_crossings(G, 0.5 * top, 1e4)
    assert crossings.cover.complete and crossings.candidates.size
    for w in crossings.candidates:  # a singular value of G(i w) is gamma there
        sigma = np.linalg.svd(G.response([w])[0], compute_uv=False)
        assert np.abs(sigma - 0.5 * top).min() <= 1e-6 * top
    norm = hinf_norm(G).norm
    above = level_crossings(G, 1.01 * norm, 1e4)
    assert above.cover.complete
    assert all(G.sigma_max([w])[0] < norm * (1 + 1e-9) for w in above.candidates)


def _cluster(pairs, centre, damping, *, descriptor=False, m=2, p=2, extra=(), seed=0):
    band = (0.9 * centre, 1.1 * centre)
    n = 2 * (pairs + len(extra)) + 40
    E, A, B, C = clustered_modes(
        pairs,
        n=n,
        band=band,
        damping=damping,
        extra=extra,
        descriptor=descriptor,
        m=m,
        p=p,
        seed=seed,
    )
    G = DescriptorSystem(SparsePencil(E, A), B, C)
    dense = dense_hinf_norm(A.toarray(), B, C, np.zeros((p, m)), E.toarray()).norm
    return G, dense


def test_the_clustered_repro_comes_out_right_and_certified():
    # 10 pairs -1e-3 +- i w, w in [900, 1100], one pair -1e-4 +- 1000.5i (damping 1e-7):
    # seeded by the grid alone, the greedy method stops at a norm over 1000x too low;
    # the certificate finds the crossings of that level and resumes it from there
    G, dense = _cluster(10, 1000.0, -1e-3, extra=[-1e-4 + 1000.5j])
    uncertified = hinf_norm(G, certify=False, pole_seeds=0)
    assert uncertified.norm < 0.5 * dense and not uncertified.certified
    for pole_seeds in (0, 10):  # 10 (default): the stability test's poles seed too
        result = hinf_norm(G, pole_seeds=pole_seeds)
        assert result.certified and result.band == 1e5
        assert result.norm == pytest.approx(dense, rel=1e-6)
        assert result.norm <= dense * (1 + 1e-9)  # attained: a lower bound


@pytest.mark.parametrize(
    ("pairs", "centre", "damping", "descriptor", "m", "p"),
    [
        (5, 1.0, -1e-2, False, 1, 1),
        (20, 1e2, -1e-5, True, 2, 3),
        (40, 1e3, -1e-3, False, 3, 2),
        (60, 1e4, -1e-2, True, 1, 2),
        (100, 1e2, -1e-4, False, 2, 2),
    ],
)
def test_the_cluster_family_is_within_rtol_of_the_dense_norm(
    pairs, centre, damping, descriptor, m, p
):
    G, dense = _cluster(pairs, centre, damping, descriptor=descriptor, m=m, p=p, seed=pairs)
    result = hinf_norm(G)
    assert result.certified
    assert abs(result.norm - dense) <= 1e-6 * dense


def test_below_the_damping_the_method_resolves_it_is_right_or_refused():
    # damping ratio 1e-9: certified within rtol, or an UncertifiedError, never low silently
    G, dense = _cluster(20, 1e4, -1e-5, extra=[-1e-5 + 1.00005e4j], seed=3)
    try:
        result = hinf_norm(G)
    except UncertifiedError as err:
        assert not err.result.certified and err.result.norm <= dense * (1 + 1e-9)
    else:
        assert result.certified and abs(result.norm - dense) <= 1e-6 * dense


def test_a_cover_that_stops_short_is_an_error_carrying_the_norm():
    # 2 n = 1,200 > DENSE_ORDER: discs by Arnoldi, here only one
    E, A, B, C = clustered_modes(10, n=600, extra=[-1e-4 + 1000.5j])
    G = DescriptorSystem(SparsePencil(E, A), B, C)
    with pytest.raises(UncertifiedError, match="not certified on 0 <= w <= 100000: 1 discs"):
        hinf_norm(G, max_discs=1, check_stability=False)
