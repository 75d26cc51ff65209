"""The global stability test against dense eigenvalues, and its users."""

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

from lowrank import lradi
from lowrank.errors import UncertifiedError, UnstableSystemError
from lowrank.gallery import clustered_modes, fdm_convection_diffusion, mac_stokes
from lowrank.hinf import dense_hinf_norm, hinf_norm
from lowrank.pencils import SaddlePointPencil, SparsePencil
from lowrank.robust import Controller, closed_loop_eigenvalues, closed_loop_stability
from lowrank.stability import require_stable, stability
from lowrank.transfer import DescriptorSystem


def normal_system(n=200, planted=(), seed=1):
    """A normal matrix with stable eigenvalues in [-100, -0.1] and ``planted`` ones."""
    rng = np.random.default_rng(seed)
    planted = [complex(z) for z in planted]
    size = sum(1 if z.imag == 0 else 2 for z in planted)
    blocks = [np.diag(-np.geomspace(0.1, 100, n - size))]
    for z in planted:  # z, or a real 2 x 2 block with eigenvalues z, conj(z)
        block = [[z.real]] if z.imag == 0 else [[z.real, z.imag], [-z.imag, z.real]]
        blocks.append(np.array(block))
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return Q @ sla.block_diag(*blocks) @ Q.T


@pytest.fixture(scope="module")
def wake(model, states):
    return model.linearize(states.v_inf)


def test_finds_the_unstable_wake_modes(wake):
    result = stability(wake.pencil())
    assert not result.stable
    assert np.sort(result.unstable.imag) == pytest.approx([-11.3202, 11.3202], abs=1e-3)
    assert result.unstable.real == pytest.approx([0.680, 0.680], abs=1e-3)
    assert result.residuals[:2].max() < 1e-8
    with pytest.raises(UnstableSystemError, match=r"0\.679\d+[+-]11\.32") as err:
        require_stable(wake.pencil(), "the open-loop wake")
    assert err.value.result.unstable.size == 2


@pytest.mark.parametrize(
    "planted", [(40.0,), (300.0,), (0.05 + 40j,), (0.5 + 2000j,), (0.0 + 3j, -1 + 1j)]
)
def test_planted_unstable_modes_are_found(planted):
    dense = normal_system(planted=planted)
    result = stability(SparsePencil(None, sp.csr_matrix(dense)))
    expected = [z for z in planted for z in (z, np.conj(z)) if z.real >= 0]
    assert not result.stable
    by_frequency = lambda z: (round(z.imag, 6), z.real)  # noqa: E731
    found = sorted(result.unstable, key=by_frequency)
    assert found == pytest.approx(sorted(set(expected), key=by_frequency), abs=1e-8)


def test_stable_system_gets_a_bound_that_holds():
    dense = normal_system()
    result = stability(SparsePencil(None, sp.csr_matrix(dense)), near=(0.0,))
    assert result.stable and result.unstable.size == 0
    assert result.rightmost == pytest.approx(-0.1, rel=1e-8)
    lam = np.linalg.eigvals(dense)
    computed = np.abs(lam[:, None] - result.eigenvalues[None, :]).min(axis=1) < 1e-6
    assert result.bound < 0
    assert np.all(lam[~computed].real <= result.bound)  # none left out at n = 200


def test_index2_pencil_on_ker_J():
    E, A, J, _, _ = mac_stokes(8)
    stable = SaddlePointPencil(E, A, J)
    result = stability(stable, near=(0.0,))
    # dense oracle: the eigenvalues on ker J
    N = sla.null_space(J.toarray())
    dense = sla.eigvals(N.T @ A.toarray() @ N, N.T @ E.toarray() @ N)
    assert result.stable
    assert result.rightmost == pytest.approx(dense.real.max(), rel=1e-8)
    shifted = SaddlePointPencil(E, A + 2 * dense.real.max() * -E, J)  # rightmost at -max
    assert not stability(shifted).stable


