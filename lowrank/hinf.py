r"""H-infinity norms of descriptor systems, small dense and large sparse.

.. math:: \|G\|_{\mathcal H_\infty} = \sup_{\omega \in \mathbb R}
          \sigma_{\max}\big(G(i\omega)\big), \qquad G(s) = C (sE - A)^{-1} B + D.

- `dense_hinf_norm`: the Hamiltonian level-set method of Boyd and Balakrishnan (1990)
  and Bruinsma and Steinbuch (1990) for small systems with nonsingular ``E``.
- `hinf_norm`: large sparse systems over the pencil protocol (`DescriptorSystem`,
  differences of systems as `SystemSum`), by the greedy subspace method with two-sided
  Hermite interpolation of Aliyev, Benner, Mengi, Schwerdtner and Voigt (2017), "Large-
  scale computation of L-infinity norms by a greedy subspace method", SIAM J. Matrix
  Anal. Appl. 38(4), with seeds from a coarse grid and from eigenvalues near the axis,
  a check of the reduced model's secondary peaks against the full model, and a Newton
  polish of the peak on the full model.
"""

from __future__ import annotations

import dataclasses
import logging
import time
import warnings
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.linalg as sla
import scipy.optimize as sopt
import scipy.sparse.linalg as spla

from ._checks import check_band, check_count, check_tolerance
from ._typing import Array, Block
from .eigs import rightmost_eigenvalues
from .errors import HinfConvergenceError, UncertifiedError, UnstableSystemError
from .levelset import LevelCrossings, level_crossings
from .stability import StabilityResult, require_stable
from .transfer import DenseSystem, DescriptorSystem, SystemSum, sample_frequencies

__all__ = [
    "DenseHinfResult",
    "HinfResult",
    "dense_hinf_norm",
    "hinf_norm",
]

logger = logging.getLogger(__name__)

_EPS = np.finfo(float).eps


# ----------------------------------------------------------------------------------------
# Dense: Hamiltonian level sets


@dataclass(frozen=True)
class DenseHinfResult:
    """Result of `dense_hinf_norm`.

    Attributes
    ----------
    norm : float
        ``sigma_max(G(i peak_frequency))``, within ``2 rtol`` (relative) of the norm.
    peak_frequency : float
        Where the norm is attained (``inf`` if at infinity).
    upper_bound : float
        A level ``gamma >= norm`` without imaginary Hamiltonian eigenvalues (``nan`` if
        the iteration stopped for lack of progress).
    iterations : int
        Hamiltonian eigenvalue problems solved.
    """

    norm: float
    peak_frequency: float
    upper_bound: float
    iterations: int


def _hamiltonian(system, gamma):
    r"""Return the pencil ``(H, N)`` whose imaginary eigenvalues ``i w`` mark ``gamma``.

    ``gamma`` is a singular value of ``G(i w)`` iff ``i w`` is an eigenvalue of

    .. math:: H = \begin{bmatrix} A & 0 \\ 0 & -A^T \end{bmatrix}
              - \begin{bmatrix} B & 0 \\ 0 & -C^T \end{bmatrix}
                \begin{bmatrix} D & -\gamma I \\ -\gamma I & D^T \end{bmatrix}^{-1}
                \begin{bmatrix} C & 0 \\ 0 & B^T \end{bmatrix},
              \qquad N = \mathrm{diag}(E, E^T),

    (eliminate ``u, y`` from ``G u = gamma y``, ``G^H y = gamma u``).
    """
    A, B, C, D, E = system.A, system.B, system.C, system.D, system.E
    n, m, p = system.n, system.m, system.p
    Q = np.block([[D, -gamma * np.eye(p)], [-gamma * np.eye(m), D.T]])
    left = np.block([[B, np.zeros((n, p))], [np.zeros((n, m)), -C.T]])
    right = np.block([[C, np.zeros((p, n))], [np.zeros((m, n)), B.T]])
    H = np.block([[A, np.zeros((n, n))], [np.zeros((n, n)), -A.T]])
    H -= left @ np.linalg.solve(Q, right)
    N = None if E is None else sla.block_diag(E, E.T)
    return H, N


def _imaginary_frequencies(system, gamma):
    """Return the frequencies ``w >= 0`` where ``gamma`` may be a singular value.

    Also returns how many eigenvalues pass a strict test (``|Re| <= 1e-8 |lambda|``):
    none means ``gamma`` is above the norm.
    """
    n = system.n
    H, N = _hamiltonian(system, gamma)
    if N is not None and system.E_condition <= 1e4:
        # With a well-conditioned E the standard eigenproblem is about 3x cheaper than QZ.
        H, N = (
            np.vstack(
                [sla.lu_solve(system.E_lu, H[:n]), sla.lu_solve(system.E_lu, H[n:], trans=1)]
            ),
            None,
        )
    lam = sla.eigvals(H, N, overwrite_a=True, check_finite=False)
    lam = lam[np.isfinite(lam)]
    if lam.size == 0:
        return np.zeros(0), 0
    scale = np.max(np.abs(lam))
    # A loose test is safe: a false crossing only splits an interval, the midpoint test
    # decides; a missed one would lose a peak.  Near a peak the two crossings are a
    # near-double eigenvalue, which an ill-conditioned E (reduced models) moves off the
    # axis by about sqrt(eps cond(E)).
    distance = np.abs(lam.real) - 1e-11 * scale
    imag = distance <= 1e-4 * np.abs(lam)
    strict = int(np.count_nonzero(distance <= 1e-8 * np.abs(lam)))
    return np.unique(np.abs(lam[imag].imag)), strict


def _check_poles(poles, require_stable):
    """Raise for poles right of (or on) the imaginary axis."""
    if poles.size == 0:
        return
    margin = 100 * _EPS * max(np.max(np.abs(poles)), 1e-300)
    if require_stable:
        bad = poles[poles.real >= -margin]
        if bad.size:
            raise UnstableSystemError(
                f"the system is not stable: {bad.size} pole(s) on or right of the imaginary "
                f"axis (rightmost {bad[np.argmax(bad.real)]:.6g}); the H-inf norm is "
                "infinite. Stabilize the system first (e.g. by a feedback)"
            )
    else:
        bad = poles[np.abs(poles.real) <= margin]
        if bad.size:
            raise UnstableSystemError(
                f"pole {bad[0]:.6g} on the imaginary axis: the L-inf norm is infinite"
            )


