"""Systems saved and loaded (lowrank.io): exact round trips, every refusal, a solve."""

import re
import struct

import numpy as np
import pytest
import scipy.io as sio
import scipy.linalg as sla
import scipy.sparse as sp
from test_residuals import dense_care, lift, reduced, rel_err, saddle_problem

from lowrank import SaddlePointPencil, SparsePencil, load_system, radi, save_system
from lowrank.gallery import mac_stokes
from lowrank.io import System

FORMATS = {"mat": "system.mat", "mtx": "system"}


@pytest.fixture
def stokes():
    E, A, J, B, C = mac_stokes(5, m=2, p=3)
    # entries with full 53-bit mantissas (the MAC stencils are short decimals)
    A = A + sp.diags(np.random.default_rng(0).standard_normal(A.shape[0]) / 3)
    return {"E": E * np.pi, "A": sp.csr_matrix(A), "J": J, "B": B / 7, "C": C}


def _target(tmp_path, fmt):
    return tmp_path / FORMATS[fmt]


def _save(tmp_path, fmt, **matrices):
    return save_system(_target(tmp_path, fmt), format=fmt, **matrices)


def assert_same(system, matrices):
    for name in ("E", "A", "J"):
        M = getattr(system, name)
        if matrices.get(name) is None:
            assert M is None, name
            continue
        assert isinstance(M, sp.csr_matrix) and M.dtype == np.float64, (name, type(M))
        assert M.shape == matrices[name].shape and (M != matrices[name]).nnz == 0, name
    for name in ("B", "C"):
        M = getattr(system, name)
        assert type(M) is np.ndarray and M.dtype == np.float64, (name, type(M))
        np.testing.assert_array_equal(M, matrices[name], err_msg=name)


@pytest.mark.parametrize("fmt", FORMATS)
def test_round_trip_is_exact(tmp_path, fmt, stokes):
    written = _save(tmp_path, fmt, **stokes)
    assert written == _target(tmp_path, fmt)
    system = load_system(written)
    assert_same(system, stokes)
    assert isinstance(system.pencil(), SaddlePointPencil)


@pytest.mark.parametrize("fmt", FORMATS)
def test_round_trip_of_an_ode_system_without_E(tmp_path, fmt, stokes):
    ode = {"A": stokes["A"], "B": stokes["B"], "C": stokes["C"]}
    system = load_system(_save(tmp_path, fmt, **ode))
    assert_same(system, ode)
    pencil = system.pencil(backend="superlu", cache_size=2)
    assert isinstance(pencil, SparsePencil) and pencil.cache_size == 2
    assert (pencil.E != sp.identity(system.n)).nnz == 0


def test_saddle_point_system_without_E_has_the_identity(stokes):
    system = System(A=stokes["A"], J=stokes["J"], B=stokes["B"], C=stokes["C"])
    assert system.E is None
    assert (system.pencil().E != sp.identity(system.n)).nnz == 0
    # CSR matrices of float64 and float64 arrays are kept, not copied
    assert np.shares_memory(system.A.data, stokes["A"].data)
    assert system.B is stokes["B"]


def test_dense_and_integer_input_is_stored_as_float(tmp_path, stokes):
    A = stokes["A"].toarray()
    C = (stokes["C"] > 0).astype(np.int64)
    system = load_system(save_system(tmp_path / "s.mat", A=A, B=sp.csr_matrix(stokes["B"]), C=C))
    assert isinstance(system.A, sp.csr_matrix) and (system.A != stokes["A"]).nnz == 0
    np.testing.assert_array_equal(system.B, stokes["B"])
    assert system.C.dtype == np.float64
    np.testing.assert_array_equal(system.C, C)


def test_matrices_written_by_scipy_directly_load(tmp_path, stokes):
    sio.savemat(tmp_path / "m.mat", {k: v.toarray() if k == "A" else v for k, v in stokes.items()})
    assert_same(load_system(tmp_path / "m.mat"), stokes)
    folder = tmp_path / "d"
    folder.mkdir()
    for name, M in stokes.items():
        sio.mmwrite(folder / f"{name}.mtx", M)  # the symmetric E and A in symmetric storage
    (folder / "README.txt").write_text("not a variable: other file types are not looked at")
    assert_same(load_system(folder), stokes)


