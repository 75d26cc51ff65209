r"""The nonlinear Navier-Stokes equations in time, with an optional controller in the loop.

With the inner velocity unknowns ``v`` (the lifted full velocity ``x = v + g``, ``g`` the
Dirichlet values of the inflow) the semi-discrete equations on the inner rows are

.. math::

    E \dot v = -S v - F(v) - f_D + J^T p + B u, \qquad J v = -J_D g, \qquad y = C v,

with :math:`S = \nu K + \varepsilon^{-1} R` (viscosity and the Robin terms of the slits),
:math:`F(v)` the inner rows of :math:`((x\cdot\nabla) x, w)`, :math:`f_D = \nu K_D g` and
:math:`(E, J, B, C)` those of :class:`fem.CylinderWake`.  Three schemes:

``"trapezoidal"`` (the paper's semi-explicit trapezoidal rule)
    The trapezoidal rule with the nonlinearity linearized about the previous step:
    :math:`F(v^{n+1/2}) \approx F(v^n) + F'(v^n)(v^{n+1/2} - v^n)` with
    :math:`v^{n+1/2} = (v^n + v^{n+1})/2`, i.e. one Newton step of the implicit
    trapezoidal rule from :math:`v^n`.  The linearization error is
    :math:`O(\|v^{n+1} - v^n\|^2)`, so the scheme is second order; each step assembles
    the Jacobian :math:`F'(v^n)` (the Oseen plus Newton convection matrices) and solves
    one new saddle-point system

    .. math::

        \begin{bmatrix} E/\Delta t + (S + F'_n)/2 & -J^T \\ -J & 0 \end{bmatrix}
        \begin{bmatrix} v^{n+1} \\ p^{n+1/2} \end{bmatrix} =
        \begin{bmatrix} (E/\Delta t - S/2 + F'_n/2) v^n - F(v^n) - f_D + B u^{n+1/2} \\
        J_D g \end{bmatrix}.

``"cnab2"`` (constant matrix)
    Crank-Nicolson for the linear terms and for the convection linearized about a
    fixed reference velocity :math:`v_r` (default: the initial state), second-order
    Adams-Bashforth for the rest: with :math:`H = F'(v_r)` and the remainder
    :math:`Q(v) = F(v) - H v`,
    :math:`F(v^{n+1/2}) \approx H v^{n+1/2} + \tfrac32 Q(v^n) - \tfrac12 Q(v^{n-1})`
    (the first step uses :math:`Q(v^0)`).  The matrix
    :math:`[[E/\Delta t + (S + H)/2, -J^T], [-J, 0]]` is factorized once and a step
    costs one convection vector (:mod:`fem._timekernels`), two sparse products and one
    pair of triangular solves.  About a steady state :math:`Q` is quadratic in the
    deviation, so the explicit part is small; fully explicit convection (``H = 0``)
    is unstable at ``dt = 0.005`` (CFL above 1 at the cylinder).  The explicit part
    still limits the step by a CFL condition on the deviation ``v - v_r``: frozen about
    the steady state, developed vortex shedding (deviations O(1) in the wake) blows up
    at dt = 0.005.  ``relinearize_tol`` (or ``relinearize_every``) then moves
    :math:`v_r` to the current velocity and refactorizes (one Jacobian assembly and a
    numerical refactorization); the AB2 history is re-split with the new ``H``, so the
    scheme stays second order across a re-linearization.

``"sbdf2"`` (constant matrix, L-stable)
    Semi-implicit BDF2 with the same splitting and a second-order extrapolation of the
    remainder: :math:`(\tfrac32 E/\Delta t + S + H) v^{n+1} - J^T p^{n+1} =
    E(2 v^n - \tfrac12 v^{n-1})/\Delta t - (2 Q(v^n) - Q(v^{n-1})) - f_D + B u^{n+1}`,
    started by one BDF1 step (its own factorization).  Unlike Crank-Nicolson it damps
    the stiff (viscous, Robin) modes, so no odd-even oscillation shows in the pressure
    or the forces; same cost per step as ``"cnab2"``, same CFL limit of the explicit
    part.  The default: the Crank-Nicolson schemes map the Robin slit modes
    (eigenvalues about ``-1/eps``) to an amplification of almost -1, so whatever the
    initial state puts on the slit unknowns oscillates from step to step for good.
    Measured on the DFG 2D-2 flow at level 3: after 8 s of ``"cnab2"`` from a
    perturbation of size 1e-2 the slit velocities were 0.026 (2 % of U_max; the steady
    state has 7e-6), a few ``"sbdf2"`` steps later 9e-6.

The time step.  The stiff terms are implicit in all three schemes, so accuracy, not
stability, bounds ``dt``: the wake's unstable mode oscillates at the shedding frequency
(at level 0 the eigenvalue pair ``0.680 +- 11.32i``, period 0.555), and a step that
does not resolve that oscillation damps it, so the perturbation decays where the flow is
unstable.  Growth rates of ``||v - v_inf||_E`` from ``v_inf`` plus
:func:`perturbation` (size 1e-5), fitted over t in [2, 4], at level 0 (0.683 at
dt = 0.0025 for every scheme):

    =================  =====  =====  =====  =====  =====  ======  ======  ======  ======
    dt                 0.005  0.01   0.02   0.04   0.05   0.0625  0.08    0.125   0.5
    'sbdf2'            0.681  0.671  0.625  0.423  0.283  0.089   -0.192  -0.851  -0.738
    'cnab2', 'trap.'   0.683  0.681  0.675  0.651  0.635  0.612   0.576   0.494   -0.079
    =================  =====  =====  =====  =====  =====  ======  ======  ======  ======

(the amplification factors of BDF2 and of the trapezoidal rule at ``0.680 + 11.32i``
predict these rates to within 0.05 up to dt = 0.1).  BDF2 damps the oscillation far
more than Crank-Nicolson: within 10 % of the growth rate it needs 25 steps per period of
the estimate below, Crank-Nicolson 10.  :func:`simulate` therefore refuses
``dt > largest_time_step(params, scheme) = D / (St U_mean) / N`` (N = 25 for ``"sbdf2"``,
10 for ``"cnab2"`` and ``"trapezoidal"``, unless ``allow_large_dt``), the shedding
period estimated with the Strouhal number ``St = 0.3`` of DFG 2D-2 (the paper's flow
sheds at 0.27, so the estimate errs short): 0.02 and 0.05 on the paper's flow, 0.0133
and 0.0333 on DFG 2D-2.  The explicit convection of ``"cnab2"`` and ``"sbdf2"`` is that
by the deviation ``v - v_r`` only; its CFL limit depends on how far the run leaves
``v_r``, which is not known ahead, and beyond it the run blows up (:class:`BlowUpError`;
move ``v_r`` with ``relinearize_tol``) rather than looking stable.

The controller ``x_K' = A_K x_K + B_K (y - y_ref)``, ``u = C_K x_K`` (positive feedback,
:class:`lowrank.robust.Controller`) is integrated by the same trapezoidal rule, solved
together with the flow (the monolithic Crank-Nicolson step of the coupled system): the
flow step is affine in the control, ``v^{n+1} = v_0 + V_B u^{n+1/2}`` with
``[V_B; P_B]`` the saddle-point solve of ``[B; 0]`` (once for ``"cnab2"``, per step for
``"trapezoidal"``) and ``u^{n+1/2} = C_K (x_K^n + x_K^{n+1}) / 2``, so the controller
update is the Schur-complement system

.. math::

    (I - \tfrac{\Delta t}{2}(A_K + G))\, x_K^{n+1} =
    (I + \tfrac{\Delta t}{2}(A_K + G))\, x_K^n
    + \tfrac{\Delta t}{2} B_K (e^n + C v_0 - y_{ref}), \qquad
    G = \tfrac12 B_K C V_B C_K,

with :math:`e^n = C v^n - y_{ref}`.  Under ``"sbdf2"`` the controller takes the same
BDF2 (BDF1 at the start) step, ``u^{n+1} = C_K x_K^{n+1}`` and
:math:`(\tfrac32 I - \Delta t (A_K + B_K C V_B C_K)) x_K^{n+1} = 2 x_K^n - \tfrac12
x_K^{n-1} + \Delta t B_K (C v_0 - y_{ref})`.  Flow and controller are advanced by one
consistent second-order rule and the closed loop is as stable as that rule allows.

Checkpoints (``checkpoint=path``) hold everything a step needs (``v^n``, the previous
convection vector, ``x_K^n``) and the recorded histories; a run that finds a checkpoint
of the same problem resumes from it, and the resumed trajectory is bitwise that of an
uninterrupted run (the factorization and the kernels are deterministic).  A non-finite
or exploding solution raises :class:`BlowUpError` and leaves the last checkpoint alone.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
import numpy.typing as npt
import scipy.linalg as la
import scipy.sparse as sp

from lowrank._typing import Array, Block
from lowrank.errors import WakecontrolError
from lowrank.linsolve import DirectBackend, DirectSolver, get_backend

from ._timekernels import ConvectionVector
from .cache import CacheError, cache_dir, load, save
from .discretization import DIAMETER
from .quantities import ForceFunctional

if TYPE_CHECKING:
    from lowrank.robust import Controller

    from .cylinder import CylinderWake
    from .discretization import FlowParameters

__all__ = [
    "SCHEMES",
    "BlowUpError",
    "ForceHistory",
    "Trajectory",
    "largest_time_step",
    "perturbation",
    "simulate",
]

logger = logging.getLogger(__name__)

SCHEMES = ("cnab2", "sbdf2", "trapezoidal")
_CHECKPOINT_VERSION = 3  # 3: checked files of fem.cache
#: Strouhal number ``f D / U_mean`` of the shedding-period estimate (DFG 2D-2: 0.295-0.305).
_STROUHAL = 0.3
#: Steps per estimated shedding period that keep the growth rate of the wake's unstable
#: mode within 10 % (module docstring).
_STEPS_PER_PERIOD = {"cnab2": 10, "sbdf2": 25, "trapezoidal": 10}


class BlowUpError(WakecontrolError, FloatingPointError):
    """The solution became non-finite or exploded; the last checkpoint was kept.

    Attributes
    ----------
    step : int
        The step whose result was rejected (the state after ``step - 1`` steps is the
        last good one).
    trajectory : Trajectory
        The histories up to the last good step.
    checkpoint : pathlib.Path or None
        The last checkpoint written (untouched by the failure), if any.
    """

    def __init__(self, message, *, step, trajectory, checkpoint):
        super().__init__(message)
        self.step = step
        self.trajectory = trajectory
        self.checkpoint = checkpoint


@dataclass(frozen=True)
class ForceHistory:
    """Drag and lift coefficients and the DFG pressure difference over time.

    The coefficients use the volume formulation of :mod:`fem.quantities` with the time
    derivative term ``(x_t, w)`` added; all three are evaluated at the scheme's
    pressure time: the midpoints ``t_n + dt/2`` for the Crank-Nicolson schemes
    ('trapezoidal', 'cnab2'; their pressure carries an undamped odd-even oscillation,
    average neighbouring samples), ``t_{n+1}`` for 'sbdf2'.

    Attributes
    ----------
    t : (s,) ndarray
    c_D, c_L, delta_p : (s,) ndarray
    """

    t: np.ndarray
    c_D: np.ndarray  # noqa: N815 (the DFG names)
    c_L: np.ndarray  # noqa: N815
    delta_p: np.ndarray


@dataclass(frozen=True)
class Trajectory:
    """Outputs, controls and the final state of a run.

    Attributes
    ----------
    t : (s + 1,) ndarray
        Times ``t_0 = 0, ..., t_s = s dt``.
    y : (s + 1, p) ndarray
        Outputs ``C v(t_n)``.
    u : (s + 1, m) ndarray
        Controls ``C_K x_K(t_n)`` (zeros without a controller).
    y_ref : (p,) ndarray or None
        Reference output of the controller (or as given).
    v : (n_v,) ndarray
        Velocity at the last time.
    p : (n_p,) ndarray
        Pressure of the last step (at ``t_s - dt/2``).
    x_K : (k,) ndarray
        Controller state at the last time (empty without a controller).
    forces : ForceHistory or None
        When recorded.
    scheme : str
    dt : float
    steps : int
        Number of steps ``s``.
    resumed_from : int
        Step of the checkpoint the run resumed from (0 for a fresh run).
    seconds : dict
        Wall-clock 'setup' (matrices and factorization) and 'stepping' seconds of this
        call, 'per_step' wall and 'per_step_cpu' process seconds per step taken here.
    """

    t: np.ndarray
    y: np.ndarray
    u: np.ndarray
    y_ref: np.ndarray | None
    v: np.ndarray
    p: np.ndarray
    x_K: np.ndarray  # noqa: N815 (the controller state)
    forces: ForceHistory | None
    scheme: str
    dt: float
    steps: int
    resumed_from: int = 0
    seconds: dict = field(default_factory=dict)

    @property
    def dy(self):
        """Output deviation ``y - y_ref`` (s + 1, p); requires ``y_ref``."""
        if self.y_ref is None:
            raise ValueError("no y_ref was given to simulate(); dy is undefined")
        return self.y - self.y_ref


def _shedding_period(params):
    return DIAMETER / (_STROUHAL * params.U_mean)


def largest_time_step(
    params: FlowParameters, scheme: Literal["cnab2", "sbdf2", "trapezoidal"]
) -> float:
    """Return the largest ``dt`` at which ``scheme`` resolves the vortex shedding.

    ``D / (St U_mean) / N``: the shedding period estimated with the Strouhal number
    ``St = 0.3``, divided by the steps per period the scheme needs for the growth rate
    of the wake's unstable mode to within 10 % (25 for ``"sbdf2"``, 10 for ``"cnab2"``
    and ``"trapezoidal"``; measurements in the module docstring).

    Parameters
    ----------
    params : FlowParameters
    scheme : {'cnab2', 'sbdf2', 'trapezoidal'}

    Returns
    -------
    float
        0.02 (``"sbdf2"``) and 0.05 for the paper's flow.
    """
    if scheme not in SCHEMES:
        raise ValueError(f"unknown scheme {scheme!r}: choose one of {SCHEMES}")
    return _shedding_period(params) / _STEPS_PER_PERIOD[scheme]


def perturbation(model: CylinderWake, *, size: float = 1e-5, seed: int = 0) -> Block:
    r"""Return a random divergence-free perturbation with ``||delta||_E = size``.

    A seeded standard normal vector ``r`` of the inner velocity unknowns is projected
    onto ``ker J`` with the discrete Leray projector,
    :math:`\Pi r = r - E^{-1} J^T (J E^{-1} J^T)^{-1} J r`, computed from one
    saddle-point solve ``[[E, -J^T], [-J, 0]] [delta; l] = [E r; 0]``, and scaled.

    Parameters
    ----------
    model : CylinderWake
    size : float, optional
        Energy norm of the result, positive.
    seed : int, optional
        Seed of ``numpy.random.default_rng``.

    Returns
    -------
    delta : (n_v,) ndarray
        ``J delta = 0`` (to round-off), zero on the Dirichlet boundary.
    """
    if not (isinstance(size, int | float | np.floating) and math.isfinite(size) and size > 0):
        raise ValueError(f"perturbation size must be positive and finite, got {size!r}")
    r = np.random.default_rng(seed).standard_normal(model.n_v)
    # Pi does not change when E is scaled; scaled to J, SuperLU's threshold pivoting (the
    # last fallback) stays on the diagonal (unscaled, the fill explodes at the paper's mesh).
    c = abs(model.E).max() / abs(model.J).max()
    K = sp.bmat([[model.E / c, -model.J.T], [-model.J, None]], format="csr")
    rhs = np.concatenate([model.E @ r / c, np.zeros(model.n_p)])
    delta = DirectSolver(K).solve(rhs)[: model.n_v]
    return delta * (size / model.norm(delta))


# ----------------------------------------------------------------------------- linear algebra


class _Bordered:
    """Saddle-point matrices ``[[sum_i c_i X_i, -J^T], [-J, 0]]`` on one fixed pattern.

    The pattern is the union of the velocity blocks, ``J``, ``J^T`` and the full
    diagonal (PARDISO wants explicit diagonal entries), structurally symmetric; the
    data of a new combination is scattered into it without re-forming the structure,
    so PARDISO refactorizes numerically and SuperLU sees identical patterns.
    """

    def __init__(self, blocks, J):
        n_v, n_p = J.shape[1], J.shape[0]
        self.n_v, self.n = n_v, n_v + n_p
        U = sp.identity(n_v, format="csr")
        for X in blocks:
            X = sp.csr_matrix(X)
            ones = sp.csr_matrix((np.ones(X.nnz), X.indices, X.indptr), shape=X.shape)
            U = U + ones + ones.T  # entries of X that happen to be 0 stay in the pattern
        P = sp.bmat([[U, abs(J).T], [abs(J), sp.identity(n_p)]], format="csr")
        P.sort_indices()
        self.indptr, self.indices = P.indptr, P.indices
        self._keys = np.repeat(np.arange(self.n, dtype=np.int64), np.diff(P.indptr))
        self._keys = self._keys * self.n + P.indices
        self.base = np.zeros(P.nnz)
        Jc = sp.coo_matrix(J)
        self.base[self._positions(Jc.row + n_v, Jc.col)] = -Jc.data
        self.base[self._positions(Jc.col, Jc.row + n_v)] = -Jc.data
        self._maps = {}

    def _positions(self, rows, cols):
        keys = np.asarray(rows, dtype=np.int64) * self.n + cols
        pos = np.searchsorted(self._keys, keys)
        if np.any(pos >= self._keys.size) or np.any(self._keys[pos] != keys):
            raise ValueError("matrix entry outside the saddle-point pattern")
        return pos

    def positions(self, name, X):
        """Return (cached by ``name``) the pattern positions of the entries of ``X``."""
        X = sp.csr_matrix(X)
        cached = self._maps.get(name)
        if (
            cached is not None
            and np.array_equal(cached[1], X.indptr)
            and np.array_equal(cached[2], X.indices)
        ):
            return cached[0]
        rows = np.repeat(np.arange(X.shape[0]), np.diff(X.indptr))
        pos = self._positions(rows, X.indices)
        self._maps[name] = (pos, X.indptr.copy(), X.indices.copy())
        return pos

    def matrix(self, terms):
        """Return the CSR matrix with velocity block ``sum c X`` for ``terms = [(name, c, X)]``."""
        data = self.base.copy()
        for name, c, X in terms:
            X = sp.csr_matrix(X)
            np.add.at(data, self.positions(name, X), c * X.data)
        return sp.csr_matrix((data, self.indices, self.indptr), shape=(self.n, self.n))


def _factor(solver, K, backend):
    """Return ``solver`` refactorized on ``K`` (same pattern), or a new one for ``K``.

    :class:`lowrank.linsolve.DirectSolver`: PARDISO analyses the pattern once and
    refactorizes numerically; every solve is checked and refined.
    """
    if solver is None:
        return DirectSolver(K, backend=backend)
    solver.refactor(K)
    return solver


class _OverflowError(WakecontrolError, FloatingPointError):
    """A step's right-hand side is not finite: the state it came from has blown up."""


