"""The import graphs of lowrank and fem point one way: no module imports, even lazily, one
that imports it."""

import ast
import pathlib

import pytest

import lowrank

ROOT = pathlib.Path(lowrank.__file__).resolve().parent.parent


def _module_name(path):
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path, package):
    """Modules of ``package`` that the file imports anywhere (functions, TYPE_CHECKING)."""
    name = _module_name(path)
    here = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = here.rsplit(".", node.level - 1)[0] if node.level > 1 else here
                base = f"{anchor}.{base}" if base else anchor
            targets = [base] + [f"{base}.{alias.name}" for alias in node.names]
        else:
            continue
        found.update(t for t in targets if t == package or t.startswith(package + "."))
    return found


def _graph(package):
    files = sorted((ROOT / package).rglob("*.py"))
    modules = {_module_name(f) for f in files}
    return {
        _module_name(f): {t for t in _imports(f, package) if t in modules} - {_module_name(f)}
        for f in files
    }


def _cycle(graph):
    """A list of modules forming a cycle, or None (depth-first search, package roots left out)."""
    state = {}

    def visit(node, path):
        state[node] = "open"
        for target in sorted(graph.get(node, ())):
            if "." not in target:  # the package's __init__ re-exports; it is no layer
                continue
            if state.get(target) == "open":
                return path[path.index(target) :] + [target]
            if target not in state:
                found = visit(target, [*path, target])
                if found:
                    return found
        state[node] = "done"
        return None

    for start in sorted(graph):
        if start not in state and "." in start:
            found = visit(start, [start])
            if found:
                return found
    return None


def test_the_checker_finds_a_cycle():
    assert _cycle({"p.a": {"p.b"}, "p.b": {"p.c"}, "p.c": {"p.a"}}) == ["p.a", "p.b", "p.c", "p.a"]
    assert _cycle({"p.a": {"p.b"}, "p.b": set(), "p": {"p.a"}}) is None


def test_lowrank_errors_import_nothing_of_the_package():
    assert not _graph("lowrank")["lowrank.errors"]


@pytest.mark.parametrize("package", ["lowrank", "fem"])
def test_imports_point_one_way(package):
    cycle = _cycle(_graph(package))
    assert cycle is None, " -> ".join(cycle)
