r"""Second-order systems as the first-order pencil of their positions and velocities.

The system

.. math:: M \ddot x + D \dot x + K x = B u, \qquad y = C_1 x + C_2 \dot x,

with ``M``, ``D``, ``K`` sparse ``(n_x, n_x)`` and ``M`` invertible, is the first-order
system ``E z' = A z + B_f u``, ``y = C_f z`` of the state ``z = [x; x']`` (``n = 2 n_x``):

.. math:: E = \begin{bmatrix} I & 0 \\ 0 & M \end{bmatrix}, \quad
          A = \begin{bmatrix} 0 & I \\ -K & -D \end{bmatrix}, \quad
          B_f = \begin{bmatrix} 0 \\ B \end{bmatrix}, \quad
          C_f = \begin{bmatrix} C_1 & C_2 \end{bmatrix}.

This is the plain first-order form: ``E`` is invertible exactly when ``M`` is, and ``D``
and ``K`` may be unsymmetric (gyroscopic and circulatory terms) or indefinite (a
negative stiffness).  The symmetric form ``E = diag(K, M)`` needs ``K`` invertible and
symmetric to pay off, and the solvers of the package do not exploit symmetry.

`SecondOrderPencil` is the pencil ``(E, A)`` of the protocol (lowrank/pencils.py) and never
forms a ``2 n_x x 2 n_x`` matrix.  With ``Q(s) = s^2 M - s D + K`` (the quadratic
matrix polynomial ``P(lambda) = lambda^2 M + lambda D + K`` at ``lambda = -s``, since the
protocol shifts as ``A + s E``), the first block row of ``(A + s E) z = x`` gives
``z_2 = x_1 - s z_1`` and the second one ``-K z_1 + (s M - D) z_2 = x_2``, hence

.. math:: Q(s) z_1 = (s M - D) x_1 - x_2, \qquad z_2 = x_1 - s z_1.

The transposed system ``(A + s E)^T z = x`` has the rows ``s z_1 - K^T z_2 = x_1`` and
``z_1 + (s M - D)^T z_2 = x_2``; eliminating ``z_1`` gives

.. math:: Q(s)^T z_2 = s x_2 - x_1, \qquad z_1 = x_2 - (s M - D)^T z_2.

Both directions solve with one sparse factorization of the ``n_x x n_x`` matrix ``Q(s)``
per shift (PARDISO, which cannot transpose a factorization, factorizes ``Q(s)^T`` once
more for the transposed solves, as for the other pencils).
"""

from __future__ import annotations

from collections import OrderedDict
from functools import cached_property

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from ._typing import Block, Shift, SparseMatrix
from .linsolve import Backend, DirectBackend, DirectSolver, ShiftedSolver, get_direct_backend
from .pencils import (
    _CachedSolves,
    _check_block,
    _check_matrix,
    _check_shift,
    _square_size,
    digest,
)

__all__ = ["SecondOrderPencil"]


class _QuadraticSolver:
    """Solves ``Q(s) V = X`` or ``Q(s)^T V = X``, ``Q(s) = K0 + s K1 + s^2 K2``.

    One factorization per shift (and direction, for a backend that cannot transpose
    one), kept in a least-recently-used cache of ``cache_size`` factorizations.  Each
    is a `ShiftedSolver` of the single matrix ``Q(s)`` with its checked, refined solves
    and fallbacks; the three matrices are scattered onto the union of their patterns, so
    every ``Q(s)`` lies on one pattern and an evicted solver is refactorized for the next
    shift (PARDISO: numerically, on its symbolic analysis, when the arithmetic matches).
    """

    def __init__(
        self,
        K0: sp.csr_matrix,
        K1: sp.csr_matrix,
        K2: sp.csr_matrix,
        *,
        backend: DirectBackend,
        cache_size: int,
    ) -> None:
        n = K0.shape[0]
        union = sp.csr_matrix(abs(K0) + abs(K1) + abs(K2))  # abs: no cancellation
        union.sort_indices()
        self._indptr, self._indices = union.indptr, union.indices
        rows = np.repeat(np.arange(n, dtype=np.int64), np.diff(self._indptr))
        keys = rows * n + self._indices
        self._data = []
        for K in (K0, K1, K2):
            K = sp.coo_matrix(K)
            nonzero = K.data != 0
            data = np.zeros(len(keys))
            at = np.searchsorted(keys, K.row[nonzero].astype(np.int64) * n + K.col[nonzero])
            np.add.at(data, at, K.data[nonzero])
            self._data.append(data)
        self.n = n
        self.backend = backend
        self.cache_size = cache_size
        # (shift, own_trans) -> solver of Q(shift), used in that direction only
        self._cache: OrderedDict[tuple[Shift, bool], ShiftedSolver] = OrderedDict()

    @property
    def factorizations(self) -> int:
        """Factorizations of ``Q(s)`` so far (solvers are recycled, never dropped)."""
        return sum(solver.factorizations for solver in self._cache.values())

    def matrix(self, shift: Shift) -> sp.csr_matrix:
        """Return ``Q(shift)`` as CSR on the union pattern, stored zeros included."""
        d0, d1, d2 = self._data
        data = d0 + shift * (d1 + shift * d2)
        return sp.csr_matrix((data, self._indices, self._indptr), shape=(self.n, self.n))

    def solve(self, shift: Shift, X: Block, trans: bool = False) -> Block:
        """Return ``Q(shift)^{-1} X`` (``trans``: ``Q(shift)^{-T} X``), X's shape."""
        own_trans = trans and not self.backend.transposes
        key = (shift, own_trans)
        if key in self._cache:
            self._cache.move_to_end(key)
        elif len(self._cache) >= self.cache_size:
            solver = self._cache.popitem(last=False)[1]
            solver.refactor(self.matrix(shift))
            self._cache[key] = solver
        else:
            self._cache[key] = ShiftedSolver(
                self.matrix(shift), None, backend=self.backend, cache_size=1, stored_pattern=True
            )
        return self._cache[key].solve(0.0, X, trans)


