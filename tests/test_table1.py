import numpy as np

from benchmarks.table1 import PairStore, markdown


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
    assert "| 8 | 0.007 (0.006) | 0.100 (0.123) | 0.240 (0.24) |" in table


def test_main_collects_rows_from_workers_in_order(model, states, tmp_path):
    """Cached rows (written here) come back through two worker processes, in --ells order."""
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
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(row))
        fake[l] = row
    out = tmp_path / "table1.json"
    table1.main(["--level", "0", "--ells", "5", "3", "--workers", "2", "--out", str(out)])
    result = json.loads(out.read_text())
    assert [row["l"] for row in result["rows"]] == [5, 3]
    assert result["rows"] == [fake[5], fake[3]]
    assert {"l=5", "l=3", "total"} <= set(result["timings"])
