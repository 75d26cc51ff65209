r"""The level-set certificate of an H-inf norm: no crossing of a level on the axis.

For a stable real system ``G(s) = D + C (s E - A)^{-1} B`` and ``gamma > sigma_max(D)``,
a singular value of ``G(i w)`` equals ``gamma`` exactly where ``i w`` is an eigenvalue of
the Hamiltonian pencil of ``G`` at level ``gamma`` (Byers 1988; Boyd, Balakrishnan and
Kabamba 1989).  Eliminating the inputs and outputs, that pencil is ``s K_E - K_A`` with
state ``(x, w)`` of twice the order,

.. math::

    s \begin{bmatrix} E & \\ & -E^T \end{bmatrix}
    - \begin{bmatrix} A & \\ & A^T \end{bmatrix}
    + \begin{bmatrix} & B \\ C^T & \end{bmatrix} \Gamma^{-1}
      \begin{bmatrix} C & \\ & B^T \end{bmatrix},
    \qquad
    \Gamma = \begin{bmatrix} \gamma I & D \\ D^T & \gamma I \end{bmatrix},

and its shift-and-invert operator at ``i w`` needs only the solves of the system's own
pencil at ``i w`` (one factorization, its transposed solves conjugated) and a
``(p + m)``-square matrix, by the Sherman-Morrison-Woodbury formula:
`hamiltonian_operator`.  So the discs of `lowrank.axis.cover_axis` find every
eigenvalue of this pencil near the axis in a band ``0 <= w <= R``; if none is a
crossing, ``sigma_max(G(i w)) < gamma`` on the whole band, since it is below
``gamma`` at ``w = 0``.  `level_crossings` returns the cover and the frequencies where
a crossing may be.

Sums of systems (`lowrank.transfer.SystemSum`) are realized on the block-diagonal
pencil of their terms, the signs taken into ``C``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse.linalg as spla

from ._typing import Array
from .axis import AxisCover, cover_axis, nearest_eigenvalues
from .transfer import SystemSum

__all__ = ["LevelCrossings", "hamiltonian_operator", "level_crossings"]

#: An eigenvalue with ``|Re lambda| <= ON_AXIS |lambda|`` may be a crossing of the axis:
#: its frequency is checked on the system itself.
ON_AXIS = 1e-4


def hamiltonian_operator(
    G: SystemSum, gamma: float, omega: float, offset: float = 0.0
) -> spla.LinearOperator:
    """``z -> (K_A - s K_E)^{-1} K_E z``, ``s = offset + i omega``, of the Hamiltonian pencil.

    See the module docstring.

    Parameters
    ----------
    G : SystemSum
        Real terms; ``z = (x, w)`` stacks the states of every term twice.
    gamma : float
        The level, above ``sigma_max(D)``.
    omega : float
    offset : float, optional
        ``s`` and ``-s`` must not be eigenvalues of a term's pencil.  On the axis
        (``offset = 0``) the solves at ``-s`` are those at ``s`` transposed and
        conjugated: one factorization per term; off it, two.

    Returns
    -------
    LinearOperator, (2 N, 2 N) complex
        ``N`` the sum of the terms' orders.
    """
    s = offset + 1j * omega if omega else complex(offset)
    shift = -s if s else 0.0  # solve_shifted(shift) solves A - s E
    pencils = [term.pencil for _, term in G.terms]
    cuts = np.cumsum([P.n for P in pencils])[:-1]
    N = sum(P.n for P in pencils)

    def blockwise(operation, X):
        """``operation(pencil, block)`` on each term's block of the rows of ``X``."""
        blocks = zip(pencils, np.split(X, cuts), strict=True)
        return np.concatenate([operation(P, x) for P, x in blocks])

    def resolvent(X):
        """``(s E - A)^{-1} X``."""
        return blockwise(lambda P, x: -P.solve_shifted(shift, x), X)

    def adjoint_resolvent(X):
        """``(-s E - A)^{-T} X``: on the axis the transposed solve at ``s``, conjugated."""
        if offset == 0:
            return blockwise(lambda P, x: -np.conj(P.solve_shifted(shift, np.conj(x), True)), X)
        return blockwise(lambda P, x: -P.solve_shifted(s, x, True), X)

    B = np.concatenate([term.B for _, term in G.terms])  # (N, m)
    C = np.concatenate([sign * term.C for sign, term in G.terms], axis=1)  # (p, N)
    P, Q = resolvent(B), adjoint_resolvent(C.T)  # (N, m), (N, p)
    G0 = G.D + C @ P  # G(s)
    G1 = G.D.T + B.T @ Q  # G(-s)^T, which is G(s)^H on the axis
    p, m = G0.shape
    K = sla.lu_factor(np.block([[gamma * np.eye(p), G0], [G1, gamma * np.eye(m)]]))

    def matvec(z):
        x, w = np.split(np.asarray(z, dtype=complex).reshape(-1), 2)
        X = resolvent(blockwise(lambda P, x: P.apply_E(x), x))
        W = adjoint_resolvent(blockwise(lambda P, w: -P.apply_E(w, True), w))
        c = sla.lu_solve(K, np.concatenate([C @ X, B.T @ W]))
        # (K_A - s K_E)^{-1} = -(s K_E - K_A)^{-1}, the latter by Sherman-Morrison-Woodbury
        return -np.concatenate([X - P @ c[p:], W - Q @ c[:p]])

    return spla.LinearOperator((2 * N, 2 * N), matvec=matvec, dtype=complex)