def _level_set(system, *, rtol, maxiter=50, require_stable=True, extra=()):
    """Boyd-Balakrishnan / Bruinsma-Steinbuch on a `DenseSystem`; see `dense_hinf_norm`.

    ``extra`` are frequencies added to the test frequencies of the starting level.
    """
    _check_poles(system.poles, require_stable)
    d_norm = np.linalg.norm(system.D, 2) if system.D.size else 0.0
    if system.n == 0 or system.m == 0 or system.p == 0:
        return DenseHinfResult(d_norm, np.inf, d_norm, 0)
    # Starting level: many cheap evaluations (numba kernel) at the frequencies the poles
    # suggest (Bruinsma-Steinbuch's test frequencies) and on a log grid around them.
    poles = system.poles
    mags = np.abs(poles[np.abs(poles) > 0])
    lo, hi = (mags.min(), mags.max()) if mags.size else (1.0, 1.0)
    tests = np.concatenate(
        [[0.0], np.abs(poles.imag), mags, np.geomspace(lo / 10, hi * 10, 200), extra]
    )
    values = system.sigma_max(tests)
    k = int(np.argmax(values))
    gamma_lb, peak = float(values[k]), float(tests[k])
    bracket = None
    if d_norm >= gamma_lb:
        gamma_lb, peak = d_norm, np.inf
    if gamma_lb == 0.0:
        return DenseHinfResult(0.0, 0.0, 0.0, 0)
    upper = np.nan
    iterations = 0
    while iterations < maxiter:
        iterations += 1
        gamma = (1 + 2 * rtol) * gamma_lb
        omegas, strict = _imaginary_frequencies(system, gamma)
        if omegas.size == 0:
            upper = gamma
            break
        edges = np.concatenate([[0.0], omegas])
        mids = 0.5 * (edges[:-1] + edges[1:])
        vals = system.sigma_max(mids)
        j = int(np.argmax(vals))
        if vals[j] <= gamma_lb:
            upper = gamma if strict == 0 else np.nan
            break
        gamma_lb, peak, bracket = float(vals[j]), float(mids[j]), (edges[j], edges[j + 1])
    if iterations == maxiter and np.isnan(upper):
        warnings.warn(
            f"level-set iteration stopped after {maxiter} iterations",
            RuntimeWarning,
            stacklevel=3,
        )
    # The norm is within 2 rtol; locate the peak frequency more sharply in its bracket.
    if bracket is not None and bracket[1] > bracket[0]:
        res = sopt.minimize_scalar(
            lambda w: -system.sigma_max(np.array([w]))[0],
            bounds=bracket,
            method="bounded",
            options={"xatol": 1e-12 * max(bracket[1], 1e-300)},
        )
        if -res.fun > gamma_lb:
            gamma_lb, peak = float(-res.fun), float(res.x)
    return DenseHinfResult(gamma_lb, peak, upper, iterations)


def dense_hinf_norm(
    A: npt.ArrayLike,
    B: npt.ArrayLike,
    C: npt.ArrayLike,
    D: npt.ArrayLike | None = None,
    E: npt.ArrayLike | None = None,
    *,
    rtol: float = 1e-10,
    maxiter: int = 50,
    require_stable: bool = True,
) -> DenseHinfResult:
    r"""H-inf norm of a small dense descriptor system by Hamiltonian level sets.

    The level-set method of Boyd and Balakrishnan (1990) with the test frequencies of
    Bruinsma and Steinbuch (1990): starting from a lower bound ``gamma_lb`` (``G`` at
    ``0``, at the poles' frequencies and on a grid), the level ``gamma = (1 + 2 rtol)
    gamma_lb`` is crossed by ``sigma(G(i w))`` exactly at the imaginary eigenvalues
    ``i w`` of a Hamiltonian pencil of order ``2n``; ``G`` is evaluated at the midpoints
    of the crossings and the largest value becomes the new ``gamma_lb`` (quadratic
    convergence), until no crossing is left.

    Parameters
    ----------
    A : (n, n) array_like
    B : (n, m) array_like
    C : (p, n) array_like
    D : (p, m) array_like, optional
    E : (n, n) array_like, optional
        Nonsingular; None means the identity.
    rtol : float
        Relative accuracy of the norm, in (0, 1).
    maxiter : int
    require_stable : bool
        If False, compute the L-inf norm of a system without imaginary-axis poles.

    Returns
    -------
    DenseHinfResult

    Raises
    ------
    UnstableSystemError
        If a pole lies on or right of the imaginary axis (``require_stable``).
    ValueError
        For mismatched shapes, a singular ``E`` or ``rtol`` outside ``(0, 1)``.

    Examples
    --------
    >>> from lowrank import dense_hinf_norm
    >>> from lowrank.gallery import fdm_convection_diffusion
    >>> A, B, C = fdm_convection_diffusion(20)
    >>> round(dense_hinf_norm(A.toarray(), B, C).norm, 6)
    0.571284
    """
    rtol = check_tolerance(rtol, "rtol")
    system = A if isinstance(A, DenseSystem) else DenseSystem(A, B, C, D, E)
    return _level_set(system, rtol=rtol, maxiter=maxiter, require_stable=require_stable)


# ----------------------------------------------------------------------------------------
# Large-scale: eigenvalues near a point, projection bases, the subspace method


def _eigenvalues_near(pencil, center, *, k=6):
    """Eigenvalues of the pencil nearest ``center`` (`lowrank.eigs`), [] if ARPACK fails."""
    try:
        return rightmost_eigenvalues(
            pencil,
            k=k,
            shifts=(center,),
            tol=1e-8,
            maxiter=300,
            return_eigenvectors=False,
        ).eigenvalues
    except spla.ArpackNoConvergence as err:
        logger.info("hinf: Arnoldi near %s did not converge (%s); check skipped", center, err)
        return np.zeros(0, dtype=complex)


def _real_block(Z):
    """Columns of real and imaginary parts, zero columns dropped."""
    Z = np.asarray(Z)
    if np.iscomplexobj(Z):
        Z = np.hstack([Z.real, Z.imag])
    norms = np.linalg.norm(Z, axis=0)
    keep = norms > 0
    return Z[:, keep] / norms[keep]