def test_saving_over_a_directory_removes_the_old_E_and_J(tmp_path, stokes):
    folder = _save(tmp_path, "mtx", **stokes)
    ode = {"A": stokes["A"], "B": stokes["B"], "C": stokes["C"]}
    save_system(folder, **ode)  # an existing directory: no format needed
    assert sorted(p.name for p in folder.iterdir()) == ["A.mtx", "B.mtx", "C.mtx"]
    assert_same(load_system(folder), ode)


def _refused(match, stokes, **changes):
    with pytest.raises(ValueError, match=match):
        System(**{**stokes, **changes})


def test_transposed_factors_are_refused_with_the_advice(stokes):
    n = stokes["A"].shape[0]
    _refused(
        re.escape(f"C must be (p, n) = (p, {n}), p >= 1; got ({n}, 3) = (n, p): transpose it"),
        stokes,
        C=stokes["C"].T,
    )
    _refused(re.escape(f"got (2, {n}) = (m, n): transpose it"), stokes, B=stokes["B"].T)
    _refused(r"J must be \(n_p, n\).* = \(n, n_p\): transpose it", stokes, J=stokes["J"].T)


def test_square_factors_are_never_taken_for_transposes(stokes):
    n = stokes["A"].shape[0]
    square = np.arange(n * n, dtype=float).reshape(n, n)
    system = System(**{**stokes, "B": square, "C": square})
    np.testing.assert_array_equal(system.C, square)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"A": sp.csr_matrix((4, 5))}, r"A must be square \(n, n\) with n >= 1; got \(4, 5\)"),
        ({"A": sp.csr_matrix((0, 0))}, r"A must be square .*got \(0, 0\)"),
        ({"E": sp.identity(7)}, r"E must be \(n, n\) = \(40, 40\) as A; got \(7, 7\)"),
        ({"J": sp.csr_matrix((40, 40))}, "J has 40 rows, not fewer than n = 40"),
        ({"J": sp.csr_matrix((0, 40))}, "J has no rows: leave J out"),
        ({"J": sp.csr_matrix((3, 39))}, r"J must be \(n_p, n\) = \(n_p, 40\); got \(3, 39\)$"),
        ({"B": np.zeros((40, 0))}, r"B must be \(n, m\) = \(40, m\), m >= 1; got \(40, 0\)$"),
        ({"B": np.zeros((39, 2))}, r"B must be .*got \(39, 2\)$"),
        ({"C": np.zeros((0, 40))}, r"C must be \(p, n\) = \(p, 40\), p >= 1; got \(0, 40\)$"),
        ({"B": np.ones(40)}, r"B must be a 2-D matrix.*B\[:, None\] for one input.*\(40,\)"),
        ({"C": np.ones(40)}, r"C\[None, :\] for one output"),
        ({"A": np.ones((2, 2, 2))}, r"A must be a 2-D matrix.*got shape \(2, 2, 2\)"),
    ],
)
def test_shapes_are_checked(stokes, changes, match):
    assert stokes["A"].shape == (40, 40)
    _refused(match, stokes, **changes)


def test_entries_must_be_real_finite_numbers(stokes):
    complex_A = stokes["A"] * (1 + 1j)
    _refused("A is complex .*complex128.*: the solvers take real systems", stokes, A=complex_A)
    _refused("B must hold real numbers, got dtype <U1", stokes, B=np.full((40, 2), "x"))
    B = stokes["B"].copy()
    B[[3, 5], [1, 0]] = [np.nan, np.inf]
    _refused(r"B has 2 non-finite entries .*the first at \(row, column\) = \(3, 1\)", stokes, B=B)
    J = stokes["J"].tocoo()
    J.data[4] = -np.inf
    first = (int(J.row[4]), int(J.col[4]))
    _refused(
        re.escape(
            f"J has 1 non-finite entries (NaN or inf), the first at (row, column) = {first}"
        ),
        stokes,
        J=J,
    )