def _solve(solver, R):
    """Return ``solver.solve(R)``; :class:`_OverflowError` for a non-finite ``R``."""
    if not np.all(np.isfinite(R)):
        raise _OverflowError
    return solver.solve(R)


# ----------------------------------------------------------------------------- the problem


class _Flow:
    """Matrices and vectors shared by the schemes (built once per model)."""

    def __init__(self, model):
        prm = model.params
        self.model = model
        self.g = model.lifting[model.dirichlet]
        self.S = sp.csr_matrix(prm.nu * model.K + model.R / prm.eps)
        self.f_D = prm.nu * (model.K_D @ self.g)
        self.rhs_p = model.J_D @ self.g
        self.convection = ConvectionVector(model.basis_u)
        self.inner = model.inner

    def full(self, v):
        x = self.model.lifting.copy()
        x[self.inner] = v
        return x

    def F(self, v):
        """Inner rows of ``((x . grad) x, w)``."""
        return self.convection(self.full(v))[self.inner]


# ----------------------------------------------------------------------------- schemes


class _CNAB2:
    """Crank-Nicolson / Adams-Bashforth 2 with a frozen linearization (module docstring)."""

    name = "cnab2"

    def __init__(self, flow, dt, B, backend, v_ref, every=None, tol=None):
        model = flow.model
        self.flow, self.dt, self.B, self.every, self.tol = flow, dt, B, every, tol
        self.relinearizations = 0
        self.extra_factorizations = 0  # made outside self.solver (the BDF1 start)
        self.backend, self.solver = backend, None
        self.H = model.convection(v_ref, newton=True)[0]
        self.pattern = _Bordered([model.E, flow.S, self.H], model.J)
        self.linearize(v_ref)

    def linearize(self, v_ref):
        """Factorize the matrix of the linearization about ``v_ref``."""
        model, flow, dt = self.flow.model, self.flow, self.dt
        self.v_ref = v_ref.copy()
        self.H = model.convection(v_ref, newton=True)[0]
        self.explicit = sp.csr_matrix(model.E / dt - 0.5 * (flow.S + self.H))
        K = self.pattern.matrix([("E", 1.0 / dt, model.E), ("S", 0.5, flow.S), ("H", 0.5, self.H)])
        self.solver = _factor(self.solver, K, self.backend)
        self.VB = None
        if self.B is not None:
            zeros = np.zeros((model.n_p, self.B.shape[1]))
            self.VB = self.solver.solve(np.vstack([self.B, zeros]))

    def initial_extras(self, v0):
        return {"F_prev": self.flow.F(v0), "v_prev": v0.copy(), "v_ref": self.v_ref}

    def resume(self, extras):
        if not np.array_equal(extras["v_ref"], self.v_ref):
            self.linearize(extras["v_ref"])

    def step(self, v, extras, n):
        """Return ``(v0, p0, VB, extras, rule)``: the control-free step, its control response."""
        self.relinearize_if_due(v, n)
        F = self.flow.F(v)
        R = F - self.H @ v
        R_prev = extras["F_prev"] - self.H @ extras["v_prev"]
        rhs = self.explicit @ v - (1.5 * R - 0.5 * R_prev) - self.flow.f_D
        x = _solve(self.solver, np.concatenate([rhs, self.flow.rhs_p]))
        n_v = self.flow.model.n_v
        extras = {"F_prev": F, "v_prev": v, "v_ref": self.v_ref}
        return x[:n_v], x[n_v:], self.VB, extras, "cn"

    def relinearize_if_due(self, v, n):
        if (self.every and n > 0 and n % self.every == 0) or (
            self.tol is not None and np.abs(v - self.v_ref).max() > self.tol
        ):
            self.linearize(v)
            self.relinearizations += 1


