"""benchmarks.report: the docs' tables of recorded runs are what the recorded JSON gives."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks import report

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def docs(tmp_path):
    """A copy of docs/ to edit."""
    return Path(shutil.copytree(ROOT / "docs", tmp_path / "docs"))


def test_repository_tables_match_their_recorded_files():
    done = subprocess.run(
        [sys.executable, "-m", "benchmarks.report", "--check"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stdout + done.stderr


def test_every_recorded_file_has_a_table():
    pages = "".join(p.read_text() for p in (ROOT / "docs").glob("*.md"))
    for path in report.RECORDED.glob("*.json"):
        assert f"<!-- table: {path.stem} -->" in pages, f"no docs table shows {path.name}"


def test_changed_digit_fails_the_check_without_writing(docs, capsys):
    page = docs / "robust-control.md"
    text = page.read_text()
    row = "| 6 | 0.021 (0.018) | 0.118 (0.168) |"
    assert text.count(row) == 1
    edited = text.replace(row, "| 6 | 0.021 (0.018) | 0.119 (0.168) |")
    page.write_text(edited)
    with pytest.raises(SystemExit) as failed:
        report.main(["--check", "--docs", str(docs)])
    assert failed.value.code == 1
    out = capsys.readouterr().out
    assert "robust-control.md" in out and "table table1_level2 differs" in out, out
    assert "-| 6 | 0.021 (0.018) | 0.119" in out and "+| 6 | 0.021 (0.018) | 0.118" in out, out
    assert "backends.md" not in out and "hinf.md" not in out, out
    assert page.read_text() == edited

    report.main(["--docs", str(docs)])
    assert page.read_text() == text
    report.main(["--check", "--docs", str(docs)])


def test_changed_recorded_value_changes_the_table(docs, tmp_path):
    recorded = Path(shutil.copytree(report.RECORDED, tmp_path / "recorded"))
    path = recorded / "mac_stokes_radi.json"
    result = json.loads(path.read_text())
    result["runs"][1]["cpu_seconds"] = 19.04
    path.write_text(json.dumps(result))
    with pytest.raises(SystemExit) as failed:
        report.main(["--check", "--docs", str(docs), "--recorded", str(recorded)])
    assert failed.value.code == 1
    report.main(["--docs", str(docs), "--recorded", str(recorded)])
    assert (
        "| superlu | superlu | 36 | 180 | 36 | 19.0 | 3.4e-11 |"
        in (docs / "backends.md").read_text()
    )


def test_unknown_table_name_is_an_error_naming_it(docs, capsys):
    page = docs / "hinf.md"
    page.write_text(page.read_text() + "\n<!-- table: hinf_level9 -->\n<!-- end table -->\n")
    with pytest.raises(SystemExit) as failed:
        report.main(["--check", "--docs", str(docs)])
    assert failed.value.code == 2
    err = capsys.readouterr().err
    assert "'hinf_level9'" in err and "hinf_level9.json" in err, err
    assert "hinf_level2" in err, f"the message lists the recorded names: {err}"


@pytest.mark.parametrize(
    "text, message",
    [
        ("<!-- table: table1_level2 -->\n| x |\n", "has no <!-- end table -->"),
        ("| x |\n<!-- end table -->\n", "without a table marker"),
        ("<!-- table: a -->\n<!-- table: b -->\n<!-- end table -->\n", "'a' (line 1) not ended"),
        ("<!-- table:table1_level2-->\n<!-- end table -->\n", "malformed table marker"),
    ],
)
def test_broken_markers_are_errors(text, message):
    with pytest.raises(report.ReportError) as err:
        report.update(text, "page.md")
    assert str(err.value).startswith("page.md:") and message in str(err.value), err.value


def test_file_of_no_known_kind_is_an_error(tmp_path):
    (tmp_path / "other.json").write_text(json.dumps({"values": [1, 2]}))
    with pytest.raises(report.ReportError, match=r"other\.json is no result .*'values'"):
        report.render("other", tmp_path)
    (tmp_path / "short.json").write_text(json.dumps({"cases": [{"case": "x"}], "settings": {}}))
    with pytest.raises(report.ReportError, match=r"short\.json lacks 'n' that hinf_table"):
        report.render("short", tmp_path)


def test_failed_backend_run_is_a_row():
    result = {
        "cells": 10,
        "runs": [
            {"backend": "krylov", "error": "ConvergenceError: 1000 steps", "cpu_seconds": 3.0}
        ],
    }
    assert report.mac_table(result).splitlines()[-1] == (
        "| krylov | failed: ConvergenceError: 1000 steps | | | | 3.0 | |"
    )


def test_table1_norm_bars_do_not_split_cells():
    header = report.render("table1_level2").splitlines()[0]
    assert "‖Delta_l‖" in header
    assert header.count("|") == 9, header
