"""RADI on the MAC Stokes pencil of the unit square with each shifted-solve backend.

The control Riccati equation (``trans=True``, LQG, ``beta = 1``)

    A^T X E + E^T X A - E^T X B B^T X E + C^T C = 0

of :func:`lowrank.gallery.mac_stokes` (``n x n`` cells, nu = 1, m = p = 5), projected on
``ker J``, is solved by RADI to ``--tol`` with every backend in ``--backend``.  Per
backend the JSON record holds the RADI steps, the sparse factorizations (rejected ones
included), the CPU seconds (``time.process_time``, pencil set-up and RADI), the relative
residual recomputed from the factor by :func:`lowrank.riccati_residual`, and the method
the shifted solves ended on (``"pardiso, complete order"`` when PARDISO's first order
did not suit the matrix).  BLAS runs with ``--threads`` threads (default 1).

Usage::

    python -m benchmarks.mac --cells 100 --out results/mac_stokes_radi.json
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from benchmarks._threads import add_threads_argument, limit_threads
from lowrank import ConvergenceError, SaddlePointPencil, radi, riccati_residual
from lowrank.gallery import mac_stokes
from lowrank.linsolve import available_backends


def run(E, A, J, B, C, backend, tol):
    """Return the record of one RADI solve with the named backend."""
    t0 = time.process_time()
    record = {"backend": backend}
    try:
        pencil = SaddlePointPencil(E, A, J, backend=backend)
        result = radi(pencil, B, C, trans=True, tol=tol)
    except (np.linalg.LinAlgError, ConvergenceError) as err:
        record.update(error=f"{type(err).__name__}: {err}", cpu_seconds=time.process_time() - t0)
        return record
    seconds = time.process_time() - t0
    solver = pencil._solver
    record.update(
        converged=bool(result.converged),
        steps=int(result.iterations),
        rank=int(result.Z.shape[1]),
        factorizations=int(result.factorizations),
        cpu_seconds=seconds,
        rel_residual=float(riccati_residual(pencil, result.Z, B, C, trans=True)),
        method=getattr(solver, "method", backend),
    )
    if hasattr(solver, "refinements"):
        record["refinements"] = int(solver.refinements)
    if hasattr(solver, "iterations"):
        record["krylov_iterations"] = [int(min(solver.iterations)), int(max(solver.iterations))]
    return record


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cells", type=int, default=100, help="cells per side")
    parser.add_argument(
        "--tol",
        type=float,
        default=1e-10,
        help="residual tolerance of RADI (relative Riccati residual)",
    )
    parser.add_argument(
        "--backend",
        nargs="+",
        default=[name for name in available_backends() if name != "krylov"],
        choices=available_backends(),
        dest="backends",
        metavar="NAME",
        help="shifted-solve backends compared, any of %(choices)s (default: the direct ones)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("results/mac_stokes_radi.json"),
        metavar="FILE",
        help="JSON result file",
    )
    add_threads_argument(parser)
    args = parser.parse_args(argv)

    E, A, J, B, C = mac_stokes(args.cells)
    summary = {
        "model": "mac_stokes",
        "cells": args.cells,
        "n_v": A.shape[0],
        "n_p": J.shape[0],
        "m": B.shape[1],
        "p": C.shape[0],
        "nu": 1.0,
        "tol": args.tol,
        "trans": True,
        "blas_threads": args.threads,
        "machine": f"{platform.machine()}, {platform.processor() or 'unknown cpu'}",
        "runs": [],
    }
    print(
        f"MAC Stokes {args.cells} x {args.cells}: {A.shape[0]} velocities, {J.shape[0]} "
        f"pressures, m = {B.shape[1]}, p = {C.shape[0]}",
        flush=True,
    )
    with limit_threads(args.threads):
        for backend in args.backends:
            record = run(E, A, J, B, C, backend, args.tol)
            summary["runs"].append(record)
            print(json.dumps(record), flush=True)
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(json.dumps(summary, indent=2) + "\n")


if __name__ == "__main__":
    main()
