"""One exception hierarchy: every exception of lowrank and fem is a WakecontrolError."""

import importlib
import inspect
import pkgutil

import numpy as np
import pytest

import fem
import lowrank
from lowrank import WakecontrolError, errors

# the builtin base each exception keeps beside WakecontrolError, by import location
OLD_BASES = {
    "lowrank.errors.ConvergenceError": np.linalg.LinAlgError,
    "lowrank.errors.KrylovConvergenceError": np.linalg.LinAlgError,
    "lowrank.errors.UnstableSystemError": ValueError,
    "lowrank.errors.HinfConvergenceError": RuntimeError,
    "lowrank.errors.UncertifiedError": RuntimeError,
    "fem.cache.CacheError": ValueError,
    "fem.steady.NewtonError": RuntimeError,
    "fem.timestepping.BlowUpError": FloatingPointError,
    "fem.timestepping._OverflowError": FloatingPointError,
}


def _package_exceptions():
    """Every exception class defined in a module of lowrank or fem."""
    found = {}
    for package in (lowrank, fem):
        for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
            module = importlib.import_module(info.name)
            for name, obj in vars(module).items():
                if (
                    inspect.isclass(obj)
                    and issubclass(obj, BaseException)
                    and not issubclass(obj, Warning)
                    and obj.__module__ == module.__name__
                ):
                    found[f"{module.__name__}.{name}"] = obj
    return found


def test_every_package_exception_is_a_wakecontrol_error():
    assert errors.WakecontrolError is WakecontrolError
    found = _package_exceptions()
    private = {"lowrank.errors.WakecontrolError", "lowrank.errors._ResultError"}
    assert set(found) == set(OLD_BASES) | private
    for name, cls in found.items():
        assert issubclass(cls, WakecontrolError), name


@pytest.mark.parametrize("name", sorted(OLD_BASES))
def test_each_keeps_its_builtin_base(name):
    module, attr = name.rsplit(".", 1)
    cls = getattr(importlib.import_module(module), attr)
    assert issubclass(cls, OLD_BASES[name]) and issubclass(cls, WakecontrolError)


def test_import_locations_and_catching():
    from fem.cache import CacheError
    from lowrank.errors import ConvergenceError, UnstableSystemError

    assert lowrank.ConvergenceError is ConvergenceError
    assert lowrank.UnstableSystemError is UnstableSystemError
    for name in errors.__all__:  # every lowrank error is importable from lowrank
        assert getattr(lowrank, name) is getattr(errors, name)
    assert fem.NewtonError.__module__ == "fem.steady"
    with pytest.raises(ValueError, match="damaged"):
        raise CacheError("x.npz", "damaged")
    with pytest.raises(WakecontrolError, match="x.npz"):
        raise CacheError("x.npz", "damaged")
    with pytest.raises(np.linalg.LinAlgError):
        raise ConvergenceError("stalled", None)


def _fdm(n0=6):
    from lowrank.gallery import fdm_convection_diffusion

    A, B, C = fdm_convection_diffusion(n0)
    return lowrank.SparsePencil(None, A), B, C


@pytest.mark.parametrize("trans", [True, False])
def test_a_system_without_inputs_or_outputs_is_a_clear_error(trans):
    pencil, B, C = _fdm()
    n = pencil.n
    no_inputs = r"B has shape \(36, 0\), no columns: a system has at least one input"
    no_outputs = r"C has shape \(0, 36\), no rows: .* one output \(a row of C\)"
    for solver in (lowrank.radi, lowrank.newton_adi):
        if solver is lowrank.newton_adi and not trans:
            continue  # Newton-ADI solves the control equation
        with pytest.raises(ValueError, match=no_inputs):
            solver(pencil, np.zeros((n, 0)), C, trans=trans)
        with pytest.raises(ValueError, match=no_outputs):
            solver(pencil, B, np.zeros((0, n)), trans=trans)
    with pytest.raises(ValueError, match=no_inputs):
        lowrank.lradi(pencil, np.zeros((n, 0)), trans=trans)
    with pytest.raises(ValueError, match=no_inputs):
        lowrank.riccati_residual(pencil, np.zeros((n, 1)), np.zeros((n, 0)), C, trans=trans)


def test_a_factor_of_rank_zero_is_still_taken():
    pencil, B, C = _fdm()
    Z = np.zeros((pencil.n, 0))  # X = 0
    constant = np.linalg.norm(B.T @ B)
    assert lowrank.lyapunov_residual(pencil, Z, B, relative=False) == pytest.approx(constant)


def test_a_zero_right_hand_side_is_answered_not_iterated():
    pencil, B, C = _fdm()
    for solve in (
        lambda: lowrank.lradi(pencil, 0 * B),
        lambda: lowrank.newton_adi(pencil, 0 * B, C),
    ):
        with pytest.raises(ValueError, match="the constant term is zero .* X = 0 solves it"):
            solve()
    # a zero B in the control equation leaves its Lyapunov equation in C: solved
    result = lowrank.radi(pencil, 0 * B, C, trans=True)
    assert lowrank.riccati_residual(pencil, result.Z, 0 * B, C, trans=True) < 1e-8
