r"""The pencil protocol: the only operations the matrix-equation solvers use.

A pencil stands for the state equation ``E x' = A x (+ J^T p), (0 = J x)``.  Solvers call
``apply_A``, ``apply_E``, ``solve_shifted`` and ``project`` and never look inside the
matrices, so ODE-type systems, index-2 saddle-point systems and low-rank updates of
either run through the same algorithms (the idea of M-M.E.S.S.'s user supplied
functions).

Conventions, for all pencils and both values of ``trans``:

- ``solve_shifted(shift, X)`` returns ``(A + shift E)^{-1} X`` on the hidden manifold;
  ``trans=True`` uses the plain (not conjugated) transposes ``A^T + shift E^T``.
- ``project(X)`` returns ``Pi^T X`` (right-hand sides such as ``B`` or ``C^T`` moved into
  the range the solves live on), ``project(X, trans=True)`` returns ``Pi X`` (states
  moved into ``ker J``); both are the identity for ODE-type pencils.

The keyword ``backend`` of the sparse pencils chooses how shifted systems are solved
(``"pardiso"``, ``"superlu"``, ``"krylov"`` or a backend object such as
``Krylov(rtol=1e-8, Mp=Mp, Lp=Lp, Fp=Fp)``; see :mod:`lowrank.linsolve`).
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from functools import cached_property
from typing import Protocol, TypeVar, runtime_checkable

import numpy as np
import numpy.typing as npt
import scipy.linalg as sla
import scipy.sparse as sp

from ._typing import Array, Block, IntArray, Shift, SparseMatrix
from .errors import KrylovConvergenceError
from .linsolve import (
    Backend,
    KrylovSolver,
    ShiftedSolver,
    get_backend,
    shifted_solver,
)

__all__ = ["Pencil", "SparsePencil", "SaddlePointPencil", "LowRankUpdate", "fingerprint"]

_Stored = TypeVar("_Stored", sp.csr_matrix, np.ndarray)


@runtime_checkable
class Pencil(Protocol):
    """What a solver may ask of a pencil (see the module docstring).

    Besides the members below, a pencil may have a ``fingerprint`` string identifying
    its matrices; without one, `fingerprint` identifies it by products with a fixed
    block.  ``isinstance(obj, Pencil)`` checks that the members exist, not their
    meaning (tests/test_pencils.py checks that for the pencils of this module).

    Static type checkers see ``n`` and ``factorizations`` as read-only (a plain
    attribute or a property both conform) and the blocks the solvers pass as ndarrays
    (a pencil accepting any array-like conforms too).

    Attributes
    ----------
    n : int
        Number of states: the row count of every block ``X`` the operations take.
    factorizations : int
        Sparse factorizations (or preconditioner setups) computed so far, never
        decreasing; solvers report the difference over their run.  A pencil that
        factorizes nothing (e.g. one with a closed-form inverse) says 0.
    """

    @property
    def n(self) -> int:
        """Number of states."""

    @property
    def factorizations(self) -> int:
        """Sparse factorizations (or preconditioner setups) computed so far."""

    def apply_A(self, X: Block, trans: bool = False) -> Block:
        """Return ``A X`` (``trans``: ``A^T X``), X of shape ``(n,)`` or ``(n, k)``."""

    def apply_E(self, X: Block, trans: bool = False) -> Block:
        """Return ``E X`` (``trans``: ``E^T X``), X of shape ``(n,)`` or ``(n, k)``."""

    def solve_shifted(self, shift: Shift, X: Block, trans: bool = False) -> Block:
        """Return ``(A + shift E)^{-1} X`` on the hidden manifold, X's shape.

        ``shift`` is a real or complex number, X real or complex of shape ``(n,)`` or
        ``(n, k)``; ``trans`` solves with ``A^T + shift E^T`` (not conjugated).  A real
        shift (also one of complex type with zero imaginary part) and a real X give a
        real result: solvers hand it to real-arithmetic code such as ARPACK.
        """

    def project(self, X: Block, trans: bool = False) -> Block:
        """Return ``Pi^T X`` (``trans``: ``Pi X``), X's shape; X itself for ODE-type pencils."""


