"""H-infinity norms of sparse flow models: `lowrank.hinf.hinf_norm` against brute force.

Cases (each written to the JSON as ``{"case", "n", "norm", "peak_frequency",
"factorizations", "seconds", "sweep_norm", "sweep_factorizations", "sweep_seconds", ...}``):

- ``brute``: our cylinder wake (fem) on mesh level ``--brute-level`` (default 0: 4,966
  velocity and 704 pressure unknowns; level 1 has about 10,000), or with ``--model
  fenics`` the FEniCS model (`fem.fenics`, 5,812 velocities), at a stable Reynolds
  number (``--re``, default 60 by the inflow peak), linearized about its steady state,
  ``G = C (sE - A)^{-1} B``.  The sweep is ``--sweep-points`` (4,000) log-spaced
  frequencies plus a Brent refinement on the full model around the best one.  Also the
  Executor path: ``hinf_norm`` with ``--workers`` processes against the serial run
  (same result, speed-up).
- ``picard``: the difference of two nearby linearizations on level ``--level`` (default
  2, about 19,500 unknowns, the paper's size), ``G(v_inf) - G(v_l)`` at the same stable
  Reynolds number (``l = --ell``); sweep with ``--large-sweep-points`` (400) points.
- ``coprime``: the paper's coprime-factor perturbation ``Delta_l`` of (8) at Re = 100 on
  level ``--level``: the filter Riccati solution ``Y`` of the nominal linearization
  about ``v_l`` (``l = --coprime-ell``) by RADI (lowrank.radi), the factors (14) of
  ``lowrank.robust``, exact linearization about ``v_inf`` with the same ``Y``.

``--kernels`` adds the numba kernel measurement (small dense transfer functions on 4,000
frequencies against NumPy's batched solve).  BLAS runs with ``--threads`` threads
(default 1), in the worker processes too.  ``--backend`` (default superlu) picks the
sparse solver: with PARDISO a transposed solve costs a second numerical refactorization
per frequency (counted), but the run was faster here.

Usage: ``python -m benchmarks.hinf --out results/hinf.json [--cases brute,picard,coprime]``
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import scipy.optimize as sopt

from benchmarks._flow import MODELS, add_level_argument, wake_model
from benchmarks._threads import (
    add_threads_argument,
    limit_threads,
    limit_worker_threads,
    positive_int,
)
from lowrank.hinf import hinf_norm
from lowrank.linsolve import available_backends
from lowrank.transfer import DenseSystem, DescriptorSystem

logger = logging.getLogger("benchmarks.hinf")


def flow_linearizations(level, Re, steps=()):
    """Return ``{step: LinearSystem}`` about v_inf (key None) and Picard iterates."""
    from fem import FlowParameters, cylinder_wake
    from fem.linearize import linearize
    from fem.steady import steady_states

    model = cylinder_wake(level, FlowParameters.from_reynolds(Re, reference="peak"))
    states = steady_states(model, picard_steps=max([10, *steps]))
    out = {None: linearize(model, states.v_inf)}
    for step in steps:
        out[step] = linearize(model, states.picard(step))
        logger.info("v_%d: relative error %.3g", step, states.rel_err[step])
    return out, states


def steady_linearization(model, level, Re):
    """Return the `fem.LinearSystem` of ``--model`` (mesh ``level``) about v_inf at ``Re``."""
    from fem import FlowParameters

    wake = wake_model(model, level, FlowParameters.from_reynolds(Re, reference="peak"))
    return wake.linearize(wake.steady_states().v_inf)


def sweep(G, omegas, *, executor=None, workers=None):
    """Log sweep plus Brent refinement around the best point, on the full model."""
    start = time.perf_counter()
    before = G.factorizations
    values = G.sigma_max(omegas, executor=executor, workers=workers)
    grid_factorizations = len(omegas) * len(G.terms)
    if executor is None:
        grid_factorizations = G.factorizations - before
    i = int(np.argmax(values))
    a, b = omegas[max(i - 1, 0)], omegas[min(i + 1, len(omegas) - 1)]
    mid = G.factorizations
    res = sopt.minimize_scalar(
        lambda w: -G.sigma_max([w])[0],
        bounds=(a, b),
        method="bounded",
        options={"xatol": 1e-9 * b},
    )
    best, peak = (
        (float(-res.fun), float(res.x)) if -res.fun > values[i] else (values[i], omegas[i])
    )
    return SimpleNamespace(
        norm=float(best),
        peak_frequency=float(peak),
        grid_norm=float(values[i]),
        factorizations=int(grid_factorizations + G.factorizations - mid),
        seconds=time.perf_counter() - start,
        points=len(omegas),
    )


def _without_stability(system, args, executor):
    """``hinf_norm`` of the same system without the stability test: what the test adds."""
    result = hinf_norm(
        system(), rtol=args.rtol, executor=executor, workers=args.workers, check_stability=False
    )
    return {
        "seconds_without_stability_test": result.seconds,
        "factorizations_without_stability_test": result.factorizations,
    }


def _record(case, n, G, result, sweep_result, **extra):
    rel = abs(result.norm - sweep_result.norm) / sweep_result.norm if sweep_result else None
    out = {
        "case": case,
        "n": int(n),
        "norm": result.norm,
        "peak_frequency": result.peak_frequency,
        "factorizations": result.factorizations,
        "seconds": result.seconds,
        "iterations": result.iterations,
        "reduced_order": result.reduced_order,
        "relative_gap": result.relative_gap,
        "converged": result.converged,
        "sampled_frequencies": len(result.frequencies),
        "sweep_norm": sweep_result.norm if sweep_result else None,
        "sweep_grid_norm": sweep_result.grid_norm if sweep_result else None,
        "sweep_peak_frequency": sweep_result.peak_frequency if sweep_result else None,
        "sweep_points": sweep_result.points if sweep_result else None,
        "sweep_factorizations": sweep_result.factorizations if sweep_result else None,
        "sweep_seconds": sweep_result.seconds if sweep_result else None,
        "relative_difference": rel,
        # the global stability test of each pencil, included in the totals above
        "stability_seconds": sum(t.seconds for t in result.stability),
        "stability_factorizations": sum(t.factorizations for t in result.stability),
        "stability_solves": sum(t.solves for t in result.stability),
        **extra,
    }
    print(
        f"[{case}] n={n}: ||G|| = {result.norm:.10g} at w = {result.peak_frequency:.8g}, "
        f"{result.factorizations} factorizations, {result.seconds:.1f} s (stability test "
        f"{out['stability_factorizations']} factorizations, {out['stability_seconds']:.1f} s"
        + (
            f"; without it {extra['seconds_without_stability_test']:.1f} s"
            if "seconds_without_stability_test" in extra
            else ""
        )
        + ")"
        + (
            f"; sweep {sweep_result.norm:.10g} ({sweep_result.factorizations} factorizations,"
            f" {sweep_result.seconds:.1f} s), relative difference {rel:.2e}"
            if sweep_result
            else ""
        ),
        flush=True,
    )
    return out


def case_brute(args, executor):
    lin = steady_linearization(args.model, args.brute_level, args.re)

    def system():
        return DescriptorSystem(lin.pencil(backend=args.backend), lin.B, lin.C)

    result = hinf_norm(system(), rtol=args.rtol)
    print(f"[brute] serial: {result.norm:.12g} in {result.seconds:.1f} s", flush=True)
    parallel = {}
    if executor is not None:
        par = hinf_norm(system(), rtol=args.rtol, executor=executor, workers=args.workers)
        parallel = {
            "parallel_workers": args.workers,
            "parallel_seconds": par.seconds,
            "parallel_speedup": result.seconds / par.seconds,
            "parallel_same_result": bool(
                par.norm == result.norm
                and par.peak_frequency == result.peak_frequency
                and np.array_equal(par.frequencies, result.frequencies)
            ),
            "parallel_factorizations": par.factorizations,
        }
        print(
            f"[brute] {args.workers} workers: {par.norm:.12g} in {par.seconds:.1f} s "
            f"(speed-up {parallel['parallel_speedup']:.2f})",
            flush=True,
        )
        # Sweep speed-up on a slice of the grid (warm workers).
        ws = np.geomspace(*args.range, 2 * args.workers * 10)
        G = system()
        t0 = time.perf_counter()
        serial_values = G.sigma_max(ws)
        t_serial = time.perf_counter() - t0
        t0 = time.perf_counter()
        par_values = G.sigma_max(ws, executor=executor, workers=args.workers)
        t_par = time.perf_counter() - t0
        parallel.update(
            sweep_slice_points=len(ws),
            sweep_slice_serial_seconds=t_serial,
            sweep_slice_parallel_seconds=t_par,
            sweep_slice_speedup=t_serial / t_par,
            sweep_slice_same_values=bool(np.array_equal(serial_values, par_values)),
        )
        print(
            f"[brute] sweep of {len(ws)} points: serial {t_serial:.1f} s, parallel {t_par:.1f} s",
            flush=True,
        )
    sw = None
    if args.sweep_points:
        print(f"[brute] sweep of {args.sweep_points} points ...", flush=True)
        sw = sweep(
            system(),
            np.geomspace(*args.range, args.sweep_points),
            executor=executor,
            workers=args.workers,
        )
    level = args.brute_level if args.model == "cylinder" else None
    return _record(
        "brute", lin.n_v, None, result, sw, model=args.model, level=level, Re=args.re, **parallel
    )


def case_picard(args, executor):
    lins, states = flow_linearizations(args.level, args.re, steps=(args.ell,))
    exact, nominal = lins[None], lins[args.ell]

    def system():
        G1 = DescriptorSystem(exact.pencil(backend=args.backend), exact.B, exact.C)
        G2 = DescriptorSystem(nominal.pencil(backend=args.backend), nominal.B, nominal.C)
        return G1 - G2

    result = hinf_norm(system(), rtol=args.rtol, executor=executor, workers=args.workers)
    baseline = _without_stability(system, args, executor)
    sw = None
    if args.large_sweep_points:
        print(f"[picard] sweep of {args.large_sweep_points} points ...", flush=True)
        sw = sweep(
            system(),
            np.geomspace(*args.range, args.large_sweep_points),
            executor=executor,
            workers=args.workers,
        )
    return _record(
        f"picard-{args.ell}",
        exact.n_v,
        None,
        result,
        sw,
        level=args.level,
        Re=args.re,
        step=args.ell,
        rel_err=float(states.rel_err[args.ell]),
        **baseline,
    )


def case_coprime(args, executor):
    from lowrank.radi import radi
    from lowrank.robust import coprime_perturbation

    lins, states = flow_linearizations(args.level, 100.0, steps=(args.coprime_ell,))
    exact, nominal = lins[None], lins[args.coprime_ell]
    t0 = time.perf_counter()
    filt = radi(
        nominal.pencil(backend=args.backend, cache_size=2),
        nominal.B,
        nominal.C,
        beta=1.0,
        trans=False,
        tol=1e-10,
    )
    t_radi = time.perf_counter() - t0
    print(
        f"[coprime] filter Riccati (LQG, beta = 1) by RADI: rank {filt.Z.shape[1]}, "
        f"{t_radi:.1f} s",
        flush=True,
    )
    pair = SimpleNamespace(beta=1.0, Zo=filt.Z, filter=filt)

    def system():
        return coprime_perturbation(
            nominal.pencil(backend=args.backend),
            exact.pencil(backend=args.backend),
            nominal.B,
            nominal.C,
            pair,
            check_stability=False,
        )

    result = hinf_norm(system(), rtol=args.rtol, executor=executor, workers=args.workers)
    baseline = _without_stability(system, args, executor)
    sw = None
    if args.large_sweep_points:
        print(f"[coprime] sweep of {args.large_sweep_points} points ...", flush=True)
        sw = sweep(
            system(),
            np.geomspace(*args.range, args.large_sweep_points),
            executor=executor,
            workers=args.workers,
        )
    return _record(
        f"coprime-{args.coprime_ell}",
        exact.n_v,
        None,
        result,
        sw,
        level=args.level,
        Re=100.0,
        step=args.coprime_ell,
        radi_seconds=t_radi,
        rel_err=float(states.rel_err[args.coprime_ell]),
        **baseline,
    )


def kernels(points=4000, sizes=((20, 2), (100, 4), (200, 4))):
    """Seconds of the numba kernel and of NumPy's batched solve for sigma_max on a grid."""
    rng = np.random.default_rng(0)
    omegas = np.geomspace(1e-2, 1e2, points)
    rows = []
    for n, m in sizes:
        A = rng.standard_normal((n, n)) - 2 * np.sqrt(n) * np.eye(n)
        E = np.eye(n) + 0.3 * rng.standard_normal((n, n)) / np.sqrt(n)
        B, C = rng.standard_normal((n, m)), rng.standard_normal((m, n))
        system = DenseSystem(A, B, C, None, E)
        system.sigma_max(omegas[:100])  # compile / load the cache
        t0 = time.perf_counter()
        fast = system.sigma_max(omegas)
        t_numba = time.perf_counter() - t0
        t0 = time.perf_counter()
        slow = []
        for chunk in np.array_split(omegas, max(points // 100, 1)):
            M = 1j * chunk[:, None, None] * E - A
            X = np.linalg.solve(M, np.broadcast_to(B.astype(complex), (chunk.size, n, m)))
            slow.append(np.linalg.svd(C @ X, compute_uv=False)[:, 0])
        t_numpy = time.perf_counter() - t0
        err = float(np.max(np.abs(fast - np.concatenate(slow)) / np.concatenate(slow)))
        rows.append(
            {
                "n": n,
                "m": m,
                "points": points,
                "numba_seconds": t_numba,
                "numpy_seconds": t_numpy,
                "speedup": t_numpy / t_numba,
                "max_relative_difference": err,
            }
        )
        print(
            f"[kernels] n={n} m={m}: numba {t_numba:.3f} s, numpy batched solve "
            f"{t_numpy:.3f} s, gain {t_numpy / t_numba:.1f}x",
            flush=True,
        )
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--out", default="results/hinf.json", metavar="FILE", help="JSON result file"
    )
    parser.add_argument(
        "--cases", default="brute,picard,coprime", help="comma-separated cases (module docstring)"
    )
    parser.add_argument(
        "--rtol",
        type=float,
        default=1e-6,
        help="relative accuracy of the H-inf norms (hinf_norm's rtol)",
    )
    parser.add_argument(
        "--re",
        type=float,
        default=60.0,
        help="Reynolds number by the inflow peak of 'brute' and 'picard' (stable)",
    )
    parser.add_argument(
        "--model",
        choices=MODELS,
        default="cylinder",
        help="model of 'brute': the fem cylinder wake (at --brute-level) or the FEniCS model "
        "(fem.fenics; 'picard' and 'coprime' need Picard iterates, which it does not keep)",
    )
    parser.add_argument(
        "--brute-level", type=int, default=0, metavar="L", help="mesh level of 'brute'"
    )
    add_level_argument(parser, help="mesh level of 'picard' and 'coprime'")
    parser.add_argument(
        "--ell", type=int, default=5, metavar="l", help="Picard iterate l of 'picard'"
    )
    parser.add_argument(
        "--coprime-ell",
        type=int,
        default=8,
        metavar="l",
        help="Picard iterate l of 'coprime' (Delta_l)",
    )
    parser.add_argument(
        "--sweep-points", type=int, default=4000, help="frequencies of the 'brute' sweep"
    )
    parser.add_argument(
        "--large-sweep-points", type=int, default=400, help="frequencies of the 'picard' sweep"
    )
    parser.add_argument(
        "--range",
        type=float,
        nargs=2,
        default=(1e-2, 1e3),
        metavar=("W_MIN", "W_MAX"),
        help="frequency range of the sweeps",
    )
    parser.add_argument(
        "--workers",
        type=positive_int("--workers"),
        default=2,
        metavar="N",
        help="processes for the parallel frequency evaluations",
    )
    parser.add_argument(
        "--backend",
        default="superlu",
        choices=available_backends(),
        metavar="NAME",
        help="shifted-solve backend of the pencils, one of %(choices)s",
    )
    parser.add_argument(
        "--kernels", action="store_true", help="also time the numba kernels against NumPy"
    )
    parser.add_argument("--verbose", action="store_true", help="log at INFO level")
    add_threads_argument(parser)
    args = parser.parse_args(argv)
    cases = {"brute": case_brute, "picard": case_picard, "coprime": case_coprime}
    names = [c for c in args.cases.split(",") if c]
    unknown = [c for c in names if c not in cases]
    if unknown:
        parser.error(f"--cases: unknown cases {unknown}; choose from {', '.join(cases)}")
    if args.model == "fenics" and set(names) - {"brute"}:
        parser.error(
            f"--model fenics serves the case 'brute' only, got --cases {args.cases}: 'picard' "
            "and 'coprime' linearize about Picard iterates, which the FEniCS model does not keep"
        )
    for option, value in (("--ell", args.ell), ("--coprime-ell", args.coprime_ell)):
        if value < 0:
            parser.error(f"{option} must be a Picard iterate l >= 0 (0: Stokes), got {value}")
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(asctime)s %(name)s %(message)s",
    )
    logger.setLevel(logging.INFO)
    logging.getLogger("lowrank.hinf").setLevel(logging.INFO)
    with limit_threads(args.threads):
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        report = {"cases": [], "settings": vars(args)}

        def save():
            out.write_text(json.dumps(report, indent=2, default=float))

        if args.kernels:
            report["kernels"] = kernels()
            save()
        executor = (
            ProcessPoolExecutor(
                args.workers, initializer=limit_worker_threads, initargs=(args.threads,)
            )
            if args.workers > 1
            else None
        )
        try:
            for name in names:
                print(f"== case {name}", flush=True)
                report["cases"].append(cases[name](args, executor))
                save()
        finally:
            if executor is not None:
                executor.shutdown()
        print(f"wrote {out}")


if __name__ == "__main__":
    main()
