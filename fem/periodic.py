r"""The quantities of a periodic flow from its force history (DFG benchmark 2D-2).

:func:`periodic_quantities` reads off what Schaefer & Turek (1996) ask of the periodic
flow around the cylinder: the maxima of the drag and lift coefficients, the Strouhal
number ``St = f D / U_mean`` of the lift frequency ``f`` and the pressure difference
half a lift period after a lift maximum, from a :class:`fem.timestepping.ForceHistory`
(``simulate(..., record_forces=True).forces``).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.interpolate import CubicSpline

from .discretization import DIAMETER

__all__ = ["periodic_quantities"]

#: Relative deviation of the sample spacing from its first value still taken as uniform
#: (the times ``t0 + k dt`` of a run differ from that by rounding only).
_UNIFORM_RTOL = 1e-6
#: The series of a force history, in the order they are read.
_NAMES = ("t", "c_D", "c_L", "delta_p")


def _peaks(t, y):
    """Return times and values of the local maxima of ``y``, refined by parabolas.

    Only maxima in the upper half of the range count (no wiggles near the minima).
    """
    i = np.flatnonzero((y[1:-1] > y[:-2]) & (y[1:-1] >= y[2:])) + 1
    i = i[y[i] > 0.5 * (y.max() + y.min())]
    y0, y1, y2 = y[i - 1], y[i], y[i + 1]
    curv = y0 - 2 * y1 + y2
    shift = 0.5 * (y0 - y2) / curv  # in units of the sample spacing
    h = t[1] - t[0]
    return t[i] + shift * h, y1 - 0.25 * (y0 - y2) * shift


def _series(forces):
    """Return ``(t, c_D, c_L, delta_p)`` of ``forces`` as float arrays, checked."""
    try:
        series = [np.asarray(getattr(forces, name), dtype=float) for name in _NAMES]
    except AttributeError as err:
        raise TypeError(
            f"forces must be a fem.timestepping.ForceHistory (attributes {', '.join(_NAMES)}), "
            f"got {type(forces).__name__}: run simulate(..., record_forces=True)"
        ) from err
    shapes = {name: a.shape for name, a in zip(_NAMES, series, strict=True)}
    if len(set(shapes.values())) != 1 or series[0].ndim != 1:
        raise ValueError(f"the force history needs four 1-D series of one length, got {shapes}")
    bad = [name for name, a in zip(_NAMES, series, strict=True) if not np.all(np.isfinite(a))]
    if bad:
        raise ValueError(f"the force history has non-finite values in {bad}")
    t = series[0]
    steps = np.diff(t)
    if t.size < 2 or not steps[0] > 0 or np.ptp(steps) > _UNIFORM_RTOL * steps[0]:
        raise ValueError(
            "the force history must be sampled at increasing, evenly spaced times (one time "
            f"step), got {t.size} times with spacings {steps.min(initial=np.nan):.6g} to "
            f"{steps.max(initial=np.nan):.6g}"
        )
    return series


def periodic_quantities(forces, *, U_mean, discard):
    """Return the DFG 2D-2 quantities of a periodic force history.

    Neighbouring samples are averaged first: Crank-Nicolson (the 'trapezoidal' and
    'cnab2' schemes) leaves an undamped odd-even oscillation in the pressure and hence
    in the forces, of a few percent of c_L; the average removes it, at the price of
    scaling an oscillation of frequency f by ``cos(pi f dt)``: c_L,max is lowered by
    0.11 % at dt = 0.005 and 0.03 % at dt = 0.0025 (c_D oscillates at 2f: 0.01 % of
    its maximum), well inside the reference ranges.  The maxima are refined by
    parabolas through three samples; the pressure difference is the cubic spline of
    the averaged samples at ``t0 + 1/(2f)``, ``t0`` the last lift maximum half a
    period before the end.

    Parameters
    ----------
    forces : fem.timestepping.ForceHistory
        ``t``, ``c_D``, ``c_L`` and ``delta_p``, shape (s,) each, at evenly spaced times.
    U_mean : float
        Mean inflow velocity, the reference velocity of St (positive).
    discard : float
        Seconds at the start of the history left out (the transient; >= 0).

    Returns
    -------
    dict
        'c_D_max' (largest drag maximum), 'c_L_max' (mean of the lift maxima), 'St',
        'delta_p', 'frequency' (of the lift, 1 / mean period), 'periods' (full lift
        periods in the window), 'spread' (relative spread of the c_L maxima) and
        'period_spread' (relative spread of the periods): the last two measure how
        periodic the window is.

    Raises
    ------
    ValueError
        For a history that is not evenly sampled, a bad ``U_mean`` or ``discard``, or
        fewer than 3 lift maxima after ``discard`` (the flow is not periodic yet).
    """
    t, c_D, c_L, dp = _series(forces)
    if not 0 < U_mean < math.inf:
        raise ValueError(f"U_mean must be a positive finite velocity, got {U_mean!r}")
    if not 0 <= discard < math.inf:
        raise ValueError(f"discard must be a finite number of seconds >= 0, got {discard!r}")
    keep = t >= t[0] + discard
    # Averages of neighbouring samples: removes the odd-even oscillation that the
    # Crank-Nicolson pressure carries into the forces (second-order accurate).
    t, c_D, c_L, dp = (0.5 * (a[keep][1:] + a[keep][:-1]) for a in (t, c_D, c_L, dp))
    t_L, max_L = _peaks(t, c_L) if t.size >= 3 else (np.empty(0), np.empty(0))
    if t_L.size < 3:
        start = f"t = {t[0]:.2f}" if t.size else f"discard = {discard} s (past the end)"
        raise ValueError(
            f"only {t_L.size} lift maxima after {start}: the flow is not periodic yet; "
            "integrate longer past the transient"
        )
    period = np.mean(np.diff(t_L))
    frequency = 1.0 / period
    _, max_D = _peaks(t, c_D)
    t0 = t_L[t_L + 0.5 * period <= t[-1]][-1]
    delta_p = float(CubicSpline(t, dp)(t0 + 0.5 * period))
    return {
        "c_D_max": float(max_D.max()),
        "c_L_max": float(max_L.mean()),
        "St": float(frequency * DIAMETER / U_mean),
        "delta_p": delta_p,
        "frequency": float(frequency),
        "periods": int(t_L.size - 1),
        "spread": float((max_L.max() - max_L.min()) / abs(max_L.mean())),
        "period_spread": float(np.ptp(np.diff(t_L)) / period),
    }
