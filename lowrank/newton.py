r"""Low-rank Newton-Kleinman-ADI for algebraic Riccati equations.

``trans=True`` solves the control equation

.. math:: A^T X E + E^T X A - \beta E^T X B B^T X E + C^T C = 0,

``trans=False`` the dual (filter) equation

.. math:: A Y E^T + E Y A^T - \beta E Y C^T C Y E^T + B B^T = 0,

projected on ``ker J`` for saddle-point pencils.  Source: Algorithm 3 (inexact
Kleinman-Newton with exact line search) of Benner, Heinkenschloss, Saak, Weichelt, "An
inexact low-rank Newton-ADI method for large-scale algebraic Riccati equations", Appl.
Numer. Math. 108 (2016).  In the common form of :mod:`lowrank.radi`
(``calA X calE^T + calE X calA^T - calE X G G^T X calE^T + F F^T = 0``) step k solves the
Lyapunov equation

.. math:: (\mathcal{A} - K_k G^T) X \mathcal{E}^T + \mathcal{E} X (\mathcal{A} - K_k G^T)^T
          + [F, K_k] [F, K_k]^T = 0

by LR-ADI on ``LowRankUpdate(pencil, ...)`` up to a residual ``W W^T`` with
``||W^T W|| <= eta_k ||R(X_k)||``, and with ``dK = calE X G - K_k`` the Riccati residual
along the step is ``R(X_k + t N) = (1 - t) R(X_k) + t W W^T - t^2 dK dK^T`` (BHSW 2016,
Sec. 3); its Frobenius norm is a quartic in t, minimized exactly on (0, 1] (t <= 1 keeps
the iterate a Gram factor).  At t = 1 the residual is ``W W^T - dK dK^T`` for free.

The iteration needs a stabilizing initial feedback; by default it takes it from a RADI
run to a loose tolerance (RADI needs none), from the Bernoulli equation on the unstable
eigenspace (`bernoulli_feedback`, ``K0='bernoulli'``), or the caller passes ``K0``.
A feedback that does not stabilize shows as an inner ADI that does not converge or a
line-search step below ``1e-3`` (from a stabilizing iterate the step reduces the
residual); the RADI start is then continued to a tighter tolerance and Newton restarts
from it.  This matters where the residual under-weights the unstable modes: on the
cylinder wake's filter equation (Robin slits, ``B ~ 1/eps``) a RADI iterate at
relative residual 1e-4 gave a first Newton step at 6e-11 whose feedback did not
stabilize, and the next inner ADI diverged.
"""

from __future__ import annotations

import logging
import time

import numpy as np
import scipy.linalg as sla

from ._checks import check_count, check_factor, check_tolerance
from .adi import _lradi
from .eigs import rightmost_eigenvalues
from .pencils import LowRankUpdate
from .radi import radi, riccati_factors
from .results import ConvergenceError, RiccatiResult, not_converged
from .shifts import check_shifts, penzl_shifts, ritz_values

__all__ = ["newton_adi", "bernoulli_feedback"]

logger = logging.getLogger(__name__)

#: A line-search step below this means the Newton direction is useless: the feedback of
#: the iterate does not stabilize.
_MIN_STEP = 1e-3
#: An inner ADI whose residual grows this much above its smallest value so far has an
#: unstable pencil.
_DIVERGE = 1e3


class _Factored:
    """A symmetric matrix ``U M U^T`` kept with orthonormal U and small diagonal M."""

    def __init__(self, U, M):
        if U.shape[1] == 0:
            self.U, self.d = U, np.zeros(0)
            return
        Q, Rf = sla.qr(U, mode="economic", check_finite=False)
        S = Rf @ M @ Rf.T
        d, V = np.linalg.eigh((S + S.T) / 2)
        keep = np.abs(d) > 1e-15 * np.abs(d).max(initial=0.0)
        self.U, self.d = Q @ V[:, keep], d[keep]

    def norm(self):
        return float(np.linalg.norm(self.d))


