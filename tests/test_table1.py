import numpy as np
import pytest

import fem
from benchmarks.table1 import PairStore, markdown
from fem.cache import save


def test_pair_store_roundtrip(tmp_path):
    store = PairStore(tmp_path / "pairs")
    store[np.inf] = {"Z": np.arange(3.0)}
    store[4.25] = "pair"
    assert set(store) == {np.inf, 4.25} and len(store) == 2
    assert np.inf in store and 3.0 not in store
    np.testing.assert_array_equal(PairStore(tmp_path / "pairs")[np.inf]["Z"], np.arange(3.0))
    del store[4.25]
    assert 4.25 not in store


def test_markdown_shows_paper_values():
    row = {
        "l": 8,
        "rel_err": 0.0069,
        "delta_hinf": 0.1,
        "gamma_inv": 0.24,
        "gamma_mg_inv": 0.22,
        "guaranteed": True,
        "closed_loop_stable": True,
        "actual_margin": 0.2,
    }
    table = markdown([row])
    assert "| 8 | 0.007 (0.006) | 0.100 (0.123) | 0.240 (0.240) |" in table


def test_main_reads_cached_rows_in_order_without_workers(model, states, tmp_path, monkeypatch):
    """Cached rows (written here) are read by the parent, in --ells order."""
    import json

    from benchmarks import table1

    fake = {}
    for l in (5, 3):
        row = {
            "l": l,
            "rel_err": float(states.rel_err[l]),
            "delta_hinf": 1.0 / l,
            "gamma_inv": 0.2,
            "gamma_mg_inv": 0.2,
            "guaranteed": False,
            "closed_loop_stable": True,
            "actual_margin": 0.1,
        }
        path = table1._row_path(model, l, table1.OPTIONS)
        save(path, path.name, meta=row)
        fake[l] = row
    out = tmp_path / "table1.json"
    monkeypatch.setattr(table1.cf, "ProcessPoolExecutor", None)  # a cached table needs none
    table1.main(["--level", "0", "--ells", "5", "3", "--workers", "2", "--out", str(out)])
    result = json.loads(out.read_text())
    assert [row["l"] for row in result["rows"]] == [5, 3]
    assert result["rows"] == [fake[5], fake[3]]
    assert {"l=5", "l=3", "total"} <= set(result["timings"])


@pytest.mark.slow
def test_row_at_level_0(model, states):
    """One real row: the guarantee and the margins are consistent, the pairs pruned."""
    from benchmarks import table1

    row = table1.cached_row(model, 8, table1.OPTIONS, states=states)
    assert row["guaranteed"] == (row["delta_hinf"] < row["gamma_inv"])
    # the controller sits at gamma_factor * gamma_MG (> gamma_l) and attains its margin
    assert row["controller_gamma_inv"] == pytest.approx(row["gamma_mg_inv"] / 1.05)
    assert row["controller_gamma_inv"] < row["gamma_inv"]
    assert row["actual_margin"] >= row["controller_gamma_inv"] * (1 - 1e-6)
    assert row["closed_loop_stable"]
    key = table1._cache_key(model, 8, {"riccati_tol": 1e-10, "gamma_rtol": 1e-4})
    store = table1.PairStore(fem.cache_dir() / "table1" / f"pairs-{key}")
    assert len(store) == 3  # LQG, the optimal gamma's pair, the controller's pair
    # from the disk cache; assert_equal counts nan as equal to nan (closed_loop_bound is
    # nan where the stability test's k eigenvalues leave no radius below 1 / (1 + tol))
    np.testing.assert_equal(table1.cached_row(model, 8, table1.OPTIONS), row)


def test_main_takes_the_flow_as_study_does(tmp_path, monkeypatch):
    """--re / --u-max build the model (and so the row's cache key) as benchmarks.study."""
    import json

    from benchmarks import table1

    def no_new_rows(*args, **kwargs):
        raise AssertionError("the cached row of this flow was not found")

    params = fem.FlowParameters.from_reynolds(90.0, reference="peak", U_max=1.5)
    model = fem.cylinder_wake(0, params)
    default = fem.cylinder_wake(0)
    assert table1._row_path(model, 3, table1.OPTIONS) != table1._row_path(
        default, 3, table1.OPTIONS
    )
    row = {"l": 3, "rel_err": 0.1, "delta_hinf": 1.0, "gamma_inv": 0.2, "gamma_mg_inv": 0.2}
    row.update(guaranteed=False, closed_loop_stable=True, actual_margin=0.1)
    path = table1._row_path(model, 3, table1.OPTIONS)
    save(path, path.name, meta=row)
    monkeypatch.setattr(table1, "table1_row", no_new_rows)
    out = tmp_path / "table1.json"
    argv = ["--level", "0", "--ells", "3", "--workers", "1", "--re", "90", "--u-max", "1.5"]
    table1.main([*argv, "--out", str(out)])
    result = json.loads(out.read_text())
    assert result["rows"] == [row]
    assert result["flow"] == {"Re": 90.0, "U_max": 1.5, "nu": params.nu}
    with pytest.raises(SystemExit):
        table1.main(["--re", "-1", "--out", str(out)])


def test_several_levels_in_one_file_and_plot(model, states, tmp_path):
    """Each level's cached rows land in one JSON file; the plot is written."""
    import json

    from benchmarks import table1

    row = {
        "l": 3,
        "rel_err": float(states.rel_err[3]),
        "delta_hinf": 0.5,
        "gamma_inv": 0.2,
        "gamma_mg_inv": 0.2,
        "guaranteed": False,
        "closed_loop_stable": True,
        "actual_margin": 0.1,
    }
    path = table1._row_path(model, 3, table1.OPTIONS)
    save(path, path.name, meta=row)
    out, png = tmp_path / "levels.json", tmp_path / "levels.png"
    argv = ["--level", "0", "0", "--ells", "3", "--workers", "1", "--out", str(out)]
    table1.main([*argv, "--plot", str(png)])
    result = json.loads(out.read_text())
    assert [r["level"] for r in result["levels"]] == [0, 0]
    assert result["levels"][1]["rows"] == [row] and result["options"] == table1.OPTIONS
    assert png.stat().st_size > 0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--level", "-1"], "--level -1: no such mesh level, choose from (0, 1,"),
        (["--level", "0", "99"], "--level 99: no such mesh level"),
        (["--gamma-factor", "inf"], "--gamma-factor takes a finite number larger than 1"),
        (["--gamma-factor", "nan"], "got 'nan'"),
        (["--gamma-factor", "1"], "got '1'"),
        (["--gamma-factor", "-2"], "got '-2'"),
        (["--gamma-factor", "x"], "got 'x'"),
    ],
)
def test_bad_levels_and_gamma_factors_are_usage_errors(argv, message, tmp_path, capsys):
    from benchmarks import table1

    out = tmp_path / "table1.json"
    with pytest.raises(SystemExit) as stop:
        table1.main([*argv, "--out", str(out)])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: ") and message in err
    assert not out.exists()


def test_workers_beyond_the_cores_are_refused(tmp_path, capsys):
    from benchmarks import table1
    from benchmarks._threads import WORKERS_PER_CORE, cores, worker_count

    most = WORKERS_PER_CORE * cores()
    assert worker_count("--workers")(str(most)) == most
    with pytest.raises(SystemExit) as stop:
        table1.main(["--workers", str(most + 1), "--out", str(tmp_path / "table1.json")])
    assert stop.value.code == 2
    assert f"--workers takes at most {most}" in capsys.readouterr().err
