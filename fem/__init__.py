"""The cylinder wake flow model: Taylor-Hood P2/P1 finite elements with scikit-fem.

Typical use::

    import fem
    model = fem.cylinder_wake(level=fem.DEFAULT_LEVEL)   # Re = 100 (inflow peak)
    states = model.steady_states()                       # Stokes, Picard v_l, v_inf
    system = model.linearize(states.v_inf)               # E, A, J, B, C
    pencil = system.pencil()                             # for lowrank solvers

``fem.fenics_wake(nu)`` is the authors' FEniCS model of the same flow with the same
interface (``steady_states``, ``linearize``, ``pencil``).
"""

from .cylinder import CylinderWake, cylinder_wake
from .discretization import FlowParameters, WakeDiscretization
from .fenics import FenicsWake, fenics_wake
from .linearize import LinearSystem, linearize
from .mesh import DEFAULT_LEVEL, LEVELS, cache_dir, cylinder_mesh
from .periodic import periodic_quantities
from .quantities import Forces, forces
from .steady import NewtonError, SteadyStates, steady_states

__all__ = [
    "CylinderWake",
    "FlowParameters",
    "WakeDiscretization",
    "cylinder_wake",
    "FenicsWake",
    "fenics_wake",
    "LinearSystem",
    "linearize",
    "DEFAULT_LEVEL",
    "LEVELS",
    "cache_dir",
    "cylinder_mesh",
    "periodic_quantities",
    "Forces",
    "forces",
    "NewtonError",
    "SteadyStates",
    "steady_states",
]
