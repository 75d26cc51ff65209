r"""Steady states of the cylinder wake: Stokes, Picard iterates and Newton.

With the lifted full velocity :math:`x = v + g` (inner unknowns ``v``, Dirichlet values
``g``) the steady equations on the inner rows are

.. math:: F(v, p) = (\nu K + N(x) + \varepsilon^{-1} R)\, x - J^T p = 0, \qquad J x = 0,

with :math:`N(x) w = ((x\cdot\nabla) w, \cdot)`.  Iterate 0 is the Stokes solution
(``N = 0``); the Picard (Oseen) iterate :math:`v_{l+1}` solves the equations with
:math:`N(x_l)`; :math:`v_\infty` comes from Newton's method started at the last Picard
iterate (Newton from the Stokes solution diverges at Re = 100).  The relative errors
:math:`\|v_\infty - v_l\|_E / \|v_\infty\|_E` of Table 1 of the paper use the mass matrix
of the inner unknowns.  Results are cached on disk (:func:`fem.cache_dir`).
"""

from __future__ import annotations

import hashlib
import logging
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from lowrank._checks import check_count
from lowrank._typing import Array
from lowrank.errors import WakecontrolError
from lowrank.linsolve import DirectSolver

from .cache import load, save
from .mesh import _MESH_VERSION, cache_dir

if TYPE_CHECKING:
    from .discretization import WakeDiscretization

__all__ = ["SteadyStates", "NewtonError", "steady_states", "stokes", "picard_step"]

logger = logging.getLogger(__name__)

_STEADY_VERSION = 2  # 2: checked files of fem.cache


class NewtonError(WakecontrolError, RuntimeError):
    """Newton's method did not converge; carries the partial result.

    Attributes
    ----------
    v, p : ndarray
        Last iterate.
    updates, residuals : ndarray
        Relative E-norm updates and residual 2-norms, one per step.
    """

    def __init__(
        self,
        message: str,
        *,
        v: Array,
        p: Array,
        updates: npt.ArrayLike,
        residuals: npt.ArrayLike,
    ) -> None:
        super().__init__(message)
        self.v, self.p = v, p
        self.updates = np.asarray(updates)
        self.residuals = np.asarray(residuals)


@dataclass(frozen=True)
class SteadyStates:
    """Stokes solution, Picard iterates and the Newton steady state.

    Attributes
    ----------
    iterates : (L + 1, n_v) ndarray
        Row 0 the Stokes solution, row l the l-th Picard iterate v_l (inner unknowns).
    v_inf : (n_v,) ndarray
        Steady state by Newton, relative update below ``tol``.
    p_inf : (n_p,) ndarray
        Its pressure.
    rel_err : (L + 1,) ndarray
        ``||v_inf - v_l||_E / ||v_inf||_E`` for l = 0..L.
    newton_updates, newton_residuals : ndarray
        Relative E-norm update and 2-norm of the residual ``(F, J x)`` before each step;
        the last residual is that of ``v_inf``.
    timings : dict
        Seconds: 'stokes', 'picard' (all steps), 'newton'.
    """

    iterates: Array
    v_inf: Array
    p_inf: Array
    rel_err: Array
    newton_updates: Array
    newton_residuals: Array
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def stokes(self) -> Array:
        """The Stokes solution (iterate 0)."""
        return self.iterates[0]

    def picard(self, step: int) -> Array:
        """Return the Picard iterate v_step (step 0: Stokes)."""
        if not 0 <= step < len(self.iterates):
            raise ValueError(f"iterate {step} not computed: 0 <= step <= {len(self.iterates) - 1}")
        return self.iterates[step]


