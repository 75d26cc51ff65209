"""Pressure matrices for the PCD and AL Schur-complement preconditioners.

The pressure mass matrix ``Mp``, a pressure Laplacian ``Lp`` and the pressure analogue
``Fp`` of the Oseen operator, on the P1 pressure space (Kay, Loghin, Wathen 2002;
Elman, Silvester, Wathen, section 9.2), as :class:`lowrank.linsolve.Krylov` takes them.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from skfem import BilinearForm, asm
from skfem.helpers import dot, grad

__all__ = ["cylinder_pcd", "pcd_matrices"]


@BilinearForm
def _pressure_mass(p, q, _):
    return p * q


@BilinearForm
def _pressure_laplace(p, q, _):
    return dot(grad(p), grad(q))


@BilinearForm
def _pressure_convection(p, q, w):
    return dot(w["wind"], grad(p)) * q


def pcd_matrices(basis_p, wind, nu, outflow):
    """Return ``(Mp, Lp, Fp)`` for PCD on the P1 pressure space.

    ``Lp`` is the pressure Laplacian and ``Fp = -(nu Lp + N_p(wind))`` the pressure
    analogue of ``A``, both with Dirichlet conditions on the outflow pressure dofs.

    Parameters
    ----------
    basis_p : skfem.CellBasis
        P1 pressure basis sharing the quadrature of ``wind``.
    wind : skfem.DiscreteField
        The linearization velocity at the quadrature points.
    nu : float
    outflow : ndarray of int
        Pressure dofs on the outflow boundary.

    Returns
    -------
    Mp, Lp, Fp : (n_p, n_p) csr_matrix
    """
    Mp = asm(_pressure_mass, basis_p).tocsr()
    L = asm(_pressure_laplace, basis_p)
    Np = asm(_pressure_convection, basis_p, wind=wind)
    inner = np.ones(basis_p.N)
    inner[outflow] = 0
    P, D = sp.diags(inner), sp.diags(1 - inner)
    Lp = (P @ L @ P + D).tocsr()
    Fp = (-(P @ (nu * L + Np) @ P) - nu * D).tocsr()
    return Mp, Lp, Fp


def cylinder_pcd(model, v):
    """Return ``(Mp, Lp, Fp)`` of the cylinder wake linearized about the velocity ``v``.

    Parameters
    ----------
    model : CylinderWake
    v : (n_v,) ndarray
        Inner velocity unknowns (the wind is the full, lifted velocity).
    """
    v = model.check_velocity(v)
    wind = model.basis_u.interpolate(model.full_velocity(v))
    outflow = model.basis_p.get_dofs(model.mesh.boundaries["outlet"]).all()
    return pcd_matrices(model.basis_p, wind, model.params.nu, outflow)
