r"""RADI: the low-rank ADI-type iteration for algebraic Riccati equations.

``trans=True`` solves the control equation

.. math:: A^T X E + E^T X A - \beta E^T X B B^T X E + C^T C = 0,

``trans=False`` the dual (filter) equation

.. math:: A Y E^T + E Y A^T - \beta E Y C^T C Y E^T + B B^T = 0,

with ``beta`` in (0, 1] (1 for LQG, ``1 - gamma^-2`` for the normalized H-inf pair).  For
saddle-point pencils these are the projected equations (11), (12) of the reference paper
on ``ker J``; only the constant term needs a projection (``W_0 = Pi^T C^T`` or
``Pi^T B``), every shifted solve returns columns in ``ker J``.

Both are written as

.. math:: \mathcal{A} X \mathcal{E}^T + \mathcal{E} X \mathcal{A}^T
          - \mathcal{E} X G G^T X \mathcal{E}^T + F F^T = 0

(``calA = A^T, calE = E^T, F = C^T, G = sqrt(beta) B`` for control; ``A, E, B,
sqrt(beta) C^T`` for the filter), which is the form of Algorithm 2 in Benner, Bujanovic,
Kuerschner, Saak, "RADI: a low-rank ADI-type algorithm for large scale algebraic Riccati
equations", Numer. Math. 138 (2018).  RADI needs no stabilizing initial feedback: it
converges to the stabilizing solution for unstable ``A``, and keeps the residual factor
``R`` (residual ``R R^T``) and the feedback ``K = calE X G`` for free.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import scipy.linalg as sla

from ._checks import check_beta, check_count, check_factor, check_tolerance
from .errors import not_converged
from .pencils import Pencil, digest, fingerprint
from .residuals import gram_norm
from .results import RiccatiResult
from .shifts import check_shifts, gap_shift, hamiltonian_shift, projection_shifts, solve_nearby

__all__ = ["radi", "radi_update", "check_beta", "riccati_fingerprint"]

logger = logging.getLogger(__name__)


def riccati_factors(pencil, B, C, beta, trans):
    """Return the checked, unprojected ``F``, scaled ``G``, ``beta`` and the fingerprint.

    The fingerprint identifies the equation: the pencil's (`lowrank.pencils.fingerprint`),
    ``B``, ``C``, ``beta`` and ``trans``.
    """
    n = pencil.n
    B = check_factor(B, (n, "m"), "B")
    Ct = check_factor(C, ("p", n), "C").T
    beta = check_beta(beta)
    F, G = (Ct, B) if trans else (B, Ct)
    equation = digest("riccati", fingerprint(pencil), B, Ct, beta, bool(trans))
    return F, np.sqrt(beta) * G, beta, equation


def riccati_fingerprint(
    pencil: Pencil, B: npt.ArrayLike, C: npt.ArrayLike, *, beta: float, trans: bool
) -> str:
    """Return the fingerprint a `RiccatiResult` of this equation carries.

    Parameters
    ----------
    pencil : Pencil
    B : (n, m) ndarray
    C : (p, n) ndarray
    beta : float
    trans : bool

    Returns
    -------
    str
    """
    return riccati_factors(pencil, B, C, beta, trans)[3]


def _sym_inv_sqrt_solve(Y, X):
    """Return ``X Y^{-1}`` and a factor ``L^{-T}`` with ``Y^{-1} = L^{-T} L^{-1}``."""
    L = sla.cholesky(Y, lower=True)
    XYinv = sla.cho_solve((L, True), X.T).T
    return XYinv, sla.solve_triangular(L, np.eye(len(Y)), lower=True).T


def radi(
    pencil: Pencil,
    B: npt.ArrayLike,
    C: npt.ArrayLike,
    *,
    beta: float = 1.0,
    trans: bool = False,
    tol: float = 1e-10,
    maxiter: int = 300,
    shifts: Literal["hamiltonian", "projection"] | npt.ArrayLike = "hamiltonian",
    subspace_blocks: int = 4,
    stall_steps: int | None = 3,
    resume: RiccatiResult | None = None,
    callback: Callable[[int, float], object] | None = None,
    warn: bool = False,
) -> RiccatiResult:
    r"""Solve a Riccati equation by RADI; ``X ~ Z Z^T``.

    ``trans=True`` (control):
    :math:`A^T X E + E^T X A - \beta E^T X B B^T X E + C^T C = 0`,
    feedback ``K = E^T Z Z^T B`` (closed loop ``A - beta B K^T``).
    ``trans=False`` (filter):
    :math:`A Y E^T + E Y A^T - \beta E Y C^T C Y E^T + B B^T = 0`,
    feedback ``K = E Z Z^T C^T`` (closed loop ``A - beta K C``).
    Projected on ``ker J`` for saddle-point pencils.

    Parameters
    ----------
    pencil : Pencil
    B : (n, m) or (n,) ndarray
        1-D is one column.
    C : (p, n) or (n,) ndarray
        1-D is one row.
    beta : float
        In (0, 1]; 1 for LQG, ``1 - gamma**-2`` for the normalized H-inf pair.
    trans : bool
    tol : float
        Relative residual ``||R^T R||_F / ||R_0^T R_0||_F`` to reach (``R_0`` the projected
        constant factor), in (0, 1).
    maxiter : int
        Maximal number of RADI steps (a complex pair counts two), positive.
    shifts : {'hamiltonian', 'projection'} or array_like of complex
        Residual-Hamiltonian shifts (BBKS 2018, Sec. 4.5; default), mirrored projection
        shifts of the closed-loop pencil, or fixed shifts used cyclically.
    subspace_blocks : int
        Number of newest solution blocks that span the projection space of the
        adaptive shifts.
    stall_steps : int or None
        Adaptive shifts only: when the residual has not halved over this many
        iterations, the next shift is `lowrank.shifts.gap_shift` (a real shift in the
        residual's spectral range that the shifts so far damp least; at most one per
        ``stall_steps + 1`` iterations).  Stiff modes need it: on the cylinder wake's
        Robin slits it took the control equations from 150-360 steps to 130-165
        (levels 0-2).  ``stall_steps=2`` saved another 12 % of the factorizations there
        but let the kept residual drift from the true one on a small unstable
        saddle-point test (3e-8 against 1e-12).  None or 0 switches it off.
    resume : RiccatiResult, optional
        A RADI result of the same equation (say at a looser ``tol``) to continue: its
        residual factor and feedback are the iteration's state, so the steps taken
        here extend its factor exactly as an uninterrupted run with the same shifts
        would.  Iterations, factorizations, shifts and seconds of the result include
        those of ``resume``; ``maxiter`` bounds the new steps.
    callback : callable, optional
        ``callback(iteration, rel_residual)`` after every step.
    warn : bool
        Warn instead of raising ConvergenceError when ``tol`` is not reached.

    Returns
    -------
    RiccatiResult
        With the residual factor ``W`` (residual ``W W^T``).

    Raises
    ------
    ValueError
        For ``B`` or ``C`` of another shape, complex or non-finite, ``beta`` outside
        (0, 1], ``tol`` outside (0, 1), a ``maxiter`` or ``subspace_blocks`` that is not a
        positive integer, or a zero constant term.
    ConvergenceError
        Carrying the partial result, unless ``warn``.

    Notes
    -----
    One step with shift ``s`` (``Re s < 0``), from Algorithm 2 of BBKS 2018:

    .. math::
        V &= \sqrt{-2 \operatorname{Re} s}\,
             (\mathcal{A} - K G^T + s \mathcal{E})^{-1} R, \qquad
        \tilde Y = I - \tfrac{1}{2 \operatorname{Re} s} (V^H G)(V^H G)^H, \\
        R &\leftarrow R + \sqrt{-2 \operatorname{Re} s}\, \mathcal{E} V \tilde Y^{-1},
        \qquad K \leftarrow K + \mathcal{E} V \tilde Y^{-1} V^H G, \qquad
        X \leftarrow X + V \tilde Y^{-1} V^H,

    with the low-rank term ``K G^T`` handled by Sherman-Morrison-Woodbury on the
    solves with ``[R, K]``.  A complex shift is followed by its conjugate without a
    second solve: with ``M = calA - K G^T + s calE`` the resolvent identity gives
    ``conj(M)^{-1} calE V = -Im(V) / Im(s)`` and ``conj(M)^{-1} R = conj(V) / sqrt(-2 Re
    s)``, so the second step is a small linear combination of ``Re V, Im V`` and the
    pair's update is stored as a real factor ``[Re V, Im V] T^{1/2}`` (the real
    arithmetic of BBKS 2018, Sec. 4.3, written through that identity).

    Examples
    --------
    The LQG control equation of the MAC Stokes pencil (index 2, 112 velocities):

    >>> from lowrank import SaddlePointPencil, radi, riccati_residual
    >>> from lowrank.gallery import mac_stokes
    >>> E, A, J, B, C = mac_stokes(8)
    >>> pencil = SaddlePointPencil(E, A, J)
    >>> result = radi(pencil, B, C, tol=1e-10)
    >>> result.converged, result.Z.shape[0]
    (True, 112)
    >>> bool(riccati_residual(pencil, result.Z, B, C) < 1e-10)
    True
    """
    start = time.perf_counter()
    F, G, beta, equation = riccati_factors(pencil, B, C, beta, trans)
    tol = check_tolerance(tol, "tol")
    maxiter = check_count(maxiter, "maxiter")
    subspace_blocks = check_count(subspace_blocks, "subspace_blocks")
    factorizations0 = pencil.factorizations
    n, g = pencil.n, G.shape[1]
    R = pencil.project(F)
    norm0 = gram_norm(R)
    if norm0 == 0:
        raise ValueError("the constant term is zero (after projection): X = 0 solves it")
    target = tol * norm0
    K = np.zeros((n, g))
    head, blocks, used, history = [], [], [], []  # head: the factor of ``resume``
    step = 0
    if resume is not None:
        _check_resume(resume, equation)
        R, K, step = resume.W, resume.K * np.sqrt(beta), resume.iterations
        head, used, history = [resume.Z], list(resume.shifts), list(resume.residuals)
        factorizations0 -= resume.factorizations
        start -= resume.seconds
    fixed = None
    if not isinstance(shifts, str):
        fixed = check_shifts(shifts)
    elif shifts not in ("hamiltonian", "projection"):
        raise ValueError(f"shifts must be 'hamiltonian', 'projection' or an array, got {shifts!r}")
    res = gram_norm(R)
    position = 0
    trail, gap_at, span = [res], -np.inf, None
    earlier = resume.timings if resume is not None else {}
    solve_seconds, shift_seconds = earlier.get("solve", 0.0), earlier.get("shifts", 0.0)
    basis = pencil.project(R, trans=True)
    stop = step + maxiter
    while res > target and step < stop:
        t = time.perf_counter()
        stalled = (
            fixed is None
            and stall_steps
            and len(trail) > stall_steps
            and trail[-1] > trail[-1 - stall_steps] / 2
            and len(trail) - gap_at > stall_steps
        )
        shift = None
        if fixed is not None:
            shift = fixed[position % len(fixed)]
            position += 1
        elif stalled:
            shift, span = gap_shift(pencil, R, used, trans=trans, K=K, G=G, span=span)
            gap_at = len(trail)
        if shift is None:
            shift = _next_shift(pencil, shifts, basis, R, K, G, trans)
        shift_seconds += time.perf_counter() - t
        t = time.perf_counter()
        shift, V = _solve(pencil, shift, R, K, G, trans, first=not (head or blocks))
        a = shift.real
        c = np.sqrt(-2 * a)
        solve_seconds += time.perf_counter() - t
        if shift.imag == 0:
            V = V.real
            VG = V.T @ G
            Yt = np.eye(V.shape[1]) - (VG @ VG.T) / (2 * a)
            EVY, Linv_T = _sym_inv_sqrt_solve(Yt, pencil.apply_E(V, trans))
            R = R + c * EVY
            K = K + EVY @ VG
            block = V @ Linv_T
            used.append(shift)
            step += 1
        else:
            R, K, block = _double_step(pencil, shift, V, R, K, G, trans)
            used.extend([shift, shift.conjugate()])
            step += 2
        blocks.append(block)
        basis = np.hstack(blocks[-subspace_blocks:])
        res = gram_norm(R)
        trail.append(res)
        history.extend([res / norm0] * (2 if shift.imag else 1))
        logger.info(
            "RADI step %d: shift %.4g%+.4gj, relative residual %.3e",
            step,
            shift.real,
            shift.imag,
            res / norm0,
        )
        if callback is not None:
            callback(step, res / norm0)
    Z = np.hstack(head + blocks) if head or blocks else np.zeros((n, 0))
    result = RiccatiResult(
        Z=Z,
        K=K / np.sqrt(beta),
        residuals=np.array(history),
        shifts=np.array(used, dtype=complex),
        iterations=step,
        factorizations=pencil.factorizations - factorizations0,
        seconds=time.perf_counter() - start,
        method="radi",
        beta=beta,
        trans=trans,
        converged=res <= target,
        W=R,
        timings={"solve": solve_seconds, "shifts": shift_seconds},
        fingerprint=equation,
    )
    if not result.converged:
        return not_converged(
            f"RADI stopped after {step} steps at relative residual {res / norm0:.3e} > "
            f"{tol:.1e}: raise maxiter or try shifts='projection'",
            result,
            warn,
        )
    return result


def radi_update(
    pencil: Pencil,
    B: npt.ArrayLike,
    C: npt.ArrayLike,
    previous: RiccatiResult,
    *,
    beta: float,
    tol: float = 1e-10,
    **options: Any,
) -> RiccatiResult:
    r"""Solve a Riccati equation from its solution at a larger ``beta``.

    With ``X_1 ~ Z_1 Z_1^T`` from `radi` at ``beta_1 > beta`` (residual ``W_1 W_1^T``,
    feedback ``K_1``), the residual of ``X_1`` at ``beta`` is

    .. math:: W_1 W_1^T + (\beta_1 - \beta) K_1 K_1^T \succeq 0,

    so ``X_1`` with the residual factor ``[W_1, sqrt(beta_1 - beta) K_1]`` and the
    feedback ``K_1`` is a state of RADI for the equation at ``beta``, and RADI continues
    from it (``radi(resume=...)``): its steps solve the Riccati equation of the
    correction ``X - X_1`` on the closed loop ``A - beta B K_1^T`` (control; ``A - beta
    K_1 C`` for the filter), whose constant term has rank ``p + m``.  Keeping ``W_1``
    makes ``X`` solve the equation at ``beta`` to ``tol`` whatever ``X_1``'s accuracy
    was.

    For the normalized H-inf pair (``beta = 1 - gamma^-2``) this steps from one gamma to
    a smaller one.  On the cylinder wake (level 2, LQG solution at 1e-6) the control
    equation at ``gamma = 1.05 gamma_MG`` reached 1e-6 in 21 steps against 90 afresh,
    but 1e-10 in about 100 further steps against 43 for the fresh solve; the filter's
    correction has ``p + m = 8`` columns against ``m = 2``, and cost more than a fresh
    solve.  A gamma search that needs two pairs at 1e-10 gains little from it, so
    `lowrank.robust.optimal_gamma` solves its pairs afresh.

    Parameters
    ----------
    pencil : Pencil
    B : (n, m) ndarray
    C : (p, n) ndarray
    previous : RiccatiResult
        A result of `radi` (or of this function) for this pencil, ``B`` and ``C`` at
        ``previous.beta > beta``; its ``trans`` is the equation's.
    beta : float
        In (0, previous.beta).
    tol : float
        Relative residual, in (0, 1), as in `radi`.
    **options
        Passed to `radi`.

    Returns
    -------
    RiccatiResult
        ``Z = [Z_1, Z_new]``; iterations, factorizations, shifts, residuals and seconds
        extend those of ``previous``.

    Raises
    ------
    ValueError
        For a ``previous`` that is not a RADI result of this pencil, ``B`` and ``C``, or
        whose ``beta`` is not larger than ``beta``; and as `radi`.
    ConvergenceError
        As `radi`.
    """
    if getattr(previous, "method", None) != "radi" or previous.W is None:
        raise ValueError("previous must be a RiccatiResult of radi (with its residual factor W)")
    trans = previous.trans
    F, _, beta, equation = riccati_factors(pencil, B, C, beta, trans)
    if previous.fingerprint != riccati_fingerprint(pencil, B, C, beta=previous.beta, trans=trans):
        raise ValueError(
            "previous solves another equation: its fingerprint differs from that of this "
            f"pencil, B and C at its beta = {previous.beta:.15g} (trans={trans}); update "
            "only a solution of the same pencil and matrices"
        )
    if not beta < previous.beta:
        raise ValueError(
            f"beta = {beta:.15g} must be smaller than previous.beta = {previous.beta:.15g}, "
            "else the residual of the previous solution is indefinite; continue a solution "
            "at its own beta with radi(resume=...)"
        )
    W = pencil.project(np.hstack([previous.W, np.sqrt(previous.beta - beta) * previous.K]))
    start = replace(
        previous,
        residuals=np.append(previous.residuals, gram_norm(W) / gram_norm(pencil.project(F))),
        beta=beta,
        converged=False,
        W=W,
        fingerprint=equation,
    )
    return radi(pencil, B, C, beta=beta, trans=trans, tol=tol, resume=start, **options)


def _check_resume(resume, equation):
    """Raise ValueError unless ``resume`` is a RADI result of the same equation."""
    if getattr(resume, "method", None) != "radi" or resume.W is None:
        raise ValueError("resume must be a RiccatiResult of radi (with its residual factor W)")
    if resume.fingerprint != equation:
        raise ValueError(
            "resume solves another equation: its fingerprint (pencil, B, C, beta, trans) "
            f"{resume.fingerprint[:12] or 'is missing'} differs from this one's "
            f"{equation[:12]} (trans={resume.trans}, beta={resume.beta:.15g} there); "
            "continue a result only with the pencil and matrices it was solved for"
        )


def _solve(pencil, shift, R, K, G, trans, *, first):
    """``V = sqrt(-2 Re s) (calA - K G^T + s calE)^{-1} R`` by SMW on solves with [R, K].

    Returns the shift actually used (see `lowrank.shifts.solve_nearby`) and ``V``.
    """
    if first:
        shift, L = solve_nearby(pencil, shift, R, trans)
        return shift, np.sqrt(-2 * shift.real) * L
    shift, LN = solve_nearby(pencil, shift, np.hstack([R, K]), trans)
    L, N = LN[:, : R.shape[1]], LN[:, R.shape[1] :]
    small = np.eye(G.shape[1]) - G.T @ N
    return shift, np.sqrt(-2 * shift.real) * (L + N @ np.linalg.solve(small, G.T @ L))


def _next_shift(pencil, strategy, basis, R, K, G, trans):
    """Residual-Hamiltonian shift with a projection-shift fallback."""
    shift = None
    if strategy == "hamiltonian":
        shift = hamiltonian_shift(pencil, basis, R, trans=trans, K=K, G=G)
    if shift is None:
        candidates = projection_shifts(pencil, basis, trans=trans, K=K, G=G, widen=True)
        if candidates.size == 0:
            raise np.linalg.LinAlgError(
                "RADI found no shift in the open left half-plane; pass shifts explicitly"
            )
        shift = candidates[0]
    return complex(shift)


def _double_step(pencil, shift, V1, R, K, G, trans):
    """RADI steps with ``shift`` and its conjugate from the one complex solve ``V1``.

    Everything after the solve lives in ``span[Re V1, Im V1] = Q``: ``V1 = Q C1`` and the
    second step's ``V2 = Q C2`` follow from the resolvent identity (see :func:`radi`).
    """
    a, b = shift.real, shift.imag
    c = np.sqrt(-2 * a)
    r = V1.shape[1]
    Q = np.hstack([V1.real, V1.imag])
    EQ = pencil.apply_E(Q, trans)
    GQ = G.T @ Q  # (g, 2r)
    eye = np.eye(r)
    C1 = np.vstack([eye, 1j * eye])
    C1bar = np.vstack([eye, -1j * eye])
    D = np.vstack([np.zeros((r, r)), eye])  # Im V1 = Q D

    V1G = C1.conj().T @ GQ.T  # V1^H G, (r, g)
    Y1 = eye - (V1G @ V1G.conj().T) / (2 * a)
    Y1inv = np.linalg.inv(Y1)
    # conj(M)^{-1} R1 and conj(M)^{-1} W1 with W1 = calE V1 Y1^{-1} V1^H G (K1 = K + W1)
    P_R = C1bar / c - (c / b) * (D @ Y1inv)
    P_W = -(1 / b) * (D @ Y1inv @ V1G)
    S = np.eye(GQ.shape[0]) - GQ @ P_W
    C2 = c * (P_R + P_W @ np.linalg.solve(S, GQ @ P_R))
    V2G = C2.conj().T @ GQ.T
    Y2 = eye - (V2G @ V2G.conj().T) / (2 * a)
    Y2inv = np.linalg.inv(Y2)
    R_new = R + c * (EQ @ (C1 @ Y1inv + C2 @ Y2inv)).real
    K_new = K + (EQ @ (C1 @ Y1inv @ V1G + C2 @ Y2inv @ V2G)).real
    T = C1 @ Y1inv @ C1.conj().T + C2 @ Y2inv @ C2.conj().T
    T = (T + T.conj().T).real / 2
    lam, U = np.linalg.eigh(T)
    keep = lam > 1e-14 * max(lam.max(), 0.0)
    block = Q @ (U[:, keep] * np.sqrt(lam[keep]))
    return R_new, K_new, block
