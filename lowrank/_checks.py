"""Argument checks shared by the solvers and the residual norms.

Factors are checked, never reshaped: a transposed or flattened ``B`` reshaped to
``(n, -1)`` is another matrix of the right size, and its residual looks plausible.
A system has at least one input and one output: a ``B`` without columns or a ``C``
without rows is refused (left to Newton-ADI, it ends in a PARDISO failure).
Tolerances are checked before any work: a relative tolerance of 1 or more is met by
``X = 0`` before the first step, and 0, a negative one or NaN is never met, which
shows only as "raise maxiter" after the last.
"""

from __future__ import annotations

import numbers

import numpy as np

from ._typing import Array

__all__ = [
    "SYSTEM_DIMENSIONS",
    "check_band",
    "check_beta",
    "check_count",
    "check_factor",
    "check_tolerance",
]

#: The free dimensions of `check_factor` that count a system's inputs (``m``, the columns
#: of ``B``) and outputs (``p``, the rows of ``C``): at least 1.
SYSTEM_DIMENSIONS = ("m", "p")


def check_factor(F: object, shape: tuple[int | str, int | str], name: str) -> Array:
    """Return a checked copy of the factor ``F`` as a real float array.

    Parameters
    ----------
    F : array_like
        Anything else is refused with a ValueError naming ``name``.
    shape : (int, str) or (str, int)
        The expected shape, the free dimension named by a string: ``(n, "m")`` for a
        column factor such as ``B`` (n rows), ``("p", n)`` for a row factor such as
        ``C`` (n columns).  A 1-D ``F`` of length ``n`` is one column or one row.
        The free dimensions in `SYSTEM_DIMENSIONS`, a system's inputs and outputs, are
        at least 1; others (the rank ``"r"`` of a factor ``Z``) may be 0.
    name : str
        The argument's name in the error messages.

    Returns
    -------
    (n, m) or (p, n) ndarray of float

    Raises
    ------
    ValueError
        For another shape (naming ``F``'s shape and ``shape``), no columns (rows) in a
        dimension of `SYSTEM_DIMENSIONS`, complex, non-numeric or non-finite entries.
    """
    F = np.asarray(F)
    if F.dtype.kind == "c":
        raise ValueError(f"{name} must be real, got dtype {F.dtype}")
    if F.dtype.kind not in "biuf":
        raise ValueError(f"{name} must be a dense real array, got dtype {F.dtype}")
    rows = isinstance(shape[0], str)  # the fixed dimension n is the number of columns
    n = shape[1] if rows else shape[0]
    expected = "(" + ", ".join(str(s) for s in shape) + ")"
    if F.ndim == 1 and F.shape[0] == n:
        F = F[None, :] if rows else F[:, None]
    if F.ndim != 2 or F.shape[1 if rows else 0] != n:
        raise ValueError(f"{name} has shape {F.shape}, expected {expected}")
    free = shape[0] if rows else shape[1]
    if free in SYSTEM_DIMENSIONS and F.shape[0 if rows else 1] == 0:
        raise ValueError(
            f"{name} has shape {F.shape}, no {'rows' if rows else 'columns'}: a system has "
            "at least one input (a column of B) and one output (a row of C)"
        )
    if not np.all(np.isfinite(F)):
        raise ValueError(f"{name} has non-finite entries")
    return np.array(F, dtype=float)


def _is_real(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def check_tolerance(value: float, name: str) -> float:
    """Return the relative tolerance ``value`` as a float after checking it is in (0, 1).

    Raises
    ------
    ValueError
        Unless ``value`` is a real number with ``0 < value < 1``.
    """
    if not (_is_real(value) and 0 < value < 1):
        raise ValueError(
            f"{name} must be a relative tolerance, a real number in (0, 1) such as 1e-10, "
            f"got {value!r}"
        )
    return float(value)


def check_count(value: int, name: str) -> int:
    """Return ``value`` as an int after checking that it is a positive integer.

    Raises
    ------
    ValueError
        Unless ``value`` is an integer (not a bool) of at least 1.
    """
    # typeshed's numbers.Integral declares no comparisons: checked at run time here
    if not (isinstance(value, numbers.Integral) and not isinstance(value, bool) and value >= 1):  # type: ignore[operator]
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def check_band(band: float) -> float:
    """Return ``band``, the top of a frequency band ``[0, band]``, as a float.

    Raises
    ------
    ValueError
        Unless ``band`` is a finite real number >= 0.
    """
    if not (_is_real(band) and np.isfinite(band) and band >= 0):
        raise ValueError(f"band must be a finite frequency >= 0, got {band!r}")
    return float(band)


def check_beta(beta: float, *, zero: bool = False) -> float:
    """Return beta as a float after checking that it lies in (0, 1] ([0, 1] with ``zero``).

    ``beta = 0`` is the Lyapunov equation, allowed where only a residual is evaluated.
    """
    low = "[0" if zero else "(0"
    if not (_is_real(beta) and (0 <= beta if zero else 0 < beta) and beta <= 1):
        raise ValueError(
            f"beta must lie in {low}, 1], got {beta!r}; for the normalized H-inf pair use "
            "beta = 1 - gamma**-2 with gamma > 1"
        )
    return float(beta)