@pytest.mark.parametrize("fmt", FORMATS)
def test_load_names_the_file_and_the_bad_variable(tmp_path, fmt, stokes):
    target = _target(tmp_path, fmt)
    if fmt == "mat":
        sio.savemat(target, {**stokes, "C": stokes["C"].T})
    else:
        _save(tmp_path, fmt, **stokes)
        sio.mmwrite(target / "C.mtx", stokes["C"].T)
    with pytest.raises(
        ValueError, match=re.escape(f"{target}: C must be (p, n)") + ".*transpose it"
    ):
        load_system(target)


@pytest.mark.parametrize("fmt", FORMATS)
def test_missing_variables_are_named_with_a_case_hint(tmp_path, fmt, stokes):
    target = _target(tmp_path, fmt)
    _save(tmp_path, fmt, **stokes)
    suffix = ".mtx" if fmt == "mtx" else ""
    if fmt == "mat":
        sio.savemat(target, {k if k != "B" else "b": v for k, v in stokes.items()})
    else:
        (target / "B.mtx").rename(target / "b.mtx")
    with pytest.raises(
        ValueError,
        match=re.escape(
            f"{target} has no B{suffix} (the (n, m) input matrix) (b{suffix} differs from "
            f"B{suffix} in case only); it holds A{suffix}, C{suffix}, E{suffix}, J{suffix}, "
            f"b{suffix}"
        ),
    ):
        load_system(target)


@pytest.mark.parametrize("fmt", FORMATS)
def test_extra_variables_are_refused_unless_allowed(tmp_path, fmt, stokes):
    target = _target(tmp_path, fmt)
    _save(tmp_path, fmt, **stokes)
    if fmt == "mat":
        sio.savemat(target, {**stokes, "nu": np.array([[0.1]]), "e": np.ones((1, 1))})
    else:
        for name in ("nu", "e"):
            sio.mmwrite(target / f"{name}.mtx", np.ones((1, 1)))
    suffix = ".mtx" if fmt == "mtx" else ""
    with pytest.raises(
        ValueError,
        match=re.escape(
            f"{target} holds e{suffix}, nu{suffix} besides the system's E, A, J, B, C "
            f"(e{suffix} differs from E{suffix} in case only); pass allow_extra=True to ignore "
            "them"
        ),
    ):
        load_system(target)
    assert_same(load_system(target, allow_extra=True), stokes)


def test_formats_and_paths_are_checked(tmp_path, stokes):
    with pytest.raises(ValueError, match="format must be 'mat'.* got 'npz'"):
        save_system(tmp_path / "s.npz", format="npz", **stokes)
    with pytest.raises(
        ValueError,
        match=r"cannot tell the format of .*new: name a \.mat file or a "
        "directory, or pass format='mat' or format='mtx'",
    ):
        save_system(tmp_path / "new", **stokes)
    assert not (tmp_path / "new").exists()
    with pytest.raises(FileNotFoundError, match=r"missing\.mat does not exist"):
        load_system(tmp_path / "missing.mat")
    written = save_system(tmp_path / "s.bin", format="mat", **stokes)
    assert written.name == "s.bin"  # no ".mat" appended
    with pytest.raises(ValueError, match="cannot tell the format .*an existing directory of .mtx"):
        load_system(written)
    assert_same(load_system(written, format="mat"), stokes)
    with pytest.raises(NotADirectoryError, match="s.bin is a file, not a directory"):
        save_system(written, format="mtx", **stokes)
    with pytest.raises(IsADirectoryError, match="is a directory, not a MATLAB file"):
        load_system(tmp_path, format="mat")


def test_bad_system_is_refused_before_anything_is_written(tmp_path, stokes):
    with pytest.raises(ValueError, match="transpose it"):
        save_system(tmp_path / "d", format="mtx", **{**stokes, "C": stokes["C"].T})
    assert not (tmp_path / "d").exists()