def _line_search(Rk, W, dK):
    """Minimize ``||(1 - t) R_k + t W W^T - t^2 dK dK^T||_F`` over t in (0, 1]."""
    U = np.hstack([Rk.U, W, dK])
    Q, Rf = sla.qr(U, mode="economic", check_finite=False)
    q, w = Rk.U.shape[1], W.shape[1]
    Ru, Rw, Rd = Rf[:, :q], Rf[:, q : q + w], Rf[:, q + w :]
    S_R = (Ru * Rk.d) @ Ru.T
    S_L = Rw @ Rw.T
    S_K = Rd @ Rd.T
    # S(t) = a + t b + t^2 c
    a, b, c = S_R, S_L - S_R, -S_K

    def ip(X, Y):
        return float(np.sum(X * Y))

    coeffs = [ip(c, c), 2 * ip(b, c), ip(b, b) + 2 * ip(a, c), 2 * ip(a, b), ip(a, a)]
    f = np.poly1d(coeffs)
    candidates = [1.0] + [
        float(r.real) for r in f.deriv().roots if abs(r.imag) < 1e-12 and 0 < r.real < 1
    ]
    return min(candidates, key=f)


def _compress(Z, rtol=1e-12):
    """Return a factor with orthogonal columns and the same ``Z Z^T`` (SVD truncated)."""
    if Z.shape[1] == 0:
        return Z
    Q, Rf = sla.qr(Z, mode="economic", check_finite=False)
    U, s, _ = sla.svd(Rf, check_finite=False)
    keep = s > rtol * s[0]
    return Q @ (U[:, keep] * s[keep])


def bernoulli_feedback(pencil, B, C, *, beta=1.0, trans=False, k=6, shifts=(0.0,)):
    r"""A stabilizing feedback from the Bernoulli equation on the unstable eigenspace.

    In the common form (closed loop ``calA - K G^T``, see :mod:`lowrank.radi`): with the
    unstable eigenvalues ``Lambda`` (``Re > 0``) of ``(calA, calE)`` and their
    eigenvectors ``V`` (``calA V = calE V Lambda``, in ``ker J``) and ``c = G^T V``, the
    stabilizing solution of the small Bernoulli equation is ``Q = Y^{-1} c^H`` with
    :math:`\Lambda^H Y + Y \Lambda = c^H c` (a Lyapunov equation), and ``K = calE V Q``
    maps ``Lambda`` to ``-conj(Lambda)``: ``(calA - K G^T) V = calE V (Lambda - Q c)`` and
    ``Lambda - Q c = -Y^{-1} Lambda^H Y``.  Every other eigenvalue stays where it is
    (its left eigenvector annihilates ``calE V``).  Source: the Bernoulli stabilization
    of Baensch, Benner, Saak, Weichelt, "Riccati-based boundary feedback stabilization
    of incompressible Navier-Stokes flows", SIAM J. Sci. Comput. 37 (2015), written for
    eigenvectors from `lowrank.eigs.rightmost_eigenvalues`.

    Parameters
    ----------
    pencil : Pencil
    B : (n, m) ndarray
    C : (p, n) ndarray
    beta : float
    trans : bool
        Control (closed loop ``A - beta B K^T``) or filter (``A - beta K C``).
    k : int
        Eigenvalues computed per shift: more than the unstable ones.
    shifts : sequence of complex
        Where to look for the unstable eigenvalues (see `rightmost_eigenvalues`); put
        one next to every unstable (pair of) eigenvalue(s).

    Returns
    -------
    (n, m) or (n, p) ndarray
        ``K0`` in the units of `newton_adi` (zero if no eigenvalue found is unstable).

    Raises
    ------
    np.linalg.LinAlgError
        If ``k`` eigenvalues per shift were all unstable (some may be missing: raise
        ``k``), or an unstable mode is not controllable (observable) through ``G``.
    """
    _, G, beta, _ = riccati_factors(pencil, B, C, beta, trans)
    found = rightmost_eigenvalues(pencil, k=k, shifts=shifts, trans=trans)
    unstable = found.eigenvalues.real > 0
    if unstable.all():
        raise np.linalg.LinAlgError(
            f"all {unstable.size} eigenvalues found are unstable: raise k to be sure no "
            "unstable one is missing"
        )
    if not unstable.any():
        return np.zeros((pencil.n, G.shape[1]))
    lam, V = found.eigenvalues[unstable], found.eigenvectors[:, unstable]
    # complete conjugate pairs (the search may return one member)
    pairs = np.abs(lam.imag) > 1e-10 * np.abs(lam)
    missing = [i for i in np.flatnonzero(pairs) if np.abs(lam - lam[i].conj()).min() > 1e-8]
    lam = np.concatenate([lam, lam[missing].conj()])
    V = np.hstack([V, V[:, missing].conj()])
    c = G.T @ V
    Y = sla.solve_continuous_lyapunov(np.diag(lam).conj().T, c.conj().T @ c)
    try:
        Q = np.linalg.solve(Y, c.conj().T)
    except np.linalg.LinAlgError as err:
        raise np.linalg.LinAlgError(
            f"an unstable mode among {lam} cannot be moved through G: {err}"
        ) from err
    K = pencil.apply_E(V @ Q, trans)
    if np.abs(K.imag).max() > 1e-8 * np.abs(K).max():
        raise np.linalg.LinAlgError("the Bernoulli feedback is not real: a pair is incomplete")
    logger.info("Bernoulli feedback: %d unstable eigenvalues %s", lam.size, lam)
    return K.real / np.sqrt(beta)