def digest(*parts: object) -> str:
    """Return a sha256 hex digest of strings, numbers, dense arrays and sparse matrices."""
    h = hashlib.sha256()
    for part in parts:
        if sp.issparse(part):
            part = sp.csr_matrix(part)
            part.sum_duplicates()
            h.update(repr(part.shape).encode())
            h.update(np.ascontiguousarray(part.indptr, dtype=np.int64).tobytes())
            h.update(np.ascontiguousarray(part.indices, dtype=np.int64).tobytes())
            h.update(np.ascontiguousarray(part.data).tobytes())
        elif isinstance(part, np.ndarray):
            h.update(f"{part.dtype.str}{part.shape}".encode())
            h.update(np.ascontiguousarray(part).tobytes())
        else:
            h.update(repr(part).encode())
        h.update(b"|")
    return h.hexdigest()


def fingerprint(pencil: Pencil) -> str:
    """Return a digest identifying the pencil's matrices.

    The pencils of this module hash their matrices (`SparsePencil.fingerprint` etc.);
    any other pencil is identified by its products with a fixed random block, which
    only the protocol's operations compute.  Solver results carry the digest of what
    they solved (with ``B``, ``C``, ``beta``, ``trans``), so that a result is never
    continued or used with another system.

    Returns
    -------
    str
    """
    known = getattr(pencil, "fingerprint", None)
    if isinstance(known, str):
        return known
    probe = np.random.default_rng(1234).standard_normal((pencil.n, 2))
    return digest(
        type(pencil).__name__,
        pencil.n,
        *(
            np.asarray(op(probe, trans))
            for op in (pencil.apply_A, pencil.apply_E)
            for trans in (False, True)
        ),
        np.asarray(pencil.project(probe)),
    )


def read_only(M: _Stored) -> _Stored:
    """Return M after making its stored arrays read-only, so in-place changes raise.

    A pencil's fingerprint and factorizations describe the matrices it was built with:
    the pencils keep them so (their own copies, see `_check_matrix`).  For a CSR matrix
    that is ``data``, ``indices`` and ``indptr``, in canonical format (sorted, no
    duplicates), so that SciPy's in-place ``sort_indices`` and ``sum_duplicates`` have
    nothing to do on it; for an ndarray the array itself.
    """
    if sp.issparse(M):
        M.sum_duplicates()
        arrays = (M.data, M.indices, M.indptr)
    else:
        arrays = (M,)
    for array in arrays:
        array.flags.writeable = False
    return M


def _check_matrix(name: str, M: SparseMatrix, shape: tuple[int, int]) -> sp.csr_matrix:
    """Return a read-only CSR copy of M (float) after checking its shape and entries."""
    if not sp.issparse(M):
        raise TypeError(f"{name} must be a scipy.sparse matrix, got {type(M).__name__}")
    if M.shape != shape:
        raise ValueError(f"{name} has shape {M.shape}, expected {shape}")
    if np.iscomplexobj(M.data):
        raise ValueError(f"{name} must be real, got dtype {M.dtype}")
    if not np.all(np.isfinite(M.data)):
        raise ValueError(f"{name} has non-finite entries")
    return read_only(sp.csr_matrix(M, dtype=float, copy=True))


def _identity(n: int) -> sp.csr_matrix:
    """Return the read-only (n, n) CSR identity, the mass matrix given as None."""
    return read_only(sp.identity(n, format="csr"))


def _check_block(X: npt.ArrayLike, n: int, what: str = "X") -> Block:
    """Return X as an (n, k) or (n,) array after checking its shape and entries."""
    X = np.asarray(X)
    if X.ndim not in (1, 2) or X.shape[0] != n:
        raise ValueError(f"{what} has shape {X.shape}, expected ({n},) or ({n}, k)")
    if not np.all(np.isfinite(X)):
        raise ValueError(f"{what} has non-finite entries")
    return X