class SecondOrderPencil(_CachedSolves):
    r"""Pencil ``(diag(I, M), [[0, I], [-K, -D]])`` of ``M x'' + D x' + K x = B u``.

    The first-order form on ``z = [x; x']`` (see the module docstring), of size
    ``n = 2 n_x``; shifted solves factorize the ``n_x x n_x`` matrix
    ``Q(s) = s^2 M - s D + K``, products are blockwise, nothing of size ``2 n_x`` is formed.

    The matrices are read-only: build a new pencil to change them (``M``, ``D`` and
    ``K`` have ``writeable=False`` arrays, as for `lowrank.pencils.SparsePencil`).

    Parameters
    ----------
    M : (n_x, n_x) sparse matrix
        Mass matrix, invertible (checked with one factorization, counted in
        `factorizations`).
    D : (n_x, n_x) sparse matrix or None
        Damping (any real matrix: Rayleigh, gyroscopic); None for none.
    K : (n_x, n_x) sparse matrix
        Stiffness (any real matrix: indefinite or unsymmetric ones too).
    backend : str or backend object, optional
        A direct backend (``"pardiso"``, ``"superlu"`` or a backend object, see
        :func:`lowrank.linsolve.get_backend`); default the fastest installed one.
    cache_size : int, optional
        Factorizations of ``Q(s)`` kept for reuse (one per shift; two for PARDISO when
        a shift is solved in both directions).

    Attributes
    ----------
    n : int
        ``2 n_x``, the size of ``z = [x; x']``.
    n_x : int
        Number of positions.
    M, D, K : (n_x, n_x) CSR matrices
        Read-only copies of the matrices (``D`` zero for None).
    backend : backend object
        The backend the solves use (``backend`` resolved by
        :func:`lowrank.linsolve.get_backend`).

    Raises
    ------
    ValueError
        For the Krylov backend (its preconditioners are those of saddle-point matrices)
        or a singular ``M``.
    """

    def __init__(
        self,
        M: SparseMatrix,
        D: SparseMatrix | None,
        K: SparseMatrix,
        *,
        backend: Backend | str | None = None,
        cache_size: int = 8,
    ) -> None:
        n_x = _square_size(M, "M")
        self.n_x, self.n = n_x, 2 * n_x
        self.M = _check_matrix("M", M, (n_x, n_x))
        self.D = _check_matrix("D", sp.csr_matrix((n_x, n_x)) if D is None else D, (n_x, n_x))
        self.K = _check_matrix("K", K, (n_x, n_x))
        self.dtype = np.dtype(np.float64)
        self.backend = get_direct_backend(
            backend,
            "SecondOrderPencil",
            "the Krylov preconditioners are those of saddle-point matrices, and "
            "Q(s) = s^2 M - s D + K is none",
        )
        try:
            mass = DirectSolver(self.M, backend=self.backend)
            mass.solve(np.random.default_rng(0).standard_normal(n_x))
        except np.linalg.LinAlgError as err:
            raise ValueError(
                "M is singular: E = diag(I, M) must be invertible for the first-order "
                f"form (eliminate the massless degrees of freedom first): {err}"
            ) from err
        self._mass_factorizations = mass.factorizations
        self._solver = _QuadraticSolver(  # type: ignore[assignment]
            self.K,
            -self.D,
            self.M,
            backend=self.backend,
            cache_size=cache_size,
        )

    def _matrices(self) -> tuple[sp.csr_matrix, ...]:
        return self.M, self.D, self.K

    @property
    def factorizations(self) -> int:
        """Sparse factorizations so far: those of ``Q(s)`` and the check of ``M``."""
        return self._solver.factorizations + self._mass_factorizations

    @cached_property
    def fingerprint(self) -> str:
        """sha256 digest of the pencil's kind and matrices (see `lowrank.pencils.fingerprint`)."""
        return digest(type(self).__name__, *self._matrices())

    def _halves(self, X: npt.ArrayLike) -> tuple[Block, Block]:
        X = _check_block(X, self.n)
        return X[: self.n_x], X[self.n_x :]

    def apply_A(self, X: npt.ArrayLike, trans: bool = False) -> Block:
        """Return ``A X = [X2; -K X1 - D X2]`` (``trans``: ``[-K^T X2; X1 - D^T X2]``)."""
        X1, X2 = self._halves(X)
        if trans:
            return np.concatenate([-(self.K.T @ X2), X1 - self.D.T @ X2])
        return np.concatenate([X2, -(self.K @ X1) - self.D @ X2])

    def apply_E(self, X: npt.ArrayLike, trans: bool = False) -> Block:
        """Return ``E X = [X1; M X2]`` (``trans``: ``[X1; M^T X2]``)."""
        X1, X2 = self._halves(X)
        return np.concatenate([X1, (self.M.T if trans else self.M) @ X2])

    def solve_shifted(self, shift: Shift, X: npt.ArrayLike, trans: bool = False) -> Block:
        """Return ``(A + shift E)^{-1} X`` (``trans``: transposed) through ``Q(shift)``.

        The block elimination of the module docstring: one solve with ``Q(shift)`` (or
        its transpose) for all columns.
        """
        X1, X2 = self._halves(X)
        shift = complex(_check_shift(shift))
        s = shift if shift.imag else shift.real  # a real shift keeps real blocks real
        if trans:
            Z2 = self._solver.solve(s, s * X2 - X1, trans=True)
            return np.concatenate([X2 - s * (self.M.T @ Z2) + self.D.T @ Z2, Z2])
        Z1 = self._solver.solve(s, s * (self.M @ X1) - self.D @ X1 - X2)
        return np.concatenate([Z1, X1 - s * Z1])

    def project(self, X: npt.ArrayLike, trans: bool = False) -> Block:
        """Return X: the first-order form is an ODE and needs no projection."""
        return _check_block(X, self.n)

    def first_order(
        self, B: npt.ArrayLike, C1: npt.ArrayLike, C2: npt.ArrayLike | None = None
    ) -> tuple[Block, Block]:
        """Return ``B_f = [0; B]`` and ``C_f = [C1, C2]`` of the first-order system.

        Parameters
        ----------
        B : (n_x, m) array_like or sparse matrix
            Input matrix of the force ``M x'' + D x' + K x = B u``.
        C1 : (p, n_x) array_like or sparse matrix
            Output of the positions.
        C2 : (p, n_x) array_like or sparse matrix, optional
            Output of the velocities; None for none.

        Returns
        -------
        B_f : (2 n_x, m) ndarray
        C_f : (p, 2 n_x) ndarray

        Raises
        ------
        ValueError
            For shapes that do not fit, complex or non-finite entries.
        """
        n_x = self.n_x
        blocks = {}
        for name, X in (("B", B), ("C1", C1), ("C2", C1 if C2 is None else C2)):
            X = np.asarray(sp.csr_matrix(X).toarray() if sp.issparse(X) else X)
            if np.iscomplexobj(X) or not np.issubdtype(X.dtype, np.number):
                raise ValueError(f"{name} must be a real array, got dtype {X.dtype}")
            if not np.all(np.isfinite(X)):
                raise ValueError(f"{name} has non-finite entries")
            blocks[name] = X.astype(float)
        B, C1 = blocks["B"], blocks["C1"]
        C2 = np.zeros_like(C1) if C2 is None else blocks["C2"]
        if B.ndim != 2 or B.shape[0] != n_x:
            raise ValueError(
                f"B has shape {B.shape}, expected ({n_x}, m): the force on the n_x = {n_x} "
                "positions (the first-order B_f = [0; B] is what this returns)"
            )
        for name, C in (("C1", C1), ("C2", C2)):
            if C.ndim != 2 or C.shape[1] != n_x:
                raise ValueError(
                    f"{name} has shape {C.shape}, expected (p, {n_x}): one column per "
                    f"position (n_x = {n_x})"
                )
        if C1.shape != C2.shape:
            raise ValueError(f"C1 {C1.shape} and C2 {C2.shape} must have equal shapes")
        return np.concatenate([np.zeros_like(B), B]), np.hstack([C1, C2])
