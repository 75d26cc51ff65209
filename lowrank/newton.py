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
residual).  The step that produced it was too inexact and is redone with a tighter
inner tolerance (`_newton_pass`); when the start's own feedback does not stabilize,
the RADI start is continued to a tighter tolerance and Newton restarts from it.  This
matters where the residual under-weights the unstable modes: on the cylinder wake's
filter equation (Robin slits, ``B ~ 1/eps``) a RADI iterate at relative residual 1e-4
gave a first Newton step at 6e-11 whose feedback did not stabilize, and the next
inner ADI diverged.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt
import scipy.linalg as sla

from ._checks import check_count, check_factor, check_tolerance
from ._typing import Array
from .adi import _lradi
from .eigs import rightmost_eigenvalues
from .errors import ConvergenceError, not_converged
from .pencils import LowRankUpdate, Pencil
from .radi import radi, riccati_factors
from .results import RiccatiResult
from .shifts import check_shifts, penzl_shifts, ritz_values

__all__ = ["newton_adi", "bernoulli_feedback"]

logger = logging.getLogger(__name__)

#: A line-search step below this means the Newton direction is useless: the feedback of
#: the iterate does not stabilize.
_MIN_STEP = 1e-3
#: An inner ADI whose residual grows this much above its smallest value so far has an
#: unstable pencil.
_DIVERGE = 1e3
#: A Newton step redone after its successor was refused tightens its inner tolerance
#: by this factor.
_TIGHTEN = 100.0
#: Redone steps per pass of Newton steps.
_REDOS = 2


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


def bernoulli_feedback(
    pencil: Pencil,
    B: npt.ArrayLike,
    C: npt.ArrayLike,
    *,
    beta: float = 1.0,
    trans: bool = False,
    k: int = 6,
    shifts: complex | Sequence[complex] = (0.0,),
) -> Array:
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
    assert found.eigenvectors is not None  # rightmost_eigenvalues returns them by default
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


# ----------------------------------------------------------------------------------------
# Steps of newton_adi (BHSW 2016, Algorithm 3)


@dataclass(frozen=True)
class _Iterate:
    """A Newton iterate: ``X_k ~ Z Z^T``, its feedback and its Riccati residual.

    Attributes
    ----------
    Z : (n, r) ndarray
    K : (n, g) ndarray
        ``calE Z Z^T G``, scaled by ``sqrt(beta)`` (the common form of :mod:`lowrank.radi`).
    R : _Factored or None
        ``R(X_k)``; None before the first step from a caller's feedback (``X_k`` unknown).
    radi : RiccatiResult or None
        The RADI run the iterate comes from, if it is a RADI start.
    """

    Z: np.ndarray
    K: np.ndarray
    R: object = None
    radi: object = None


def _radi_start(init, beta):
    """The iterate of a RADI result: its feedback (scaled), factor and residual ``W W^T``."""
    K = np.sqrt(beta) * init.K
    return _Iterate(init.Z, K, _Factored(init.W, np.eye(init.W.shape[1])), init)


def _initial_iterate(pencil, B, C, *, beta, trans, K0, init_tol, g):
    """The start of the iteration: a RADI run to ``init_tol``, Bernoulli, or ``K0``.

    Returns
    -------
    _Iterate
        Without a residual unless it is the RADI start.

    Raises
    ------
    ValueError
        For a string ``K0`` other than ``'bernoulli'`` or an array of another shape.
    """
    if K0 is None:
        return _radi_start(radi(pencil, B, C, beta=beta, trans=trans, tol=init_tol), beta)
    if isinstance(K0, str):
        if K0 != "bernoulli":
            raise ValueError(f"K0 must be an array, None or 'bernoulli', got {K0!r}")
        K0 = bernoulli_feedback(pencil, B, C, beta=beta, trans=trans)
    K = np.sqrt(beta) * pencil.project(check_factor(K0, (pencil.n, "k"), "K0"))
    if K.shape[1] != g:
        raise ValueError(f"K0 has {K.shape[1]} columns, expected {g}")
    return _Iterate(np.zeros((pencil.n, 0)), K)


@dataclass(frozen=True)
class _Direction:
    """The Newton direction of an iterate: the inner Lyapunov solve and its feedback.

    Attributes
    ----------
    lyap : LyapunovResult
        LR-ADI on the closed loop; ``lyap.Z`` is the next full Newton iterate and
        ``lyap.W`` the factor of its residual ``W W^T``.
    K : (n, g) ndarray
        ``calE Z Z^T G`` of ``lyap.Z``.
    dK : (n, g) ndarray
        ``K - K_k``.
    """

    lyap: object
    K: np.ndarray
    dK: np.ndarray  # noqa: N815 (the feedback step of BHSW 2016)


