"""The README and docs/: short, current, linked, and in step with CI and the scripts."""

import argparse
import importlib
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
PAGES = sorted(DOCS.glob("*.md"))
SCRIPTS = [
    "table1",
    "figure2",
    "scaling",
    "study",
    "riccati",
    "hinf",
    "linsolve",
    "peers",
    "picard",
    "dfg",
    "dfg_periodic",
    "external",
    "mac",
    "report",
]

#: Lab-notebook references and machine paths that a user's document must not contain.
FORBIDDEN = {
    "a session number": re.compile(r"\bsessions? \d", re.IGNORECASE),
    "an issue number": re.compile(r"\bissues? #?\d", re.IGNORECASE),
    "a ../shared path": re.compile(re.escape("../shared")),
    "an internal notes file": re.compile(r"\b(DESIGN|FINDINGS|STYLE)\.md\b"),
    "an absolute machine path": re.compile(r"(?<![\w.~])/(work|tmp|home|root|Users|mnt)/"),
}


def _code_blocks(text, language):
    return re.findall(rf"^```{language}\n(.*?)^```", text, flags=re.MULTILINE | re.DOTALL)


def test_readme_is_short():
    lines = README.read_text().count("\n")
    assert lines <= 160, f"README.md has {lines} lines; move detail to docs/"


@pytest.mark.parametrize("path", [README, *PAGES], ids=lambda p: p.name)
def test_no_history_or_machine_references(path):
    text = path.read_text()
    for what, pattern in FORBIDDEN.items():
        hits = [m.group(0) for m in pattern.finditer(text)]
        assert not hits, f"{path.name} contains {what}: {hits}"


def test_docs_pages_exist():
    assert PAGES, "docs/ has no pages"


@pytest.mark.parametrize("path", [README, *PAGES], ids=lambda p: p.name)
def test_relative_links_resolve(path):
    links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", path.read_text())
    local = [link for link in links if not re.match(r"[a-z]+://", link)]
    missing = [link for link in local if not (path.parent / link).exists()]
    assert not missing, f"{path.name} links to missing files: {missing}"


def test_readme_links_every_docs_page():
    linked = set(re.findall(r"\]\(docs/([^)#]+)", README.read_text()))
    unlinked = [p.name for p in PAGES if p.name not in linked]
    assert not unlinked, f"README.md does not link docs pages {unlinked}"


def test_readme_test_command_is_the_ci_command():
    ci = [
        line
        for line in (ROOT / ".ci" / "run").read_text().splitlines()
        if "pytest" in line and not line.startswith("#")
    ]
    readme = [
        line
        for block in _code_blocks(README.read_text(), "bash")
        for line in block.splitlines()
        if "pytest" in line
    ]
    assert len(ci) == 1, f".ci/run has {len(ci)} pytest commands: {ci}"
    assert ci == readme, f"README test command {readme} differs from .ci/run's {ci}"


class _ParsedError(Exception):
    def __init__(self, parser):
        super().__init__()
        self.parser = parser


@pytest.mark.parametrize("name", SCRIPTS)
def test_every_cli_option_has_help(name, monkeypatch):
    def capture(self, args=None, namespace=None):
        raise _ParsedError(self)

    module = importlib.import_module(f"benchmarks.{name}")
    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", capture)
    with pytest.raises(_ParsedError) as parsed:
        module.main([])
    silent = [
        action.option_strings[-1]
        for action in parsed.value.parser._actions
        if action.option_strings and not action.help
    ]
    assert not silent, f"benchmarks.{name}: options without --help text: {silent}"


@pytest.mark.slow
def test_readme_api_tour_runs(tmp_path):
    blocks = _code_blocks(README.read_text(), "python")
    assert len(blocks) == 1, f"README.md has {len(blocks)} python blocks, expected the tour"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    done = subprocess.run(
        [sys.executable, "-W", "error", "-c", blocks[0]],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    lines = done.stdout.splitlines()
    assert len(lines) == 4, done.stdout
    order, stable = lines[1].split()
    assert int(order) > 0 and stable == "True", lines[1]
    delta, gamma_inv = map(float, lines[2].split())
    assert delta < gamma_inv, f"||Delta|| = {delta} not below 1/gamma = {gamma_inv}"
    margin, deviation = map(float, lines[3].split())
    assert margin >= 0.99 * gamma_inv and deviation < 1e-5, lines[3]
