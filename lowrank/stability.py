r"""A global stability test of a pencil by Arnoldi on a Cayley transform.

For a real ``sigma > 0`` the Cayley transform of the pencil ``(E, A)`` (on ``ker J`` for
saddle-point pencils),

.. math:: T = (A - \sigma E)^{-1} (A + \sigma E), \qquad
          \mu = \frac{\lambda + \sigma}{\lambda - \sigma},

maps the open right half-plane outside the unit circle and the open left half-plane
inside it: ``|mu| > 1`` exactly when ``Re lambda > 0``, with

.. math:: |\mu|^2 - 1 = \frac{4 \sigma \operatorname{Re}\lambda}{|\lambda - \sigma|^2}.

So the eigenvalues of largest modulus of ``T`` (ARPACK, ``which='LM'``) are every unstable
eigenvalue of the pencil, followed by the stable ones closest to the unit circle.  ``T x``
is ``pencil.solve_shifted(-sigma, A x + sigma E x)``: one real factorization and only the
protocol's operations.  Written this way (not as ``x + 2 sigma (A - sigma E)^{-1} E x``)
the solves return vectors in ``ker J``, so the infinite eigenvalues of an index-2 pencil
map to ``mu = 0`` instead of onto the unit circle.

Each Ritz pair ``(mu, v)`` is classified by the pencil itself, not by ``|mu|``: very stiff
stable modes (the Robin penalty of the cylinder wake's control slits puts eigenvalues at
-1e7 to -1e8) sit within ``2 sigma / |lambda|`` of the circle, where the Ritz value's
modulus is not accurate enough to tell the sides apart, while their Rayleigh quotient
``v^H A v / v^H E v`` is unmistakable.  A Ritz pair whose quotient lies right of the axis,
or whose Ritz value lies outside the circle, is refined by shift-and-invert Arnoldi at
its estimate (`lowrank.eigs.rightmost_eigenvalues`) before it is reported.

The Cayley test alone cannot see an unstable eigenvalue with ``Re lambda`` below its
resolution ``tol |lambda - sigma|^2 / (2 sigma)`` (`StabilityResult.resolution`: at
``sigma = 100`` and ``tol = 1e-4`` that is 0.005 at ``|lambda| = 10`` and 0.5 at
``|lambda| = 1000``), and inside a crowd of eigenvalues at the circle Arnoldi may return
others than those of largest ``|mu|``: a pair at ``1e-4 + 1000.5i`` among lightly damped
modes at ``-1 + i [900, 1100]`` has ``|mu| = 1 + 2e-8`` and was missed.  So the band
``|Im lambda| <= R`` of the axis is covered by shift-and-invert discs as well
(`lowrank.axis.cover_axis`: the ``k`` eigenvalues nearest points ``i w``, spaced by the
discs' radii), which see every eigenvalue near the axis whatever its damping.

What "stable" certifies (``certified`` True): every eigenvalue with ``|Im lambda| <= R``
has ``Re lambda <= bound < 0``.  Right of ``-delta`` (``delta`` the discs' half-width at
each frequency) the discs hold every eigenvalue; right of the resolution the Cayley test
sees them as eigenvalues outside the unit circle, on Arnoldi's premise that such
outliers of the transform converge first.  The discs' height must exceed the resolution
at every frequency of the band, or nothing is certified.  Beyond the band only the
Cayley test speaks: no eigenvalue with ``Re lambda`` above the resolution.  An
eigenvalue reported unstable is one (refined by shift-and-invert; its residual is in the
result), which certifies instability.

Source: the Cayley transform for rightmost eigenvalues, Meerbergen & Spence,
"Implicitly restarted Arnoldi with purification for the shift-invert transformation",
Math. Comp. 66 (1997), and Meerbergen, Spence & Roose, "Shift-invert and Cayley
transforms for detection of rightmost eigenvalues of nonsymmetric matrices", BIT 34
(1994); Garratt's test functions for the index-2 flow pencils.
"""

from __future__ import annotations

import logging
import numbers
import time
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse.linalg as spla

from ._checks import check_band, check_count, check_tolerance
from ._typing import Array, ComplexArray
from .axis import AxisCover, Disc, cover_axis, distinct, nearest_eigenvalues
from .eigs import rightmost_eigenvalues, shift_invert_operator
from .errors import UncertifiedError, UnstableSystemError
from .pencils import Pencil, fingerprint