def _square_size(A: SparseMatrix, name: str = "A") -> int:
    if not sp.issparse(A):
        raise TypeError(f"{name} must be a scipy.sparse matrix, got {type(A).__name__}")
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"{name} must be square, got shape {A.shape}")
    return A.shape[0]


def _check_shift(shift: Shift) -> Shift:
    if not np.isfinite(complex(shift)):
        raise ValueError(f"shift must be finite, got {shift}")
    return shift


def _rebuild(
    cls: Callable[..., _CachedSolves],  # a subclass, constructed from the matrices
    matrices: tuple[SparseMatrix, ...],
    backend: Backend,
    cache_size: int,
) -> _CachedSolves:
    """Unpickle a pencil of the package: construct it again from its matrices."""
    return cls(*matrices, backend=backend, cache_size=cache_size)


class _CachedSolves:
    """Pickling and the factorization cache of a pencil solving through ``_solver``.

    Pencils pickle as their matrices, backend and cache size; the receiving process
    factorizes again (factorizations are process-local and often not picklable).
    """

    n: int
    dtype: np.dtype[np.float64]
    backend: Backend
    _solver: ShiftedSolver | KrylovSolver

    def _matrices(self) -> tuple[sp.csr_matrix, ...]:
        """Return the constructor's matrices (each subclass its own)."""
        raise NotImplementedError

    def __reduce__(self) -> tuple[object, ...]:
        return _rebuild, (type(self), self._matrices(), self.backend, self.cache_size)

    @property
    def factorizations(self) -> int:
        """Number of sparse factorizations computed so far."""
        return self._solver.factorizations

    @property
    def cache_size(self) -> int:
        """Factorizations of ``A + shift E`` kept for reuse.

        Settable before the first shifted solve only (e.g. on a pencil just unpickled
        in a worker that sees each shift once): a full cache does not shrink.
        """
        return self._solver.cache_size

    @cache_size.setter
    def cache_size(self, value: int) -> None:
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
            raise ValueError(f"cache_size must be a positive integer, got {value!r}")
        # the shifted factorizations only: a pencil may factorize a fixed block at once
        if self._solver.factorizations:
            raise ValueError(
                "cache_size cannot change after factorizations "
                f"({self._solver.factorizations} so far): pass cache_size to the constructor"
            )
        self._solver.cache_size = int(value)


class _MatrixPencil(_CachedSolves):
    """Products with the stored sparse matrices ``A`` and ``E``, shared by the pencils."""

    A: sp.csr_matrix
    E: sp.csr_matrix

    def block_diag(
        self,
        other: SparsePencil | SaddlePointPencil,
        *,
        backend: Backend | str | None = None,
        cache_size: int = 8,
    ) -> SparsePencil | SaddlePointPencil:
        """Return the pencil ``(diag(E, E_2), diag(A, A_2))`` of two uncoupled systems.

        The result is a `SaddlePointPencil` constraining each block by its own ``J``
        (``J = diag(J, J_2)``, an empty block for an ODE-type part) if either pencil has
        one, else a `SparsePencil`; e.g. plant and controller of a closed loop.

        Parameters
        ----------
        other : SparsePencil or SaddlePointPencil
            The second block, of size ``n_2``.
        backend, cache_size : optional
            Of the new pencil (see its constructor; not inherited: a Krylov backend's
            pressure matrices fit one block only).

        Returns
        -------
        SparsePencil or SaddlePointPencil
            Of size ``n + n_2``.
        """
        if not isinstance(other, _MatrixPencil):
            raise TypeError(
                "block_diag needs a SparsePencil or SaddlePointPencil (matrices to place "
                f"on the diagonal), got {type(other).__name__}"
            )
        E = sp.block_diag([self.E, other.E], format="csr")
        A = sp.block_diag([self.A, other.A], format="csr")
        constraints = [getattr(part, "J", None) for part in (self, other)]
        if all(J is None for J in constraints):
            return SparsePencil(E, A, backend=backend, cache_size=cache_size)
        J = sp.block_diag(
            [
                sp.csr_matrix((0, part.n)) if J is None else J
                for part, J in zip((self, other), constraints, strict=True)
            ],
            format="csr",
        )
        return SaddlePointPencil(E, A, J, backend=backend, cache_size=cache_size)

    @cached_property
    def fingerprint(self) -> str:
        """sha256 digest of the pencil's kind and matrices (see `fingerprint`)."""
        return digest(type(self).__name__, self.A, self.E, getattr(self, "J", None))

    def apply_A(self, X: npt.ArrayLike, trans: bool = False) -> Block:
        """Return ``A X`` or ``A^T X``."""
        X = _check_block(X, self.n)
        return (self.A.T if trans else self.A) @ X

    def apply_E(self, X: npt.ArrayLike, trans: bool = False) -> Block:
        """Return ``E X`` or ``E^T X``."""
        X = _check_block(X, self.n)
        return (self.E.T if trans else self.E) @ X


