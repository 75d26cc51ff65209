"""Shifted saddle-point solves on the cylinder wake: direct backends and the Krylov path.

Matrices ``[[A + shift E, J^T], [J, 0]]`` of Oseen linearizations (``--model``): the FEniCS
model (`fem.fenics`) at nu = 1e-3 (5,812 velocities) and our own Taylor-Hood model (``fem``) at the
requested mesh levels, linearized about the steady state.

Direct backends (each measured in a forked child process with a time limit and the
``--threads`` BLAS threads of the run): first factorization, refactorization at a
second shift with the same pattern, solve per right-hand side (6 columns, as for 6
sensors), first transposed solve, memory
(peak resident set increase of the child, and PARDISO's own count), accuracy.
The Krylov backend: GMRES iterations versus shift and mesh size with the LSC and PCD
Schur approximations, and the error against a direct solve.

Usage::

    python -m benchmarks.linsolve --out results/linsolve.json
    python -m benchmarks.linsolve --level 2 5 --out results/linsolve.json
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import resource
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from skfem import BilinearForm, asm
from skfem.helpers import dot, grad, mul

from benchmarks._flow import add_level_argument
from benchmarks._threads import add_threads_argument, limit_threads
from fem.pcd import cylinder_pcd, pcd_matrices
from lowrank.errors import KrylovConvergenceError
from lowrank.linsolve import (
    Krylov,
    Pardiso,
    ShiftedSolver,
    SuperLU,
    available_backends,
)

SHIFT, SHIFT2 = -1 + 10j, -1 + 11j
KRYLOV_SHIFTS = [-1.0, -1 + 1j, -1 + 10j, -1 + 100j, -1 + 1000j]
COLUMNS = 6
AL_GAMMA = 0.1  # augmented-Lagrangian parameter (0.1: 13-30 iterations, ILU 3-5x nnz(F_gamma))


@dataclass(frozen=True, eq=False)
class Problem:
    """An Oseen pencil ``(E, A, J)``, with the PCD pressure matrices where known."""

    name: str
    E: sp.csr_matrix
    A: sp.csr_matrix
    J: sp.csr_matrix
    Mp: sp.csr_matrix | None = None
    Lp: sp.csr_matrix | None = None
    Fp: sp.csr_matrix | None = None
    nu: float = 0.0  # viscosity, for the augmented-Lagrangian Schur complement

    @property
    def unknowns(self):
        """Size of the bordered matrix."""
        return self.A.shape[0] + self.J.shape[0]

    def bordered(self):
        """Return ``K0 = [[A, J^T], [J, 0]]`` and ``K1 = [[E, 0], [0, 0]]`` (CSR)."""
        n_p = self.J.shape[0]
        zero = sp.csr_matrix((n_p, n_p))
        K0 = sp.bmat([[self.A, self.J.T], [self.J, zero]], format="csr")
        K1 = sp.bmat([[self.E, None], [None, zero]], format="csr")
        return K0, K1


def channel_problem(refine=3, nu=1e-2):
    """Taylor-Hood Oseen problem on the channel [0, 2] x [0, 1] (small, for tests).

    Parabolic inflow at x = 0, no-slip walls, do-nothing outflow at x = 2; the wind
    is the Poiseuille profile plus a divergence-free swirl with recirculation, so the
    Oseen (Picard) operator ``-(nu K + ((w . grad) u, v))`` is strongly non-symmetric
    (Re = 1 / nu).
    """
    from skfem import Basis, ElementTriP1, ElementTriP2, ElementVector, MeshTri
    from skfem.helpers import ddot, div

    mesh = MeshTri.init_tensor(
        np.linspace(0, 2, 2 * 2**refine + 1), np.linspace(0, 1, 2**refine + 1)
    )
    mesh = mesh.with_boundaries(
        {
            "inlet": lambda x: x[0] < 1e-12,
            "outlet": lambda x: x[0] > 2 - 1e-12,
            "walls": lambda x: (x[1] < 1e-12) | (x[1] > 1 - 1e-12),
        }
    )
    basis_u = Basis(mesh, ElementVector(ElementTriP2()), intorder=4)
    basis_p = basis_u.with_element(ElementTriP1())

    def wind_field(x):
        sx, cx = np.sin(np.pi * x[0]), np.cos(np.pi * x[0])
        sy, cy = np.sin(np.pi * x[1]), np.cos(np.pi * x[1])
        # Poiseuille plus curl of psi = sin^2(pi x) sin^2(pi y) / 4
        return np.stack(
            [4 * x[1] * (1 - x[1]) + 0.5 * np.pi * sx**2 * sy * cy, -0.5 * np.pi * sx * cx * sy**2]
        )

    wind = basis_u.interpolate(basis_u.project(wind_field))

    @BilinearForm
    def mass(u, v, _):
        return dot(u, v)

    @BilinearForm
    def viscous(u, v, _):
        return ddot(grad(u), grad(v))

    @BilinearForm
    def oseen(u, v, w):
        return dot(mul(grad(u), w["wind"]), v)

    @BilinearForm
    def divergence(u, q, _):
        return div(u) * q

    inner = basis_u.complement_dofs(basis_u.get_dofs(["inlet", "walls"]))
    E = asm(mass, basis_u)[inner][:, inner]
    A = -(nu * asm(viscous, basis_u) + asm(oseen, basis_u, wind=wind))[inner][:, inner]
    J = asm(divergence, basis_u, basis_p)[:, inner]
    outflow = basis_p.get_dofs("outlet").all()
    Mp, Lp, Fp = pcd_matrices(basis_p, wind, nu, outflow)
    E, A, J = (sp.csr_matrix(M) for M in (E, A, J))
    return Problem(f"channel{refine}", E, A, J, Mp, Lp, Fp, nu)


def cylinder_problem(level):
    """Our cylinder wake at ``level`` linearized about its steady state, with PCD."""
    from fem.cylinder import cylinder_wake

    model = cylinder_wake(level)
    v = model.steady_states().v_inf
    system = model.linearize(v)
    Mp, Lp, Fp = cylinder_pcd(model, v)
    nu = model.params.nu
    return Problem(f"cylinder level {level}", system.E, system.A, system.J, Mp, Lp, Fp, nu)


def fenics_problem(nu=1e-3):
    """Return the FEniCS model (:mod:`fem.fenics`) linearized about its steady state at nu."""
    from fem.fenics import fenics_wake

    model = fenics_wake(nu)
    system = model.linearize(model.steady_states().v_inf)
    return Problem(f"fenics nu={nu:g}", system.E, system.A, system.J)


# --------------------------------------------------------------------------------------
# Measurements
# --------------------------------------------------------------------------------------


def _rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _timed(f, *args):
    start = time.perf_counter()
    out = f(*args)
    return out, time.perf_counter() - start


def _rhs(N, k, seed=0):
    rng = np.random.default_rng(seed)
    return rng.standard_normal((N, k))


def _direct(problem, backend):
    """Return times and memory of one direct backend (runs inside a child process)."""
    K0, K1 = problem.bordered()
    X = _rhs(K0.shape[0], COLUMNS)
    X[problem.A.shape[0] :] = 0
    base = _rss_mb()
    S = ShiftedSolver(K0, K1, backend=backend, cache_size=1)
    _, t_first = _timed(S.factor, SHIFT)
    _, t_refactor = _timed(S.factor, SHIFT2)
    V, t_solve = _timed(S.solve, SHIFT2, X)
    _, t_solve1 = _timed(S.solve, SHIFT2, X[:, 0])
    VT, t_trans = _timed(S.solve, SHIFT2, X, True)
    K = S.matrix(SHIFT2)
    out = {
        "first_factorization_s": t_first,
        "refactorization_s": t_refactor,
        "solve_s_per_rhs": t_solve / COLUMNS,
        "solve_s_one_rhs": t_solve1,
        "first_transposed_solve_s": t_trans,
        "peak_mem_increase_mb": _rss_mb() - base,
        "rel_residual": float(np.linalg.norm(X - K @ V) / np.linalg.norm(X)),
        "rel_residual_trans": float(np.linalg.norm(X - K.T @ VT) / np.linalg.norm(X)),
        "analyses": S.analyses,
        "factorizations": S.factorizations,
        "refinement_steps": S.refinements,
    }
    fact = next(iter(S._cache.values()))[0]
    out["factor_mb"] = fact.nbytes / 2**20
    return out


def _umfpack(problem):
    """UMFPACK through kvxopt (GPL): one symbolic analysis, numeric per shift."""
    import kvxopt
    from kvxopt import umfpack

    K0, K1 = problem.bordered()
    X = _rhs(K0.shape[0], COLUMNS)
    X[problem.A.shape[0] :] = 0

    def spmatrix(K):
        K = K.tocoo()
        return kvxopt.spmatrix(
            K.data.astype(complex), K.row.tolist(), K.col.tolist(), K.shape, "z"
        )

    base = _rss_mb()
    start = time.perf_counter()
    K = spmatrix(K0 + SHIFT * K1)
    symbolic = umfpack.symbolic(K)
    umfpack.numeric(K, symbolic)
    t_first = time.perf_counter() - start
    start = time.perf_counter()
    K2 = spmatrix(K0 + SHIFT2 * K1)
    numeric = umfpack.numeric(K2, symbolic)
    t_refactor = time.perf_counter() - start
    B = kvxopt.matrix(X.astype(complex))
    _, t_solve = _timed(umfpack.solve, K2, numeric, B)
    BT = kvxopt.matrix(X.astype(complex))
    _, t_trans = _timed(lambda: umfpack.solve(K2, numeric, BT, trans="T"))
    Kd = K0 + SHIFT2 * K1
    return {
        "first_factorization_s": t_first,
        "refactorization_s": t_refactor,
        "solve_s_per_rhs": t_solve / COLUMNS,
        "first_transposed_solve_s": t_trans,
        "peak_mem_increase_mb": _rss_mb() - base,
        "rel_residual": float(np.linalg.norm(X - Kd @ np.array(B)) / np.linalg.norm(X)),
        "rel_residual_trans": float(np.linalg.norm(X - Kd.T @ np.array(BT)) / np.linalg.norm(X)),
    }


def _in_child(fn, args, timeout):
    """Run fn(*args) in a forked child; returns its dict or {"error": ...}."""
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(1) as pool:
        job = pool.apply_async(fn, args)
        try:
            return job.get(timeout=timeout)
        except multiprocessing.TimeoutError:
            return {"error": f"did not finish in {timeout} s"}
        except Exception as err:  # the child's error, reported in the table
            return {"error": f"{type(err).__name__}: {err}"}


def direct_configurations():
    """Name, license and callable of every direct option measured."""
    configs = []
    if "pardiso" in available_backends():
        configs.append(
            ("pardiso", "MKL: Intel Simplified Software License; binding MIT", _direct, Pardiso())
        )
    for order in ("MMD_AT_PLUS_A", "COLAMD", "MMD_ATA", "NATURAL"):
        configs.append(
            (
                f"superlu {order}, thresh 0.01, symmetric mode",
                "BSD (SciPy)",
                _direct,
                SuperLU(permc_spec=order),
            )
        )
    configs.append(
        (
            "superlu scipy defaults (COLAMD, thresh 1)",
            "BSD (SciPy)",
            _direct,
            SuperLU(permc_spec="COLAMD", diag_pivot_thresh=1.0, symmetric_mode=False),
        )
    )
    configs.append(("umfpack (kvxopt)", "GPL-3 (kvxopt), UMFPACK GPL-2+", _umfpack, None))
    return configs


def measure_direct(problem, *, timeout):
    rows = []
    for name, license_, fn, backend in direct_configurations():
        args = (problem,) if backend is None else (problem, backend)
        limit = 10_000 if "NATURAL" in name else 50_000 if "MMD_ATA," in name else None
        if limit and problem.unknowns > limit:
            rows.append(
                {
                    "backend": name,
                    "license": license_,
                    "unknowns": problem.unknowns,
                    "error": f"skipped above {limit} unknowns (slowest ordering)",
                }
            )
            continue
        if name.startswith("umfpack"):
            try:
                import kvxopt  # noqa: F401
            except ImportError:
                rows.append({"backend": name, "license": license_, "error": "not installed"})
                continue
        print(f"  {name} ...", flush=True)
        row = {
            "backend": name,
            "license": license_,
            "unknowns": problem.unknowns,
            **_in_child(fn, args, timeout),
        }
        rows.append(row)
    rows.append(
        {
            "backend": "mumps (python-mumps 0.0.2)",
            "license": "CeCILL-C; binding BSD",
            "unknowns": problem.unknowns,
            "error": "not importable: the only wheel is built against numpy 1.x "
            "(ImportError numpy.core.multiarray with numpy 2); newer versions build "
            "from source only",
        }
    )
    return rows


def measure_krylov(
    problem, *, schur, velocity="ilu", rtol=1e-10, maxiter=1000, trans=(False,), shifts=None
):
    """FGMRES iterations, time and accuracy versus shift for one preconditioner."""
    K0, K1 = problem.bordered()
    nv = problem.A.shape[0]
    x = _rhs(K0.shape[0], 1, seed=1)[:, 0]
    x[nv:] = 0
    options = Krylov(rtol=rtol, maxiter=maxiter, velocity=velocity)
    if schur == "pcd":
        options = replace(options, Mp=problem.Mp, Lp=problem.Lp, Fp=problem.Fp)
    elif schur == "al":
        options = replace(options, Mp=problem.Mp, Lp=problem.Lp, gamma=AL_GAMMA, nu=problem.nu)
    direct = ShiftedSolver(K0, K1, cache_size=1)
    rows = []
    for tr in trans:
        for shift in KRYLOV_SHIFTS if shifts is None else shifts:
            solver = options.solver(K0, K1, nv=nv, cache_size=1)
            row = {
                "schur": schur,
                "velocity": velocity,
                "unknowns": problem.unknowns,
                "shift": str(shift),
                "trans": tr,
                "rtol": rtol,
            }
            start = time.perf_counter()
            try:
                V = solver.solve(shift, x, tr)
                row["converged"] = True
            except KrylovConvergenceError as err:
                V = err.result
                row["converged"] = False
                row["residual_reached"] = err.residual
            row["seconds"] = time.perf_counter() - start
            row["iterations"] = solver.iterations[-1]
            ref, t_direct = _timed(direct.solve, shift, x, tr)
            row["direct_seconds"] = t_direct
            row["velocity_error_vs_direct"] = float(
                np.linalg.norm(V[:nv] - ref[:nv]) / np.linalg.norm(ref[:nv])
            )
            print(
                f"  {schur}/{velocity} trans={tr!s:5} shift {shift!s:>10}: "
                f"{row['iterations']:5d} iterations, {row['seconds']:6.2f} s "
                f"(direct {t_direct:5.2f} s), error {row['velocity_error_vs_direct']:.1e}"
                + ("" if row["converged"] else " NOT CONVERGED"),
                flush=True,
            )
            rows.append(row)
    return rows


def _print_direct(rows):
    print(
        f"{'backend':52} {'unknowns':>9} {'first s':>8} {'refac s':>8} {'solve/rhs':>9} "
        f"{'trans s':>8} {'mem MB':>7} {'residual':>8}"
    )
    for r in rows:
        if "error" in r:
            print(f"{r['backend']:52} {r.get('unknowns', ''):>9} {r['error']}")
            continue
        print(
            f"{r['backend']:52} {r['unknowns']:9d} {r['first_factorization_s']:8.3f} "
            f"{r['refactorization_s']:8.3f} {r['solve_s_per_rhs']:9.4f} "
            f"{r['first_transposed_solve_s']:8.3f} {r['peak_mem_increase_mb']:7.0f} "
            f"{r['rel_residual']:8.1e}"
        )


def _write(results, path):
    """Write the results so far (a long run keeps what it measured)."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1))
    print(f"wrote {out}", flush=True)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--model",
        nargs="+",
        default=["fenics", "cylinder"],
        choices=["fenics", "cylinder", "channel"],
        dest="models",
        metavar="NAME",
        help="matrices, any of %(choices)s: the FEniCS model (fem.fenics), the fem cylinder "
        "wake (at --level), a small test channel",
    )
    add_level_argument(
        parser,
        several=True,
        default=[2, 5],
        help="fem mesh levels of the direct study (--model cylinder)",
    )
    parser.add_argument(
        "--krylov-level",
        nargs="+",
        type=int,
        default=[0, 2, 4],
        dest="krylov_levels",
        metavar="L",
        help="fem mesh levels of the Krylov study (--model cylinder)",
    )
    parser.add_argument(
        "--timeout", type=float, default=300.0, help="seconds per direct configuration"
    )
    parser.add_argument(
        "--krylov-shifts",
        nargs="*",
        type=complex,
        default=None,
        help="default: -1 + {0, 1, 10, 100, 1000} i",
    )
    parser.add_argument(
        "--schur",
        nargs="*",
        default=["lsc", "pcd", "al"],
        choices=["lsc", "pcd", "al"],
        help="Schur-complement preconditioners of the Krylov study",
    )
    parser.add_argument("--skip-direct", action="store_true", help="no direct-backend study")
    parser.add_argument("--skip-krylov", action="store_true", help="no Krylov study")
    parser.add_argument(
        "--out", default="results/linsolve.json", metavar="FILE", help="JSON result file"
    )
    add_threads_argument(parser)
    args = parser.parse_args(argv)
    with limit_threads(args.threads):
        problems = []
        for model in args.models:
            if model == "fenics":
                problems.append(("fenics", lambda: fenics_problem()))
            elif model == "channel":
                problems += [("channel", lambda r=r: channel_problem(r)) for r in (3, 4, 5)]
            else:
                problems += [
                    ("cylinder", lambda lev=lev: cylinder_problem(lev)) for lev in args.levels
                ]
        results = {
            "shift": str(SHIFT),
            "shift2": str(SHIFT2),
            "columns": COLUMNS,
            "blas_threads": args.threads,
            "direct": [],
            "krylov": [],
        }
        print(f"BLAS threads limited to {args.threads}")
        for _, build in [] if args.skip_direct else problems:
            problem, t_build = _timed(build)
            print(
                f"{problem.name}: {problem.unknowns} unknowns (built in {t_build:.1f} s)",
                flush=True,
            )
            if not args.skip_direct:
                rows = measure_direct(problem, timeout=args.timeout)
                for r in rows:
                    r["model"] = problem.name
                _print_direct(rows)
                results["direct"] += rows
                _write(results, args.out)
        if not args.skip_krylov:
            kproblems = [fenics_problem()] if "fenics" in args.models else []
            if "cylinder" in args.models:
                kproblems += [cylinder_problem(lev) for lev in args.krylov_levels]
            if "channel" in args.models:
                kproblems += [channel_problem(r) for r in (3, 4, 5)]
            for problem in kproblems:
                print(f"Krylov on {problem.name} ({problem.unknowns} unknowns)", flush=True)
                combos = [("lsc", "ilu")] if "lsc" in args.schur else []
                if problem.Mp is not None:
                    combos += [(schur, "ilu") for schur in ("pcd", "al") if schur in args.schur]
                if problem.unknowns < 10_000 and "lsc" in args.schur:
                    combos.append(("lsc", "amg"))
                for schur, velocity in combos:
                    rows = measure_krylov(
                        problem, schur=schur, velocity=velocity, shifts=args.krylov_shifts
                    )
                    for r in rows:
                        r["model"] = problem.name
                        results["krylov"].append(r)
                    _write(results, args.out)
        _write(results, args.out)


if __name__ == "__main__":
    main()
