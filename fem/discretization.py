r"""The discretized cylinder wake: flow parameters and the Taylor-Hood matrices.

`WakeDiscretization` holds what `fem.cylinder.cylinder_wake` assembles (Taylor-Hood
P2/P1 elements on the quadratic meshes of :mod:`fem.mesh`, Dirichlet unknowns
eliminated, the Robin slit control and the sensor means) and the operations on its
vectors.  The solvers (:mod:`fem.steady`, :mod:`fem.linearize`,
:mod:`fem.quantities`) take it; `fem.cylinder.CylinderWake` adds them as methods.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
from skfem import CellBasis, Mesh

from lowrank._typing import Array, IntArray

from . import mesh as meshes
from ._kernels import ConvectionKernel

__all__ = ["DIAMETER", "FlowParameters", "WakeDiscretization"]

DIAMETER = 2 * meshes.RADIUS


@dataclass(frozen=True)
class FlowParameters:
    """Physical and model parameters of the cylinder wake.

    Parameters
    ----------
    nu : float
        Kinematic viscosity (density 1).
    U_max : float
        Peak velocity of the parabolic inflow (its mean is ``2/3 U_max``).
    eps : float
        Robin parameter of the slit boundary condition.

    The default reproduces Table 1 of the paper: Re = 100 with the peak velocity,
    ``U_max = 1``, ``nu = 1e-3``.  The DFG benchmarks define Re with the mean velocity.
    """

    nu: float = 1e-3
    U_max: float = 1.0
    eps: float = 1e-5

    def __post_init__(self) -> None:
        for name in ("nu", "U_max", "eps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
                raise ValueError(f"{name} must be a real number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value}")
        if self.nu <= 0:
            raise ValueError(f"viscosity nu must be positive, got {self.nu}")
        if self.U_max <= 0:
            raise ValueError(f"inflow peak U_max must be positive, got {self.U_max}")
        if self.eps <= 0:
            raise ValueError(f"Robin parameter eps must be positive, got {self.eps}")

    @classmethod
    def from_reynolds(
        cls,
        Re: float,
        *,
        reference: Literal["peak", "mean"],
        U_max: float = 1.0,
        eps: float = 1e-5,
    ) -> FlowParameters:
        """Return the parameters for Reynolds number ``Re = U D / nu``.

        Parameters
        ----------
        Re : float
            Reynolds number, positive.
        reference : {'peak', 'mean'}
            Reference velocity ``U``: the inflow peak ``U_max`` (the paper's Table 1) or
            the mean ``2/3 U_max`` (the DFG benchmarks).
        U_max : float, optional
        eps : float, optional
        """
        if not (isinstance(Re, int | float | np.floating) and math.isfinite(Re) and Re > 0):
            raise ValueError(f"Reynolds number must be positive and finite, got {Re!r}")
        return cls(nu=_reference_velocity(U_max, reference) * DIAMETER / Re, U_max=U_max, eps=eps)

    @property
    def U_mean(self) -> float:
        """Mean inflow velocity ``2/3 U_max``."""
        return 2.0 * self.U_max / 3.0

    def reynolds(self, *, reference: Literal["peak", "mean"]) -> float:
        """Return ``U D / nu`` with ``U`` the 'peak' or 'mean' inflow velocity."""
        return _reference_velocity(self.U_max, reference) * DIAMETER / self.nu


def _reference_velocity(U_max: float, reference: str) -> float:
    if reference == "peak":
        return U_max
    if reference == "mean":
        return 2.0 * U_max / 3.0
    raise ValueError(f"reference velocity must be 'peak' or 'mean', got {reference!r}")


def _inflow(x: Array, y: Array, U_max: float) -> Array:
    """Parabolic inflow profile ``U_max 4 y (H - y) / H^2`` (x component)."""
    return U_max * 4.0 * y * (meshes.HEIGHT - y) / meshes.HEIGHT**2


@dataclass(frozen=True, eq=False)
class WakeDiscretization:
    """The discretized cylinder wake for one mesh level and parameter set.

    Built by `fem.cylinder.cylinder_wake` (as a `fem.cylinder.CylinderWake`).  Matrices
    act on the inner velocity unknowns (``n_v``) and the pressure unknowns (``n_p``);
    ``*_D`` blocks couple to the eliminated Dirichlet unknowns.

    Attributes
    ----------
    level : int
    params : FlowParameters
    mesh : skfem.MeshTri2
    basis_u, basis_p : skfem.CellBasis
        Vector P2 and P1 bases.
    inner, dirichlet : ndarray of int
        Indices of the inner and Dirichlet velocity unknowns in the full P2 vector.
    lifting : (basis_u.N,) ndarray
        Full vector with the Dirichlet values (inflow) and zeros elsewhere.
    E, K, R : (n_v, n_v) sparse
        Mass, viscous (``(grad v, grad w)``, without ``nu``) and slit boundary mass
        (both slits) matrices on the inner unknowns.
    J : (n_p, n_v) sparse
        Divergence ``(div v, q)``.
    B : (n_v, 2) ndarray
        Slit control ``(1/eps) int g_k . w ds``.
    C : (6, n_v) ndarray
        Sensor means: v_x over strips 1, 2, 3, then v_y (top strip first).
    K_D, J_D : sparse
        Columns of ``K`` and ``J`` at the Dirichlet unknowns.
    coordinates : (2, n_v) ndarray
        Location of each inner velocity unknown.
    component : (n_v,) ndarray of int
        0 for an x velocity, 1 for a y velocity.
    timings : dict
        Seconds spent on mesh and assembly.
    """

    level: int
    params: FlowParameters
    mesh: Mesh
    basis_u: CellBasis
    basis_p: CellBasis
    inner: IntArray
    dirichlet: IntArray
    lifting: Array
    E: sp.csr_matrix
    K: sp.csr_matrix
    R: sp.csr_matrix
    J: sp.csr_matrix
    B: Array
    C: Array
    K_D: sp.csr_matrix
    J_D: sp.csr_matrix
    coordinates: Array
    component: IntArray
    timings: dict[str, float] = field(default_factory=dict)
    # built by cylinder_wake, never optional: keyword-only so that they need no default
    _kernel: ConvectionKernel = field(repr=False, kw_only=True)
    _maps: dict[str, tuple[IntArray, IntArray, IntArray]] = field(repr=False, kw_only=True)
    _cylinder_dofs: IntArray = field(repr=False, kw_only=True)

    @property
    def n_v(self) -> int:
        """Number of inner velocity unknowns (the state dimension)."""
        return self.inner.size

    @property
    def n_p(self) -> int:
        """Number of pressure unknowns."""
        return self.J.shape[0]

    def check_velocity(self, v: npt.ArrayLike, what: str = "velocity") -> Array:
        """Return ``v`` as a float array after checking that it is a finite inner vector."""
        v = np.asarray(v, dtype=float)
        if v.shape != (self.n_v,):
            raise ValueError(
                f"{what} has shape {v.shape}, expected ({self.n_v},) inner velocity "
                f"unknowns of level {self.level}"
            )
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{what} has non-finite entries")
        return v

    def full_velocity(self, v: npt.ArrayLike) -> Array:
        """Return the full P2 vector: inner unknowns ``v`` plus the Dirichlet values."""
        full = self.lifting.copy()
        full[self.inner] = self.check_velocity(v)
        return full

    def convection(
        self, v: npt.ArrayLike, *, newton: bool = False
    ) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """Return the convection blocks for the velocity ``v`` (inner unknowns).

        Returns ``(N, N_D)``: ``N`` (n_v, n_v) is ``((v . grad) w, w')`` on the inner
        unknowns, plus ``((w . grad) v, w')`` if ``newton``; ``N_D`` the columns of the
        first term at the Dirichlet unknowns (for the lifted right-hand side).
        """
        full = self.full_velocity(v)
        data = self._kernel.data(full, picard=True, newton=newton)
        N = sp.csr_matrix(
            (data[self._maps["II"][0]], *self._maps["II"][1:]), shape=(self.n_v, self.n_v)
        )
        if newton:
            data = self._kernel.data(full, picard=True, newton=False)
        N_D = sp.csr_matrix(
            (data[self._maps["ID"][0]], *self._maps["ID"][1:]),
            shape=(self.n_v, self.dirichlet.size),
        )
        return N, N_D

    def norm(self, v: npt.ArrayLike) -> Array:
        """Return the energy norm ``sqrt(v^T E v)`` of inner vectors (columns)."""
        v = np.asarray(v)
        return np.sqrt(np.einsum("i...,i...->...", v, self.E @ v))

    def outputs(self, v: npt.ArrayLike) -> Array:
        """Return the sensor readings ``C v`` of an inner velocity (6,)."""
        return self.C @ self.check_velocity(v)
