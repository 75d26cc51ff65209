r"""Shifted solves with ``K(shift) = K0 + shift K1``, and the backends that do them.

Every pencil reduces its shifted solves to one matrix family with a fixed sparsity
pattern: the bordered saddle-point matrix ``[[A + shift E, J^T], [J, 0]]``, or
``A + shift E``.  A *backend* turns that family into solves:

- ``"superlu"`` (:class:`SuperLU`, SciPy, BSD): always available, tuned for bordered
  matrices; one factorization per shift serves all columns and both ``trans`` values.
- ``"pardiso"`` (:class:`Pardiso`, MKL PARDISO through py-mkl-pardiso): a new shift
  on a recycled factorization costs only a numerical refactorization (the symbolic
  analysis is kept).  The binding fixes the solve direction per factorization, so a
  transposed solve at a shift costs one more numerical refactorization (of ``K^T`` on
  the same analysis).
- ``"krylov"`` (:class:`Krylov`): flexible GMRES with a block-triangular preconditioner
  (ILU or pyamg for the velocity block, LSC or PCD for the Schur complement), for
  saddle-point matrices too large to factorize.

:data:`DEFAULT_BACKEND` is the fastest robust one that imports here (see README,
"Linear solver backends", for the measurements).  Direct solves are checked: every
solve computes its normwise backward error
``|b - K x|_inf / (|K|_inf |x|_inf + |b|_inf)`` and the residual relative to ``b``,
refines iteratively while they exceed a few ulps (``1e-13`` for the residual) and a step
halves the residual, and raises ``LinAlgError`` if the backward error stays above
``1e-10`` or the relative residual above ``1e-6`` (a singular matrix, or a breakdown of
static pivoting).  A PARDISO factorization whose elimination order does not suit the
matrix (perturbed pivots on our order, or a failed solve check) is redone in a safer
order, then by SuperLU, and the solver keeps what worked (:class:`ShiftedSolver`), so
the default backend solves wherever SuperLU does.  The solves run with the caller's
BLAS threads (threadpoolctl or the environment); with two loaded cores, threaded BLAS
inside sparse LU was 5-50x slower than one thread.
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, TypeAlias, cast

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ._typing import Block, Shift, SparseMatrix
from .errors import KrylovConvergenceError

__all__ = [
    "DEFAULT_BACKEND",
    "Backend",
    "DirectBackend",
    "IterativeBackend",
    "DirectSolver",
    "Krylov",
    "KrylovSolver",
    "Pardiso",
    "ShiftedSolver",
    "SuperLU",
    "available_backends",
    "get_backend",
    "get_direct_backend",
    "shifted_solver",
]

logger = logging.getLogger(__name__)

_EPS = np.finfo(float).eps
_REFINE_ABOVE = 16 * _EPS  # backward error that triggers a refinement step
_REFINE_RESIDUAL = 1e-13  # so does |b - K x|_inf / |b|_inf above this
_FAIL_ABOVE = 1e-10  # backward error a direct solve must reach
_SINGULAR_ABOVE = 1e-6  # |b - K x| / |b| beyond this means K is (numerically) singular
_REFINE_STEPS = 3
_SEEN = 64  # shifts remembered to tell a recurring shift from a new one


class _Pattern:
    """Fixed symmetric sparsity pattern of ``K0``, ``K1`` and the diagonal.

    Symmetrizing makes the CSR arrays of ``K`` and ``K^T`` identical, so a transpose is
    a fixed permutation of the data array; the explicit diagonal is what PARDISO needs.
    :meth:`matrix` forms ``K(shift)`` on the data arrays (``data0 + shift data1``).
    """

    def __init__(self, K0, K1, stored=False):
        N = K0.shape[0]
        S = sp.identity(N)
        for K in (K0, K1) if K1 is not None else (K0,):
            # abs: no cancellation in the pattern; stored: stored zeros stay in it
            K = _ones(K) if stored else abs(K)
            S = S + K + K.T
        S = sp.csr_matrix(S)
        S.sort_indices()
        self.N = N
        self.indptr = S.indptr
        self.indices = S.indices
        self._rows = np.repeat(np.arange(N, dtype=np.int64), np.diff(self.indptr))
        self._keys = self._rows * N + self.indices
        transposed = self.indices.astype(np.int64) * N + self._rows
        self.transpose = np.searchsorted(self._keys, transposed)
        self._diagonal = np.flatnonzero(self.indices == self._rows)  # in row order
        self._orderings = {}
        self._nested = None
        self.assign(K0, K1)

    def assign(self, K0, K1):
        """Take the values of ``K0`` and ``K1`` (None if the family has no ``K1``).

        Raises ``ValueError`` if an entry lies outside the pattern.  The elimination
        orders are kept unless the zero diagonal entries moved.
        """
        zero = None if not self._orderings else self.zero_diagonal()
        self.data0 = self._scatter(K0)
        self.data1 = None if K1 is None else self._scatter(K1)
        N, rows = self.N, self._rows
        # row and column sums of |K0| and |K1|, (2, 2, N): the norm bound, see norm()
        self._abs_sums = np.zeros((2, 2, N))
        for k, d in enumerate((self.data0, self.data1) if K1 is not None else (self.data0,)):
            self._abs_sums[k] = (
                np.bincount(rows, np.abs(d), N),
                np.bincount(self.indices, np.abs(d), N),
            )
        if zero is not None and not np.array_equal(zero, self.zero_diagonal()):
            self._orderings = {}

    def norm(self, shift):
        """Return the largest row or column sum of ``|K0| + |shift| |K1|``.

        A bound on the 1- and inf-norms of ``K(shift)`` and of its transpose, from
        sums kept since construction (no pass over the matrix per shift).
        """
        return float((self._abs_sums[0] + abs(shift) * self._abs_sums[1]).max())

    def ordering(self, rule="matched"):
        """Return a fill-reducing elimination order that puts no zero on a pivot, or None.

        For matrices with structurally zero diagonal entries (the pressure block of a
        bordered saddle-point matrix): METIS nested dissection on the pattern's graph,
        then every unknown with a zero diagonal (a pressure) moved later, by ``rule``:

        - ``"matched"``: to just after one of its neighbours, a different one for each
          (a greedy matching, earliest neighbour first): every leading block is then
          structurally nonsingular, so no pivot is zero unless by numerical
          cancellation (two pressures delayed behind the same velocity would give an
          exactly singular 2 x 2 Schur block).  PARDISO's own METIS ordering eliminates
          some pressures before all of their velocities and has to perturb those
          exactly zero pivots (71 at level 2, 154 at level 4 of the cylinder wake);
          this order has none there, 0-7 % less fill and one solve reaches a relative
          residual of about 1e-12 instead of 1e-3.
        - ``"complete"``: to just after the last of its neighbours.  The rows of ``J``
          of the pressures in a leading block are then complete, hence linearly
          independent (``J`` has full row rank), so no pivot is zero whatever the
          values, as long as the leading velocity blocks of ``A + shift E`` are
          nonsingular.  A matched order can be numerically singular: on a
          marker-and-cell grid the divergence rows of a cluster of cells sum to the
          flux through the cluster's boundary, so a cluster whose inner faces are
          eliminated before all of its boundary faces has linearly dependent rows, an
          exactly zero pivot, and a corner cell can lose both of its faces to its
          neighbours (PARDISO perturbed 3 pivots at 4 x 4 cells and 588 at 100 x 100,
          shift -1 + 10i; solves fail their check from 10 x 10 cells on).  The price
          is fill: at 100 x 100 cells the complex factor takes 91 MB instead of 55 MB.

        ``order[k]`` is the unknown eliminated ``k``-th.  None for a matrix without zero
        diagonal entries.  Computed once per pattern and rule (0.3 s at 22k unknowns,
        1.4 s at 87k; the nested dissection is shared by the rules).
        """
        if rule not in ("matched", "complete"):
            raise ValueError(f"unknown ordering rule {rule!r}: use 'matched' or 'complete'")
        if rule not in self._orderings:
            self._orderings[rule] = self._delayed_nested_dissection(rule)
        return self._orderings[rule]

    def zero_diagonal(self):
        """Return the (N,) mask of the diagonal entries that are zero in K0 and K1."""
        zero = self.data0[self._diagonal] == 0  # the pattern holds the whole diagonal
        if self.data1 is not None:
            zero &= self.data1[self._diagonal] == 0
        return zero

    def _nested_dissection(self):
        """Return the pattern's graph (CSR, no diagonal) and the METIS ND positions."""
        if self._nested is None:
            import pymetis

            graph = sp.csr_matrix(
                (np.ones(len(self.indices)), self.indices.copy(), self.indptr.copy()),
                shape=(self.N, self.N),
            )
            graph.setdiag(0)
            graph.eliminate_zeros()
            order = np.asarray(
                pymetis.nested_dissection(pymetis.CSRAdjacency(graph.indptr, graph.indices))[0]
            )
            position = np.empty(self.N)
            position[order] = np.arange(self.N)
            self._nested = graph, position
        return self._nested

    def _delayed_nested_dissection(self, rule):
        zero = self.zero_diagonal()
        if not zero.any():
            return None
        graph, position = self._nested_dissection()
        delayed = position.copy()
        zero_rows = np.flatnonzero(zero)
        rows = graph[zero_rows][:, ~zero].tocsr()
        velocity_position = position[~zero]
        if rule == "complete":
            last = np.full(len(zero_rows), -np.inf)
            np.maximum.at(
                last,
                np.repeat(np.arange(len(zero_rows)), np.diff(rows.indptr)),
                velocity_position[rows.indices],
            )
            delayed[zero_rows] = np.maximum(position[zero_rows], last + 0.5)
            return np.lexsort((position, delayed)).astype(np.int64)
        matched = np.zeros(rows.shape[1], bool)
        # greedily, in the order of their earliest neighbour, each zero-diagonal unknown
        # gets its earliest neighbour not given to another one
        neighbours = np.split(rows.indices, rows.indptr[1:-1])
        earliest = [velocity_position[c].min() if c.size else np.inf for c in neighbours]
        for k in np.argsort(earliest, kind="stable"):
            free = neighbours[k][~matched[neighbours[k]]]
            if free.size == 0:
                continue
            partner = free[np.argmin(velocity_position[free])]
            matched[partner] = True
            q = zero_rows[k]
            delayed[q] = max(position[q], velocity_position[partner] + 0.5)
        return np.lexsort((position, delayed)).astype(np.int64)

    def _scatter(self, K):
        """Return the data of K on the pattern; ValueError for an entry outside it."""
        if K.shape != (self.N, self.N):
            raise ValueError(f"matrix of shape {K.shape} on a pattern of size {self.N}")
        dtype = np.result_type(K.dtype, float)
        if (
            K.format == "csr"
            and K.has_sorted_indices
            and np.array_equal(K.indptr, self.indptr)
            and np.array_equal(K.indices, self.indices)
        ):
            return np.array(K.data, dtype=dtype)
        K = sp.coo_matrix(K)
        keys = K.row.astype(np.int64) * self.N + K.col
        positions = np.minimum(np.searchsorted(self._keys, keys), len(self._keys) - 1)
        missing = self._keys[positions] != keys
        outside = missing & (K.data != 0)  # a stored zero outside the pattern adds nothing
        if outside.any():
            k = np.flatnonzero(outside)[0]
            raise ValueError(
                f"entry ({K.row[k]}, {K.col[k]}) lies outside the sparsity pattern the solver "
                f"was built on ({outside.sum()} such entries): build a new solver for a new "
                "pattern"
            )
        data = np.zeros(len(self.indices), dtype=dtype)
        np.add.at(data, positions[~missing], K.data[~missing])
        return data

    def matrix(self, shift, trans=False):
        """Return ``K(shift)`` (``trans``: ``K(shift)^T``) as CSR on the pattern."""
        data = self.data0 if self.data1 is None or shift == 0 else self.data0 + shift * self.data1
        if trans:
            data = data[self.transpose]
        return sp.csr_matrix((data, self.indices, self.indptr), shape=(self.N, self.N))