__all__ = ["StabilityResult", "UncertifiedError", "require_stable", "stability"]

logger = logging.getLogger(__name__)

#: Eigenvalues with ``Re lambda >= -_ON_AXIS |lambda|`` count as on the axis (rounding
#: leaves an imaginary eigenvalue's real part at about eps |lambda|, of either sign).
_ON_AXIS = 1e-10

_TESTED: OrderedDict[tuple[str, tuple[Any, ...]], StabilityResult] = OrderedDict()


@dataclass(frozen=True)
class StabilityResult:
    """Outcome of `stability`.

    Attributes
    ----------
    stable : bool
        No eigenvalue with ``Re lambda >= 0`` found (``certified`` says whether that
        decides: module docstring).
    certified : bool
        For a stable result: every eigenvalue with ``|Im lambda| <= band`` has ``Re
        lambda <= bound < 0``.  For an unstable one: an eigenvalue on or right of the
        axis was found (``unstable``, with its residual).
    unstable : (u,) complex ndarray
        The eigenvalues found on or right of the imaginary axis (``Re lambda >=
        -1e-10 |lambda|``), refined, rightmost first.
    eigenvalues : complex ndarray
        Every eigenvalue the test computed (the ``k`` of largest ``|mu|``, those of the
        discs and those near the ``near`` points), rightmost first.
    residuals : ndarray
        ``||Pi^T (A v - lambda E v)|| / (||A v|| + |lambda| ||E v||)`` of the Cayley
        test's and the refined eigenvalues (``nan`` for the discs' others).
    bound : float
        Every eigenvalue with ``|Im lambda| <= band`` has ``Re lambda <= bound`` (``nan``
        unless ``certified``).
    band : float
        ``R``: the band ``|Im lambda| <= R`` the discs cover.
    half_width : float
        ``delta``: the strip ``-delta <= Re lambda <= delta`` of the band lies in the
        discs.
    discs : int
        Shift-and-invert discs along the axis (one factorization each).
    failure : str
        Why the result is not certified (empty if it is).
    sigma : float
        The Cayley pole of the converged run.
    far_sigma : float
        A second Cayley pole, ``band``, where that of ``sigma`` is too coarse at the
        band's end for the discs (``nan`` if none): every eigenvalue right of the
        smaller of both resolutions is seen.
    tol : float
    solves : int
        Shifted solves (matrix-vector products with ``T``) of the Cayley run.
    factorizations : int
        New factorizations, including those of the discs and of refinements.
    seconds : float
    """

    stable: bool
    certified: bool
    unstable: ComplexArray
    eigenvalues: ComplexArray
    residuals: Array
    bound: float
    band: float
    half_width: float
    discs: int
    failure: str
    sigma: float
    far_sigma: float
    tol: float
    solves: int
    factorizations: int
    seconds: float

    @property
    def rightmost(self) -> complex:
        """The computed eigenvalue of largest real part.

        The rightmost of the spectrum in the band when the result is certified (or
        when the pencil is unstable).
        """
        return complex(self.eigenvalues[0])

    def resolution(self, lam: complex) -> float:
        """Smallest ``Re lambda`` at eigenvalue ``lam`` that the Cayley test is sure to see."""
        return float(_resolution(complex(lam), self.poles, self.tol))

    @property
    def poles(self) -> tuple[float, ...]:
        """The Cayley poles whose runs the result rests on: ``sigma`` (and ``far_sigma``)."""
        return (self.sigma,) if np.isnan(self.far_sigma) else (self.sigma, self.far_sigma)


#: A second Cayley pole at the band's end is taken where twice the first one's
#: resolution there exceeds this fraction of the band (`cover_axis`'s far disc holds a
#: strip of about 0.41 band at the band's end).
_FAR_RESOLUTION = 0.3


def _resolution(lam, poles, tol):
    """The Cayley tests' resolution: least over the poles of ``tol |lam - s|^2 / (2 s)``."""
    return np.min([tol * np.abs(lam - sigma) ** 2 / (2 * sigma) for sigma in poles], axis=0)


def _cayley_operator(pencil, sigma, counter):
    def matvec(x):
        counter[0] += 1
        x = np.asarray(x).reshape(-1)
        return pencil.solve_shifted(-sigma, pencil.apply_A(x) + sigma * pencil.apply_E(x))

    return spla.LinearOperator((pencil.n, pencil.n), matvec=matvec, dtype=float)