def test_hinf_norm_refuses_unstable_systems(wake):
    with pytest.raises(UnstableSystemError, match="not stable"):
        hinf_norm(DescriptorSystem(wake.pencil(), wake.B, wake.C))
    dense = normal_system(planted=(50.0,))
    rng = np.random.default_rng(0)
    system = DescriptorSystem(
        SparsePencil(None, sp.csr_matrix(dense)),
        rng.standard_normal((200, 2)),
        rng.standard_normal((3, 200)),
    )
    with pytest.raises(UnstableSystemError, match=r"eigenvalue 50"):
        hinf_norm(system)


def test_lradi_refuses_an_unstable_pencil(wake):
    with pytest.raises(UnstableSystemError, match=r"Lyapunov"):
        lradi(wake.pencil(), wake.B)


def test_closed_loop_with_an_unstable_controller_state():
    dense = normal_system()
    plant = SparsePencil(None, sp.csr_matrix(dense))
    rng = np.random.default_rng(2)
    B, C = rng.standard_normal((200, 2)), rng.standard_normal((3, 200))
    # a controller with a state at +40 that neither sees the plant nor drives it
    K = Controller(
        np.diag([-1.0, 40.0]), np.vstack([0.1 * np.ones(3), np.zeros(3)]), np.zeros((2, 2))
    )
    local = closed_loop_eigenvalues(plant, B, C, K, k=4).eigenvalues
    assert local.real.max() < 0  # what a local search near 0 reports
    result = closed_loop_stability(plant, B, C, K)
    assert not result.stable and result.unstable == pytest.approx([40.0])


def test_result_is_kept_for_the_same_matrices(wake):
    pencil = wake.pencil()
    first = stability(pencil)
    twin = wake.pencil()
    assert stability(twin) is first and twin.factorizations == 0
    assert stability(pencil, sigma=50.0) is not first


@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, np.inf, 1j])
def test_bad_sigma(bad):
    with pytest.raises(ValueError, match="sigma"):
        stability(SparsePencil(None, sp.identity(10, format="csr") * -1.0), sigma=bad)


def _same_values(found, dense):
    distance = np.abs(np.asarray(found)[:, None] - np.asarray(dense)[None, :])
    return len(found) == len(dense) and distance.min(axis=0).max() <= 1e-8 * (
        1 + np.abs(dense).max()
    )


@pytest.mark.parametrize("n", [1, 2, 3, 5, 8])
def test_small_pencils_get_every_eigenvalue(n):
    # ARPACK needs k < n - 1: hinf_norm of a reduced model of order 5 raised "k must be
    # at most n - 2"
    rng = np.random.default_rng(n)
    A = rng.standard_normal((n, n)) - 3 * np.eye(n)
    E = np.eye(n) + 0.1 * rng.standard_normal((n, n))
    right = sla.eigvals(A, E).real.max()
    stable_A = A - (right + 0.5) * E  # rightmost eigenvalue's real part -0.5
    for matrix, stable in ((stable_A, True), (stable_A + E, False)):  # or +0.5
        pencil = SparsePencil(sp.csr_matrix(E), sp.csr_matrix(matrix))
        result = stability(pencil)
        dense = sla.eigvals(matrix, E)
        assert result.stable == stable
        assert _same_values(result.eigenvalues, dense)
    B, C = rng.standard_normal((n, 1)), rng.standard_normal((1, n))
    pencil = SparsePencil(sp.csr_matrix(E), sp.csr_matrix(stable_A))
    norm = hinf_norm(DescriptorSystem(pencil, B, C)).norm
    assert norm == pytest.approx(dense_hinf_norm(stable_A, B, C, E=E).norm, rel=1e-6)


