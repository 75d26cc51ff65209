r"""Balanced truncation of large sparse (and index-2) systems from low-rank Gramians.

For ``E x' = A x + B u, y = C x`` (on ``ker J`` for a saddle-point pencil) the
controllability and observability Gramians solve

.. math:: A P E^T + E P A^T + B B^T = 0, \qquad A^T Q E + E^T Q A + C^T C = 0,

with ``P ~ Z_c Z_c^T`` and ``Q ~ Z_o Z_o^T`` from `lowrank.lradi` (which projects the
index-2 equations).  The square-root method (Laub, Heath, Paige and Ward 1987; Penzl
2006 for the low-rank factors): with ``Z_o^T E Z_c = U S V^T``,

.. math:: W = Z_o U_k S_k^{-1/2}, \quad V = Z_c V_k S_k^{-1/2}, \qquad
          A_r = W^T A V, \quad B_r = W^T B, \quad C_r = C V, \quad W^T E V = I,

and the Hankel singular values are ``S``, the square roots of the eigenvalues of
``P E^T Q E``.  Both reduced Gramians equal ``diag(S_k)``, and the error obeys
``||G - G_r||_Hinf <= 2 (sigma_{k+1} + ... + sigma_r)`` (Enns 1984, Glover 1984) for
the Gramians the factors give.  The same projection with the LQG Riccati factors is
`lowrank.lqgbt.lqg_balanced_truncation`, for unstable plants too (and that of the
controllers of `lowrank.robust`).
"""

from __future__ import annotations

import numbers
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.linalg as sla

from ._checks import check_count, check_factor, check_tolerance
from ._typing import Array
from .adi import lradi
from .pencils import Pencil
from .results import LyapunovResult

if TYPE_CHECKING:
    pass

__all__ = ["BTResult", "balanced_truncation", "square_root_projection"]


def square_root_projection(
    pencil: Pencil,
    B: Array,
    C: Array,
    Zl: Array,
    Zr: Array,
    choose: Callable[[Array], int],
) -> tuple[Array, Array, Array, Array]:
    r"""Square-root balancing projection of ``(pencil, B, C)`` by two Gramian factors.

    With ``Zl^T E Zr = U S V^T``: ``W = Zl U_k S_k^{-1/2}``, ``V = Zr V_k S_k^{-1/2}``,
    ``A_r = W^T A V``, ``B_r = W^T B``, ``C_r = C V`` and ``W^T E V = I``.  The columns of
    the factors lie in ``ker J`` for a saddle-point pencil (as `lowrank.lradi` and
    `lowrank.radi` return them), so no further projection is needed.

    Parameters
    ----------
    pencil : Pencil
    B : (n, m) ndarray
    C : (p, n) ndarray
    Zl : (n, rl) ndarray
        Factor of the observability-type Gramian (``A^T Q E + E^T Q A + ... = 0``;
        the control Riccati solution ``X`` for LQG balancing).
    Zr : (n, rr) ndarray
        Factor of the controllability-type Gramian (``A P E^T + E P A^T + ... = 0``;
        the filter Riccati solution ``Y``).
    choose : callable
        ``choose(S) -> k``, the order from the singular values ``S`` (descending), with
        ``S[k - 1] > 0``; it raises ValueError for an order it cannot give.

    Returns
    -------
    A_r : (k, k) ndarray
    B_r : (k, m) ndarray
    C_r : (p, k) ndarray
    S : (min(rl, rr),) ndarray
        All singular values of ``Zl^T E Zr``, descending (not only the ``k`` kept).
    """
    U, S, Vt = sla.svd(Zl.T @ pencil.apply_E(Zr), full_matrices=False)
    k = choose(S)
    scale = 1.0 / np.sqrt(S[:k])
    W = Zl @ (U[:, :k] * scale)
    V = Zr @ (Vt[:k].T * scale)
    return W.T @ pencil.apply_A(V), W.T @ B, C @ V, S


@dataclass(frozen=True)
class BTResult:
    """Reduced model of `balanced_truncation`.

    Attributes
    ----------
    A : (k, k) ndarray
        Reduced ``A_r`` (the reduced ``E`` is the identity).
    B : (k, m) ndarray
    C : (p, k) ndarray
    hsv : (r,) ndarray
        Hankel singular values from the low-rank Gramians, descending; ``r`` is the
        smaller factor rank.
    order : int
        ``k``.
    bound : float
        ``2 * hsv[k:].sum()``, the a-priori bound of ``||G - G_r||_Hinf`` for the
        computed Gramians (the Gramians' own error is not in it; see
        `balanced_truncation`).
    controllability, observability : LyapunovResult
        The solves of ``P ~ Zc Zc^T`` and ``Q ~ Zo Zo^T``.
    """

    A: Array
    B: Array
    C: Array
    hsv: Array
    order: int
    bound: float
    controllability: LyapunovResult
    observability: LyapunovResult


def _check_bound_tol(tol: object) -> float:
    if not (
        isinstance(tol, numbers.Real) and not isinstance(tol, bool) and 0 < float(tol) < np.inf
    ):
        raise ValueError(f"tol must be a positive finite bound of the H-inf error, got {tol!r}")
    return float(tol)