class _SaddleSolver:
    """Solves ``S v - J^T p = f, J v = g`` for a sequence of ``S`` on one sparsity pattern.

    ``S = nu K + R / eps + N`` with the convection ``N`` on the fixed pattern of
    :meth:`WakeDiscretization.convection`, so the bordered matrix keeps its pattern and MKL
    PARDISO (when installed) analyses it once and only refactors numerically in later
    Picard and Newton steps (about 4x cheaper than a new SuperLU factorization).
    The factorizations and the checked, refined solves are those of
    :class:`lowrank.linsolve.DirectSolver` (its elimination order without zero pivots,
    its fallbacks to SuperLU).
    """

    def __init__(self, model):
        _, indices, indptr = model._maps["II"]
        n, n_p = model.n_v, model.n_p
        shape = (n, n)
        prm = model.params
        S0 = sp.csr_matrix(prm.nu * model.K + model.R / prm.eps)
        S0.sum_duplicates()
        self.shape = shape
        self.pattern = (indices, indptr)
        self.constant = _on_pattern(S0, indices, indptr)
        JT = sp.csr_matrix(-model.J.T)
        Jm = sp.csr_matrix(-model.J)
        JT.sort_indices()
        Jm.sort_indices()
        # Code every source entry by a number, assemble the bordered matrix once, and
        # read off where each entry lands: later matrices are one gather.
        counts = np.cumsum([0, indices.size, JT.nnz, Jm.nnz, n_p])
        codes = [np.arange(counts[i], counts[i + 1], dtype=float) + 1 for i in range(4)]
        K = sp.bmat(
            [
                [
                    sp.csr_matrix((codes[0], indices, indptr), shape=shape),
                    sp.csr_matrix((codes[1], JT.indices, JT.indptr), shape=JT.shape),
                ],
                [
                    sp.csr_matrix((codes[2], Jm.indices, Jm.indptr), shape=Jm.shape),
                    sp.diags(codes[3], format="csr"),
                ],
            ],
            format="csr",
        )
        K.sort_indices()
        self._gather = K.data.astype(np.int64) - 1
        self._K_pattern = (K.indices, K.indptr, K.shape)
        self._fixed = np.concatenate([JT.data, Jm.data, np.zeros(n_p)])
        self._direct = None

    def matrix(self, N=None):
        """Return the bordered CSR matrix for convection ``N`` (on the fixed pattern)."""
        S = self.constant if N is None else self.constant + N.data
        data = np.concatenate([S, self._fixed])[self._gather]
        indices, indptr, shape = self._K_pattern
        return sp.csr_matrix((data, indices, indptr), shape=shape)

    def solve(self, N, f, g):
        """Return ``(v, p)``; ``N`` is None (Stokes) or a matrix on the fixed pattern."""
        if N is not None and (
            N.indices.size != self.pattern[0].size or N.indptr.size != self.pattern[1].size
        ):
            raise ValueError("convection matrix is not on the model's fixed pattern")
        K = self.matrix(N)
        if self._direct is None:
            self._direct = DirectSolver(K)
        else:
            self._direct.refactor(K)
        x = self._direct.solve(np.concatenate([f, -g]))  # the bordered rows are -J v = -g
        n = self.shape[0]
        return x[:n], x[n:]


def _on_pattern(M, indices, indptr):
    """Return the data of CSR matrix M scattered onto a containing pattern."""
    n = indptr.size - 1
    rows = np.repeat(np.arange(n), np.diff(indptr))
    keys = rows.astype(np.int64) * n + indices
    M = M.tocoo()
    pos = np.searchsorted(keys, M.row.astype(np.int64) * n + M.col)
    if not np.array_equal(keys[pos], M.row.astype(np.int64) * n + M.col):
        raise RuntimeError("matrix entries outside the convection pattern")
    data = np.zeros(indices.size)
    np.add.at(data, pos, M.data)
    return data


def _operator(model, N=None):
    """Inner block of ``nu K + N + R / eps``."""
    prm = model.params
    S = prm.nu * model.K + model.R / prm.eps
    return S if N is None else S + N


def _lifted(model):
    return model.lifting[model.dirichlet]


def stokes(
    model: WakeDiscretization, *, solver: _SaddleSolver | None = None
) -> tuple[Array, Array]:
    """Return ``(v, p)`` of the Stokes problem (no convection)."""
    solver = _SaddleSolver(model) if solver is None else solver
    g = _lifted(model)
    f = -(model.params.nu * model.K_D) @ g
    return solver.solve(None, f, -(model.J_D @ g))


def picard_step(
    model: WakeDiscretization, v: Array, *, solver: _SaddleSolver | None = None
) -> tuple[Array, Array]:
    """Return ``(v_next, p)``: the Oseen problem with convecting velocity ``v``."""
    solver = _SaddleSolver(model) if solver is None else solver
    g = _lifted(model)
    N, N_D = model.convection(v)
    f = -(model.params.nu * model.K_D + N_D) @ g
    return solver.solve(N, f, -(model.J_D @ g))


def residual(model: WakeDiscretization, v: Array, p: Array) -> tuple[Array, Array]:
    """Return the residuals ``(F, J x)`` of the steady equations at ``(v, p)``."""
    g = _lifted(model)
    N, N_D = model.convection(v)
    F = _operator(model, N) @ v + (model.params.nu * model.K_D + N_D) @ g - model.J.T @ p
    return F, model.J @ v + model.J_D @ g