def _ones(K):
    """Return K's stored entries, zeros included, as ones (CSR)."""
    K = sp.csr_matrix(K)
    return sp.csr_matrix((np.ones(K.nnz), K.indices, K.indptr), shape=K.shape)


# --------------------------------------------------------------------------------------
# Direct backends: factor(K, reuse) -> factorization with solve(X, trans) and nbytes.
# --------------------------------------------------------------------------------------


class Factorization(Protocol):
    """What a direct backend's ``factor`` returns.

    Backends that report them also set ``analyzed``, ``perturbed`` and ``ordered``.
    """

    nbytes: int

    def solve(self, X: Block, trans: bool) -> Block:
        """Return ``K^{-1} X`` (``trans``: ``K^{-T} X``, where the backend ``transposes``)."""


class DirectBackend(Protocol):
    """What :class:`ShiftedSolver` asks of a direct backend (:class:`SuperLU`, :class:`Pardiso`).

    A backend that ``recycles`` (an optional attribute) takes a factorization of the
    same pattern as ``reuse``; one that ``orders`` takes an elimination order.
    """

    @property
    def name(self) -> str:
        """The backend's name in messages and :attr:`ShiftedSolver.method`."""

    @property
    def transposes(self) -> bool:
        """Whether one factorization solves with ``K`` and ``K^T``."""

    @property
    def orders(self) -> bool:
        """Whether ``factor`` takes an elimination order."""

    def factor(
        self, K: sp.csr_matrix, reuse: Any = None, ordering: npt.ArrayLike | None = None
    ) -> Factorization:
        """Return a factorization of the CSR matrix K."""


class IterativeBackend(Protocol):
    """What :func:`shifted_solver` asks of a backend without ``factor`` (:class:`Krylov`)."""

    @property
    def name(self) -> str:
        """The backend's name."""

    def solver(
        self, K0: SparseMatrix, K1: SparseMatrix | None, *, nv: int, cache_size: int = 8
    ) -> KrylovSolver:
        """Return the solver of the family ``K0 + shift K1`` split at nv."""


