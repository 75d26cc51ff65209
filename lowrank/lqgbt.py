r"""LQG balanced truncation: the square-root projection with the LQG Riccati factors.

`lqg_balanced_truncation` reduces stable and unstable plants alike, with an a-priori
bound on the H-inf error of the normalized coprime factors; `coprime_factor_error` is
that error as a system, for `lowrank.hinf.hinf_norm`.  This module sits above both
`lowrank.bt` (the projection) and `lowrank.robust` (the Riccati pairs and coprime
factors).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from ._checks import check_tolerance
from ._typing import Array
from .bt import _check_order_or_tol, _check_plant, _chooser, square_root_projection
from .pencils import LowRankUpdate, Pencil, SaddlePointPencil, SparsePencil
from .robust import RiccatiPair, _observer_gain, check_pair, coprime_factors, riccati_pair
from .transfer import DescriptorSystem, SystemSum

__all__ = ["LQGBTResult", "coprime_factor_error", "lqg_balanced_truncation"]


def _lqg_terms(sigma: Array) -> Array:
    """``sigma / sqrt(1 + sigma^2)``: the Hankel singular values of the normalized factors."""
    return sigma / np.sqrt(1 + sigma**2)


@dataclass(frozen=True)
class LQGBTResult:
    """Reduced model of `lqg_balanced_truncation`.

    Attributes
    ----------
    A : (k, k) ndarray
        Reduced ``A_r`` (the reduced ``E`` is the identity).
    B : (k, m) ndarray
    C : (p, k) ndarray
    sigma : (r,) ndarray
        LQG characteristic values, the singular values of ``Zc^T E Zo``, descending;
        ``r`` is the smaller factor rank.
    order : int
        ``k``.
    bound : float
        ``2 * sum(sigma[k:] / sqrt(1 + sigma[k:]^2))``, the a-priori bound of the
        H-inf error of the normalized coprime factors for the computed Riccati
        solutions (see `lqg_balanced_truncation`).
    pair : lowrank.robust.RiccatiPair
        The LQG pair (``gamma = inf``) of the plant: ``X ~ Zc Zc^T``, ``Y ~ Zo Zo^T``.
    """

    A: Array
    B: Array
    C: Array
    sigma: Array
    order: int
    bound: float
    pair: RiccatiPair


def lqg_balanced_truncation(
    pencil: Pencil,
    B: Array,
    C: Array,
    *,
    order: int | None = None,
    tol: float | None = None,
    riccati_tol: float = 1e-10,
    pair: RiccatiPair | None = None,
    **radi_options: object,
) -> LQGBTResult:
    r"""LQG balanced truncation of ``(pencil, B, C)``, stable or not.

    Jonckheere and Silverman, "A new set of invariants for linear systems - application
    to reduced order compensator design", IEEE TAC 28 (1983): the stabilizing solutions
    of the LQG control and filter Riccati equations (the pair of `lowrank.robust` at
    ``gamma = inf``, on ``ker J`` for a saddle-point pencil)

    .. math:: A^T X E + E^T X A - E^T X B B^T X E + C^T C = 0, \qquad
              A Y E^T + E Y A^T - E Y C^T C Y E^T + B B^T = 0

    replace the Gramians of `lowrank.bt.balanced_truncation` in the square-root projection
    (`square_root_projection` with ``Zl = Zc``, ``Zr = Zo``); the reduced model's own
    LQG solutions are both ``diag(sigma_1..sigma_k)``.  Meyer, "Fractional balanced
    reduction: model reduction via fractional representation", IEEE TAC 35 (1990):
    ``[N; M]`` (normalized right coprime factors, ``G = N M^{-1}``) has the Hankel
    singular values ``sigma_j / sqrt(1 + sigma_j^2)``, balanced truncation of it is that
    of ``G``, so

    .. math:: \left\| \begin{bmatrix} N - N_r \\ M - M_r \end{bmatrix} \right\|_{H_\infty}
              \le 2 \sum_{j > k} \frac{\sigma_j}{\sqrt{1 + \sigma_j^2}},

    and by duality (``G^T`` swaps ``X`` and ``Y``) the same bound holds for the
    normalized left factors ``[N M]`` (``G = M^{-1} N``) of `lowrank.robust.coprime_factors`
    and of the reduced model (`coprime_factor_error`).  Möckel, Reis and Stykel, Int. J.
    Control 84 (2011), extend it to descriptor systems of index 1 and 2.

    Parameters
    ----------
    pencil : Pencil
        Stabilizable and detectable through ``B``, ``C`` (unstable modes allowed).
    B : (n, m) ndarray
    C : (p, n) ndarray
    order : int, optional
        Reduced order; exactly one of ``order`` and ``tol``.
    tol : float, optional
        Largest admissible bound of the coprime factors' H-inf error, positive.
    riccati_tol : float
        Relative residual of the control equation, in (0, 1); the filter's is
        ``riccati_tol / 100`` unless ``filter_tol`` is given (see
        `lowrank.robust.riccati_pair`).  Characteristic values below ``riccati_tol *
        sigma_1`` are never kept (they still count in the bound).
    pair : lowrank.robust.RiccatiPair, optional
        The plant's LQG pair from before (``LQGBTResult.pair`` of another order): used
        as it is if it meets the tolerances, continued otherwise, so a sweep over orders
        solves the Riccati equations once.
    **radi_options
        ``filter_tol`` and further options of `lowrank.radi` (``maxiter``, ``shifts``,
        ``warn``...), used for both solves.

    Returns
    -------
    LQGBTResult

    Raises
    ------
    ValueError
        For ``B``, ``C`` of other shapes or zero, both or neither of ``order`` and
        ``tol``, an ``order`` above the resolved characteristic values, a ``tol`` no
        order meets, or a ``pair`` of another plant or another gamma.
    ConvergenceError
        If a Riccati solve does not reach its tolerance (unless ``warn``).

    Notes
    -----
    As for `lowrank.bt.balanced_truncation`, the bound is that of the computed solutions; their
    residuals perturb the characteristic values and the reduced model by about
    ``riccati_tol * sigma_1``.  Both normalized factorizations have H-inf norm 1, so the
    error is at most 2 whatever the order: a bound of 2 or more says nothing.

    Examples
    --------
    >>> from lowrank import SparsePencil, lqg_balanced_truncation
    >>> from lowrank.gallery import fdm_convection_diffusion
    >>> A, B, C = fdm_convection_diffusion(20)
    >>> result = lqg_balanced_truncation(SparsePencil(None, A), B, C, order=4)
    >>> result.A.shape, bool(result.bound < 0.01)
    ((4, 4), True)
    """
    order, tol = _check_order_or_tol(order, tol)
    riccati_tol = check_tolerance(riccati_tol, "riccati_tol")
    B, C = _check_plant(pencil, B, C)
    pair = riccati_pair(pencil, B, C, tol=riccati_tol, resume=pair, **radi_options)
    choose = _chooser(
        order,
        tol,
        riccati_tol,
        values="LQG characteristic values",
        resolution_name="riccati_tol",
        terms=_lqg_terms,
    )
    A_r, B_r, C_r, S = square_root_projection(pencil, B, C, pair.Zc, pair.Zo, choose)
    k = A_r.shape[0]
    return LQGBTResult(
        A=A_r,
        B=B_r,
        C=C_r,
        sigma=S,
        order=k,
        bound=float(2 * _lqg_terms(S[k:]).sum()),
        pair=pair,
    )


def coprime_factor_error(
    pencil: Pencil, B: Array, C: Array, result: LQGBTResult
) -> DescriptorSystem | SystemSum:
    r"""``[N - N_r, M - M_r]``: normalized left coprime factors, full minus reduced.

    The full model's from its filter solution ``Y`` (``L = E Y C^T``, the factors of
    `lowrank.robust.coprime_factors` for ``result.pair``), the reduced model's from its
    own filter solution ``Y_r`` (dense SciPy CARE ``A_r Y_r + Y_r A_r^T - Y_r C_r^T C_r
    Y_r + B_r B_r^T = 0``): ``[N_r M_r] = C_r (s I - A_r + L_r C_r)^{-1} [B_r, -L_r] +
    [0, I]``, ``L_r = Y_r C_r^T``.  Its H-inf norm (`lowrank.hinf_norm`, which also tests
    both observer pencils for stability) is at most ``result.bound`` and at least
    ``sigma_{k+1} / sqrt(1 + sigma_{k+1}^2)`` (the next Hankel singular value of the
    factors).

    For a `SparsePencil` or `SaddlePointPencil` the difference is one system on the
    block-diagonal observer pencil ``diag(A - L C, A_r - L_r C_r)`` (`block_diag` and a
    rank-2p `LowRankUpdate`); for other pencils it is the `SystemSum` of the two
    factorizations, which `hinf_norm` interpolates on the stacked states of both terms
    (cylinder wake, level 0, order 40: error 9.8e-5 as a sum in 10 s, 11 s on the block
    pencil, equal to 1e-8).

    Parameters
    ----------
    pencil, B, C
        The plant ``result`` reduced.
    result : LQGBTResult

    Returns
    -------
    DescriptorSystem or SystemSum
        ``(p, m + p)``, without feedthrough.

    Raises
    ------
    ValueError
        If ``result.pair`` was not solved for ``(pencil, B, C)``.
    """
    B, C = _check_plant(pencil, B, C)
    check_pair(pencil, B, C, result.pair, equations=("filter",))
    A_r, B_r, C_r = result.A, result.B, result.C
    p = C.shape[0]
    Y_r = sla.solve_continuous_are(A_r.T, C_r.T, B_r @ B_r.T, np.eye(p), balanced=False)
    L_r = Y_r @ C_r.T
    reduced_parent = SparsePencil(None, sp.csr_matrix(A_r))
    if isinstance(pencil, SparsePencil | SaddlePointPencil):
        L = _observer_gain(pencil, C, result.pair)
        observer = LowRankUpdate(
            pencil.block_diag(reduced_parent), sla.block_diag(L, L_r), sla.block_diag(C.T, C_r.T)
        )
        inputs = np.vstack([np.hstack([B, -L]), np.hstack([B_r, -L_r])])
        return DescriptorSystem(observer, inputs, np.hstack([C, -C_r]))
    full = coprime_factors(pencil, B, C, result.pair, check_stability=False)
    D = np.hstack([np.zeros((p, B.shape[1])), np.eye(p)])
    reduced_observer = LowRankUpdate(reduced_parent, L_r, C_r.T)
    return full - DescriptorSystem(reduced_observer, np.hstack([B_r, -L_r]), C_r, D)