class _SBDF2(_CNAB2):
    """Semi-implicit BDF2 with second-order extrapolation of the remainder (EXT2).

    ``(3/2 E/dt + S + H) v^{n+1} - J^T p^{n+1} = E (2 v^n - v^{n-1}/2)/dt
    - (2 Q(v^n) - Q(v^{n-1})) - f_D + B u^{n+1}``; the first step is BDF1 / EXT1 with
    its own factorization.  L-stable: stiff modes (viscous, Robin) are damped instead
    of ringing as under Crank-Nicolson.
    """

    name = "sbdf2"

    def linearize(self, v_ref):
        model, flow, dt = self.flow.model, self.flow, self.dt
        self.v_ref = v_ref.copy()
        self.H = model.convection(v_ref, newton=True)[0]
        K = self.pattern.matrix([("E", 1.5 / dt, model.E), ("S", 1.0, flow.S), ("H", 1.0, self.H)])
        self.solver = _factor(self.solver, K, self.backend)
        self.VB = self._control_response(self.solver)
        self._start = None

    def _control_response(self, solver):
        if self.B is None:
            return None
        zeros = np.zeros((self.flow.model.n_p, self.B.shape[1]))
        return solver.solve(np.vstack([self.B, zeros]))

    def _startup(self):
        """BDF1 factorization for the first step (made on demand)."""
        if self._start is None:
            model, flow = self.flow.model, self.flow
            K = self.pattern.matrix(
                [("E", 1.0 / self.dt, model.E), ("S", 1.0, flow.S), ("H", 1.0, self.H)]
            )
            solver = _factor(None, K, self.backend)
            self._start = (solver, self._control_response(solver))
            self.extra_factorizations += 1
        return self._start

    def step(self, v, extras, n):
        self.relinearize_if_due(v, n)
        model, flow, dt = self.flow.model, self.flow, self.dt
        F = flow.F(v)
        Q = F - self.H @ v
        if n == 0:
            solver, VB = self._startup()
            rhs = (model.E @ v) / dt - Q - flow.f_D
            rule = "bdf1"
        else:
            solver, VB = self.solver, self.VB
            Q_prev = extras["F_prev"] - self.H @ extras["v_prev"]
            rhs = model.E @ (2.0 * v - 0.5 * extras["v_prev"]) / dt - (2.0 * Q - Q_prev)
            rhs -= flow.f_D
            rule = "bdf2"
        x = _solve(solver, np.concatenate([rhs, flow.rhs_p]))
        n_v = model.n_v
        return x[:n_v], x[n_v:], VB, {"F_prev": F, "v_prev": v, "v_ref": self.v_ref}, rule