def newton(
    model: WakeDiscretization,
    v: Array,
    p: Array,
    *,
    tol: float = 1e-12,
    maxiter: int = 20,
    solver: _SaddleSolver | None = None,
) -> tuple[Array, Array, Array, Array]:
    """Newton's method from ``(v, p)`` to a relative E-norm update below ``tol``.

    Returns ``(v, p, updates, residuals)``; raises :class:`NewtonError` (carrying the
    histories) when it does not converge within ``maxiter`` steps or diverges, and
    ValueError when ``maxiter`` is not a positive integer.
    """
    maxiter = check_count(maxiter, "maxiter (Newton steps)")
    solver = _SaddleSolver(model) if solver is None else solver
    v, p = np.array(v, dtype=float), np.array(p, dtype=float)
    updates: list[float] = []
    residuals: list[float] = []
    for it in range(maxiter):
        F, div = residual(model, v, p)
        residuals.append(float(np.sqrt(F @ F + div @ div)))
        Jac, _ = model.convection(v, newton=True)
        dv, dp = solver.solve(Jac, -F, -div)
        v, p = v + dv, p + dp
        updates.append(float(model.norm(dv) / model.norm(v)))
        logger.info(
            "Newton %d: residual %.3e, relative update %.3e", it, residuals[-1], updates[-1]
        )
        if not np.isfinite(updates[-1]) or updates[-1] > 1e3:
            raise NewtonError(
                f"Newton diverged at step {it} (relative update {updates[-1]:.3e}); "
                "start from a later Picard iterate",
                v=v,
                p=p,
                updates=updates,
                residuals=residuals,
            )
        if updates[-1] < tol:
            F, div = residual(model, v, p)
            residuals.append(float(np.sqrt(F @ F + div @ div)))
            return v, p, np.array(updates), np.array(residuals)
    raise NewtonError(
        f"Newton did not reach a relative update of {tol:g} in {maxiter} steps "
        f"(last {updates[-1]:.3e}); raise maxiter or start from a later Picard iterate",
        v=v,
        p=p,
        updates=updates,
        residuals=residuals,
    )


def _cache_path(model, picard_steps, tol):
    prm = model.params
    key = repr(
        (
            _MESH_VERSION,
            _STEADY_VERSION,
            model.level,
            model.n_v,
            prm.nu,
            prm.U_max,
            prm.eps,
            picard_steps,
            tol,
        )
    )
    digest = hashlib.sha1(key.encode()).hexdigest()[:16]
    return cache_dir() / f"steady_level{model.level}_{digest}.npz"


def steady_states(
    model: WakeDiscretization,
    *,
    picard_steps: int = 10,
    tol: float = 1e-12,
    maxiter: int = 20,
    cache: bool = True,
) -> SteadyStates:
    """Compute the Stokes solution, ``picard_steps`` Picard iterates and ``v_inf``.

    Parameters
    ----------
    model : WakeDiscretization
    picard_steps : int, optional
        Number L of Picard iterates kept (Newton starts from v_L).
    tol : float, optional
        Relative E-norm update at which Newton stops.
    maxiter : int, optional
        Newton steps allowed, at least 1.
    cache : bool, optional
        Read / write the result under :func:`fem.cache_dir`.

    Returns
    -------
    SteadyStates
    """
    if isinstance(picard_steps, bool) or not isinstance(picard_steps, int) or picard_steps < 0:
        raise ValueError(f"picard_steps must be a non-negative integer, got {picard_steps!r}")
    if not tol > 0:
        raise ValueError(f"tol must be positive, got {tol}")
    maxiter = check_count(maxiter, "maxiter (Newton steps)")
    path = _cache_path(model, picard_steps, tol) if cache else None
    found = None if path is None else load(path, path.name, build=_from_file(model))
    if found is not None:
        return found
    timings: dict[str, float] = {}
    start = time.perf_counter()
    solver = _SaddleSolver(model)
    v, p = stokes(model, solver=solver)
    timings["stokes"] = time.perf_counter() - start
    history = [v]
    start = time.perf_counter()
    for step in range(1, picard_steps + 1):
        v_new, p = picard_step(model, v, solver=solver)
        change = model.norm(v_new - v) / model.norm(v_new)
        logger.info("Picard %d: relative change %.3e", step, change)
        v = v_new
        history.append(v)
    timings["picard"] = time.perf_counter() - start
    start = time.perf_counter()
    v_inf, p_inf, updates, residuals = newton(model, v, p, tol=tol, maxiter=maxiter, solver=solver)
    timings["newton"] = time.perf_counter() - start
    iterates = np.array(history)
    rel_err = model.norm(v_inf[:, None] - iterates.T) / model.norm(v_inf)
    result = SteadyStates(
        iterates=iterates,
        v_inf=v_inf,
        p_inf=p_inf,
        rel_err=rel_err,
        newton_updates=updates,
        newton_residuals=residuals,
        timings=timings,
    )
    if path is not None:
        arrays = {name: getattr(result, name) for name in _ARRAYS}
        save(path, path.name, arrays, {"timings": timings})
    return result


_ARRAYS = ("iterates", "v_inf", "p_inf", "rel_err", "newton_updates", "newton_residuals")


def _from_file(model):
    """``build`` for :func:`fem.cache.load`: the cached states, checked against ``model``."""

    def build(arrays, meta):
        states = SteadyStates(**{name: arrays[name] for name in _ARRAYS}, timings=meta["timings"])
        shapes = (states.iterates.shape[1:], states.v_inf.shape, states.p_inf.shape)
        if shapes != ((model.n_v,), (model.n_v,), (model.n_p,)):
            raise ValueError(f"shapes {shapes} do not fit n_v = {model.n_v}, n_p = {model.n_p}")
        return states

    return build
