"""Parameter studies (benchmarks.study): the table a rerun extends, failures, dask."""

import csv
import json
import math
import os

import pytest

from benchmarks import study
from benchmarks.study import Task, run_study

TASKS = [Task("steady", 0, 3, 100), Task("steady", 0, 5, 80)]


def results(rows):
    """Rows by key, without the entries that say how and when they were computed."""
    return {row["key"]: {k: v for k, v in row.items() if k not in study.META} for row in rows}


def assert_same_table(rows, expected):
    got, want = results(rows), results(expected)
    assert got.keys() == want.keys()
    for key, row in want.items():
        assert got[key].keys() == row.keys(), key
        for name, value in row.items():
            if isinstance(value, float):
                assert math.isclose(got[key][name], value, rel_tol=1e-12, abs_tol=1e-12), name
            else:
                assert got[key][name] == value, name


@pytest.fixture
def counted(monkeypatch):
    """Count the steady computations run in this process."""
    calls = []
    steady = study._KINDS["steady"]

    def counting(task):
        calls.append(task)
        return steady(task)

    monkeypatch.setitem(study._KINDS, "steady", counting)
    return calls


def test_task_validation():
    assert Task("steady", 0, 3, 100) == Task("steady", 0, 3, 100.0)
    assert Task("steady", 0, 3, 100).key == "steady/level=0/l=3/Re=100"
    with pytest.raises(ValueError, match="kind"):
        Task("unsteady", 0, 3, 100)
    with pytest.raises(ValueError, match="mesh level"):
        Task("steady", 99, 3, 100)
    with pytest.raises(ValueError, match="l must be"):
        Task("steady", 0, -1, 100)
    with pytest.raises(ValueError, match="Re must be"):
        Task("steady", 0, 3, float("nan"))


def test_serial_table_is_extended_not_recomputed(tmp_path, counted, states):
    table = tmp_path / "study.json"
    first = run_study(TASKS + TASKS[:1], table=table)  # a duplicate is run once
    assert len(counted) == 2 and first.computed == [t.key for t in TASKS]
    rows = json.loads(table.read_text())["rows"]
    assert [row["status"] for row in rows] == ["ok", "ok"]
    with table.with_suffix(".csv").open() as stream:
        assert [row["key"] for row in csv.DictReader(stream)] == [t.key for t in TASKS]
    # the default model is Re = 100 by the inflow peak: conftest's states are the oracle
    assert rows[0]["nu"] == 1e-3
    assert rows[0]["rel_err"] == pytest.approx(states.rel_err[3], rel=1e-9)
    assert rows[1]["nu"] == pytest.approx(1.25e-3, rel=1e-14)
    assert rows[1]["rel_err"] < states.rel_err[5]  # Picard converges faster at lower Re
    assert all(row["newton_residual"] < 1e-10 for row in rows)

    new = Task("steady", 0, 4, 100)
    second = run_study([*TASKS, new], table=table)
    assert len(counted) == 3 and counted[-1] == new
    assert second.computed == [new.key] and second.skipped == [t.key for t in TASKS]
    rerun = json.loads(table.read_text())["rows"]
    assert rerun[:2] == rows  # untouched, timestamps included
    assert rerun[2]["key"] == new.key


def test_failed_task_is_recorded_and_retried(tmp_path, monkeypatch):
    table = tmp_path / "study.json"
    steady = study._KINDS["steady"]

    def fails_for_l4(task):
        if task.l == 4:
            raise RuntimeError("injected failure")
        return steady(task)

    monkeypatch.setitem(study._KINDS, "steady", fails_for_l4)
    tasks = [Task("steady", 0, 4, 100), TASKS[0]]
    result = run_study(tasks, table=table)
    assert result.failed == [tasks[0].key]
    rows = {row["key"]: row for row in result.rows}
    assert rows[tasks[0].key]["error"] == "RuntimeError: injected failure"
    assert rows[TASKS[0].key]["status"] == "ok"

    monkeypatch.setitem(study._KINDS, "steady", steady)
    retry = run_study(tasks, table=table)
    assert retry.computed == [tasks[0].key] and not retry.failed
    assert [row["status"] for row in retry.rows] == ["ok", "ok"]


def test_dask_local_cluster_gives_the_serial_table(tmp_path):
    distributed = pytest.importorskip("distributed")
    serial = run_study(TASKS, table=tmp_path / "serial.json")
    with (
        distributed.LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        result = run_study(
            TASKS, executor=client.get_executor(pure=False), table=tmp_path / "dask.json"
        )
    assert not result.failed
    assert_same_table(result.rows, serial.rows)
    assert_same_table(study.read_table(tmp_path / "dask.json"), serial.rows)
    for row in result.rows:
        assert not row["worker"].endswith(f":{os.getpid()}")  # ran in a worker process
        assert row["cache"] == os.environ["WAKECONTROL_CACHE"]  # the session's cache


def test_a_truncated_table_is_named_before_any_work(tmp_path, counted, capsys):
    table = tmp_path / "study.json"
    text = '{"rows": [{"key": "steady/level=0/l=3/Re=100", "status": "o'
    table.write_text(text)
    message = f"{table} is not valid JSON (truncated?)"
    with pytest.raises(ValueError, match=r"not valid JSON \(truncated\?\).*delete it"):
        study.read_table(table)
    with pytest.raises(SystemExit) as stop:
        study.main(["--ells", "3", "--out", str(table)])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "choose another table (--out)" in err
    assert counted == [] and table.read_text() == text


def test_threads_beyond_the_cores_only_for_a_scheduler(tmp_path, monkeypatch, capsys):
    distributed = pytest.importorskip("distributed")
    from benchmarks._threads import cores

    many = str(cores() + 1)
    with pytest.raises(SystemExit) as stop:
        study.main(["--threads", many, "--out", str(tmp_path / "study.json")])
    assert stop.value.code == 2
    assert (
        f"--threads takes at most {cores()} (the cores of this machine" in capsys.readouterr().err
    )

    class Client:  # a scheduler whose workers run elsewhere, never contacted
        def __init__(self, address):
            self.address = address

        def get_executor(self, pure):
            return None

        def close(self):
            pass

    runs = []

    def run_study(tasks, *, executor, table, threads):
        runs.append(threads)
        return study.StudyResult(rows=[], computed=[], failed=[], skipped=[], seconds=0.0)

    monkeypatch.setattr(distributed, "Client", Client)
    monkeypatch.setattr(study, "run_study", run_study)
    argv = ["--threads", many, "--scheduler", "tcp://head:8786"]
    study.main([*argv, "--out", str(tmp_path / "study.json")])
    assert runs == [int(many)]


@pytest.mark.parametrize("option", ["--workers", "--dask-local"])
def test_worker_processes_are_bounded_by_the_cores(option, tmp_path, capsys):
    from benchmarks._threads import WORKERS_PER_CORE, cores

    most = WORKERS_PER_CORE * cores()
    with pytest.raises(SystemExit) as stop:
        study.main([option, str(most + 1), "--out", str(tmp_path / "study.json")])
    assert stop.value.code == 2
    assert f"{option} takes at most {most} ({WORKERS_PER_CORE} per core" in capsys.readouterr().err
    assert not (tmp_path / "study.json").exists()