def test_small_saddle_point_pencil_leaves_out_its_infinite_eigenvalues():
    E, A, J, *_ = mac_stokes(3, m=1, p=1)  # 12 velocities, 8 pressures: n <= ncv + 1
    pencil = SaddlePointPencil(sp.csr_matrix(E), sp.csr_matrix(A), sp.csr_matrix(J))
    result = stability(pencil)
    Q = sla.null_space(J.toarray() if sp.issparse(J) else J)
    dense = sla.eigvals(Q.T @ A @ Q, Q.T @ E @ Q)
    assert result.stable and len(result.eigenvalues) == len(dense)
    assert _same_values(result.eigenvalues, dense)


def _clustered(pairs, extra):
    E, A, _, _ = clustered_modes(pairs, extra=extra)
    return SparsePencil(E, A), sla.eigvals(A.toarray(), E.toarray())


def test_a_lightly_damped_cluster_is_certified_with_its_rightmost_pair():
    # ten pairs -1e-3 +- i w, w in [900, 1100], and one of damping ratio 1e-7 among them:
    # the Cayley test alone cannot resolve them (resolution 5e-3 at |lambda| = 1000)
    pencil, dense = _clustered(10, [-1e-4 + 1000.5j])
    result = stability(pencil, fresh=True)
    assert result.stable and result.certified and not result.failure
    assert result.bound == pytest.approx(dense.real.max(), rel=1e-6)
    assert abs(result.rightmost.imag) == pytest.approx(1000.5, rel=1e-9)
    assert 0 < result.half_width and result.band == 1e5
    # every eigenvalue in the covered strip was found
    strip = dense[np.abs(dense.real) < result.half_width]
    assert all(np.abs(result.eigenvalues - z).min() < 1e-6 * abs(z) for z in strip)


def test_a_weakly_unstable_pair_in_a_cluster_is_found():
    pencil, _ = _clustered(60, [1e-4 + 1000.5j])
    result = stability(pencil, fresh=True)
    assert not result.stable and result.certified
    assert sorted(result.unstable.imag) == pytest.approx([-1000.5, 1000.5], rel=1e-9)
    assert result.unstable.real == pytest.approx([1e-4, 1e-4], rel=1e-5)


def test_a_cover_that_stops_short_is_an_error_carrying_the_result():
    A, _, _ = fdm_convection_diffusion(40)  # n = 1,600: discs by Arnoldi
    pencil = SparsePencil(None, A)
    with pytest.raises(UncertifiedError, match="1 discs covered only") as caught:
        stability(pencil, max_discs=1, fresh=True)
    partial = caught.value.result
    assert partial.stable and not partial.certified and np.isnan(partial.bound)
    assert "raise max_discs" in partial.failure
    uncertified = stability(pencil, max_discs=1, certify=False)
    assert not uncertified.certified and uncertified.failure == partial.failure


def test_a_kept_result_is_returned_unless_fresh():
    pencil, _ = _clustered(5, [])
    first = stability(pencil)
    assert stability(pencil) is first
    again = stability(pencil, fresh=True)
    assert again is not first and again.solves == first.solves
    assert stability(pencil) is again


def test_a_coarse_cayley_pole_gets_a_second_one_at_the_band_end():
    # at sigma = 10 the Cayley test cannot see an eigenvalue with Re lambda below 5e4 at
    # |Im lambda| = 1e5, more than any disc there holds: a second pole at the band's end
    # makes the strip the discs must hold narrow enough
    A, B, C = fdm_convection_diffusion(40)
    result = stability(SparsePencil(None, A), sigma=10.0, fresh=True)
    assert result.stable and result.certified and result.far_sigma == result.band == 1e5
    # each frequency gets the finer of both poles' resolutions
    assert result.resolution(1e5j) <= 10 + 1e-9 and result.resolution(1j) < 1e-3
    dense = np.linalg.eigvals(A.toarray())
    assert result.bound == pytest.approx(dense.real.max(), rel=1e-6)
    fine = stability(SparsePencil(None, A), sigma=100.0, fresh=True)
    assert np.isnan(fine.far_sigma)  # resolution 5e3 at the band's end: the far disc holds it