def _chooser(
    order: int | None,
    tol: float | None,
    resolution: float,
    *,
    values: str = "Hankel singular values",
    resolution_name: str = "gramian_tol",
    terms: Callable[[Array], Array] = np.asarray,
) -> Callable[[Array], int]:
    """Return ``choose(S) -> k`` for `square_root_projection`.

    Values ``S`` at or below ``resolution * S[0]`` are not resolved and never kept.
    ``order``: that order (in ``[1, resolved]``); else ``tol``: the smallest order whose
    bound ``2 * terms(S[k:]).sum()`` is at most ``tol``; neither: every resolved value.
    ``values`` and ``resolution_name`` name ``S`` and the resolution in the messages.
    """

    def choose(S: Array) -> int:
        resolved = int(np.sum(S > resolution * S[0]))
        where = f"the {values} above {resolution_name} * sigma_1 = {resolution * S[0]:.3g}"
        if order is not None:
            if not 1 <= order <= resolved:
                raise ValueError(
                    f"order must lie in [1, {resolved}] ({where}), got {order}; pass a "
                    f"lower order or a smaller {resolution_name}"
                )
            return order
        if tol is None:
            return resolved
        # bounds[k] = 2 * sum(terms(S[k:])) for k = 0 .. r
        bounds = 2 * np.concatenate([np.cumsum(terms(S)[::-1])[::-1], [0.0]])
        below = np.flatnonzero(bounds[1 : resolved + 1] <= tol)
        if below.size == 0:
            raise ValueError(
                f"no order up to {resolved} ({where}) has an error bound <= tol = "
                f"{tol:.3g}; the smallest is {bounds[resolved]:.3g}: raise tol or lower "
                f"{resolution_name}"
            )
        return int(below[0]) + 1

    return choose


def _check_order_or_tol(order: int | None, tol: float | None) -> tuple[int | None, float | None]:
    if (order is None) == (tol is None):
        raise ValueError(f"pass exactly one of order and tol, got order={order!r} and tol={tol!r}")
    return (
        None if order is None else check_count(order, "order"),
        None if tol is None else _check_bound_tol(tol),
    )


def _check_plant(pencil: Pencil, B: object, C: object) -> tuple[Array, Array]:
    B = check_factor(B, (pencil.n, "m"), "B")
    C = check_factor(C, ("p", pencil.n), "C")
    for name, F in (("B", B), ("C", C)):
        if not np.any(F):
            raise ValueError(f"{name} is zero: the transfer function is zero, nothing to reduce")
    return B, C


def balanced_truncation(
    pencil: Pencil,
    B: Array,
    C: Array,
    *,
    order: int | None = None,
    tol: float | None = None,
    gramian_tol: float = 1e-12,
    **lradi_options: Any,
) -> BTResult:
    r"""Balanced truncation of ``(pencil, B, C)`` by the low-rank square-root method.

    Solves the two Lyapunov equations by `lowrank.lradi` (on ``ker J`` for a
    saddle-point pencil) and truncates to ``order`` states, or to the smallest order
    whose a-priori bound ``2 (sigma_{k+1} + ... + sigma_r)`` is at most ``tol``.

    Parameters
    ----------
    pencil : Pencil
        Stable (on ``ker J``).
    B : (n, m) ndarray
    C : (p, n) ndarray
    order : int, optional
        Reduced order; exactly one of ``order`` and ``tol``.
    tol : float, optional
        Largest admissible bound of ``||G - G_r||_Hinf``, positive.
    gramian_tol : float
        Relative residual of both Lyapunov solves, in (0, 1).  Hankel singular values
        below ``gramian_tol * sigma_1`` are not resolved by such Gramians and are never
        kept (they still count in the bound).
    **lradi_options
        Further options of `lowrank.lradi` (``maxiter``, ``shifts``, ``warn``,
        ``check_stability``...), used for both solves; the stability test runs once.

    Returns
    -------
    BTResult

    Raises
    ------
    ValueError
        For ``B``, ``C`` of other shapes or zero, both or neither of ``order`` and ``tol``, an
        ``order`` above the resolved Hankel singular values or a ``tol`` no order meets.
    UnstableSystemError
        If the pencil is not stable (from `lowrank.lradi`).
    ConvergenceError
        If a Lyapunov solve does not reach ``gramian_tol`` (unless ``warn``).

    Notes
    -----
    The bound holds for the Gramians ``Zc Zc^T`` and ``Zo Zo^T``; their residuals, of
    relative size ``gramian_tol``, perturb the Hankel singular values and the reduced
    model by about as much relative to ``sigma_1``, so tolerances ``tol`` near
    ``gramian_tol * sigma_1`` are not meaningful.

    Examples
    --------
    Order 4, with its a-priori bound and the error it bounds:

    >>> import scipy.sparse as sp
    >>> from lowrank import DescriptorSystem, SparsePencil, balanced_truncation, hinf_norm
    >>> from lowrank.gallery import fdm_convection_diffusion
    >>> A, B, C = fdm_convection_diffusion(20)
    >>> pencil = SparsePencil(None, A)
    >>> reduced = balanced_truncation(pencil, B, C, order=4)
    >>> G_r = DescriptorSystem(SparsePencil(None, sp.csr_matrix(reduced.A)), reduced.B, reduced.C)
    >>> error = hinf_norm(DescriptorSystem(pencil, B, C) - G_r).norm
    >>> reduced.order, bool(error <= reduced.bound)
    (4, True)
    """
    order, tol = _check_order_or_tol(order, tol)
    gramian_tol = check_tolerance(gramian_tol, "gramian_tol")
    B, C = _check_plant(pencil, B, C)
    controllability = lradi(pencil, B, tol=gramian_tol, **lradi_options)
    observability = lradi(
        pencil, C.T, trans=True, tol=gramian_tol, **{**lradi_options, "check_stability": False}
    )
    A_r, B_r, C_r, S = square_root_projection(
        pencil, B, C, observability.Z, controllability.Z, _chooser(order, tol, gramian_tol)
    )
    k = A_r.shape[0]
    return BTResult(
        A=A_r,
        B=B_r,
        C=C_r,
        hsv=S,
        order=k,
        bound=float(2 * S[k:].sum()),
        controllability=controllability,
        observability=observability,
    )


# ----------------------------------------------------------------------------------------
