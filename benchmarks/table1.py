"""Table 1 of Benner & Heiland: coprime-factor perturbations versus robustness margins.

For each Picard iterate v_l the cylinder wake is linearized about v_l (the inexact
model) and about the Newton steady state v_inf (the exact one).  Per l:

- ``rel_err``: ``||v_inf - v_l||_E / ||v_inf||_E``;
- ``gamma_inv``: ``1 / gamma_l``, the optimal gamma of the normalized H-inf pair of the
  inexact linearization, and ``gamma_mg_inv`` from the LQG pair (McFarlane-Glover);
- ``delta_hinf``: ``||Delta_l||_Hinf`` of (8), exact minus inexact coprime factors (14)
  with the same Y; ``guaranteed`` when it is below ``gamma_inv``;
- verification beyond the paper: the central controller K_l of
  `lowrank.robust.robust_controller` (at ``gamma_factor * max(gamma_MG, gamma_l)``, the
  gamma search's first pair when ``gamma_MG >= gamma_l``; reduced by balanced
  truncation) in closed loop with the exact linearization (``closed_loop_stable`` from
  the global stability test `lowrank.stability.stability`, ``closed_loop_rightmost`` the
  rightmost eigenvalue near 0 and the shedding mode, ``closed_loop_bound`` the bound on
  the real parts of all others) and the actual margin ``1 / ||[K; I] (I - G K)^{-1}
  M^{-1}||_Hinf`` on the inexact model (``actual_margin``, to compare with
  ``controller_gamma_inv``).

Every row is cached on disk (keyed by level, flow parameters, l and tolerances), so a
rerun or a crash loses nothing.  Rows are independent: ``--workers N`` computes N at a
time in separate processes (``--threads`` BLAS threads each, default 1; about 3-4 GB
each at level 2).

    python -m benchmarks.table1 [--level L [L ...]] [--ells 3 5 6 7 8 10] [--out FILE.json]
                                [--plot FILE.png] [--workers 2] [--re 100] [--u-max 1]

Several levels give ``{"levels": [table, ...], "options": ...}`` in one JSON file, and
``--plot`` draws 1/gamma_l and ||Delta_l|| against l, one line per level: how the
guarantee moves with the discretization.

The flow is given as in `benchmarks.study`: ``--re`` by the inflow peak ``--u-max``
(``FlowParameters.from_reynolds(Re, reference='peak', U_max=...)``); the default is the
paper's Re = 100, ``U_max = 1``, ``nu = 1e-3``.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import hashlib
import json
import logging
import math
import multiprocessing as mp
import time
from pathlib import Path

import numpy as np

import fem
from benchmarks._flow import add_flow_arguments, add_level_argument, flow_parameters
from benchmarks._threads import (
    add_threads_argument,
    limit_threads,
    limit_worker_threads,
    worker_count,
)
from fem.cache import Store, check_writable, load, save
from lowrank.hinf import hinf_norm
from lowrank.results import RiccatiResult
from lowrank.robust import (
    RiccatiPair,
    closed_loop_stability,
    coprime_perturbation,
    robust_controller,
    robustness_margin,
)

logger = logging.getLogger("benchmarks.table1")

PAPER = {
    3: (0.094, 2.323, 0.103),
    5: (0.030, 0.579, 0.204),
    6: (0.018, 0.168, 0.233),
    7: (0.011, 0.226, 0.237),
    8: (0.006, 0.123, 0.240),
    10: (0.002, 0.028, 0.242),
}


def _cache_key(model, l, options):
    key = json.dumps(
        {"level": model.level, "params": repr(model.params), "n_v": model.n_v, "l": l, **options},
        sort_keys=True,
    )
    return hashlib.sha256(key.encode()).hexdigest()[:16]


#: The options of a row (its cache key); ``--gamma-factor`` overrides the last.
OPTIONS = {"riccati_tol": 1e-10, "gamma_rtol": 1e-4, "hinf_rtol": 1e-6, "gamma_factor": 1.05}


#: Rows computed by older code are recomputed (2: central controller with B_K = beta Y C^T;
#: 3: filter equations to riccati_tol / 100, which older pairs are continued to;
#: 4: controller at gamma_factor * gamma_MG instead of gamma_factor * gamma_l;
#: 5: the controller's pair solved afresh, not continued from the gamma search's;
#: 6: closed_loop_stable from the global stability test, the controller's pair the
#: search's again, continued, with the controller's order limited to what it resolves;
#: 7: stability verdicts and H-inf norms certified on a band of the axis).
_ROW_VERSION = 7


def _row_path(model, l, options):
    key = _cache_key(model, l, {**options, "row_version": _ROW_VERSION})
    return fem.cache_dir() / "table1" / f"row-{key}.npz"


#: Fields of a row in [0, 1]: reciprocals of gamma_l and gamma_MG (both at least 1) and of
#: the closed-loop norm (at least 1, the norm of its feedthrough [0; I]).
_RECIPROCALS = ("gamma_inv", "gamma_mg_inv", "actual_margin")


def _checked_row(arrays, row):
    """``build`` for :func:`fem.cache.load`: a row of possible numbers and a fitting verdict."""
    for name in _RECIPROCALS:
        if not 0 <= row[name] <= 1:
            raise ValueError(
                f"{name} = {row[name]} is outside [0, 1] (the reciprocal of a number >= 1)"
            )
    for name in ("delta_hinf", "rel_err"):
        if not row[name] >= 0:
            raise ValueError(f"{name} = {row[name]} is not a norm (negative or nan)")
    if row["guaranteed"] != (row["delta_hinf"] < row["gamma_inv"]):
        raise ValueError(
            f"guaranteed = {row['guaranteed']} contradicts ||Delta|| = {row['delta_hinf']} "
            f"and 1/gamma = {row['gamma_inv']}"
        )
    return row


def stored_row(model, l, options=OPTIONS):
    """Return the row of ``l`` from the disk cache, or None if it has none that checks."""
    path = _row_path(model, l, options)
    row = load(path, path.name, build=_checked_row)
    if row is not None:
        logger.info("l = %d: cached (%s)", l, path)
    return row


def cached_row(model, l, options=OPTIONS, *, states=None, refresh=False):
    """Return the row of ``l`` from the disk cache, computing and storing it if missing.

    ``states`` (steady states with at least ``l`` Picard iterates) are computed when
    needed and not given; ``refresh`` recomputes a cached row.  A cached row that fails
    its check (:mod:`fem.cache`, and ``guaranteed`` against its norms) is recomputed.
    """
    path = _row_path(model, l, options)
    row = None if refresh else stored_row(model, l, options)
    if row is not None:
        return row
    if states is None:
        states = model.steady_states(picard_steps=max(10, l))
    row = table1_row(model, states, l, **options)
    save(path, path.name, meta=row)
    return row


class PairStore(Store):
    """Riccati pairs on disk, keyed by gamma: one checked file per pair in ``directory``."""

    def __init__(self, directory):
        super().__init__(directory, classes=(RiccatiPair, RiccatiResult))

    def _stem(self, gamma):
        return f"pair-{float(gamma)!r}"

    def _key(self, stem):
        return float(stem[5:])


def table1_row(
    model,
    states,
    l,
    *,
    riccati_tol=1e-10,
    riccati_maxiter=1500,
    gamma_rtol=1e-4,
    hinf_rtol=1e-6,
    gamma_factor=1.05,
):
    """Compute one row of Table 1 (see the module docstring).

    Returns
    -------
    dict
        The row, with a ``"timings"`` entry in seconds per stage.
    """
    timings = {}

    def stage(name, start):
        timings[name] = time.perf_counter() - start
        logger.info("l = %d: %s done in %.1f s", l, name, timings[name])

    t = time.perf_counter()
    inexact = model.linearize(states.picard(l))
    exact = model.linearize(states.v_inf)
    B, C = inexact.B, inexact.C
    stage("linearization", t)
    # A pencil keeps the factorizations of its latest shifts (8 complex LUs, about 0.6 GB
    # each at level 4), and no two stages share shifts: each stage gets its own pencils,
    # released when it ends (kept, the margin stage peaked at 15 GB at level 4).

    t = time.perf_counter()
    options = {"riccati_tol": riccati_tol, "gamma_rtol": gamma_rtol}
    pairs = PairStore(fem.cache_dir() / "table1" / f"pairs-{_cache_key(model, l, options)}")
    robust = robust_controller(
        inexact.pencil(),
        B,
        C,
        gamma_factor=gamma_factor,
        tol=riccati_tol,
        gamma_rtol=gamma_rtol,
        pairs=pairs,
        maxiter=riccati_maxiter,
    )
    gamma, pair, K = robust.gamma, robust.pair, robust.controller
    # the search first, then the controller's pair and its reduction: timed apart
    timings["gamma"] = gamma.seconds
    logger.info("l = %d: gamma done in %.1f s", l, gamma.seconds)
    loop = closed_loop_stability(exact.pencil(), B, C, K, near=(0.0, 0.5 + 11j))
    stage("controller", t + gamma.seconds)

    t = time.perf_counter()
    Delta = coprime_perturbation(inexact.pencil(), exact.pencil(), B, C, gamma.pair)
    delta = hinf_norm(Delta, rtol=hinf_rtol)
    del Delta
    stage("delta_hinf", t)

    t = time.perf_counter()
    margin, margin_result = robustness_margin(inexact.pencil(), B, C, K, pair, rtol=hinf_rtol)
    stage("actual_margin", t)

    # Keep the pairs the row rests on (2-3 GB of search pairs per row at level 2 otherwise).
    pairs.retain({np.inf, gamma.gamma, pair.gamma})
    top = loop.rightmost
    tests = {id(t): t for t in (*delta.stability, loop, *margin_result.stability)}.values()
    return {
        "l": l,
        "rel_err": float(states.rel_err[l]),
        "delta_hinf": float(delta.norm),
        "delta_peak_frequency": float(delta.peak_frequency),
        "gamma_inv": 1.0 / gamma.gamma,
        "gamma_mg_inv": 1.0 / gamma.gamma_mg,
        "guaranteed": bool(delta.norm < 1.0 / gamma.gamma),
        "controller_gamma_inv": 1.0 / pair.gamma,
        "controller_order": K.order,
        "closed_loop_stable": bool(loop.stable),
        "closed_loop_rightmost": [float(top.real), float(top.imag)],
        "closed_loop_bound": float(loop.bound),
        "actual_margin": float(margin),
        "riccati_ranks": [int(gamma.pair.Zc.shape[1]), int(gamma.pair.Zo.shape[1])],
        "factorizations": {"delta": delta.factorizations, "margin": margin_result.factorizations},
        "stability_tests": {
            "count": len(tests),
            "seconds": sum(t.seconds for t in tests),
            "factorizations": sum(t.factorizations for t in tests),
            "solves": sum(t.solves for t in tests),
        },
        "timings": timings,
    }


def _configure_logging():
    """Progress lines: one per stage and per Riccati pair (also in worker processes)."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    for name in ("skfem", "lowrank", "fem"):
        logging.getLogger(name).setLevel(logging.WARNING)
    logging.getLogger("lowrank.robust").setLevel(logging.INFO)