class _Kleinman:
    """The Newton-Kleinman step of one equation in the common form, with its timings.

    Parameters
    ----------
    pencil : Pencil
    G : (n, g) ndarray
    W0 : (n, f) ndarray
        The projected constant term ``F``.
    norm0 : float
        ``||W0^T W0||_F``, the scale of every relative residual.
    trans : bool
    shifts : {'projection', 'penzl'} or array_like of complex
    num_shifts : int
    inner_maxiter : int
    line_search : bool

    Attributes
    ----------
    timings : dict
        Seconds spent in the inner ADI (``'adi'``) and the line search.
    """

    def __init__(
        self, pencil, G, W0, norm0, *, trans, shifts, num_shifts, inner_maxiter, line_search
    ):
        self.pencil, self.G, self.W0, self.norm0, self.trans = pencil, G, W0, norm0, trans
        self.shifts, self.num_shifts = shifts, num_shifts
        self.inner_maxiter, self.line_search = inner_maxiter, line_search
        self.timings = {"adi": 0.0, "line_search": 0.0}

    def closed_loop(self, K):
        """The pencil ``calA - K G^T`` (``A - G K^T`` for control, transposed solves)."""
        if self.trans:
            return LowRankUpdate(self.pencil, self.G, K)
        return LowRankUpdate(self.pencil, K, self.G)

    def cyclic_shifts(self, Z, K):
        """Shifts every inner solve cycles through, or 'projection' (adaptive).

        Penzl shifts need the Ritz values of the closed loop ``K`` on ``range(Z)``:
        None while ``Z`` is empty (the first step then uses projection shifts).

        Raises
        ------
        ValueError
            For a string other than 'projection' or 'penzl'.
        ConvergenceError
            If the closed loop has no stable Ritz value (see `_penzl_from`).
        """
        if isinstance(self.shifts, str):
            if self.shifts == "projection":
                return "projection"
            if self.shifts != "penzl":
                raise ValueError(
                    f"shifts must be 'projection', 'penzl' or an array, got {self.shifts!r}"
                )
            if not Z.shape[1]:
                return None
            return _penzl_from(self.pencil, Z, K, self.G, self.trans, self.num_shifts)
        return check_shifts(self.shifts)

    def direction(self, iterate, atol, cyclic):
        """Solve the Lyapunov equation of ``iterate``'s closed loop by LR-ADI to ``atol``.

        An inner ADI that stops unconverged (at ``inner_maxiter`` or diverging) is
        returned as it is: the caller judges it, with the step size.

        Returns
        -------
        _Direction
        """
        t0 = time.perf_counter()
        try:
            lyap = _lradi(
                self.closed_loop(iterate.K),
                np.hstack([self.W0, iterate.K]),
                trans=self.trans,
                tol=0.0,
                atol=atol,
                maxiter=self.inner_maxiter,
                shifts="projection" if cyclic is None else cyclic,
                callback=None,
                warn=False,
                norm0=self.norm0,
                diverge=_DIVERGE,
            )
        except ConvergenceError as err:
            lyap = err.result
        self.timings["adi"] += time.perf_counter() - t0
        K = self.pencil.apply_E(lyap.Z, self.trans) @ (lyap.Z.T @ self.G)
        return _Direction(lyap, K, K - iterate.K)

    def step_size(self, iterate, direction):
        """The exact line search along ``direction`` (1 without it or without ``R(X_k)``)."""
        t0 = time.perf_counter()
        if self.line_search and iterate.R is not None:
            step = _line_search(iterate.R, direction.lyap.W, direction.dK)
        else:
            step = 1.0
        self.timings["line_search"] += time.perf_counter() - t0
        return step


def _move(iterate, direction, step):
    """``X_k + step N``: the new factor, feedback and residual (BHSW 2016, Sec. 3).

    At ``step = 1`` the residual is ``W W^T - dK dK^T``, else ``(1 - t) R(X_k) + t W W^T
    - t^2 dK dK^T`` and the factor ``[sqrt(1 - t) Z_k, sqrt(t) Z]`` is compressed.
    """
    W, dK, g = direction.lyap.W, direction.dK, direction.dK.shape[1]
    if step == 1.0:
        R = _Factored(np.hstack([W, dK]), sla.block_diag(np.eye(W.shape[1]), -np.eye(g)))
        return _Iterate(direction.lyap.Z, direction.K, R)
    Z = _compress(np.hstack([np.sqrt(1 - step) * iterate.Z, np.sqrt(step) * direction.lyap.Z]))
    K = (1 - step) * iterate.K + step * direction.K
    M = sla.block_diag(
        (1 - step) * np.diag(iterate.R.d), step * np.eye(W.shape[1]), -(step**2) * np.eye(g)
    )
    return _Iterate(Z, K, _Factored(np.hstack([iterate.R.U, W, dK]), M))