class _Trapezoidal:
    """The paper's semi-explicit trapezoidal rule, one new matrix per step."""

    name = "trapezoidal"

    def __init__(self, flow, dt, B, backend, v_ref=None, every=None, tol=None):
        model = flow.model
        self.flow, self.dt, self.B = flow, dt, B
        Jac, _ = model.convection(np.zeros(model.n_v), newton=True)  # the fixed pattern
        self.pattern = _Bordered([model.E, flow.S, Jac], model.J)
        self.fixed = [("E", 1.0 / dt, model.E), ("S", 0.5, flow.S)]
        self.backend, self.solver = backend, None

    def initial_extras(self, v0):
        return {}

    def resume(self, extras):
        pass

    def step(self, v, extras, n):
        model, flow, dt = self.flow.model, self.flow, self.dt
        Jac, _ = model.convection(v, newton=True)
        K = self.pattern.matrix([*self.fixed, ("Jac", 0.5, Jac)])
        self.solver = _factor(self.solver, K, self.backend)
        rhs = (model.E @ v) / dt - 0.5 * (flow.S @ v) + 0.5 * (Jac @ v) - flow.F(v) - flow.f_D
        n = model.n_v
        if self.B is None:
            x = _solve(self.solver, np.concatenate([rhs, flow.rhs_p]))
            return x[:n], x[n:], None, {}, "cn"
        m = self.B.shape[1]
        R = np.zeros((n + model.n_p, 1 + m))
        R[:n, 0], R[n:, 0], R[:n, 1:] = rhs, flow.rhs_p, self.B
        X = _solve(self.solver, R)
        return X[:n, 0], X[n:, 0], X[:, 1:], {}, "cn"


