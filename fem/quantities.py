r"""Drag, lift and pressure difference of a flow (DFG benchmark quantities).

Forces use the volume formulation of John & Matthies (2001): with a discrete field
``w`` that equals ``e_x`` (drag) or ``e_y`` (lift) on the whole cylinder boundary
(slits included) and vanishes on the other boundaries,

.. math:: F_w = -\big[(\nu\nabla x, \nabla w) + ((x\cdot\nabla) x, w) - (p, \nabla\cdot w)
          \big],

i.e. minus the momentum residual tested with ``w``; on the slits, where the unknowns
are free, this residual equals the Robin traction
:math:`-\varepsilon^{-1}\int_{\Gamma_k} x\cdot w\,ds`.  Coefficients are
``c = 2 F / (U_mean^2 D)``; the pressure difference is ``p(0.15, 0.2) - p(0.25, 0.2)``,
both points being mesh vertices.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from skfem import asm

from . import forms
from .mesh import CENTER, RADIUS

if TYPE_CHECKING:
    from .discretization import WakeDiscretization

__all__ = ["Forces", "ForceFunctional", "forces"]


@dataclass(frozen=True)
class Forces:
    """Drag and lift coefficients and the pressure difference of a flow."""

    c_D: float  # noqa: N815 (the DFG names)
    c_L: float  # noqa: N815
    delta_p: float


def _vertex(model, point):
    d = np.linalg.norm(model.mesh.p - np.asarray(point)[:, None], axis=0)
    k = int(np.argmin(d))
    if d[k] > 1e-12:
        raise RuntimeError(f"point {point} is not a mesh vertex")
    return k


class ForceFunctional:
    """The volume formulation of drag and lift, assembled once per model.

    ``__call__(x, p, h, x_t=None)`` returns ``(c_D, c_L, delta_p)`` of the full P2
    velocity ``x``, the pressure ``p``, the convection vector ``h = ((x . grad) x, w)``
    (all test functions) and, for unsteady flows, the rate ``x_t`` (zero at the
    Dirichlet unknowns).
    """

    def __init__(self, model):
        bu, bp = model.basis_u, model.basis_p
        W = np.zeros((2, bu.N))
        dofs = model._cylinder_dofs
        for c in range(2):
            W[c, dofs[dofs % 2 == c]] = 1.0
        self.W = W
        self.WM = (asm(forms.mass, bu) @ W.T).T
        self.WK = model.params.nu * (asm(forms.viscous, bu) @ W.T).T
        self.WDiv = (asm(forms.divergence, bu, bp) @ W.T).T
        self.scale = 2.0 / (model.params.U_mean**2 * 2 * RADIUS)
        self.points = [
            _vertex(model, (CENTER[0] - RADIUS, CENTER[1])),
            _vertex(model, (CENTER[0] + RADIUS, CENTER[1])),
        ]

    def __call__(self, x, p, h, x_t=None):
        """Return ``(c_D, c_L, delta_p)`` (see the class docstring)."""
        # Without the Robin term: on the inner slit rows the remainder is the slit traction.
        momentum = self.WK @ x + self.W @ h - self.WDiv @ p
        if x_t is not None:
            momentum = momentum + self.WM @ x_t
        c_D, c_L = -self.scale * momentum
        return float(c_D), float(c_L), float(p[self.points[0]] - p[self.points[1]])


def forces(model: WakeDiscretization, v: npt.ArrayLike, p: npt.ArrayLike) -> Forces:
    """Return :class:`Forces` for the inner velocity ``v`` (n_v,) and pressure ``p`` (n_p,).

    Parameters
    ----------
    model : WakeDiscretization
    v : (n_v,) ndarray
    p : (n_p,) ndarray
    """
    x = model.full_velocity(v)
    p = np.asarray(p, dtype=float)
    if p.shape != (model.n_p,):
        raise ValueError(f"pressure has shape {p.shape}, expected ({model.n_p},)")
    return Forces(*ForceFunctional(model)(x, p, model._kernel.matrix(x) @ x))
