"""The base class of the exceptions that lowrank and fem raise for their own causes.

Every such exception is a `WakecontrolError` and, as its second base, the builtin
exception it has always been, so ``except ValueError`` and the like keep catching it:

- `lowrank.results.ConvergenceError` (``numpy.linalg.LinAlgError``), a solver stopped
  above its tolerance, and its subclass `lowrank.linsolve.ConvergenceError`, an
  iterative linear solve did;
- `lowrank.results.UnstableSystemError` (``ValueError``), an eigenvalue on or right of
  the imaginary axis;
- `lowrank.results.UncertifiedError` (``RuntimeError``), a stability verdict or an
  H-inf norm that could not be certified (it carries the partial result);
- `lowrank.hinf.HinfConvergenceError` (``RuntimeError``);
- `fem.cache.CacheError` (``ValueError``), a cache file that cannot be used;
- `fem.steady.NewtonError` (``RuntimeError``);
- `fem.timestepping.BlowUpError` (``FloatingPointError``).

Bad arguments raise the plain builtin exceptions (``ValueError``, ``TypeError``), and
warnings are warnings (`lowrank.results.ConvergenceWarning`).
"""

from __future__ import annotations

__all__ = ["WakecontrolError"]


class WakecontrolError(Exception):
    """Base of the exceptions of lowrank and fem (see the module docstring)."""