def test_unreadable_files_are_named(tmp_path):
    junk = tmp_path / "junk.mat"
    junk.write_bytes(b"")
    with pytest.raises(ValueError, match=re.escape(f"{junk} is not a MATLAB .mat file")):
        load_system(junk)
    # a MATLAB 7.3 header: 116 bytes of text, 8 of subsystem offset, version 0x0200, "IM"
    text = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, HDF5 schema 1.00 ."
    hdf5 = tmp_path / "v73.mat"
    hdf5.write_bytes(text.ljust(116) + bytes(8) + b"\x00\x02IM" + bytes(512))
    with pytest.raises(ValueError, match=r"MATLAB 7.3 \(HDF5\) file.*'-v7'"):
        load_system(hdf5)
    folder = tmp_path / "d"
    folder.mkdir()
    for name in ("A", "B", "C"):
        (folder / f"{name}.mtx").write_text("1 2 3\n")
    with pytest.raises(
        ValueError, match=re.escape(f"{folder / 'A.mtx'} is not a readable Matrix")
    ):
        load_system(folder)


@pytest.mark.parametrize("content", [b"A B C\n1 2 3\n", "npz"])
def test_other_files_named_mat_are_refused_naming_the_path(tmp_path, content):
    path = tmp_path / "system.mat"
    if content == "npz":
        np.savez(path.with_suffix(".npz"), A=np.eye(2))
        path.with_suffix(".npz").rename(path)
    else:
        path.write_bytes(content)
    with pytest.raises(ValueError, match=re.escape(f"{path} is not a MATLAB .mat file")):
        load_system(path)


@pytest.mark.parametrize(
    ("header", "match"),
    [
        ("coordinate real general\n2 2 1000000000\n1 1 1.0", "at least 4,000,000,000 bytes"),
        ("coordinate real general\n1000000000 1000000000 1\n1 1 1.0", "than the 1,073,741,824"),
        ("array real general\n1000000000 1000000000\n1.0", "truncated or its header is wrong"),
        ("coordinate pattern general\n2 2 2\n1 1\n2 2", "pattern Matrix Market file: it has no"),
    ],
)
def test_matrix_market_headers_are_checked_before_reading(tmp_path, stokes, header, match):
    folder = _save(tmp_path, "mtx", A=stokes["A"], B=stokes["B"], C=stokes["C"])
    (folder / "A.mtx").write_text(f"%%MatrixMarket matrix {header}\n")
    with pytest.raises(ValueError, match=match):
        load_system(folder)


def test_mat_headers_declaring_more_than_the_file_can_hold_are_refused(tmp_path, stokes):
    path = _save(tmp_path, "mat", A=stokes["A"], B=stokes["B"], C=stokes["C"])
    n, m = stokes["B"].shape
    data = path.read_bytes()
    # B's dimensions subelement (miINT32, 8 bytes): n x m becomes 1e9 x m, 8 GB dense
    dims = struct.pack("<4i", 5, 8, n, m)
    assert data.count(dims) == 1
    path.write_bytes(data.replace(dims, struct.pack("<4i", 5, 8, 10**9, m)))
    with pytest.raises(ValueError, match=r"declares B a double array of shape \(1000000000,"):
        load_system(path)


def test_save_to_an_impossible_place_names_the_path(tmp_path, stokes):
    missing = tmp_path / "no" / "system.mat"
    with pytest.raises(OSError, match=re.escape(f"cannot write {missing}") + ".*does not exist"):
        save_system(missing, A=stokes["A"], B=stokes["B"], C=stokes["C"])


@pytest.mark.parametrize("trans", [False, True])
@pytest.mark.parametrize("fmt", FORMATS)
def test_loaded_index2_problem_solved_by_radi_matches_a_direct_solve(tmp_path, fmt, trans):
    pencil, *_, B, C, _ = saddle_problem(150, 30, unstable=2.6)
    system = load_system(_save(tmp_path, fmt, E=pencil.E, A=pencil.A, J=pencil.J, B=B, C=C))
    loaded = system.pencil()
    assert loaded.fingerprint == pencil.fingerprint
    result = radi(loaded, system.B, system.C, trans=trans, tol=1e-12)
    # direct: the dense Riccati equation on ker J of the loaded matrices
    Theta = sla.null_space(system.J.toarray())
    Ar, Er, Br, Cr = reduced(system.A.toarray(), system.E.toarray(), Theta, system.B, system.C)
    X = lift(Theta, dense_care(Ar, Er, Br, Cr, 1.0, trans))
    assert rel_err(result.Z @ result.Z.T, X) <= 1e-8