class SparsePencil(_MatrixPencil):
    """ODE-type pencil ``E x' = A x``.

    The matrices are read-only: build a new pencil to change them.  ``A`` and ``E`` are
    the pencil's own CSR copies of the arguments with ``writeable=False`` arrays, so an
    in-place change raises instead of leaving `fingerprint` and the factorizations
    describing other matrices.

    Parameters
    ----------
    E : (n, n) sparse matrix or None
        Mass matrix; None for the identity.
    A : (n, n) sparse matrix
    backend : str or backend object, optional
        Shifted-solve backend (:func:`lowrank.linsolve.get_backend`); default the
        fastest installed direct solver.
    cache_size : int, optional
        Factorizations of ``A + shift E`` kept for reuse.

    Attributes
    ----------
    backend : backend object
        The backend the shifted solves use (``backend`` resolved by
        :func:`lowrank.linsolve.get_backend`).
    """

    def __init__(
        self,
        E: SparseMatrix | None,
        A: SparseMatrix,
        *,
        backend: Backend | str | None = None,
        cache_size: int = 8,
    ) -> None:
        n = _square_size(A)
        self.n = n
        self.A = _check_matrix("A", A, (n, n))
        self.E = _identity(n) if E is None else _check_matrix("E", E, (n, n))
        self.dtype = np.dtype(np.float64)
        self.backend = get_backend(backend)
        self._solver = shifted_solver(self.A, self.E, backend=self.backend, cache_size=cache_size)

    def _matrices(self) -> tuple[sp.csr_matrix, ...]:
        return self.E, self.A

    def solve_shifted(self, shift: Shift, X: npt.ArrayLike, trans: bool = False) -> Block:
        """Return ``(A + shift E)^{-1} X`` (``trans``: ``(A + shift E)^{-T} X``)."""
        X = _check_block(X, self.n)
        return self._solver.solve(_check_shift(shift), X, trans)

    def project(self, X: npt.ArrayLike, trans: bool = False) -> Block:
        """Return X: ODE-type pencils need no projection."""
        return _check_block(X, self.n)