@dataclass(frozen=True)
class SuperLU:
    """SciPy's SuperLU, tuned for bordered saddle-point matrices.

    Symmetric mode with a small diagonal pivot threshold keeps the fill low on
    structurally symmetric matrices; threshold 0 can break down on the zero pressure
    block, threshold 1 (SciPy's default) was 1.3-2.6x slower on the cylinder wake.
    COLAMD factorized 1-4x faster than minimum degree on ``A + A^T`` there (6.6k-171k
    unknowns, README "Linear solver backends").  SuperLU cannot reuse a symbolic
    analysis (reusing the column ordering on a pre-permuted matrix saved only 8 %, so
    it is not done).

    Parameters
    ----------
    permc_spec : str
        Column ordering, see :func:`scipy.sparse.linalg.splu`.
    diag_pivot_thresh : float
    symmetric_mode : bool
    """

    permc_spec: str = "COLAMD"
    diag_pivot_thresh: float = 0.01
    symmetric_mode: bool = True

    name = "superlu"
    transposes = True
    recycles = False  # factor ignores ``reuse``
    orders = False  # and ``ordering``

    def factor(
        self, K: sp.csr_matrix, reuse: object = None, ordering: npt.ArrayLike | None = None
    ) -> _SuperLUFactorization:
        """Return the LU factorization of the CSR matrix K.

        ``reuse`` and ``ordering`` are ignored: SuperLU orders the columns itself and
        pivots, so zero diagonal entries need no special order.
        """
        try:
            lu = spla.splu(
                K.tocsc(),
                permc_spec=self.permc_spec,
                diag_pivot_thresh=self.diag_pivot_thresh,
                options={"SymmetricMode": self.symmetric_mode},
            )
        except RuntimeError as err:  # "Factor is exactly singular"
            raise np.linalg.LinAlgError(f"SuperLU: {err}") from err
        return _SuperLUFactorization(lu, K.dtype.itemsize)


class _SuperLUFactorization:
    def __init__(self, lu: spla.SuperLU, itemsize: int) -> None:
        self.lu = lu
        self.nbytes = lu.nnz * (itemsize + 4)

    def solve(self, X: Block, trans: bool) -> Block:
        return self.lu.solve(X, trans="T" if trans else "N")


def _pardiso_module():
    import pymklpardiso

    return pymklpardiso


@dataclass(frozen=True)
class Pardiso:
    """MKL PARDISO through py-mkl-pardiso: one symbolic analysis, numeric refactorizations.

    The pattern is structurally symmetric (see :class:`ShiftedSolver`), so the
    structurally symmetric matrix types are used (real 1, complex 3): METIS ordering,
    diagonal pivoting with pivot perturbation ``10^-13``; the perturbation is repaired
    by the iterative refinement every direct solve does.  A factorization whose handle
    is evicted from the cache is recycled for the next shift (numeric phase only), so
    the number of analyses is bounded by the cache size; the binding cannot share one
    analysis between factorizations alive at the same time.

    Matrices factorized without an ``ordering``, i.e. without a zero diagonal entry
    (ODE-type pencils, no constraint block, see :meth:`_Pattern.ordering`), get
    PARDISO's two-level factorization (``iparm[23] = 1``): on a 5-point
    convection-diffusion matrix with 10k unknowns its solves are 4x and its
    refactorizations 1.4x faster, for 6 % more factor memory.  On the bordered
    cylinder-wake matrices it is no faster (a level-2 LQG RADI run took as long) and
    needs 7-15 % more memory, so they keep the classic algorithm.

    MKL is linked statically into the binding, so threadpoolctl does not see it; the
    binding (py-mkl-pardiso 0.0.6) links MKL's sequential layer, and PARDISO runs on one
    thread whatever ``MKL_NUM_THREADS`` says (``msglvl=1`` reports one OpenMP thread
    with ``MKL_NUM_THREADS=2`` on two cores).

    Parameters
    ----------
    iparm : dict, optional
        PARDISO ``iparm`` overrides (0-based indices), applied on top of the settings
        above.
    """

    iparm: dict[int, int] | None = None

    name = "pardiso"
    transposes = False  # the binding fixes iparm[11] per factorization
    recycles = True  # factor(K, reuse) keeps reuse's symbolic analysis
    orders = True  # factor(K, ordering=...) eliminates in that order

    def factor(
        self,
        K: sp.csr_matrix,
        reuse: _PardisoFactorization | None = None,
        ordering: npt.ArrayLike | None = None,
    ) -> _PardisoFactorization:
        """Return a PARDISO factorization of the CSR matrix K.

        ``reuse``: a factorization of the same pattern whose analysis is kept (numeric
        phase only, if its arithmetic matches); ``ordering``: the elimination order to
        use instead of PARDISO's own (see :meth:`_Pattern.ordering`).
        """
        pm = _pardiso_module()
        binding = pm._mkl_pardiso
        is_complex = np.iscomplexobj(K.data)
        dtype = np.dtype(complex if is_complex else float)
        values = np.ascontiguousarray(K.data, dtype=dtype)
        try:
            if reuse is not None and reuse.dtype == dtype:
                reuse.solver.refactor_values(values)
                return _PardisoFactorization(
                    reuse.solver, dtype, reuse.pattern, analyzed=False, ordered=reuse.ordered
                )
            mtype = pm.MTYPE_COMPLEX_STRUCT_SYM if is_complex else pm.MTYPE_REAL_STRUCT_SYM
            ours = int(ordering is not None)  # else: no zero pivots, two-level
            iparm = {1: 2, 4: ours, 9: 13, 10: 0, 12: 0, 23: 1 - ours}
            iparm.update(self.iparm or {})
            solver = binding.PardisoSolver(mtype, 0)
            for index, value in iparm.items():
                solver.set_iparm(index, value)
            pattern = (K.indptr.astype(np.int64), K.indices.astype(np.int64))
            solver.set_pattern(ia=pattern[0], ja=pattern[1], n=K.shape[0])
            if ordering is not None:
                solver.set_perm(np.asarray(ordering, dtype=np.int64))
            solver.factor(values)
        except RuntimeError as err:
            raise np.linalg.LinAlgError(f"PARDISO: {err}") from err
        ordered = ordering is not None and iparm[4] == 1
        return _PardisoFactorization(solver, dtype, pattern, analyzed=True, ordered=ordered)


class _PardisoFactorization:
    def __init__(
        self,
        solver: Any,
        dtype: np.dtype[Any],
        pattern: tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]],
        analyzed: bool,
        ordered: bool,
    ) -> None:
        self.solver = solver
        self.dtype = dtype
        self.pattern = pattern  # the index arrays the binding was given
        self.analyzed = analyzed
        self.ordered = ordered  # eliminated in the order given to factor
        iparm = solver.get_iparm()
        self.nbytes = 1024 * (iparm[15] + iparm[16])
        self.perturbed = int(iparm[13])  # pivots PARDISO perturbed in this factorization

    def solve(self, X: Block, trans: bool) -> Block:
        assert not trans, "PARDISO factorizations solve in one direction only"
        return self.solver.solve(np.asarray(X, dtype=self.dtype))


_DIRECT: dict[str, DirectBackend] = {"superlu": SuperLU(), "pardiso": Pardiso()}


def available_backends() -> list[str]:
    """Return the names of the backends that work on this machine."""
    names = ["superlu", "krylov"]
    try:
        _pardiso_module()
    except ImportError:
        return names
    return ["pardiso", *names]


DEFAULT_BACKEND = available_backends()[0]
"""Name of the default backend: ``"pardiso"`` where py-mkl-pardiso imports, else
``"superlu"``."""


