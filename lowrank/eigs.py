r"""Rightmost eigenvalues of a pencil by shift-and-invert Arnoldi.

For a pencil ``(E, A)`` (with the constraint ``J v = 0`` for saddle-point pencils) and a
shift ``sigma``, ARPACK (:func:`scipy.sparse.linalg.eigs`) runs on

.. math:: x \mapsto (A - \sigma E)^{-1} E x,

realized as ``pencil.solve_shifted(-sigma, pencil.apply_E(x))``.  An eigenvalue ``mu``
of this operator gives ``lambda = sigma + 1/mu``.  For a saddle-point pencil the solves
return vectors in ``ker J``, so the infinite eigenvalues of the index-2 pencil map to
``mu = 0`` and the largest ``|mu|`` are the finite eigenvalues closest to ``sigma``.
Only the pencil protocol is used: no matrix is touched.  Each shift costs one
factorization (reused by the pencil's cache).

Source: the standard spectral transformation, e.g. Saad, *Numerical Methods for Large
Eigenvalue Problems* (2011), section 8.3; for index-2 pencils Cliffe, Garratt & Spence
(1994) and Meerbergen & Spence (1997).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse.linalg as spla

from ._checks import check_count, check_tolerance
from ._typing import Array, ComplexArray
from .pencils import Pencil

__all__ = ["EigenResult", "rightmost_eigenvalues", "shift_invert_operator"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class EigenResult:
    """Eigenvalues of a pencil found by shift-and-invert Arnoldi.

    Attributes
    ----------
    eigenvalues : (k,) complex ndarray
        Sorted by decreasing real part.
    eigenvectors : (n, k) complex ndarray or None
    residuals : (k,) ndarray
        ``||Pi^T (A v - lambda E v)||_2 / (||A v||_2 + |lambda| ||E v||_2)`` for unit
        ``v`` (the projection removes the pressure term of saddle-point pencils;
        ``A^T, E^T`` for the transposed pencil).
    shifts : tuple of complex
        The shifts used.
    """

    eigenvalues: ComplexArray
    eigenvectors: ComplexArray | None
    residuals: Array
    shifts: tuple[complex, ...]


def shift_invert_operator(pencil, sigma, trans=False):
    """``x -> (A - sigma E)^{-1} E x`` as a LinearOperator (real for a real ``sigma``)."""
    dtype = complex if complex(sigma).imag != 0 else float

    def matvec(x):
        x = np.asarray(x).reshape(-1)
        return pencil.solve_shifted(-sigma, pencil.apply_E(x, trans), trans)

    return spla.LinearOperator((pencil.n, pencil.n), matvec=matvec, dtype=dtype)


def rightmost_eigenvalues(
    pencil: Pencil,
    *,
    k: int = 6,
    shifts: complex | Sequence[complex] = (0.0,),
    ncv: int | None = None,
    tol: float = 1e-10,
    maxiter: int | None = None,
    seed: int = 0,
    return_eigenvectors: bool = True,
    trans: bool = False,
) -> EigenResult:
    """Return the ``k`` rightmost of the eigenvalues nearest to the given shifts.

    Parameters
    ----------
    pencil : Pencil
        Any pencil of the protocol (``apply_E``, ``solve_shifted``, ``apply_A``,
        ``project``).
    k : int, optional
        Number of eigenvalues returned (and computed per shift).
    shifts : sequence of complex, optional
        Shifts ``sigma``; eigenvalues nearest to each are computed and merged.  Put one
        to the right of the expected spectrum, or several along the imaginary axis to
        find oscillatory modes.
    ncv : int, optional
        Arnoldi basis size (default ``max(2 k + 1, 20)``).  A pencil with ``n <= ncv + 1``
        gets every eigenpair of the transform from ``n`` solves instead of Arnoldi.
    tol : float, optional
        ARPACK tolerance on the transformed eigenvalues, in (0, 1) (ARPACK's 0, machine
        precision, is about 1e-16).
    maxiter : int, optional
        ARPACK restarts, positive (default ``10 n``).
    seed : int, optional
        Seed of the random start vector (deterministic results).
    return_eigenvectors : bool, optional
    trans : bool, optional
        Use the transposed pencil ``(E^T, A^T)``: same eigenvalues, its eigenvectors are
        the (conjugated) left eigenvectors of ``(E, A)``.

    Returns
    -------
    EigenResult

    Raises
    ------
    ValueError
        For ``k`` not in ``[1, n - 2]`` (any positive ``k`` for a small pencil), no
        shifts, or a ``tol`` or ``maxiter`` out of range (ARPACK took a negative ``tol``
        for 0, and ``tol >= 1`` returned eigenvalues of that accuracy).
    """
    n = pencil.n
    small = n <= max(2 * k + 1, 20) + 1 if ncv is None else n <= ncv + 1
    if (
        isinstance(k, bool)
        or not isinstance(k, int | np.integer)
        or k < 1
        or (not small and k > n - 2)
    ):
        raise ValueError(f"k must be an integer in [1, {max(n - 2, 1)}], got {k!r}")
    tol = check_tolerance(tol, "tol")
    maxiter = None if maxiter is None else check_count(maxiter, "maxiter")
    shifts = tuple(np.atleast_1d(np.asarray(shifts, dtype=complex)))
    if not shifts or not all(np.isfinite(s) for s in shifts):
        raise ValueError(f"give at least one finite shift, got {shifts}")
    ncv = min(n - 1, max(2 * k + 1, 20)) if ncv is None else ncv
    rng = np.random.default_rng(seed)
    # Start inside the range of the solves (ker J for saddle-point pencils).
    start = pencil.solve_shifted(-shifts[0], pencil.apply_E(rng.standard_normal(n), trans), trans)
    values: list[ComplexArray] = []
    vectors: list[ComplexArray] = []
    for sigma in shifts:
        sigma = sigma.real if sigma.imag == 0 else sigma
        if small:  # every eigenpair of the transform: ARPACK needs k < n - 1
            mu, X = np.linalg.eig(
                pencil.solve_shifted(-sigma, pencil.apply_E(np.eye(n), trans), trans)
            )
        else:
            op = shift_invert_operator(pencil, sigma, trans)
            v0 = start.real if op.dtype == float else start.astype(complex)
            mu, X = spla.eigs(op, k=k, which="LM", ncv=ncv, tol=tol, maxiter=maxiter, v0=v0)
        finite = np.abs(mu) > 1e-14 * np.abs(mu).max()
        lam = sigma + 1.0 / mu[finite]
        logger.info(
            "shift %s: %d eigenvalues, rightmost %s",
            sigma,
            lam.size,
            lam[np.argmax(lam.real)] if lam.size else None,
        )
        values.append(lam)
        vectors.append(X[:, finite])
    lam = np.concatenate(values)
    X = np.hstack(vectors)
    # Merge the shifts: drop duplicates, keep the rightmost k.
    order = np.argsort(-lam.real, kind="stable")
    keep: list[int] = []
    for i in order:
        if all(abs(lam[i] - lam[j]) > 1e-8 * max(1.0, abs(lam[i])) for j in keep):
            keep.append(i)
        if len(keep) == k:
            break
    lam, X = lam[keep], X[:, keep]
    X = X / np.linalg.norm(X, axis=0)
    AX, EX = pencil.apply_A(X, trans), pencil.apply_E(X, trans)
    R = pencil.project(AX - EX * lam)
    scale = np.linalg.norm(AX, axis=0) + np.abs(lam) * np.linalg.norm(EX, axis=0)
    residuals = np.linalg.norm(R, axis=0) / scale
    return EigenResult(
        eigenvalues=lam,
        eigenvectors=X if return_eigenvectors else None,
        residuals=residuals,
        shifts=shifts,
    )