def _new_directions(pencil, Q, X, tol=1e-11):
    """Orthonormal new directions of ``span(Pi X)`` in ``ker J`` not in ``span(Q)``.

    Parameters
    ----------
    pencil : Pencil
        Its ``project(., trans=True)`` is ``Pi``.
    Q : (n, r) ndarray
        Orthonormal, in ``ker J``.
    X : (n, k) ndarray
        Columns of unit norm.
    tol : float
        Directions whose part orthogonal to ``span(Q)`` is below ``tol`` are not new.
        It bounds the interpolation error relative to the terms of a sum, not to the
        sum: at ``1e-8`` the cylinder wake's coprime-factor difference (terms of norm 1,
        difference 1e-4) stalled with the reduced model 5.5e-5 (relative) off at its
        peak sample; at ``1e-11`` it converged.

    Returns
    -------
    (n, j) ndarray
        Orthonormal, orthogonal to ``Q``, most significant first.
    """
    if X.shape[1] == 0:
        return X

    def orthonormal(X, tol):
        for _ in range(2):  # classical Gram-Schmidt, twice
            X = X - Q @ (Q.T @ X)
        U, s, _ = np.linalg.svd(X, full_matrices=False)
        U = U[:, s > tol]
        return U - Q @ (Q.T @ U)

    # Round-off outside ker J of a nearly dependent vector survives the orthogonalization
    # as a "new" direction, which Pi then maps back into span(Q): W^T E V turns singular
    # (a coprime-factor difference on the cylinder wake: one such column, of norm 1.6e-3
    # after Pi, made W^T E V of condition 2e7).  So X is projected first, and a direction
    # that still loses half its length to Pi (the orthogonalization mixes in round-off)
    # is not one of ker J.
    U = orthonormal(pencil.project(X, trans=True), tol)
    if U.shape[1] == 0:
        return U
    return orthonormal(pencil.project(U, trans=True), 0.5)