class SaddlePointPencil(_MatrixPencil):
    r"""Index-2 pencil ``E v' = A v + J^T p, 0 = J v`` of a linearized flow.

    Shifted solves use the bordered matrix

    .. math:: \begin{bmatrix} A + s E & J^T \\ J & 0 \end{bmatrix}
              \begin{bmatrix} V \\ P \end{bmatrix} = \begin{bmatrix} X \\ 0 \end{bmatrix},

    and return ``V``, which lies in ``ker J``.  The Leray projector
    ``Pi = I - E^{-1} J^T (J E^{-1} J^T)^{-1} J`` is never formed: ``Pi^T X = E W`` and
    ``Pi X = W'`` with ``[[E, J^T], [J, 0]] [W; *] = [X; 0]`` and ``[E X; 0]``.

    The matrices are read-only: build a new pencil to change them (``A``, ``E`` and
    ``J`` are the pencil's own CSR copies with ``writeable=False`` arrays, as for
    `SparsePencil`).

    Parameters
    ----------
    E : (n, n) sparse matrix
        Mass matrix, symmetric positive definite on ``ker J``.
    A : (n, n) sparse matrix
    J : (n_p, n) sparse matrix
        Discrete divergence of full row rank.
    backend : str or backend object, optional
        Shifted-solve backend (:func:`lowrank.linsolve.get_backend`), also used for the
        projection solves; default the fastest installed direct solver.
    cache_size : int, optional
        Factorizations of the bordered matrix kept for reuse.

    Attributes
    ----------
    backend : backend object
        The backend the shifted and projection solves use (``backend`` resolved by
        :func:`lowrank.linsolve.get_backend`).

    Raises
    ------
    ValueError
        If ``[[E, J^T], [J, 0]]`` is singular (checked with one solve).
    """

    def __init__(
        self,
        E: SparseMatrix,
        A: SparseMatrix,
        J: SparseMatrix,
        *,
        backend: Backend | str | None = None,
        cache_size: int = 8,
    ) -> None:
        n = _square_size(A)
        self.n = n
        self.A = _check_matrix("A", A, (n, n))
        self.E = _check_matrix("E", E, (n, n))
        if not sp.issparse(J) or J.ndim != 2:
            raise TypeError(f"J must be a 2-D scipy.sparse matrix, got {type(J).__name__}")
        self.J = _check_matrix("J", J, (J.shape[0], n))
        self.n_p = self.J.shape[0]
        self.dtype = np.dtype(np.float64)
        self.backend = get_backend(backend)
        zero = sp.csr_matrix((self.n_p, self.n_p))
        bordered = sp.bmat([[self.A, self.J.T], [self.J, zero]], format="csr")
        mass = sp.bmat([[self.E, None], [None, zero]], format="csr")
        self._solver = shifted_solver(
            bordered, mass, backend=self.backend, nv=n, cache_size=cache_size
        )
        self._projector = shifted_solver(
            sp.bmat([[self.E, self.J.T], [self.J, zero]], format="csr"), backend=self.backend, nv=n
        )
        probe = np.random.default_rng(0).standard_normal(n + self.n_p)
        try:
            self._projector.solve(0.0, probe)
        except KrylovConvergenceError:
            raise
        except np.linalg.LinAlgError as err:
            raise ValueError(
                "[[E, J^T], [J, 0]] is singular: E must be invertible on ker J and J must "
                "have full row rank (remove redundant divergence rows, e.g. pin the "
                f"pressure when no boundary is do-nothing): {err}"
            ) from err

    def _matrices(self) -> tuple[sp.csr_matrix, ...]:
        return self.E, self.A, self.J

    def _pad(self, X: Block) -> Block:
        return np.concatenate([X, np.zeros((self.n_p,) + X.shape[1:], X.dtype)])

    def solve_shifted(self, shift: Shift, X: npt.ArrayLike, trans: bool = False) -> Block:
        """Return ``V`` in ``ker J`` solving the bordered system (transposed if ``trans``)."""
        X = _check_block(X, self.n)
        return self._solver.solve(_check_shift(shift), self._pad(X), trans)[: self.n]

    def project(self, X: npt.ArrayLike, trans: bool = False) -> Block:
        """Return ``Pi^T X`` (``trans=False``) or ``Pi X`` (``trans=True``)."""
        X = _check_block(X, self.n)
        rhs = self.E @ X if trans else X
        W = self._projector.solve(0.0, self._pad(rhs))[: self.n]
        return W if trans else self.E @ W