@dataclass(frozen=True)
class LevelCrossings:
    """Result of `level_crossings`.

    Attributes
    ----------
    gamma : float
    cover : AxisCover
        The Hamiltonian pencil's discs along ``0 <= w <= band``.
    candidates : (c,) ndarray
        Frequencies ``w >= 0`` in the band of eigenvalues within ``ON_AXIS`` of the
        axis: where ``sigma_max(G(i w))`` may reach ``gamma``, ascending.
    """

    gamma: float
    cover: AxisCover
    candidates: Array


def level_crossings(
    G: SystemSum,
    gamma: float,
    band: float,
    *,
    disc_size: int = 16,
    max_discs: int = 200,
    tol: float = 1e-6,
    seed: int = 0,
) -> LevelCrossings:
    """Where on ``0 <= w <= band`` a singular value of ``G(i w)`` may equal ``gamma``.

    The discs are computed to ``tol``; each eigenvalue near the axis is then refined
    by shift-and-invert Arnoldi at its own frequency (its two nearest eigenvalues, to
    ``1e-12``), so that a candidate's frequency is accurate to about ``1e-12`` times its
    distance to the next eigenvalue: a crossing sampled there shows the level.

    Parameters
    ----------
    G : SystemSum
    gamma : float
        Above ``sigma_max(D)``.
    band : float
    disc_size : int, optional
        Eigenvalues per disc (the Hamiltonian's come in pairs ``lambda, -conj(lambda)``
        at one distance from every point of the axis: 16 gives the radius of 8 of the
        system's poles).
    max_discs, seed : int, optional
        As in `lowrank.stability.stability`.
    tol : float, optional
        ARPACK's relative tolerance of the discs.

    Returns
    -------
    LevelCrossings
        With no candidates and a complete cover, ``sigma_max(G(i w)) < gamma`` on the
        band (given that it is at ``w = 0``).
    """

    def nearest(w, k=disc_size, offset=0.0, tol=tol):
        operator = hamiltonian_operator(G, gamma, w, offset)
        return nearest_eigenvalues(operator, w, k, offset=offset, tol=tol, seed=seed)

    cover = cover_axis(nearest, band, max_discs=max_discs, far_offset=0.0)
    lam = cover.eigenvalues
    # a crossing is found with its mirror -conj(lambda) and from both sides of a disc
    frequencies = _once(np.abs(lam[np.abs(lam.real) <= ON_AXIS * np.abs(lam)].imag), 1e-6)
    if any(np.isfinite(d.radius) for d in cover.discs):  # else every one is exact
        frequencies = _once([_refined(nearest, w) for w in frequencies], 1e-9)
    return LevelCrossings(float(gamma), cover, frequencies[frequencies <= band])


def _refined(nearest, w):
    """The frequency of the eigenvalue nearest ``i w``, to ``1e-12`` (``w`` if singular)."""
    try:
        found = nearest(w, k=2, tol=1e-12).eigenvalues
    except np.linalg.LinAlgError:  # i w is an eigenvalue to working precision
        return w
    return float(abs(found[np.argmin(np.abs(np.abs(found.imag) - w))].imag))


def _once(values, rtol):
    """The sorted ``values``, one of each group closer than ``rtol max(v, 1)``."""
    kept: list[float] = []
    for v in np.sort(np.asarray(values, dtype=float)):
        if not kept or v - kept[-1] > rtol * max(v, 1.0):
            kept.append(float(v))
    return np.array(kept)
