r"""Low-rank ADI for (E-generalized, projected) Lyapunov equations.

``trans=False`` solves

.. math:: A X E^T + E X A^T + B B^T = 0,

``trans=True`` the dual equation

.. math:: A^T X E + E^T X A + C^T C = 0

(pass ``C^T`` as the factor).  For a saddle-point pencil these are the projected
equations on ``ker J`` (``Pi^T (...) Pi`` and ``X = Pi X Pi^T``): the constant term is
projected once, every shifted solve returns columns in ``ker J``.

Source: the residual-factor form of LR-ADI with real double steps for complex-conjugate
shift pairs, Algorithm 4 of Benner, Kuerschner, Saak, "Efficient handling of complex
shift parameters in the low-rank ADI method", Numer. Algorithms 62 (2013), and the
adaptive projection shifts of Benner, Kuerschner, Saak, ETNA 43 (2014).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from ._checks import check_count, check_factor, check_tolerance
from .errors import not_converged
from .pencils import Pencil
from .residuals import gram_norm
from .results import LyapunovResult
from .shifts import check_shifts, penzl_shifts, projection_shifts, solve_nearby
from .stability import require_stable

__all__ = ["lradi"]

logger = logging.getLogger(__name__)

#: Newest solution blocks whose span gives the next projection shifts.
_SUBSPACE_BLOCKS = 4


def _next_shifts(pencil, blocks, trans):
    """The next shifts: Penzl's choice among the Ritz values on the newest blocks.

    As many shifts as the newest block has columns are chosen by Penzl's heuristic
    (`lowrank.shifts.penzl_shifts`) from the projection shifts (BKS 2014) on the span of
    the newest `_SUBSPACE_BLOCKS` solution blocks.  Every Ritz value on the span of all
    blocks since the previous choice made the factors 1.4-3.6x wider for the same
    residual (2D convection-diffusion, n = 90,000: 124 and 222 columns against 90 and
    90; MAC Stokes, 19,800 velocities: 490 and 475 against 135 and 135).  A narrower
    span fails where blocks have one column: on the triple chain (one input, one
    output) the span of one real block has one real Ritz value, no complex shift ever
    followed, and LR-ADI stalled at 2.6e-3 after 3,000 steps; with four blocks it
    converges in 1,120 and 1,050 steps.
    """
    candidates = projection_shifts(pencil, np.hstack(blocks[-_SUBSPACE_BLOCKS:]), trans=trans)
    if candidates.size == 0:
        return candidates
    return penzl_shifts(candidates, blocks[-1].shape[1])


def _initial_shifts(pencil, W0, trans):
    """Projection shifts from the span of the (projected) constant term, as in BKS 2014.

    Widened by ``A W0`` where the pencil vanishes on it (a second-order system's
    position output, see `lowrank.shifts.projection_shifts`).
    """
    V = pencil.project(W0, trans=True)
    shifts = projection_shifts(pencil, V, trans=trans, widen=True)
    if shifts.size == 0:
        raise np.linalg.LinAlgError(
            "no initial projection shift: all Ritz values on span(B) and span(A B) are on "
            "the imaginary axis; pass shifts explicitly"
        )
    return shifts


def lradi(
    pencil: Pencil,
    B: npt.ArrayLike,
    *,
    trans: bool = False,
    tol: float = 1e-10,
    maxiter: int = 500,
    shifts: Literal["projection"] | npt.ArrayLike = "projection",
    callback: Callable[[int, float], object] | None = None,
    warn: bool = False,
    check_stability: bool | dict[str, Any] = True,
) -> LyapunovResult:
    r"""Solve a Lyapunov equation by low-rank ADI; ``X ~ Z Z^T``.

    ``trans=False``: :math:`A X E^T + E X A^T + B B^T = 0`.
    ``trans=True``: :math:`A^T X E + E^T X A + B B^T = 0` (pass ``C^T`` as ``B`` for the
    observability equation).  Projected on ``ker J`` for saddle-point pencils.
    The pencil must be stable (on ``ker J``): for an unstable one the equation has no
    positive semidefinite solution, yet the residual can still fall below ``tol`` (on
    the open-loop cylinder wake to 7e-11: the stiff input directions of the Robin slits
    dominate the constant term and hide the unstable mode), so it is tested first.

    Parameters
    ----------
    pencil : Pencil
    B : (n, m) or (n,) ndarray
        Factor of the constant term, unprojected; 1-D is one column.
    trans : bool
    tol : float
        Relative residual ``||W^T W||_F / ||W_0^T W_0||_F`` to reach, in (0, 1).
    maxiter : int
        Maximal number of ADI steps (a complex pair counts two), positive.
    shifts : 'projection' or array_like of complex
        Adaptive projection shifts (the Ritz values on the span of the constant term,
        then Penzl's choice among those on the newest solution blocks, see
        `_next_shifts`), or fixed shifts used cyclically (one per conjugate pair, open
        left half-plane).
    callback : callable, optional
        ``callback(iteration, rel_residual)`` after every step.
    warn : bool
        Warn instead of raising ConvergenceError when ``tol`` is not reached.
    check_stability : bool or dict
        Test the pencil's stability first (`lowrank.stability.require_stable`; a dict
        holds its options).  Switch it off only for a pencil known to be stable.

    Returns
    -------
    LyapunovResult

    Raises
    ------
    ValueError
        For ``B`` of another shape, complex or non-finite, ``tol`` outside (0, 1) or a
        ``maxiter`` that is not a positive integer; for ``B = 0`` (on ``ker J``), whose
        solution is ``X = 0``.
    UnstableSystemError
        If the pencil has an eigenvalue on or right of the imaginary axis.
    ConvergenceError
        Carrying the partial result, unless ``warn``.

    Examples
    --------
    The controllability Gramian of a convection-diffusion operator (n = 400):

    >>> from lowrank import SparsePencil, lradi, lyapunov_residual
    >>> from lowrank.gallery import fdm_convection_diffusion
    >>> A, B, C = fdm_convection_diffusion(20)
    >>> pencil = SparsePencil(None, A)
    >>> result = lradi(pencil, B, tol=1e-10)
    >>> result.converged, bool(lyapunov_residual(pencil, result.Z, B) < 1e-10)
    (True, True)
    """
    tol = check_tolerance(tol, "tol")
    maxiter = check_count(maxiter, "maxiter")
    W0 = pencil.project(check_factor(B, (pencil.n, "m"), "B"))
    if not np.any(W0):
        raise ValueError("the constant term is zero (after projection): X = 0 solves it")
    if check_stability:
        options = check_stability if isinstance(check_stability, dict) else {}
        require_stable(pencil, "the pencil of the Lyapunov equation", **options)
    return _lradi(
        pencil,
        W0,
        trans=trans,
        tol=tol,
        atol=0.0,
        maxiter=maxiter,
        shifts=shifts,
        callback=callback,
        warn=warn,
    )


def _lradi(
    pencil, W0, *, trans, tol, atol, maxiter, shifts, callback, warn, norm0=None, diverge=None
):
    """LR-ADI on an already projected constant term W0 (BKS 2013, Algorithm 4).

    Stops when the residual norm is <= max(tol * norm0, atol); ``norm0`` defaults to
    ``||W0^T W0||_F``.  With ``diverge``, also stops (unconverged) once the residual
    exceeds ``diverge`` times the smallest one so far (an unstable pencil: the stable
    part converges first, then the unstable mode grows back).
    """
    start = time.perf_counter()
    factorizations0 = pencil.factorizations
    n = pencil.n
    adaptive = isinstance(shifts, str)
    if adaptive:
        if shifts != "projection":
            raise ValueError(f"shifts must be 'projection' or an array, got {shifts!r}")
        queue = _initial_shifts(pencil, W0, trans)
    else:
        queue = check_shifts(shifts)
        cyclic = queue
    W = W0.copy()
    norm0 = gram_norm(W0) if norm0 is None else norm0
    target = max(tol * norm0, atol)
    blocks, used, history = [], [], []
    res = gram_norm(W)
    smallest = res
    solve_seconds = shift_seconds = 0.0
    position, step = 0, 0
    while res > target and step < maxiter:
        if position == len(queue):
            t = time.perf_counter()
            if adaptive:
                new = _next_shifts(pencil, blocks, trans)
                queue = new if new.size else queue
            else:
                queue = cyclic
            position = 0
            shift_seconds += time.perf_counter() - t
        shift = queue[position]
        position += 1
        t = time.perf_counter()
        shift, V = solve_nearby(pencil, shift, W, trans)
        solve_seconds += time.perf_counter() - t
        a = shift.real
        if shift.imag == 0:
            V = V.real
            blocks.append(np.sqrt(-2 * a) * V)
            W = W - 2 * a * pencil.apply_E(V, trans)
            used.append(shift)
            step += 1
        else:
            delta = a / shift.imag
            Vr = V.real + delta * V.imag
            gamma = 2 * np.sqrt(-a)
            blocks.append(np.hstack([gamma * Vr, gamma * np.sqrt(delta**2 + 1) * V.imag]))
            W = W + gamma**2 * pencil.apply_E(Vr, trans)
            used.extend([shift, shift.conjugate()])
            step += 2
        res = gram_norm(W)
        history.extend([res / norm0] * (2 if shift.imag else 1))
        logger.info(
            "LR-ADI step %d: shift %.4g%+.4gj, relative residual %.3e",
            step,
            shift.real,
            shift.imag,
            res / norm0,
        )
        if callback is not None:
            callback(step, res / norm0)
        smallest = min(smallest, res)
        if diverge is not None and not res <= diverge * smallest:
            break
    Z = np.hstack(blocks) if blocks else np.zeros((n, 0))
    result = LyapunovResult(
        Z=Z,
        W=W,
        residuals=np.array(history),
        shifts=np.array(used, dtype=complex),
        iterations=step,
        factorizations=pencil.factorizations - factorizations0,
        seconds=time.perf_counter() - start,
        trans=trans,
        converged=res <= target,
        timings={"solve": solve_seconds, "shifts": shift_seconds},
    )
    if not result.converged:
        return not_converged(
            f"LR-ADI stopped after {step} steps at relative residual {res / norm0:.3e} > "
            f"{target / norm0:.1e}: raise maxiter or supply better shifts",
            result,
            warn,
        )
    return result
