"""Low-rank matrix equations and robust control on the pencil protocol.

The public API, grouped as ``__all__`` is: errors; pencils (`Pencil` protocol, sparse,
saddle point, index 1, second order, low-rank update) and their linear solvers; spectra
(`stability`, `rightmost_eigenvalues`); matrix equations (`lradi`, `radi`,
`newton_adi`, shifts, residuals and their results); systems (`DescriptorSystem`,
`SystemSum`, `hinf_norm`, matrix I/O); control (Riccati pairs, gamma, controllers,
closed loops, balanced truncation).  Test problems from the literature are in
`lowrank.gallery`.  The modules' import graph has no cycle (``tests/test_imports.py``).
"""

from .adi import lradi
from .bt import BTResult, balanced_truncation
from .eigs import EigenResult, rightmost_eigenvalues
from .errors import (
    ConvergenceError,
    ConvergenceWarning,
    HinfConvergenceError,
    KrylovConvergenceError,
    UncertifiedError,
    UnstableSystemError,
    WakecontrolError,
)
from .hinf import DenseHinfResult, HinfResult, dense_hinf_norm, hinf_norm
from .index1 import Index1Pencil
from .io import System, load_system, save_system
from .linsolve import Krylov, available_backends
from .lqgbt import LQGBTResult, coprime_factor_error, lqg_balanced_truncation
from .newton import bernoulli_feedback, newton_adi
from .pencils import LowRankUpdate, Pencil, SaddlePointPencil, SparsePencil
from .radi import radi, radi_update
from .residuals import factored_norm, gram_norm, lyapunov_residual, riccati_residual
from .results import LyapunovResult, RiccatiResult
from .robust import (
    GammaResult,
    RiccatiPair,
    RobustController,
    central_controller,
    closed_loop_stability,
    coprime_factors,
    coprime_perturbation,
    optimal_gamma,
    riccati_pair,
    robust_controller,
    robustness_margin,
)
from .second_order import SecondOrderPencil
from .shifts import hamiltonian_shift, penzl_shifts, projection_shifts, ritz_values
from .stability import StabilityResult, require_stable, stability
from .transfer import DenseSystem, DescriptorSystem, SystemSum

__all__ = [
    # errors
    "ConvergenceError",
    "ConvergenceWarning",
    "HinfConvergenceError",
    "KrylovConvergenceError",
    "UncertifiedError",
    "UnstableSystemError",
    "WakecontrolError",
    # pencils and their solvers
    "Pencil",
    "SparsePencil",
    "SaddlePointPencil",
    "LowRankUpdate",
    "Index1Pencil",
    "SecondOrderPencil",
    "Krylov",
    "available_backends",
    # spectra
    "stability",
    "require_stable",
    "StabilityResult",
    "rightmost_eigenvalues",
    "EigenResult",
    # matrix equations
    "lradi",
    "radi",
    "radi_update",
    "newton_adi",
    "bernoulli_feedback",
    "LyapunovResult",
    "RiccatiResult",
    "lyapunov_residual",
    "riccati_residual",
    "factored_norm",
    "gram_norm",
    "projection_shifts",
    "hamiltonian_shift",
    "penzl_shifts",
    "ritz_values",
    # systems
    "DescriptorSystem",
    "DenseSystem",
    "SystemSum",
    "hinf_norm",
    "dense_hinf_norm",
    "HinfResult",
    "DenseHinfResult",
    "System",
    "load_system",
    "save_system",
    # control
    "riccati_pair",
    "RiccatiPair",
    "optimal_gamma",
    "GammaResult",
    "robust_controller",
    "RobustController",
    "central_controller",
    "coprime_factors",
    "coprime_perturbation",
    "closed_loop_stability",
    "robustness_margin",
    "balanced_truncation",
    "BTResult",
    "lqg_balanced_truncation",
    "LQGBTResult",
    "coprime_factor_error",
]