def _rayleigh(pencil, V):
    """Rayleigh quotients ``v^H A v / v^H E v`` and their relative residuals."""
    AV, EV = pencil.apply_A(V), pencil.apply_E(V)
    lam = np.einsum("ij,ij->j", V.conj(), AV) / np.einsum("ij,ij->j", V.conj(), EV)
    R = pencil.project(AV - EV * lam)
    scale = np.linalg.norm(AV, axis=0) + np.abs(lam) * np.linalg.norm(EV, axis=0)
    return lam, np.linalg.norm(R, axis=0) / scale


def _near(pencil, point, k=2):
    """The ``k`` eigenvalues nearest ``point`` (shift-and-invert Arnoldi), residuals."""
    found = rightmost_eigenvalues(
        pencil, k=k, shifts=(point,), tol=1e-10, return_eigenvectors=False
    )
    return found.eigenvalues, found.residuals


def _refine(pencil, lam, residual, guess):
    """The eigenvalue nearest ``guess`` unless the Rayleigh quotient ``lam`` is one."""
    if residual <= 1e-8:
        return lam, residual
    # a guess that is an eigenvalue to working precision makes the shifted matrix
    # singular: shift-and-invert from a point just beside it finds the same eigenvalue
    for point in (guess, guess + 1e-6 * max(abs(guess), 1.0)):
        try:
            values, residuals = _near(pencil, point)
        except np.linalg.LinAlgError:
            continue
        nearest = int(np.argmin(np.abs(values - guess)))
        return complex(values[nearest]), float(residuals[nearest])
    return lam, residual


