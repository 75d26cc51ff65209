"""Disk caches: no code from files, checked content, atomic concurrent writes, clear errors."""

import dataclasses
import logging
import multiprocessing as mp
import os
import pickle
import zipfile
from types import SimpleNamespace

import numpy as np
import pytest

import fem
from benchmarks import scaling, table1
from benchmarks.table1 import PairStore
from fem import cache, steady
from fem import timestepping as ts
from lowrank.results import RiccatiResult
from lowrank.robust import RiccatiPair

DT = 0.005


class _Payload:
    """Unpickling it creates ``marker``: a crafted cache file that runs code."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return os.mkdir, (self.marker,)


def _tamper(path, name, change):
    """Rewrite the npz ``path`` with array ``name`` changed, every other entry kept."""
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    arrays[name] = change(arrays[name])
    with open(path, "wb") as f:
        np.savez(f, **arrays)


# ----------------------------------------------------------------------------- 1: no pickle


def test_a_crafted_pair_file_runs_no_code(tmp_path, caplog):
    store = PairStore(fem.cache_dir() / "table1" / "pairs-crafted")
    store.directory.mkdir(parents=True)
    marker = tmp_path / "code-ran"
    payload = pickle.dumps(_Payload(marker))
    for name in ("pair-4.25.pkl", "pair-4.25.npz"):  # the old and the new file name
        (store.directory / name).write_bytes(payload)
    # an npz whose array is a pickled object: numpy would unpickle it on request
    with open(store.directory / "pair-5.5.npz", "wb") as f:
        np.savez(f, value=np.array([_Payload(marker)], dtype=object))
    with caplog.at_level(logging.WARNING):
        assert store.get(4.25) is None and store.get(5.5) is None
    assert not marker.exists()
    assert not (store.directory / "pair-4.25.npz").exists()  # removed, to be recomputed
    assert str(store.directory / "pair-5.5.npz") in caplog.text


# ----------------------------------------------------------------------------- 2: checked


#: The fields of a row `benchmarks.table1` checks, at possible values.
_FAKE_ROW = {"gamma_mg_inv": 0.2, "actual_margin": 0.5, "rel_err": 1e-3, "guaranteed": True}


def _fake_rows(monkeypatch, delta=0.1, gamma_inv=0.22):
    """Replace the row computation by a counted one; return the call list."""
    calls = []

    def row(model, states, l, **options):
        calls.append(l)
        return {**_FAKE_ROW, "l": l, "delta_hinf": delta, "gamma_inv": gamma_inv}

    monkeypatch.setattr(table1, "table1_row", row)
    return calls


_FAKE_MODEL = SimpleNamespace(level=0, params="fake", n_v=1)


def test_a_tampered_table1_row_is_recomputed(monkeypatch, caplog):
    calls = _fake_rows(monkeypatch)
    row = table1.cached_row(_FAKE_MODEL, 8, table1.OPTIONS, states=object())
    path = table1._row_path(_FAKE_MODEL, 8, table1.OPTIONS)
    text = path.read_bytes()
    assert text.count(b'"delta_hinf": 0.1') == 1
    path.write_bytes(text.replace(b'"delta_hinf": 0.1', b'"delta_hinf": 5.0'))
    with caplog.at_level(logging.WARNING):
        again = table1.cached_row(_FAKE_MODEL, 8, table1.OPTIONS, states=object())
    assert again == row and again["delta_hinf"] == 0.1
    assert calls == [8, 8]
    assert str(path) in caplog.text


def test_a_tampered_mesh_is_regenerated(caplog):
    fresh = fem.cylinder_mesh(0, cache=False)
    fem.cylinder_mesh(0)  # cached
    (path,) = fem.cache_dir().glob("mesh_*level0.npz")
    _tamper(path, "vertices", lambda v: 2 * v)
    with caplog.at_level(logging.WARNING):
        mesh = fem.cylinder_mesh(0)
    np.testing.assert_array_equal(mesh.doflocs, fresh.doflocs)
    assert str(path) in caplog.text


def test_tampered_steady_states_are_recomputed(model, caplog):
    genuine = fem.steady_states(model, picard_steps=2)
    path = steady._cache_path(model, 2, 1e-12)
    _tamper(path, "v_inf", lambda v: 2 * v)
    with caplog.at_level(logging.WARNING):
        again = fem.steady_states(model, picard_steps=2)
    np.testing.assert_array_equal(again.v_inf, genuine.v_inf)
    assert str(path) in caplog.text


# ----------------------------------------------------------------------------- 3: empty env


def test_an_empty_cache_variable_is_an_error(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("WAKECONTROL_CACHE", "")
    with pytest.raises(ValueError, match="WAKECONTROL_CACHE is empty"):
        fem.cache_dir()
    assert not any(tmp_path.iterdir())


# ----------------------------------------------------------------------------- 4: races


_RACE_SIZE = 100_000


def _race(directory, writer, rounds, queue):
    """Write and read one key ``rounds`` times; report bad reads and failed writes."""
    store = PairStore(directory)
    bad, failed = [], []
    for i in range(rounds):
        try:
            store[1.5] = np.full(_RACE_SIZE, 1000.0 * writer + i)
        except Exception as err:  # counted, not hidden
            failed.append(repr(err))
        try:
            value = store[1.5]
            if value.shape != (_RACE_SIZE,) or np.ptp(value) != 0:
                bad.append("mixed value")
        except Exception as err:
            bad.append(repr(err))
    queue.put((writer, bad, failed))


def test_two_processes_writing_one_key_never_see_a_partial_value(tmp_path):
    directory = tmp_path / "pairs"
    PairStore(directory)[1.5] = np.zeros(_RACE_SIZE)
    context = mp.get_context("spawn")
    queue = context.Queue()
    rounds = 60
    workers = [context.Process(target=_race, args=(directory, w, rounds, queue)) for w in (1, 2)]
    for w in workers:
        w.start()
    reports = [queue.get(timeout=300) for _ in workers]
    for w in workers:
        w.join()
    for writer, bad, failed in reports:
        assert bad == [] and failed == [], (writer, len(bad), len(failed), (bad + failed)[:3])
    assert sorted(p.name for p in directory.iterdir()) == [f"pair-{1.5!r}.npz"]


# ----------------------------------------------------------------------------- 5: writable


def _write_beyond_a_file_size_limit(directory, queue):
    """A full disk: the write of a value larger than RLIMIT_FSIZE fails."""
    import resource
    import signal

    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of the signal
    hard = resource.getrlimit(resource.RLIMIT_FSIZE)[1]
    resource.setrlimit(resource.RLIMIT_FSIZE, (2**20, hard))
    try:
        PairStore(directory)[2.0] = np.ones(2**20)  # 8 MB
    except OSError as err:
        queue.put(("error", str(err)))
    else:
        queue.put(("written", None))


def test_a_failed_write_leaves_no_temporary_file(tmp_path):
    directory = tmp_path / "pairs"
    context = mp.get_context("spawn")
    queue = context.Queue()
    child = context.Process(target=_write_beyond_a_file_size_limit, args=(directory, queue))
    child.start()
    status, message = queue.get(timeout=120)
    child.join()
    assert status == "error"
    assert list(directory.iterdir()) == []


@pytest.mark.parametrize("blocked", ["out", "cache"])
def test_table1_checks_its_directories_before_the_work(tmp_path, monkeypatch, capsys, blocked):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    out = tmp_path / "table1.json"
    if blocked == "out":
        out = blocker / "table1.json"
    else:
        monkeypatch.setenv("WAKECONTROL_CACHE", str(blocker / "cache"))
    monkeypatch.setattr(fem, "cylinder_wake", lambda *a, **k: pytest.fail("the work started"))
    with pytest.raises(SystemExit):
        table1.main(["--level", "0", "--ells", "3", "--out", str(out)])
    assert str(blocker) in capsys.readouterr().err


# ----------------------------------------------------------------------------- 6: clear errors


def test_a_garbage_table1_row_is_recomputed(monkeypatch, caplog):
    calls = _fake_rows(monkeypatch)
    path = table1._row_path(_FAKE_MODEL, 3, table1.OPTIONS)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"\x00garbage")
    with caplog.at_level(logging.WARNING):
        row = table1.cached_row(_FAKE_MODEL, 3, table1.OPTIONS, states=object())
    assert row["l"] == 3 and calls == [3]
    assert str(path) in caplog.text


def test_a_garbage_stage_checkpoint_is_dropped(monkeypatch, caplog):
    store = scaling.checkpoints(3, ell=8, tol=1e-10)
    store.directory.mkdir(parents=True)
    for name in ("lqg.pkl", "lqg.npz"):  # the old and the new file name
        (store.directory / name).write_bytes(b"garbage")
    with caplog.at_level(logging.WARNING):
        assert store.get("lqg") is None
    assert "lqg.npz" in caplog.text


def test_a_garbage_mesh_file_is_regenerated(caplog):
    fresh = fem.cylinder_mesh(1, cache=False)
    fem.cylinder_mesh(1)
    (path,) = fem.cache_dir().glob("mesh_*level1.npz")
    path.write_bytes(b"garbage")
    with caplog.at_level(logging.WARNING):
        mesh = fem.cylinder_mesh(1)
    np.testing.assert_array_equal(mesh.t, fresh.t)
    assert str(path) in caplog.text


@pytest.mark.parametrize("damage", ["garbage", "truncated"])
def test_a_bad_checkpoint_names_the_file(model, states, tmp_path, damage):
    path = tmp_path / "run.npz"
    ts.simulate(model, states.v_inf, T=2 * DT, checkpoint=path)
    data = path.read_bytes()
    path.write_bytes(b"garbage" if damage == "garbage" else data[: len(data) // 2])
    with pytest.raises(ValueError, match="checkpoint") as info:
        ts.simulate(model, states.v_inf, T=2 * DT, checkpoint=path)
    assert str(path) in str(info.value) and "allow_pickle" not in str(info.value)
    assert path.exists()  # a path the user chose is not removed


def test_a_bad_checkpoint_in_the_cache_is_discarded(model, states, caplog):
    path = fem.cache_dir() / "run-checkpoint.npz"
    path.write_bytes(b"garbage")
    with caplog.at_level(logging.WARNING):
        run = ts.simulate(model, states.v_inf, T=2 * DT, checkpoint=path)
    assert run.resumed_from == 0 and run.steps == 2
    assert str(path) in caplog.text
    with np.load(path, allow_pickle=False) as data:
        assert "__meta__" in data.files  # rewritten by the run


def _prune(directory, rounds, queue):
    """Write search pairs and prune them to one, as every Table 1 row does at its end."""
    store = PairStore(directory)
    failed = []
    for i in range(rounds):
        for gamma in (2.0, 3.0, 4.0):
            store[gamma] = np.full(1000, float(i))
        try:
            store.retain({np.inf, 2.0})
        except Exception as err:  # counted, not hidden
            failed.append(repr(err))
    queue.put(failed)


def test_two_processes_pruning_one_pair_store_do_not_fail(tmp_path):
    directory = tmp_path / "pairs"
    PairStore(directory)[np.inf] = np.zeros(3)
    context = mp.get_context("spawn")
    queue = context.Queue()
    workers = [context.Process(target=_prune, args=(directory, 100, queue)) for _ in range(2)]
    for w in workers:
        w.start()
    reports = [queue.get(timeout=300) for _ in workers]
    for w in workers:
        w.join()
    assert reports == [[], []]
    assert set(PairStore(directory)) == {np.inf, 2.0}


# ----------------------------------------------------------------------------- the module


def _pair(n=7, seed=0):
    rng = np.random.default_rng(seed)

    def result(trans):
        return RiccatiResult(
            Z=rng.standard_normal((n, 3)),
            K=rng.standard_normal((n, 2)),
            residuals=np.array([1.0, 1e-3, 1e-11]),
            shifts=np.array([-1.0 + 2j, -1.0 - 2j, -3.0]),
            iterations=3,
            factorizations=2,
            seconds=0.25,
            method="radi",
            beta=0.9,
            trans=trans,
            converged=True,
            W=None if trans else rng.standard_normal((n, 2)),
            inner_iterations=(4, 5),
            step_sizes=(1.0, 0.5),
            timings={"solve": 0.1, "shifts": np.float64(0.05)},
        )

    return RiccatiPair(
        gamma=np.inf,
        beta=1.0,
        control=result(True),
        filter=result(False),
        sigma=np.array([3.0, 1.0]),
    )


def _assert_same(a, b):
    assert type(a) is type(b)
    if dataclasses.is_dataclass(a):
        for f in dataclasses.fields(a):
            _assert_same(getattr(a, f.name), getattr(b, f.name))
    elif isinstance(a, np.ndarray | np.generic):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
    elif isinstance(a, tuple | list):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _assert_same(x, y)
    elif isinstance(a, dict):
        assert list(a) == list(b)
        for k in a:
            _assert_same(a[k], b[k])
    else:
        assert a == b


def test_riccati_pairs_round_trip_exactly(tmp_path, caplog):
    store = PairStore(tmp_path / "pairs")
    pair = _pair()
    store[np.inf] = pair
    with caplog.at_level(logging.WARNING):
        _assert_same(store[np.inf], pair)
    assert caplog.text == ""
    assert store[np.inf].rho == pair.rho


def test_the_codec_follows_the_fields_of_a_dataclass(tmp_path):
    @dataclasses.dataclass(frozen=True)
    class Result:
        Z: np.ndarray
        fingerprint: str = ""
        nested: tuple = ()

    value = Result(np.arange(4.0), "sha256:abc", ((1, 2.5), {"a": None}, [True]))
    tree, arrays = cache.encode(value, (Result,))
    _assert_same(cache.decode(tree, arrays, (Result,)), value)

    @dataclasses.dataclass(frozen=True)
    class Result:  # noqa: F811 (the class as changed by a later version)
        Z: np.ndarray
        fingerprint: str = ""
        nested: tuple = ()
        rank: int = 0

    with pytest.raises(ValueError, match="fields"):
        cache.decode(tree, arrays, (Result,))
    with pytest.raises(ValueError, match="not rebuilt"):
        cache.decode(tree, arrays, ())
    with pytest.raises(TypeError, match="cannot store"):
        cache.encode(value, ())
    with pytest.raises(TypeError, match="cannot store"):
        cache.encode({1: "int key"})


def test_a_file_naming_another_class_rebuilds_nothing(tmp_path, monkeypatch):
    """A crafted file with a valid hash: its class names are looked up, never imported."""
    store = PairStore(tmp_path / "pairs")
    path = store._path(4.0)
    tree = {"dataclass": ["system", {"command": "touch /tmp/x"}]}
    cache.save(path, store._file_key(4.0), meta=tree)
    assert store.get(4.0) is None and not path.exists()


def test_a_file_of_another_key_is_not_used(tmp_path, caplog):
    store = PairStore(tmp_path / "pairs")
    store[2.0] = np.arange(3.0)
    store._path(3.0).write_bytes(store._path(2.0).read_bytes())  # a copied file
    with caplog.at_level(logging.WARNING):
        assert store.get(3.0) is None
    assert "pair-3.0" in caplog.text and "written for" in caplog.text
    np.testing.assert_array_equal(store[2.0], np.arange(3.0))


@pytest.mark.parametrize("damage", ["edit", "truncate", "garbage", "npy", "empty"])
def test_a_bad_file_raises_a_clear_error_where_not_removed(tmp_path, damage):
    path = tmp_path / "x.npz"
    cache.save(path, "k", {"a": np.arange(1000.0)}, {"note": "meta"})
    data = path.read_bytes()
    if damage == "edit":
        _tamper(path, "a", lambda a: a + 1)
    elif damage == "truncate":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "garbage":
        path.write_bytes(os.urandom(len(data)))
    elif damage == "npy":
        with open(path, "wb") as f:
            np.save(f, np.arange(3))
    else:
        path.write_bytes(b"")
    with pytest.raises(cache.CacheError, match=str(path)) as info:
        cache.load(path, "k", remove=False)
    assert "allow_pickle" not in str(info.value)
    assert path.exists()
    assert cache.load(path, "k") is None and not path.exists()  # the cache's policy


def test_a_row_whose_verdict_contradicts_its_numbers_is_recomputed(monkeypatch, caplog):
    calls = _fake_rows(monkeypatch)
    path = table1._row_path(_FAKE_MODEL, 5, table1.OPTIONS)
    cache.save(path, path.name, meta={**_FAKE_ROW, "l": 5, "delta_hinf": 5.0, "gamma_inv": 0.22})
    with caplog.at_level(logging.WARNING):
        row = table1.cached_row(_FAKE_MODEL, 5, table1.OPTIONS, states=object())
    assert row["delta_hinf"] == 0.1 and calls == [5]
    assert "contradicts" in caplog.text


def test_store_values_may_be_none_and_clear_removes_the_directory(tmp_path):
    store = cache.Store(tmp_path / "s")
    store["a"] = None
    assert store["a"] is None and "a" in store and len(store) == 1
    store.clear()
    assert not store.directory.exists()
    with pytest.raises(KeyError):
        store["a"]


def test_check_writable_names_the_directory(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    cache.check_writable(tmp_path / "new" / "dir")
    assert (tmp_path / "new" / "dir").is_dir()
    with pytest.raises(OSError, match="cannot write to .*a-file/out: .*choose another"):
        cache.check_writable(blocker / "out")


@pytest.mark.parametrize("name", ["allow_pickle", "file"])
def test_save_refuses_array_names_that_numpy_savez_takes_as_its_own_arguments(tmp_path, name):
    # np.savez(file, *args, allow_pickle=True, **kwds): such an array would be the flag
    # (a file that never loads, removed as damaged) or a duplicate argument
    with pytest.raises(TypeError, match=f"cannot store array '{name}'"):
        cache.save(tmp_path / "x.npz", "k", {name: np.arange(3)})
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("reciprocal", ["gamma_inv", "gamma_mg_inv", "actual_margin"])
def test_a_row_with_an_impossible_number_is_recomputed(monkeypatch, caplog, reciprocal):
    calls = _fake_rows(monkeypatch)
    path = table1._row_path(_FAKE_MODEL, 6, table1.OPTIONS)
    stored = {**_FAKE_ROW, "l": 6, "delta_hinf": 0.1, "gamma_inv": 0.22, reciprocal: 3.0}
    cache.save(path, path.name, meta=stored)
    with caplog.at_level(logging.WARNING):
        row = table1.cached_row(_FAKE_MODEL, 6, table1.OPTIONS, states=object())
    assert row[reciprocal] != 3.0 and calls == [6]
    assert f"{reciprocal} = 3.0 is outside [0, 1]" in caplog.text


def test_an_array_header_declaring_more_than_the_file_holds_is_quarantined(tmp_path, caplog):
    path = tmp_path / "huge.npz"
    cache.save(path, "k", {"x": np.zeros(4)})
    with zipfile.ZipFile(path) as archive:
        members = {info.filename: archive.read(info) for info in archive.infolist()}
    # x's .npy header declares shape (400000000,): 3.2 GB in a file of a few hundred bytes
    assert members["x.npy"].count(b"(4,), }      ") == 1
    members["x.npy"] = members["x.npy"].replace(b"(4,), }      ", b"(400000000,)}")
    with zipfile.ZipFile(path, "w") as archive:  # a valid archive, CRCs recomputed
        for name, data in members.items():
            archive.writestr(name, data)
    with caplog.at_level(logging.WARNING):
        assert cache.load(path, "k") is None
    assert "declares shape (400000000,)" in caplog.text and not path.exists()


def test_a_read_only_cache_directory_is_refused_before_any_work(tmp_path, monkeypatch):
    monkeypatch.setenv("WAKECONTROL_CACHE", str(tmp_path))
    # as a user who may not write there (root may write to a mode-0500 directory)
    monkeypatch.setattr(cache.os, "access", lambda path, mode: False)
    with pytest.raises(PermissionError, match="is not writable .* set WAKECONTROL_CACHE"):
        cache.cache_dir()
