"""One exception hierarchy: every exception of lowrank and fem is a WakecontrolError."""

import importlib
import inspect
import pkgutil

import numpy as np
import pytest

import fem
import lowrank
from lowrank import WakecontrolError, errors

# the builtin base each exception had before WakecontrolError, by import location
OLD_BASES = {
    "lowrank.results.ConvergenceError": np.linalg.LinAlgError,
    "lowrank.linsolve.ConvergenceError": np.linalg.LinAlgError,
    "lowrank.results.UnstableSystemError": ValueError,
    "lowrank.hinf.HinfConvergenceError": RuntimeError,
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
    assert set(found) == set(OLD_BASES) | {"lowrank.errors.WakecontrolError"}
    for name, cls in found.items():
        assert issubclass(cls, WakecontrolError), name


@pytest.mark.parametrize("name", sorted(OLD_BASES))
def test_each_keeps_its_builtin_base(name):
    module, attr = name.rsplit(".", 1)
    cls = getattr(importlib.import_module(module), attr)
    assert issubclass(cls, OLD_BASES[name]) and issubclass(cls, WakecontrolError)


def test_old_import_locations_and_catching():
    from fem.cache import CacheError
    from lowrank.results import ConvergenceError, UnstableSystemError

    assert lowrank.ConvergenceError is ConvergenceError
    assert lowrank.UnstableSystemError is UnstableSystemError
    assert fem.NewtonError.__module__ == "fem.steady"
    with pytest.raises(ValueError, match="damaged"):
        raise CacheError("x.npz", "damaged")
    with pytest.raises(WakecontrolError, match="x.npz"):
        raise CacheError("x.npz", "damaged")
    with pytest.raises(np.linalg.LinAlgError):
        raise ConvergenceError("stalled", None)