def stability(
    pencil: Pencil,
    *,
    sigma: float | Sequence[float] = (100.0, 10.0, 1000.0),
    near: Sequence[complex] = (),
    k: int = 6,
    ncv: int | Sequence[int] = (80, 160),
    tol: float = 1e-4,
    maxiter: int = 30,
    band: float = 1e5,
    disc_size: int = 8,
    max_discs: int = 200,
    seed: int = 0,
    certify: bool = True,
    fresh: bool = False,
) -> StabilityResult:
    """Find every eigenvalue of the pencil right of the imaginary axis, or show none is.

    Arnoldi on the Cayley transform, and shift-and-invert discs covering the band
    ``|Im lambda| <= band`` of the axis (module docstring, which states what "stable"
    certifies).

    Parameters
    ----------
    pencil : Pencil
        Any pencil of the protocol; for saddle-point pencils the eigenvalues on ``ker J``.
    sigma : float or sequence of float, optional
        Cayley poles, real and positive, tried in turn until Arnoldi converges (one
        factorization each).  The test is sharpest for eigenvalues of modulus near
        ``sigma``, and slow where many lie close to the imaginary axis relative to
        their distance from ``sigma``: 100 suits the cylinder wake in units of D and
        U_max (critical modes of moduli 1-20, stiff slit modes at -1e7), 10 lightly
        damped oscillators of frequencies 0.1-100.
    near : sequence of complex, optional
        Points near which the rightmost eigenvalues are expected (for the cylinder
        wake ``0`` and ``0.5 + 11j``, the shedding mode): the two eigenvalues nearest
        each are computed by shift-and-invert Arnoldi (one more factorization each)
        and join the result.
    k : int, optional
        Eigenvalues of largest ``|mu|`` to converge.
    ncv : int or sequence of int, optional
        Arnoldi basis sizes, tried in turn (each at every ``sigma``) until Arnoldi
        converges.  The stiff slit modes of the cylinder wake crowd at ``mu = 1`` on
        fine meshes: at mesh level 4 a basis of 40 converged at no ``sigma`` in 30
        restarts, 80 did in 1,077 solves; at level 2, 40 took 567 solves and 80 took 651.
    tol : float, optional
        ARPACK's relative tolerance on ``mu``; it sets the Cayley test's resolution.
    maxiter : int, optional
        ARPACK restarts per ``sigma``: a pole at which Arnoldi converges slowly gives way
        to the next (on lightly damped oscillators 100 needed about 4,000 solves, 10
        only 72).
    band : float, optional
        ``R``: the band ``|Im lambda| <= R`` that the discs cover (in the units of the
        pencil: angular frequencies).  Choose it above every frequency that matters;
        the discs grow where the spectrum is far from the axis, so a wide band costs
        few discs beyond the spectrum.
    disc_size : int, optional
        Eigenvalues per disc: larger discs, fewer factorizations, more solves each.
    max_discs : int, optional
        Discs before the cover gives up (the result is then not certified).
    seed : int, optional
        Seed of the random start vectors.
    certify : bool, optional
        Raise `UncertifiedError` (carrying the result) if a stable verdict cannot be
        certified; False returns the result with ``certified`` False instead.
    fresh : bool, optional
        Test afresh instead of returning a kept result (to time the test).

    Returns
    -------
    StabilityResult

    Raises
    ------
    ValueError
        For a ``sigma`` that is not positive and finite, or bad ``k``, ``ncv``, ``tol``,
        ``band``.
    numpy.linalg.LinAlgError
        If ARPACK converges with no ``ncv`` at no ``sigma`` (raise ``maxiter`` or
        ``ncv``, or give other ``sigma``): an unconverged run certifies nothing.
    UncertifiedError
        If no eigenvalue right of the axis was found but the discs did not cover the
        band (``certify``): the message says why and what to change.

    Notes
    -----
    The results of the last 64 tests are kept, keyed by the pencil's fingerprint
    (`lowrank.pencils.fingerprint`) and the options, so a second test of the same
    matrices costs nothing: the coprime factors are tested when they are built and
    again by `hinf_norm`, a closed loop by `central_controller` and again by
    `robustness_margin`.

    Examples
    --------
    A stable convection-diffusion operator: certified, with every eigenvalue of the
    band left of ``bound`` (the rightmost, -111.25).

    >>> from lowrank import SparsePencil, stability
    >>> from lowrank.gallery import fdm_convection_diffusion
    >>> A, B, C = fdm_convection_diffusion(20)
    >>> result = stability(SparsePencil(None, A))
    >>> result.stable, result.certified, round(result.bound, 2)
    (True, True, -111.25)
    """
    sigmas = tuple(np.atleast_1d(sigma).tolist())
    if not sigmas or not all(
        # typeshed's numbers.Real declares no comparisons: checked at run time here
        isinstance(s, numbers.Real) and np.isfinite(s) and s > 0  # type: ignore[call-overload, operator]
        for s in sigmas
    ):
        raise ValueError(f"sigma must be positive real numbers, got {sigma!r}")
    tol = check_tolerance(tol, "tol")
    k = check_count(k, "k")
    bases = tuple(check_count(b, "ncv") for b in np.atleast_1d(ncv).tolist())
    if not bases:
        raise ValueError("ncv must hold at least one basis size")
    if pencil.n > max(bases[0], 2 * k + 1) and k > pencil.n - 2:
        raise ValueError(f"k must be at most n - 2 = {pencil.n - 2}, got {k}")
    bases = tuple(dict.fromkeys(min(pencil.n - 1, max(b, 2 * k + 1)) for b in bases))
    near = tuple(complex(z) for z in near)
    if not all(np.isfinite(z) for z in near):
        raise ValueError(f"near must hold finite points, got {near}")
    cover = (
        check_band(band),
        check_count(disc_size, "disc_size"),
        check_count(max_discs, "max_discs"),
    )
    options = (sigmas, near, k, bases, tol, check_count(maxiter, "maxiter"), cover, seed)
    key = (fingerprint(pencil), options)
    if key in _TESTED and not fresh:
        _TESTED.move_to_end(key)
    else:
        _TESTED[key] = _stability(pencil, *options)
        if len(_TESTED) > 64:
            _TESTED.popitem(last=False)
    result = _TESTED[key]
    if certify and not result.certified:
        raise UncertifiedError(
            f"stability: no eigenvalue right of the imaginary axis was found, but that is "
            f"not certified: {result.failure}",
            result,
        )
    return result


