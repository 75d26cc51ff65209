"""Result records of the matrix-equation solvers."""

from __future__ import annotations

from dataclasses import dataclass, field

from ._typing import Array, ComplexArray

__all__ = ["LyapunovResult", "RiccatiResult"]


@dataclass(frozen=True)
class LyapunovResult:
    """Low-rank solution ``X ~ Z Z^T`` of a Lyapunov equation.

    Attributes
    ----------
    Z : (n, r) ndarray
        Real solution factor.
    W : (n, k) ndarray
        Real residual factor: the residual is ``W W^T`` (projected for saddle-point
        pencils).
    residuals : (iterations,) ndarray
        Relative residual norm ``||W^T W||_F / ||W_0^T W_0||_F`` after every step.
    shifts : (iterations,) ndarray
        Shifts used, one per step (a complex shift and its conjugate count as two steps).
    iterations : int
    factorizations : int
        New sparse factorizations this solve caused.
    seconds : float
    trans : bool
    converged : bool
    timings : dict
        Seconds spent in shifted solves (``"solve"``) and in shift computations
        (``"shifts"``).
    """

    Z: Array
    W: Array
    residuals: Array
    shifts: ComplexArray
    iterations: int
    factorizations: int
    seconds: float
    trans: bool
    converged: bool
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def rel_residual(self) -> float:
        """Last relative residual norm (1.0 before the first step)."""
        return float(self.residuals[-1]) if len(self.residuals) else 1.0


@dataclass(frozen=True)
class RiccatiResult:
    """Low-rank solution ``X ~ Z Z^T`` of a Riccati equation and its feedback.

    Attributes
    ----------
    Z : (n, r) ndarray
        Real solution factor.
    K : (n, m) or (n, p) ndarray
        Feedback ``K = E^T Z Z^T B`` (control, ``trans=True``; closed loop
        ``A - beta B K^T``) or ``L = E Z Z^T C^T`` (filter, ``trans=False``; closed loop
        ``A - beta L C``).
    residuals : ndarray
        Relative residual norm after every (outer) step (Newton-ADI that took no step,
        because its RADI start already met the tolerance: that start's).
    shifts : ndarray
        Shifts used (all inner shifts for Newton-ADI).
    iterations : int
        RADI steps, or Newton steps for Newton-ADI.
    factorizations : int
        New sparse factorizations this solve caused.
    seconds : float
    method : str
    beta : float
    trans : bool
    converged : bool
    W : (n, k) ndarray or None
        RADI's residual factor (the residual is ``W W^T``); None for Newton-ADI, whose
        residual is indefinite.
    inner_iterations : tuple of int
        ADI steps per Newton step (empty for RADI).
    step_sizes : tuple of float
        Line-search step sizes per Newton step (empty for RADI).
    restarts : int
        Newton-ADI: how often a feedback that did not stabilize sent it back to its
        RADI start, continued to a tighter tolerance (the per-step records above are of
        the last start).
    timings : dict
    fingerprint : str
        Digest of the equation solved (`lowrank.radi.riccati_fingerprint`: the pencil,
        ``B``, ``C``, ``beta``, ``trans``), checked before the result is continued or
        used by a controller.
    """

    Z: Array
    K: Array
    residuals: Array
    shifts: ComplexArray
    iterations: int
    factorizations: int
    seconds: float
    method: str
    beta: float
    trans: bool
    converged: bool
    W: Array | None = None
    inner_iterations: tuple[int, ...] = ()
    step_sizes: tuple[float, ...] = ()
    restarts: int = 0
    timings: dict[str, float] = field(default_factory=dict)
    fingerprint: str = ""

    @property
    def rel_residual(self) -> float:
        """Last relative residual norm."""
        return float(self.residuals[-1]) if len(self.residuals) else 1.0