def newton_adi(
    pencil,
    B,
    C,
    *,
    beta=1.0,
    trans=False,
    tol=1e-10,
    maxiter=30,
    K0=None,
    init_tol=1e-4,
    forcing=0.1,
    shifts="projection",
    num_shifts=6,
    inner_maxiter=400,
    line_search=True,
    callback=None,
    warn=False,
):
    r"""Solve a Riccati equation by inexact Newton-Kleinman-ADI; ``X ~ Z Z^T``.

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
        In (0, 1].
    trans : bool
    tol : float
        Relative Frobenius residual (w.r.t. the projected constant term) to reach, in
        (0, 1), as ``init_tol`` and ``forcing``.
    maxiter : int
        Maximal number of Newton steps, positive, as ``inner_maxiter`` and
        ``num_shifts``.
    K0 : (n, m) or (n, p) ndarray or 'bernoulli', optional
        Stabilizing initial feedback in the units of the result's ``K`` (closed loop
        ``A - beta B K0^T`` or ``A - beta K0 C``); ``'bernoulli'`` computes it by
        `bernoulli_feedback` with its default search (eigenvalues near 0; call it
        yourself with ``shifts`` for oscillatory unstable modes).  Default: the feedback
        of a RADI run to relative residual ``init_tol``, whose iterate also starts the
        line search.
    init_tol : float
        Tolerance of that RADI run; continued to a tolerance 1e-2 tighter (and Newton
        restarted from it) whenever a Newton step shows that the feedback does not
        stabilize (see the module docstring).
    forcing : float
        Inner tolerance: LR-ADI stops at ``||W^T W|| <= forcing * min(1, rel) *
        ||R(X_k)||`` (rel the current relative residual: superlinear forcing), and
        never needs to go below a tenth of the outer target.
    shifts : {'projection', 'penzl'} or array_like of complex
        ADI shifts of the inner solves: adaptive projection shifts of each closed-loop
        pencil (default), ``num_shifts`` Penzl shifts chosen once from the Ritz values
        of the initial closed loop on the initial factor and used cyclically by every
        Newton step (one factorization each, fewer factorizations but more ADI steps),
        or fixed shifts used cyclically.
    num_shifts : int
        Number of Penzl shifts.
    inner_maxiter : int
    line_search : bool
    callback : callable, optional
        ``callback(iteration, rel_residual)`` after every Newton step.
    warn : bool
        Warn instead of raising ConvergenceError.

    Returns
    -------
    RiccatiResult
        ``inner_iterations`` and ``step_sizes`` per Newton step.

    Raises
    ------
    ValueError
        For ``B``, ``C`` or ``K0`` of another shape, complex or non-finite, ``beta``
        outside (0, 1], a tolerance outside (0, 1) or a count that is not a positive
        integer.
    ConvergenceError
        Carrying the partial result, unless ``warn``.
    """
    start = time.perf_counter()
    F, G, beta, equation = riccati_factors(pencil, B, C, beta, trans)
    tol = check_tolerance(tol, "tol")
    init_tol = check_tolerance(init_tol, "init_tol")
    forcing = check_tolerance(forcing, "forcing")
    maxiter = check_count(maxiter, "maxiter")
    inner_maxiter = check_count(inner_maxiter, "inner_maxiter")
    num_shifts = check_count(num_shifts, "num_shifts")
    factorizations0 = pencil.factorizations
    n, g = pencil.n, G.shape[1]
    W0 = pencil.project(F)
    norm0 = float(np.linalg.norm(W0.T @ W0))
    if norm0 == 0:
        raise ValueError("the constant term is zero (after projection): X = 0 solves it")
    timings = {"init": 0.0, "adi": 0.0, "line_search": 0.0}
    Rk = None
    Z = np.zeros((n, 0))
    t0 = time.perf_counter()
    from_radi = K0 is None
    if isinstance(K0, str):
        if K0 != "bernoulli":
            raise ValueError(f"K0 must be an array, None or 'bernoulli', got {K0!r}")
        K0 = bernoulli_feedback(pencil, B, C, beta=beta, trans=trans)
    if from_radi:
        init = radi(pencil, B, C, beta=beta, trans=trans, tol=init_tol)
        K, Z, Rk = _from_radi(init, beta)
    else:
        K = np.sqrt(beta) * pencil.project(check_factor(K0, (n, "k"), "K0"))
        if K.shape[1] != g:
            raise ValueError(f"K0 has {K.shape[1]} columns, expected {g}")
    timings["init"] = time.perf_counter() - t0

    def closed_loop(K):
        # calA - K G^T: A - G K^T for control (transposed solves), A - K G^T for the filter
        return LowRankUpdate(pencil, G, K) if trans else LowRankUpdate(pencil, K, G)

    def choose_shifts(Z, K):
        if isinstance(shifts, str):
            if shifts == "projection":
                return "projection"
            if shifts != "penzl":
                raise ValueError(
                    f"shifts must be 'projection', 'penzl' or an array, got {shifts!r}"
                )
            return _penzl_from(pencil, Z, K, G, trans, num_shifts) if Z.shape[1] else None
        return check_shifts(shifts)

    restarts = 0
    while True:  # one pass per start; a start whose feedback does not stabilize is redone
        cyclic = choose_shifts(Z, K)
        history, inner, steps = [], [], []
        used = list(init.shifts) if from_radi else []
        rel = Rk.norm() / norm0 if Rk is not None else np.inf
        k, failure = 0, None
        while not rel <= tol and k < maxiter:
            Rnorm = Rk.norm() if Rk is not None else norm0
            atol = max(forcing * min(1.0, rel) * Rnorm, 0.1 * tol * norm0)
            t0 = time.perf_counter()
            try:
                lyap = _lradi(
                    closed_loop(K),
                    np.hstack([W0, K]),
                    trans=trans,
                    tol=0.0,
                    atol=atol,
                    maxiter=inner_maxiter,
                    shifts="projection" if cyclic is None else cyclic,
                    callback=None,
                    warn=False,
                    norm0=norm0,
                    diverge=_DIVERGE,
                )
            except ConvergenceError as err:  # judged below, with the line search
                lyap = err.result
            timings["adi"] += time.perf_counter() - t0
            used.extend(lyap.shifts)
            Znew = lyap.Z
            Knew = pencil.apply_E(Znew, trans) @ (Znew.T @ G)
            dK = Knew - K
            t0 = time.perf_counter()
            step = _line_search(Rk, lyap.W, dK) if (line_search and Rk is not None) else 1.0
            timings["line_search"] += time.perf_counter() - t0
            if not lyap.converged or step < _MIN_STEP:
                failure = (
                    f"Newton-ADI step {k + 1}: the feedback does not stabilize, or the inner "
                    f"solves need more than inner_maxiter steps (inner ADI at "
                    f"{lyap.residuals[-1]:.1e} after {lyap.iterations} steps, line-search "
                    f"step {step:.1e})"
                )
                break
            if cyclic is None:
                cyclic = choose_shifts(Znew, K)
            if step == 1.0:
                Z, K = Znew, Knew
                Rk = _Factored(
                    np.hstack([lyap.W, dK]), sla.block_diag(np.eye(lyap.W.shape[1]), -np.eye(g))
                )
            else:
                Z = _compress(np.hstack([np.sqrt(1 - step) * Z, np.sqrt(step) * Znew]))
                K = (1 - step) * K + step * Knew
                U = np.hstack([Rk.U, lyap.W, dK])
                M = sla.block_diag(
                    (1 - step) * np.diag(Rk.d),
                    step * np.eye(lyap.W.shape[1]),
                    -(step**2) * np.eye(g),
                )
                Rk = _Factored(U, M)
            k += 1
            rel = Rk.norm() / norm0
            history.append(rel)
            inner.append(lyap.iterations)
            steps.append(step)
            logger.info(
                "Newton-ADI step %d: %d ADI steps, step size %.3g, relative residual %.3e",
                k,
                lyap.iterations,
                step,
                rel,
            )
            if callback is not None:
                callback(k, rel)
            if not np.isfinite(rel):
                break
        if failure is None or not (from_radi and init_tol > tol):
            break
        # Continue the RADI start to a tighter tolerance and restart from it.
        init_tol = max(init_tol * 1e-2, tol)
        logger.info("%s; RADI start continued to %.1e", failure, init_tol)
        t0 = time.perf_counter()
        init = radi(pencil, B, C, beta=beta, trans=trans, tol=init_tol, resume=init)
        timings["init"] += time.perf_counter() - t0
        K, Z, Rk = _from_radi(init, beta)
        restarts += 1
    if not history and Rk is not None:  # no Newton step: the start met tol
        history = [rel]
    result = RiccatiResult(
        Z=Z,
        K=K / np.sqrt(beta),
        residuals=np.array(history),
        shifts=np.array(used, dtype=complex),
        iterations=k,
        factorizations=pencil.factorizations - factorizations0,
        seconds=time.perf_counter() - start,
        method="newton-adi",
        beta=beta,
        trans=trans,
        converged=bool(rel <= tol),
        inner_iterations=tuple(inner),
        step_sizes=tuple(steps),
        restarts=restarts,
        timings=timings,
        fingerprint=equation,
    )
    if not result.converged:
        reason = (
            f"{failure}: pass a stabilizing K0, or K0=None for a RADI start"
            if failure is not None
            else "raise maxiter or inner_maxiter"
        )
        return not_converged(
            f"Newton-ADI stopped after {k} steps ({restarts} restarts) at relative residual "
            f"{rel:.3e} > {tol:.1e}: {reason}",
            result,
            warn,
        )
    return result


def _from_radi(init, beta):
    """Feedback (scaled), factor and factored residual of a RADI result."""
    K = np.sqrt(beta) * init.K
    return K, init.Z, _Factored(init.W, np.eye(init.W.shape[1]))


def _penzl_from(pencil, Z, K, G, trans, num):
    """Penzl shifts from the closed-loop Ritz values on the dominant part of range(Z)."""
    Zc = _compress(Z, rtol=1e-8)
    values = ritz_values(pencil, Zc[:, :60], trans=trans, K=K, G=G)
    values = values[values.real < 0]
    if values.size == 0:
        raise ConvergenceError(
            "the closed loop has no stable Ritz value: K0 does not stabilize; pass a "
            "stabilizing K0 or use radi",
            None,
        )
    return penzl_shifts(values, num)
