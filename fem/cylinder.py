r"""The cylinder wake problem: parameters, Taylor-Hood discretization, control and sensors.

Taylor-Hood P2/P1 elements on the quadratic (isoparametric) meshes of :mod:`fem.mesh`.
Dirichlet unknowns (inflow, channel walls, cylinder outside the slits) are eliminated:
the state is the vector of inner velocity unknowns, ordered as scikit-fem numbers the
vector P2 dofs, with the Dirichlet values (the parabolic inflow) added back by
:meth:`CylinderWake.full_velocity`.  On the control slits the Dirichlet control
:math:`v = g_k u_k` is replaced by the Robin term ((15d) of Benner & Heiland)

.. math:: \frac{1}{\varepsilon} \int_{\Gamma_k} (g_k u_k - v)\cdot w\,ds,

so the slit unknowns stay in the state.  Sensors are the exact means of ``v_x`` and
``v_y`` over the three strips of the observation box (top strip first).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
from skfem import (
    Basis,
    ElementTriP1,
    ElementTriP2,
    ElementVector,
    FacetBasis,
    asm,
)

from . import forms
from . import mesh as meshes
from ._kernels import ConvectionKernel
from .discretization import FlowParameters, WakeDiscretization, _inflow
from .linearize import LinearSystem, linearize
from .quantities import Forces, forces
from .steady import SteadyStates, steady_states

__all__ = ["CylinderWake", "cylinder_wake"]

logger = logging.getLogger(__name__)

_INTORDER = 5  # exact for the convection form on affine elements


@dataclass(frozen=True, eq=False)
class CylinderWake(WakeDiscretization):
    """The cylinder wake model: its discretization with the solvers as methods.

    Use :func:`cylinder_wake` to build it; the attributes are those of
    `fem.discretization.WakeDiscretization`.
    """

    def steady_states(self, **options: Any) -> SteadyStates:
        """Return :func:`fem.steady.steady_states` of this model."""
        return steady_states(self, **options)

    def linearize(self, v: npt.ArrayLike) -> LinearSystem:
        """Return :func:`fem.linearize.linearize` of this model about ``v``."""
        return linearize(self, v)

    def forces(self, v: npt.ArrayLike, p: npt.ArrayLike) -> Forces:
        """Return the drag and lift coefficients and the DFG pressure difference.

        See :func:`fem.quantities.forces`.
        """
        return forces(self, v, p)


def cylinder_wake(
    level: int = meshes.DEFAULT_LEVEL, params: FlowParameters | None = None, *, cache: bool = True
) -> CylinderWake:
    """Discretize the cylinder wake on mesh ``level``.

    Parameters
    ----------
    level : int
        Mesh level, one of :data:`fem.mesh.LEVELS` (default: the paper's 19,500).
    params : FlowParameters, optional
        Defaults to ``FlowParameters()`` (Re = 100 by the inflow peak).
    cache : bool, optional
        Use the on-disk mesh cache.

    Returns
    -------
    CylinderWake

    Examples
    --------
    The coarsest mesh, its steady states and the linearization about Newton's state:

    >>> import fem
    >>> model = fem.cylinder_wake(level=0)
    >>> model.n_v, model.n_p
    (4966, 704)
    >>> system = model.linearize(model.steady_states().v_inf)
    >>> system.B.shape, system.C.shape
    ((4966, 2), (6, 4966))
    """
    params = FlowParameters() if params is None else params
    if not isinstance(params, FlowParameters):
        raise ValueError(f"params must be a FlowParameters, got {type(params).__name__}")
    start = time.perf_counter()
    mesh = meshes.cylinder_mesh(level, cache=cache)
    t_mesh = time.perf_counter() - start

    start = time.perf_counter()
    basis_u = Basis(mesh, ElementVector(ElementTriP2()), intorder=_INTORDER)
    basis_s = basis_u.with_element(ElementTriP2())
    basis_p = basis_u.with_element(ElementTriP1())
    b = mesh.boundaries
    wall_facets = np.concatenate([b["inlet"], b["walls"], b["cylinder"]])
    dirichlet = basis_u.get_dofs(wall_facets).all()
    inner = np.setdiff1d(np.arange(basis_u.N), dirichlet)

    lifting = np.zeros(basis_u.N)
    inlet = basis_u.get_dofs(b["inlet"]).all()
    inlet_x = inlet[inlet % 2 == 0]  # x components (dof 2 s + c, see ConvectionKernel)
    loc = basis_u.doflocs[:, inlet_x]
    lifting[inlet_x] = _inflow(loc[0], loc[1], params.U_max)

    E = asm(forms.mass, basis_u).tocsr()
    K = asm(forms.viscous, basis_u).tocsr()
    J = asm(forms.divergence, basis_u, basis_p).tocsr()
    R = sp.csr_matrix((basis_u.N, basis_u.N))
    B = np.zeros((basis_u.N, len(meshes.SLITS)))
    for k, (name, (a0, a1)) in enumerate(meshes.SLITS.items()):
        fb = FacetBasis(mesh, basis_u.elem, facets=b[name], intorder=_INTORDER)
        R = R + asm(forms.boundary_mass, fb)
        B[:, k] = asm(forms.slit_profile(meshes.CENTER, meshes.RADIUS, a0, a1), fb)
    B /= params.eps
    C = np.zeros((2 * len(meshes.SENSOR_STRIPS), basis_u.N))
    for k, (x0, x1, y0, y1) in enumerate(meshes.SENSOR_STRIPS):
        sb = basis_u.with_elements(mesh.subdomains[f"sensor{k + 1}"])
        area = (x1 - x0) * (y1 - y0)
        for c in range(2):
            C[3 * c + k] = asm(forms.component_integral(c), sb) / area

    kernel = ConvectionKernel(basis_u, basis_s)
    maps = {"II": kernel.block_maps(inner, inner), "ID": kernel.block_maps(inner, dirichlet)}
    cyl_facets = np.concatenate([b["cylinder"], b["slit1"], b["slit2"]])
    t_asm = time.perf_counter() - start
    logger.info(
        "cylinder wake level %d: n_v = %d, n_p = %d, mesh %.2f s, assembly %.2f s",
        level,
        inner.size,
        basis_p.N,
        t_mesh,
        t_asm,
    )
    return CylinderWake(
        level=int(level),
        params=params,
        mesh=mesh,
        basis_u=basis_u,
        basis_p=basis_p,
        inner=inner,
        dirichlet=dirichlet,
        lifting=lifting,
        E=E[inner][:, inner].tocsr(),
        K=K[inner][:, inner].tocsr(),
        R=sp.csr_matrix(R)[inner][:, inner].tocsr(),
        J=J[:, inner].tocsr(),
        B=B[inner],
        C=C[:, inner],
        K_D=K[inner][:, dirichlet].tocsr(),
        J_D=J[:, dirichlet].tocsr(),
        coordinates=basis_u.doflocs[:, inner],
        component=inner % 2,
        timings={"mesh": t_mesh, "assembly": t_asm},
        _kernel=kernel,
        _maps=maps,
        _cylinder_dofs=basis_u.get_dofs(cyl_facets).all(),
    )
