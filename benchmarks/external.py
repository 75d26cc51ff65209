r"""The external FEniCS cylinder-wake model, as an index-2 Oseen pencil in our convention.

The file ``cylinderwake_TH_NV5812_Re1.mat`` (Taylor-Hood P2/P1, 5812 velocity and 806
pressure unknowns, published by the reference paper's authors in
``highlando/nse_quadform_mats``) holds the quadratic formulation

.. math::

    M v' + \frac{1}{Re} A v + (L_1 + L_2) v + H (v \otimes v) - J^T p
        = B u + f_v + \frac{1}{Re} f_{diff} + f_{conv},  \qquad  J v = f_{p,div}

with the inflow lifted out.  What the tests check about the file (its info string says
"viscosity 1" and ``J v = -fp_div``):

- the file's ``A`` is 0.1 times the stiffness matrix (grad:grad): the multiplier of ``A``
  and ``fv_diff`` is ``1 / Re = nu / 0.1`` (:data:`FILE_VISCOSITY`), with the physical
  viscosity ``nu = 0.1 / Re`` (inflow peak 1, diameter 0.1).  ``v_ss_nse`` is the steady
  state at multiplier 1, i.e. Re = 1, ``nu = 0.1``; ``nu = 1e-3`` is the paper's Re = 100;
- the stored states satisfy ``J v = +fp_div``;
- ``L1 v = (g.grad) v`` and ``L2 v = (v.grad) g`` (g the lifted inflow, along x), and
  ``H (u kron w) = (w.grad) u`` on the inner dofs (the second factor convects).

All functions here take the physical viscosity ``nu``.  :func:`external_model` computes
the steady state (Picard, then Newton on the quadratic formulation) and returns its
Oseen linearization in our convention

.. math:: E w' = A w + J^T p + B u,  \qquad  0 = J w,  \qquad  y = C w,

``E = M``, ``A = -(A_file / Re + L1 + L2 + H (. kron v + v kron .))``, ``C = Cv``.
Results are cached on disk (``$WAKECONTROL_CACHE``, default ``~/.cache/wakecontrol``)
keyed by the viscosity and the data file's hash.

``python -m benchmarks.external --nu 1e-3`` checks the steady-state residual, the
linearization against finite differences and the rightmost eigenvalues, and prints
timings.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.io
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from benchmarks._threads import add_threads_argument, limit_threads
from fem.cache import cache_dir, load, save

__all__ = [
    "DATA_FILE",
    "FILE_VISCOSITY",
    "QuadraticModel",
    "SteadyState",
    "ExternalModel",
    "data_path",
    "load_quadratic_model",
    "steady_state",
    "oseen_matrix",
    "external_model",
    "rightmost_eigenvalues",
]

logger = logging.getLogger(__name__)

DATA_FILE = "cylinderwake_TH_NV5812_Re1.mat"
#: The file's "viscosity 1" matrices are the viscous forms at viscosity 0.1 (A is 0.1 times
#: the stiffness matrix grad:grad; checked in the tests): the file's multiplier is
#: 1 / Re = nu / 0.1 (its scripts use A / Re), the physical viscosity nu = 0.1 / Re.
FILE_VISCOSITY = 0.1
_CANDIDATE_DIRS = (
    Path(__file__).resolve().parent.parent.parent / "shared" / "data",
    Path("/work/shared/data"),
)


def data_path():
    """Return the path of the external ``.mat`` file, or None if it is not found.

    ``$WAKECONTROL_EXTERNAL_DATA`` (a file) wins over the default locations
    ``../shared/data`` next to the repository and ``/work/shared/data``.
    """
    env = os.environ.get("WAKECONTROL_EXTERNAL_DATA")
    if env:
        return Path(env) if Path(env).is_file() else None
    for directory in _CANDIDATE_DIRS:
        if (directory / DATA_FILE).is_file():
            return directory / DATA_FILE
    return None


def _cache_dir():
    path = cache_dir() / "external"
    path.mkdir(parents=True, exist_ok=True)
    return path


def _file_hash(path):
    return hashlib.sha1(Path(path).read_bytes()).hexdigest()[:12]


@dataclass(frozen=True)
class QuadraticModel:
    """The matrices of the ``.mat`` file, H kept as coordinate arrays.

    Attributes
    ----------
    M, A, L1, L2 : (n, n) csr_matrix
    J : (n_p, n) csr_matrix
    H_rows, H_first, H_second, H_data : (nnz,) ndarray
        ``H (u kron w) = sum over k of H_data[k] u[H_first[k]] w[H_second[k]]`` in row
        ``H_rows[k]``; the 5812 x 33.8M matrix itself is never formed again.
    fv, fv_diff, fv_conv : (n,) ndarray
    fp_div : (n_p,) ndarray
        Right-hand side of ``J v = fp_div``.
    B : (n, 6) ndarray
    Cv : (8, n) ndarray
    v_ss_nse, p_ss_nse, v_ss_stokes, p_ss_stokes : ndarray
        Steady states stored in the file (both at ``nu = FILE_VISCOSITY``, Re = 1).
    coords : (n // 2, 2) ndarray
        Coordinates of the velocity nodes; ``v[xinds]``, ``v[yinds]`` are the components
        there.
    xinds, yinds : (n // 2,) ndarray of int
    sha1 : str
        Hash prefix of the file, used as part of the cache key.
    """

    M: sp.csr_matrix
    A: sp.csr_matrix
    J: sp.csr_matrix
    L1: sp.csr_matrix
    L2: sp.csr_matrix
    H_rows: np.ndarray
    H_first: np.ndarray
    H_second: np.ndarray
    H_data: np.ndarray
    fv: np.ndarray
    fv_diff: np.ndarray
    fv_conv: np.ndarray
    fp_div: np.ndarray
    B: np.ndarray
    Cv: np.ndarray
    v_ss_nse: np.ndarray
    p_ss_nse: np.ndarray
    v_ss_stokes: np.ndarray
    p_ss_stokes: np.ndarray
    coords: np.ndarray
    xinds: np.ndarray
    yinds: np.ndarray
    sha1: str

    @property
    def n(self):
        """Number of velocity unknowns."""
        return self.M.shape[0]

    @property
    def n_p(self):
        """Number of pressure unknowns."""
        return self.J.shape[0]

    def convection(self, u, w):
        """Return ``H (u kron w)``, the discrete ``(w.grad) u`` on the inner dofs, shape (n,)."""
        vals = self.H_data * u[self.H_first] * w[self.H_second]
        return np.bincount(self.H_rows, vals, minlength=self.n)

    def convection_jacobian(self, v):
        """Return ``w -> H (v kron w + w kron v)``, the derivative of ``H (v kron v)``.

        Built from the coordinate arrays of H (each entry scaled by the matching entry of
        v and summed into an n x n sparse matrix), never densely.
        """
        n = self.n
        rows = np.concatenate([self.H_rows, self.H_rows])
        cols = np.concatenate([self.H_second, self.H_first])
        vals = np.concatenate([self.H_data * v[self.H_first], self.H_data * v[self.H_second]])
        return sp.csr_matrix((vals, (rows, cols)), shape=(n, n))

    def oseen_operator(self, v):
        """Return ``w -> H (w kron v)``, the discrete ``(v.grad) w`` (Picard's operator)."""
        return sp.csr_matrix(
            (self.H_data * v[self.H_second], (self.H_rows, self.H_first)),
            shape=(self.n, self.n),
        )

    def viscous(self, nu):
        """Return the viscous matrix at viscosity ``nu``: ``(nu / FILE_VISCOSITY) A``."""
        return (nu / FILE_VISCOSITY) * self.A

    def viscous_forcing(self, nu):
        """Return ``(nu / FILE_VISCOSITY) fv_diff``, shape (n,)."""
        return (nu / FILE_VISCOSITY) * self.fv_diff

    def forcing(self, nu):
        """Return the constant right-hand side ``fv + nu fv_diff + fv_conv``, shape (n,)."""
        return self.fv + self.viscous_forcing(nu) + self.fv_conv

    def residual(self, v, p, nu):
        """Return the momentum and divergence residuals of the steady equations.

        ``(nu A + L1 + L2) v + H (v kron v) - J^T p - forcing(nu)`` and
        ``J v - fp_div``, shapes (n,) and (n_p,).
        """
        momentum = (
            self.viscous(nu) @ v
            + self.L1 @ v
            + self.L2 @ v
            + self.convection(v, v)
            - self.J.T @ p
            - self.forcing(nu)
        )
        return momentum, self.J @ v - self.fp_div

    def relative_residual(self, v, p, nu):
        """Return ``||residual|| / ||right-hand sides||`` (Euclidean, both blocks)."""
        momentum, divergence = self.residual(v, p, nu)
        num = np.hypot(np.linalg.norm(momentum), np.linalg.norm(divergence))
        den = np.hypot(np.linalg.norm(self.forcing(nu)), np.linalg.norm(self.fp_div))
        return num / den


def load_quadratic_model(path=None):
    """Read the external ``.mat`` file.

    Parameters
    ----------
    path : path-like, optional
        Defaults to :func:`data_path`.

    Returns
    -------
    QuadraticModel
    """
    path = data_path() if path is None else Path(path)
    if path is None or not Path(path).is_file():
        raise FileNotFoundError(
            f"{DATA_FILE} not found: put it in ../shared/data or set "
            "WAKECONTROL_EXTERNAL_DATA to its path"
        )
    raw = scipy.io.loadmat(path)
    n = raw["M"].shape[0]
    H = raw["H"].tocoo()
    if H.shape != (n, n * n):
        raise ValueError(f"H has shape {H.shape}, expected ({n}, {n * n})")
    vec = {
        k: np.asarray(raw[k], dtype=float).ravel()
        for k in (
            "fv",
            "fv_diff",
            "fv_conv",
            "fp_div",
            "v_ss_nse",
            "p_ss_nse",
            "v_ss_stokes",
            "p_ss_stokes",
        )
    }
    return QuadraticModel(
        M=sp.csr_matrix(raw["M"]),
        A=sp.csr_matrix(raw["A"]),
        J=sp.csr_matrix(raw["J"]),
        L1=sp.csr_matrix(raw["L1"]),
        L2=sp.csr_matrix(raw["L2"]),
        H_rows=H.row.astype(np.int64),
        H_first=(H.col // n).astype(np.int64),
        H_second=(H.col % n).astype(np.int64),
        H_data=H.data.astype(float),
        B=np.asarray(raw["B"].toarray(), dtype=float),
        Cv=np.asarray(raw["Cv"].toarray(), dtype=float),
        coords=np.asarray(raw["coors"], dtype=float),
        xinds=np.asarray(raw["xinds"]).ravel().astype(np.int64),
        yinds=np.asarray(raw["yinds"]).ravel().astype(np.int64),
        sha1=_file_hash(path),
        **vec,
    )


def _bordered_solve(K, J, rhs_v, rhs_p):
    """Solve ``[[K, -J^T], [J, 0]] [v; p] = [rhs_v; rhs_p]`` (the file's sign of J^T p)."""
    zero = sp.csr_matrix((J.shape[0], J.shape[0]))
    S = sp.bmat([[K, -J.T], [J, zero]], format="csc")
    lu = spla.splu(
        S,
        permc_spec="MMD_AT_PLUS_A",
        diag_pivot_thresh=0.01,
        options={"SymmetricMode": True},
    )
    x = lu.solve(np.concatenate([rhs_v, rhs_p]))
    return x[: K.shape[0]], x[K.shape[0] :]


@dataclass(frozen=True)
class SteadyState:
    """A steady state of the quadratic model and how it was found.

    Attributes
    ----------
    nu : float
    v : (n,) ndarray
    p : (n_p,) ndarray
    residuals : tuple of float
        Relative residual (:meth:`QuadraticModel.relative_residual`) after each step.
    picard_steps, newton_steps : int
    seconds : float
    """

    nu: float
    v: np.ndarray
    p: np.ndarray
    residuals: tuple
    picard_steps: int
    newton_steps: int
    seconds: float

    @property
    def residual(self):
        """Final relative residual."""
        return self.residuals[-1]


def _newton(model, nu, v, p, *, tol, maxiter, residuals):
    """Newton steps with backtracking on the residual norm; return v, p, steps, converged."""
    steps = 0
    while residuals[-1] > tol and steps < maxiter:
        momentum, divergence = model.residual(v, p, nu)
        K = model.viscous(nu) + model.L1 + model.L2 + model.convection_jacobian(v)
        dv, dp = _bordered_solve(K, model.J, -momentum, -divergence)
        step = 1.0
        while True:
            trial = model.relative_residual(v + step * dv, p + step * dp, nu)
            if trial < residuals[-1] or step < 1e-3:
                break
            step /= 2
        if not trial < residuals[-1]:
            break
        v, p = v + step * dv, p + step * dp
        steps += 1
        residuals.append(trial)
        logger.info(
            "Newton step %d (length %.3g) at nu=%g: relative residual %.3e", steps, step, nu, trial
        )
    return v, p, steps, residuals[-1] <= tol


def steady_state(
    model,
    nu,
    *,
    tol=1e-12,
    picard_tol=1e-3,
    picard_maxiter=40,
    newton_maxiter=20,
    v0=None,
    p0=None,
    continuation=True,
):
    """Steady state by Picard (Oseen) iterations from Stokes, then Newton.

    Picard steps solve the Oseen problem with the total velocity ``v_k + g`` convecting,
    ``(nu A + L1 + H(. kron v_k)) v - J^T p = forcing - L2 v_k`` (keeping ``L2 v`` implicit
    would destroy the skew structure and diverges already at Re = 10).  Newton,
    with backtracking on the residual norm, starts once the relative residual is below
    ``picard_tol`` (or Picard has stalled) and uses the full derivative
    ``nu A + L1 + L2 + H(v kron . + . kron v)``.  If that fails and ``continuation`` is
    set, Newton is continued in the viscosity from the file's steady state
    with adaptive steps.

    Parameters
    ----------
    model : QuadraticModel
    nu : float
        Viscosity, > 0.
    tol : float
        Relative residual (:meth:`QuadraticModel.relative_residual`) at which to stop.
    picard_tol : float
        Relative residual at which to switch from Picard to Newton.
    picard_maxiter, newton_maxiter : int
        Step limits (Newton: per continuation stage).
    v0, p0 : ndarray, optional
        Start for Newton (Picard is skipped); default: Picard from the Stokes solution.
    continuation : bool
        Fall back on continuation in nu.

    Returns
    -------
    SteadyState

    Raises
    ------
    RuntimeError
        If no steady state to ``tol`` is found (the message says how far it got).
    """
    if not nu > 0:
        raise ValueError(f"viscosity nu must be positive, got {nu}")
    start = time.perf_counter()
    forcing = model.forcing(nu)
    picard = 0
    if v0 is None:
        v, p = _bordered_solve(
            model.viscous(nu), model.J, model.fv + model.viscous_forcing(nu), model.fp_div
        )
        residuals = [model.relative_residual(v, p, nu)]
        logger.info("Stokes start at nu=%g: relative residual %.3e", nu, residuals[-1])
        best = (residuals[-1], v, p)
        while residuals[-1] > picard_tol and picard < picard_maxiter:
            v, p = _bordered_solve(
                model.viscous(nu) + model.L1 + model.oseen_operator(v),
                model.J,
                forcing - model.L2 @ v,
                model.fp_div,
            )
            picard += 1
            residuals.append(model.relative_residual(v, p, nu))
            logger.info(
                "Picard step %d at nu=%g: relative residual %.3e", picard, nu, residuals[-1]
            )
            if residuals[-1] < best[0]:
                best = (residuals[-1], v, p)
        _, v, p = best
    else:
        v = np.array(v0, dtype=float)
        p = np.zeros(model.n_p) if p0 is None else np.array(p0, dtype=float)
        residuals = [model.relative_residual(v, p, nu)]
    v_new, p_new, newton, converged = _newton(
        model, nu, v, p, tol=tol, maxiter=newton_maxiter, residuals=residuals
    )
    if converged:
        return SteadyState(
            nu=nu,
            v=v_new,
            p=p_new,
            residuals=tuple(residuals),
            picard_steps=picard,
            newton_steps=newton,
            seconds=time.perf_counter() - start,
        )
    if not continuation:
        raise RuntimeError(
            f"steady state at nu={nu} not found: relative residual {residuals[-1]:.3e} > "
            f"{tol:.1e} after {picard} Picard and {newton} Newton steps (try "
            "continuation=True or a start v0 closer to the solution)"
        )
    # Continuation in log(nu) from the file's steady state.
    logger.info("Newton at nu=%g failed; continuation from nu = %g", nu, FILE_VISCOSITY)
    cur_nu, v, p = FILE_VISCOSITY, model.v_ss_nse.copy(), model.p_ss_nse.copy()
    ratio = 0.5
    while cur_nu > nu:
        next_nu = max(cur_nu * ratio, nu)
        hist = [model.relative_residual(v, p, next_nu)]
        v_try, p_try, steps, ok = _newton(model, next_nu, v, p, tol=tol, maxiter=8, residuals=hist)
        newton += steps
        if ok:
            cur_nu, v, p = next_nu, v_try, p_try
            residuals.append(hist[-1])
            ratio = max(ratio**1.5, 0.25) if steps <= 4 else ratio
        else:
            ratio = ratio**0.5
            if ratio > 0.995:
                raise RuntimeError(
                    f"steady state at nu={nu} not found: continuation in nu stalls at "
                    f"nu={cur_nu:.6g} (the steady branch turns there: fold)"
                )
        logger.info("continuation: nu=%g reached, next ratio %.4f", cur_nu, ratio)
    return SteadyState(
        nu=nu,
        v=v,
        p=p,
        residuals=tuple(residuals),
        picard_steps=picard,
        newton_steps=newton,
        seconds=time.perf_counter() - start,
    )


def oseen_matrix(model, v, nu):
    """Return ``A = -(A_file nu / 0.1 + L1 + L2 + H(v kron . + . kron v))``, csr (n, n).

    The Oseen linearization about ``v`` in our sign convention ``E w' = A w + J^T p``.
    """
    return sp.csr_matrix(-(model.viscous(nu) + model.L1 + model.L2 + model.convection_jacobian(v)))


@dataclass(frozen=True)
class ExternalModel:
    r"""Oseen linearization of the external model about its steady state.

    ``E w' = A w + J^T p + B u, 0 = J w, y = C w``.

    Attributes
    ----------
    nu : float
    E, A : (n, n) csr_matrix
    J : (n_p, n) csr_matrix
    B : (n, 6) ndarray
        Distributed control in [0.27, 0.32] x [0.15, 0.25]: columns 0-2 act in x,
        3-5 in y.
    C : (8, n) ndarray
        Averaged velocities in [0.6, 0.7] x [0.15, 0.25] (rows 0-3 x, 4-7 y).
    v_ss : (n,) ndarray
    p_ss : (n_p,) ndarray
    coords : (n // 2, 2) ndarray
    xinds, yinds : (n // 2,) ndarray of int
        ``v_ss[xinds]`` are the x-velocities at ``coords`` (likewise y).
    ss_residual : float
        Relative residual of the steady state.
    info : dict
        How it was computed (steps, residual history, seconds, cache hit).
    """

    nu: float
    E: sp.csr_matrix
    A: sp.csr_matrix
    J: sp.csr_matrix
    B: np.ndarray
    C: np.ndarray
    v_ss: np.ndarray
    p_ss: np.ndarray
    coords: np.ndarray
    xinds: np.ndarray
    yinds: np.ndarray
    ss_residual: float
    info: dict = field(default_factory=dict, compare=False)

    @property
    def n(self):
        """Number of velocity unknowns."""
        return self.E.shape[0]

    def pencil(self, **kwargs):
        """Return ``lowrank.pencils.SaddlePointPencil(E, A, J, **kwargs)``."""
        from lowrank.pencils import SaddlePointPencil

        return SaddlePointPencil(self.E, self.A, self.J, **kwargs)


def _save_sparse(arrays, name, M):
    M = sp.csr_matrix(M)
    arrays[f"{name}_data"], arrays[f"{name}_indices"] = M.data, M.indices
    arrays[f"{name}_indptr"], arrays[f"{name}_shape"] = M.indptr, np.array(M.shape)


def _load_sparse(arrays, name):
    return sp.csr_matrix(
        (arrays[f"{name}_data"], arrays[f"{name}_indices"], arrays[f"{name}_indptr"]),
        shape=tuple(arrays[f"{name}_shape"]),
    )


#: Bumped when the cache file changes, so older files are recomputed (2: fem.cache files).
_CACHE_VERSION = 2


def _cache_file(nu, sha1):
    return _cache_dir() / f"cylinderwake_NV5812_{sha1}_nu{nu:.12g}_v{_CACHE_VERSION}.npz"


def _cached_model(nu, target):
    """``build`` for :func:`fem.cache.load`: the ExternalModel of a cache file."""

    def build(z, info):
        info["cached"] = str(target)
        return ExternalModel(
            nu=nu,
            E=_load_sparse(z, "E"),
            A=_load_sparse(z, "A"),
            J=_load_sparse(z, "J"),
            **{k: _readonly(z[k]) for k in ("B", "C", "v_ss", "p_ss", "coords", "xinds", "yinds")},
            ss_residual=info["ss_residual"],
            info=info,
        )

    return build


def _readonly(x):
    x.flags.writeable = False
    return x


def external_model(nu=1e-3, *, path=None, cache=True, tol=1e-12):
    """Return the Oseen linearization of the external model at viscosity ``nu``.

    Parameters
    ----------
    nu : float
        Viscosity; Re = 0.1 / nu with the inflow peak velocity 1 and diameter 0.1
        (``nu = 1e-3`` is the paper's Re = 100, unstable).
    path : path-like, optional
        The ``.mat`` file (default: :func:`data_path`).
    cache : bool
        Read and write the result in the disk cache.
    tol : float
        Relative steady-state residual to reach.

    Returns
    -------
    ExternalModel
    """
    nu = float(nu)
    if not nu > 0:
        raise ValueError(f"viscosity nu must be positive, got {nu}")
    path = data_path() if path is None else Path(path)
    if path is None or not Path(path).is_file():
        raise FileNotFoundError(
            f"{DATA_FILE} not found: put it in ../shared/data or set "
            "WAKECONTROL_EXTERNAL_DATA to its path"
        )
    target = _cache_file(nu, _file_hash(path))
    found = load(target, target.name, build=_cached_model(nu, target)) if cache else None
    if found is not None and found.ss_residual <= tol:  # else recomputed to tol
        logger.info("external model at nu=%g from cache %s", nu, target)
        return found
    start = time.perf_counter()
    model = load_quadratic_model(path)
    load_seconds = time.perf_counter() - start
    state = steady_state(model, nu, tol=tol)
    A = oseen_matrix(model, state.v, nu)
    info = {
        "nu": nu,
        "ss_residual": state.residual,
        "residuals": list(state.residuals),
        "picard_steps": state.picard_steps,
        "newton_steps": state.newton_steps,
        "load_seconds": load_seconds,
        "steady_seconds": state.seconds,
        "data_sha1": model.sha1,
        "cached": None,
    }
    result = ExternalModel(
        nu=nu,
        E=model.M,
        A=A,
        J=model.J,
        B=_readonly(model.B),
        C=_readonly(model.Cv),
        v_ss=_readonly(state.v),
        p_ss=_readonly(state.p),
        coords=_readonly(model.coords),
        xinds=_readonly(model.xinds),
        yinds=_readonly(model.yinds),
        ss_residual=state.residual,
        info=info,
    )
    if cache:
        arrays = {}
        for name in ("E", "A", "J"):
            _save_sparse(arrays, name, getattr(result, name))
        for name in ("B", "C", "v_ss", "p_ss", "coords", "xinds", "yinds"):
            arrays[name] = getattr(result, name)
        save(target, target.name, arrays, info)
    return result


def rightmost_eigenvalues(E, A, J, *, shifts=(0.5, 0.5 + 4j, 0.5 + 8j, 0.5 + 12j), k=8, tol=1e-10):
    r"""Eigenvalues of ``lambda E v = A v + J^T p, J v = 0`` near the given shifts.

    Shift-invert Arnoldi (``scipy.sparse.linalg.eigs``) on
    ``v -> (A - shift E)^{-1} E v`` restricted to ``ker J`` by the bordered solves
    ``[[A - shift E, J^T], [J, 0]] [x; *] = [E v; 0]``, so the infinite eigenvalues of the
    index-2 pencil never appear.  Eigenvalues ``mu`` of that operator give
    ``lambda = shift + 1 / mu``.

    Parameters
    ----------
    E, A : (n, n) sparse matrix
    J : (n_p, n) sparse matrix
    shifts : sequence of complex
        Centres of the searches; put them slightly right of where eigenvalues are
        expected (only those near a shift converge).
    k : int
        Eigenvalues per shift.
    tol : float
        Arnoldi tolerance.

    Returns
    -------
    eigenvalues : ndarray of complex
        Distinct eigenvalues (and conjugates of those found at complex shifts), sorted by
        decreasing real part.
    """
    n, n_p = A.shape[0], J.shape[0]
    found = []
    zero = sp.csr_matrix((n_p, n_p))
    for shift in shifts:
        K = sp.bmat([[A - shift * E, J.T], [J, zero]], format="csc")
        dtype = complex if complex(shift).imag else float
        lu = spla.splu(
            K.astype(dtype),
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.01,
            options={"SymmetricMode": True},
        )

        def matvec(x, lu=lu, dtype=dtype):
            rhs = np.concatenate([E @ x, np.zeros(n_p, dtype=np.result_type(x, dtype))])
            return lu.solve(rhs.astype(dtype))[:n]

        op = spla.LinearOperator((n, n), matvec=matvec, dtype=dtype)
        # A start vector in ker J keeps Arnoldi away from the null space of E Pi.
        start = matvec(np.random.default_rng(0).standard_normal(n))
        mu = spla.eigs(op, k=k, which="LM", tol=tol, v0=start, return_eigenvectors=False)
        lam = shift + 1.0 / mu
        found.extend(lam)
        if complex(shift).imag:
            found.extend(np.conj(lam))
    found = np.array(found)
    unique = []
    for lam in found[np.argsort(-found.real)]:
        if not any(abs(lam - u) <= 1e-7 * max(1.0, abs(u)) for u in unique):
            unique.append(lam)
    return np.array(unique)


def finite_difference_check(model, v, nu, *, h=1e-6, seed=0):
    """Compare the linearization with a central difference of the nonlinear residual.

    Returns ``||(F(v + h w) - F(v - h w)) / (2h) - D w|| / ||D w||`` for a random w,
    where F is the momentum residual and ``D = -oseen_matrix(model, v, nu)``.
    """
    w = np.random.default_rng(seed).standard_normal(model.n)
    p = np.zeros(model.n_p)
    plus, _ = model.residual(v + h * w, p, nu)
    minus, _ = model.residual(v - h * w, p, nu)
    Dw = -(oseen_matrix(model, v, nu) @ w)
    return np.linalg.norm((plus - minus) / (2 * h) - Dw) / np.linalg.norm(Dw)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--nu", type=float, default=1e-3)
    parser.add_argument("--no-cache", action="store_true", help="recompute and overwrite")
    parser.add_argument("--out", default="results/external.json")
    add_threads_argument(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    with limit_threads(args.threads):
        out = {"nu": args.nu}
        t = time.perf_counter()
        model = load_quadratic_model()
        out["load_seconds"] = time.perf_counter() - t
        print(
            f"loaded {DATA_FILE}: n = {model.n}, n_p = {model.n_p} ({out['load_seconds']:.1f} s)"
        )

        # Both residuals are affine in nu: fit nu by least squares (a: d residual / d nu).
        v, p = model.v_ss_nse, model.p_ss_nse
        a = (model.A @ v - model.fv_diff) / FILE_VISCOSITY
        b = model.residual(v, p, 0.0)[0]
        nu_fit = -(a @ b) / (a @ a)
        res = model.relative_residual(v, p, nu_fit)
        out["v_ss_nse"] = {"nu_fit": nu_fit, "rel_residual": res}
        print(
            f"v_ss_nse: best-fit nu = {nu_fit:.12g} (Re = {FILE_VISCOSITY / nu_fit:.6g}), "
            f"relative NSE residual there {res:.2e}"
        )
        v, p = model.v_ss_stokes, model.p_ss_stokes
        a = (model.A @ v - model.fv_diff) / FILE_VISCOSITY
        b = -(model.J.T @ p) - model.fv
        nu_fit = -(a @ b) / (a @ a)
        res = np.linalg.norm(nu_fit * a + b) / np.linalg.norm(model.forcing(nu_fit))
        out["v_ss_stokes"] = {"nu_fit": nu_fit, "rel_stokes_residual": res}
        print(
            f"v_ss_stokes: best-fit nu = {nu_fit:.12g}, relative Stokes residual (no "
            f"convection, no lift terms) there {res:.2e}"
        )

        t = time.perf_counter()
        state = steady_state(model, args.nu)
        out["steady"] = {
            "seconds": time.perf_counter() - t,
            "residuals": list(state.residuals),
            "picard_steps": state.picard_steps,
            "newton_steps": state.newton_steps,
        }
        print(
            f"steady state at nu = {args.nu}: {state.picard_steps} Picard + "
            f"{state.newton_steps} Newton steps, relative residual {state.residual:.2e}, "
            f"{out['steady']['seconds']:.1f} s"
        )
        fd = finite_difference_check(model, state.v, args.nu)
        out["fd_linearization_error"] = fd
        print(f"linearization vs central differences: relative error {fd:.2e}")

        t = time.perf_counter()
        ext = external_model(args.nu, cache=not args.no_cache)
        out["model_seconds"] = time.perf_counter() - t
        t = time.perf_counter()
        lam = rightmost_eigenvalues(ext.E, ext.A, ext.J)
        out["eig_seconds"] = time.perf_counter() - t
        out["rightmost_eigenvalues"] = [[z.real, z.imag] for z in lam[:8]]
        print(f"rightmost eigenvalues ({out['eig_seconds']:.1f} s):")
        for z in lam[:8]:
            print(f"  {z.real:+.6f} {z.imag:+.6f}i")
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(out, indent=2))
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