@dataclass
class _Pass:
    """The Newton steps from one start.

    Attributes
    ----------
    iterate : _Iterate
        The last accepted iterate (the start if no step was accepted).
    rel : float
        Its relative residual (``inf`` for a caller's feedback before the first step).
    history, inner, steps : list
        Relative residual, inner ADI steps and step size per Newton step.
    shifts : list of complex
        The start's RADI shifts and every inner shift.
    failure : str or None
        Why the last step was refused: the feedback does not stabilize.
    """

    iterate: _Iterate
    rel: float
    history: list = field(default_factory=list)
    inner: list = field(default_factory=list)
    steps: list = field(default_factory=list)
    shifts: list = field(default_factory=list)
    failure: object = None

    @property
    def iterations(self):
        """int: Newton steps accepted."""
        return len(self.history)


def _newton_pass(kleinman, start, *, tol, maxiter, forcing, callback):
    """Newton steps from ``start`` until ``tol``, ``maxiter`` or a refused step.

    A step is refused when its inner ADI did not converge or its line-search step is
    below `_MIN_STEP`: the feedback does not stabilize.  Inner tolerance: ``forcing *
    min(1, rel) * ||R(X_k)||``, not below a tenth of the outer target.

    An exact Newton-Kleinman step from a stabilizing feedback stabilizes; an inexact one
    need not (Feitzinger, Hylla, Sachs, "Inexact Kleinman-Newton method for Riccati
    equations", SIAM J. Matrix Anal. Appl. 31 (2009)).  So a refused step sends the
    iteration back one step, which is redone with an inner tolerance `_TIGHTEN` times
    tighter (at most `_REDOS` times a pass, and not below the floor); a refused first
    step, or one that cannot be redone, ends the pass.  On a small unstable
    saddle-point problem with a Bernoulli start (``tests/test_newton.py``), the fifth
    step's inner residual of 0.15 relative left a feedback whose closed loop has an
    eigenvalue at Re lambda = +0.019.

    Returns
    -------
    _Pass
    """
    norm0 = kleinman.norm0
    floor = 0.1 * tol * norm0
    cyclic = kleinman.cyclic_shifts(start.Z, start.K)
    rel = start.R.norm() / norm0 if start.R is not None else np.inf
    run = _Pass(start, rel, shifts=list(start.radi.shifts) if start.radi is not None else [])
    back = None  # (iterate, rel, atol) before the last accepted step
    redo_atol, redos = None, 0
    while not run.rel <= tol and run.iterations < maxiter:
        iterate = run.iterate
        Rnorm = iterate.R.norm() if iterate.R is not None else norm0
        if redo_atol is None:
            atol = max(forcing * min(1.0, run.rel) * Rnorm, floor)
        else:
            atol, redo_atol = redo_atol, None
        direction = kleinman.direction(iterate, atol, cyclic)
        lyap = direction.lyap
        run.shifts.extend(lyap.shifts)
        step = kleinman.step_size(iterate, direction)
        if not lyap.converged or step < _MIN_STEP:
            failure = (
                f"Newton-ADI step {run.iterations + 1}: the feedback does not stabilize, or "
                f"the inner solves need more than inner_maxiter steps (inner ADI at "
                f"{lyap.residuals[-1]:.1e} after {lyap.iterations} steps, line-search "
                f"step {step:.1e})"
            )
            if back is None or back[2] <= floor or redos == _REDOS:
                run.failure = failure
                return run
            run.iterate, run.rel, redo_atol = back[0], back[1], max(back[2] / _TIGHTEN, floor)
            for record in (run.history, run.inner, run.steps):
                record.pop()
            back, redos = None, redos + 1
            logger.info(
                "%s; step %d redone to %.1e", failure, run.iterations + 1, redo_atol / norm0
            )
            continue
        if cyclic is None:
            cyclic = kleinman.cyclic_shifts(lyap.Z, iterate.K)
        back = (iterate, run.rel, atol)
        run.iterate = _move(iterate, direction, step)
        run.rel = run.iterate.R.norm() / norm0
        run.history.append(run.rel)
        run.inner.append(lyap.iterations)
        run.steps.append(step)
        logger.info(
            "Newton-ADI step %d: %d ADI steps, step size %.3g, relative residual %.3e",
            run.iterations,
            lyap.iterations,
            step,
            run.rel,
        )
        if callback is not None:
            callback(run.iterations, run.rel)
        if not np.isfinite(run.rel):
            break
    return run


