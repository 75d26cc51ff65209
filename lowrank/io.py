r"""Systems ``E x' = A x (+ J^T p) + B u, (0 = J x), y = C x`` in files and out.

Two formats hold the five matrices under the names ``E``, ``A``, ``J``, ``B``, ``C``:

- a MATLAB ``.mat`` file (``scipy.io.savemat`` / ``loadmat``; versions 4 to 7.2, not the
  HDF5-based 7.3: ``save(file, 'E', 'A', 'J', 'B', 'C', '-v7')`` in MATLAB);
- a directory of Matrix Market files ``E.mtx``, ``A.mtx``, ``J.mtx``, ``B.mtx``,
  ``C.mtx`` (``scipy.io.mmwrite`` / ``mmread``), text that any language reads.

``A``, ``B`` and ``C`` are required; ``E`` may be absent (the identity) and ``J`` too (an
ODE-type system, no constraint).  `load_system` refuses a file with other variables
(other ``.mtx`` files in a directory; files of other types there are not looked at)
unless ``allow_extra=True``: a misspelt name such as ``b`` for ``B`` would otherwise
drop a matrix without a word.

Both directions check the system the same way (`System`): ``A`` square ``(n, n)``,
``E`` ``(n, n)``, ``J`` ``(n_p, n)`` with ``1 <= n_p < n``, ``B`` ``(n, m)``, ``C``
``(p, n)``, at least one input and one output, real and finite entries.  A transposed
``B``, ``C`` or ``J`` is refused with the advice to transpose it, never transposed
silently: for ``n = m`` the guess would be wrong.  ``E``, ``A`` and ``J`` come back as
CSR matrices (stored sparse, or dense in a ``.mat`` file), ``B`` and ``C`` as dense
arrays (the solvers take dense factors), all of float64.

Before any matrix is read, the sizes its file declares (the Matrix Market header,
``scipy.io.whosmat`` for a ``.mat`` file) are checked against the file's size: a
damaged or edited header would otherwise make the reader allocate gigabytes for a file
of a few bytes.  A Matrix Market file must hold the text of the entries it declares,
and no file may declare more than `LOADED_PER_BYTE` bytes of loaded matrices per byte
of its own, or `LOADED_ANY` bytes at any size.  A Matrix Market ``pattern`` file
(positions without values) is refused: it would load as a matrix of ones.
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import scipy.io as sio
import scipy.sparse as sp
from scipy.io.matlab import MatReadError

from ._typing import Array, SparseMatrix
from .pencils import SaddlePointPencil, SparsePencil

__all__ = ["System", "load_system", "save_system"]

#: The variables of a system file and what each holds, in the order of the equations.
VARIABLES = {
    "E": "the (n, n) mass matrix",
    "A": "the (n, n) system matrix",
    "J": "the (n_p, n) constraint matrix",
    "B": "the (n, m) input matrix",
    "C": "the (p, n) output matrix",
}
REQUIRED = ("A", "B", "C")

#: Bytes of loaded matrices a file may declare per byte it holds: 8 bytes a value at
#: deflate's largest ratio, 1032 to 1 (a compressed ``.mat`` file may be all zeros).
LOADED_PER_BYTE = 8 * 1032
#: Bytes of loaded matrices any file may declare, however small (a sparse ``B`` or ``C``
#: of few entries is loaded dense).
LOADED_ANY = 2**30

Format = Literal["mat", "mtx"]


def _check_entries(name: str, M: np.ndarray | sp.csr_matrix) -> None:
    """Refuse complex, non-numeric and non-finite entries of the variable ``name``."""
    values = M.data if sp.issparse(M) else M
    if values.dtype.kind == "c":
        raise ValueError(
            f"{name} is complex (dtype {values.dtype}): the solvers take real systems; "
            "write a complex system as a real one of twice the size"
        )
    if values.dtype.kind not in "biuf":
        raise ValueError(
            f"{name} must hold real numbers, got dtype {values.dtype} (a MATLAB struct, "
            "cell or char array?)"
        )
    bad = ~np.isfinite(values)
    if bad.any():
        if sp.issparse(M):
            k = int(np.flatnonzero(bad)[0])
            first = (int(np.searchsorted(M.indptr, k, side="right")) - 1, int(M.indices[k]))
        else:
            first = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(
            f"{name} has {int(bad.sum())} non-finite entries (NaN or inf), the first at "
            f"(row, column) = {first} (counted from 0)"
        )


def _two_dimensional(name: str, M: object) -> np.ndarray | sp.csr_matrix:
    """Return M as a 2-D ndarray or CSR matrix (M itself if it is one) with checked entries."""
    M = sp.csr_matrix(M) if sp.issparse(M) else np.asarray(M)
    if M.ndim != 2:
        one = {"B": " (B[:, None] for one input)", "C": " (C[None, :] for one output)"}
        raise ValueError(
            f"{name} must be a 2-D matrix, {VARIABLES[name]}{one.get(name, '')}; got shape "
            f"{M.shape}"
        )
    _check_entries(name, M)
    return M


def _shape_error(
    name: str, found: tuple[int, ...], expected: str, swapped: str | None = None
) -> ValueError:
    """The error for ``name`` of shape ``found``; ``swapped``: found is its transpose."""
    message = f"{name} must be {expected}; got {found}"
    if swapped:
        message += f" = {swapped}: transpose it"
    return ValueError(message)


@dataclass(frozen=True, eq=False, kw_only=True)
class System:
    """The matrices of ``E x' = A x (+ J^T p) + B u, (0 = J x), y = C x``, checked.

    Construction checks shapes and entries (see the module docstring) and converts:
    sparse or dense ``E``, ``A``, ``J`` become CSR matrices, ``B`` and ``C`` dense
    arrays (a sparse one is densified), all of float64.  Matrices already of that kind
    are not copied.

    Parameters
    ----------
    E : (n, n) sparse matrix or ndarray, optional
        Mass matrix; None (the default) for the identity.
    A : (n, n) sparse matrix or ndarray
    J : (n_p, n) sparse matrix or ndarray, optional
        Constraint (discrete divergence) of an index-2 system, ``1 <= n_p < n``; None
        (the default) for an ODE-type system.
    B : (n, m) ndarray or sparse matrix
    C : (p, n) ndarray or sparse matrix

    Raises
    ------
    ValueError
        Naming the variable, the shape found and the shape expected (and "transpose it"
        for a transposed ``B``, ``C`` or ``J``), or complex, non-numeric or non-finite
        entries (the first non-finite one's position).
    """

    E: sp.csr_matrix | None = None
    A: sp.csr_matrix
    J: sp.csr_matrix | None = None
    B: Array
    C: Array

    def __post_init__(self) -> None:
        A = _two_dimensional("A", self.A)
        n = A.shape[0]
        if A.shape[1] != n or n == 0:
            raise ValueError(f"A must be square (n, n) with n >= 1; got {A.shape}")
        checked: dict[str, Any] = {"A": A}
        if self.E is not None:
            E = checked["E"] = _two_dimensional("E", self.E)
            if E.shape != (n, n):
                raise _shape_error("E", E.shape, f"(n, n) = ({n}, {n}) as A")
        if self.J is not None:
            J = checked["J"] = _two_dimensional("J", self.J)
            n_p = J.shape[0]
            if J.shape[1] != n:
                swapped = "(n, n_p)" if J.shape[0] == n and 0 < J.shape[1] < n else None
                raise _shape_error("J", J.shape, f"(n_p, n) = (n_p, {n})", swapped)
            if n_p == 0:
                raise ValueError("J has no rows: leave J out for a system without constraints")
            if n_p >= n:
                raise ValueError(
                    f"J has {n_p} rows, not fewer than n = {n}: J must be (n_p, n) with "
                    "n_p < n, one row per constraint on the n states"
                )
        B = checked["B"] = _two_dimensional("B", self.B)
        if B.shape[0] != n or B.shape[1] == 0:
            swapped = "(m, n)" if B.shape[1] == n and B.shape[0] > 0 else None
            raise _shape_error("B", B.shape, f"(n, m) = ({n}, m), m >= 1", swapped)
        C = checked["C"] = _two_dimensional("C", self.C)
        if C.shape[1] != n or C.shape[0] == 0:
            swapped = "(n, p)" if C.shape[0] == n and C.shape[1] > 0 else None
            raise _shape_error("C", C.shape, f"(p, n) = (p, {n}), p >= 1", swapped)
        for name, M in checked.items():
            if name in ("B", "C"):
                value = np.asarray(M.toarray() if sp.issparse(M) else M, dtype=float)
            else:
                value = sp.csr_matrix(M, dtype=float)
            # frozen: the checked values are set once, here
            object.__setattr__(self, name, value)

    @property
    def n(self) -> int:
        """Number of states (the order of ``A``)."""
        return self.A.shape[0]

    def pencil(self, **options: Any) -> SparsePencil | SaddlePointPencil:
        """Return the system's pencil: `SaddlePointPencil` if ``J`` is given, else `SparsePencil`.

        Parameters
        ----------
        **options
            Keywords of the pencil's constructor (``backend``, ``cache_size``).

        Returns
        -------
        SparsePencil or SaddlePointPencil
            With ``E`` the identity if the system has none.

        Raises
        ------
        ValueError
            From `SaddlePointPencil` if ``[[E, J^T], [J, 0]]`` is singular.
        """
        if self.J is None:
            return SparsePencil(self.E, self.A, **options)
        E = sp.identity(self.n, format="csr") if self.E is None else self.E
        return SaddlePointPencil(E, self.A, self.J, **options)


def _format(path: Path, format: str | None, *, writing: bool) -> Format:
    """The format of ``path``: ``format`` if given, else by the suffix or a directory."""
    if format not in (None, "mat", "mtx"):
        raise ValueError(
            f"format must be 'mat' (a MATLAB file), 'mtx' (a directory of Matrix Market "
            f"files) or None (by the path), got {format!r}"
        )
    if format is None:
        if path.suffix.lower() == ".mat":
            format = "mat"
        elif path.is_dir():
            format = "mtx"
        else:
            raise ValueError(
                f"cannot tell the format of {path}: name a .mat file or "
                + ("a directory" if writing else "an existing directory of .mtx files")
                + ", or pass format='mat' or format='mtx'"
            )
    if not writing and not path.exists():
        raise FileNotFoundError(f"{path} does not exist")
    if format == "mtx" and path.exists() and not path.is_dir():
        raise NotADirectoryError(
            f"{path} is a file, not a directory of Matrix Market files: pass format='mat' "
            "for a MATLAB file"
        )
    if format == "mat" and path.is_dir():
        raise IsADirectoryError(
            f"{path} is a directory, not a MATLAB file: pass format='mtx' for a directory of "
            "Matrix Market files"
        )
    return format


@contextlib.contextmanager
def _writing(path: Path) -> Iterator[None]:
    """Re-raise an OSError of writing at ``path`` naming the file and what to do."""
    try:
        yield
    except OSError as err:
        where = Path(err.filename or path)
        if isinstance(err, FileNotFoundError):
            remedy = f"the directory {where.parent} does not exist: create it first"
        else:
            remedy = "choose a path in a directory you can write to"
        raise OSError(err.errno, f"cannot write {where} ({err.strerror}): {remedy}") from err


def save_system(
    path: str | os.PathLike[str],
    *,
    E: SparseMatrix | npt.ArrayLike | None = None,
    A: SparseMatrix | npt.ArrayLike,
    J: SparseMatrix | npt.ArrayLike | None = None,
    B: SparseMatrix | npt.ArrayLike,
    C: SparseMatrix | npt.ArrayLike,
    format: Format | None = None,
) -> Path:
    """Write a system to a ``.mat`` file or a directory of Matrix Market files.

    The system is checked as by `System` before anything is written.  ``E``, ``A``,
    ``J`` are stored sparse, ``B`` and ``C`` dense, all of float64; `load_system` gives
    back equal matrices (bit for bit, in both formats).  An existing file is
    overwritten; in an existing directory the five ``.mtx`` files are, and an ``E.mtx``
    or ``J.mtx`` of an earlier system is removed when this one has no ``E`` or ``J``
    (the directory then loads as this system).

    Parameters
    ----------
    path : str or path-like
        A ``.mat`` file, or a directory (created if missing, its parent must exist).
    E : (n, n) sparse matrix or ndarray, optional
        None (the default) for the identity: not stored.
    A : (n, n) sparse matrix or ndarray
    J : (n_p, n) sparse matrix or ndarray, optional
        None (the default) for an ODE-type system: not stored.
    B : (n, m) ndarray or sparse matrix
    C : (p, n) ndarray or sparse matrix
    format : {'mat', 'mtx'}, optional
        By default ``'mat'`` for a path ending in ``.mat``, ``'mtx'`` for an existing
        directory; required for a new directory.

    Returns
    -------
    Path
        The file or directory written.

    Raises
    ------
    ValueError
        For a bad system (see `System`), an unknown ``format`` or a path whose format
        cannot be told.
    NotADirectoryError, IsADirectoryError
        For ``format='mtx'`` at an existing file, ``'mat'`` at a directory.
    OSError
        If a file cannot be written (a missing or read-only directory): naming the path
        and what to do.
    """
    path = Path(path)
    system = System(E=E, A=A, J=J, B=B, C=C)
    kind = _format(path, format, writing=True)
    stored = {name: getattr(system, name) for name in VARIABLES}
    stored = {name: value for name, value in stored.items() if value is not None}
    # Files are opened here, not by scipy.io: its savemat names no path when it cannot
    # open one, and its mmwrite writes nothing and raises nothing.
    with _writing(path):
        if kind == "mat":
            with open(path, "wb") as f:
                sio.savemat(f, stored)
            return path
        path.mkdir(exist_ok=True)
        for name in VARIABLES.keys() - stored.keys():
            (path / f"{name}.mtx").unlink(missing_ok=True)
        for name, value in stored.items():
            with open(path / f"{name}.mtx", "wb") as f:
                # symmetry="general": no symmetry test on large matrices, entries as given
                sio.mmwrite(f, value, comment=f"{name}, {VARIABLES[name]}", symmetry="general")
    return path


def _case_hint(names: set[str], expected: str, suffix: str) -> str:
    """A note on the names in ``names`` that differ from ``expected`` only in case."""
    near = [name + suffix for name in sorted(names) if name.lower() == expected.lower()]
    near = [name for name in near if name != expected + suffix]
    return f" ({', '.join(near)} differs from {expected}{suffix} in case only)" if near else ""


def _check_names(path: Path, found: set[str], suffix: str, allow_extra: bool) -> list[str]:
    """Return the system's variables among ``found`` after checking the required and extra."""
    listing = ", ".join(sorted(name + suffix for name in found)) or "nothing"
    for name in REQUIRED:
        if name not in found:
            hint = _case_hint(found, name, suffix)
            raise ValueError(
                f"{path} has no {name}{suffix} ({VARIABLES[name]}){hint}; it holds {listing}"
            )
    extra = sorted(found - VARIABLES.keys())
    if extra and not allow_extra:
        hints = "".join(_case_hint(set(extra), name, suffix) for name in VARIABLES)
        raise ValueError(
            f"{path} holds {', '.join(name + suffix for name in extra)} besides the system's "
            f"E, A, J, B, C{hints}; pass allow_extra=True to ignore them"
        )
    return [name for name in VARIABLES if name in found]


def _check_declared(what: str, loaded: int, size: int) -> None:
    """Refuse a matrix declared (``what``) to take ``loaded`` bytes by a file of ``size``."""
    limit = max(LOADED_ANY, LOADED_PER_BYTE * size)
    if loaded > limit:
        raise ValueError(
            f"{what}: {loaded:,} bytes loaded, more than the {limit:,} bytes a file of "
            f"{size:,} bytes may declare; its header is damaged or wrong"
        )


def _loaded_bytes(name: str, shape: tuple[int, ...], *, sparse: bool, entries: int = 0) -> int:
    """Bytes of ``name`` of ``shape`` loaded: dense (as ``B`` and ``C`` always) or CSR."""
    if sparse and name not in ("B", "C"):
        # a row pointer a row, an index and a value an entry, 8 bytes each at most
        return 8 * (shape[0] + 1 + 2 * entries)
    return 8 * math.prod(shape)


@contextlib.contextmanager
def _matlab_errors(path: Path) -> Iterator[None]:
    """Re-raise what scipy.io raises on a file it cannot read as a ValueError naming it."""
    try:
        yield
    except NotImplementedError as err:  # scipy's answer to a version 7.3 (HDF5) file
        raise ValueError(
            f"{path} is a MATLAB 7.3 (HDF5) file, which scipy.io cannot read: save it with "
            f"save(file, 'E', 'A', 'J', 'B', 'C', '-v7') in MATLAB ({err})"
        ) from err
    except MemoryError as err:  # a data element larger than its file, or a large file
        raise ValueError(
            f"{path} does not fit in memory: a damaged file can declare more data than it "
            f"holds ({err})"
        ) from err
    except (MatReadError, ValueError, LookupError, OSError) as err:
        raise ValueError(
            f"{path} is not a MATLAB .mat file (versions 4 to 7.2, the 7.3 HDF5 format "
            f"excepted) or it is damaged: {type(err).__name__}: {err}"
        ) from err


def _read_mat(path: Path, allow_extra: bool) -> dict[str, object]:
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        with _matlab_errors(path):
            declared = sio.whosmat(f)
        names = _check_names(path, {name for name, _, _ in declared}, "", allow_extra)
        for name, shape, kind in declared:
            if name in names:
                loaded = _loaded_bytes(name, shape, sparse=kind == "sparse")
                _check_declared(
                    f"{path} declares {name} a {kind} array of shape {shape}", loaded, size
                )
        f.seek(0)
        with _matlab_errors(path):
            matrices = sio.loadmat(f, variable_names=names)
    # loadmat adds __header__, __version__ and __globals__
    return {name: matrices[name] for name in names}


def _read_mtx(path: Path, allow_extra: bool) -> dict[str, object]:
    found = {file.stem for file in path.glob("*.mtx") if file.is_file()}
    names = _check_names(path, found, ".mtx", allow_extra)
    matrices = {}
    for name in names:
        file = path / f"{name}.mtx"
        try:
            rows, cols, entries, layout, field, _ = sio.mminfo(file)
        except ValueError as err:
            raise ValueError(f"{file} is not a readable Matrix Market file: {err}") from err
        if field == "pattern":
            raise ValueError(
                f"{file} is a pattern Matrix Market file: it has no values, only the "
                f"positions of nonzeros; write {name} with its values (field real)"
            )
        size = file.stat().st_size
        what = f"{file} declares a {rows} x {cols} {layout} matrix of {entries:,} entries"
        # The least text of the entries: "i j v" and a line break (4 bytes, generously);
        # in an array file a value and a line break, of half the values when symmetric.
        least = 4 * entries if layout == "coordinate" else entries // 2
        if least > size:
            raise ValueError(
                f"{what}, at least {least:,} bytes of text, but has {size:,} bytes: it is "
                "truncated or its header is wrong"
            )
        loaded = _loaded_bytes(name, (rows, cols), sparse=layout == "coordinate", entries=entries)
        _check_declared(what, loaded, size)
        try:
            matrices[name] = sio.mmread(file)
        except ValueError as err:
            raise ValueError(f"{file} is not a readable Matrix Market file: {err}") from err
    return matrices


def load_system(
    path: str | os.PathLike[str], *, format: Format | None = None, allow_extra: bool = False
) -> System:
    """Read a system written by `save_system`, MATLAB or any Matrix Market writer.

    Parameters
    ----------
    path : str or path-like
        A ``.mat`` file or a directory of ``.mtx`` files.
    format : {'mat', 'mtx'}, optional
        By default ``'mat'`` for a path ending in ``.mat``, ``'mtx'`` for a directory.
    allow_extra : bool
        Ignore variables (``.mtx`` files) other than ``E``, ``A``, ``J``, ``B``, ``C``
        instead of refusing the file; names are case-sensitive.

    Returns
    -------
    System
        ``E``, ``A``, ``J`` as CSR matrices (``E``, ``J`` None if absent), ``B``, ``C``
        as dense arrays, all of float64.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    ValueError
        Naming the file: a missing ``A``, ``B`` or ``C``, extra variables (unless
        ``allow_extra``), a variable of the wrong shape, complex or non-finite entries
        (see `System`), a file that is no MATLAB or Matrix Market file, a MATLAB 7.3
        file, a Matrix Market pattern file, declared sizes the file cannot hold (see
        the module docstring).
    """
    path = Path(path)
    kind = _format(path, format, writing=False)
    matrices = _read_mat(path, allow_extra) if kind == "mat" else _read_mtx(path, allow_extra)
    try:
        return System(**matrices)
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from err
