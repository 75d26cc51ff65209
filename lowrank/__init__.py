"""Low-rank matrix equations and robust control on the pencil protocol."""

from .adi import lradi
from .bt import balanced_truncation
from .errors import (
    ConvergenceError,
    ConvergenceWarning,
    HinfConvergenceError,
    KrylovConvergenceError,
    UncertifiedError,
    UnstableSystemError,
    WakecontrolError,
)
from .index1 import Index1Pencil
from .io import System, load_system, save_system
from .lqgbt import lqg_balanced_truncation
from .newton import newton_adi
from .pencils import LowRankUpdate, Pencil, SaddlePointPencil, SparsePencil
from .radi import radi, radi_update
from .residuals import factored_norm, gram_norm, lyapunov_residual, riccati_residual
from .results import LyapunovResult, RiccatiResult
from .second_order import SecondOrderPencil
from .shifts import hamiltonian_shift, penzl_shifts, projection_shifts, ritz_values
from .stability import StabilityResult, require_stable

__all__ = [
    "Pencil",
    "SparsePencil",
    "SaddlePointPencil",
    "LowRankUpdate",
    "Index1Pencil",
    "SecondOrderPencil",
    "lradi",
    "balanced_truncation",
    "lqg_balanced_truncation",
    "radi",
    "radi_update",
    "newton_adi",
    "lyapunov_residual",
    "riccati_residual",
    "factored_norm",
    "gram_norm",
    "LyapunovResult",
    "RiccatiResult",
    "ConvergenceError",
    "ConvergenceWarning",
    "HinfConvergenceError",
    "KrylovConvergenceError",
    "UncertifiedError",
    "UnstableSystemError",
    "WakecontrolError",
    "require_stable",
    "StabilityResult",
    "projection_shifts",
    "hamiltonian_shift",
    "penzl_shifts",
    "ritz_values",
    "System",
    "load_system",
    "save_system",
]