_SCHEME_CLASSES = {"cnab2": _CNAB2, "sbdf2": _SBDF2, "trapezoidal": _Trapezoidal}


# ----------------------------------------------------------------------------- checkpoints


def _digest(*arrays):
    h = hashlib.sha1()
    for a in arrays:
        a = np.ascontiguousarray(a, dtype=float)
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _save_checkpoint(path, key, step, state, history):
    arrays = {f"state_{k}": np.asarray(val) for k, val in state.items()}
    arrays.update({f"hist_{k}": np.asarray(val) for k, val in history.items()})
    save(path, key, {"step": np.array(step), **arrays})


def _checkpoint_parts(arrays, meta):
    state = {k[6:]: a for k, a in arrays.items() if k.startswith("state_")}
    history = {k[5:]: list(a) for k, a in arrays.items() if k.startswith("hist_")}
    return int(arrays["step"]), state, history


def _load_checkpoint(path, key):
    """Return ``(step, state, history)`` of the checkpoint at ``path``, or None.

    A checkpoint that cannot be used (damaged, or of another run) under
    :func:`fem.cache_dir` follows the cache's policy: logged, removed, None (the run
    starts afresh).  Anywhere else it is a path the user chose, not removed: ValueError.
    """
    in_cache = path.absolute().is_relative_to(cache_dir())
    try:
        return load(path, key, build=_checkpoint_parts, remove=in_cache)
    except CacheError as err:
        raise ValueError(
            f"checkpoint {path} cannot be resumed ({err.cause}): it is damaged or belongs to "
            "a different run (other model, scheme, dt, initial state or controller); delete "
            "it or pass another checkpoint path"
        ) from None


# ----------------------------------------------------------------------------- driver


def _check_controller(controller, model):
    if controller is None:
        return None
    for attr in ("A", "B", "C"):
        if not hasattr(controller, attr):
            raise ValueError(
                "controller must have matrices A, B, C (lowrank.robust.Controller), "
                f"got {type(controller).__name__}"
            )
    A, B, C = (np.asarray(getattr(controller, a), dtype=float) for a in ("A", "B", "C"))
    p, m = model.C.shape[0], model.B.shape[1]
    k = A.shape[0] if A.ndim == 2 else -1
    if A.shape != (k, k) or B.shape != (k, p) or C.shape != (m, k):
        raise ValueError(
            f"controller of mismatched dimensions: A {A.shape}, B {B.shape}, C {C.shape}; "
            f"this plant needs A (k, k), B (k, {p}) reading its {p} outputs and C ({m}, k) "
            f"driving its {m} controls"
        )
    if not all(np.all(np.isfinite(M)) for M in (A, B, C)):
        raise ValueError("controller matrices have non-finite entries")
    return A, B, C


def _check_time_step(model, T, dt, scheme, allow_large_dt):
    """Return the number of steps of ``[0, T]``; ValueError for a bad or too large ``dt``."""
    if scheme not in SCHEMES:
        raise ValueError(f"unknown scheme {scheme!r}: choose one of {SCHEMES}")
    for name, value in (("dt", dt), ("T", T)):
        if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
            raise ValueError(f"{name} must be a real number, got {value!r}")
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"time step and horizon must be positive: {name} = {value}")
    steps = int(round(T / dt))
    if steps < 1 or abs(steps * dt - T) > 1e-9 * T:
        raise ValueError(f"T = {T} is not a positive multiple of dt = {dt}")
    largest = largest_time_step(model.params, scheme)
    if dt > largest * (1 + 1e-9) and not allow_large_dt:
        period = _shedding_period(model.params)
        raise ValueError(
            f"dt = {dt} is too large for {scheme!r}: {period / dt:.3g} steps per vortex-"
            f"shedding period of this flow (about {period:.3g} = D / (St U_mean), St = "
            f"{_STROUHAL}), where {scheme!r} needs {_STEPS_PER_PERIOD[scheme]} to show the "
            "growth of the wake's unstable mode to within 10 % (fewer damp it; 'sbdf2' at 6 "
            f"showed decay instead of growth); the largest admissible dt is {largest:.3g}; "
            "pass allow_large_dt=True to integrate anyway"
        )
    return steps


def _check_counts(relinearize_every, relinearize_tol, checkpoint_every):
    """ValueError unless the re-linearization and checkpoint options are admissible."""
    if relinearize_every is not None and (
        isinstance(relinearize_every, bool)
        or not isinstance(relinearize_every, int)
        or relinearize_every < 1
    ):
        raise ValueError(
            f"relinearize_every must be a positive integer or None, got {relinearize_every!r}"
        )
    if relinearize_tol is not None and not (
        isinstance(relinearize_tol, int | float | np.floating)
        and not isinstance(relinearize_tol, bool)
        and relinearize_tol > 0
    ):
        raise ValueError(f"relinearize_tol must be positive or None, got {relinearize_tol!r}")
    if isinstance(checkpoint_every, bool) or not (
        isinstance(checkpoint_every, int) and checkpoint_every > 0
    ):
        raise ValueError(f"checkpoint_every must be a positive integer, got {checkpoint_every!r}")


def _check_y_ref(model, y_ref, controller):
    """Return ``y_ref`` as a float (p,) vector or None; a controller requires one."""
    if controller is not None and y_ref is None:
        raise ValueError("a controller needs y_ref (e.g. model.outputs(v_inf))")
    if y_ref is None:
        return None
    y_ref = np.asarray(y_ref, dtype=float)
    if y_ref.shape != (model.C.shape[0],) or not np.all(np.isfinite(y_ref)):
        raise ValueError(f"y_ref must be a finite ({model.C.shape[0]},) vector")
    return y_ref


def _check_divergence(model, v0):
    """ValueError unless the initial velocity is consistent: ``J v0 = -J_D g``."""
    g = model.lifting[model.dirichlet]
    div = model.J @ v0 + model.J_D @ g
    if np.linalg.norm(div) > 1e-8 * max(np.linalg.norm(model.J_D @ g), 1.0):
        raise ValueError(
            f"v0 is not divergence free (|J v0 + J_D g| = {np.linalg.norm(div):.2e}); start "
            "from a steady state plus fem.timestepping.perturbation()"
        )


