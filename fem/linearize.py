r"""Oseen linearization of the cylinder wake and the linear system (E, A, J, B, C).

About a velocity ``v`` (inner unknowns, Dirichlet values added) the linearized flow is

.. math:: E w' = A(v) w + J^T p + B u, \qquad 0 = J w, \qquad y = C w,

with :math:`A(v) w = -[\nu (\nabla w, \nabla \cdot) + ((x\cdot\nabla) w, \cdot)
+ ((w\cdot\nabla) x, \cdot) + \varepsilon^{-1} R w]` on the inner unknowns
(``x`` the lifted ``v``, ``R`` the slit boundary mass), so the pressure enters as
``+J^T p`` (the index-2 system (9) of Benner & Heiland).  :meth:`LinearSystem.pencil`
hands the system to :mod:`lowrank` as a :class:`lowrank.pencils.SaddlePointPencil`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy.typing as npt
import scipy.sparse as sp

from lowrank._typing import Array, IntArray

if TYPE_CHECKING:
    from lowrank.pencils import SaddlePointPencil

    from .discretization import WakeDiscretization

__all__ = ["LinearSystem", "linearize"]


@dataclass(frozen=True, eq=False)
class LinearSystem:
    """The linearized cylinder wake ``E w' = A w + J^T p + B u, 0 = J w, y = C w``.

    Attributes
    ----------
    E : (n_v, n_v) sparse CSR
        Velocity mass matrix (symmetric positive definite).
    A : (n_v, n_v) sparse CSR
        Linearized Navier-Stokes operator about ``v``.
    J : (n_p, n_v) sparse CSR
        Discrete divergence, full row rank.
    B : (n_v, 2) ndarray
        Slit controls (u_k > 0 blows into the fluid).
    C : (6, n_v) ndarray
        Sensor means (v_x over strips 1-3, then v_y; top strip first).
    v : (n_v,) ndarray
        The linearization point.
    coordinates : (2, n_v) ndarray
        Location of each velocity unknown.
    component : (n_v,) ndarray of int
        0 for x, 1 for y velocity unknowns.
    level : int or None
        Mesh level (None for the FEniCS model of :mod:`fem.fenics`, which has one).
    """

    E: sp.csr_matrix
    A: sp.csr_matrix
    J: sp.csr_matrix
    B: Array
    C: Array
    v: Array
    coordinates: Array
    component: IntArray
    level: int | None

    @property
    def n_v(self) -> int:
        """Number of velocity unknowns."""
        return self.A.shape[0]

    @property
    def n_p(self) -> int:
        """Number of pressure unknowns."""
        return self.J.shape[0]

    def pencil(self, **options: Any) -> SaddlePointPencil:
        """Return the saddle-point pencil ``(E, A, J)`` of :mod:`lowrank`.

        Keyword options go to :class:`lowrank.pencils.SaddlePointPencil`.
        """
        from lowrank.pencils import SaddlePointPencil

        return SaddlePointPencil(self.E, self.A, self.J, **options)


def linearize(model: WakeDiscretization, v: npt.ArrayLike) -> LinearSystem:
    """Return the :class:`LinearSystem` of ``model`` linearized about velocity ``v``.

    Parameters
    ----------
    model : WakeDiscretization
    v : (n_v,) ndarray
        Inner velocity unknowns (e.g. a steady state or a Picard iterate).
    """
    v = model.check_velocity(v)
    prm = model.params
    N, _ = model.convection(v, newton=True)
    A = -(prm.nu * model.K + model.R / prm.eps + N)
    A = sp.csr_matrix(A)
    A.sort_indices()
    return LinearSystem(
        E=model.E,
        A=A,
        J=model.J,
        B=model.B.copy(),
        C=model.C.copy(),
        v=v.copy(),
        coordinates=model.coordinates,
        component=model.component,
        level=model.level,
    )
