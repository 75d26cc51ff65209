"""The MAC Stokes/Oseen generator of benchmarks.models against its definition."""

import numpy as np
import pytest
import scipy.linalg as sla

from benchmarks.models import mac_stokes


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
