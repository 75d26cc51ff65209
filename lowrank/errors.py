"""Every exception and warning that lowrank raises for its own causes, in one module.

Every exception is a `WakecontrolError` and, as its second base, the builtin exception
it has always been, so ``except ValueError`` and the like keep catching it:

- `ConvergenceError` (``numpy.linalg.LinAlgError``), a solver stopped above its
  tolerance, and its subclass `KrylovConvergenceError`, an iterative linear solve did;
- `UnstableSystemError` (``ValueError``), an eigenvalue on or right of the imaginary
  axis;
- `UncertifiedError` (``RuntimeError``), a stability verdict or an H-inf norm that
  could not be certified (it carries the partial result);
- `HinfConvergenceError` (``RuntimeError``), `lowrank.hinf.hinf_norm` did not converge.

fem's own exceptions derive from `WakecontrolError` too: `fem.cache.CacheError`
(``ValueError``), a cache file that cannot be used; `fem.steady.NewtonError`
(``RuntimeError``); `fem.timestepping.BlowUpError` (``FloatingPointError``).

Bad arguments raise the plain builtin exceptions (``ValueError``, ``TypeError``), and
warnings are warnings (`ConvergenceWarning`).  Each error with a ``result`` pickles with
it, so that it reaches the parent of a worker process (the default pickles only the
message, and unpickling then fails in the parent).

This module imports nothing of the package: every other module may import it.
"""

from __future__ import annotations

import warnings
from typing import Any, TypeVar

import numpy as np

__all__ = [
    "ConvergenceError",
    "ConvergenceWarning",
    "HinfConvergenceError",
    "KrylovConvergenceError",
    "UncertifiedError",
    "UnstableSystemError",
    "WakecontrolError",
]

_R = TypeVar("_R")


class WakecontrolError(Exception):
    """Base of the exceptions of lowrank and fem (see the module docstring)."""


class _ResultError(WakecontrolError):
    """An error carrying what was computed when it was raised (``result``)."""

    result: Any

    def __init__(self, message: str, result: Any = None) -> None:
        super().__init__(message)
        self.result = result

    def __reduce__(self) -> tuple[object, ...]:
        return type(self), (self.args[0], self.result)


class ConvergenceError(_ResultError, np.linalg.LinAlgError):
    """A solver stopped before reaching its tolerance; ``result`` holds what it had."""


class KrylovConvergenceError(ConvergenceError):
    """An iterative linear solve stopped above its tolerance.

    Attributes
    ----------
    result : ndarray
        The iterate reached.
    residual : float
        Its relative residual ``|b - K x|_2 / |b|_2`` (largest over the columns).
    """

    def __init__(self, message: str, result: Any, residual: float) -> None:
        super().__init__(message, result)
        self.residual = residual

    def __reduce__(self) -> tuple[object, ...]:
        return type(self), (self.args[0], self.result, self.residual)


class UnstableSystemError(_ResultError, ValueError):
    """A pencil or system has an eigenvalue on or right of the imaginary axis.

    ``result`` holds the `lowrank.stability.StabilityResult` that found it (None for
    the poles of a small dense system).
    """


class UncertifiedError(_ResultError, RuntimeError):
    """A certificate (stability, an H-inf norm) could not be established.

    ``result`` holds the partial result, whose ``certified`` is False: what was computed
    is right, but it does not decide.  The message says what to change; the function
    that raised takes ``certify=False`` to return such a result instead.
    """


class HinfConvergenceError(_ResultError, RuntimeError):
    """`lowrank.hinf.hinf_norm` did not converge; ``result`` holds the partial `HinfResult`."""


class ConvergenceWarning(RuntimeWarning):
    """Issued instead of ConvergenceError when the caller asks for ``warn=True``."""


def not_converged(message: str, result: _R, warn: bool) -> _R:
    """Raise ConvergenceError carrying ``result``, or warn and return it."""
    if warn:
        warnings.warn(message, ConvergenceWarning, stacklevel=3)
        return result
    raise ConvergenceError(message, result)