@dataclass(frozen=True, eq=False)
class _Arguments:
    """The checked arguments of :func:`simulate` (its parameters of the same names).

    Attributes
    ----------
    scheme : str
    dt : int or float
        As given (the times are ``dt * arange``).
    steps : int
        ``T / dt``.
    v0, v_ref : (n_v,) ndarray
        Initial velocity and the reference velocity of the linearization.
    controller : tuple of (k, k), (k, p), (m, k) ndarray, or None
        ``(A_K, B_K, C_K)``.
    y_ref : (p,) ndarray or None
    record_forces : bool
    checkpoint : pathlib.Path or None
    checkpoint_every : int
    relinearize_every : int or None
    relinearize_tol : float or None
    max_speed : float
    backend : object
        A direct backend of :mod:`lowrank.linsolve`.
    """

    scheme: str
    dt: float
    steps: int
    v0: np.ndarray
    v_ref: np.ndarray
    controller: tuple | None
    y_ref: np.ndarray | None
    record_forces: bool
    checkpoint: Path | None
    checkpoint_every: int
    relinearize_every: int | None
    relinearize_tol: float | None
    max_speed: float
    backend: object


def _check_arguments(
    model,
    v0,
    *,
    T,
    dt,
    scheme,
    controller,
    y_ref,
    record_forces,
    checkpoint,
    checkpoint_every,
    linearize_about,
    relinearize_every,
    relinearize_tol,
    max_speed,
    backend,
    allow_large_dt,
):
    """Return the :class:`_Arguments` of :func:`simulate` (same parameters).

    Raises
    ------
    ValueError
        The first bad argument, named with its value and what is admissible; every
        check comes before any matrix is assembled.
    """
    steps = _check_time_step(model, T, dt, scheme, allow_large_dt)
    _check_counts(relinearize_every, relinearize_tol, checkpoint_every)
    v0 = model.check_velocity(v0, "initial velocity v0")
    controller = _check_controller(controller, model)
    y_ref = _check_y_ref(model, y_ref, controller)
    _check_divergence(model, v0)
    backend = get_backend(backend)
    if not hasattr(backend, "factor"):
        raise ValueError(
            f"simulate needs a direct backend ('superlu', 'pardiso'), got {backend!r}"
        )
    if max_speed is None:
        g = model.lifting[model.dirichlet]
        max_speed = 100.0 * max(np.abs(g).max(initial=0.0), np.abs(v0).max(), 1e-300)
    return _Arguments(
        scheme=scheme,
        dt=dt,
        steps=steps,
        v0=v0,
        v_ref=v0 if linearize_about is None else model.check_velocity(linearize_about),
        controller=controller,
        y_ref=y_ref,
        record_forces=record_forces,
        checkpoint=None if checkpoint is None else Path(checkpoint),
        checkpoint_every=checkpoint_every,
        relinearize_every=relinearize_every,
        relinearize_tol=relinearize_tol,
        max_speed=max_speed,
        backend=backend,
    )


@dataclass(frozen=True)
class _State:
    """Everything step ``n`` needs: the flow and controller state after ``n`` steps.

    Attributes
    ----------
    n : int
        Steps taken.
    v : (n_v,) ndarray
    p : (n_p,) ndarray
        Pressure of the last step.
    x_K, x_K_prev : (k,) ndarray
        Controller state after ``n`` and ``n - 1`` steps (BDF2 reads both).
    extras : dict
        The scheme's own history (``_CNAB2.initial_extras``).
    """

    n: int
    v: np.ndarray
    p: np.ndarray
    x_K: np.ndarray  # noqa: N815 (the controller state)
    x_K_prev: np.ndarray  # noqa: N815
    extras: dict

    def arrays(self):
        """Return the state as the named arrays of a checkpoint."""
        named = {"v": self.v, "x_K": self.x_K, "x_K_prev": self.x_K_prev, "p": self.p}
        return {**named, **self.extras}


class _ControlLoop:
    """The controller closing the loop of each flow step (module docstring).

    Without a controller ``C_K`` is (m, 0) and :meth:`close` passes the flow step
    through.  With one, the flow step is affine in the control,
    ``[v; p] = [v_0; p_0] + VB u``, and the Schur complement of the coupled step is
    factorized whenever the flow matrix (``VB``) or the rule changes.
    """

    def __init__(self, model, controller, y_ref, dt):
        self.C, self.n_v, self.dt = model.C, model.n_v, dt
        m = model.B.shape[1]
        self.A_K, self.B_K, self.C_K = (
            controller if controller is not None else (None, None, np.zeros((m, 0)))
        )
        self.k = self.C_K.shape[1]
        self.e_ref = np.zeros(model.C.shape[0]) if y_ref is None else y_ref
        self._VB, self._rule, self._matrices = None, None, None

    def close(self, old, v_free, p_free, VB, rule):
        """Return ``(v, p, x_K)`` of the step from ``old`` (a :class:`_State`).

        ``v_free, p_free`` are the step without control, ``VB`` ((n_v + n_p, m)) its
        response to the control and ``rule`` ('cn', 'bdf1', 'bdf2') the scheme's rule.
        """
        if self.A_K is None:
            return v_free, p_free, old.x_K
        if VB is not self._VB or rule != self._rule:  # a new flow matrix: new Schur complement
            self._matrices = self._schur_complement(self.C @ VB[: self.n_v], rule)
            self._VB, self._rule = VB, rule
        e_old = self.C @ old.v - self.e_ref
        e_free = self.C @ v_free - self.e_ref
        x_new, u = self._step(rule, old.x_K, old.x_K_prev, e_old, e_free)
        return v_free + VB[: self.n_v] @ u, p_free + VB[self.n_v :] @ u, x_new

    def _schur_complement(self, CVB, rule):
        """Return the LU of the controller's Schur complement and the explicit matrix."""
        A_K, dt, k = self.A_K, self.dt, self.k
        G = self.B_K @ CVB @ self.C_K
        if rule == "cn":
            M = A_K + 0.5 * G
            return la.lu_factor(np.eye(k) - 0.5 * dt * M), np.eye(k) + 0.5 * dt * M
        lead = 1.0 if rule == "bdf1" else 1.5
        return la.lu_factor(lead * np.eye(k) - dt * (A_K + G)), None

    def _step(self, rule, x, x_prev, e_old, e_free):
        """Return ``(x_K^{n+1}, u)``: the controller step and the control the flow sees."""
        (lu, plus), dt = self._matrices, self.dt
        if rule == "cn":
            x_new = la.lu_solve(lu, plus @ x + 0.5 * dt * (self.B_K @ (e_old + e_free)))
            return x_new, self.C_K @ (0.5 * (x + x_new))
        history = x if rule == "bdf1" else 2.0 * x - 0.5 * x_prev
        x_new = la.lu_solve(lu, history + dt * (self.B_K @ e_free))
        return x_new, self.C_K @ x_new