Backend: TypeAlias = "DirectBackend | IterativeBackend"
"""A backend object: how a family ``K0 + shift K1`` is solved (see the module docstring)."""


def get_backend(backend: Backend | str | None = None) -> Backend:
    """Return the backend object for a name (None: :data:`DEFAULT_BACKEND`) or object."""
    if backend is None:
        backend = DEFAULT_BACKEND
    if not isinstance(backend, str):
        return backend
    if backend == "krylov":
        return Krylov()
    if backend not in _DIRECT:
        raise ValueError(f"unknown backend {backend!r}; choose one of {available_backends()}")
    if backend not in available_backends():
        raise ValueError(
            f"backend {backend!r} is not installed here (pip install py-mkl-pardiso); "
            f"available: {available_backends()}"
        )
    return _DIRECT[backend]


def get_direct_backend(backend: Backend | str | None, who: str, reason: str) -> DirectBackend:
    """Return `get_backend` of ``backend`` if it is a direct one, else raise ValueError.

    ``who`` (the caller) and ``reason`` (why no iterative backend serves) make the
    message.
    """
    backend = get_backend(backend)
    if not hasattr(backend, "factor"):
        raise ValueError(
            f"{who} needs a direct backend ('pardiso' or 'superlu'), got "
            f"{getattr(backend, 'name', backend)!r}: {reason}"
        )
    return cast(DirectBackend, backend)


