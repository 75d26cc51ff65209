"""The Examples sections of the public docstrings run as doctests."""

import doctest
import importlib

import pytest

# every module whose public functions or classes carry an Examples section
MODULES = [
    "lowrank.adi",
    "lowrank.bt",
    "lowrank.hinf",
    "lowrank.lqgbt",
    "lowrank.newton",
    "lowrank.radi",
    "lowrank.robust",
    "lowrank.stability",
    "fem.cylinder",
]


@pytest.mark.parametrize("name", MODULES)
def test_examples(name):
    module = importlib.import_module(name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    tests = [t for t in finder.find(module, name) if t.examples]
    assert tests, f"{name} has no examples"
    runner = doctest.DocTestRunner(optionflags=doctest.NORMALIZE_WHITESPACE)
    for test in tests:
        runner.run(test)
    assert runner.failures == 0, f"{runner.failures} failing examples in {name} (see above)"


def test_every_example_module_is_listed():
    import pkgutil

    import fem
    import lowrank

    found = set()
    for package in (lowrank, fem):
        for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
            module = importlib.import_module(info.name)
            if any(t.examples for t in doctest.DocTestFinder().find(module, info.name)):
                found.add(info.name)
    assert found == set(MODULES)