class _Forces:
    """Drag, lift and pressure difference of each step, at the scheme's pressure time."""

    names = ("t_f", "c_D", "c_L", "delta_p")

    def __init__(self, flow):
        self.flow = flow
        self.functional = ForceFunctional(flow.model)

    def record(self, history, rule, dt, old, new):
        """Append to ``history`` the forces of the step from ``old`` to ``new`` (`_State`)."""
        n, v, v_new = old.n, old.v, new.v
        if rule == "cn":  # midpoint values, the time of the pressure
            t_f, v_eval, v_t = (n + 0.5) * dt, 0.5 * (v + v_new), (v_new - v) / dt
        elif rule == "bdf1":
            t_f, v_eval, v_t = (n + 1) * dt, v_new, (v_new - v) / dt
        else:
            v_t = (1.5 * v_new - 2.0 * v + 0.5 * old.extras["v_prev"]) / dt
            t_f, v_eval = (n + 1) * dt, v_new
        x, x_t = self.flow.full(v_eval), np.zeros(self.flow.model.lifting.size)
        x_t[self.flow.inner] = v_t
        c_D, c_L, dp = self.functional(x, new.p, self.flow.convection(x), x_t)
        for name, value in zip(self.names, (t_f, c_D, c_L, dp), strict=True):
            history[name].append(value)


@dataclass(frozen=True)
class _Setup:
    """What stays fixed over a run: the scheme, the control loop, the forces, the key.

    Attributes
    ----------
    stepper : _CNAB2, _SBDF2 or _Trapezoidal
        The flow step without control and its response to the control.
    loop : _ControlLoop
    forces : _Forces or None
        When recorded.
    key : str
        The problem's checkpoint key (:func:`_checkpoint_key`).
    """

    stepper: object
    loop: _ControlLoop
    forces: _Forces | None
    key: str

    def factorizations(self):
        """Return the sparse factorizations made so far."""
        solver = self.stepper.solver  # None until the first step of 'trapezoidal'
        made = 0 if solver is None else solver.factorizations
        return made + getattr(self.stepper, "extra_factorizations", 0)


def _setup(model, args):
    """Return the :class:`_Setup` of a run: assemble and factorize the scheme's matrices."""
    flow = _Flow(model)
    B_plant = None if args.controller is None else model.B
    stepper = _SCHEME_CLASSES[args.scheme](
        flow,
        args.dt,
        B_plant,
        args.backend,
        args.v_ref,
        every=args.relinearize_every,
        tol=args.relinearize_tol,
    )
    return _Setup(
        stepper=stepper,
        loop=_ControlLoop(model, args.controller, args.y_ref, args.dt),
        forces=_Forces(flow) if args.record_forces else None,
        key=_checkpoint_key(model, args),
    )


def _checkpoint_key(model, args):
    """Return the key naming the problem a checkpoint belongs to (JSON text)."""
    controller = None if args.controller is None else _digest(*args.controller, args.y_ref)
    return json.dumps(
        {
            "version": _CHECKPOINT_VERSION,
            "scheme": args.scheme,
            "dt": float(args.dt),
            "level": model.level,
            "n_v": model.n_v,
            "params": [model.params.nu, model.params.U_max, model.params.eps],
            "v0": _digest(args.v0),
            "v_ref": _digest(args.v_ref),
            "relinearize_every": args.relinearize_every,
            "relinearize_tol": args.relinearize_tol,
            "controller": controller,
            "forces": bool(args.record_forces),
        },
        sort_keys=True,
    )


def _initial_state(model, args, setup):
    """Return ``(state, history)`` at step 0, or at the checkpoint's step if one is found.

    ``history`` holds the lists of the outputs ``'y'``, the controls ``'u'`` and, when
    recorded, the forces (:attr:`_Forces.names`) of the steps taken so far.
    """
    found = None if args.checkpoint is None else _load_checkpoint(args.checkpoint, setup.key)
    if found is None:
        x_K = np.zeros(setup.loop.k)
        extras = setup.stepper.initial_extras(args.v0)
        state = _State(0, args.v0.copy(), np.zeros(model.n_p), x_K, x_K.copy(), extras)
        history = {"y": [model.C @ args.v0], "u": [setup.loop.C_K @ x_K]}
        if args.record_forces:
            history.update({name: [] for name in _Forces.names})
        return state, history
    first, arrays, history = found
    if first > args.steps:
        raise ValueError(
            f"checkpoint {args.checkpoint} is at step {first}, beyond the requested "
            f"{args.steps} steps"
        )
    v, p, x_K, x_K_prev = (arrays.pop(name) for name in ("v", "p", "x_K", "x_K_prev"))
    setup.stepper.resume(arrays)
    logger.info("resuming from step %d (t = %.4f) of %s", first, first * args.dt, args.checkpoint)
    return _State(first, v, p, x_K, x_K_prev, arrays), history


def _step(setup, old):
    """Return the :class:`_State` after the step from ``old`` and the rule it took.

    ``(None, None)`` when the step's right-hand side overflowed (``old`` blew up).
    """
    try:
        v_free, p_free, VB, extras, rule = setup.stepper.step(old.v, old.extras, old.n)
    except _OverflowError:  # a finite v beyond max_speed whose convection overflowed
        return None, None
    v, p, x_K = setup.loop.close(old, v_free, p_free, VB, rule)
    return _State(old.n + 1, v, p, x_K, old.x_K, extras), rule


def _speed(state):
    """Return ``max |v|`` of ``state``; inf if it overflowed (None) or is not finite."""
    if state is None or not (np.all(np.isfinite(state.v)) and np.all(np.isfinite(state.x_K))):
        return np.inf
    return np.abs(state.v).max()


def _integrate(model, args, setup, state, history, seconds, callback):
    """Step from ``state`` to ``args.steps``; return the final :class:`_State`.

    Appends to ``history``, writes the checkpoints and adds the stepping times to
    ``seconds``.  :class:`BlowUpError` (with the last good state's trajectory) when a
    step is not finite or exceeds ``args.max_speed``.
    """
    first, path = state.n, args.checkpoint
    last_checkpoint = path if path is not None and path.exists() else None
    wall, cpu = time.perf_counter(), time.process_time()
    while state.n < args.steps:
        new, rule = _step(setup, state)
        speed = _speed(new)
        if not (np.isfinite(speed) and speed <= args.max_speed):
            seconds.update(_rates(wall, cpu, state.n - first))
            trajectory = _trajectory(args, state, history, first, seconds)
            raise _blow_up(args, speed, trajectory, last_checkpoint)
        if setup.forces is not None:
            setup.forces.record(history, rule, args.dt, state, new)
        state = new
        history["y"].append(model.C @ state.v)
        history["u"].append(setup.loop.C_K @ state.x_K)
        if callback is not None:
            callback(state.n, state.n * args.dt, state.v, history["y"][-1])
        due = state.n % args.checkpoint_every == 0
        if path is not None and (due or state.n == args.steps):
            _save_checkpoint(path, setup.key, state.n, state.arrays(), history)
            last_checkpoint = path
        if due:
            logger.info(
                "step %d, t = %.3f: |y - y_ref|_max = %.3e, |u| = %.3e",
                state.n,
                state.n * args.dt,
                np.abs(history["y"][-1] - setup.loop.e_ref).max(),
                np.abs(history["u"][-1]).max(initial=0.0),
            )
    seconds.update(_rates(wall, cpu, args.steps - first))
    return state