class ShiftedSolver:
    """Solves ``K(shift) X = B`` or ``K(shift)^T X = B`` with ``K(shift) = K0 + shift K1``.

    One factorization per distinct shift, kept in a least-recently-used cache and used
    for all columns; backends that cannot transpose a factorization (PARDISO) get one
    numerical refactorization of ``K^T`` per shift on the same symbolic analysis.  A
    real shift gets a real factorization (complex right-hand sides are solved as real
    and imaginary parts).

    Fallbacks: PARDISO on a matrix with zero diagonal entries first eliminates in the
    matched order, then in the complete one (see :meth:`_Pattern.ordering`), and any
    PARDISO configuration falls back to SuperLU.  The solver moves on when a
    factorization in our order perturbs pivots (the order does not suit the values)
    or a solve fails its check; once a later stage solves where the earlier ones
    failed, it is kept for all later shifts (logged once at INFO: the result is that of a
    solve that passed its check).  If every stage fails, the solver stays where it was
    and raises.

    Parameters
    ----------
    K0 : (N, N) sparse matrix
    K1 : (N, N) sparse matrix or None
        None means ``K(shift) = K0`` (only ``shift = 0`` is then meaningful).
    backend : str or backend object, optional
        A direct backend (``"pardiso"``, ``"superlu"``, :class:`SuperLU`,
        :class:`Pardiso`); default :data:`DEFAULT_BACKEND`.
    cache_size : int, optional
        Number of factorizations kept.  With a backend that recycles (PARDISO) the
        cache grows only when shifts recur: a shift not among the last `_SEEN` is
        factorized on the analysis of the least recently used factorization of its
        arithmetic, so a sequence of new shifts (LR-ADI's, RADI's) costs one analysis
        per arithmetic instead of one per slot.  On a convection-diffusion matrix with
        90,000 unknowns an analysis took 0.55 s and a refactorization 0.12 s: the
        eight analyses of a full cache were a fifth of a balanced truncation.
    cache_mb : float, optional
        Memory the kept factorizations may use; the newest is always kept.
    stored_pattern : bool, optional
        Build the pattern on the stored entries of ``K0`` and ``K1``, explicit zeros
        included, instead of their nonzero values: :meth:`refactor` then takes matrices
        that are nonzero there (a convection matrix that is zero at the first velocity).

    Attributes
    ----------
    factorizations : int
        Number of sparse (numerical) factorizations computed so far, rejected ones
        included.
    analyses : int
        Number of symbolic analyses (PARDISO); equals ``factorizations`` for SuperLU.
    refinements : int
        Iterative refinement steps taken so far (each costs one more solve).
    """

    def __init__(
        self,
        K0: SparseMatrix,
        K1: SparseMatrix | None = None,
        *,
        backend: Backend | str | None = None,
        cache_size: int = 8,
        cache_mb: float = 4096,
        stored_pattern: bool = False,
    ) -> None:
        # a backend with factor is a direct one, the only kind this solver drives
        self.backend = cast(DirectBackend, get_backend(backend))
        if not hasattr(self.backend, "factor"):
            raise ValueError(f"ShiftedSolver needs a direct backend, got {self.backend!r}")
        K1 = None if K1 is None else sp.csr_matrix(K1)
        self._pattern = _Pattern(sp.csr_matrix(K0), K1, stored=stored_pattern)
        # (stage, factorization) of the values before refactor()
        self._recycled: list[tuple[int, Any]] = []
        self.shape = K0.shape
        self.cache_size = cache_size
        self.cache_bytes = cache_mb * 2**20
        self.factorizations = 0
        self.analyses = 0
        self.refinements = 0
        # (shift, own_trans, stage) -> (fact, K, norm)
        self._cache: OrderedDict[tuple[Shift, bool, int], tuple[Any, Any, float]] = OrderedDict()
        self._seen: OrderedDict[tuple[Shift, int], None] = OrderedDict()  # (shift, stage)
        rules: list[str | None] = [None]
        if self.backend.orders and self._pattern.zero_diagonal().any():
            rules = ["matched", "complete"]
        self._stages = [(self.backend, rule) for rule in rules]
        if self.backend.name != "superlu":
            self._stages.append((_DIRECT["superlu"], None))
        self._stage = 0

    @property
    def method(self) -> str:
        """The backend in use, with its elimination order: ``"pardiso, complete order"``."""
        backend, rule = self._stages[self._stage]
        return backend.name if rule is None else f"{backend.name}, {rule} order"

    def matrix(self, shift: Shift, trans: bool = False) -> sp.csr_matrix:
        """Return ``K(shift)`` (``trans``: its transpose) as a sparse matrix."""
        return self._pattern.matrix(shift, trans)

    def factor(self, shift: Shift, trans: bool = False) -> None:
        """Factorize ``K(shift)`` now (as :meth:`solve` would), unless it is cached."""
        self._with_fallbacks(shift, lambda: self._entry(shift, trans))

    def refactor(self, K0: SparseMatrix, K1: SparseMatrix | None = None) -> None:
        """Take new values ``K0 + shift K1`` on the same pattern; factorize them anew.

        The cached factorizations are dropped; a backend that recycles (PARDISO) refactors
        them numerically on their symbolic analysis, so a sequence of matrices of one
        pattern (Picard and Newton steps, time steps with a new Jacobian) costs one
        analysis.  The elimination orders and the stage that worked are kept.

        Parameters
        ----------
        K0 : (N, N) sparse matrix
        K1 : (N, N) sparse matrix or None
            As at construction (None exactly when it was None then).

        Raises
        ------
        ValueError
            If an entry lies outside the pattern (see ``stored_pattern``) or ``K1`` is
            given where the family had none, or the reverse.
        """
        if (K1 is None) != (self._pattern.data1 is None):
            raise ValueError(
                "refactor needs K1 exactly when the solver was built with one "
                f"({'without' if self._pattern.data1 is None else 'with'} K1 here)"
            )
        self._pattern.assign(sp.csr_matrix(K0), None if K1 is None else sp.csr_matrix(K1))
        recycles = getattr(self._stages[self._stage][0], "recycles", False)
        kept = [(key[2], entry[0]) for key, entry in self._cache.items()]
        self._recycled = kept if recycles else []
        self._cache.clear()

    def _with_fallbacks(self, shift, attempt):
        """Return ``attempt()``, on the next stage while it raises ``LinAlgError``."""
        start, failures = self._stage, []
        while True:
            try:
                result = attempt()
            except np.linalg.LinAlgError as err:
                failures.append(f"{self.method} ({err})")
                if self._stage + 1 == len(self._stages):
                    self._stage = start
                    if len(failures) == 1:
                        raise
                    raise np.linalg.LinAlgError("; ".join(failures)) from err
                self._stage += 1
                continue
            if self._stage != start:
                # the stage that solved passed the solve check: the result is right
                logger.info(
                    "shift %s: set aside %s; solved with %s, kept for later shifts. The "
                    "results are unaffected: every solve is checked and refined",
                    shift,
                    "; ".join(failures),
                    self.method,
                )
                for key in [key for key in self._cache if key[2] != self._stage]:
                    del self._cache[key]
            return result

    def _entry(self, shift, trans):
        """Return ``(factorization, K, norm, fact_trans, key)`` for the shift, from the cache.

        ``K`` is the matrix solved with (transposed if ``trans``), ``norm`` bounds its
        1- and inf-norms, ``fact_trans`` is the direction the factorization solves in,
        ``key`` its cache key.  Raises ``LinAlgError`` if a factorization in our order
        has perturbed pivots and a later stage is left to try.
        """
        shift = complex(shift)
        shift = shift if shift.imag else shift.real
        backend, rule = self._stages[self._stage]
        own_trans = trans and not backend.transposes
        key = (shift, own_trans, self._stage)
        if key in self._cache:
            self._cache.move_to_end(key)
        else:
            K = self._pattern.matrix(shift, own_trans)
            is_complex = np.iscomplexobj(K.data)
            reuse = self._recycle(is_complex)
            if reuse is None and len(self._cache) >= self.cache_size:
                reuse = self._evict(is_complex)
            elif reuse is None and (shift, self._stage) not in self._seen:
                reuse = self._evict(is_complex, same_only=True)
            self._seen[shift, self._stage] = None
            while len(self._seen) > _SEEN:
                self._seen.popitem(last=False)
            ordering = None if rule is None else self._pattern.ordering(rule)
            fact = backend.factor(K, reuse, ordering=ordering)
            self.factorizations += 1
            self.analyses += getattr(fact, "analyzed", True)
            perturbed = getattr(fact, "perturbed", 0) if getattr(fact, "ordered", False) else 0
            if perturbed and self._stage + 1 < len(self._stages):
                raise np.linalg.LinAlgError(
                    f"{perturbed} pivots perturbed: the {rule} order puts zero pivots on "
                    "this matrix"
                )
            self._cache[key] = (fact, K, self._pattern.norm(shift))
            while (
                len(self._cache) > 1
                and sum(entry[0].nbytes for entry in self._cache.values()) > self.cache_bytes
            ):
                self._cache.popitem(last=False)
        fact, K, norm = self._cache[key]
        fact_trans = trans and not own_trans
        return fact, (K.T if fact_trans else K), norm, fact_trans, key

    def _recycle(self, is_complex):
        """Return a factorization of the values before :meth:`refactor` to recycle, or None.

        One of this stage and arithmetic (a PARDISO analysis is tied to its dtype).
        """
        for k, (stage, fact) in enumerate(self._recycled):
            if stage == self._stage and (fact.dtype == complex) == is_complex:
                return self._recycled.pop(k)[1]
        return None

    def _evict(self, is_complex, same_only=False):
        """Drop the least recently used factorization and return it for recycling, or None.

        For a backend that recycles, one of the same arithmetic as the next is
        preferred: only such a factorization can be recycled (numeric phase on the kept
        symbolic analysis), which halved PARDISO's factorization time on the cylinder
        wake's bordered matrices (0.35 s to 0.16 s at 22k unknowns).  Factorizations of
        another stage are never recycled.  ``same_only``: drop nothing unless one of the
        same arithmetic and stage can be recycled.
        """
        recycles = getattr(self._stages[self._stage][0], "recycles", False)
        same = [
            key
            for key, entry in self._cache.items()
            if key[2] == self._stage and np.iscomplexobj(entry[1].data) == is_complex
        ]
        if same_only and not (recycles and same):
            return None
        if not recycles:
            self._cache.popitem(last=False)
            return None
        key = same[0] if same else next(iter(self._cache))
        fact = self._cache.pop(key)[0]
        return fact if key[2] == self._stage else None

    def solve(self, shift: Shift, X: npt.ArrayLike, trans: bool = False) -> Block:
        """Solve ``K(shift) V = X`` (``trans=False``) or ``K(shift)^T V = X``.

        Parameters
        ----------
        shift : complex
        X : (N,) or (N, k) ndarray
        trans : bool
            Plain (not conjugate) transpose.

        Returns
        -------
        V : ndarray, same shape as X, complex if shift or X is complex.

        Raises
        ------
        numpy.linalg.LinAlgError
            If the matrix is singular or the backward error stays above ``1e-10``, on
            every stage (see the class docstring).
        ValueError
            If X has non-finite entries.
        """
        X = np.asarray(X)
        if not np.all(np.isfinite(X)):  # not the factorization's fault: no fallback
            raise ValueError(
                f"right-hand side has {np.size(X) - np.isfinite(X).sum()} non-finite entries"
            )
        vector = X.ndim == 1
        X = X.reshape(X.shape[0], -1)

        def attempt():
            fact, K, norm, fact_trans, key = self._entry(shift, trans)
            try:
                if np.iscomplexobj(X) and not np.iscomplexobj(K.data):
                    k = X.shape[1]
                    V = self._refined(fact, K, norm, fact_trans, np.hstack([X.real, X.imag]))
                    return V[:, :k] + 1j * V[:, k:]
                return self._refined(fact, K, norm, fact_trans, X.astype(K.dtype))
            except np.linalg.LinAlgError:
                del self._cache[key]  # a factorization that fails its check is not kept
                raise

        V = self._with_fallbacks(shift, attempt)
        return V[:, 0] if vector else V

    def _refined(self, fact, K, norm, fact_trans, X):
        """Solve with iterative refinement.

        Refines while the normwise backward error exceeds a few ulps or the residual
        relative to X exceeds ``1e-13`` (with entries as disparate as a 1e5 Robin
        penalty and a mass matrix, a small backward error can hide a 1e-10 residual
        after PARDISO's pivot perturbation), as long as a step halves the residual.
        A singular matrix can give a tiny backward error with a huge solution, so the
        relative residual is checked as well.
        """
        scale = np.abs(X).max(axis=0)
        V = fact.solve(X, fact_trans).reshape(X.shape)
        R = X - K @ V
        residual = _column_max(R, scale)
        steps = 0
        for _ in range(_REFINE_STEPS):
            err = _column_max(R, norm * np.abs(V).max(axis=0) + scale)
            if err <= _REFINE_ABOVE and residual <= _REFINE_RESIDUAL:
                break
            V_new = V + fact.solve(R, fact_trans).reshape(X.shape)
            R_new = X - K @ V_new
            residual_new = _column_max(R_new, scale)
            if not residual_new <= 0.5 * residual:
                break
            V, R, residual = V_new, R_new, residual_new
            steps += 1
        self.refinements += steps
        err = _column_max(R, norm * np.abs(V).max(axis=0) + scale)
        if not (err <= _FAIL_ABOVE and residual <= _SINGULAR_ABOVE):
            raise np.linalg.LinAlgError(
                f"solve reached backward error {err:.1e} and relative residual "
                f"{residual:.1e} after {steps} refinement steps: the shifted matrix is "
                "singular or numerically singular"
            )
        return V


