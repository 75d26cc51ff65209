r"""Shift-and-invert discs covering a band of the imaginary axis.

At a point ``i w`` of the axis, the ``k`` eigenvalues ``theta`` of largest modulus of
the shift-and-invert operator ``(A - i w E)^{-1} E`` (ARPACK, ``which='LM'``) are
``theta = 1 / (lambda - i w)`` for the ``k`` eigenvalues ``lambda`` of the pencil nearest
``i w``.  So the open disc of radius ``1 / min |theta|`` about ``i w`` holds no other
eigenvalue: a `Disc`.  Discs placed along ``0 <= w <= band``, each centred at the
previous one's upper edge on the axis, cover a strip ``|Re lambda| < h(w)`` of the band
(`AxisCover.heights`) in which every eigenvalue is known, however crowded the spectrum
and however light its damping: the discs shrink where eigenvalues crowd and grow where
the spectrum is far from the axis, so a wide band costs few discs beyond the spectrum.
Real pencils have spectra symmetric about the real axis, so ``w >= 0`` suffices.

The guarantee rests on Arnoldi's premise that the eigenvalues of largest modulus
converge first, which is well founded here: a disc's eigenvalues are separated from the
rest of the transformed spectrum by the ratio of the disc's radius to the distances of
the others.

Source: shift-and-invert Arnoldi, Saad, "Numerical Methods for Large Eigenvalue
Problems", 2nd ed., SIAM (2011), ch. 7; the covering of a band of the axis by its discs
follows the use of shift-invert eigenvalue computations at several frequencies to find
imaginary eigenvalues of Hamiltonian pencils in Benner and Voigt, "A structured
pseudospectral method for H-infinity-norm computation of large-scale descriptor
systems", Math. Control Signals Syst. 26 (2014).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse.linalg as spla

from ._typing import Array, ComplexArray

__all__ = ["AxisCover", "Disc", "cover_axis", "distinct", "nearest_eigenvalues"]

logger = logging.getLogger(__name__)

#: Arnoldi restarts per basis size in `nearest_eigenvalues`: where the eigenvalues crowd
#: at one distance from the centre, a larger basis converges sooner than many restarts.
RESTARTS = 100
#: Arnoldi bases tried in turn by `nearest_eigenvalues`, in eigenvalues asked for.
BASES = (4, 8, 12)
#: Operators up to this order get every eigenvalue, from as many solves (`nearest_eigenvalues`).
DENSE_ORDER = 1000


@dataclass(frozen=True)
class Disc:
    """The eigenvalues of a pencil nearest a point ``i center`` of the imaginary axis.

    Attributes
    ----------
    center : float
        ``w``: the disc's centre is ``offset + i w``.
    radius : float
        Every eigenvalue with ``|lambda - offset - i w| < radius`` is in ``eigenvalues``
        (``inf`` when ``eigenvalues`` is the whole finite spectrum).
    eigenvalues : (k,) complex ndarray
    offset : float
        The centre's real part: 0 on the axis, positive for `cover_axis`'s far disc.
    """

    center: float
    radius: float
    eigenvalues: ComplexArray
    offset: float = 0.0

    def half_width(self, y: Array) -> Array:
        """The disc holds ``[-h, h] x i y`` for these ``h(y)`` (negative where it holds none).

        ``sqrt(radius^2 - (y - center)^2) - offset``: concave in ``y`` where positive.
        """
        gap = self.radius**2 - (np.asarray(y, dtype=float) - self.center) ** 2
        return np.where(gap > 0, np.sqrt(np.maximum(gap, 0.0)), -np.inf) - self.offset


@dataclass(frozen=True)
class AxisCover:
    """Discs along ``0 <= w <= band`` of the imaginary axis (`cover_axis`).

    Attributes
    ----------
    discs : tuple of Disc
        Ascending centres, on the axis.
    band : float
    failure : str
        Why the discs stopped short of the band (empty if they cover it).
    far : Disc or None
        The far disc of `cover_axis` (centred right of the axis, or on it for spectra
        symmetric about it), which holds the strip on ``far_from <= w <= band``; the
        axis discs hold it below ``far_from``.
    far_from : float
    """

    discs: tuple[Disc, ...]
    band: float
    failure: str
    far: Disc | None = None
    far_from: float = np.inf

    @property
    def complete(self) -> bool:
        """Whether the discs cover the band."""
        return not self.failure

    @property
    def eigenvalues(self) -> ComplexArray:
        """(e,) complex ndarray: every eigenvalue of the discs, each once."""
        discs = self.discs if self.far is None else (*self.discs, self.far)
        found = [d.eigenvalues for d in discs]
        return np.concatenate(found or [np.zeros(0, complex)])[distinct(found)]

    @property
    def count(self) -> int:
        """The number of discs, the far one included."""
        return len(self.discs) + (self.far is not None)

    def heights(self, extra: tuple[float, ...] = ()) -> tuple[Array, Array]:
        """Frequencies ``y`` of the band where the covered strip is narrowest, and its widths.

        The discs hold every eigenvalue with ``|Re lambda| < h(y)`` at ``Im lambda =
        y``: `_heights` of the axis discs on ``[0, band]``, or below a split of at least
        ``far_from`` and the far disc's above it.  ``extra`` frequencies in the band are
        included.

        Returns
        -------
        y : (q,) ndarray
        h : (q,) ndarray
        """
        if self.far is None:
            return _heights(self.discs, 0.0, self.band, extra)
        # the axis discs below a split, the far disc above it (its h is concave: least at
        # the ends); any split in [far_from, the axis discs' top] holds, the best is kept
        top = min(max(d.center + d.radius for d in self.discs), self.band)
        best = None
        for split in np.linspace(self.far_from, max(top, self.far_from), 17):
            y, h = _heights(self.discs, 0.0, split, extra)
            ends = np.array([split, self.band, *[e for e in extra if split < e <= self.band]])
            y, h = np.append(y, ends), np.append(h, self.far.half_width(ends))
            if best is None or h.min() > best[1].min():
                best = y, h
        return best

    def half_width(self) -> float:
        """``delta``: the discs hold every eigenvalue with ``|Re lambda| < delta`` in the band."""
        return float(self.heights()[1].min()) if self.complete else 0.0


def distinct(groups: list[ComplexArray], rtol: float = 1e-8):
    """Indices into the concatenated ``groups`` of eigenvalues, each found once.

    A value is left out where an earlier group has one closer than ``rtol max(|z|, 1)``;
    within a group every value is kept (a multiple eigenvalue is found as often as its
    multiplicity).

    Returns
    -------
    (d,) int ndarray
        Ascending indices.
    """
    kept: list[int] = []
    earlier = np.zeros(0, complex)
    offset = 0
    for values in groups:
        values = np.asarray(values, dtype=complex)
        for j, z in enumerate(values):
            if not np.any(np.abs(earlier - z) <= rtol * max(abs(z), 1.0)):
                kept.append(offset + j)
        earlier = np.concatenate([earlier, values])
        offset += values.size
    return np.array(kept, dtype=int)


def _heights(discs, lo, hi, extra=()):
    """Where on ``[lo, hi]`` the strip the discs cover is narrowest, and its half-widths.

    The discs hold every eigenvalue with ``|Re lambda| < h(y)`` at ``Im lambda = y``,
    ``h(y) = max_j sqrt(r_j^2 - (y - w_j)^2)``.  Each term is concave where it is
    positive, so ``h`` minus any convex function of ``y`` is least at ``lo``, ``hi``,
    where two circles cross or where one ends: those frequencies are returned, with
    ``h`` there.

    Returns
    -------
    y : (q,) ndarray
    h : (q,) ndarray
    """
    c = np.array([d.center for d in discs])
    r = np.array([d.radius for d in discs])
    finite = np.isfinite(r)
    points = [lo, hi, *(c + r)[finite], *(c - r)[finite], *[e for e in extra if lo <= e <= hi]]
    for i in np.flatnonzero(finite):
        for j in np.flatnonzero(finite & (c > c[i]) & (c - c[i] < r + r[i])):
            points.append((r[i] ** 2 - r[j] ** 2 + c[j] ** 2 - c[i] ** 2) / (2 * (c[j] - c[i])))
    y = np.unique(np.clip(points, lo, hi))
    gap = np.where(
        np.isfinite(r)[None, :], r[None, :] ** 2 - (y[:, None] - c[None, :]) ** 2, np.inf
    )
    return y, np.sqrt(np.maximum(gap, 0.0)).max(axis=1)


def nearest_eigenvalues(
    operator: spla.LinearOperator,
    center: float,
    k: int,
    *,
    offset: float = 0.0,
    tol: float = 1e-6,
    seed: int = 0,
) -> Disc:
    """The `Disc` of the ``k`` eigenvalues nearest ``offset + i center``.

    Parameters
    ----------
    operator : LinearOperator, (n, n)
        ``x -> (A - (offset + i center) E)^{-1} E x`` (on the pencil's hidden manifold), e.g.
        `lowrank.eigs.shift_invert_operator`.
    center : float
    k : int
    offset : float, optional
        The centre's real part.
    tol : float, optional
        ARPACK's relative tolerance; the radius is shrunk by ``100 tol``.
    seed : int, optional
        Seed of the random start vector.

    Returns
    -------
    Disc

    Raises
    ------
    numpy.linalg.LinAlgError
        If Arnoldi does not converge (with three basis sizes, `RESTARTS` restarts each).
    """
    n = operator.shape[0]
    if n <= max(DENSE_ORDER, 2 * k + 2):  # every eigenvalue, from n solves
        theta = np.linalg.eigvals(operator @ np.eye(n, dtype=operator.dtype))
        theta = theta[np.abs(theta) > 1e-12 * max(np.abs(theta).max(), 1e-300)]
        return Disc(center, np.inf, offset + 1j * center + 1 / theta, offset)
    start = np.random.default_rng(seed).standard_normal(n).astype(operator.dtype)
    v0 = operator.matvec(start)  # in the operator's range (ker J for saddle points)
    bases = dict.fromkeys(min(n - 1, max(b * k + 1, 10 * b)) for b in BASES)
    for ncv in bases:
        try:
            theta = spla.eigs(
                operator,
                k=k,
                which="LM",
                ncv=ncv,
                tol=tol,
                maxiter=RESTARTS,
                v0=v0,
                return_eigenvectors=False,
            )
            break
        except spla.ArpackNoConvergence:
            logger.info("axis: Arnoldi did not converge at i %.6g with ncv = %d", center, ncv)
    else:
        raise np.linalg.LinAlgError(
            f"shift-and-invert Arnoldi did not converge at i {center:.6g} ({k} eigenvalues, "
            f"bases of {', '.join(map(str, bases))})"
        )
    radius = (1 - 100 * tol) / np.abs(theta).min()
    return Disc(center, float(radius), offset + 1j * center + 1 / theta, offset)


def cover_axis(
    nearest: Callable[..., Disc],
    band: float,
    *,
    height: Callable[[Array], Array] = lambda y: 0 * y,
    step: float = 1.8,
    max_discs: int = 200,
    far_offset: float = 1.0,
    kinks: tuple[float, ...] = (),
) -> AxisCover:
    """Discs covering the strip ``|Re lambda| <= height(w)``, ``0 <= w <= band``.

    The first disc is centred at ``0``, each next one ``step`` radii above the previous
    one; where the two leave part of the strip uncovered (the spectrum grows denser), a
    disc at the previous one's upper edge on the axis is put between, until a disc's
    upper half reaches past ``band``.

    Once a disc reaches below half its centre, the eigenvalues nearest it lie at about
    its distance from the origin: beyond it the spectrum keeps away from the axis, and a
    far disc is tried, centred at ``band (far_offset + i)`` through the one eigenvalue
    nearest that point.  Its radius of about ``1.4 band`` (``far_offset = 1``) holds the strip on
    ``[far_from, band]`` (`Disc.half_width` above ``height``: ``far_from`` by bisection,
    the difference being concave), and the steps go on until the axis discs reach
    ``far_from``.  Right of the axis, because seen from a point of the axis far away
    the spectrum crowds at one distance, where Arnoldi converges slowly or not at all
    (a 2D convection-diffusion operator with eigenvalues from -111 to -1e5: at ``i
    1e5`` two eigenvalues not in 100 restarts, one in 1.3 s; at ``1e5 (1 + i)`` one in
    0.4 s); one eigenvalue, because the radius barely depends on more.  A spectrum
    symmetric about the axis (a Hamiltonian pencil's) has as many eigenvalues right of
    the axis as left of it: there the far disc is centred on the axis (``far_offset =
    0``).  If Arnoldi
    fails there, the steps go on to the band's end.  A centre that is an eigenvalue
    (the shifted matrix is singular) is moved by ``1e-6 max(w, 1)``.

    Parameters
    ----------
    nearest : callable
        ``nearest(w)`` returns the `Disc` at ``i w`` (`nearest_eigenvalues`), and
        ``nearest(w, k, offset)`` that of the ``k`` eigenvalues nearest ``offset + i w``.
    band : float
        ``>= 0``.
    height : callable, optional
        The strip's half-width, a convex function of ``w`` (vectorized); the discs
        always cover a strip of positive width.
    step : float, optional
        In ``[1, 2)``: the next centre in radii of the last disc.
    max_discs : int, optional
        Discs before the cover stops (``failure`` says so).
    far_offset : float, optional
        ``>= 0``: the far disc's centre's real part, in units of ``band``.
    kinks : tuple of float, optional
        Frequencies between which ``height`` is convex (it need not be across them).

    Returns
    -------
    AxisCover
    """

    def disc_at(w, *args):
        try:
            return nearest(w, *args)
        except np.linalg.LinAlgError:
            return nearest(w + 1e-6 * max(w, 1.0), *args)

    def far_disc():
        """``(disc, far_from)`` right of the axis, or None (Arnoldi fails, or too small)."""
        try:
            disc = disc_at(float(band), 1, far_offset * band)
        except np.linalg.LinAlgError:
            return None

        def holds(y):
            return bool(disc.half_width(y) > max(float(height(np.array([y]))[0]), 0.0))

        if not holds(band):
            return None
        low = max(0.0, disc.center - disc.radius)
        edges = [low, *sorted(y for y in kinks if low < y < band), float(band)]
        far_from = float(band)
        for lo, hi in reversed(list(zip(edges[:-1], edges[1:], strict=True))):
            if not holds(hi):  # where it holds, from the top: one interval in each piece
                break
            if holds(lo):
                far_from = lo
                continue
            for _ in range(60):  # holds(hi), not holds(lo): it starts between
                mid = (lo + hi) / 2
                lo, hi = (lo, mid) if holds(mid) else (mid, hi)
            far_from = hi
            break
        return disc, far_from

    def joined(left, right):
        y, h = _heights((left, right), left.center, right.center, kinks)
        return bool(np.all(h > height(y)))

    def reaches(disc, top):
        y, h = _heights((disc,), disc.center, top, kinks)
        return top <= disc.center or bool(np.all(h > height(y)))

    def covers_band(disc):
        return disc.radius == np.inf or disc.center + disc.radius / 2 >= band

    discs: list[Disc] = []
    ahead = None  # the next disc a step ahead, until the discs below join it
    far = None  # (disc, far_from), once a disc reaches below half its centre
    tried_far = False
    try:
        discs.append(disc_at(0.0))
        while not covers_band(discs[-1]):
            last = discs[-1]
            if len(discs) >= max_discs:
                failure = (
                    f"{max_discs} discs covered only |Im lambda| <= {last.center:.6g} of "
                    f"{band:.6g}: raise max_discs or the eigenvalues per disc, or lower the band"
                )
                return AxisCover(tuple(discs), float(band), failure)
            if not tried_far and last.radius >= last.center / 2 > 0:
                far, tried_far = far_disc(), True
            if far is not None and reaches(last, far[1]):
                return AxisCover(tuple(discs), float(band), "", *far)
            if ahead is None or ahead.center <= last.center:
                ahead = disc_at(last.center + step * last.radius)
            if joined(last, ahead):
                discs.append(ahead)
            else:  # the spectrum grows denser: a disc at the last one's edge between
                discs.append(disc_at(last.center + last.radius))
    except np.linalg.LinAlgError as err:
        return AxisCover(tuple(discs), float(band), str(err))
    return AxisCover(tuple(discs), float(band), "")
