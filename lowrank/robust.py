r"""Robust control: LQG and normalized H-infinity Riccati pairs, gamma, central controllers.

The equations ((4), (5), (11), (12) of Benner & Heiland),
on ``ker J`` for saddle-point pencils, with ``beta = 1 - gamma^{-2}`` (``beta = 1``, i.e.
``gamma = inf``, is the LQG pair):

.. math::
    A^T X E + E X A - \beta E X B B^T X E + C^T C = 0, \qquad X \approx Z_c Z_c^T,

    A Y E + E Y A^T - \beta E Y C^T C Y E + B B^T = 0, \qquad Y \approx Z_o Z_o^T.

In the coordinates of the ODE realization (10) the Gramians are ``E X E`` and ``Y``, so
the characteristic values are the singular values of ``Z_c^T E Z_o`` and
``rho(X Y) = sigma_max^2``.

The controller convention of the whole package: a controller is a small dense
state-space system driven by the output error,

.. math:: x_K' = A_K x_K + B_K (y - y_{ref}), \qquad u = C_K x_K,

closing the loop with positive feedback, ``u = K (y - y_ref)``.
"""

from __future__ import annotations

import logging
import numbers
import time
from collections.abc import MutableMapping, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeAlias

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.optimize import brentq

from ._checks import check_count, check_tolerance
from ._typing import Array
from .bt import _chooser, square_root_projection
from .eigs import EigenResult, rightmost_eigenvalues
from .hinf import HinfResult, hinf_norm
from .pencils import LowRankUpdate, Pencil, SparsePencil
from .radi import radi, riccati_fingerprint
from .stability import StabilityResult, require_stable, stability
from .transfer import DescriptorSystem, SystemSum

__all__ = [
    "Controller",
    "RiccatiPair",
    "GammaResult",
    "riccati_pair",
    "optimal_gamma",
    "FullOrderController",
    "central_controller",
    "full_order_central_controller",
    "mcfarlane_glover_controller",
    "RobustController",
    "robust_controller",
    "coprime_factors",
    "coprime_perturbation",
    "closed_loop_pencil",
    "closed_loop_eigenvalues",
    "closed_loop_stability",
    "check_pair",
    "robustness_margin",
]

logger = logging.getLogger(__name__)


class _ControllerPorts:
    """Inputs and outputs of a controller from its ``B`` (n_K x p) and ``C`` (m x n_K)."""

    @property
    def n_outputs(self):
        """Number of plant outputs p the controller reads."""
        return self.B.shape[1]

    @property
    def n_inputs(self):
        """Number of plant inputs m the controller drives."""
        return self.C.shape[0]