class DirectSolver:
    """Checked direct solves with one sparse matrix ``K``, refactorizable on its pattern.

    The shift-free case of :class:`ShiftedSolver` (``K1 = None``, shift 0): the same
    backends, elimination orders, fallbacks and checked, refined solves, for a matrix
    that is not part of a shifted family, such as the saddle-point matrices of Picard
    and Newton steps or of a time step.  The pattern is that of the stored entries of
    the first ``K``, explicit zeros included; :meth:`refactor` takes any matrix on it and
    factorizes at once (PARDISO: numerically, on the first symbolic analysis).

    Parameters
    ----------
    K : (N, N) sparse matrix
    backend : str or backend object, optional
        A direct backend, see :class:`ShiftedSolver`.
    """

    def __init__(self, K: SparseMatrix, *, backend: Backend | str | None = None) -> None:
        self._solver = ShiftedSolver(K, None, backend=backend, cache_size=1, stored_pattern=True)
        self.shape = self._solver.shape
        self._solver.factor(0.0)

    @property
    def factorizations(self) -> int:
        """Number of numerical factorizations so far (rejected ones included)."""
        return self._solver.factorizations

    @property
    def analyses(self) -> int:
        """Number of symbolic analyses so far (PARDISO; SuperLU: one per factorization)."""
        return self._solver.analyses

    @property
    def method(self) -> str:
        """The backend in use and its elimination order (see :attr:`ShiftedSolver.method`)."""
        return self._solver.method

    def matrix(self, trans: bool = False) -> sp.csr_matrix:
        """Return ``K`` (``trans``: ``K^T``) as CSR on the pattern."""
        return self._solver.matrix(0.0, trans)

    def refactor(self, K: SparseMatrix) -> None:
        """Factorize a new matrix on the same pattern (ValueError for an entry outside it)."""
        self._solver.refactor(K)
        self._solver.factor(0.0)

    def solve(self, X: npt.ArrayLike, trans: bool = False) -> Block:
        """Return the solution ``V`` of ``K V = X`` (``trans``: ``K^T V = X``), X (N,) or (N, k).

        Raises ``LinAlgError`` if ``K`` is (numerically) singular on every stage.
        """
        return self._solver.solve(0.0, X, trans)


def _column_max(R, scale):
    """Largest columnwise ``|R|_inf / scale`` (0 for zero columns)."""
    return float(np.max(np.abs(R).max(axis=0) / np.where(scale > 0, scale, 1.0)))


# --------------------------------------------------------------------------------------
# Iterative backend
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Krylov:
    r"""FGMRES with a block upper-triangular preconditioner for bordered saddle-point matrices.

    For ``K = [[F, J^T], [J, 0]]``, ``F = A + shift E`` (or transposes), the
    preconditioner is ``[[F, J^T], [0, S]]^{-1}`` with an approximate inverse of the
    velocity block ``F`` (complex for complex shifts) and an approximation of the Schur
    complement ``S = -J F^{-1} J^T``:

    - LSC (least-squares commutator, Elman, Howle, Shadid, Shuttleworth, Tuminaro 2006),
      purely algebraic, ``Q = diag(E)``, ``L = J Q^{-1} J^T``:

      .. math:: S^{-1} \approx -L^{-1} J Q^{-1} F Q^{-1} J^T L^{-1};

    - PCD (pressure convection-diffusion, Kay, Loghin, Wathen 2002), from the pressure
      mass matrix ``Mp``, a pressure Laplacian ``Lp`` (SPD, with the boundary conditions
      PCD needs) and the pressure analogue ``Fp`` of ``A`` (``-(nu Lp + N_p(w))`` for
      ``A = -(nu K + N(w))``):

      .. math:: S^{-1} \approx -M_p^{-1} (F_p + \mathrm{shift}\, M_p) L_p^{-1}.

    - AL (augmented Lagrangian, Benzi and Olshanskii 2006), from ``Mp`` (lumped:
      ``W``) and ``Lp``, with ``gamma > 0``: ``K x = b`` has the same solution as
      ``K_gamma x = b_gamma`` with the velocity block ``F_gamma = F - gamma J^T W^{-1} J``
      (``A`` is negative definite in this package's sign convention) and
      ``b_gamma = (b_v - gamma J^T W^{-1} b_p, b_p)``; its Schur complement has
      ``S_gamma^{-1} = S^{-1} + gamma W^{-1}`` exactly, approximated as for Stokes
      (Cahouet-Chabard) by

      .. math:: S_\gamma^{-1} \approx (\nu + \gamma) W^{-1} - \mathrm{shift}\, L_p^{-1}.

      FGMRES runs on the augmented system, and an outer loop on the true residual of
      ``K`` guarantees ``rtol``.

    ``L`` and ``Lp`` get one smoothed-aggregation V-cycle (pyamg) each, ``Mp`` its lumped
    diagonal.  AL is used for the shifted family when ``gamma > 0`` (``Mp`` and ``Lp``
    given), PCD when ``Mp``, ``Lp``, ``Fp`` are all given, LSC otherwise (and always for
    projections, whose velocity block is ``E``).
    Both keep the high-frequency limit ``S^{-1} \approx -shift (J E^{-1} J^T)^{-1}``
    right, which is what large imaginary shifts need; Cahouet-Chabard does too but fails
    for Oseen.  The outer iteration is right-preconditioned flexible GMRES, so ``rtol``
    bounds the true residual.

    On the cylinder wake with exact velocity solves LSC and PCD need 250-370 iterations
    at shifts with ``|shift| <= 10`` (level 2) and grow with the mesh, AL with
    ``gamma = 0.1`` 13-30 at every shift and level 0-4 (README, "Linear solver
    backends").  ``F_gamma`` is four times denser than ``F`` and its ILU is as large as
    the LU of the bordered matrix, so AL cuts the iterations, not the memory.

    Velocity block: ``velocity="ilu"`` (default) is SuperLU's threshold ILU of ``F``
    (memory about ``fill_factor`` times that of ``F``); ``velocity="amg"`` one pyamg
    smoothed-aggregation V-cycle on ``F`` with Gauss-Seidel on the normal equations as
    smoother (plain Gauss-Seidel diverges on this block).  On the cylinder wake the
    V-cycle is a weak preconditioner for Oseen operators (see README); ILU is the
    robust choice up to the sizes where a direct factorization would fit anyway.

    Parameters
    ----------
    rtol : float
        Relative residual ``|b - K x|_2 / |b|_2`` every column must reach.
    maxiter : int
        FGMRES iterations (total, over restarts) per column.
    restart : int
        Krylov subspace size between restarts.
    Mp, Lp, Fp : (n_p, n_p) sparse matrices, optional
        PCD matrices on the pressure space (AL needs ``Mp`` and ``Lp``).
    gamma : float
        AL augmentation parameter; 0 (default) means no augmentation.
    nu : float
        Viscosity, for the AL Schur complement (negligible for ``gamma >> nu``).
    velocity : {"ilu", "amg"}
    drop_tol, fill_factor : float
        ILU parameters (:func:`scipy.sparse.linalg.spilu`).
    """

    rtol: float = 1e-10
    maxiter: int = 1000
    restart: int = 200
    Mp: sp.spmatrix | None = None
    Lp: sp.spmatrix | None = None
    Fp: sp.spmatrix | None = None
    gamma: float = 0.0
    nu: float = 0.0
    velocity: str = "ilu"
    drop_tol: float = 1e-4
    fill_factor: float = 10.0

    name = "krylov"

    def velocity_inverse(self, F: SparseMatrix) -> Callable[[Block], Block]:
        """Return the approximate inverse of the velocity block F (see ``velocity``)."""
        if self.velocity == "amg":
            return _approximate_inverse(F, "amg", _VELOCITY_AMG)
        options = {"drop_tol": self.drop_tol, "fill_factor": self.fill_factor}
        return _approximate_inverse(F, self.velocity, options)

    def solver(
        self, K0: SparseMatrix, K1: SparseMatrix | None, *, nv: int, cache_size: int = 8
    ) -> KrylovSolver:
        """Return a :class:`KrylovSolver` for the family ``K0 + shift K1`` split at nv."""
        return KrylovSolver(K0, K1, nv=nv, options=self, cache_size=cache_size)


