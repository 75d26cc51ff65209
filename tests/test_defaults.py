"""Defaults shared by the library and the benchmark scripts agree."""

import inspect

from benchmarks import dfg_periodic
from fem import timestepping


def _default(function, name):
    return inspect.signature(function).parameters[name].default


def test_dfg_periodic_steps_with_the_simulate_default_scheme():
    assert _default(dfg_periodic.run, "scheme") == _default(timestepping.simulate, "scheme")