def _restart(pencil, B, C, start, failure, *, beta, trans, init_tol, tol):
    """Continue the RADI start to a tolerance 1e-2 tighter (not below ``tol``).

    Called when a Newton step from ``start`` was refused (``failure``): its feedback
    does not stabilize (see the module docstring).

    Returns
    -------
    iterate : _Iterate
        The continued RADI start (``radi(resume=...)``).
    init_tol : float
        Its tolerance.
    """
    init_tol = max(init_tol * 1e-2, tol)
    logger.info("%s; RADI start continued to %.1e", failure, init_tol)
    init = radi(pencil, B, C, beta=beta, trans=trans, tol=init_tol, resume=start.radi)
    return _radi_start(init, beta), init_tol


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


def newton_adi(
    pencil: Pencil,
    B: npt.ArrayLike,
    C: npt.ArrayLike,
    *,
    beta: float = 1.0,
    trans: bool = False,
    tol: float = 1e-10,
    maxiter: int = 30,
    K0: npt.ArrayLike | Literal["bernoulli"] | None = None,
    init_tol: float = 1e-4,
    forcing: float = 0.1,
    shifts: Literal["projection", "penzl"] | npt.ArrayLike = "projection",
    num_shifts: int = 6,
    inner_maxiter: int = 400,
    line_search: bool = True,
    callback: Callable[[int, float], object] | None = None,
    warn: bool = False,
) -> RiccatiResult:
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

    Examples
    --------
    >>> from lowrank import SparsePencil, newton_adi, riccati_residual
    >>> from lowrank.gallery import fdm_convection_diffusion
    >>> A, B, C = fdm_convection_diffusion(20)
    >>> pencil = SparsePencil(None, A)
    >>> result = newton_adi(pencil, B, C, tol=1e-10)
    >>> result.converged, bool(riccati_residual(pencil, result.Z, B, C) < 1e-10)
    (True, True)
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
    W0 = pencil.project(F)
    norm0 = float(np.linalg.norm(W0.T @ W0))
    if norm0 == 0:
        raise ValueError("the constant term is zero (after projection): X = 0 solves it")
    kleinman = _Kleinman(
        pencil,
        G,
        W0,
        norm0,
        trans=trans,
        shifts=shifts,
        num_shifts=num_shifts,
        inner_maxiter=inner_maxiter,
        line_search=line_search,
    )
    t0 = time.perf_counter()
    iterate = _initial_iterate(
        pencil, B, C, beta=beta, trans=trans, K0=K0, init_tol=init_tol, g=G.shape[1]
    )
    timings = {"init": time.perf_counter() - t0}
    restarts = 0
    while True:  # one pass per start; a RADI start whose feedback does not stabilize is redone
        run = _newton_pass(
            kleinman, iterate, tol=tol, maxiter=maxiter, forcing=forcing, callback=callback
        )
        if run.failure is None or not (iterate.radi is not None and init_tol > tol):
            break
        t0 = time.perf_counter()
        iterate, init_tol = _restart(
            pencil, B, C, iterate, run.failure, beta=beta, trans=trans, init_tol=init_tol, tol=tol
        )
        timings["init"] += time.perf_counter() - t0
        restarts += 1
    timings.update(kleinman.timings)
    # no Newton step: the start's residual (if it has one) is the history
    history = run.history or ([run.rel] if run.iterate.R is not None else [])
    result = RiccatiResult(
        Z=run.iterate.Z,
        K=run.iterate.K / np.sqrt(beta),
        residuals=np.array(history),
        shifts=np.array(run.shifts, dtype=complex),
        iterations=run.iterations,
        factorizations=pencil.factorizations - factorizations0,
        seconds=time.perf_counter() - start,
        method="newton-adi",
        beta=beta,
        trans=trans,
        converged=bool(run.rel <= tol),
        inner_iterations=tuple(run.inner),
        step_sizes=tuple(run.steps),
        restarts=restarts,
        timings=timings,
        fingerprint=equation,
    )
    if not result.converged:
        reason = (
            f"{run.failure}: pass a stabilizing K0, or K0=None for a RADI start"
            if run.failure is not None
            else "raise maxiter or inner_maxiter"
        )
        return not_converged(
            f"Newton-ADI stopped after {run.iterations} steps ({restarts} restarts) at "
            f"relative residual {run.rel:.3e} > {tol:.1e}: {reason}",
            result,
            warn,
        )
    return result