class _StackedPencil:
    """The block-diagonal pencil of a sum's terms, applied block by block (never assembled).

    Parameters
    ----------
    terms : list of (float, DescriptorSystem)
    """

    def __init__(self, terms):
        self.pencils = [system.pencil for _, system in terms]
        bounds = np.cumsum([0] + [system.n for _, system in terms])
        self.slices = [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        self.n = int(bounds[-1])

    def _blockwise(self, operation, X, *args):
        # concatenate, not vstack: X may be a single state of shape (n,)
        parts = zip(self.pencils, self.slices, strict=True)
        return np.concatenate([getattr(p, operation)(X[s], *args) for p, s in parts])

    def apply_A(self, X):
        """Return ``diag(A_i) X``, X of shape ``(n,)`` or ``(n, k)``."""
        return self._blockwise("apply_A", X)

    def apply_E(self, X):
        """Return ``diag(E_i) X``."""
        return self._blockwise("apply_E", X)

    def project(self, X, trans=False):
        """Return ``diag(Pi_i^T) X`` (``trans``: ``diag(Pi_i) X``)."""
        return self._blockwise("project", X, trans)


class _Basis:
    """Projection bases V, W (in ker J) of a sum of terms and its reduced matrices.

    The bases live on the stacked states of the terms, the realization of the sum on the
    block-diagonal pencil ``diag(E_i, A_i)`` with ``B = [B_1; B_2; ...]`` and ``C =
    [sign_1 C_1, sign_2 C_2, ...]``: the reduced model is one of the sum.  Separate bases
    per term gave the sum of the terms' reduced models, each accurate to its own size:
    for a difference of two nearly equal systems (a model minus a good reduction of it)
    the error of the terms' interpolation swamped the difference (coprime factors of the
    level-0 cylinder wake and of their order-40 LQG truncation, norm 1 each and error
    9.8e-5: a gap of 1.3e-2 after 50 iterations, the reduced model 10 % off at samples).

    The reduced matrices are bordered as the bases grow: ``O(n r k)`` per extension by
    ``k`` columns instead of ``O(n r^2)`` for recomputing ``W^T A V``.

    Parameters
    ----------
    G : DescriptorSystem or SystemSum
    """

    def __init__(self, G):
        self.pencil = _StackedPencil(G.terms)
        self.B = np.vstack([system.B for _, system in G.terms])
        self.C = np.hstack([sign * system.C for sign, system in G.terms])
        n, m, p = self.pencil.n, self.B.shape[1], self.C.shape[0]
        self.V, self.W = np.zeros((n, 0)), np.zeros((n, 0))
        self.AV, self.EV = np.zeros((n, 0)), np.zeros((n, 0))
        self.Ar, self.Er = np.zeros((0, 0)), np.zeros((0, 0))
        self.Br, self.Cr = np.zeros((0, m)), np.zeros((p, 0))

    def extend(self, right, left):
        """Add the new directions of ``right`` to V and of ``left`` to W.

        Parameters
        ----------
        right, left : (n, k) ndarray
            Stacked states, real or complex.

        Returns
        -------
        int
            Columns added to each basis.
        """
        right, left = _real_block(right), _real_block(left)
        pencil = self.pencil
        newV = _new_directions(pencil, self.V, right)
        newW = _new_directions(pencil, self.W, left)
        # Petrov-Galerkin needs equal dimensions.  Dropping a direction would lose an
        # interpolation condition; extra columns keep them all, so pad the smaller basis
        # with directions of the other side's vectors.
        if newV.shape[1] < newW.shape[1]:
            extra = _new_directions(pencil, np.hstack([self.V, newV]), np.hstack([left, right]))
            newV = np.hstack([newV, extra])
        elif newW.shape[1] < newV.shape[1]:
            extra = _new_directions(pencil, np.hstack([self.W, newW]), np.hstack([right, left]))
            newW = np.hstack([newW, extra])
        r = min(newV.shape[1], newW.shape[1])
        if r == 0:
            return 0
        newV, newW = newV[:, :r], newW[:, :r]
        newAV, newEV = pencil.apply_A(newV), pencil.apply_E(newV)
        self.Ar = np.block([[self.Ar, self.W.T @ newAV], [newW.T @ self.AV, newW.T @ newAV]])
        self.Er = np.block([[self.Er, self.W.T @ newEV], [newW.T @ self.EV, newW.T @ newEV]])
        self.Br = np.vstack([self.Br, newW.T @ self.B])
        self.Cr = np.hstack([self.Cr, self.C @ newV])
        self.V = np.hstack([self.V, newV])
        self.W = np.hstack([self.W, newW])
        self.AV = np.hstack([self.AV, newAV])
        self.EV = np.hstack([self.EV, newEV])
        return r

    def reduced(self):
        """Return ``(W^T A V, W^T E V, W^T B, C V)``."""
        return self.Ar, self.Er, self.Br, self.Cr


def _check_reduced_poles(basis, *, threshold=1e-8):
    r"""Raise if an unstable pole of the reduced model is an eigenvalue of a term's pencil.

    Petrov-Galerkin models of stable systems can have spurious unstable poles.  A Ritz
    pair ``(lambda, V x)`` is accepted as an eigenpair of the full pencil when its
    backward error ``|Pi^T (A V x - lambda E V x)| / (|A V x| + |lambda| |E V x|)`` is
    below ``threshold`` (no factorization needed).
    """
    Ar, Er, _, _ = basis.reduced()
    if Ar.shape[0] == 0:
        return
    lam, X = sla.eig(Ar, Er)
    bad = np.isfinite(lam) & (lam.real >= 0) & (lam.imag >= 0)
    for value, x in zip(lam[bad], X[:, bad].T, strict=True):
        AVx, EVx = basis.AV @ x, basis.EV @ x
        residual = basis.pencil.project(AVx - value * EVx)
        error = np.linalg.norm(residual) / (np.linalg.norm(AVx) + abs(value) * np.linalg.norm(EVx))
        if error <= threshold:
            raise UnstableSystemError(
                f"the system is not stable: eigenvalue {value:.6g} of the pencil (a Ritz "
                f"value with backward error {error:.1e}) is right of the imaginary axis; "
                "the H-inf norm is infinite. Stabilize the system first (e.g. by a feedback)"
            )
        logger.info("hinf: reduced pole %s is spurious (backward error %.1e)", value, error)


def _peaks_above(reduced, level):
    """Local maxima ``(w, value)`` of a reduced model, one per interval above ``level``.

    The intervals come from the imaginary Hamiltonian eigenvalues at ``level``; the
    maximum inside each is found by Brent's method (an interval reaching infinity is
    left out: there the feed-through dominates).
    """
    edges = np.concatenate([[0.0], _imaginary_frequencies(reduced, level)[0]])
    if edges.size < 2:
        return []
    mids = 0.5 * (edges[:-1] + edges[1:])
    above = reduced.sigma_max(mids) > level
    peaks = []
    for a, b in zip(edges[:-1][above], edges[1:][above], strict=True):
        res = sopt.minimize_scalar(
            lambda w: -reduced.sigma_max(np.array([w]))[0],
            bounds=(a, b),
            method="bounded",
            options={"xatol": 1e-10 * b},
        )
        w, v = float(res.x), float(-res.fun)
        if a == 0.0 and reduced.sigma_max(np.array([0.0]))[0] >= v:
            w, v = 0.0, float(reduced.sigma_max(np.array([0.0]))[0])
        peaks.append((w, v))
    return peaks


@dataclass(frozen=True)
class HinfResult:
    """Result of `hinf_norm`.

    Attributes
    ----------
    norm : float
        ``sigma_max(G(i peak_frequency))`` of the full model: a guaranteed lower bound of
        the H-inf norm, equal to it within ``rtol`` when the method converged and no peak
        was missed (the reduced model's other local maxima were checked).
    peak_frequency : float
        ``inf`` if ``sigma_max(D)`` exceeds every sampled value.
    left_singular_vector : (p,) ndarray
        ``u`` with ``G(i w) v = norm u`` at the peak.
    right_singular_vector : (m,) ndarray
    frequencies : (k,) ndarray
        Every frequency where the full model was evaluated, ascending.
    values : (k,) ndarray
        ``sigma_max`` of the full model there.
    reduced_norm : float
        L-inf norm of the final reduced model (an estimate, not a bound).
    relative_gap : float
        ``|reduced - full| / full`` at the last reduced peak.
    reduced_order : int
    iterations : int
    factorizations : int
        Sparse factorizations, including those of the stability checks and of workers.
    seconds : float
    converged : bool
    history : tuple of (float, float, float)
        ``(w, reduced value, full value)`` per iteration.
    stability : tuple of StabilityResult
        The global stability test of each pencil (empty without ``check_stability``).
    certified : bool
        Whether ``sigma_max(G(i w)) < (1 + rtol) norm`` was shown for every ``w`` in
        ``[0, band]``: the Hamiltonian pencil at that level has no eigenvalue on this
        part of the axis (`lowrank.levelset`).  Only then is ``norm`` the H-inf norm to
        ``rtol`` (on the band).
    band : float
        The frequencies ``0 <= w <= band`` the certificate covers (``nan`` without one).
    crossings : LevelCrossings or None
        The last level-set test (None without ``certify``).
    rounding : float
        For a sum of systems that did not converge because its norm is at the rounding
        level of its terms (a model minus a reduction of it at full order): ``eps``
        times the sum of the terms' ``sigma_max`` at the peak, of which ``norm`` is less
        than `ROUNDING_NOISE` times; the norm is then known only to be that small
        (``converged`` and ``certified`` False).  0 otherwise.
    """

    norm: float
    peak_frequency: float
    left_singular_vector: Block
    right_singular_vector: Block
    frequencies: Array
    values: Array
    reduced_norm: float
    relative_gap: float
    reduced_order: int
    iterations: int
    factorizations: int
    seconds: float
    converged: bool
    history: tuple[tuple[float, float, float], ...]
    stability: tuple[StabilityResult, ...] = ()
    certified: bool = False
    band: float = np.nan
    crossings: LevelCrossings | None = None
    rounding: float = 0.0


#: A sum's norm below this many times its rounding level (`HinfResult.rounding`) is
#: noise when the greedy iteration does not converge: `hinf_norm` returns it unconverged
#: instead of raising.  The terms' solves lose digits to their condition: the difference
#: of a random descriptor model and an orthogonally transformed copy came out 1.7e3 times
#: the rounding level.
ROUNDING_NOISE = 1e6


def _rounding_level(G, w):
    """``eps`` times the sum of the terms' ``sigma_max`` at ``i w`` (``D`` at infinity)."""
    if not np.isfinite(w):
        return _EPS * sum(np.linalg.norm(term.D, 2) for _, term in G.terms)
    return _EPS * sum(abs(sign) * float(term.sigma_max([w])[0]) for sign, term in G.terms)


def _as_sum(G):
    if isinstance(G, SystemSum):
        return G
    if isinstance(G, DescriptorSystem):
        return SystemSum(G.terms)
    raise TypeError(
        f"G must be a DescriptorSystem or SystemSum, got {type(G).__name__}; for dense "
        "matrices use dense_hinf_norm"
    )


def _check_frequencies(frequencies):
    """Return the seed frequencies as a flat float array (None stays None)."""
    if frequencies is None:
        return None
    grid = np.asarray(frequencies, dtype=float).ravel()
    bad = grid[(grid < 0) | ~np.isfinite(grid)]
    if bad.size:
        raise ValueError(
            f"frequencies must be finite and nonnegative, got {float(bad[0])}; pass angular "
            "frequencies w >= 0 (the method samples G(i w) at them)"
        )
    return grid


def _stability_and_poles(pencils, check_stability, *, eigenvalues):
    """The global stability test of every pencil and its eigenvalues nearest the origin.

    Parameters
    ----------
    pencils : list of Pencil
    check_stability : bool or dict
        As in `hinf_norm`.
    eigenvalues : bool
        Whether to compute the eigenvalues.

    Returns
    -------
    stability : tuple of StabilityResult
    lam : (k,) complex ndarray
        Empty unless ``eigenvalues``.
    factorizations : int
        Sparse factorizations of both.
    """

    def factorizations():
        return sum(int(p.factorizations) for p in pencils)

    before = factorizations()
    stability = ()
    if check_stability:
        options = check_stability if isinstance(check_stability, dict) else {}
        stability = tuple(require_stable(p, "the system's pencil", **options) for p in pencils)
    lam = np.zeros(0, dtype=complex)
    if eigenvalues:
        lam = np.concatenate([_eigenvalues_near(p, 0.0) for p in pencils])
    return stability, lam, factorizations() - before


def _seeds(lam, grid, *, grid_points, pole_seeds, poles=()):
    """Return the seed frequencies and the floor below which a frequency is the origin.

    Parameters
    ----------
    lam : (k,) complex ndarray
        Eigenvalues of the pencils near the origin.
    poles : sequence of complex ndarray
        More eigenvalues (of the stability tests, along the axis), for the pole seeds.
    grid : (g,) ndarray or None
        Given seed frequencies; None for a log grid from ``|lambda_min| / 10`` to
        ``1e3 |lambda_max|`` with ``grid_points`` points.
    grid_points, pole_seeds : int

    Returns
    -------
    seeds : (s,) ndarray
        The imaginary parts of the ``pole_seeds`` least damped eigenvalues and the grid,
        ascending, without duplicates.
    w_floor : float
    """
    known = np.concatenate([lam, *poles])
    complex_lam = known[(known.imag > 0) & (known.real < 0)]
    damping = np.abs(complex_lam.real) / np.abs(complex_lam)
    pole_w = np.abs(complex_lam[np.argsort(damping)][:pole_seeds].imag)
    if grid is None:
        mags = np.abs(lam)
        lo, hi = (mags.min() / 10, mags.max() * 1e3) if mags.size else (1e-2, 1e3)
        grid = np.geomspace(lo, hi, grid_points) if grid_points else np.zeros(0)
    else:
        pos = grid[grid > 0]
        lo = pos.min() if pos.size else 1.0
    # Frequencies this far below the lowest seed are the origin (dense peaks at w = 0
    # come out as tiny positive numbers).
    return np.unique(np.concatenate([pole_w, grid])), 1e-8 * lo


class _Samples:
    """The full model's samples ``G(i w)`` and the projection bases they extend.

    Every new sample extends the bases by its stacked ``V``- and ``W``-vectors, so
    the reduced model interpolates ``G`` and the derivative of ``sigma_max`` at every
    sample (two-sided Hermite interpolation).

    Parameters
    ----------
    G : SystemSum
    directions : int
        Leading singular directions interpolated per sample.
    w_floor : float
        Frequencies at or below it are sampled as the origin.
    executor : concurrent.futures.Executor or None
        Evaluates batches of frequencies.
    workers : int or None
        Chunks per batch.
    factorizations : int
        Sparse factorizations made before the first sample (stability tests, eigenvalues).

    Attributes
    ----------
    basis : _Basis
        The bases ``V, W`` on the stacked states of the terms of ``G``.
    """

    def __init__(self, G, *, directions, w_floor, executor, workers, factorizations):
        self.G, self.directions, self.w_floor = G, directions, w_floor
        self.executor, self.workers = executor, workers
        self.basis = _Basis(G)
        self._samples = {}  # omega -> FrequencySample, in the order sampled
        self._factorizations = factorizations

    @property
    def factorizations(self):
        """int: sparse factorizations so far, those of workers included."""
        return self._factorizations + sum(s.factorizations for s in self._samples.values())

    @property
    def omegas(self):
        """(k,) ndarray: the sampled frequencies, in the order sampled."""
        return np.array(list(self._samples))

    def known(self, w, rel=1e-12):
        """Whether ``w`` is within ``rel`` (relative) of a sampled frequency."""
        return any(abs(w - v) <= rel * abs(w) + self.w_floor for v in self._samples)

    def sample(self, omegas, batch=True):
        """Sample the full model at the new ones of ``omegas`` and extend the bases.

        Parameters
        ----------
        omegas : (k,) array_like
        batch : bool
            Evaluate through the executor (False for single frequencies).

        Returns
        -------
        list of FrequencySample
            The new samples, in the order of ``omegas``.
        """
        omegas = [0.0 if w <= self.w_floor else float(w) for w in np.atleast_1d(omegas)]
        omegas = [w for w in dict.fromkeys(omegas) if not self.known(w)]
        if not omegas:
            return []
        new = sample_frequencies(
            self.G,
            np.array(omegas),
            directions=self.directions,
            executor=self.executor if batch else None,
            workers=self.workers,
        )
        for s in new:
            self._samples[s.omega] = s
            self._extend(s)
        return new

    def complete(self, w):
        """Interpolate every singular direction of ``G`` at the sampled ``w``.

        A sample interpolates ``G`` along its ``directions`` leading singular vectors
        only; off them the reduced model can exceed ``G`` at that very frequency, and
        sampling it again adds nothing.  With all ``min(m, p)`` directions on both sides
        the reduced model equals ``G(i w)`` there.

        Parameters
        ----------
        w : float
            A sampled frequency; nothing is done if its sample has every direction.
        """
        old = self._samples[w]
        every = min(self.G.m, self.G.p)
        if old.U.shape[1] >= every:
            return
        (s,) = sample_frequencies(self.G, np.array([w]), directions=every)
        self._factorizations += old.factorizations
        self._samples[w] = s
        self._extend(s)
        logger.info("hinf: every direction interpolated at the sample w = %.6g", w)

    def _extend(self, s):
        """Extend the basis by the stacked ``V``- and ``W``-vectors of the sample ``s``."""
        # C = [sign_i C_i], so the left vectors of the stacked system carry the signs.
        signs = [sign for sign, _ in self.G.terms]
        left = [sign * y for sign, y in zip(signs, s.left, strict=True)]
        self.basis.extend(np.vstack(s.right), np.vstack(left))

    def best(self):
        """FrequencySample: the one of largest ``sigma_max``."""
        return max(self._samples.values(), key=lambda s: s.sigma_max)

    def nearest(self, w):
        """FrequencySample: the one nearest ``w``."""
        return min(self._samples.values(), key=lambda s: abs(s.omega - w))

    def ascending(self):
        """Return the sampled frequencies ascending, ``(k,)``, and ``sigma_max`` there."""
        ws = np.array(sorted(self._samples))
        return ws, np.array([self._samples[w].sigma_max for w in ws])

    def reduced(self):
        """DenseSystem: the reduced model of ``G`` on the current bases.

        Restricted to the numerically nonsingular part of ``W^T E V`` (singular values
        above ``100 r eps |W^T E V|_1``, 10 times `DenseSystem`'s test).  For a
        difference ``G - G_r`` whose parts nearly agree the two blocks of ``[Y;
        -Y_r]^T diag(E, E_r) [X; X_r]`` cancel: on the power network's LQG truncation to
        its full order 20 (error 1e-13) ``W^T E V`` was numerically singular, and its null
        directions are infinite poles of round-off.  (A cut at ``1e-10`` times the
        largest singular value dropped interpolation conditions on the cylinder wake's
        coprime-factor difference, which then stalled at a gap of 2.6e-3.)
        """
        Ar, Er, Br, Cr = self.basis.reduced()
        if Er.size:
            U, S, Vh = np.linalg.svd(Er)
            k = int(np.sum(S > 100 * S.size * _EPS * np.linalg.norm(Er, 1)))
            if k < S.size:
                logger.info(
                    "hinf: reduced model restricted to %d of %d states (W^T E V singular)",
                    k,
                    S.size,
                )
                L, R = U[:, :k], Vh[:k].T
                Ar, Er, Br, Cr = L.T @ Ar @ R, L.T @ Er @ R, L.T @ Br, Cr @ R
        return DenseSystem(Ar, Br, Cr, self.G.D, Er)


@dataclass(frozen=True)
class _Greedy:
    """Outcome of `_subspace_iteration` (see `HinfResult` for the fields)."""

    iterations: int
    converged: bool
    reduced_norm: float
    relative_gap: float
    history: tuple


def _subspace_iteration(samples, *, rtol, maxiter, secondary_ratio):
    """Steps 3 and 4 of `hinf_norm`: sample the full model at the reduced model's peak.

    Stops when the full and reduced values there agree to ``rtol`` and the reduced
    model's other local maxima above ``secondary_ratio`` times the best sample have been
    sampled too.

    Returns
    -------
    _Greedy
    """
    D = samples.G.D
    history, checked = [], set()
    gamma_r, gap = np.nan, np.inf
    converged = False
    it = 0
    for it in range(1, maxiter + 1):
        reduced = samples.reduced()
        # The samples start the level set: the reduced model interpolates there, so its
        # norm is at least the best full value even if a crossing is lost in round-off.
        red = _level_set(
            reduced, rtol=min(1e-2 * rtol, 1e-10), require_stable=False, extra=samples.omegas
        )
        w_r, gamma_r = red.peak_frequency, red.norm
        if np.isfinite(w_r):
            new = samples.sample([w_r], batch=False)
            f = (new[0] if new else samples.nearest(w_r)).sigma_max
        else:
            f = float(np.linalg.norm(D, 2))
        best = samples.best().sigma_max
        gap = abs(gamma_r - f) / max(f, 1e-300)
        history.append((float(w_r), float(gamma_r), float(f)))
        logger.info(
            "hinf iteration %d: reduced order %d, reduced peak %.6g at w = %.6g, full "
            "%.6g, gap %.2e, best %.10g, factorizations %d",
            it,
            reduced.n,
            gamma_r,
            w_r,
            f,
            gap,
            best,
            samples.factorizations,
        )
        if gap > rtol:
            if np.isfinite(w_r) and not new:
                # The reduced peak is a sample: the reduced model is wrong there only off
                # the interpolated directions.
                samples.complete(samples.nearest(w_r).omega)
            continue
        # The reduced model may be wrong away from its samples: check its other peaks.
        cands = [
            w
            for w, _ in _peaks_above(reduced, secondary_ratio * best)
            if not samples.known(w, rel=1e-6) and w not in checked
        ]
        if not cands:
            converged = True
            break
        checked.update(cands)
        found = samples.sample(np.array(cands))
        logger.info(
            "hinf: checked %d secondary peaks of the reduced model, full values %s",
            len(found),
            ", ".join(f"{s.sigma_max:.6g} at {s.omega:.6g}" for s in found),
        )
    return _Greedy(it, converged, float(gamma_r), float(gap), tuple(history))


def _polish(samples, reduced, *, rtol, steps):
    """Newton steps for the peak of ``sigma_max`` on the full model, from the best sample.

    The first derivative is the full model's (from the sample's factorization), the
    second the Hermite-interpolating ``reduced`` model's (central differences).  Stops
    when the predicted gain is below ``0.1 rtol`` or a step does not increase the value.
    """
    for _ in range(steps):
        s = samples.best()
        w, f, f1 = s.omega, s.sigma_max, s.derivative
        if w == 0 or not np.isfinite(f1):
            return
        h = 1e-4 * w
        v = reduced.sigma_max(np.array([w - h, w, w + h]))
        f2 = (v[0] - 2 * v[1] + v[2]) / h**2
        if not f2 < 0:
            return
        step = -f1 / f2
        if -(f1**2) / (2 * f2) <= 0.1 * rtol * f or w + step <= 0:
            return
        new = samples.sample([w + step], batch=False)
        if not new or new[0].sigma_max <= f:
            return
        logger.info("hinf polish: %.10g at w = %.10g", new[0].sigma_max, new[0].omega)


def _peak(samples):
    """``(norm, w, u, v)``: the best sample, or infinity if ``sigma_max(D)`` is larger."""
    s = samples.best()
    norm, w, u, v = s.sigma_max, s.omega, s.U[:, 0], s.Vh[0].conj()
    U, sigma_d, Vh = np.linalg.svd(samples.G.D)
    if sigma_d.size and sigma_d[0] > norm:  # the supremum is approached at infinity
        norm, w, u, v = float(sigma_d[0]), np.inf, U[:, 0], Vh[0].conj()
    return norm, w, u, v


def _hinf_result(samples, greedy, *, reduced_order, stability, seconds, certificate):
    """The `HinfResult` at `_peak`; ``certificate`` is ``(certified, band, crossings, n)``."""
    norm, w, u, v = _peak(samples)
    certified, band, crossings, factorizations = certificate
    ws, values = samples.ascending()
    return HinfResult(
        norm=norm,
        peak_frequency=w,
        left_singular_vector=np.array(u, dtype=complex),
        right_singular_vector=np.array(v, dtype=complex),
        frequencies=ws,
        values=values,
        reduced_norm=greedy.reduced_norm,
        relative_gap=greedy.relative_gap,
        reduced_order=reduced_order,
        iterations=greedy.iterations,
        factorizations=samples.factorizations + factorizations,
        seconds=seconds,
        converged=greedy.converged,
        history=greedy.history,
        stability=stability,
        certified=certified,
        band=band,
        crossings=crossings,
    )


#: Level-set tests before `hinf_norm` gives up certifying: each one that finds a
#: crossing samples it and resumes the greedy iteration from there.
_CERTIFY_ROUNDS = 10


def _reaches(sample, level, rtol):
    """Whether a singular value of ``sample`` reaches ``level`` (to within ``rtol / 2``)."""
    gaps = np.abs(sample.sigma - level)
    return bool(sample.sigma.max() > level or gaps.min() <= 0.5 * rtol * level)


def _certify(samples, greedy, iterate, *, rtol, band, pencils, **discs):
    """Step 6 of `hinf_norm`: the level-set test at ``(1 + rtol) norm`` until it holds.

    Every frequency where the Hamiltonian pencil has an eigenvalue near the axis is
    sampled; where a singular value of ``G`` reaches the level there, the norm was too
    low: the greedy iteration resumes (``iterate(samples)`` returns its `_Greedy`) from
    the new samples and the test is repeated at the new level.  A candidate that does
    not reach the level is an eigenvalue off the axis, near a peak below it.

    Returns
    -------
    greedy : _Greedy
    certificate : tuple
        ``(certified, band, crossings, factorizations)`` for `_hinf_result`, the
        factorizations those of the level-set tests.
    """

    def count():
        return sum(int(P.factorizations) for P in pencils)

    factorizations = 0  # of the level-set tests (the samples count theirs)
    crossings = None
    for _ in range(_CERTIFY_ROUNDS):
        if not greedy.converged:
            break
        level = (1 + rtol) * _peak(samples)[0]
        before = count()
        crossings = level_crossings(samples.G, level, band, **discs)
        factorizations += count() - before
        if not crossings.cover.complete:
            logger.info("hinf: level set at %.10g not covered: %s", level, crossings.cover.failure)
            break
        samples.sample(crossings.candidates)
        reached = [w for w in crossings.candidates if _reaches(samples.nearest(w), level, rtol)]
        logger.info(
            "hinf: level set at %.10g, %d discs, %d candidates, %d reach it",
            level,
            len(crossings.cover.discs),
            crossings.candidates.size,
            len(reached),
        )
        if not reached:
            return greedy, (True, float(band), crossings, factorizations)
        greedy = iterate(samples)
    return greedy, (False, float(band), crossings, factorizations)


def hinf_norm(
    G: DescriptorSystem | SystemSum,
    *,
    rtol: float = 1e-6,
    frequencies: npt.ArrayLike | None = None,
    grid_points: int = 8,
    pole_seeds: int = 10,
    directions: int = 2,
    maxiter: int = 50,
    secondary_ratio: float = 0.5,
    polish_steps: int = 3,
    check_stability: bool | dict[str, Any] = True,
    certify: bool = True,
    band: float = 1e5,
    disc_size: int = 16,
    max_discs: int = 200,
    executor: Executor | None = None,
    workers: int | None = None,
    warn: bool = False,
) -> HinfResult:
    r"""H-inf norm of a large sparse descriptor system (or a sum/difference of them).

    Greedy subspace method with two-sided Hermite interpolation (Aliyev, Benner, Mengi,
    Schwerdtner, Voigt 2017):

    1. Seeds: ``w = 0``, the imaginary parts of the eigenvalues nearest the origin
       (shift-invert Arnoldi, which also checks stability there) and a coarse
       logarithmic grid (or the given ``frequencies``).
    2. At every sampled ``w`` the full model gives ``G(i w)``, its singular triplets and,
       from the same factorization, ``V``-vectors ``(i w E - A)^{-1} B v_j`` and
       ``W``-vectors ``(i w E - A)^{-H} C^T u_j``; their real and imaginary parts extend
       real orthonormal bases (in ``ker J``) on the stacked states of the terms of a
       sum (its realization on the block-diagonal pencil, never assembled).
    3. The reduced system ``(W^T E V, W^T A V, W^T B, C V, D)`` interpolates ``G`` and
       the derivative of ``sigma_max`` at all samples.  Its L-inf norm is computed
       exactly (`dense_hinf_norm`); the full model is sampled at the reduced peak.  A
       reduced peak at a sampled frequency (the reduced model exceeds ``G`` there off the
       interpolated directions) gets every singular direction of that sample instead.
    4. Stop when full and reduced values there agree to ``rtol`` and the reduced model's
       other local maxima above ``secondary_ratio * norm`` have been checked against the
       full model; then polish the peak by Newton steps on the full model (exact first
       derivative, second derivative of the reduced model).
    5. Stability, before any sample: the global test `lowrank.stability.require_stable`
       on every pencil of ``G`` (an unstable system has no H-inf norm, and sampling the
       imaginary axis alone cannot tell: the open-loop cylinder wake's unstable pole
       sits at its largest sampled value), and at the end the reduced model's unstable
       poles re-checked on the full pencil.
    6. Certificate: no eigenvalue of the Hamiltonian pencil at the level
       ``(1 + rtol) norm`` on the axis in ``0 <= w <= band`` (`lowrank.levelset`:
       shift-and-invert discs along the axis, the system's own solves).  A greedy
       method alone can stop at a local maximum: on a cluster of lightly damped modes
       it returned norms 4-7x too low.  Where a singular value of ``G`` reaches the
       level, the norm was too low: the frequency is sampled and steps 3-4 resume.

    Parameters
    ----------
    G : DescriptorSystem or SystemSum
    rtol : float
        Relative tolerance in (0, 1).
    frequencies : array_like, optional
        Seed frequencies replacing the default grid (``w = 0`` and the pole seeds are
        still used).
    grid_points : int
        Points of the default log grid (from ``|lambda_min| / 10`` to ``1e3 |lambda|``).
    pole_seeds : int
        Number of least damped eigenvalues (near the origin, and those the stability
        tests found along the axis) whose imaginary parts seed.
    directions : int
        Leading singular directions interpolated per sample (``min(m, p)``: whole blocks).
        One direction is the cheapest Hermite interpolation of ``sigma_max`` but misses
        peaks of strongly resonant systems more often (tests/test_hinf.py).
    maxiter : int
        Subspace iterations.
    secondary_ratio : float
        Reduced local maxima above this fraction of the norm are checked.
    polish_steps : int
        Newton steps on the full model at the end.
    check_stability : bool or dict
        The global stability test of every pencil (a dict: options of
        `lowrank.stability.stability`) and the Ritz test of the reduced model's unstable
        poles.  Only switch it off for a system known to be stable: the norm of an
        unstable one is meaningless.
    certify : bool
        Step 6; if it cannot certify the norm (the discs stop short of the band, or
        crossings remain after 10 tests), raise `UncertifiedError` carrying the result.
        False skips the test (``certified`` False).
    band : float
        The frequencies ``0 <= w <= band`` the certificate covers.
    disc_size, max_discs : int
        Eigenvalues per disc and discs of the certificate
        (`lowrank.levelset.level_crossings`).
    executor : concurrent.futures.Executor, optional
        Batches of frequencies (seeds, secondary checks) are evaluated in parallel.
    workers : int, optional
        Chunks per batch (default: the executor's worker count).
    warn : bool
        On non-convergence warn and return the partial result instead of raising.

    Returns
    -------
    HinfResult

    Raises
    ------
    UnstableSystemError
        If an eigenvalue on or right of the imaginary axis is found.
    HinfConvergenceError
        If not converged in ``maxiter`` iterations (carries ``.result``), unless ``G``
        is a sum whose norm is at the rounding level of its terms: then the result is
        returned with ``rounding`` set.
    UncertifiedError
        If converged but not certified (``certify``; carries ``.result``).
    ValueError
        For bad options.

    Examples
    --------
    >>> from lowrank import DescriptorSystem, SparsePencil, hinf_norm
    >>> from lowrank.gallery import fdm_convection_diffusion
    >>> A, B, C = fdm_convection_diffusion(20)
    >>> result = hinf_norm(DescriptorSystem(SparsePencil(None, A), B, C))
    >>> round(result.norm, 6), result.certified
    (0.571284, True)
    """
    t0 = time.perf_counter()
    rtol = check_tolerance(rtol, "rtol")
    G = _as_sum(G)
    if int(directions) < 1:
        raise ValueError(f"directions must be >= 1, got {directions}")
    directions = min(int(directions), G.m, G.p)
    grid = _check_frequencies(frequencies)
    band, disc_size, max_discs = (
        check_band(band),
        check_count(disc_size, "disc_size"),
        check_count(max_discs, "max_discs"),
    )
    pencils = list({id(t.pencil): t.pencil for _, t in G.terms}.values())
    # Step 5 comes first: an unstable system has no H-inf norm, and its samples on the
    # axis look like those of a stable one.
    stability, lam, factorizations = _stability_and_poles(
        pencils,
        check_stability,
        eigenvalues=bool(check_stability or (pole_seeds and grid is None)),
    )
    # Steps 1 and 2: the seeds' samples start the bases.
    poles = [test.eigenvalues for test in stability]
    seeds, w_floor = _seeds(lam, grid, grid_points=grid_points, pole_seeds=pole_seeds, poles=poles)
    samples = _Samples(
        G,
        directions=directions,
        w_floor=w_floor,
        executor=executor,
        workers=workers,
        factorizations=factorizations,
    )
    samples.sample([0.0], batch=False)
    samples.sample(seeds)

    # Steps 3 and 4.
    def iterate(samples):
        greedy = _subspace_iteration(
            samples, rtol=rtol, maxiter=maxiter, secondary_ratio=secondary_ratio
        )
        if greedy.converged:
            _polish(samples, samples.reduced(), rtol=rtol, steps=polish_steps)
        return greedy

    greedy = iterate(samples)
    certificate = (False, np.nan, None, 0)
    if certify:  # step 6
        greedy, certificate = _certify(
            samples,
            greedy,
            iterate,
            rtol=rtol,
            band=band,
            pencils=pencils,
            disc_size=disc_size,
            max_discs=max_discs,
        )
    if check_stability:
        _check_reduced_poles(samples.basis)
    result = _hinf_result(
        samples,
        greedy,
        reduced_order=samples.reduced().n,
        stability=stability,
        seconds=time.perf_counter() - t0,
        certificate=certificate,
    )
    if not greedy.converged and len(G.terms) > 1:
        rounding = _rounding_level(G, result.peak_frequency)
        if result.norm < ROUNDING_NOISE * rounding:
            logger.info(
                "hinf_norm: %.3g is at the rounding level %.3g of the terms: not converged",
                result.norm,
                rounding,
            )
            return dataclasses.replace(result, rounding=rounding)
    if not greedy.converged:
        message = (
            f"hinf_norm did not converge in {maxiter} iterations (relative gap "
            f"{greedy.relative_gap:.2e} > rtol {rtol:.1e}); the lower bound "
            f"{result.norm:.10g} is in .result. Increase maxiter or add seed frequencies"
        )
        if len(G.terms) > 1:
            message += (
                f"; G is a sum of {len(G.terms)} terms, whose norm is computed only to "
                "about eps times the terms' norms: a difference near that level (a model "
                "minus a reduction of it at full order) has no accurate norm"
            )
        if not warn:
            raise HinfConvergenceError(message, result)
        warnings.warn(message, RuntimeWarning, stacklevel=2)
    elif certify and not result.certified:
        crossings = result.crossings
        why = (
            crossings.cover.failure
            if crossings is not None and not crossings.cover.complete
            else f"singular values still reached (1 + rtol) norm after {_CERTIFY_ROUNDS} tests"
        )
        raise UncertifiedError(
            f"hinf_norm: {result.norm:.10g} is a lower bound of the H-inf norm, not certified "
            f"on 0 <= w <= {band:g}: {why}",
            result,
        )
    return result