def _dominant(pencil, sigmas, k, bases, tol, maxiter, seed, counter):
    """``(sigma, mu, V)``: the first Cayley pole at which ARPACK converges, its Ritz pairs.

    The basis sizes ``bases`` are tried in turn, each at every pole.  A pencil no larger
    than the first Arnoldi space (``n <= bases[0] + 1``) gets every eigenpair of
    the transform, formed from ``n`` solves, instead: ARPACK needs ``k < n - 1``.  The
    transform's zero eigenvalues (the infinite ones of a saddle-point pencil, on the
    complement of ``ker J``) are left out.
    """
    if pencil.n <= bases[0] + 1:
        sigma = sigmas[0]
        identity = np.eye(pencil.n)
        counter[0] += pencil.n
        T = pencil.solve_shifted(
            -sigma, pencil.apply_A(identity) + sigma * pencil.apply_E(identity)
        )
        mu, V = np.linalg.eig(T)
        keep = np.abs(mu) > 1e-12 * max(np.abs(mu).max(), 1.0)
        return sigma, mu[keep], V[:, keep]
    failures = []
    for ncv in bases:
        for sigma in sigmas:
            op = _cayley_operator(pencil, sigma, counter)
            v0 = op.matvec(np.random.default_rng(seed).standard_normal(pencil.n))  # in ker J
            try:
                return (
                    sigma,
                    *spla.eigs(op, k=k, which="LM", ncv=ncv, tol=tol, maxiter=maxiter, v0=v0),
                )
            except spla.ArpackNoConvergence as err:
                failures.append(f"{len(err.eigenvalues)} of {k} at sigma = {sigma:g}, ncv = {ncv}")
                logger.info(
                    "stability: Arnoldi did not converge at sigma = %g with ncv = %d", sigma, ncv
                )
    raise np.linalg.LinAlgError(
        f"stability: Arnoldi on the Cayley transform converged {', '.join(failures)} in "
        f"{maxiter} restarts: nothing is certified; raise maxiter or ncv, or give other "
        "sigma values (near the moduli of the eigenvalues that matter)"
    )


def _cayley(pencil, sigmas, k, bases, tol, maxiter, seed, counter):
    """``(sigma, lam, residuals)``: a Cayley run's eigenvalues, what may be unstable refined."""
    sigma, mu, V = _dominant(pencil, sigmas, k, bases, tol, maxiter, seed, counter)
    lam, residuals = _rayleigh(pencil, V)
    # Refine what may be unstable: a quotient right of the axis, or a Ritz value clearly
    # outside the circle (within tol of it, a stable quotient is a stiff mode's).
    for j in np.flatnonzero((lam.real >= -_ON_AXIS * np.abs(lam)) | (np.abs(mu) > 1 + tol)):
        guess = lam[j] if lam[j].real >= 0 else sigma * (mu[j] + 1) / (mu[j] - 1)
        lam[j], residuals[j] = _refine(pencil, lam[j], residuals[j], guess)
    return sigma, lam, residuals


def _stability(pencil, sigmas, near, k, bases, tol, maxiter, cover, seed):  # noqa: D103 (stability)
    start = time.perf_counter()
    factorizations0 = pencil.factorizations
    counter = [0]
    sigma, lam, residuals = _cayley(pencil, sigmas, k, bases, tol, maxiter, seed, counter)
    band, disc_size, max_discs = cover
    small = pencil.n <= bases[0] + 1  # every eigenvalue is known
    poles, far_sigma = (sigma,), np.nan
    if not small and band > 0 and 2 * _resolution(1j * band, poles, tol) > _FAR_RESOLUTION * band:
        try:  # a pole the far disc can keep up with (a stiff spectrum converged at a small sigma)
            far_sigma, far, errors = _cayley(
                pencil, (band,), k, bases, tol, maxiter, seed, counter
            )
        except np.linalg.LinAlgError:  # the discs will say what is not covered
            logger.info("stability: Arnoldi did not converge at the far pole %g", band)
        else:
            poles = (sigma, far_sigma)
            lam, residuals = _joined(lam, residuals, far, errors)
    if small:
        axis = AxisCover((Disc(0.0, np.inf, np.zeros(0, complex)),), band, "")
    else:
        axis = cover_axis(
            lambda w, k=disc_size, offset=0.0: nearest_eigenvalues(
                shift_invert_operator(pencil, offset + 1j * w if w else offset),
                w,
                k,
                offset=offset,
                seed=seed,
            ),
            band,
            height=lambda y: 2 * _resolution(1j * y, poles, tol),
            kinks=_kinks(poles),
            max_discs=max_discs,
        )
    found = axis.eigenvalues  # those of Im >= 0 with a real pencil's conjugates
    found = np.concatenate([found, found.conj()])[distinct([found, found.conj()])]
    found = found[_new(lam, found)]  # those Cayley missed
    errors = np.full(found.size, np.nan)
    for j in np.flatnonzero(found.real >= -_ON_AXIS * np.abs(found)):
        found[j], errors[j] = _refine(pencil, found[j], np.inf, found[j])
    lam, residuals = np.concatenate([lam, found]), np.concatenate([residuals, errors])
    for point in () if small else near:
        lam, residuals = _joined(lam, residuals, *_near(pencil, point))
    order = np.argsort(-lam.real, kind="stable")
    lam, residuals = lam[order], residuals[order]
    unstable = lam[lam.real >= -_ON_AXIS * np.abs(lam)]
    failure = _uncovered(axis, poles, tol)
    bound = np.nan
    if not failure:
        in_band = lam[np.abs(lam.imag) <= band]
        bound = max(-axis.half_width(), float(in_band.real.max()) if in_band.size else -np.inf)
    result = StabilityResult(
        stable=unstable.size == 0,
        certified=unstable.size > 0 or not failure,
        unstable=unstable,
        eigenvalues=lam,
        residuals=residuals,
        bound=float(bound),
        band=band,
        half_width=axis.half_width() if axis.complete else 0.0,
        discs=axis.count,
        failure=failure if unstable.size == 0 else "",
        sigma=sigma,
        far_sigma=float(far_sigma),
        tol=tol,
        solves=counter[0],
        factorizations=pencil.factorizations - factorizations0,
        seconds=time.perf_counter() - start,
    )
    logger.info(
        "stability (sigma %g, %d discs to %g): %s%s, rightmost %.6g%+.6gj, %d solves, %.1f s",
        sigma,
        result.discs,
        band,
        "stable" if result.stable else f"{unstable.size} unstable",
        "" if result.certified else " (not certified)",
        result.rightmost.real,
        result.rightmost.imag,
        result.solves,
        result.seconds,
    )
    return result