def _blow_up(args, speed, trajectory, checkpoint):
    """Return the :class:`BlowUpError` of the step after ``trajectory`` (its last good state)."""
    n = trajectory.steps
    return BlowUpError(
        f"solution blew up at step {n + 1} (t = {(n + 1) * args.dt:.4f}): max |v| = "
        f"{speed:.3e} (limit {args.max_speed:.3e}); reduce dt or check the controller; "
        f"last checkpoint: {checkpoint}",
        step=n + 1,
        trajectory=trajectory,
        checkpoint=checkpoint,
    )


def _trajectory(args, state, history, first, seconds):
    """Return the :class:`Trajectory` of ``history`` up to ``state`` (after ``state.n`` steps)."""
    forces = None
    if args.record_forces:
        forces = ForceHistory(*(np.array(history[name]) for name in _Forces.names))
    return Trajectory(
        t=args.dt * np.arange(state.n + 1),
        y=np.array(history["y"]),
        u=np.array(history["u"]),
        y_ref=None if args.y_ref is None else args.y_ref.copy(),
        v=state.v.copy(),
        p=state.p.copy(),
        x_K=state.x_K.copy(),
        forces=forces,
        scheme=args.scheme,
        dt=float(args.dt),
        steps=state.n,
        resumed_from=first,
        seconds=seconds,
    )


def simulate(
    model: CylinderWake,
    v0: npt.ArrayLike,
    *,
    T: float,
    dt: float = 0.005,
    scheme: Literal["cnab2", "sbdf2", "trapezoidal"] = "sbdf2",
    controller: Controller | None = None,
    y_ref: npt.ArrayLike | None = None,
    record_forces: bool = False,
    checkpoint: str | Path | None = None,
    checkpoint_every: int = 200,
    linearize_about: npt.ArrayLike | None = None,
    relinearize_every: int | None = None,
    relinearize_tol: float | None = None,
    max_speed: float | None = None,
    backend: str | DirectBackend | None = None,
    callback: Callable[[int, float, Array, Array], object] | None = None,
    allow_large_dt: bool = False,
) -> Trajectory:
    """Integrate the nonlinear Navier-Stokes equations from ``v0`` over ``[0, T]``.

    Parameters
    ----------
    model : CylinderWake
    v0 : (n_v,) ndarray
        Initial inner velocity, consistent: ``J v0 = -J_D g`` (a steady state plus
        :func:`perturbation`).
    T : float
        Final time, a multiple of ``dt``.
    dt : float, optional
        Time step, positive (the paper's 0.005), at most :func:`largest_time_step`
        (0.02 for ``"sbdf2"``, 0.05 for the Crank-Nicolson schemes on the paper's flow).
    scheme : {'cnab2', 'sbdf2', 'trapezoidal'}, optional
        Constant-matrix Crank-Nicolson / Adams-Bashforth 2 or semi-implicit BDF2, or the
        paper's semi-explicit trapezoidal rule (module docstring).
    controller : lowrank.robust.Controller, optional
        ``x_K' = A x_K + B (y - y_ref)``, ``u = C x_K``, started at ``x_K = 0``.
    y_ref : (p,) ndarray, optional
        Reference output (e.g. ``C v_inf``); required with a controller.
    record_forces : bool, optional
        Record drag, lift and the pressure difference at every step.
    checkpoint : str or Path, optional
        File to write every ``checkpoint_every`` steps and at the end; if it holds a
        checkpoint of the same problem, the run resumes from it.  A file there that is
        damaged or of another run raises ValueError naming it (it is left alone), unless
        it lies under :func:`fem.cache_dir`: there it is the cache's, logged, removed
        and the run starts afresh (:mod:`fem.cache`).
    checkpoint_every : int, optional
    linearize_about : (n_v,) ndarray, optional
        Reference velocity of the implicit convection part of 'cnab2' and 'sbdf2'
        (default ``v0``; ignored by 'trapezoidal').
    relinearize_every : int, optional
        'cnab2', 'sbdf2': linearize anew about the current velocity and refactorize every
        this many steps (default: never).  Needed where the flow leaves the reference
        velocity by O(1), as in developed vortex shedding (module docstring).
    relinearize_tol : float, optional
        'cnab2', 'sbdf2': linearize anew when ``max |v - v_ref|`` exceeds this velocity
        (e.g. ``0.1 U_max``); near the reference the matrix stays as it is.
    max_speed : float, optional
        Largest admissible ``max |v|``; beyond it (or at non-finite values) the run
        raises :class:`BlowUpError`.  Default ``100 max(|g|, |v0|)``.
    backend : {'superlu', 'pardiso'} or a direct backend object, optional
        Sparse direct solver of :mod:`lowrank.linsolve` (default
        :data:`lowrank.linsolve.DEFAULT_BACKEND`: PARDISO where py-mkl-pardiso imports,
        numerical refactorizations for 'trapezoidal' and re-linearizations).
    callback : callable, optional
        ``callback(step, t, v, y)`` after each step; an exception raised by it stops
        the run (checkpoints written so far are kept).
    allow_large_dt : bool, optional
        Integrate with ``dt`` above :func:`largest_time_step` all the same: the
        shedding is under-resolved and the wake's instability damped, or hidden
        (module docstring).

    Returns
    -------
    Trajectory

    Raises
    ------
    ValueError
        Bad parameters, a ``dt`` above :func:`largest_time_step` (without
        ``allow_large_dt``), inconsistent ``v0``, a controller of mismatched dimensions,
        or a checkpoint of another run.
    BlowUpError
        Non-finite or exploding velocity or controller state.
    """
    args = _check_arguments(
        model,
        v0,
        T=T,
        dt=dt,
        scheme=scheme,
        controller=controller,
        y_ref=y_ref,
        record_forces=record_forces,
        checkpoint=checkpoint,
        checkpoint_every=checkpoint_every,
        linearize_about=linearize_about,
        relinearize_every=relinearize_every,
        relinearize_tol=relinearize_tol,
        max_speed=max_speed,
        backend=backend,
        allow_large_dt=allow_large_dt,
    )
    start = time.perf_counter()
    setup = _setup(model, args)
    state, history = _initial_state(model, args, setup)
    first, seconds = state.n, {"setup": time.perf_counter() - start}
    state = _integrate(model, args, setup, state, history, seconds, callback)
    seconds["factorizations"] = setup.factorizations()
    return _trajectory(args, state, history, first, seconds)


def _rates(wall, cpu, count):
    stepping = time.perf_counter() - wall
    per = max(count, 1)
    return {
        "stepping": stepping,
        "per_step": stepping / per,
        "per_step_cpu": (time.process_time() - cpu) / per,
    }