class LowRankUpdate:
    r"""The pencil ``(E, A - U V^T)`` on top of a parent pencil ``(E, A)``.

    Shifted solves use the Sherman-Morrison-Woodbury formula on the parent's
    factorizations,

    .. math:: (M - U V^T)^{-1} X = M^{-1} X + M^{-1} U (I - V^T M^{-1} U)^{-1} V^T M^{-1} X,

    with ``M = A + shift E`` (bordered for saddle-point parents), so a rank-r update costs
    r extra solves per shift, cached with the small capacitance matrix.

    The matrices are read-only: build a new pencil to change them (``U`` and ``V`` are
    the pencil's own float copies with ``writeable=False``; the parent keeps its own).

    Parameters
    ----------
    pencil : Pencil
        The parent; its projection and ``E`` are inherited.
    U, V : (n, r) ndarray
    """

    def __init__(self, pencil: Pencil, U: npt.ArrayLike, V: npt.ArrayLike) -> None:
        self.parent = pencil
        self.n = pencil.n
        self.U, self.V = (
            read_only(np.array(_check_block(F, self.n, name), dtype=float).reshape(self.n, -1))
            for name, F in (("U", U), ("V", V))
        )
        if self.U.shape != self.V.shape:
            raise ValueError(f"U {self.U.shape} and V {self.V.shape} must have equal shapes")
        self.dtype = np.dtype(np.float64)
        # (shift, trans) -> (M^{-1} U, LU of the capacitance matrix, V)
        self._smw: dict[tuple[complex, bool], tuple[Block, tuple[Array, IntArray], Array]] = {}

    def __reduce__(self) -> tuple[object, ...]:
        # the parent pickles as it does; the capacitance cache is rebuilt on demand
        return LowRankUpdate, (self.parent, self.U, self.V)

    @property
    def factorizations(self) -> int:
        """Number of sparse factorizations of the parent so far."""
        return self.parent.factorizations

    # cache_size is no member of the protocol: a parent without one raises AttributeError
    @property
    def cache_size(self) -> int:
        """The parent's ``cache_size`` (AttributeError if it has none)."""
        return self.parent.cache_size  # type: ignore[attr-defined]

    @cache_size.setter
    def cache_size(self, value: int) -> None:
        self.parent.cache_size = value  # type: ignore[attr-defined]

    @cached_property
    def fingerprint(self) -> str:
        """sha256 digest of the parent's fingerprint and ``U, V``."""
        return digest(type(self).__name__, fingerprint(self.parent), self.U, self.V)

    def apply_A(self, X: npt.ArrayLike, trans: bool = False) -> Block:
        """Return ``(A - U V^T) X`` or its transpose applied to X."""
        X = _check_block(X, self.n)
        left, right = (self.V, self.U) if trans else (self.U, self.V)
        return self.parent.apply_A(X, trans) - left @ (right.T @ X)

    def apply_E(self, X: Block, trans: bool = False) -> Block:
        """Return ``E X`` or ``E^T X``."""
        return self.parent.apply_E(X, trans)

    def project(self, X: Block, trans: bool = False) -> Block:
        """Return the parent's projection of X."""
        return self.parent.project(X, trans)

    def _capacitance(
        self, shift: Shift, trans: bool
    ) -> tuple[Block, tuple[Array, IntArray], Array]:
        key = (complex(shift), trans)
        if key not in self._smw:
            left, right = (self.V, self.U) if trans else (self.U, self.V)
            MinvU = self.parent.solve_shifted(shift, left, trans)
            small = np.eye(left.shape[1]) - right.T @ MinvU
            self._smw[key] = (MinvU, sla.lu_factor(small), right)
            if len(self._smw) > 16:
                self._smw.pop(next(iter(self._smw)))
        return self._smw[key]

    def solve_shifted(self, shift: Shift, X: npt.ArrayLike, trans: bool = False) -> Block:
        """Return ``(A - U V^T + shift E)^{-1} X`` (transposed if ``trans``)."""
        X = _check_block(X, self.n)
        MinvU, small_lu, right = self._capacitance(shift, trans)
        MinvX = self.parent.solve_shifted(shift, X, trans)
        return MinvX + MinvU @ sla.lu_solve(small_lu, right.T @ MinvX)