# Velocity block: plain Gauss-Seidel diverges on the P2 Oseen velocity block (residual
# growth 1e4-1e24 per sweep measured on the channel and the cylinder wake), so the
# smoothed-aggregation hierarchy smooths on the normal equations, which always contracts.
_SMOOTHER = ("gauss_seidel_nr", {"sweep": "symmetric"})
_VELOCITY_AMG = {
    "symmetry": "nonsymmetric",
    "presmoother": _SMOOTHER,
    "postsmoother": _SMOOTHER,
    "max_coarse": 500,
    "coarse_solver": "splu",
}


def _approximate_inverse(
    M: SparseMatrix, method: str, options: dict[str, Any] | None = None
) -> Callable[[Block], Block]:
    """Return ``r -> M^{-1} r`` approximately, as a callable (complex where M is).

    ``method``: ``"amg"`` (one V-cycle; ``options`` are pyamg's), ``"ilu"`` (SuperLU's
    threshold ILU; ``options`` are :func:`scipy.sparse.linalg.spilu`'s).
    """
    M = sp.csr_matrix(M)
    if method == "amg":
        import pyamg

        apply = pyamg.smoothed_aggregation_solver(M, **(options or {})).aspreconditioner().matvec
    elif method == "ilu":
        apply = spla.spilu(M.tocsc(), **(options or {})).solve
    else:
        raise ValueError(f"unknown velocity preconditioner {method!r}: use 'ilu' or 'amg'")
    if np.iscomplexobj(M.data):
        return lambda r: apply(r.astype(complex))

    def real_apply(r):
        if np.iscomplexobj(r):
            return apply(np.ascontiguousarray(r.real)) + 1j * apply(np.ascontiguousarray(r.imag))
        return apply(r)

    return real_apply


def _fgmres(K, b, M, *, rtol, restart, maxiter):
    """Right-preconditioned flexible GMRES (Saad 1993) with Givens rotations.

    Minimizes the true residual, so ``rtol`` bounds ``|b - K x|_2 / |b|_2`` directly,
    and ``M`` may change between iterations.  Returns ``(x, iterations, residual)``.
    """
    dtype = np.result_type(K.dtype, b.dtype)
    x = np.zeros(b.shape, dtype)
    bnorm = np.linalg.norm(b)
    if bnorm == 0:
        return x, 0, 0.0
    r, beta, iterations = b.astype(dtype), bnorm, 0
    while beta > rtol * bnorm and iterations < maxiter:
        V = np.zeros((restart + 1, b.size), dtype)
        Z = np.zeros((restart, b.size), dtype)
        H = np.zeros((restart + 1, restart), dtype)
        c, s = np.zeros(restart), np.zeros(restart, dtype)
        g = np.zeros(restart + 1, dtype)
        V[0], g[0] = r / beta, beta
        for j in range(restart):
            Z[j] = M(V[j])
            w = K @ Z[j]
            for i in range(j + 1):  # modified Gram-Schmidt
                H[i, j] = np.vdot(V[i], w)
                w = w - H[i, j] * V[i]
            H[j + 1, j] = np.linalg.norm(w)
            if H[j + 1, j] > 0:
                V[j + 1] = w / H[j + 1, j]
            for i in range(j):
                H[i, j], H[i + 1, j] = (
                    c[i] * H[i, j] + s[i] * H[i + 1, j],
                    -np.conj(s[i]) * H[i, j] + c[i] * H[i + 1, j],
                )
            a, h = H[j, j], H[j + 1, j]
            t = np.hypot(abs(a), abs(h))
            c[j], s[j] = (abs(a) / t, (a / abs(a)) * np.conj(h) / t) if abs(a) else (0.0, 1.0)
            H[j, j], H[j + 1, j] = c[j] * a + s[j] * h, 0.0
            g[j], g[j + 1] = c[j] * g[j], -np.conj(s[j]) * g[j]
            iterations += 1
            if abs(g[j + 1]) <= rtol * bnorm or iterations >= maxiter:
                break
        k = j + 1
        y = np.linalg.solve(np.triu(H[:k, :k]), g[:k])
        x = x + Z[:k].T @ y
        r = b - K @ x
        beta = np.linalg.norm(r)
    return x, iterations, beta / bnorm