def _new(known, values):
    """Indices of the ``values`` that are not among the ``known`` eigenvalues."""
    return distinct([known, values])[known.size :] - known.size


def _joined(lam, residuals, values, errors):
    """``lam`` and ``residuals`` with the new ``values`` and their ``errors`` appended."""
    new = _new(lam, values)
    return np.concatenate([lam, values[new]]), np.concatenate([residuals, errors[new]])


def _kinks(poles):
    """Where the least of the poles' resolutions (each convex in ``y``) changes pole."""
    return (float(np.sqrt(poles[0] * poles[1])),) if len(poles) > 1 else ()


def _uncovered(axis, poles, tol):
    """Why the discs and the Cayley test leave part of the band unseen ('' if they do not).

    The discs must reach the band's end and, at every frequency ``y`` of it, be higher
    than the Cayley tests' resolution at ``i y``: of each pole a convex function of ``y``,
    the least of two poles' the first's below ``y = sqrt(sigma_1 sigma_2)`` and the
    second's above, so it suffices at the frequencies of `AxisCover.heights` and there.
    """
    if axis.failure:
        return f"the discs along the imaginary axis stopped: {axis.failure}"
    y, h = axis.heights(extra=_kinks(poles))
    resolution = _resolution(1j * y, poles, tol)
    short = np.flatnonzero(h < resolution)
    if short.size:
        j = short[np.argmax((resolution - h)[short])]
        return (
            f"at |Im lambda| = {y[j]:.6g} the discs reach only |Re lambda| <= {h[j]:.3g}, "
            f"below the Cayley test's resolution {resolution[j]:.3g} there: raise disc_size, "
            "lower tol or give a sigma near that frequency"
        )
    return ""


def require_stable(pencil: Pencil, what: str = "the pencil", **options: Any) -> StabilityResult:
    """Return `stability` of the pencil, raising if it finds an unstable eigenvalue.

    Parameters
    ----------
    pencil : Pencil
    what : str
        What the pencil is, for the message (e.g. ``"the closed loop"``).
    **options
        Passed to `stability`.

    Returns
    -------
    StabilityResult

    Raises
    ------
    UnstableSystemError
        Naming the rightmost unstable eigenvalue and its residual.
    """
    result = stability(pencil, **options)
    if not result.stable:
        top = complex(result.unstable[0])
        raise UnstableSystemError(
            f"{what} is not stable: eigenvalue {top.real:.6g}{top.imag:+.6g}j (and "
            f"{result.unstable.size - 1} more with Re >= 0; residual "
            f"{result.residuals[0]:.1e}) lies on or right of the imaginary axis",
            result,
        )
    return result