@dataclass(frozen=True)
class Controller(_ControllerPorts):
    """Dense state-space controller ``x_K' = A x_K + B e``, ``u = C x_K``.

    Attributes
    ----------
    A : (k, k) ndarray
    B : (k, p) ndarray
        Input matrix for the output error ``e = y - y_ref`` (p outputs of the plant).
    C : (m, k) ndarray
        Output matrix producing the control ``u`` (m inputs of the plant).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray

    def __post_init__(self):
        A, B, C = (np.asarray(M, dtype=float) for M in (self.A, self.B, self.C))
        k = A.shape[0]
        if A.shape != (k, k) or B.ndim != 2 or B.shape[0] != k or C.ndim != 2 or C.shape[1] != k:
            raise ValueError(
                f"controller matrices do not fit: A {A.shape}, B {B.shape}, C {C.shape}; "
                "expected (k, k), (k, p), (m, k)"
            )
        for name, M in (("A", A), ("B", B), ("C", C)):
            if not np.all(np.isfinite(M)):
                raise ValueError(f"controller matrix {name} has non-finite entries")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "C", C)

    @property
    def order(self):
        """Number of controller states k."""
        return self.A.shape[0]


@dataclass(frozen=True)
class FullOrderController(_ControllerPorts):
    """Descriptor controller ``E x_K' = (A - U V^T) x_K + B e``, ``u = C x_K``.

    Its pencil is a rank-(m + p) `LowRankUpdate` of the plant's, so it is applied through
    the plant's sparse solves and low-rank factors, never as an n x n dense matrix.

    Attributes
    ----------
    pencil : LowRankUpdate
    B : (n, p) ndarray
        Input matrix for the output error ``e = y - y_ref``.
    C : (m, n) ndarray
        Output matrix producing the control ``u``.
    """

    pencil: LowRankUpdate
    B: np.ndarray
    C: np.ndarray

    @property
    def order(self):
        """Number of controller states n (those of the plant)."""
        return self.pencil.n

    def transfer_function(self):
        """The controller as a `DescriptorSystem` ``K(s) = C (sE - A_K)^{-1} B``."""
        return DescriptorSystem(self.pencil, self.B, self.C)


#: A controller of this module: reduced (dense) or full order (on the plant's pencil).
AnyController: TypeAlias = "Controller | FullOrderController"


# ----------------------------------------------------------------------------------------
# Riccati pairs and gamma


def _beta(gamma):
    """Return ``beta = 1 - gamma^-2`` of the pair for ``gamma`` (1 for LQG, ``+inf``).

    Raises
    ------
    ValueError
        Unless ``gamma`` is ``+inf`` or a finite real number larger than 1.
    """
    if isinstance(gamma, bool) or not isinstance(gamma, numbers.Real):
        raise ValueError(f"gamma must be a real number, got {gamma!r}")
    gamma = float(gamma)
    if gamma == np.inf:
        return 1.0
    if not gamma > 1:  # also -inf and nan
        raise ValueError(
            f"gamma must be +inf (the LQG pair) or a finite number larger than 1 "
            f"(beta = 1 - gamma^-2 must be positive), got {gamma}"
        )
    return 1.0 - gamma**-2


@dataclass(frozen=True)
class RiccatiPair:
    """Control and filter solutions of one Riccati pair.

    Attributes
    ----------
    gamma : float
        ``inf`` for the LQG pair.
    beta : float
    control, filter : RiccatiResult
        ``X ~ Zc Zc^T`` (``control.Z``) and ``Y ~ Zo Zo^T`` (``filter.Z``).
    sigma : (r,) ndarray
        Characteristic values, the singular values of ``Zc^T E Zo``, descending.
    """

    gamma: float
    beta: float
    control: object
    filter: object
    sigma: np.ndarray

    @property
    def Zc(self):
        """(n, rc) control factor."""
        return self.control.Z

    @property
    def Zo(self):
        """(n, ro) filter factor."""
        return self.filter.Z

    @property
    def rho(self):
        """Spectral radius of ``X Y`` in ODE coordinates, ``sigma_max^2``."""
        return float(self.sigma[0] ** 2) if self.sigma.size else 0.0


def riccati_pair(
    pencil: Pencil,
    B: Array,
    C: Array,
    *,
    gamma: float = np.inf,
    tol: float = 1e-10,
    filter_tol: float | None = None,
    resume: RiccatiPair | None = None,
    **options: Any,
) -> RiccatiPair:
    """Solve the control and filter Riccati equations of the pair for ``gamma``.

    Parameters
    ----------
    pencil : Pencil
    B : (n, m) ndarray
    C : (p, n) ndarray
    gamma : float
        ``+inf`` for LQG (``beta = 1``), else a finite ``gamma > 1`` with ``beta = 1 -
        gamma^-2`` (normalized H-inf).
    tol : float
        Relative residual of the control equation (RADI), in (0, 1).
    filter_tol : float, optional
        Relative residual of the filter equation, in (0, 1); default ``tol / 100``.  The filter's
        constant term ``B B^T`` is dominated by stiff input directions (the Robin slits,
        ``B ~ 1 / eps``), so its relative residual under-weights the unstable modes: on
        the cylinder wake (level 2, l = 8, gamma = 5.5) the filter solution at 1e-10 was
        not stabilizing (closed-loop eigenvalue 0.80 + 11.6i left in place), at 1e-11 it
        was, and rho(X Y) moved by 3 % from 1e-10 to 1e-12 and by 6e-5 from 1e-12 to
        1e-14.  The control equation has no such bias: rho(X Y) agreed to 1e-9 between
        control residuals 1e-4 and 1e-12.
    resume : RiccatiPair, optional
        A pair for the same ``gamma``: each equation that has not reached its tolerance
        continues from it (``radi(resume=...)``); ``resume`` itself is returned if both
        have.
    **options
        Passed to `lowrank.radi.radi`.

    Returns
    -------
    RiccatiPair

    Raises
    ------
    ValueError
        For a ``gamma`` that is neither ``+inf`` nor a finite number above 1, a tolerance
        outside (0, 1), or a ``resume`` of another ``gamma``.

    Examples
    --------
    The LQG pair (``gamma = inf``) of the MAC Stokes pencil:

    >>> import numpy as np
    >>> from lowrank import SaddlePointPencil, riccati_pair
    >>> from lowrank.gallery import mac_stokes
    >>> E, A, J, B, C = mac_stokes(8)
    >>> pair = riccati_pair(SaddlePointPencil(E, A, J), B, C)
    >>> pair.gamma, pair.control.converged, pair.filter.converged
    (inf, True, True)
    """
    beta = _beta(gamma)
    tol = check_tolerance(tol, "tol")
    filter_tol = check_tolerance(tol / 100 if filter_tol is None else filter_tol, "filter_tol")
    if resume is not None:
        if resume.gamma != gamma:
            raise ValueError(f"resume is the pair for gamma = {resume.gamma}, not {gamma}")
        check_pair(pencil, B, C, resume)

    def solve(trans, tol, previous):
        if previous is not None and previous.rel_residual <= tol:
            return previous
        return radi(pencil, B, C, beta=beta, trans=trans, tol=tol, resume=previous, **options)

    control = solve(True, tol, resume and resume.control)
    filt = solve(False, filter_tol, resume and resume.filter)
    if resume is not None and control is resume.control and filt is resume.filter:
        return resume
    S = control.Z.T @ pencil.apply_E(filt.Z)
    sigma = sla.svdvals(S) if S.size else np.zeros(0)
    logger.info(
        "Riccati pair gamma=%.6g: ranks %d/%d, rho(XY)=%.6g",
        gamma,
        control.Z.shape[1],
        filt.Z.shape[1],
        sigma[0] ** 2 if sigma.size else 0.0,
    )
    return RiccatiPair(float(gamma), beta, control, filt, sigma)


@dataclass(frozen=True)
class GammaResult:
    """The optimal gamma of the normalized H-inf pair and the McFarlane-Glover value.

    Attributes
    ----------
    gamma : float
        Smallest gamma with ``rho(X Y) < gamma^2`` (the stabilizing solutions exist for
        every gamma > 1), to the requested relative tolerance.
    gamma_mg : float
        ``sqrt(1 + rho(X2 Y2))`` of the LQG pair.
    pair : RiccatiPair
        The pair at ``gamma``.
    lqg : RiccatiPair
    evaluations : tuple of (gamma, rho)
        Every pair solved during the search.
    seconds : float
    """

    gamma: float
    gamma_mg: float
    pair: RiccatiPair
    lqg: RiccatiPair
    evaluations: tuple
    seconds: float = field(default=0.0)


def optimal_gamma(
    pencil: Pencil,
    B: Array,
    C: Array,
    *,
    rtol: float = 1e-4,
    tol: float = 1e-10,
    search_tol: float | None = None,
    filter_tol: float | None = None,
    first: float = 1.0,
    max_pairs: int = 40,
    secant_steps: int = 6,
    pairs: MutableMapping[float, RiccatiPair] | None = None,
    **options: Any,
) -> GammaResult:
    r"""Find the optimal gamma of the normalized H-inf Riccati pair.

    The root of :math:`f(\gamma) = \rho(X_\gamma Y_\gamma) / \gamma^2 - 1` (``f > 0``
    below the optimum, where the central controller does not exist).  In
    :math:`x = \gamma^{-2}` (so ``beta = 1 - x``; ``x = 0`` is the LQG pair) the spectral
    radius is nearly linear, so each estimate is the root of :math:`x\, \rho(x) = 1` on
    the line through the two latest evaluations (from the LQG pair and the first one it
    is the fixed point ``sqrt(rho)`` corrected for the slope), moved by ``rtol / 4`` to
    the side of the root that the bracket still lacks: on the cylinder wake two pairs
    after the first bracket the optimum to ``rtol``; Brent's method finishes otherwise.
    During the search the control equations are solved to ``search_tol`` only (on the
    cylinder wake rho(X Y) does not change below control residuals of 1e-4, see
    `riccati_pair`); the pair returned is then continued to ``tol`` and must stay
    feasible, else the next feasible gamma evaluated is refined.

    Parameters
    ----------
    pencil : Pencil
    B : (n, m) ndarray
    C : (p, n) ndarray
    rtol : float
        Relative accuracy of gamma, in (0, 1) as every tolerance here.
    tol : float
        Relative residual of the control equation of the returned pair.
    search_tol : float, optional
        Relative residual of the control equations during the search; default
        ``rtol / 100`` (not below ``tol``).
    filter_tol : float, optional
        Relative residual of every filter equation (default ``tol / 100``, see
        `riccati_pair`).
    first : float
        The first H-inf pair is solved at ``first * gamma_MG`` (McFarlane-Glover): pass
        the factor of a pair needed anyway, such as a controller's, and the search reuses
        it (it lands in ``pairs``).
    max_pairs : int
        Maximal number of Riccati pairs (bracketing and Brent together), positive.
    secant_steps : int
        Maximal number of secant evaluations before Brent's method, positive.
    pairs : MutableMapping, optional
        Memo of solved pairs keyed by gamma (``inf`` for LQG), read and extended (a pair
        is refined in place when tighter tolerances are asked); pass a disk-backed
        mapping to keep the Riccati factors across runs.
    **options
        Passed to `lowrank.radi.radi`.

    Returns
    -------
    GammaResult
        ``pair`` solved to ``tol``; ``lqg`` to ``search_tol``.

    Raises
    ------
    ValueError
        For a tolerance outside (0, 1), a ``max_pairs`` or ``secant_steps`` that is not a
        positive integer, or a ``first`` that is not positive.
    """
    rtol = check_tolerance(rtol, "rtol")
    tol = check_tolerance(tol, "tol")
    max_pairs = check_count(max_pairs, "max_pairs")
    secant_steps = check_count(secant_steps, "secant_steps")
    if not (isinstance(first, numbers.Real) and 0 < first < np.inf):
        raise ValueError(f"first must be a positive finite number, got {first!r}")
    start = time.perf_counter()
    filter_tol = check_tolerance(tol / 100 if filter_tol is None else filter_tol, "filter_tol")
    search_tol = check_tolerance(rtol / 100 if search_tol is None else search_tol, "search_tol")
    search_tol = max(search_tol, tol)
    search = _GammaSearch(
        pencil,
        B,
        C,
        memo={} if pairs is None else pairs,
        max_pairs=max_pairs,
        search_tol=search_tol,
        filter_tol=filter_tol,
        reuse_rtol=rtol / 100,
        options=options,
    )
    lqg = search.pair(np.inf)
    gamma_mg = float(np.sqrt(1.0 + lqg.rho))
    gamma = first * gamma_mg
    if not gamma > 1:
        raise ValueError(f"first * gamma_MG = {gamma:.6g} must exceed 1 (beta = 1 - gamma^-2)")
    low, high = _secant_bracket(search, lqg, gamma, rtol=rtol, secant_steps=secant_steps)
    root = low
    if high - low > rtol * low:
        root = brentq(search.excess, low, high, xtol=rtol * low / 4, rtol=4 * np.finfo(float).eps)
    gamma, best = _refined_pair(search, root, tol=tol, rtol=rtol)
    logger.info(
        "optimal gamma %.6g (McFarlane-Glover %.6g), %d pairs",
        gamma,
        gamma_mg,
        len(search.evaluated),
    )
    return GammaResult(
        gamma=gamma,
        gamma_mg=gamma_mg,
        pair=best,
        lqg=lqg,
        evaluations=tuple(search.evaluations()),
        seconds=time.perf_counter() - start,
    )


def _feasible(gamma, pair):
    """Whether the central controller of ``pair`` exists: ``rho(X Y) < gamma^2``."""
    return pair.rho < gamma**2


class _GammaSearch:
    """The Riccati pairs evaluated by one search for the optimal gamma.

    Parameters
    ----------
    pencil : Pencil
    B : (n, m) ndarray
    C : (p, n) ndarray
    memo : MutableMapping
        Solved pairs keyed by gamma, read and extended (see `optimal_gamma`).
    max_pairs : int
        Maximal number of gammas evaluated.
    search_tol, filter_tol : float
        Relative residuals of the control and filter equations.
    reuse_rtol : float
        A gamma within this relative distance of a gamma of the memo is evaluated as that
        one (see `pair`).
    options : dict
        Passed to `lowrank.radi.radi`.

    Attributes
    ----------
    evaluated : dict
        The latest pair of every gamma evaluated, by gamma (``inf`` for LQG).
    """

    def __init__(
        self, pencil, B, C, *, memo, max_pairs, search_tol, filter_tol, reuse_rtol, options
    ):
        self.pencil, self.B, self.C = pencil, B, C
        self.memo, self.max_pairs = memo, max_pairs
        self.search_tol, self.filter_tol, self.options = search_tol, filter_tol, options
        self.reuse_rtol = reuse_rtol
        self.evaluated = {}

    def evaluations(self):
        """Every gamma evaluated and its ``rho(X Y)``: a list of pairs, ascending."""
        return sorted((g, p.rho) for g, p in self.evaluated.items())

    def pair(self, gamma, control_tol=None):
        """The pair for ``gamma``, its control equation solved to ``control_tol``.

        A pair of the memo or evaluated before is continued (`riccati_pair` with
        ``resume``) and replaced in the memo if that solved anything.  A new ``gamma``
        within ``reuse_rtol`` of a gamma of the memo is evaluated as that one (the pair's
        ``gamma`` says which): a search rerun from a disk-backed memo computes its
        estimates from pairs refined since they were stored, whose ``rho(X Y)`` differ
        in the last digits, and each estimate would otherwise miss the stored pair and
        be solved anew.

        Parameters
        ----------
        gamma : float
        control_tol : float, optional
            Default ``search_tol``.

        Returns
        -------
        RiccatiPair

        Raises
        ------
        np.linalg.LinAlgError
            For a new gamma once ``max_pairs`` have been evaluated.
        """
        control_tol = self.search_tol if control_tol is None else control_tol
        if gamma not in self.evaluated and np.isfinite(gamma):
            near = [g for g in self.memo if abs(g - gamma) <= self.reuse_rtol * gamma]
            gamma = min(near, key=lambda g: abs(g - gamma), default=gamma)
        known = self.evaluated.get(gamma)
        if known is None:
            if len(self.evaluated) >= self.max_pairs:
                raise np.linalg.LinAlgError(
                    f"optimal_gamma: {self.max_pairs} Riccati pairs did not bracket/resolve "
                    f"gamma; evaluated {self.evaluations()}"
                )
            known = self.memo.get(gamma)
        solved = riccati_pair(
            self.pencil,
            self.B,
            self.C,
            gamma=gamma,
            tol=control_tol,
            filter_tol=self.filter_tol,
            resume=known,
            **self.options,
        )
        if solved is not known:
            self.memo[gamma] = solved
        self.evaluated[gamma] = solved
        return solved

    def excess(self, gamma):
        """``rho(X Y) / gamma^2 - 1``, positive below the optimal gamma (see `pair`)."""
        pair = self.pair(gamma)
        return pair.rho / pair.gamma**2 - 1.0


def _secant_bracket(search, lqg, gamma, *, rtol, secant_steps):
    """Bracket the optimal gamma by secant steps in ``x = gamma^-2``, from ``gamma``.

    Each estimate is `_secant_gamma` of the two latest points ``(x, rho)`` (the first
    two: the LQG pair at ``x = 0`` and ``gamma``), moved by ``rtol / 4`` towards the
    side of the root the bracket still lacks; an estimate outside the bracket is
    replaced by bisection, or by doubling ``gamma - 1`` while no gamma is feasible.

    Returns
    -------
    low, high : float
        An infeasible and a feasible gamma; ``high - low <= rtol * low`` if the secant
        steps resolved the optimum.

    Raises
    ------
    np.linalg.LinAlgError
        If ``secant_steps`` evaluations found no feasible or no infeasible gamma.
    """
    low, high = 1.0, np.inf
    margin = rtol / 4
    points = [(0.0, lqg.rho)]  # (x, rho) with x = gamma^-2
    for _ in range(secant_steps):
        solved = search.pair(gamma)
        gamma = solved.gamma  # a stored pair's, if one was this close
        if _feasible(gamma, solved):
            high = gamma
        else:
            low = gamma
        if high - low <= rtol * low:
            break
        points.append((gamma**-2, solved.rho))
        side = 1.0 if gamma == low else -1.0  # towards the side not yet evaluated
        trial = _secant_gamma(*points[-2:]) * (1 + side * margin)
        if not low < trial < high:  # a poor estimate: bisect, or grow the bracket
            trial = (low + high) / 2 if high < np.inf else 1 + 2 * (low - 1)
        gamma = trial
    if high == np.inf or low == 1.0:
        raise np.linalg.LinAlgError(
            f"optimal_gamma: {secant_steps} secant steps did not bracket gamma; "
            f"evaluated {search.evaluations()}"
        )
    return low, high


def _refined_pair(search, root, *, tol, rtol):
    """The smallest gamma evaluated at or above ``root`` that stays feasible at ``tol``.

    The search's pairs have their control equations at ``search_tol`` only: each
    feasible gamma from ``root`` up is continued to ``tol`` until one stays feasible.
    It must lie within ``rtol`` of ``root``: a farther one (on a test plant with
    ``search_tol = 1e-2`` the McFarlane-Glover pair, 1.3 % above the optimum at
    ``rtol = 1e-6``) is no optimum to ``rtol``.

    Returns
    -------
    gamma : float
    pair : RiccatiPair
        Its control equation at ``tol``.

    Raises
    ------
    np.linalg.LinAlgError
        If none stays feasible within ``rtol`` of ``root``.
    """
    candidates = sorted(
        g
        for g, p in search.evaluated.items()
        if root <= g <= root * (1 + rtol) and _feasible(g, p)
    )
    for gamma in candidates:
        best = search.pair(gamma, tol)
        if _feasible(gamma, best):
            return gamma, best
    raise np.linalg.LinAlgError(
        f"optimal_gamma: no gamma within rtol {rtol:.1e} of the root {root:.8g} that is "
        f"feasible at search_tol {search.search_tol:.1e} stays feasible at tol {tol:.1e} "
        f"(candidates {candidates}); lower search_tol"
    )


def _secant_gamma(point0, point1):
    """The gamma where ``x rho(x) = 1`` on the line through two ``(x, rho)`` points."""
    (x0, rho0), (x1, rho1) = point0, point1
    slope = (rho1 - rho0) / (x1 - x0)
    offset = rho1 - slope * x1
    discriminant = offset**2 + 4 * slope
    if discriminant < 0 or offset + np.sqrt(discriminant) <= 0:  # no root: the fixed point
        return float(np.sqrt(rho1))
    return float(np.sqrt((offset + np.sqrt(discriminant)) / 2))  # x = 2 / (a + sqrt(.))


# ----------------------------------------------------------------------------------------
# Controllers


def _balanced_plant(pencil, B, C, pair, order, threshold):
    r"""Balanced truncation of the plant by the pair's characteristic values.

    The projection `lowrank.bt.square_root_projection` with the left factor ``Zc`` (of
    ``X``) and the right factor ``Zo`` (of ``Y``): with ``Zc^T E Zo = U S V^T``,
    ``Tl = Zc U_k S_k^{-1/2}``, ``Tr = Zo V_k S_k^{-1/2}``, ``A_r = Tl^T A Tr``,
    ``B_r = Tl^T B``, ``C_r = C Tr`` and ``Tl^T E Tr = I``; both reduced Gramians equal
    ``S_k``, returned with ``A_r, B_r, C_r``.
    """
    if not 0 <= threshold < 1:
        raise ValueError(f"threshold must lie in [0, 1), got {threshold}")
    order = None if order is None else check_count(order, "order")
    # order None: every characteristic value above threshold * sigma_1
    choose = _chooser(
        order, None, threshold, values="characteristic values", resolution_name="threshold"
    )
    A_r, B_r, C_r, S = square_root_projection(pencil, B, C, pair.Zc, pair.Zo, choose)
    return A_r, B_r, C_r, S[: A_r.shape[0]]


def check_pair(
    pencil: Pencil,
    B: Array,
    C: Array,
    pair: RiccatiPair,
    equations: tuple[str, ...] = ("control", "filter"),
) -> None:
    """Raise ValueError unless the ``equations`` of ``pair`` are those of this plant.

    Each `RiccatiResult` carries the fingerprint of the equation it solved
    (`lowrank.radi.riccati_fingerprint`); a pair of another pencil, ``B``, ``C`` or
    gamma of the same shapes would give a controller or a margin of another plant.
    """
    for name in equations:
        result, trans = getattr(pair, name), name == "control"
        if result.fingerprint != riccati_fingerprint(pencil, B, C, beta=pair.beta, trans=trans):
            raise ValueError(
                f"the pair's {name} solution (gamma = {pair.gamma:.6g}) was solved for "
                "another plant: its fingerprint does not match this pencil, B, C and "
                "beta; solve the pair for this plant (riccati_pair)"
            )


def _check_central(pencil, B, C, pair):
    check_pair(pencil, B, C, pair)
    if np.isinf(pair.gamma):
        raise ValueError("the central controller needs an H-inf pair (finite gamma)")
    if pair.rho >= pair.gamma**2:
        raise ValueError(
            f"gamma = {pair.gamma:.6g} is below the optimum: rho(XY) = {pair.rho:.6g} >= "
            "gamma^2, the central controller does not exist; use a larger gamma"
        )


def central_controller(
    pencil: Pencil,
    B: Array,
    C: Array,
    pair: RiccatiPair,
    *,
    order: int | None = None,
    threshold: float = 1e-10,
) -> Controller:
    r"""Central H-inf controller of the normalized pair, reduced by balanced truncation.

    On the balanced reduced plant (``X_r = Y_r = S_k``, see `_balanced_plant`), with
    ``Z = (I - gamma^{-2} Y X)^{-1}`` (McFarlane & Glover 1990):

    .. math:: A_K = A - \beta Y C^T C - B B^T X Z, \quad B_K = \beta Y C^T, \quad
              C_K = -B^T X Z,

    the observer form ``A_K = A - B_K C + B C_K`` with the gain ``L = beta Y C^T`` of the
    factors (14).  With ``B_K = Y C^T`` instead the controller is no observer
    (``y`` enters scaled by ``1/beta`` against ``L C x_K``) and misses the claimed
    margin ``1/gamma`` on dense test plants (0.338 for 1/gamma = 0.355), while this one
    attains it (`tests/test_robust.py`).

    Parameters
    ----------
    pencil : Pencil
    B : (n, m) ndarray
    C : (p, n) ndarray
    pair : RiccatiPair
        A normalized H-inf pair with ``rho(X Y) < gamma^2``.
    order : int, optional
        Controller order (default: the largest order, up to all characteristic values
        above the threshold, whose reduced loop is stable; see Notes).
    threshold : float, optional
        Characteristic values below ``threshold * sigma_1`` are numerically zero.

    Returns
    -------
    Controller

    Raises
    ------
    ValueError
        If the reduced loop of the requested ``order`` is unstable.
    UnstableSystemError
        If the controller does not stabilize the plant ``(pencil, B, C)`` (the global
        test `lowrank.stability.require_stable` of the closed loop).

    Notes
    -----
    The formula rests on ``S_k`` being the stabilizing solution of both reduced Riccati
    equations, which in exact arithmetic it is, so the reduced loop (the plant
    ``A_r, B_r, C_r`` with this controller) is stable: in observer form its eigenvalues
    are those of ``A_r + B_r C_K`` and of ``A_r - B_K C_r``.  Along the smallest
    characteristic values that fails in floating point: the balanced reduced residual
    is ``Tr^T R Tr`` for the residual ``R`` of the control equation, and ``Tr`` scales
    the factors by ``S_k^{-1/2}``, so errors of ``X`` and ``Y`` far below their relative
    residuals (here the Robin slits' stiff directions) become O(1) in ``A_r``, which then
    has eigenvalues the plant does not have, uncontrollable by ``B_r`` and unobservable by
    ``C_r`` and so kept by the controller.  On the cylinder wake (level 2, l = 6, gamma =
    1.05 gamma_MG, control residual 2.3e-11, filter 8.8e-13, 86 characteristic values
    above 1e-10 sigma_1) orders 83-89 gave ``A_r`` and the controller unstable
    eigenvalues (36.7 +- 99.3i at order 86, and the closed loop with the plant those and
    +0.55), while the full-order controller of the same
    pair stabilized the plant with the same closed-loop eigenvalues as that of a fresh
    pair.  Hence the default order is the largest one whose reduced loop is stable.
    """
    _check_central(pencil, B, C, pair)
    A_r, B_r, C_r, S = _balanced_plant(pencil, B, C, pair, order, threshold)
    unstable: list[complex] = []  # rightmost eigenvalues of the reduced loops rejected
    for k in range(len(S), 0, -1):
        controller = _reduced_central(A_r[:k, :k], B_r[:k], C_r[:, :k], S[:k], pair)
        # observer form: the reduced loop's eigenvalues are those of the two Riccati loops
        loops = (A_r[:k, :k] + B_r[:k] @ controller.C, A_r[:k, :k] - controller.B @ C_r[:, :k])
        lam = np.concatenate([sla.eigvals(M) for M in loops])
        rightmost = lam[np.argmax(lam.real)]
        if rightmost.real < 0:
            if unstable:
                logger.info(
                    "central controller: order %d instead of %d (reduced loop eigenvalue "
                    "%.4g%+.4gj at order %d)",
                    k,
                    len(S),
                    unstable[0].real,
                    unstable[0].imag,
                    len(S),
                )
            return _verified(pencil, B, C, controller, "central controller")
        if order is not None:
            raise ValueError(
                f"the reduced loop of order {k} is unstable (eigenvalue {rightmost:.4g}): "
                "the pair's factors are not accurate along its smallest characteristic "
                "values; pass a lower order, or order=None for the largest stable one"
            )
        unstable.append(rightmost)
    raise np.linalg.LinAlgError(
        "no order of the balanced central controller has a stable reduced loop (order 1: "
        f"eigenvalue {unstable[-1]:.4g}); the pair does not solve its Riccati equations"
    )


def _verified(pencil, B, C, controller, what):
    """Return ``controller`` once the global stability test passed on its design loop."""
    require_stable(
        closed_loop_pencil(pencil, B, C, controller), f"the loop of the {what} with its plant"
    )
    return controller


def _reduced_central(A_r, B_r, C_r, S, pair):
    """The central controller on the balanced reduced plant (``X_r = Y_r = diag(S)``)."""
    Z = 1.0 / (1.0 - S**2 / pair.gamma**2)
    C_K = -(B_r.T * (S * Z))
    A_K = A_r - pair.beta * S[:, None] * (C_r.T @ C_r) + B_r @ C_K
    return Controller(A_K, pair.beta * S[:, None] * C_r.T, C_K)


def full_order_central_controller(
    pencil: Pencil, B: Array, C: Array, pair: RiccatiPair
) -> FullOrderController:
    r"""The central controller of `central_controller` without truncation, as a pencil.

    In descriptor form (``X = Zc Zc^T``, ``Y = Zo Zo^T``, ``L = E Y C^T``,
    ``K_c = E^T X B``), with :math:`Z_E = (I - \gamma^{-2} Y E^T X E)^{-1}` applied
    by Sherman-Morrison-Woodbury on ``M = Zo^T E^T Zc``:

    .. math:: E \dot x_K = (A - \beta L C - B F^T) x_K + \beta L e, \quad u = -F^T x_K,
              \quad F = Z_E^T K_c = K_c + \gamma^{-2} E^T Zc
              (I - \gamma^{-2} M^T M)^{-1} M^T Zo^T K_c,

    which is the formula of `central_controller` for the ODE ``x' = A E^{-1} x + B u``
    (there ``X`` and ``E Y E^T``) written for the descriptor state.  For saddle-point
    pencils the controller state obeys the same constraint ``J x_K = 0``.

    Returns
    -------
    FullOrderController

    Raises
    ------
    UnstableSystemError
        If the controller does not stabilize the plant (global test of the loop).
    """
    _check_central(pencil, B, C, pair)
    gamma2 = pair.gamma**2
    Zc, Zo = pair.Zc, pair.Zo
    L = pencil.apply_E(Zo @ (Zo.T @ C.T))
    K_c = pencil.apply_E(Zc @ (Zc.T @ B), trans=True)
    M = Zo.T @ pencil.apply_E(Zc, trans=True)
    small = np.eye(M.shape[1]) - (M.T @ M) / gamma2
    F = K_c + pencil.apply_E(Zc @ np.linalg.solve(small, M.T @ (Zo.T @ K_c)), trans=True) / gamma2
    controller_pencil = LowRankUpdate(pencil, np.hstack([pair.beta * L, B]), np.hstack([C.T, F]))
    controller = FullOrderController(controller_pencil, pair.beta * L, -F.T)
    return _verified(pencil, B, C, controller, "full-order central controller")


def mcfarlane_glover_controller(
    pencil: Pencil,
    B: Array,
    C: Array,
    lqg: RiccatiPair,
    gamma: float,
    *,
    order: int | None = None,
    threshold: float = 1e-10,
) -> Controller:
    r"""McFarlane-Glover loop-shaping controller from the LQG pair.

    For ``gamma > sqrt(1 + rho(X Y))`` (Zhou, Doyle & Glover 1996, Thm. 18.?), with
    ``L = (1 - gamma^2) I + X Y`` on the balanced reduced plant (``X = Y = S_k``):

    .. math:: A_K = A - B B^T X + \gamma^2 L^{-T} Y C^T C, \quad
              B_K = \gamma^2 L^{-T} Y C^T, \quad C_K = B^T X,

    which attains the normalized-coprime-factor margin ``1/gamma`` with respect to the
    LQG (normalized) coprime factors.

    Returns
    -------
    Controller

    Raises
    ------
    UnstableSystemError
        If the controller does not stabilize the plant (global test of the loop).
    """
    if not np.isinf(lqg.gamma):
        raise ValueError("the McFarlane-Glover controller needs the LQG pair (gamma = inf)")
    check_pair(pencil, B, C, lqg)
    if not gamma**2 > 1.0 + lqg.rho:
        raise ValueError(
            f"gamma = {gamma:.6g} is not above the McFarlane-Glover optimum "
            f"{np.sqrt(1.0 + lqg.rho):.6g}"
        )
    A_r, B_r, C_r, S = _balanced_plant(pencil, B, C, lqg, order, threshold)
    Linv = 1.0 / (1.0 - gamma**2 + S**2)
    B_K = gamma**2 * (Linv * S)[:, None] * C_r.T
    controller = Controller(A_r - B_r @ (B_r.T * S) + B_K @ C_r, B_K, B_r.T * S)
    return _verified(pencil, B, C, controller, "McFarlane-Glover controller")


@dataclass(frozen=True)
class RobustController:
    """The robust controller of `robust_controller` and what it was designed from.

    Attributes
    ----------
    gamma : GammaResult
        The gamma search: the optimal gamma, ``gamma_MG``, their pairs.
    pair : RiccatiPair
        The normalized H-inf pair at the controller's gamma
        ``gamma_factor * max(gamma_MG, gamma_opt)``, solved to ``tol``.
    controller : Controller
        Its central controller, reduced by balanced truncation.
    """

    gamma: GammaResult
    pair: RiccatiPair
    controller: Controller


def robust_controller(
    pencil: Pencil,
    B: Array,
    C: Array,
    *,
    gamma_factor: float = 1.05,
    tol: float = 1e-10,
    gamma_rtol: float = 1e-4,
    pairs: MutableMapping[float, RiccatiPair] | None = None,
    order: int | None = None,
    **options: Any,
) -> RobustController:
    r"""Design the robust central controller of a plant, reduced by balanced truncation.

    The recipe of Benner & Heiland, Section 4 (the normalized H-inf pair (4), (5) and the
    central controller of McFarlane & Glover 1990): the optimal gamma of the pair
    (`optimal_gamma`), then the pair at

    .. math:: \gamma_K = f \max(\gamma_{MG}, \gamma_{opt}),

    above both the McFarlane-Glover value ``sqrt(1 + rho(X2 Y2))`` and the optimum (at
    the optimum ``(I - gamma^-2 Y X)^{-1}`` is singular, hence the factor ``f > 1``),
    and its central controller (`central_controller`).  The search's first pair is at
    ``f gamma_MG``, which is ``gamma_K`` whenever ``gamma_MG >= gamma_opt``: that pair is
    then continued from the search's tolerance to ``tol`` rather than solved anew.

    Parameters
    ----------
    pencil : Pencil
    B : (n, m) ndarray
    C : (p, n) ndarray
    gamma_factor : float
        ``f``, finite and larger than 1.
    tol : float
        Relative residual of the control equations of the returned pairs, in (0, 1)
        (filters to ``tol / 100``, see `riccati_pair`).
    gamma_rtol : float
        Relative accuracy of the optimal gamma, in (0, 1).
    pairs : MutableMapping, optional
        Memo of solved pairs keyed by gamma (see `optimal_gamma`), read and extended with
        the controller's pair.
    order : int, optional
        Controller order (default: the largest whose reduced loop is stable, see
        `central_controller`).
    **options
        Passed to `lowrank.radi.radi`.

    Returns
    -------
    RobustController

    Raises
    ------
    ValueError
        For a ``gamma_factor`` that is not a finite number larger than 1, and as
        `optimal_gamma` and `central_controller`.
    UnstableSystemError
        If the controller does not stabilize the plant (global test of the loop).
    """
    if isinstance(gamma_factor, bool) or not (
        isinstance(gamma_factor, numbers.Real) and 1 < gamma_factor < np.inf
    ):
        raise ValueError(
            f"gamma_factor must be a finite number larger than 1 (at the optimal gamma the "
            f"central controller does not exist), got {gamma_factor!r}"
        )
    pairs = {} if pairs is None else pairs
    gamma = optimal_gamma(
        pencil, B, C, rtol=gamma_rtol, tol=tol, first=gamma_factor, pairs=pairs, **options
    )
    gamma_K = gamma_factor * max(gamma.gamma_mg, gamma.gamma)
    searched = pairs.get(gamma_K)
    pair = riccati_pair(pencil, B, C, gamma=gamma_K, tol=tol, resume=searched, **options)
    if pair is not searched:
        pairs[gamma_K] = pair
    controller = central_controller(pencil, B, C, pair, order=order)
    return RobustController(gamma, pair, controller)


# ----------------------------------------------------------------------------------------
# Coprime factors (14) and the perturbation (8)


def _observer_gain(pencil, C, pair):
    """``L = beta E Y C^T`` of (14), (n, p)."""
    return pair.beta * pencil.apply_E(pair.Zo @ (pair.Zo.T @ C.T))


def coprime_factors(
    pencil: Pencil,
    B: Array,
    C: Array,
    pair: RiccatiPair,
    *,
    check_stability: bool | dict[str, Any] = True,
) -> DescriptorSystem:
    r"""Left coprime factors ``[N M]`` of (14) as one descriptor system.

    ``A_LC = A - L C`` with ``L = beta E Y C^T`` (a rank-p `LowRankUpdate`), inputs
    ``[B, -L]``, output ``C``, feed-through ``[0, I]``.

    Parameters
    ----------
    pencil : Pencil
    B : (n, m) ndarray
    C : (p, n) ndarray
    pair : RiccatiPair
        Its filter factor gives ``Y``.
    check_stability : bool
        Raise `UnstableSystemError` if ``A_LC`` has an eigenvalue with nonnegative real
        part (the global test `lowrank.stability.require_stable`).

    Returns
    -------
    DescriptorSystem
    """
    L = _observer_gain(pencil, C, pair)
    observer = LowRankUpdate(pencil, L, C.T)
    if check_stability:
        require_stable(
            observer,
            "A_LC = A - beta E Y C^T C (the coprime factorization (14) does not exist for "
            "this linearization and Y)",
        )
    p, m = C.shape[0], B.shape[1]
    D = np.hstack([np.zeros((p, m)), np.eye(p)])
    return DescriptorSystem(observer, np.hstack([B, -L]), C, D)


def coprime_perturbation(
    pencil: Pencil,
    exact_pencil: Pencil,
    B: Array,
    C: Array,
    pair: RiccatiPair,
    *,
    check_stability: bool | dict[str, Any] = True,
) -> SystemSum:
    """``Delta = [N~ - N, M~ - M]`` of (8): exact minus nominal factors with the same Y.

    Returns
    -------
    SystemSum
        ``coprime_factors(exact_pencil, ...) - coprime_factors(pencil, ...)``.

    Raises
    ------
    ValueError
        If the filter of ``pair`` was not solved for the nominal plant ``(pencil, B, C)``.
    """
    check_pair(pencil, B, C, pair, equations=("filter",))
    nominal = coprime_factors(pencil, B, C, pair, check_stability=check_stability)
    exact = coprime_factors(exact_pencil, B, C, pair, check_stability=check_stability)
    return exact - nominal


# ----------------------------------------------------------------------------------------
# Closed loops


def _block_pencil(pencil, controller):
    """The block-diagonal pencil of plant and controller, and the controller's update.

    Returns ``(parent, U_K, V_K)``: ``parent = (diag(E, E_K), diag(A, A_K0))`` with
    ``J`` on the blocks it constrains (`SparsePencil.block_diag`), and the controller's
    own low-rank update ``A_K = A_K0 - U_K V_K^T`` (empty for a dense controller:
    ``E_K = I``, ``A_K0 = A_K``).
    """
    if not hasattr(pencil, "block_diag"):
        raise TypeError(
            "closed loops are built on pencils with block_diag (SparsePencil, "
            f"SaddlePointPencil), got {type(pencil).__name__}"
        )
    if isinstance(controller, FullOrderController):
        if controller.pencil.parent is not pencil:
            raise ValueError("a full-order controller must be built on the plant's pencil")
        return pencil.block_diag(pencil), controller.pencil.U, controller.pencil.V
    k = controller.order
    dense = SparsePencil(None, sp.csr_matrix(controller.A))
    return pencil.block_diag(dense), np.zeros((k, 0)), np.zeros((k, 0))


def closed_loop_pencil(
    pencil: Pencil, B: Array, C: Array, controller: AnyController
) -> LowRankUpdate:
    r"""The pencil of the plant in positive feedback with ``controller``.

    .. math:: \begin{bmatrix} E & \\ & E_K \end{bmatrix} \dot z =
              \begin{bmatrix} A & B C_K \\ B_K C & A_K \end{bmatrix} z,

    written as a low-rank `LowRankUpdate` of the block-diagonal pencil: rank m + p for
    a dense `Controller` (``E_K = I``), plus the controller's own update for a
    `FullOrderController` (whose states obey ``J x_K = 0`` for saddle-point plants).

    Returns
    -------
    LowRankUpdate
    """
    n, k = pencil.n, controller.order
    m, p = B.shape[1], C.shape[0]
    if controller.n_inputs != m or controller.n_outputs != p:
        raise ValueError(
            f"controller reads {controller.n_outputs} outputs and drives "
            f"{controller.n_inputs} inputs; the plant has p = {p}, m = {m}"
        )
    parent, U_K, V_K = _block_pencil(pencil, controller)
    r = U_K.shape[1]
    U = np.zeros((n + k, m + p + r))
    V = np.zeros((n + k, m + p + r))
    U[:n, :m], V[n:, :m] = B, -controller.C.T
    U[n:, m : m + p], V[:n, m : m + p] = controller.B, -C.T
    U[n:, m + p :], V[n:, m + p :] = U_K, V_K
    return LowRankUpdate(parent, U, V)


def closed_loop_eigenvalues(
    pencil: Pencil,
    B: Array,
    C: Array,
    controller: AnyController,
    *,
    k: int = 6,
    shifts: Sequence[complex] = (0.0,),
) -> EigenResult:
    """The closed loop's eigenvalues nearest ``shifts`` (see `closed_loop_pencil`).

    A local search (shift-and-invert Arnoldi): it says nothing about eigenvalues far
    from the shifts, such as an unstable controller state; `closed_loop_stability`
    decides stability.

    Returns
    -------
    EigenResult
    """
    loop = closed_loop_pencil(pencil, B, C, controller)
    return rightmost_eigenvalues(loop, k=k, shifts=shifts, return_eigenvectors=False)


def closed_loop_stability(
    pencil: Pencil, B: Array, C: Array, controller: AnyController, **options: Any
) -> StabilityResult:
    """The global stability test (`lowrank.stability.stability`) of the closed loop.

    Parameters
    ----------
    pencil : SparsePencil or SaddlePointPencil
    B : (n, m) ndarray
    C : (p, n) ndarray
    controller : Controller or FullOrderController
    **options
        Passed to `lowrank.stability.stability` (e.g. ``near=(0.0, 0.5 + 11j)`` to
        have the rightmost eigenvalue's value).

    Returns
    -------
    StabilityResult
    """
    return stability(closed_loop_pencil(pencil, B, C, controller), **options)


def robustness_margin(
    pencil: Pencil,
    B: Array,
    C: Array,
    controller: AnyController,
    pair: RiccatiPair,
    **options: Any,
) -> tuple[float, HinfResult]:
    r"""The actual coprime-factor margin ``1 / ||[K; I] (I - G K)^{-1} M^{-1}||_Hinf``.

    ``M^{-1} = I + C (sE - A)^{-1} L`` with the pair's ``L = beta E Y C^T``, so the
    transfer function is the closed loop driven by ``w`` at the state (through ``L``) and
    at the output, observed at ``[u; y]``.

    Parameters
    ----------
    **options
        Passed to `lowrank.hinf.hinf_norm`.

    Returns
    -------
    margin : float
    result : HinfResult

    Raises
    ------
    ValueError
        If ``pair`` was not solved for ``(pencil, B, C)``.
    """
    check_pair(pencil, B, C, pair)
    n, k = pencil.n, controller.order
    m, p = B.shape[1], C.shape[0]
    loop = closed_loop_pencil(pencil, B, C, controller)
    L = _observer_gain(pencil, C, pair)
    B_w = np.vstack([L, controller.B])
    C_out = np.zeros((m + p, n + k))
    C_out[:m, n:], C_out[m:, :n] = controller.C, C
    D = np.vstack([np.zeros((m, p)), np.eye(p)])
    result = hinf_norm(DescriptorSystem(loop, B_w, C_out, D), **options)
    return 1.0 / result.norm, result