class KrylovSolver:
    """Preconditioned FGMRES solves of ``K(shift) = K0 + shift K1`` (see :class:`Krylov`).

    Parameters
    ----------
    K0, K1 : (N, N) sparse matrices
        ``K0 = [[A, J^T], [J, 0]]``, ``K1 = [[E, 0], [0, 0]]`` or None (``K(shift) = K0``).
    nv : int
        Size of the velocity block (``N`` for a pencil without constraints).
    options : Krylov
    cache_size : int
        Preconditioners (one per shift and ``trans``) kept.

    Attributes
    ----------
    factorizations : int
        Preconditioner setups (ILU or AMG of the velocity block ``F``) so far.
    iterations : list of int
        FGMRES iterations of every column solved so far.
    """

    def __init__(
        self,
        K0: SparseMatrix,
        K1: SparseMatrix | None,
        *,
        nv: int,
        options: Krylov | None = None,
        cache_size: int = 8,
    ) -> None:
        self.options = Krylov() if options is None else options
        K0 = sp.csr_matrix(K0)
        self.shape = K0.shape
        self.nv = nv
        self.K0, self.K1 = K0, None if K1 is None else sp.csr_matrix(K1)
        self.A = K0[:nv, :nv]
        self.E = None if self.K1 is None else self.K1[:nv, :nv]
        self.J = K0[nv:, :nv]
        self.cache_size = cache_size
        self.factorizations = 0
        self.iterations: list[int] = []
        # (shift, trans) -> (preconditioner, matrix solved with)
        self._cache: OrderedDict[tuple[Shift, bool], tuple[Callable[[Block], Block], Any]] = (
            OrderedDict()
        )
        opt = self.options
        self._al = K1 is not None and opt.gamma > 0
        if self._al and (opt.Mp is None or opt.Lp is None):
            raise ValueError("Krylov(gamma > 0) needs the pressure matrices Mp and Lp")
        self._pcd = K1 is not None and all(M is not None for M in (opt.Mp, opt.Lp, opt.Fp))
        if self.J.shape[0] == 0:
            return
        if self._al or self._pcd:
            assert opt.Mp is not None and opt.Lp is not None  # both needed by AL and PCD
            self._W = np.asarray(abs(opt.Mp).sum(axis=1)).ravel()  # lumped pressure mass

            self._Lp_inv = _approximate_inverse(opt.Lp, "amg")
        if self._al:
            self._G = (self.J.T @ sp.diags(1 / self._W) @ self.J).tocsr()
            zero = sp.csr_matrix((self.J.shape[0],) * 2)
            self._augmentation = (opt.gamma * sp.block_diag([self._G, zero])).tocsr()
        elif not self._pcd:
            Q = (self.A if self.E is None else self.E).diagonal()
            self._Qinv = sp.diags(1 / Q)
            self._L_inv = _approximate_inverse(self.J @ self._Qinv @ self.J.T, "amg")

    def matrix(self, shift: Shift, trans: bool = False) -> sp.csr_matrix:
        """Return ``K(shift)`` (``trans``: its transpose) as a sparse matrix."""
        K = self.K0 if self.K1 is None or shift == 0 else self.K0 + shift * self.K1
        return K.T.tocsr() if trans else K

    def _schur_inv(self, shift, F, trans):
        """Return ``r_p -> S^{-1} r_p`` for the Schur complement approximation."""
        opt = self.options
        if self._al:
            c = opt.nu + opt.gamma
            return lambda r: c * r / self._W - shift * self._Lp_inv(r)
        if self._pcd:
            Fp = opt.Fp.T if trans else opt.Fp
            Fp = (Fp + shift * opt.Mp).tocsr()
            if trans:
                return lambda r: -self._Lp_inv(Fp @ (r / self._W))
            return lambda r: -(Fp @ self._Lp_inv(r)) / self._W
        J, Qinv = self.J, self._Qinv
        middle = (J @ Qinv @ F @ Qinv @ J.T).tocsr()
        return lambda r: -self._L_inv(middle @ self._L_inv(r))

    def _preconditioner(self, shift, trans):
        key = (shift, trans)
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        F = self.A if self.E is None or shift == 0 else self.A + shift * self.E
        F = sp.csr_matrix(F.T if trans else F)
        K = self.matrix(shift, trans)
        if self._al:  # the augmented system K_gamma and its velocity block F_gamma
            F = F - self.options.gamma * self._G
            K = K - self._augmentation
        F_inv = self.options.velocity_inverse(F)
        self.factorizations += 1
        nv = self.nv
        if self.J.shape[0] == 0:
            apply = F_inv
        else:
            S_inv = self._schur_inv(shift, F, trans)
            Jt = self.J.T.tocsr()

            def apply(r):
                y = S_inv(r[nv:])
                return np.concatenate([F_inv(r[:nv] - Jt @ y), y])

        self._cache[key] = apply, K
        if len(self._cache) > self.cache_size:
            self._cache.popitem(last=False)
        return apply, K

    def solve(self, shift: Shift, X: npt.ArrayLike, trans: bool = False) -> Block:
        """Solve ``K(shift) V = X`` (or its plain transpose) column by column with FGMRES.

        Raises
        ------
        KrylovConvergenceError
            If a column does not reach ``rtol``; carries the iterate and its residual.
        """
        shift = complex(shift)
        shift = shift if shift.imag else shift.real
        X = np.asarray(X)
        vector = X.ndim == 1
        X = X.reshape(X.shape[0], -1)
        K = self.matrix(shift, trans)
        M, K_solved = self._preconditioner(shift, trans)
        opt = self.options
        V = np.zeros(X.shape, dtype=np.result_type(K.dtype, X.dtype))
        for j in range(X.shape[1]):
            V[:, j], its, res = self._column(K, K_solved, M, X[:, j])
            self.iterations.append(its)
            logger.info(
                "krylov shift %s column %d: %d iterations, residual %.1e", shift, j, its, res
            )
            if not res <= opt.rtol:
                raise KrylovConvergenceError(
                    f"FGMRES reached relative residual {res:.1e} > rtol = {opt.rtol:.0e} "
                    f"after {its} iterations at shift {shift} (raise maxiter or use a direct "
                    "backend)",
                    V[:, 0] if vector else V,
                    res,
                )
        return V[:, 0] if vector else V

    def _column(self, K, K_solved, M, b):
        """FGMRES on ``K_solved`` (``K`` or ``K_gamma``) until ``|b - K x| <= rtol |b|``.

        Returns ``(x, iterations, relative residual)``.
        """
        opt, nv = self.options, self.nv
        bnorm = np.linalg.norm(b)
        x, r, its, res = 0, b, 0, 1.0 if bnorm else 0.0
        while res > opt.rtol and its < opt.maxiter:
            rhs = r.copy()
            if self._al:
                rhs[:nv] -= opt.gamma * (self.J.T @ (r[nv:] / self._W))
            # the augmented residual differs from r: solve to half the tolerance
            rtol = min(0.5, 0.5 * opt.rtol * bnorm / np.linalg.norm(rhs))
            step, k, _ = _fgmres(
                K_solved, rhs, M, rtol=rtol, restart=opt.restart, maxiter=opt.maxiter - its
            )
            x, its = x + step, its + k
            r = b - K @ x
            res = np.linalg.norm(r) / bnorm
        return (x if its else np.zeros(b.shape, np.result_type(K.dtype, b.dtype))), its, res


def shifted_solver(
    K0: SparseMatrix,
    K1: SparseMatrix | None = None,
    *,
    backend: Backend | str | None = None,
    nv: int | None = None,
    cache_size: int = 8,
) -> ShiftedSolver | KrylovSolver:
    """Return the solver of ``K0 + shift K1`` that the backend builds.

    Parameters
    ----------
    K0, K1 : (N, N) sparse matrices (K1 may be None)
    backend : str or backend object, optional
        See :func:`get_backend`.
    nv : int, optional
        Velocity block size of a bordered family (default ``N``); iterative backends
        need it.
    cache_size : int

    Returns
    -------
    ShiftedSolver or KrylovSolver
        Both offer ``solve(shift, X, trans)``, ``matrix(shift, trans)`` and
        ``factorizations``.
    """
    backend = get_backend(backend)
    if hasattr(backend, "factor"):
        return ShiftedSolver(K0, K1, backend=backend, cache_size=cache_size)
    return backend.solver(K0, K1, nv=K0.shape[0] if nv is None else nv, cache_size=cache_size)