def _start_worker(threads):
    """Initializer of the row workers: progress lines and the run's BLAS threads."""
    _configure_logging()
    limit_worker_threads(threads)


def _row_in_worker(level, params, l, options, picard_steps, refresh):
    """`cached_row` in a worker process: model and steady states from the disk cache."""
    model = fem.cylinder_wake(level=level, params=params)
    states = model.steady_states(picard_steps=picard_steps)
    start = time.perf_counter()
    row = cached_row(model, l, options, states=states, refresh=refresh)
    return row, time.perf_counter() - start


def markdown(rows):
    """Return Table 1 as a Markdown table, with the paper's values beside ours."""
    lines = [
        "| l | rel_err (paper) | ||Delta_l|| (paper) | 1/gamma_l (paper) | 1/gamma_MG "
        "| guaranteed | closed loop stable | actual margin |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        paper = PAPER.get(row["l"], (float("nan"),) * 3)
        lines.append(
            f"| {row['l']} | {row['rel_err']:.3f} ({paper[0]:.3f}) "
            f"| {row['delta_hinf']:.3f} ({paper[1]:.3f}) "
            f"| {row['gamma_inv']:.3f} ({paper[2]:.3f}) | {row['gamma_mg_inv']:.3f} "
            f"| {row['guaranteed']} | {row['closed_loop_stable']} | {row['actual_margin']:.3f} |"
        )
    return "\n".join(lines)


def table1(level, params, ells, options, *, workers=2, threads=1, refresh=False):
    """Table 1 on one mesh level: the rows of ``ells``, from the cache where they are.

    Returns
    -------
    dict
        ``level``, ``n_v``, ``n_p``, ``flow``, ``rows`` (in the order of ``ells``),
        ``options`` and ``timings`` (seconds).
    """
    start = time.perf_counter()
    model = fem.cylinder_wake(level=level, params=params)
    picard_steps = max(10, max(ells))
    states = model.steady_states(picard_steps=picard_steps)
    timings = {"model_and_steady_states": time.perf_counter() - start}
    logger.info(
        "level %d: n_v = %d, n_p = %d, Re = %g (peak), U_max = %g, steady states in %.1f s",
        model.level,
        model.n_v,
        model.n_p,
        params.reynolds(reference="peak"),
        params.U_max,
        timings["model_and_steady_states"],
    )
    rows = {}
    if not refresh:  # the parent reads what is stored: no workers for a cached table
        for l in ells:
            t = time.perf_counter()
            row = stored_row(model, l, options)
            if row is not None:
                rows[l], timings[f"l={l}"] = row, time.perf_counter() - t
    missing = [l for l in ells if l not in rows]
    if workers == 1 or len(missing) <= 1:
        for l in missing:
            t = time.perf_counter()
            rows[l] = cached_row(model, l, options, states=states, refresh=refresh)
            timings[f"l={l}"] = time.perf_counter() - t
    else:
        # spawn: forked workers inherit the MKL thread state of a parent that factorized
        pool = cf.ProcessPoolExecutor(
            workers,
            mp_context=mp.get_context("spawn"),
            initializer=_start_worker,
            initargs=(threads,),
        )
        with pool:
            jobs = {
                pool.submit(_row_in_worker, level, params, l, options, picard_steps, refresh): l
                for l in missing
            }
            for job in cf.as_completed(jobs):
                l = jobs[job]
                rows[l], timings[f"l={l}"] = job.result()
                logger.info("level %d, l = %d: row done", level, l)
    timings["total"] = time.perf_counter() - start
    return {
        "level": model.level,
        "n_v": model.n_v,
        "n_p": model.n_p,
        "flow": {"Re": params.reynolds(reference="peak"), "U_max": params.U_max, "nu": params.nu},
        "rows": [rows[l] for l in ells],
        "options": options,
        "timings": timings,
    }


def plot(results, path):
    """Write a PNG of ``1/gamma_l`` and ``||Delta_l||`` against l, one line per level.

    The paper's values (its one mesh) are the black markers.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4.2))
    for result in results:
        ells = [row["l"] for row in result["rows"]]
        label = f"level {result['level']} (n_v = {result['n_v']:,})"
        left.plot(ells, [row["gamma_inv"] for row in result["rows"]], "o-", label=label)
        right.semilogy(ells, [row["delta_hinf"] for row in result["rows"]], "o-", label=label)
    ells = sorted(PAPER)
    left.plot(ells, [PAPER[l][2] for l in ells], "ks", mfc="none", label="paper")
    right.semilogy(ells, [PAPER[l][1] for l in ells], "ks", mfc="none", label="paper")
    left.set_ylabel("1 / gamma_l")
    right.set_ylabel("||Delta_l||_Hinf")
    for ax in (left, right):
        ax.set_xlabel("Picard iterate l")
        ax.grid(True, alpha=0.3)
    right.legend(fontsize=8)
    fig.suptitle("Table 1 across meshes: the margin 1/gamma_l against the model error")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _parse_gamma_factor(text):
    """Parse ``--gamma-factor``: a finite number larger than 1.

    At the optimal gamma the central controller does not exist
    (`lowrank.robust.robust_controller`).

    Raises
    ------
    argparse.ArgumentTypeError
        For anything else, saying what it takes.
    """
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 1 < value < math.inf:
        raise argparse.ArgumentTypeError(
            "--gamma-factor takes a finite number larger than 1 (the controller's gamma "
            f"as a multiple of max(gamma_MG, gamma_l), e.g. 1.05), got {text!r}"
        )
    return value


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_level_argument(
        parser, several=True, help="mesh levels (several: one table per level in one JSON file)"
    )
    parser.add_argument(
        "--ells",
        type=int,
        nargs="+",
        default=[3, 5, 6, 7, 8, 10],
        metavar="l",
        help="Picard iterates l (rows)",
    )
    add_flow_arguments(parser)
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("results/table1.json"),
        metavar="FILE",
        help="JSON result file",
    )
    parser.add_argument(
        "--plot",
        type=Path,
        metavar="FILE",
        help="PNG of 1/gamma_l and ||Delta_l|| against l, one line per level",
    )
    parser.add_argument(
        "--gamma-factor",
        type=_parse_gamma_factor,
        default=1.05,
        help="controller gamma as a multiple of max(gamma_MG, gamma_l), larger than 1",
    )
    parser.add_argument("--no-cache", action="store_true", help="recompute cached rows")
    parser.add_argument(
        "--workers",
        type=worker_count("--workers"),
        default=2,
        metavar="N",
        help="rows computed at a time",
    )
    add_threads_argument(parser)
    args = parser.parse_args(argv)
    _configure_logging()
    for level in args.levels:
        if level not in fem.LEVELS:
            parser.error(f"--level {level}: no such mesh level, choose from {fem.LEVELS}")
    params = flow_parameters(parser, args)
    for l in args.ells:
        if l < 0:
            parser.error(f"l = {l}: Picard iterates are numbered from 0")
    try:
        for path in (args.out, args.plot):
            if path is not None:
                check_writable(path.parent)
    except (OSError, ValueError) as err:
        parser.error(str(err))
    options = {**OPTIONS, "gamma_factor": args.gamma_factor}
    with limit_threads(args.threads):
        results = []
        for level in args.levels:
            results.append(
                table1(
                    level,
                    params,
                    args.ells,
                    options,
                    workers=args.workers,
                    threads=args.threads,
                    refresh=args.no_cache,
                )
            )
            print(f"level {level}:")
            print(markdown(results[-1]["rows"]))
    result = results[0] if len(results) == 1 else {"levels": results, "options": options}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    total = sum(r["timings"]["total"] for r in results)
    print(f"wrote {args.out}; total {total:.1f} s")
    if args.plot is not None:
        plot(results, args.plot)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
