r"""Semi-explicit index-1 descriptor systems as the ODE of their differential states.

The system

.. math:: \begin{bmatrix} E_{11} & 0 \\ 0 & 0 \end{bmatrix}
          \begin{bmatrix} \dot x_1 \\ \dot x_2 \end{bmatrix}
          = \begin{bmatrix} A_{11} & A_{12} \\ A_{21} & A_{22} \end{bmatrix}
          \begin{bmatrix} x_1 \\ x_2 \end{bmatrix}
          + \begin{bmatrix} B_1 \\ B_2 \end{bmatrix} u, \qquad
          y = \begin{bmatrix} C_1 & C_2 \end{bmatrix} x,

with ``A22`` invertible has the algebraic states ``x2 = -A22^{-1} (A21 x1 + B2 u)`` and
is the ODE ``E11 x1' = S x1 + B_hat u``, ``y = C_hat x1 + D u`` with

.. math:: S = A_{11} - A_{12} A_{22}^{-1} A_{21}, \quad
          \hat B = B_1 - A_{12} A_{22}^{-1} B_2, \quad
          \hat C = C_1 - C_2 A_{22}^{-1} A_{21}, \quad
          D = -C_2 A_{22}^{-1} B_2.

`Index1Pencil` is the pencil ``(E11, S)`` of the protocol (lowrank/pencils.py) on the
``n1`` differential states, and never forms ``S`` (dense in general): a shifted solve is
one sparse solve with the full block matrix

.. math:: \begin{bmatrix} A_{11} + s E_{11} & A_{12} \\ A_{21} & A_{22} \end{bmatrix}
          \begin{bmatrix} V \\ W \end{bmatrix} = \begin{bmatrix} X \\ 0 \end{bmatrix},
          \qquad V = (S + s E_{11})^{-1} X,

and products with ``S`` solve with one factorization of ``A22``, kept.

Feedthrough: the Riccati and Lyapunov solvers of the package solve the equations of
systems without ``D`` (with ``D != 0`` the LQG and H-inf Riccati equations are other
equations), so `Index1Pencil.system`, which gives them ``B_hat`` and ``C_hat``, refuses
a system whose ``D`` is not zero: use inputs with ``B2 = 0`` or outputs with ``C2 = 0``.
`Index1Pencil.descriptor_system` keeps ``D`` in the transfer function
``G(s) = C_hat (s E11 - S)^{-1} B_hat + D`` (that of the full system), e.g. for
`lowrank.hinf.hinf_norm`.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from ._typing import Block, Shift, SparseMatrix
from .linsolve import Backend, DirectSolver, get_direct_backend, shifted_solver
from .pencils import (
    _CachedSolves,
    _check_block,
    _check_matrix,
    _check_shift,
    _identity,
    _square_size,
    digest,
)
from .transfer import DescriptorSystem

__all__ = ["Index1Pencil"]

# D = -C2 A22^{-1} B2 counts as zero below this fraction of |C2| |A22^{-1} B2| (rounding)
_ZERO_FEEDTHROUGH = 1e-12


class Index1Pencil(_CachedSolves):
    r"""Pencil ``(E11, A11 - A12 A22^{-1} A21)`` of a semi-explicit index-1 system.

    The ODE on the differential states ``x1`` (see the module docstring), of size
    ``n = n1``; the Schur complement is applied and solved with, never formed.

    The matrices are read-only: build a new pencil to change them (the blocks are the
    pencil's own CSR copies with ``writeable=False`` arrays, as for
    `lowrank.pencils.SparsePencil`).

    Parameters
    ----------
    E11 : (n1, n1) sparse matrix or None
        Mass matrix of the differential states, nonsingular; None for the identity.
    A11 : (n1, n1) sparse matrix
    A12 : (n1, n2) sparse matrix
    A21 : (n2, n1) sparse matrix
    A22 : (n2, n2) sparse matrix
        Nonsingular (the system has index 1), ``n2 >= 1``.
    backend : str or backend object, optional
        A direct backend (``"pardiso"``, ``"superlu"`` or a backend object, see
        :func:`lowrank.linsolve.get_backend`) for the shifted solves with the block
        matrix and the solves with ``A22``; default the fastest installed one.
    cache_size : int, optional
        Factorizations of the shifted block matrix kept for reuse.

    Attributes
    ----------
    n, n2 : int
        Numbers of differential and algebraic states.
    backend : backend object
        The backend the solves use (``backend`` resolved by
        :func:`lowrank.linsolve.get_backend`).

    Raises
    ------
    ValueError
        For the Krylov backend (its preconditioners are those of saddle-point matrices,
        whose ``(2, 2)`` block is zero) or a singular ``A22`` (checked with one solve).
    """

    def __init__(
        self,
        E11: SparseMatrix | None,
        A11: SparseMatrix,
        A12: SparseMatrix,
        A21: SparseMatrix,
        A22: SparseMatrix,
        *,
        backend: Backend | str | None = None,
        cache_size: int = 8,
    ) -> None:
        n1, n2 = _square_size(A11, "A11"), _square_size(A22, "A22")
        if n2 == 0:
            raise ValueError("A22 is empty: a system without algebraic states is a SparsePencil")
        self.n, self.n2 = n1, n2
        self.E11 = _identity(n1) if E11 is None else _check_matrix("E11", E11, (n1, n1))
        self.A11 = _check_matrix("A11", A11, (n1, n1))
        self.A12 = _check_matrix("A12", A12, (n1, n2))
        self.A21 = _check_matrix("A21", A21, (n2, n1))
        self.A22 = _check_matrix("A22", A22, (n2, n2))
        self.dtype = np.dtype(np.float64)
        self.backend = get_direct_backend(
            backend,
            "Index1Pencil",
            "the Krylov preconditioners assume the zero (2, 2) block of a saddle-point "
            "matrix, and A22 is not zero",
        )
        try:
            self._A22 = DirectSolver(self.A22, backend=self.backend)
            self._A22.solve(np.random.default_rng(0).standard_normal(n2))
        except np.linalg.LinAlgError as err:
            raise ValueError(
                "A22 is singular: the system is not of index 1 (the algebraic equations "
                f"do not determine x2): {err}"
            ) from err
        block = sp.bmat([[self.A11, self.A12], [self.A21, self.A22]], format="csr")
        mass = sp.bmat([[self.E11, None], [None, sp.csr_matrix((n2, n2))]], format="csr")
        self._solver = shifted_solver(
            block, mass, backend=self.backend, nv=n1, cache_size=cache_size
        )

    def _matrices(self) -> tuple[sp.csr_matrix, ...]:
        return self.E11, self.A11, self.A12, self.A21, self.A22

    @property
    def factorizations(self) -> int:
        """Sparse factorizations so far: the shifted block matrices' and ``A22``'s one."""
        return self._solver.factorizations + self._A22.factorizations

    @cached_property
    def fingerprint(self) -> str:
        """sha256 digest of the pencil's kind and blocks (see `lowrank.pencils.fingerprint`)."""
        return digest(type(self).__name__, *self._matrices())

    def apply_A(self, X: npt.ArrayLike, trans: bool = False) -> Block:
        """Return ``S X`` (``trans``: ``S^T X``), ``S = A11 - A12 A22^{-1} A21``."""
        X = _check_block(X, self.n)
        if trans:
            return self.A11.T @ X - self.A21.T @ self._A22.solve(self.A12.T @ X, trans=True)
        return self.A11 @ X - self.A12 @ self._A22.solve(self.A21 @ X)

    def apply_E(self, X: npt.ArrayLike, trans: bool = False) -> Block:
        """Return ``E11 X`` or ``E11^T X``."""
        X = _check_block(X, self.n)
        return (self.E11.T if trans else self.E11) @ X

    def solve_shifted(self, shift: Shift, X: npt.ArrayLike, trans: bool = False) -> Block:
        """Return ``(S + shift E11)^{-1} X`` (``trans``: transposed) by the block solve."""
        X = _check_block(X, self.n)
        padded = np.concatenate([X, np.zeros((self.n2,) + X.shape[1:], X.dtype)])
        return self._solver.solve(_check_shift(shift), padded, trans)[: self.n]

    def project(self, X: npt.ArrayLike, trans: bool = False) -> Block:
        """Return X: the ODE on ``x1`` needs no projection."""
        return _check_block(X, self.n)

    def _reduced(self, B: npt.ArrayLike, C: npt.ArrayLike) -> tuple[Block, Block, Block, float]:
        """Return ``(B_hat, C_hat, D)`` of the full ``B`` and ``C`` (module docstring).

        And the largest entry of ``|C2| |A22^{-1} B2|``, the scale of D's rounding errors.
        """
        N = self.n + self.n2
        B, C = (np.asarray(sp.csr_matrix(M).toarray() if sp.issparse(M) else M) for M in (B, C))
        if B.ndim != 2 or B.shape[0] != N:
            raise ValueError(
                f"B has shape {B.shape}, expected ({N}, m): rows [B1; B2] for the "
                f"n1 + n2 = {self.n} + {self.n2} states"
            )
        if C.ndim != 2 or C.shape[1] != N:
            raise ValueError(
                f"C has shape {C.shape}, expected (p, {N}): columns [C1, C2] for the "
                f"n1 + n2 = {self.n} + {self.n2} states"
            )
        for name, M in (("B", B), ("C", C)):
            if np.iscomplexobj(M) or not np.issubdtype(M.dtype, np.number):
                raise ValueError(f"{name} must be a real array, got dtype {M.dtype}")
            if not np.all(np.isfinite(M)):
                raise ValueError(f"{name} has non-finite entries")
        B, C = B.astype(float), C.astype(float)
        B1, B2 = B[: self.n], B[self.n :]
        C1, C2 = C[:, : self.n], C[:, self.n :]
        W = self._A22.solve(B2)  # A22^{-1} B2, (n2, m)
        B_hat = B1 - self.A12 @ W
        C_hat = C1 - (self.A21.T @ self._A22.solve(C2.T, trans=True)).T
        return B_hat, C_hat, -C2 @ W, float((np.abs(C2) @ np.abs(W)).max(initial=0.0))

    def system(self, B: npt.ArrayLike, C: npt.ArrayLike) -> tuple[Block, Block]:
        """Return the ODE's ``B_hat`` and ``C_hat`` for the Riccati and Lyapunov solvers.

        ``B_hat = B1 - A12 A22^{-1} B2`` and ``C_hat = C1 - C2 A22^{-1} A21`` by ``m``
        solves and ``p`` transposed solves with ``A22``.

        Parameters
        ----------
        B : (n1 + n2, m) array_like
            ``[B1; B2]``.
        C : (p, n1 + n2) array_like
            ``[C1, C2]``.

        Returns
        -------
        B_hat : (n1, m) ndarray
        C_hat : (p, n1) ndarray

        Raises
        ------
        ValueError
            For shapes that do not fit, complex or non-finite entries, or a feedthrough
            ``D = -C2 A22^{-1} B2`` that is not zero (beyond rounding: ``1e-12`` of
            ``|C2| |A22^{-1} B2|``), which the solvers cannot take; `descriptor_system`
            keeps it.
        """
        B_hat, C_hat, D, scale = self._reduced(B, C)
        if np.abs(D).max(initial=0.0) > _ZERO_FEEDTHROUGH * scale:
            raise ValueError(
                f"the system has the feedthrough D = -C2 A22^-1 B2 with max |D| = "
                f"{np.abs(D).max():.3e}, and the Riccati and Lyapunov solvers take no D: "
                "use inputs with B2 = 0 or outputs with C2 = 0 (descriptor_system(B, C) "
                "keeps D for transfer functions and H-inf norms)"
            )
        return B_hat, C_hat

    def descriptor_system(self, B: npt.ArrayLike, C: npt.ArrayLike) -> DescriptorSystem:
        """Return the transfer function ``C_hat (s E11 - S)^{-1} B_hat + D`` of the system.

        Parameters
        ----------
        B : (n1 + n2, m) array_like
        C : (p, n1 + n2) array_like

        Returns
        -------
        DescriptorSystem
            On this pencil, with ``B_hat``, ``C_hat`` and ``D = -C2 A22^{-1} B2``: the
            transfer function of the full index-1 system.
        """
        B_hat, C_hat, D, _ = self._reduced(B, C)
        return DescriptorSystem(self, B_hat, C_hat, D)
